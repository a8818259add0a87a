"""The models a scenario runs on, by name: a registry (name -> `Model`).

    entry = model("physical")       # ScenarioError (one line) for an unknown name
    scenario = entry.prepare(scenario)
    run = entry.open(scenario, x0, streams, controller, method)  # swarm_mj/sim/runs.py
    fly(run, scenario.iterations, bar)
    trajectory, planner, status, contacts, extra = run.outcome()

Each entry says what the rest of the code needs of its model: the checks and
defaults it applies to a scenario, the run itself, its progress weight, the
faults it cannot represent, and whether it flies a controller.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_mj.scenario import Scenario, ScenarioError, WindSpec
from swarm_mj.sim.ideal import IdealRun

# A run opened: (scenario as prepared, x(0), random streams, controller,
# planning method or None) -> the run (the protocol of swarm_mj/sim/runs.py).
Open = Callable[[Scenario, np.ndarray, Any, Any, Any], Any]


@dataclass(frozen=True)
class Model:
    """A registered model.

    name: as `--model` and `metrics.json` spell it.
    open: opens a run (`Open`).
    weight: the cost of one iteration relative to a physical-model iteration
      (50 physics steps of a 4-vehicle swarm, about 1.1 ms), so that one
      progress bar over several runs moves at an even pace.
    check: refuses a scenario the model cannot run (ScenarioError); None: none.
    as_flown: the scenario with the model's defaults filled in; None: as given.
    unmodelled: the warning for what of the scenario this model does not run
      as given (faults with no effect; a vehicle file's own timestep), or None.
    controlled: the model flies a controller (`--controller`), which names its runs.
    """

    name: str
    open: Open
    weight: float
    check: Callable[[Scenario], None] | None = None
    as_flown: Callable[[Scenario], Scenario] | None = None
    unmodelled: Callable[[Scenario], str | None] | None = None
    controlled: bool = False

    def validate(self, scenario: Scenario) -> None:
        """Refuse (ScenarioError) a scenario this model cannot run."""
        if self.check is not None:
            self.check(scenario)

    def prepare(self, scenario: Scenario) -> Scenario:
        """The scenario checked for this model and as it flies it."""
        self.validate(scenario)
        return scenario if self.as_flown is None else self.as_flown(scenario)

    def warnings(self, scenario: Scenario) -> list[str]:
        """What a reader of this model's numbers must know of the scenario."""
        text = None if self.unmodelled is None else self.unmodelled(scenario)
        return [] if text is None else [text]

    def label(self, controller: str | None = None, sep: str = "-") -> str:
        """A run's name: "ideal", or with the controller: "physical-lqr"."""
        return f"{self.name}{sep}{controller}" if self.controlled else self.name


def _open_ideal(scenario, x0, streams, controller, method=None):
    return IdealRun(scenario, x0, streams, method)


def _ideal_unmodelled(scenario: Scenario) -> str | None:
    f = scenario.faults
    ignored = [
        name
        for name, on in (
            ("wind", f.wind != WindSpec()),
            ("motor_degradation", bool(f.motor_degradation)),
            ("velocity_noise", f.velocity_noise > 0),
            ("measurement_delay", f.measurement_delay > 0),
        )
        if on
    ]
    if not ignored:
        return None
    return (
        f"faults.{', faults.'.join(ignored)}: no effect in the ideal model (an "
        "integrator has no forces, motors or velocity, and knows where it is)"
    )


# The physical model imports MuJoCo and the compiled loop: only when used.
def _open_physical(scenario, x0, streams, controller, method=None):
    from swarm_mj.sim.physical import PhysicalRun

    return PhysicalRun(scenario, controller, x0, streams, method)


def _check_physical(scenario: Scenario) -> None:
    from swarm_mj.sim.physical import check_vehicle

    check_vehicle(scenario)


def _physical_notes(scenario: Scenario) -> str | None:
    from swarm_mj.sim.physical import vehicle_timestep_warning

    return vehicle_timestep_warning(scenario)


def _physical_scenario(scenario: Scenario) -> Scenario:
    from swarm_mj.sim.physical import physical_scenario

    return physical_scenario(scenario)


# name -> entry, in the order errors and `--help` list them. Iterating gives
# the names (`choices=MODELS`).
MODELS: dict[str, Model] = {
    m.name: m
    for m in (
        Model("ideal", _open_ideal, weight=0.3, unmodelled=_ideal_unmodelled),
        Model(
            "physical",
            _open_physical,
            weight=1.0,
            check=_check_physical,
            as_flown=_physical_scenario,
            unmodelled=_physical_notes,
            controlled=True,
        ),
    )
}


def model(name: str) -> Model:
    """The registered model `name`; ScenarioError (one line) for another."""
    entry = MODELS.get(name) if isinstance(name, str) else None
    if entry is None:
        raise ScenarioError(f"model: {name!r} is not one of {', '.join(MODELS)}")
    return entry
