"""A scenario's planning method by name: a registered built-in
(swarm_mj/planning/methods.py) or a user's class, `package.module:ClassName`,
imported from the working folder or the environment."""

from __future__ import annotations

from typing import Any

from swarm_mj.common.errors import UserClassError
from swarm_mj.common.userclass import import_class, is_class_name
from swarm_mj.planning.methods import METHODS, method


def planner_class(name: str, where: str = "planner.method") -> type:
    """The class `name` names; UserClassError (one line, starting with `where`)
    for a user's class that cannot be imported or has no `step`, ValueError
    (one line) for a name that is neither."""
    if not is_class_name(name) or name in METHODS:
        return method(name)
    cls = import_class(name, where)
    if not callable(getattr(cls, "step", None)):
        raise UserClassError(f"{where}: {name}: has no step(obs) method (planning/interface.py)")
    return cls


def method_attribute(name: str, attribute: str, default: Any) -> Any:
    """A planner class's optional attribute (`holds_orientation`...) by the
    method's name; `default` for a class without it, or one that cannot be
    imported here (a saved run of a user's planner read elsewhere)."""
    try:
        cls = planner_class(name)
    except ValueError:  # (UserClassError is one)
        return default
    return getattr(cls, attribute, default)
