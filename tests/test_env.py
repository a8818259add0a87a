"""The RL environments (swarm_mj/env): PettingZoo's and Gymnasium's own API
checkers, a policy that calls the built-in consensus method reproducing
`simulate`, and the observations, rewards, terminations and bounds of
docs/rl.md."""

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from pettingzoo.test.seed_test import parallel_seed_test

import swarm_mj
from swarm_mj.env import ENV_ID, MOVES, REWARD_WEIGHTS, parallel_env
from swarm_mj.env.task import builtin_policy
from swarm_mj.scenario import ScenarioError
from swarm_mj.sim.metrics import agent_formation_errors

SCENARIOS = ["formation-square", "tracking-sinusoidal", "corridor"]
SHORT = {"iterations": 25}
# Metrics that are not the run's outcome (timings, where it ran, what it was named).
NOT_OUTCOMES = {"wall_time_s", "setup_time_s", "versions", "method", "resolved_scenario"}


# ------------------------------------------------------------------ the libraries' checkers


@pytest.mark.parametrize("model", ["ideal", "physical"])
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_pettingzoo_parallel_api_test_passes(scenario, model):
    env = parallel_env(scenario, model, overrides=SHORT)
    parallel_api_test(env, num_cycles=40)
    env.close()


@pytest.mark.parametrize("action", ["velocity", "discrete"])
def test_pettingzoo_api_test_passes_for_the_other_action_kinds(action):
    parallel_api_test(parallel_env("formation-square", overrides=SHORT, action=action), 40)


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_pettingzoo_seed_test_passes(model):
    parallel_seed_test(lambda: parallel_env("corridor", model, overrides={"iterations": 15}), 15)


@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is")
@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_gymnasium_check_env_passes_on_the_single_agent_view(model):
    # Positions and velocities are unbounded, which the checker warns of.
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ENV_ID, scenario="formation-square", model=model, overrides=SHORT)
    check_env(env.unwrapped)  # with the registered spec: its render mode is drawn too
    env.close()


def test_the_vectorised_form_steps_its_worlds_apart():
    envs = gymnasium.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="sync", scenario="formation-square", overrides=SHORT
    )
    obs, _ = envs.reset(seed=[0, 1, 2])
    assert obs.shape == (3, envs.single_observation_space.shape[0])
    assert not np.allclose(obs[0], obs[1])  # each world its own seed
    obs, reward, terminated, truncated, _ = envs.step(np.zeros((3, 12), dtype=np.float32))
    assert reward.shape == (3,) and obs.dtype == np.float32
    envs.close()


# ------------------------------------------------------------------ the same run as simulate


def _consensus_through_env(env, model):
    """Fly the env with a policy that calls the built-in consensus method: the
    actions are its waypoints' displacements. Returns the scenario as
    `simulate` flies that method."""
    env.reset()
    task = env.task
    method, flown = builtin_policy(task, "consensus")
    while env.agents:
        obs = task.planner_obs
        move = method.step(obs) - obs.positions
        env.step({a: move[int(a.split("_")[1])] for a in env.agents})
    return flown


CONSISTENCY = [
    ("formation-square", {"iterations": 60}),
    ("tracking-sinusoidal", {"iterations": 60}),
    ("aggregation", {"iterations": 60}),
    # Faults apply as in simulate: lossy links, a blackout, noisy sensing, the leader lost.
    (
        "formation-square",
        {
            "iterations": 60,
            "faults.link_drop_probability": 0.2,
            "faults.position_noise": 0.01,
            "faults.leader_loss_iteration": 30,
        },
    ),
]


@pytest.mark.parametrize("scenario,overrides", CONSISTENCY)
@pytest.mark.parametrize("seed", [1, 7])
def test_the_consensus_method_through_the_ideal_env_is_the_same_trajectory(
    scenario, overrides, seed
):
    env = parallel_env(scenario, "ideal", seed=seed, overrides=overrides)
    flown = _consensus_through_env(env, "ideal")
    ours, ref = env.task.result(), swarm_mj.simulate(flown, "ideal")
    # The actions are the waypoints less the positions, added back by the env:
    # one rounding of a position (1e-15 m), which the guard leaves as it is.
    for key in ("positions", "waypoints", "leader", "active", "links_up"):
        np.testing.assert_allclose(ours.trajectory[key], ref.trajectory[key], rtol=0, atol=1e-12)
    assert ours.metrics["status"] == ref.metrics["status"] == "ok"


@pytest.mark.parametrize("scenario,overrides", CONSISTENCY)
def test_the_consensus_method_through_the_physical_env_gives_the_same_metrics(scenario, overrides):
    env = parallel_env(scenario, "physical", seed=3, overrides=overrides)
    flown = _consensus_through_env(env, "physical")
    ours, ref = env.task.result().metrics, swarm_mj.simulate(flown, "physical").metrics
    assert ours.keys() == ref.keys()
    for key in ours.keys() - NOT_OUTCOMES:
        a, b = ours[key], ref[key]
        if isinstance(b, float):
            assert a == pytest.approx(b, rel=1e-9, abs=1e-12), key
        elif isinstance(b, list) and b and isinstance(b[0], float):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, err_msg=key)
        elif key != "warnings":
            assert a == b, key
    assert ours["status"] == "ok" and ours["far_from_reference_share"] < 0.05


# ------------------------------------------------------------------ bounds the runner keeps


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_a_policy_is_held_to_the_speed_bound_the_safety_filter_and_the_floor(model):
    """Every agent asked to dive at the swarm's centre at five times the bound."""
    env = parallel_env("formation-square", model, overrides={"iterations": 40})
    obs, _ = env.reset(seed=2)
    task = env.task
    bound, safety = task.max_step, task.scenario.swarm.safety_distance
    for _ in range(40):
        x = task.planner_obs.positions
        dive = 5.0 * bound * (x.mean(axis=0) - x + [0, 0, -3.0])
        env.step({a: dive[i] for i, a in enumerate(env.possible_agents) if a in env.agents})
    t = task.result().trajectory
    w, x = t["waypoints"], t["positions"][:-1]  # each waypoint from where it was planned
    assert np.linalg.norm(w - x, axis=2).max() <= bound * (1 + 1e-9)
    gaps = np.linalg.norm(w[:, :, None] - w[:, None, :], axis=3)
    gaps[:, np.arange(4), np.arange(4)] = np.inf
    # Unguarded, the dive would put every waypoint on the centroid. The filter
    # keeps them apart; the speed bound, applied after it, may leave a gap
    # short of the safety distance in a squeeze (planning/planner.py), and the
    # more so from the measured positions of lagging vehicles.
    assert gaps.min() > (0.5 * safety if model == "ideal" else 2 * task.run.radius)
    # The altitude floor: exact in the ideal model; a lagging vehicle below it
    # is sent back up (within the speed bound), never further down.
    floor = task.run.planner.min_altitude
    assert np.all(w[..., 2] >= np.minimum(floor, x[..., 2]) - 1e-12)
    if model == "ideal":
        assert w[..., 2].min() >= floor - 1e-12
    assert task.result().metrics["collisions"]["agent_agent"] == 0


def test_a_policy_sets_no_step_beyond_the_speed_bound_whatever_its_action_kind():
    for action, big in (("velocity", np.full(3, 100.0)), ("discrete", len(MOVES) - 1)):
        env = parallel_env("formation-square", overrides={"iterations": 5}, action=action)
        env.reset(seed=0)
        env.step({a: big for a in env.agents})
        t = env.task.result().trajectory
        step = np.linalg.norm(t["waypoints"][0] - t["positions"][0], axis=1)
        assert step.max() <= env.task.max_step * (1 + 1e-9)


# ------------------------------------------------------------------ terminations

WALL = """
name = "unknown-wall"
iterations = 60
[swarm]
agents = 4
comm_range = 8.0
start = [[0.0, 0.0, 2.0], [0.0, 2.0, 2.0], [-2.0, 0.0, 2.0], [-2.0, 2.0, 2.0]]
[mission]
kind = "formation"
[[obstacles]]
kind = "box"
center = [2.0, 0.0, 2.0]
size = [0.2, 1.0, 4.0]
known = false   # the agents do not see it: they fly into it
"""


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_a_collision_ends_the_episode_of_that_agent_and_it_leaves_the_swarm(tmp_path, model):
    path = tmp_path / "wall.toml"
    path.write_text(WALL)
    env = parallel_env(str(path), model)
    env.reset()
    ahead = np.array([1.5, 0.0, 0.0])  # m/s: uav_0 alone flies at the wall
    ended = None
    for k in range(60):
        actions = {a: (ahead * 0.1 if a == "uav_0" else np.zeros(3)) for a in env.agents}
        _, rewards, terminations, truncations, infos = env.step(actions)
        if terminations["uav_0"]:
            ended = k
            break
    assert ended is not None and infos["uav_0"]["collided"] and rewards["uav_0"] <= -10.0
    assert not any(terminations[a] for a in ("uav_1", "uav_2", "uav_3"))
    assert env.agents == ["uav_1", "uav_2", "uav_3"]
    assert not env.task.run.planner.active[0]  # lost to the swarm, as a lost vehicle is
    env.step({a: np.zeros(3) for a in env.agents})  # the others fly on


def test_terminate_all_ends_every_agent_at_the_first_collision(tmp_path):
    path = tmp_path / "wall.toml"
    path.write_text(WALL)
    env = parallel_env(str(path), terminate="all")
    env.reset()
    for _ in range(60):
        actions = {
            a: np.array([0.15, 0.0, 0.0]) if a == "uav_0" else np.zeros(3) for a in env.agents
        }
        _, _, terminations, _, _ = env.step(actions)
        if any(terminations.values()):
            break
    assert all(terminations.values()) and env.agents == []


def test_the_episode_is_truncated_at_the_scenarios_iterations():
    env = parallel_env("formation-square", overrides={"iterations": 7})
    env.reset()
    for k in range(7):
        _, _, terminations, truncations, _ = env.step({a: np.zeros(3) for a in env.agents})
        assert all(truncations.values()) == (k == 6) and not any(terminations.values())
    assert env.agents == []
    with pytest.raises(RuntimeError, match="over"):
        env.task.step(np.zeros((4, 3)))


# ------------------------------------------------------------------ observations and rewards


def test_the_local_observation_is_what_docs_rl_md_says():
    env = parallel_env("formation-square", neighbours=5, obstacles=0)
    obs, _ = env.reset(seed=4)
    task, po = env.task, env.task.planner_obs
    assert obs["uav_0"].shape == (13 + 7 * 5,) and obs["uav_0"].dtype == np.float32
    x, lead = po.positions, po.leader
    for i, a in enumerate(env.possible_agents):
        o = obs[a].astype(float)
        np.testing.assert_allclose(o[:3], x[i], atol=1e-6)
        assert o[6] == (1.0 if i == lead else 0.0)
        np.testing.assert_allclose(o[7:10], po.leader_target - x[i], atol=1e-6)
        place = po.leader_target + po.slots[i] - po.slots[lead]
        np.testing.assert_allclose(o[10:13], place - x[i], atol=1e-6)
        # Neighbours: the linked ones, nearest first, then padding (4 agents: 3 at most).
        linked = {int(j) for pair in po.links for j in pair if i in pair} - {i}
        near = sorted(linked, key=lambda j: np.linalg.norm(x[j] - x[i]))
        block = o[13:].reshape(5, 7)
        assert block[:, 6].tolist() == [1.0] * len(near) + [0.0] * (5 - len(near))
        for s, j in enumerate(near):
            np.testing.assert_allclose(block[s, :3], x[j] - x[i], atol=1e-6)
        assert not block[len(near) :].any()
    assert task.state().shape == env.state_space.shape
    assert env.state_space.contains(env.state())


def test_obstacles_are_seen_within_the_horizon_nearest_first():
    env = parallel_env("corridor", obstacles=3, horizon=4.0)
    obs, _ = env.reset(seed=0)
    po, k = env.task.planner_obs, env.task.options.neighbours
    for i, a in enumerate(env.possible_agents):
        view = obs[a][13 + 7 * k :].astype(float).reshape(3, 5)
        seen = view[:, 4] == 1.0
        assert np.all(np.diff(view[seen, 3]) >= -1e-6)  # nearest first
        assert np.all(view[seen, 3] <= 4.0) and np.all(view[~seen, 3] == 4.0)
        d = np.sort(po.obstacle_distance[i])
        np.testing.assert_allclose(view[seen, 3], d[: seen.sum()], atol=1e-5)
        np.testing.assert_allclose(
            np.linalg.norm(view[seen, :3], axis=1), np.abs(view[seen, 3]), atol=1e-5
        )


def test_the_rewards_are_their_components_in_closed_form():
    """Agents started in their slots around the leader's held point: no
    formation error, no shortfall; each step taken costs (|step| / max_step)^2
    of effort, and an agent that steps straight to its place at the bound
    makes a progress of 1."""
    env = parallel_env(
        "formation-square",
        overrides={
            "swarm.start": [[0.0, 0.0, 2.0], [2.0, 0.0, 2.0], [0.0, 2.0, 2.0], [2.0, 2.0, 2.0]],
            "leader.switch_every": 0,
        },
    )
    env.reset()
    task = env.task
    _, rewards, _, _, infos = env.step({a: np.zeros(3) for a in env.agents})
    for a in env.possible_agents:
        assert infos[a]["formation"] == pytest.approx(0.0, abs=1e-12)
        assert infos[a]["clearance"] == 0.0 and infos[a]["effort"] == 0.0
        assert infos[a]["collision"] == 0.0 and rewards[a] == pytest.approx(0.0, abs=1e-9)
    # uav_1 is moved off its place by 3 steps, then flies back at the bound.
    bound = task.max_step
    env.step({a: (np.array([0, bound, 0]) if a == "uav_1" else np.zeros(3)) for a in env.agents})
    _, _, _, _, infos = env.step({a: np.zeros(3) for a in env.agents})
    back = np.array([0.0, -bound, 0.0])
    _, rewards, _, _, infos = env.step(
        {a: (back if a == "uav_1" else np.zeros(3)) for a in env.agents}
    )
    i = infos["uav_1"]
    assert i["progress"] == pytest.approx(1.0, rel=1e-9)
    assert i["effort"] == pytest.approx(-1.0, rel=1e-9)
    x = task.run.position
    share = agent_formation_errors(x, task.run.planner.desired, task.run.planner.active)[1]
    assert i["formation"] == pytest.approx(-share, rel=1e-12)
    w = dict(REWARD_WEIGHTS)
    total = sum(w[c] * i[c] for c in REWARD_WEIGHTS)
    assert rewards["uav_1"] == pytest.approx(total, rel=1e-12)


def test_reward_weights_come_from_the_options():
    env = parallel_env("formation-square", reward={"formation": 0.0, "effort": 1.0})
    env.reset(seed=1)
    _, rewards, _, _, infos = env.step({a: np.full(3, 0.05) for a in env.agents})
    for a in env.agents:
        i = infos[a]
        expect = 10 * i["collision"] + i["clearance"] + i["progress"] + i["effort"]
        assert rewards[a] == pytest.approx(expect, rel=1e-12)


# ------------------------------------------------------------------ seeding, render, errors


def test_episodes_are_reproducible_from_their_seeds():
    a, b = parallel_env("formation-square"), parallel_env("formation-square")
    oa, _ = a.reset()
    ob, _ = b.reset()
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)  # the scenario's own seed first
    np.testing.assert_array_equal(
        a.task.start, swarm_mj.simulate("formation-square").trajectory["positions"][0]
    )
    a.reset(seed=5)
    b.reset(seed=5)
    oa, _ = a.reset()  # an unseeded reset draws the next seed from the last one's sequence
    ob, _ = b.reset()
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)
    assert not np.array_equal(a.task.start, parallel_env("formation-square").task.base.swarm.start)


def test_rgb_array_renders_the_swarm():
    env = parallel_env("formation-square", render_mode="rgb_array", overrides=SHORT)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8 and frame.std() > 5
    env.step({a: np.zeros(3) for a in env.agents})
    assert env.render().shape == frame.shape
    env.close()
    assert parallel_env("formation-square").render() is None


@pytest.mark.parametrize(
    "options,field",
    [
        ({"action": "jump"}, "action"),
        ({"terminate": "some"}, "terminate"),
        ({"neighbours": -1}, "neighbours"),
        ({"horizon": 0}, "horizon"),
        ({"reward": {"speed": 1.0}}, "reward.speed"),
    ],
)
def test_a_bad_option_is_one_line_naming_it(options, field):
    with pytest.raises(ScenarioError, match=rf"^{field}: ") as info:
        parallel_env("formation-square", **options)
    assert "\n" not in str(info.value)


def test_bad_actions_are_refused_with_the_reason():
    env = parallel_env("formation-square")
    env.reset()
    with pytest.raises(ValueError, match="no action for uav_3"):
        env.step({a: np.zeros(3) for a in env.agents[:3]})
    with pytest.raises(ValueError, match="NaN"):
        env.task.step(np.full((4, 3), np.nan))
    with pytest.raises(ValueError, match="shape"):
        env.task.step(np.zeros((4, 2)))
