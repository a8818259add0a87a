"""Low-level quadrotor controllers (PID, LQR, mixer): control laws compiled once
(controllers/compiled.py) and run over all vehicles, with parameters read
from the compiled MJCF. They know nothing of the paper's planning layer.

`CONTROLLERS` is the registry of the laws the physical model can fly with
(as dm_control's suite registers its tasks): name -> `Controller`, saying
which module defines the law and its code in the compiled loop. The package
stays import-light: a law's module is loaded when a run needs it.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import ModuleType


class UnknownController(ValueError):
    """A controller name that is not in the registry."""


@dataclass(frozen=True)
class Controller:
    """One registered control law.

    Its `module` defines: `design(model)`, the gains designed on the compiled
    single-vehicle MuJoCo model; `STATE` and `CONSTANTS`, the fields of its
    per-vehicle state and of its constants' record; `fill_constants(record,
    design, dt)`; and the compiled law the loop (swarm_mj/sim/kernels.py) runs
    under `code`, with its numpy form for N vehicles.
    """

    name: str
    code: int  # the law's branch in the compiled loop
    module: str
    summary: str

    def load(self) -> ModuleType:
        return importlib.import_module(self.module)

    def design(self, model):
        """The law's gains for the single-vehicle MuJoCo `model`."""
        return self.load().design(model)


class Registry(Mapping[str, Controller]):
    """Name -> `Controller`; iterates over the names (argparse's choices, joins)."""

    def __init__(self, *entries: Controller):
        self._entries = {e.name: e for e in entries}

    def __getitem__(self, name: str) -> Controller:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({', '.join(self)})"

    def unknown(self, name, field: str = "controller") -> str:
        """The one-line error for a name not in the registry."""
        return f"{field}: {name!r} is not one of {', '.join(self)}"

    def lookup(self, name, field: str = "controller") -> Controller:
        """The entry of `name`; `UnknownController` (naming `field` and the
        choices) if there is none."""
        if name not in self._entries:
            raise UnknownController(self.unknown(name, field))
        return self._entries[name]


CONTROLLERS = Registry(
    Controller("lqr", 0, "controllers.lqr", "LQR on MuJoCo's hover linearisation, with PI"),
    Controller("pid", 1, "controllers.pid", "cascaded PID, poles placed on the model"),
    Controller("se3", 2, "controllers.se3", "geometric tracking on SE(3) (Lee 2010), poles placed"),
)
