"""Generated obstacle fields ([[obstacle_fields]], swarm_mj/scenario/fields.py):
seeded, within their declared geometry, refused in one line when they cannot
be built, shown by `swarm-mj show`, and flown (planner, physics scene, metrics)."""

import json
import re
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from cli_helper import cli

import swarm_mj
from swarm_mj.common.errors import ScenarioError
from swarm_mj.common.paths import vehicle_path
from swarm_mj.planning.obstacles import nearest_points
from swarm_mj.planning.planner import obstacle_set
from swarm_mj.scenario import from_dict
from swarm_mj.sim.scene import build_swarm_scene

PILLARS = {
    "kind": "pillars",
    "region": [[1.0, -4.0, 0.0], [10.0, 4.0, 3.0]],
    "count": 7,
    "radius": [0.2, 0.45],
    "min_gap": 1.6,
}
WALL = {"kind": "wall", "center": [12.0, 0.0, 1.5], "length": 10.0, "gaps": [2.0, 1.2]}
MAZE_GRID = "#.###\n#...#\n###.#\n"
MAZE = {"kind": "maze", "origin": [-6.0, 6.0, 0.0], "cell": 1.0, "grid": MAZE_GRID}
GOAL = [14.0, 0.0, 1.5]
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def scenario(*fields, seed=0, **swarm):
    raw = {
        "name": "fields",
        "iterations": 900,
        "seed": seed,
        "swarm": {"agents": 6, "spacing": 1.5, "safety_distance": 0.4, **swarm},
        "mission": {"kind": "goal", "goal": GOAL},
        "planner": {"max_speed": 1.0},
        "obstacle_fields": list(fields),
    }
    return from_dict(raw, source="test.toml")


def cylinders(s):
    made = [o for o in s.all_obstacles if o.kind == "cylinder"]
    return np.array([o.center for o in made]), np.array([o.radius for o in made])


@pytest.mark.parametrize("seed", range(50))
def test_a_pillar_forest_keeps_its_region_radii_and_gaps(seed):
    s = scenario(PILLARS, seed=seed)
    c, r = cylinders(s)
    assert len(r) == PILLARS["count"]
    (x0, y0, z0), (x1, y1, z1) = PILLARS["region"]
    assert np.all((c[:, 0] - r >= x0) & (c[:, 0] + r <= x1))
    assert np.all((c[:, 1] - r >= y0) & (c[:, 1] + r <= y1))
    assert np.all((r >= 0.2) & (r <= 0.45))
    heights = np.array([o.height for o in s.all_obstacles])
    assert np.allclose(heights, z1 - z0) and np.allclose(c[:, 2], 0.5 * (z0 + z1))
    surface = np.hypot(*(c[:, None, :2] - c[None, :, :2]).T) - r[:, None] - r[None, :]
    np.fill_diagonal(surface, np.inf)
    assert surface.min() >= PILLARS["min_gap"] - 1e-12
    # The mission's goal is kept clear like a pillar.
    assert np.min(np.hypot(*(c[:, :2] - GOAL[:2]).T) - r) >= PILLARS["min_gap"] - 1e-12


def test_the_same_seed_gives_the_same_field_and_fields_do_not_move_each_other():
    a, b = scenario(PILLARS, seed=4), scenario(PILLARS, seed=4)
    assert a.all_obstacles == b.all_obstacles
    assert scenario(PILLARS, seed=5).all_obstacles != a.all_obstacles
    both = scenario(PILLARS, dict(PILLARS, count=3), seed=4)
    assert both.all_obstacles[:7] == a.all_obstacles[:7]
    # A changed seed makes a new field: the field is not cached across replace().
    assert a.replace(seed=5).all_obstacles == scenario(PILLARS, seed=5).all_obstacles


def test_a_density_fills_the_region_s_floor():
    s = scenario(dict(PILLARS, count=None, density=0.05))
    assert len(s.all_obstacles) == round(0.05 * 9 * 8)


def test_a_wall_has_its_openings_where_and_as_wide_as_declared():
    s = scenario(WALL)
    boxes = sorted(s.all_obstacles, key=lambda o: o.center[1])
    lo = np.array([o.center[1] - o.size[1] / 2 for o in boxes])
    hi = np.array([o.center[1] + o.size[1] / 2 for o in boxes])
    assert lo[0] == pytest.approx(-5.0) and hi[-1] == pytest.approx(5.0)
    openings = lo[1:] - hi[:-1]
    assert openings == pytest.approx([2.0, 1.2])
    # Evenly spaced by default: centres at a third and two thirds of the length.
    assert (lo[1:] + hi[:-1]) / 2 == pytest.approx([-5 + 10 / 3, -5 + 20 / 3])
    assert all(o.center[0] == 12.0 and o.size[0] == 0.2 and o.size[2] == 3.0 for o in boxes)
    along_x = scenario(dict(WALL, along="x", gaps=[2.0], gap_centers=[1.0]))
    spans = sorted(
        (o.center[0] - o.size[0] / 2, o.center[0] + o.size[0] / 2) for o in along_x.all_obstacles
    )
    assert spans[0][1] == pytest.approx(12.0 + 1.0 - 1.0) and spans[1][0] == pytest.approx(14.0)


def test_a_maze_fills_exactly_its_grid_s_boxes():
    s = scenario(MAZE)
    obstacles = obstacle_set(s)
    rows = MAZE_GRID.strip().splitlines()
    for i, row in enumerate(rows):
        for j, cell in enumerate(row):
            centre = np.array([[-6.0 + j + 0.5, 6.0 + (len(rows) - 1 - i) + 0.5, 1.0]])
            _, d = nearest_points(centre, obstacles)
            assert (d.min() < 0) == (cell == "#"), (i, j)
    # Runs of boxes are merged: one box per run in a row.
    assert len(s.all_obstacles) == sum(len(re.findall("#+", row)) for row in rows)


@pytest.mark.parametrize(
    "field, key, words",
    [
        (dict(WALL, gaps=[0.7]), "obstacle_fields[0].gaps", "narrower than a vehicle can pass"),
        (dict(WALL, gaps=[2.0, 2.0], gap_centers=[0.0, 1.0]), "obstacle_fields[0].gaps", "overlap"),
        (dict(WALL, gaps=[2.0], gap_centers=[4.5]), "obstacle_fields[0].gaps", "past the wall"),
        (dict(WALL, gap_centers=[0.0]), "obstacle_fields[0].gap_centers", "one per gap"),
        (dict(PILLARS, count=200), "obstacle_fields[0].count", "of 200 pillars"),
        (dict(PILLARS, min_gap=0.5), "obstacle_fields[0].min_gap", "narrower"),
        (dict(PILLARS, density=0.1), "obstacle_fields[0]", "one of count and density"),
        (dict(PILLARS, count=None), "obstacle_fields[0]", "one of count and density"),
        (dict(PILLARS, radius=[0.5, 0.2]), "obstacle_fields[0].radius", "below low"),
        (dict(MAZE, cell=0.5), "obstacle_fields[0].cell", "narrower"),
        (dict(MAZE, grid="#.x\n"), "obstacle_fields[0].grid", "'x'"),
        (dict(MAZE, gaps=[1.0]), "obstacle_fields[0].gaps", "wall"),
        ({"kind": "forest"}, "obstacle_fields[0].kind", "pillars"),
    ],
)
def test_a_field_that_cannot_be_built_is_refused_in_one_line(field, key, words):
    with pytest.raises(ScenarioError) as exc:
        scenario(field)
    message = str(exc.value)
    assert "\n" not in message and message.startswith(f"test.toml: {key}"), message
    assert words in message, message


def test_the_command_line_refuses_a_field_with_exit_2_and_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    lines = ['name = "x"', "iterations = 5", "[swarm]", "agents = 4", "safety_distance = 0.4"]
    lines += ["[mission]", 'kind = "goal"', f"goal = {GOAL}", "[[obstacle_fields]]"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in dict(WALL, gaps=[0.7]).items()]
    path.write_text("\n".join(lines) + "\n")
    out = cli("run", str(path), "--out", str(tmp_path / "out"))
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert "obstacle_fields[0].gaps" in out.stderr and str(path) in out.stderr
    assert not (tmp_path / "out").exists()


def test_show_prints_the_generated_obstacles_and_the_annotated_file_loads_back(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text(
        'name = "f"\niterations = 5\nseed = 2\n[swarm]\nagents = 4\nsafety_distance = 0.4\n'
        f'[mission]\nkind = "goal"\ngoal = {GOAL}\n'
        "[[obstacle_fields]]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in PILLARS.items())
    )
    shown = json.loads(cli("show", str(path)).stdout)
    made = shown["generated_obstacles"]
    assert len(made) == 7 and all(o["kind"] == "cylinder" for o in made)
    annotated = cli("show", str(path), "--annotated").stdout
    assert "pillars0.6" in annotated
    back = tmp_path / "back.toml"
    back.write_text(annotated)
    raw = tomllib.loads(annotated)
    assert "obstacles" not in raw or not raw["obstacles"]  # shown as comments only
    again = json.loads(cli("show", str(back)).stdout)
    assert again["generated_obstacles"] == made


def test_the_physics_scene_and_the_planner_hold_every_generated_obstacle():
    s = scenario(PILLARS, WALL, MAZE, seed=1)
    n = len(s.all_obstacles)
    assert obstacle_set(s).count == n == 7 + 3 + 6
    start = np.array([[0.0, 2.0 * i, 1.0] for i in range(3)])
    scene = build_swarm_scene(vehicle_path("crazyflie"), start, s.all_obstacles, visual=False)
    assert len(scene.obstacle_geoms) == n
    for k, o in enumerate(s.all_obstacles):
        geom = scene.model.geom(f"obstacle{k}")
        assert np.allclose(geom.pos, o.center)
        half = np.asarray(o.size) / 2 if o.kind == "box" else [o.radius, o.height / 2]
        assert np.allclose(geom.size[: len(half)], half)
        assert geom.type[0] == (
            mujoco.mjtGeom.mjGEOM_BOX if o.kind == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
        )


def test_the_example_flies_through_its_fields_to_the_goal():
    """examples/obstacle-fields.toml (one field of each kind), ideal model: the
    goal reached and the formation re-formed, nothing touched, and the safety
    filter's distance to every generated obstacle held."""
    r = swarm_mj.simulate(str(EXAMPLES / "obstacle-fields.toml"))
    m = r.metrics
    assert m["status"] == "ok" and m["goal_reached"]
    assert m["formation_error_final"] < 0.05
    assert not any(m["collisions"][k] for k in ("agent_agent", "agent_obstacle", "ground"))
    assert m["min_obstacle_clearance"] >= r.scenario.swarm.safety_distance - 1e-6


@pytest.mark.parametrize("seed", [2, 12])
def test_an_agent_still_behind_a_wall_is_not_released_from_the_file_at_the_goal(seed):
    """Issue 16's deadlock at the goal: the leader parked 2.5 m past the wall,
    the single file dissolved, and a follower still behind the wall flew
    into its face and stayed there (formation error 0.66 for good, status ok).
    Agents now leave the file one by one as their straight way to their slot
    clears (4 agents, the example's fields; seeds 2 and 12 were the two of 20
    that ended so)."""
    example = str(EXAMPLES / "obstacle-fields.toml")
    r = swarm_mj.simulate(example, seed=seed, overrides={"swarm.agents": 4})
    m = r.metrics
    assert m["goal_reached"] and m["formation_error_final"] < 0.05
    assert not any(m["collisions"][k] for k in ("agent_agent", "agent_obstacle", "ground"))
    assert not r.trajectory["single_file"][-1]
