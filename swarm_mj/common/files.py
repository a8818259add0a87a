"""Output folders that appear complete or not at all."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from swarm_mj.common.errors import ScenarioError


@contextmanager
def staged_folder(out: str | Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside `out`; when the block completes, it
    replaces `out`. On any error (or Ctrl-C) it is removed and `out` is left as
    it was. An existing `out` is replaced only with `force`, and never when it
    holds the current folder (replacing it would delete what it holds)."""
    out = Path(out)
    if out.exists() and not force:
        raise FileExistsError(f"{out}: already exists (use --force to replace it)")
    check_replaceable(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # mkdtemp's folder is private; the output is not
    old = None
    try:
        yield tmp
        # Swap: the old folder is moved aside first and deleted only once the
        # new one is in place, so an interruption never leaves neither.
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            os.replace(out, old / out.name)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not out.exists():
            os.replace(old / out.name, out)  # put the old one back
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def check_replaceable(out: str | Path) -> None:
    """Refuse an output folder that is the current folder or one above it."""
    out = Path(out).resolve()
    here = Path.cwd().resolve()
    if out == here or out in here.parents:
        raise ScenarioError(f"--out {out}: is the current folder or holds it; choose a new folder")


def write_atomic(path: Path, text: str) -> None:
    """Write `text` to `path` through a temporary file beside it: a reader sees the
    old content or the new, never part of it."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
