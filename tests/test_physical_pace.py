"""Issue 16, item 3: the physical swarm reaches the goal and re-forms about as
fast as the ideal one. The single file through an obstacle field dissolved
only once the leader was parked on its target, tested on its measured
position to 1e-6 m: a vehicle never gets there on time (the LQR's error halves
every 2.5 s), so the file waited at the goal until the stall watch ended the
run. Arrival is now tested on the leader's waypoint (`Observation.waypoints`)."""

from pathlib import Path

import numpy as np
import pytest

import swarm_mj
from swarm_mj.scenario import load_scenario
from swarm_mj.sim import metrics
from swarm_mj.sim.planners import new_planner
from swarm_mj.sim.simulate import vehicle_radius
from swarm_mj.sim.start import initial_positions
from swarm_mj.sim.streams import STREAM_START, random_streams

EXAMPLE = str(Path(__file__).resolve().parents[1] / "examples" / "obstacle-fields.toml")
PACE = 1.3  # the bound: physical iterations to the goal / the ideal's


# A vehicle's residual error once its waypoint stops: it halves every 25
# iterations (measured: the leader's distance to its target at the goal,
# seed 1, 6 agents, LQR: 9.1e-4 m at iteration 350, 4.7e-4 at 375, 2.4e-4 at
# 400). TRAIL: the residual per metre of waypoint step, 1 cm at 5 cm steps.
SETTLE = 0.5 ** (1 / 25)
TRAIL = 0.2 * (1 - SETTLE)


def _convergence(scenario, *, lagging: bool) -> int | None:
    """The formation's convergence iteration with agents that reach their
    waypoints (the ideal integrator) or, `lagging`, trail them by a residual
    that builds up with their steps and settles at SETTLE per iteration once
    they stop: near the waypoint, never on it (as a vehicle)."""
    streams = random_streams(scenario.seed)
    x = initial_positions(scenario, streams[STREAM_START], vehicle_radius(scenario))
    planner = new_planner(scenario, x, streams)
    positions, residual, last = [x], np.zeros_like(x), x
    for _ in range(scenario.iterations):
        waypoint = planner.step(x).positions
        if lagging:
            residual = SETTLE * residual + TRAIL * (waypoint - last)
        x, last = waypoint - residual, waypoint
        positions.append(x)
    active = np.ones((len(positions), scenario.agents), bool)
    error = metrics.formation_error(np.array(positions), planner.desired, active)
    return metrics.convergence_iteration(error)


def test_a_lagging_swarm_leaves_the_file_at_the_goal_about_as_soon_as_an_ideal_one(seed=0):
    """Without physics: the planner fed positions that trail their waypoints
    re-forms at the goal within PACE of the ideal integrator's iterations
    (before, the file waited for the leader's residual to fall below 1e-6 m).
    Without the lag the loop is the ideal model: the same iteration. (Seed 0:
    402 ideal, 475 lagging; 796 before.)"""
    scenario = load_scenario(EXAMPLE, {"swarm.agents": 4}).replace(seed=seed)
    ideal = _convergence(scenario, lagging=False)
    assert ideal == swarm_mj.simulate(scenario).metrics["convergence_iteration"]
    lagging = _convergence(scenario, lagging=True)
    assert lagging is not None and lagging <= PACE * ideal, (lagging, ideal)


@pytest.mark.parametrize("seed", [1, 3])
def test_the_physical_swarm_reaches_the_goal_within_the_pace_of_the_ideal(seed):
    """The example's fields, 4 agents, LQR: goal reached and re-formed, at
    most PACE times the ideal model's iterations (1.03-1.11 over seeds 0-9;
    before, every seed stalled in single file at the goal)."""
    runs = {
        model: swarm_mj.simulate(EXAMPLE, model, seed=seed, overrides={"swarm.agents": 4}).metrics
        for model in ("ideal", "physical")
    }
    for m in runs.values():
        assert m["status"] == "ok" and m["goal_reached"] and m["formation_error_final"] < 0.01
    ideal, physical = (runs[k]["convergence_iteration"] for k in ("ideal", "physical"))
    assert physical <= PACE * ideal, (physical, ideal)
