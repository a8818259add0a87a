"""The decorators the control laws are compiled with, and what they share.

Each law (controllers/reference.py, lqr.py, pid.py, mixer.py, rows.py, and
swarm_mj/sim/rotors.py) is written once, as numba functions on one vehicle's
arrays and records; the numpy API of each module runs them over all vehicles,
and the physical closed loop (swarm_mj/sim/kernels.py) inlines the same
functions into its compiled step. Gains and limits reach them as fields of a
record (a numpy structured array), filled when a run or an API call begins,
never as module-level numbers frozen into the compiled code.

Compiled with numpy's error model: a division by zero gives inf or nan, with
no check and branch per division (Python's model, numba's default, made the
step twice as slow); cached on disk (numba's cache=True). numba's cache
notices a change in the file of the cached function only, not in the files of
the functions it calls (numba's documented limitation); the laws are compiled
into the loop from several files, so here the cache's stamp of each such
function also covers every file it may call into (`_LawsCacheLocator`).
"""

from __future__ import annotations

import functools
import hashlib
import os

import numba
from numba.core import caching

# Scratch rows of a step, (WORK_ROWS, WORK_COLUMNS): reference 0-6, control
# laws 7-14, mixer 15-17, the loop's own 18-22, rotors 23-24. Allocated once per call: an
# allocation per vehicle would cost more than its arithmetic.
WORK_ROWS, WORK_COLUMNS = 25, 16

# numba's cache machinery (CacheImpl since numba 0.59, _CacheImpl before).
_CACHE_IMPL = getattr(caching, "CacheImpl", None) or caching._CacheImpl
_FOLDER = os.path.dirname(os.path.abspath(__file__))
# File -> the other files its compiled functions may call into.
_DEPENDS: dict[str, tuple[str, ...]] = {}


def fields(*groups: list[tuple]) -> list[tuple]:
    """The union of structured-dtype field lists, in order; a name given twice
    must have the same type and shape (two laws reading one state)."""
    out: dict[str, tuple] = {}
    for group in groups:
        for field in group:
            if field[0] in out and out[field[0]] != field:
                raise ValueError(f"field {field[0]!r} declared as {out[field[0]]} and {field}")
            out[field[0]] = field
    return list(out.values())


def decorators(file: str, depends: tuple[str, ...] = ()):
    """(compiled, inlined): numba.njit with numpy's error model and the disk
    cache, the second inlined into its callers, for the functions of the
    module at `file`; `depends`: files outside controllers/ they call into."""
    _install_locator()
    _DEPENDS[os.path.abspath(file)] = tuple(os.path.abspath(f) for f in depends)
    return (
        numba.njit(error_model="numpy", cache=True),
        numba.njit(error_model="numpy", cache=True, inline="always"),
    )


def _digest(files: tuple[str, ...]) -> str:
    stats = []
    for path in files:
        st = os.stat(path)
        stats.append((path, st.st_mtime_ns, st.st_size))
    return _digest_of(tuple(stats))


@functools.cache
def _digest_of(stats: tuple[tuple[str, int, int], ...]) -> str:
    h = hashlib.sha256()
    for path, _, _ in stats:
        h.update(path.encode())
        with open(path, "rb") as f:
            h.update(f.read())
    return h.hexdigest()


def laws_digest(file: str) -> str:
    """The digest of every source the compiled functions of `file` may use:
    the controllers package, `file` and what it declared it depends on."""
    file = os.path.abspath(file)
    own = sorted(
        os.path.join(_FOLDER, name) for name in os.listdir(_FOLDER) if name.endswith(".py")
    )
    return _digest(tuple(sorted({*own, file, *_DEPENDS.get(file, ())})))


class _LawsCacheLocator(caching._CacheLocator):
    """numba's own locator for a law's file (wrapped), with a source stamp that
    also changes when any file in `laws_digest` does.

    numba has no public hook for this: its cache index compares the stamp of
    the function's own file only. This class, and `_install_locator` which
    puts it first in numba's list of locators, are the only use of numba's
    private caching module; it applies only to files registered through
    `decorators` and leaves every other function's caching as numba's.
    """

    def __init__(self, inner, digest: str):
        self._inner, self._digest = inner, digest

    def ensure_cache_path(self):
        return self._inner.ensure_cache_path()

    def get_cache_path(self):
        return self._inner.get_cache_path()

    def get_source_stamp(self):
        return (self._inner.get_source_stamp(), self._digest)

    def get_disambiguator(self):
        return self._inner.get_disambiguator()

    @classmethod
    def from_function(cls, py_func, py_file):
        if os.path.abspath(py_file) not in _DEPENDS:
            return None
        for other in _CACHE_IMPL._locator_classes:
            if other is cls:
                continue
            inner = other.from_function(py_func, py_file)
            if inner is not None:
                return cls(inner, laws_digest(py_file))
        return None


def _install_locator() -> None:
    classes = _CACHE_IMPL._locator_classes
    if _LawsCacheLocator not in classes:
        classes.insert(0, _LawsCacheLocator)
