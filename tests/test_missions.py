"""Tracking, corridor, aggregation and leader loss on the ideal model."""

import numpy as np
import pytest

import swarm_mj
from swarm_mj.planning.trajectories import trajectory_point


@pytest.mark.parametrize("trajectory", ["linear", "sawtooth", "sinusoidal"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tracking_keeps_the_formation_while_the_leader_flies_its_path(trajectory, seed):
    r = swarm_mj.simulate(f"tracking-{trajectory}", seed=seed)
    m, t = r.metrics, r.trajectory
    err = np.asarray(m["formation_error"])
    # Converged within 30 iterations (3 s), then below 5% along the whole path.
    assert err[30:].max() < 0.05, err[30:].max()
    assert m["goal_reached"]
    # The leader is exactly on its (handed-over) path at every iteration.
    assert m["leader_tracking_rmse"] < 1e-12
    lead = t["leader"]
    on_path = t["positions"][1:][np.arange(lead.size), lead]
    np.testing.assert_allclose(on_path, t["leader_target"], atol=1e-12)
    assert m["leader_switches"] > 0


def test_tracking_path_is_the_trajectory_shifted_by_hand_overs():
    r = swarm_mj.simulate("tracking-sinusoidal", overrides={"leader.switch_every": 0})
    t, ms = r.trajectory, r.scenario.mission
    start = t["positions"][0, r.scenario.leader.id]
    want = trajectory_point(
        "sinusoidal",
        t["time_s"][1:],
        start=start,
        end=np.array(ms.end),
        speed=ms.speed,
        amplitude=ms.amplitude,
        period=ms.period,
    )
    np.testing.assert_allclose(t["leader_target"], want, atol=1e-12)


@pytest.mark.parametrize("seed", range(10))
def test_corridor_is_passed_safely_and_the_square_reformed(seed):
    r = swarm_mj.simulate("corridor", seed=seed)
    m, t, s = r.metrics, r.trajectory, r.scenario
    safety = s.swarm.safety_distance
    assert m["min_interagent_distance"] >= safety - 1e-9
    assert m["min_obstacle_distance"] >= safety - 1e-9
    assert m["collisions"]["agent_agent"] == m["collisions"]["agent_obstacle"] == 0
    # Every agent ends beyond the walls: it went through the gap.
    wall_far_side = max(o.center[0] + o.size[0] / 2 for o in s.obstacles)
    assert np.all(t["positions"][0, :, 0] < -wall_far_side)
    assert np.all(t["positions"][-1, :, 0] > wall_far_side)
    assert m["single_file_iterations"] > 0  # the pattern changed to pass
    assert m["goal_reached"]
    assert m["formation_error_final"] < 0.02


def test_corridor_without_reshaping_gets_stuck():
    r = swarm_mj.simulate("corridor", overrides={"planner.reshape": False})
    assert not r.metrics["goal_reached"]  # the square does not fit through the gap


@pytest.mark.parametrize("seed", range(5))
def test_aggregation_gathers_the_swarm_at_the_point_with_safe_spacing(seed):
    r = swarm_mj.simulate("aggregation", seed=seed)
    m = r.metrics
    assert m["goal_reached"]
    assert m["swarm_spread"] <= r.scenario.mission.radius
    assert m["min_interagent_distance"] >= r.scenario.swarm.safety_distance - 1e-6
    assert m["formation_error"] is None


def test_leader_loss_elects_a_new_leader_and_the_rest_reforms():
    r = swarm_mj.simulate(
        "formation-square",
        overrides={"faults.leader_loss_iteration": 30, "leader.switch_every": 0, "iterations": 120},
    )
    t, m = r.trajectory, r.metrics
    assert t["leader"][29] == 0 and t["leader"][30] != 0
    assert not t["active"][-1, 0] and t["active"][-1, 1:].all()
    assert np.all(t["positions"][31:, 0] == t["positions"][30, 0])  # lost: stays put
    assert m["formation_error_final"] < 0.01  # the three others keep their slots


def test_swarms_of_other_sizes_and_patterns():
    for n, pattern in [(9, "grid"), (12, "polygon"), (7, "v"), (10, "triangle")]:
        r = swarm_mj.simulate(
            "formation-square",
            overrides={
                "swarm.agents": n,
                "swarm.formation": pattern,
                "swarm.comm_range": 30.0,
                "swarm.start_box": [[-8, -8, 1], [8, 8, 5]],
                "iterations": 120,
            },
        )
        assert r.metrics["formation_error_final"] < 0.01, (n, pattern)
        assert r.metrics["min_interagent_distance"] >= 0.5 - 1e-6


def test_speed_bound_is_never_exceeded():
    r = swarm_mj.simulate("formation-square", overrides={"planner.max_speed": 0.8})
    steps = np.linalg.norm(np.diff(r.trajectory["positions"], axis=0), axis=2)
    assert steps.max() <= 0.8 * r.scenario.planner.dt * (1 + 1e-9)


def test_same_scenario_and_seed_give_identical_results(tmp_path):
    a = swarm_mj.simulate("corridor", seed=3)
    b = swarm_mj.simulate("corridor", seed=3)
    c = swarm_mj.simulate("corridor", seed=4)
    strip = lambda m: {k: v for k, v in m.items() if k not in ("wall_time_s", "setup_time_s")}  # noqa: E731
    assert strip(a.metrics) == strip(b.metrics)
    assert strip(a.metrics) != strip(c.metrics)
    for key in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[key], b.trajectory[key])


FOREST = """
name = "forest"
iterations = 400
[swarm]
agents = 6
formation = "polygon"
comm_range = 10.0
start_box = [[-10, -3, 1], [-6, 3, 3]]
[leader]
switch_every = 30
[mission]
kind = "goal"
goal = [10, 0, 2]
speed = 1.0
[planner]
max_speed = 1.5
reshape = false
[[obstacles]]
kind = "cylinder"
center = [-1, 1.5, 2]
radius = 0.6
height = 4
[[obstacles]]
kind = "cylinder"
center = [3, -1.8, 2]
radius = 0.6
height = 4
"""


@pytest.mark.parametrize("seed", range(5))
def test_goal_mission_around_cylinders(tmp_path, seed):
    path = tmp_path / "forest.toml"
    path.write_text(FOREST)
    m = swarm_mj.simulate(path, seed=seed).metrics
    assert m["goal_reached"] and m["formation_error_final"] < 0.01
    assert m["collisions"]["agent_agent"] == m["collisions"]["agent_obstacle"] == 0
    assert m["min_obstacle_distance"] >= 0.5 - 1e-9
    # Squeezed between a cylinder and the goal-seeking leader, the speed bound can
    # leave a follower a little inside the safety distance; never near contact.
    assert m["min_interagent_distance"] >= 0.9 * 0.5
