"""Where the package's data lives: vehicle models and built-in scenarios."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

_REPO_MODELS = Path(__file__).resolve().parents[2] / "models"  # swarm_mj/common/ -> the checkout


def models_dir() -> Path:
    """The `models/` folder, from a source checkout / editable install or a wheel.

    In a checkout `models/` sits beside the package; in a wheel it is shipped as
    the package `swarm_mj._models` (pyproject maps one onto the other).
    """
    # A checkout has pyproject.toml beside models/; an installed package's
    # parent is site-packages, where some other distribution's models/ may live.
    if _REPO_MODELS.is_dir() and (_REPO_MODELS.parent / "pyproject.toml").is_file():
        return _REPO_MODELS
    return Path(str(importlib.resources.files("swarm_mj._models")))


def scenarios_dir() -> Path:
    """The folder of built-in scenario TOML files."""
    return Path(str(importlib.resources.files("swarm_mj.scenario.builtins")))


def vehicle_path(name_or_path: str) -> Path:
    """A vehicle MJCF: a built-in name (`crazyflie`, `research_quad`) or a path."""
    builtin = {
        "crazyflie": models_dir() / "crazyflie" / "cf2.xml",
        "research_quad": models_dir() / "research_quad" / "research_quad.xml",
    }
    if name_or_path in builtin:
        return builtin[name_or_path]
    return Path(name_or_path).expanduser()
