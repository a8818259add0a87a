"""The `stalled` status: a run that makes no progress for `mission.stall_time`
ends early, in both models, with the window, the place and the agents; a run
that progresses slowly, or is done, does not; the key validates."""

import numpy as np
import pytest
from bad_inputs import Case, run_case
from cli_helper import cli

import swarm_mj
from swarm_mj.planning.formations import desired_distances, pattern_offsets
from swarm_mj.planning.obstacles import ObstacleSet, gaps, signed_distances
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
    # What holds it: the wall, no gap; the warning names the planned route.
    assert m["held_by"] == ["wall"] and "narrow_gap" not in m
    assert any(
        "held by obstacle wall" in w and 'planner.route = "planned"' in w for w in m["warnings"]
    )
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


@pytest.mark.parametrize("n", [2, 4, 9, 33])
def test_slot_residuals_of_many_swarms_at_once_are_each_swarm_s_own_bits(n):
    # A block of worlds fits all its swarms in one call: each is what it is
    # alone, bit for bit, and the fit is scipy's orthogonal Procrustes (other code).
    from scipy.linalg import orthogonal_procrustes

    rng = np.random.default_rng(n)
    k = 7
    slots = pattern_offsets("square", n, 1.5)
    x = slots + rng.normal(scale=0.3, size=(k, n, 3)) + rng.normal(scale=5.0, size=(k, 1, 3))
    active = rng.random((k, n)) < 0.8
    active[0] = True
    active[1] = False
    active[1, 0] = True  # one agent left: nothing to fit
    together = metrics.slot_residuals(x, np.broadcast_to(slots, x.shape), active)
    for w in range(k):
        alone = metrics.slot_residuals(x[w], slots, active[w])
        assert np.array_equal(together[w], alone)
        on = active[w]
        if on.sum() < 2:
            assert not alone.any()
            continue
        a, b = slots[on] - slots[on].mean(axis=0), x[w, on] - x[w, on].mean(axis=0)
        rotation, _ = orthogonal_procrustes(a, b)
        want = np.linalg.norm(b - a @ rotation, axis=1)
        np.testing.assert_allclose(alone[on], want, rtol=0, atol=1e-12)
        assert not alone[~on].any()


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


# Two obstacles with a gap of WIDTH m along x = 0 on the way to the goal, each
# reaching 10 m to the side (the corridor's, with a gap set by the test).
GAPPED = """
name = "gapped"
iterations = 400
seed = {seed}
[swarm]
agents = 4
formation = "square"
spacing = 2.0
comm_range = 6.0
safety_distance = {safety}
start = "random"
start_box = [[-12.0, -3.0, 1.0], [-6.0, 3.0, 3.0]]
[mission]
kind = "goal"
goal = [10.0, 0.0, 2.0]
speed = 1.0
tolerance = 0.1
[planner]
dt = 0.1
max_speed = 1.5
route = "{route}"
{obstacles}
"""
WIDTH = 1.6
BOXES = f"""
[[obstacles]]
kind = "box"
name = "south"
center = [0.0, {-(5 + WIDTH / 2)}, 2.5]
size = [2.0, 10.0, 5.0]
[[obstacles]]
kind = "box"
center = [0.0, {5 + WIDTH / 2}, 2.5]
size = [2.0, 10.0, 5.0]
"""
# A box and a cylinder: the gap between a face and a curved side.
BOX_AND_PILLAR = f"""
[[obstacles]]
kind = "cylinder"
name = "pillar"
center = [0.0, {-(6 + WIDTH / 2)}, 2.5]
radius = 6.0
height = 5.0
[[obstacles]]
kind = "box"
name = "block"
center = [0.0, {5 + WIDTH / 2}, 2.5]
size = [2.0, 10.0, 5.0]
"""


def gapped(tmp_path, obstacles, *, safety, route="direct", seed=0):
    path = tmp_path / f"gapped-{safety:g}-{route}-{seed}.toml"
    text = GAPPED.format(seed=seed, safety=safety, route=route, obstacles=obstacles)
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "obstacles, names", [(BOXES, ["south", "obstacle1"]), (BOX_AND_PILLAR, ["pillar", "block"])]
)
@pytest.mark.parametrize("seed", [0, 1])
def test_a_gap_narrower_than_twice_the_safety_distance_is_named(tmp_path, obstacles, names, seed):
    # 2 x 1 m > 1.6 m: no waypoint fits through; with 0.5 m the swarm passes.
    m = swarm_mj.simulate(gapped(tmp_path, obstacles, safety=1.0, seed=seed), "ideal").metrics
    assert m["status"] == "stalled"
    assert set(m["held_by"]) == set(names)
    assert sorted(m["narrow_gap"]["between"]) == sorted(names)
    assert m["narrow_gap"]["width_m"] == pytest.approx(WIDTH, abs=1e-9)
    (warning,) = [w for w in m["warnings"] if "gap" in w]
    assert "1.60 m gap" in warning and "twice swarm.safety_distance (2 m)" in warning
    wide = swarm_mj.simulate(gapped(tmp_path, obstacles, safety=0.5, seed=seed), "ideal").metrics
    assert wide["status"] == "ok" and wide["goal_reached"]
    assert "held_by" not in wide and not any("stalled" in w for w in wide["warnings"])


@pytest.mark.parametrize("safety, warned", [(1.0, True), (0.81, True), (0.79, False), (0.5, False)])
def test_a_run_warns_of_listed_obstacles_too_close_for_a_waypoint_between(tmp_path, safety, warned):
    # Judged on the scenario alone, before the flight: the 1.6 m gap against 2 x safety.
    s = swarm_mj.load_scenario(gapped(tmp_path, BOXES, safety=safety))
    warnings = swarm_mj.simulate(s.replace(iterations=2), "ideal").metrics["warnings"]
    named = [w for w in warnings if "between which the safety filter" in w]
    assert bool(named) == warned, named
    if named:
        assert f"({2 * safety:g} m)" in named[0] and "south and obstacle1 1.60 m" in named[0]


def test_the_gap_warning_names_the_narrowest_and_counts_the_rest(tmp_path):
    # Six posts in a row 0.3, 0.4, ..., 0.7 m apart, and two that touch (no gap).
    posts = [0.0]
    for gap in (0.3, 0.4, 0.5, 0.6, 0.7, 0.0):
        posts.append(posts[-1] + 1.0 + gap)
    obstacles = "".join(
        f'[[obstacles]]\nkind = "box"\nname = "p{i}"\ncenter = [0.0, {y}, 2.5]\n'
        "size = [1.0, 1.0, 5.0]\n"
        for i, y in enumerate(posts)
    )
    s = swarm_mj.load_scenario(gapped(tmp_path, obstacles, safety=0.5))
    (w,) = [
        w
        for w in swarm_mj.simulate(s.replace(iterations=2), "ideal").metrics["warnings"]
        if "between which" in w
    ]
    assert w.endswith("p0 and p1 0.30 m, p1 and p2 0.40 m, p2 and p3 0.50 m (and 2 more)"), w


@pytest.mark.parametrize("cell", [1.0, 1.2, 1.4])
def test_maze_blocks_that_touch_leave_no_gap_to_name(cell):
    # A maze's blocks touch; by their rounded coordinates they are 1e-15 m
    # apart. A leader held in its dead-end cell is held by blocks, not at a gap.
    import tomllib

    from swarm_mj.planning.planner import Planner, obstacle_set
    from swarm_mj.sim.stall import StallWatch

    raw = tomllib.loads(WALLED.format(iterations=10, stall_time=5.0, seed=0, agents=4))
    raw.pop("obstacles")
    grid = "#####\n#.#.#\n#####\n"
    raw["obstacle_fields"] = [
        {"kind": "maze", "origin": [-3.1, 6.3, 0.0], "grid": grid, "cell": cell}
    ]
    s = from_dict(raw)
    apart = gaps(obstacle_set(s), np.arange(len(s.all_obstacles)))
    assert np.any((apart > 0) & (apart < 1e-9))  # the rounding the check must see through
    start = np.random.default_rng(0).uniform(-1, 1, (s.agents, 3)) + [-8.0, 0.0, 1.5]
    watch = StallWatch(s, Planner(s, start, np.random.default_rng(0)))
    cell_centre = np.array([-3.1 + 1.5 * cell, 6.3 + 1.5 * cell, 1.5])  # the first open cell
    held = watch._held_by(cell_centre)
    assert len(held["held_by"]) >= 3 and "narrow_gap" not in held, held


def test_the_planned_route_the_warning_names_goes_round_the_gap(tmp_path):
    m = swarm_mj.simulate(gapped(tmp_path, BOXES, safety=1.0, route="planned"), "ideal").metrics
    assert m["status"] == "ok" and m["goal_reached"]


def test_a_vehicle_too_large_for_the_corridor_is_told_why(tmp_path):
    # A generated vehicle of radius 0.5 m: its scaled safety distance (1.33 m)
    # shuts the corridor's 1.6 m gap. The run says so rather than just stalling.
    from models.generate import random_spec, write_vehicle
    from swarm_mj.scenario import load_scenario

    vehicle = write_vehicle(random_spec(13), tmp_path)
    s = load_scenario("corridor", overrides=[f"swarm.vehicle={vehicle}"])
    assert 2 * s.swarm.safety_distance > 1.6
    m = swarm_mj.simulate(s, "ideal").metrics
    assert m["status"] == "stalled"
    assert sorted(m["narrow_gap"]["between"]) == ["wall_north", "wall_south"]
    assert m["narrow_gap"]["width_m"] == pytest.approx(1.6, abs=1e-9)
    assert any("1.60 m gap between obstacles wall_" in w for w in m["warnings"])


def test_the_gap_between_two_obstacles_is_the_least_distance_between_their_solids():
    # Against the obstacles' own signed distance (other code): the least over
    # points on one solid's surface of the distance to the other is the gap,
    # to the sampling's resolution, and never below it.
    rng = np.random.default_rng(7)
    for _ in range(40):
        boxes, cyls = rng.integers(0, 3), rng.integers(0, 3)
        obstacles = ObstacleSet(
            box_center=rng.uniform(-3, 3, (boxes, 3)),
            box_half=rng.uniform(0.2, 1.5, (boxes, 3)),
            cyl_center=rng.uniform(-3, 3, (cyls, 3)),
            cyl_radius=rng.uniform(0.2, 1.5, cyls),
            cyl_half_height=rng.uniform(0.2, 1.5, cyls),
        )
        if obstacles.count < 2:
            continue
        width = gaps(obstacles, np.arange(obstacles.count))
        assert np.allclose(width, width.T) and np.all(np.diag(width) == 0.0)
        for i in range(obstacles.count):
            surface = surface_points(obstacles, i, 60)
            d = signed_distances(surface, obstacles).min(axis=0)  # (M,) to each from i's surface
            for j in range(obstacles.count):
                if j != i:
                    assert d[j] >= width[i, j] - 1e-9 or width[i, j] == 0.0
                    assert max(d[j], 0.0) <= width[i, j] + 0.08


def surface_points(obstacles: ObstacleSet, i: int, n: int) -> np.ndarray:
    """(P, 3) points on the surface of obstacle i, n per side or circle."""
    u = np.linspace(-1.0, 1.0, n)
    a, b = np.meshgrid(u, u)
    a, b = a.ravel(), b.ravel()
    nb = len(obstacles.box_center)
    if i < nb:
        c, h = obstacles.box_center[i], obstacles.box_half[i]
        faces = []
        for k in range(3):
            o = [m for m in range(3) if m != k]
            for side in (-1.0, 1.0):
                p = np.empty((a.size, 3))
                p[:, k], p[:, o[0]], p[:, o[1]] = side, a, b
                faces.append(p)
        return c + np.concatenate(faces) * h
    c, r, hh = (
        obstacles.cyl_center[i - nb],
        obstacles.cyl_radius[i - nb],
        obstacles.cyl_half_height[i - nb],
    )
    t = np.pi * a
    side = np.stack([r * np.cos(t), r * np.sin(t), hh * b], axis=1)
    cap = [
        np.stack(
            [
                r * np.abs(a) * np.cos(np.pi * b),
                r * np.abs(a) * np.sin(np.pi * b),
                np.full(a.size, z),
            ],
            axis=1,
        )
        for z in (-hh, hh)
    ]
    return c + np.concatenate([side, *cap])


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
    assert "the leader held by obstacle wall" in line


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
