"""The ideal model: the paper's integrator, every agent at its waypoint."""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_mj.common.errors import UserCodeError
from swarm_mj.scenario import Scenario
from swarm_mj.sim.faults import Sensor
from swarm_mj.sim.planners import new_planner, plan
from swarm_mj.sim.record import IterationRecord
from swarm_mj.sim.stall import StallWatch
from swarm_mj.sim.streams import STREAM_NOISE


def run_ideal(scenario: Scenario, x0: np.ndarray, streams, bar, method=None):
    """The paper's integrator model: every agent reaches its waypoint (eq 1),
    computed from its measured position (with `faults.position_noise`).
    `method`: the planning method (see `Planner`); None: the scenario's.
    Returns (trajectory, planner, status, None, extra)."""
    dt = scenario.planner.dt
    planner = new_planner(scenario, x0, streams, method)
    record = IterationRecord(scenario.iterations, scenario.agents, dt, x0)
    # No delay: an integrator knows where it is (where it was sent), and a
    # delayed copy of its own position would feed back as a spurious dynamic.
    sensor = Sensor(
        x0,
        None,
        position_noise=scenario.faults.position_noise,
        velocity_noise=0.0,
        delay=0,
        rng=streams[STREAM_NOISE],
    )
    status: dict[str, Any] = {"status": "ok"}
    watch = StallWatch.of(scenario, planner)
    done = 0
    try:
        for k in range(scenario.iterations):
            if bar is not None:
                bar.update(k)
            measured, _ = sensor.read(record.positions[k])
            out = plan(planner, measured)
            record.step(k, out)
            record.reached(k, out.positions, planner.active)
            done = k + 1
            stalled = None if watch is None else watch.update(done, out.positions)
            if stalled is not None:
                status = stalled
                break
    except KeyboardInterrupt:
        status = {"status": "interrupted", "iterations_completed": done}
    except UserCodeError as exc:  # the user's planner raised: keep what it completed
        status = exc.status(done)
    if bar is not None:
        bar.update(done)
    return record.as_dict(planner.slots, done), planner, status, None, {}
