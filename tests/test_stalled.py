"""The `stalled` status: a run that makes no progress for `mission.stall_time`
ends early, in both models, with the window, the place and the agents; a run
that progresses slowly, or is done, does not; the key validates."""

import numpy as np
import pytest
from bad_inputs import Case, run_case
from cli_helper import cli

import swarm_mj
from swarm_mj.planning.formations import desired_distances, pattern_offsets
from swarm_mj.scenario import from_dict, read_toml
from swarm_mj.sim import metrics
from swarm_mj.sim.stall import PROGRESS_DISTANCE, REFORMED

# A goal behind a wall 30 m wide: the leader, which knows only the goal, flies
# straight at it and is held at the wall's face (x = -1 m) for good.
WALLED = """
name = "walled-goal"
iterations = {iterations}
seed = {seed}
[swarm]
agents = {agents}
formation = "square"
spacing = 2.0
comm_range = 6.0
start = "random"
start_box = [[-8.0, -3.0, 1.0], [-5.0, 3.0, 3.0]]
[mission]
kind = "goal"
goal = [10.0, 0.0, 2.0]
speed = 1.0
stall_time = {stall_time}
[planner]
dt = 0.1
max_speed = 1.5
[[obstacles]]
kind = "box"
name = "wall"
center = [0.0, 0.0, 2.5]
size = [2.0, 30.0, 5.0]
"""
WALL_FACE = -1.0  # m, x of the wall's near face


def walled(tmp_path, *, iterations=300, stall_time=5.0, seed=0, agents=4):
    path = tmp_path / f"walled-{seed}-{agents}-{stall_time:g}.toml"
    text = WALLED.format(iterations=iterations, stall_time=stall_time, seed=seed, agents=agents)
    path.write_text(text)
    return path


def leader_goal_distance(result) -> np.ndarray:
    """(K + 1,) m: after k iterations, the leader's (of iteration k - 1) distance to the goal."""
    t = result.trajectory
    lead = np.r_[t["leader"][0], t["leader"]]
    pos = t["positions"][np.arange(lead.size), lead]
    return np.linalg.norm(pos - np.asarray(result.scenario.mission.goal), axis=1)


def check_stalled_at_the_wall(result):
    m, t, s = result.metrics, result.trajectory, result.scenario
    window = round(s.mission.stall_time / s.planner.dt)
    assert m["status"] == "stalled", m["status"]
    done = m["iterations_completed"]
    assert m["stalled_at"] == done < s.iterations
    assert t["positions"].shape[0] == done + 1  # the record ends where the run stopped
    assert m["stalled_at"] - m["last_progress"] == window
    assert m["time_s"] == pytest.approx(done * s.planner.dt)
    # Nothing progressed over the window: the leader got no nearer the goal by
    # the tolerance than its best at the last progress (at most its nearest
    # before: a gain in shape restarts the clock, not the leader's best), and
    # it is at the wall.
    d = leader_goal_distance(result)
    best = d[: m["last_progress"] + 1].min()
    assert d[m["last_progress"] : done + 1].min() >= best - PROGRESS_DISTANCE
    leader = int(t["leader"][-1])
    assert WALL_FACE - 1.0 < t["positions"][-1, leader, 0] < WALL_FACE
    assert d[-1] > 10.0
    # The place is the swarm's centroid, in front of the wall; the leader, away
    # from its goal, is among the agents held.
    centroid = t["positions"][-1][t["active"][-1]].mean(axis=0)
    np.testing.assert_allclose(m["place"], centroid, rtol=0, atol=1e-12)
    assert m["place"][0] < WALL_FACE
    assert leader in m["stalled_agents"]
    assert set(m["stalled_agents"]) <= set(range(s.agents))
    # Scored on the iterations flown, as an interrupted run.
    assert len(m["formation_error"]) == done + 1
    assert m["sim_time_s"] == pytest.approx(m["time_s"])
    assert not m["goal_reached"]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_swarm_held_by_a_wall_stalls_in_the_ideal_model(tmp_path, seed):
    # Seed 1's file creeps along the wall's face (the leader 0.1 m nearer the
    # goal over 200 iterations) before it stalls, at iteration 329.
    r = swarm_mj.simulate(walled(tmp_path, seed=seed, iterations=450), "ideal")
    check_stalled_at_the_wall(r)


@pytest.mark.parametrize("controller", ["lqr", "pid"])
def test_a_swarm_held_by_a_wall_stalls_in_the_physical_model(tmp_path, controller):
    r = swarm_mj.simulate(walled(tmp_path, iterations=250), "physical", controller=controller)
    check_stalled_at_the_wall(r)


@pytest.mark.parametrize("agents", [2, 6, 9])
def test_any_swarm_size_stalls_at_the_wall(tmp_path, agents):
    check_stalled_at_the_wall(swarm_mj.simulate(walled(tmp_path, agents=agents), "ideal"))


def test_turning_the_check_off_flies_every_iteration_and_changes_nothing_before(tmp_path):
    stalled = swarm_mj.simulate(walled(tmp_path), "ideal")
    free = swarm_mj.simulate(walled(tmp_path, stall_time=0), "ideal")
    assert free.metrics["status"] == "ok"
    assert free.metrics["iterations_completed"] == free.scenario.iterations
    k = stalled.metrics["stalled_at"]
    # The watch only reads: the stalled run is the free one cut at k.
    assert np.array_equal(stalled.trajectory["positions"], free.trajectory["positions"][: k + 1])


def test_a_longer_stall_time_waits_longer(tmp_path):
    short = swarm_mj.simulate(walled(tmp_path, stall_time=3.0), "ideal").metrics
    long = swarm_mj.simulate(walled(tmp_path, stall_time=8.0), "ideal").metrics
    assert short["status"] == long["status"] == "stalled"
    assert long["stalled_at"] - long["last_progress"] == 80
    assert short["stalled_at"] - short["last_progress"] == 30
    assert long["stalled_at"] > short["stalled_at"]


def creeping(speed: float, stall_time: float, iterations: int):
    """A square already formed whose leader creeps to a goal 10 m away at `speed`."""
    slots = pattern_offsets("square", 4, 2.0)
    start = slots - slots[0] + [0.0, 0.0, 2.0]
    raw = {
        "name": "creep",
        "iterations": iterations,
        "swarm": {"agents": 4, "formation": "square", "spacing": 2.0, "start": start.tolist()},
        "mission": {"kind": "goal", "goal": [10.0, 0.0, 2.0], "speed": speed},
        "planner": {"dt": 0.1},
    }
    raw["mission"]["stall_time"] = stall_time
    return swarm_mj.simulate(from_dict(raw), "ideal")


@pytest.mark.parametrize("factor", [1.5, 2.0, 4.0])
@pytest.mark.parametrize("stall_time", [2.0, 5.0])
def test_slow_steady_progress_does_not_stall(factor, stall_time):
    # Faster than PROGRESS_DISTANCE per stall_time: progress in every window.
    speed = factor * PROGRESS_DISTANCE / stall_time
    m = creeping(speed, stall_time, iterations=round(6 * stall_time / 0.1)).metrics
    assert m["status"] == "ok", m
    assert m["iterations_completed"] == m["iterations"]


@pytest.mark.parametrize("factor", [0.25, 0.5, 0.8])
def test_progress_slower_than_the_tolerance_is_a_stall(factor):
    stall_time = 5.0
    speed = factor * PROGRESS_DISTANCE / stall_time
    m = creeping(speed, stall_time, iterations=300).metrics
    # The first iteration is progress (there is no earlier value); the leader
    # then gains less than the tolerance over the window.
    assert m["status"] == "stalled"
    assert (m["last_progress"], m["stalled_at"]) == (1, 51)
    assert m["stalled_agents"] == [0]  # the formation holds: only the leader is off


@pytest.mark.parametrize(
    "model, controller", [("ideal", "lqr"), ("physical", "lqr"), ("physical", "pid")]
)
@pytest.mark.parametrize("name", ["formation-square", "corridor"])
def test_a_run_that_is_done_never_stalls(name, model, controller):
    # Formed (and at the goal) long before the end: two seconds without
    # progress are no stall while it is done. (Before that, as the corridor's
    # agents leave the file one by one past the gap, its shape can worsen for
    # a second: physical, LQR, iterations 199-209.)
    iterations = 600 if name == "corridor" else 300
    over = {"iterations": iterations, "mission.stall_time": 2.0}
    m = swarm_mj.simulate(name, model, controller=controller, overrides=over).metrics
    assert m["status"] == "ok" and m["iterations_completed"] == iterations
    assert m["formation_error_final"] < REFORMED and m["goal_reached"]


def test_an_aggregated_swarm_never_stalls():
    over = {"iterations": 400, "mission.stall_time": 1.0}
    m = swarm_mj.simulate("aggregation", "ideal", overrides=over).metrics
    assert m["status"] == "ok" and m["goal_reached"]


def test_the_builtins_default_to_twenty_seconds():
    for name in swarm_mj.builtin_scenarios():
        s = swarm_mj.load_scenario(name)
        want = None if s.mission.kind == "tracking" else 20.0
        assert s.to_dict()["mission"]["stall_time"] == want


# ------------------------------------------------------------------ the measures


@pytest.mark.parametrize("seed", range(10))
def test_slot_residuals_vanish_exactly_for_the_pattern_moved_turned_or_mirrored(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 20))
    slots = pattern_offsets(["square", "triangle", "v", "polygon"][seed % 4], n, 1.5)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # orthogonal: a rotation or a mirror
    x = slots @ q + rng.normal(size=3) * 10
    active = np.ones(n, bool)
    assert metrics.slot_residuals(x, slots, active).max() < 1e-9
    # One agent moved by r: its residual is positive, none exceeds r.
    r = 0.3
    moved = x.copy()
    i = int(rng.integers(n))
    moved[i] += r * rng.normal(size=3) / np.sqrt(3)
    res = metrics.slot_residuals(moved, slots, active)
    assert res[i] > 0 and res.max() <= np.linalg.norm(moved[i] - x[i]) + 1e-12
    # A lost agent is ignored: the others alone are the pattern again.
    active[i] = False
    res = metrics.slot_residuals(moved, slots, active)
    assert res[i] == 0 and res.max() < 1e-9


@pytest.mark.parametrize("seed", range(10))
def test_the_agents_shares_average_to_the_formation_error(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 16))
    slots = pattern_offsets("grid", n, 1.0)
    desired = desired_distances(slots)
    x = slots + 0.2 * rng.normal(size=(n, 3))
    active = rng.random(n) < 0.8
    active[:2] = True
    shares = metrics.agent_formation_errors(x, desired, active)
    error = metrics.formation_error(x[None], desired, active[None])[0]
    assert shares[active].mean() == pytest.approx(error, rel=1e-12)
    assert np.all(shares[~active] == 0)


# ------------------------------------------------------------------ the CLI


def test_run_prints_the_window_the_agents_and_the_place(tmp_path):
    path = walled(tmp_path)
    out = cli("run", str(path), "--out", str(tmp_path / "out"))
    assert out.returncode == 0, out.stderr
    line = next(x for x in out.stdout.splitlines() if x.strip().startswith("status"))
    m = swarm_mj.Result.load(tmp_path / "out").metrics
    assert m["status"] == "stalled"
    assert f"no progress from iteration {m['last_progress']} to {m['stalled_at']}" in line
    assert "agents " + ", ".join(str(a) for a in m["stalled_agents"]) in line
    assert "swarm centroid at ({:.2f}, {:.2f}, {:.2f}) m".format(*m["place"]) in line


def _bad(tmp_path, id_, body, *words):
    case = Case(id_, id_, ("run", "s.toml", "--out", "out"), ("s.toml", *words), {"s.toml": body})
    status, out, err, unchanged = run_case(case, tmp_path)
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and "Traceback" not in err and unchanged, err
    for word in case.words:
        assert word in lines[0], lines[0]


@pytest.mark.parametrize(
    "value, words",
    [
        ("-1.0", ("must be >= 0",)),
        ('"long"', ("expected a number",)),
        ("nan", ("must be finite",)),
        ("0.05", ("shorter than one planner iteration", "planner.dt = 0.1")),
    ],
)
def test_a_bad_stall_time_is_one_line_naming_the_key(tmp_path, value, words):
    body = WALLED.format(iterations=10, stall_time=value, seed=0, agents=4)
    _bad(tmp_path, "stall", body, "mission.stall_time", *words)


def test_a_tracking_mission_takes_no_stall_time(tmp_path):
    raw = read_toml(swarm_mj.scenario.resolve_path("tracking-linear"))
    assert raw["mission"]["kind"] == "tracking"
    body = (swarm_mj.scenario.resolve_path("tracking-linear")).read_text()
    body = body.replace("[mission]\n", "[mission]\nstall_time = 5.0\n", 1)
    _bad(tmp_path, "tracking", body, "mission.stall_time", "only used with")
