"""The ideal model: the paper's integrator, every agent at its waypoint."""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_mj.common.errors import UserCodeError
from swarm_mj.planning.interface import Observation
from swarm_mj.scenario import Scenario
from swarm_mj.sim.faults import Sensor
from swarm_mj.sim.planners import new_planner
from swarm_mj.sim.record import IterationRecord
from swarm_mj.sim.stall import StallWatch
from swarm_mj.sim.streams import STREAM_NOISE


class IdealRun:
    """One run of the paper's integrator model, iteration by iteration (the
    protocol of swarm_mj/sim/runs.py): every agent reaches its waypoint
    (eq 1), computed from its measured position (with `faults.position_noise`).
    `method`: the planning method (see `Planner`); None: the scenario's."""

    def __init__(self, scenario: Scenario, x0: np.ndarray, streams, method=None):
        self.scenario = scenario
        self.planner = new_planner(scenario, x0, streams, method)
        self.record = IterationRecord(scenario.iterations, scenario.agents, scenario.planner.dt, x0)
        # No delay: an integrator knows where it is (where it was sent), and a
        # delayed copy of its own position would feed back as a spurious dynamic.
        self.sensor = Sensor(
            x0,
            None,
            position_noise=scenario.faults.position_noise,
            velocity_noise=0.0,
            delay=0,
            rng=streams[STREAM_NOISE],
        )
        self.status: dict[str, Any] = {"status": "ok"}
        self.watch = StallWatch.of(scenario, self.planner)
        self.done = 0  # iterations completed
        self.contacts = None  # counted from the trajectory, when scored

    @property
    def position(self) -> np.ndarray:
        """(N, 3) m: where the agents are now, x(done)."""
        return self.record.positions[self.done]

    @property
    def velocity(self) -> np.ndarray:
        """(N, 3) m/s: (x(done) - x(done - 1)) / dt; zero at the start."""
        if self.done == 0:
            return np.zeros_like(self.position)
        return (self.position - self.record.positions[self.done - 1]) / self.record.dt

    def poses(self) -> np.ndarray:
        """(N, 7) x y z qw qx qy qz: the agents level, where they are."""
        level = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (self.position.shape[0], 4))
        return np.concatenate([self.position, level], axis=1)

    def observe(self) -> Observation:
        """The planner's observation of this iteration, from the measured positions."""
        measured, _ = self.sensor.read(self.position)
        return self.planner.observe(measured)

    def advance(self, proposed: np.ndarray) -> bool:
        """The iteration with the `proposed` waypoints (N, 3) m, guarded by the
        runner; every agent reaches its waypoint. True: the run stopped (a stall)."""
        k = self.done
        out = self.planner.advance(proposed)
        self.record.step(k, out)
        self.record.reached(k, out.positions, self.planner.active)
        self.done = k + 1
        stalled = None if self.watch is None else self.watch.update(self.done, out.positions)
        if stalled is not None:
            self.status = stalled
            return True
        return False

    def stop(self, error: UserCodeError | None = None) -> None:
        """Ctrl-C, or a user's code that raised (`error`): the run keeps the
        iterations it completed."""
        self.status = {"status": "interrupted", "iterations_completed": self.done}
        if error is not None:
            self.status = error.status(self.done)

    def outcome(self) -> tuple:
        """(trajectory, planner, status, contacts: None, extra metrics: none)."""
        trajectory = self.record.as_dict(self.planner.slots, self.done)
        return trajectory, self.planner, self.status, None, {}
