"""The run's planning method built for the runner (swarm_mj/planning/planner.py),
and a user's planner failing said as the CLI says user errors: a constructor
that raises is a UserClassError (exit 2), a `step` that raises or returns bad
waypoints a UserCodeError (the run ends with status error)."""

from __future__ import annotations

import numpy as np

from swarm_mj.common.errors import UserClassError, UserCodeError, one_line
from swarm_mj.planning.interface import Observation, StepError
from swarm_mj.planning.methods import METHODS, method_name
from swarm_mj.planning.planner import Planner
from swarm_mj.scenario import Scenario
from swarm_mj.scenario.planners import planner_class


def build_method(scenario: Scenario, given, x0: np.ndarray, rng: np.random.Generator):
    """The method instance: `given` (an instance) as is, else the given class or
    the scenario's `planner.method`, built with its `[planner.params]`."""
    if given is not None and not isinstance(given, type):
        return given
    cls = planner_class(scenario.planner.method) if given is None else given
    if cls in METHODS.values():
        return cls(scenario, x0.copy(), rng, **scenario.planner.params)
    try:
        return cls(scenario, x0.copy(), rng, **scenario.planner.params)
    except Exception as exc:  # noqa: BLE001 - the user's constructor failed
        raise UserClassError(
            f"{scenario.source}: planner.method: {method_name(cls)}: its constructor raised "
            f"{one_line(exc)}"
        ) from None


def new_planner(scenario: Scenario, x0: np.ndarray, streams, method=None) -> Planner:
    """The runner for a model's run, with the method built (`build_method`)."""
    from swarm_mj.sim.streams import STREAM_LEADER, STREAM_LINKS, STREAM_PLANNER

    built = build_method(scenario, method, x0, streams[STREAM_PLANNER])
    return Planner(scenario, x0, streams[STREAM_LEADER], streams[STREAM_LINKS], method=built)


def ask(planner: Planner, obs: Observation) -> np.ndarray:
    """The method's proposed waypoints for `obs` (`planner.ask`), a user's
    planner failing as UserCodeError."""
    try:
        return planner.ask(obs)
    except StepError as exc:
        raise UserCodeError("planner", exc.name, exc.iteration, exc.error) from exc.error
