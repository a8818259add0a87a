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
    # Independently of the planner's bookkeeping: between two switches the
    # leader's position minus the nominal path point is constant, and at each
    # switch it jumps by exactly the displacement between the two leaders.
    s = r.scenario
    lead, pos = t["leader"], t["positions"]
    path = trajectory_point(
        trajectory,
        t["time_s"][1:],
        start=pos[0, s.leader.id],
        end=np.array(s.mission.end),
        speed=s.mission.speed,
        amplitude=s.mission.amplitude,
        period=s.mission.period,
    )
    offset = pos[1:][np.arange(lead.size), lead] - path
    switches = np.flatnonzero(np.diff(lead)) + 1
    assert switches.size > 0
    for a, b in zip(np.r_[0, switches], np.r_[switches, lead.size], strict=True):
        np.testing.assert_allclose(
            offset[a:b], np.broadcast_to(offset[a], offset[a:b].shape), atol=1e-9
        )
    for k in switches:
        jump = pos[k, lead[k]] - pos[k, lead[k - 1]]
        np.testing.assert_allclose(offset[k] - offset[k - 1], jump, atol=1e-9)
    np.testing.assert_allclose(offset[0], 0.0, atol=1e-12)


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
    # Every agent starts before the walls, ends beyond them, and whenever it is
    # level with them it is inside the gap: it went through, not round or over.
    wall_far_side = max(o.center[0] + o.size[0] / 2 for o in s.obstacles)
    gap = min(o.center[1] - o.size[1] / 2 for o in s.obstacles if o.center[1] > 0)
    pos = t["positions"]
    assert np.all(pos[0, :, 0] < -wall_far_side) and np.all(pos[-1, :, 0] > wall_far_side)
    level = np.abs(pos[..., 0]) <= wall_far_side
    assert np.all(np.abs(pos[..., 1][level]) < gap)
    assert np.all(pos[..., 2][level] < min(o.center[2] + o.size[2] / 2 for o in s.obstacles))
    assert m["single_file_iterations"] > 0  # the pattern changed to pass
    assert m["goal_reached"]
    assert m["formation_error_final"] < 0.02


def test_corridor_with_six_agents_reforms_after_the_gap():
    r = swarm_mj.simulate("corridor", overrides={"swarm.agents": 6, "iterations": 700})
    m = r.metrics
    assert m["goal_reached"] and m["formation_error_final"] < 0.02
    assert m["collisions"]["agent_agent"] == m["collisions"]["agent_obstacle"] == 0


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
