"""A user's class named as `package.module:ClassName`, imported from the working
folder or the environment (as `python -m` finds modules), and the same name
back from a class."""

from __future__ import annotations

import importlib
import os
import re
import sys

from swarm_mj.common.errors import UserClassError, one_line

# package.module:ClassName (a dotted path on both sides of the one colon)
_DOTTED = r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*"
PATTERN = re.compile(rf"^{_DOTTED}:{_DOTTED}$")


def is_class_name(text: object) -> bool:
    """`text` is spelled `package.module:ClassName`."""
    return isinstance(text, str) and bool(PATTERN.match(text))


def class_name(cls: type) -> str:
    """`module:QualName` of a class (what a scenario names it by)."""
    return f"{cls.__module__}:{cls.__qualname__}"


def import_class(spec: str, where: str) -> type:
    """The class `spec` (`package.module:ClassName`) names; UserClassError (one
    line, starting with `where`, e.g. "scenario.toml: planner.method") when it
    cannot be imported or is not a class."""
    if not is_class_name(spec):
        raise UserClassError(f"{where}: {spec!r} is not spelled package.module:ClassName")
    module_name, _, attr = spec.partition(":")
    # The working folder, as `python -m` puts it on the path: a console script
    # (`swarm-mj`) has only its own folder there.
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module_name.startswith(exc.name):
            raise UserClassError(
                f"{where}: {spec}: no module named {exc.name!r} in the working folder "
                f"({cwd}) or the environment"
            ) from None
        raise UserClassError(f"{where}: {spec}: importing it raised {one_line(exc)}") from None
    except Exception as exc:  # noqa: BLE001 - the user's module failed to import
        raise UserClassError(f"{where}: {spec}: importing it raised {one_line(exc)}") from None
    obj = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise UserClassError(
                f"{where}: {spec}: module {module_name!r} has no attribute {attr!r}"
            ) from None
    if not isinstance(obj, type):
        raise UserClassError(f"{where}: {spec}: not a class ({type(obj).__name__})")
    return obj
