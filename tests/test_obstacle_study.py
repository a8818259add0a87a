"""The obstacle study (swarm_mj/studies/obstacle_study.py, scripts/obstacle_study.py):
its fields are what they claim, its table follows from the runs' metrics, the
same seeds give the same table, and bad flags are one line with exit 2. The
full study, with the issue's bar, is in the slow set."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_mj.common.errors import ScenarioError
from swarm_mj.sim.simulate import simulate
from swarm_mj.studies import obstacle_study as study

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "obstacle_study.py"
# The tests of the small study share its runs: one xdist worker flies them once.
SMALL = pytest.mark.xdist_group("obstacle_study")


# --- the fields -----------------------------------------------------------------


@pytest.mark.parametrize("seed", range(40))
def test_maze_is_a_lattice_with_a_way_through(seed):
    """A maze's boxes are lattice posts (row and column 2 mod 3) or the cells
    joining two posts, so its corridors are 2 cells wide, and a 2-cell-wide way
    leads from its first column to its last."""
    grid = study.field_table("maze", seed)["grid"].splitlines()
    box = np.array([[c == "#" for c in row] for row in grid])
    assert box.any()
    assert box.shape == (study.MAZE["cells"],) * 2
    rows, cols = np.nonzero(box)
    assert np.all((rows % 3 == 2) | (cols % 3 == 2))
    assert study.wide_passage(box)


def test_wide_passage_sees_a_closed_maze():
    box = np.zeros((6, 6), bool)
    assert study.wide_passage(box)
    box[:, 3] = True  # a full wall
    assert not study.wide_passage(box)
    box[2, 3] = False  # a 1-cell hole: too narrow
    assert not study.wide_passage(box)
    box[3, 3] = False  # 2 cells: passable
    assert study.wide_passage(box)


@pytest.mark.parametrize("seed", range(30))
def test_fields_follow_the_issue(seed):
    """Pillars: 5-8, radius 0.2-0.45 m, 1.6 m apart, within x = 1..10 m; walls:
    1-2 openings of 1.6-3 m that do not overlap; the same seed, the same field."""
    s = study.build("pillars", 6, seed)
    pillars = [o for o in s.all_obstacles if o.kind == "cylinder"]
    assert 5 <= len(pillars) <= 8
    c = np.array([o.center[:2] for o in pillars])
    r = np.array([o.radius for o in pillars])
    assert np.all((r >= 0.2) & (r <= 0.45))
    assert np.all((c[:, 0] - r >= 1.0) & (c[:, 0] + r <= 10.0))
    gap = np.hypot(*(c[:, None] - c[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
    assert gap[~np.eye(len(r), dtype=bool)].min() >= 1.6
    wall = study.field_table("wall", seed)
    assert 1 <= len(wall["gaps"]) <= 2
    assert all(1.6 <= w <= 3.0 for w in wall["gaps"])
    boxes = study.build("wall", 4, seed).all_obstacles
    # The boxes leave exactly the openings: the wall's length minus their widths.
    assert sum(o.size[1] for o in boxes) == pytest.approx(wall["length"] - sum(wall["gaps"]))
    assert study.build("wall", 4, seed).all_obstacles == boxes
    assert study.scenario_table("maze", 4, seed) == study.scenario_table("maze", 4, seed)


# --- the table ------------------------------------------------------------------


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small version: 2 fields x N = 4, 6 x 3 types (ideal), and one physical
    LQR field at N = 4, run in this process."""
    out = tmp_path_factory.mktemp("study")
    ideal = study.run_study(
        types=study.TYPES,
        sizes=[4, 6],
        models=["ideal"],
        seeds=[0, 1],
        out=out / "ideal",
        backend="serial",
        progress=False,
    )
    lqr = study.run_study(
        types=["pillars"],
        sizes=[4],
        models=["lqr"],
        seeds=[0],
        out=out / "lqr",
        backend="serial",
        progress=False,
    )
    return ideal, lqr


@SMALL
def test_table_follows_from_the_rows(small):
    """Each cell's numbers are the rows' (recomputed here from their metrics)."""
    for done in small:
        for c in done.summary:
            cell = [
                r
                for r in done.rows
                if (r["type"], r["agents"], r["model"])
                == tuple(c[k] for k in ("type", "agents", "model"))
            ]
            assert c["runs"] == len(cell) > 0
            ok = [
                r["status"] == "ok"
                and r["goal_reached"]
                and r["collisions"] == 0
                and r["formation_error_final"] < study.SUCCESS_ERROR
                for r in cell
            ]
            assert c["successes"] == sum(ok)
            assert c["stalled"] == sum(r["status"] == "stalled" for r in cell)
            assert c["collisions"] == sum(r["collisions"] for r in cell)
            errs = [r["formation_error_final"] for r in cell]
            assert c["final_error_max"] == max(errs)
            assert c["final_error_median"] == pytest.approx(np.median(errs))
            assert c["min_clearance"] == min(r["min_obstacle_clearance"] for r in cell)
        # Every failing run is listed with at least one cause, and no success is.
        listed = {(f["type"], f["agents"], f["model"], f["seed"]) for f in done.failures}
        for r in done.rows:
            key = (r["type"], r["agents"], r["model"], r["seed"])
            assert (key in listed) == (not study.success(r))
        assert all(f["cause"] for f in done.failures)
        assert f"Failing runs: {len(done.failures)}" in done.table


@SMALL
def test_goal_iteration_is_where_the_swarm_arrived(small):
    """A run's goal iteration is the first at which the leader is within the
    mission's tolerance of the goal with a formation error below 0.05."""
    arrived = [r for r in small[0].rows if r["goal_iteration"] is not None]
    assert arrived, "no run of the small study reached its goal"
    for r in arrived[:1] + [r for r in small[0].rows if r["goal_iteration"] is None][:1]:
        result = simulate(study.build(r["type"], r["agents"], r["seed"]), "ideal")
        err = np.asarray(result.metrics["formation_error"])
        pos, lead = result.trajectory["positions"], result.trajectory["leader"]
        goal = np.asarray(result.scenario.mission.goal)
        dist = np.linalg.norm(pos[1:][np.arange(lead.size), lead] - goal, axis=1)
        there = (dist <= result.scenario.mission.tolerance) & (err[1:] < study.SUCCESS_ERROR)
        k = r["goal_iteration"]
        if k is None:
            assert not there.any()
        else:
            assert there[k - 1] and not there[: k - 1].any()


@SMALL
def test_physical_run_has_its_ideal_twin_and_ratio(small):
    lqr = small[1]
    models = {r["model"] for r in lqr.rows}
    assert models == {"ideal", "lqr"}
    ratios = study.iteration_ratios(lqr.rows)
    ideal = next(r for r in lqr.rows if r["model"] == "ideal")
    phys = next(r for r in lqr.rows if r["model"] == "lqr")
    cell = next(c for c in lqr.summary if c["model"] == "lqr")
    if ideal["goal_iteration"] and phys["goal_iteration"]:
        ratio = phys["goal_iteration"] / ideal["goal_iteration"]
        assert ratios[("pillars", 4, "lqr", 0)] == ratio
        assert cell["iteration_ratio_median"] == ratio
    else:
        assert cell["iteration_ratio_median"] is None


@SMALL
def test_written_files_match_the_result(small):
    done = small[0]
    assert (done.out / "table.md").read_text().strip() == done.table
    with (done.out / "results.csv").open() as f:
        csv_rows = list(csv.DictReader(f))
    assert [(r["type"], int(r["agents"]), r["model"], int(r["seed"])) for r in csv_rows] == [
        (r["type"], r["agents"], r["model"], r["seed"]) for r in done.rows
    ]
    saved = json.loads((done.out / "summary.json").read_text())
    assert saved["cells"] == json.loads(json.dumps(done.summary))
    for t in study.TYPES:
        assert (done.out / f"{t}.png").stat().st_size > 0
        assert (done.out / f"{t}-example.png").stat().st_size > 0


@SMALL
def test_same_seeds_same_table_and_resume(small):
    """Run again into the same folder: nothing is flown and the table is the
    same; a run flown afresh gives the row the study read back from its CSV."""
    done = small[0]
    again = study.run_study(
        types=study.TYPES,
        sizes=[4, 6],
        models=["ideal"],
        seeds=[0, 1],
        out=done.out,
        backend="serial",
        progress=False,
        figures=False,
    )
    assert again.ran == 0
    assert again.table == done.table
    assert again.rows == done.rows or _untimed(again.rows) == _untimed(done.rows)
    fresh = study.run_study(
        types=["maze"],
        sizes=[4],
        models=["ideal"],
        seeds=[1],
        backend="serial",
        progress=False,
    )
    row = next(r for r in again.rows if (r["type"], r["agents"], r["seed"]) == ("maze", 4, 1))
    assert _untimed(fresh.rows) == _untimed([row])


def _untimed(rows):
    return [{k: v for k, v in r.items() if k not in ("wall_time_s", "node")} for r in rows]


@pytest.mark.xdist_group("ray")  # beside the sweeps' Ray tests, never at once
def test_on_ray_the_rows_are_the_local_ones(tmp_path):
    pytest.importorskip("ray")
    jobs = dict(types=["wall"], sizes=[4], models=["ideal"], seeds=[2, 3], progress=False)
    on_ray = study.run_study(**jobs, backend="ray", workers=2, out=tmp_path / "ray")
    here = study.run_study(**jobs, backend="serial")
    assert _untimed(on_ray.rows) == _untimed(here.rows)
    assert all(r["node"] for r in on_ray.rows)


@SMALL
def test_another_study_in_the_folder_is_refused(small, monkeypatch):
    monkeypatch.setitem(study.BASE, "iterations", 50)
    with pytest.raises(ScenarioError, match="--out .*other base"):
        study.run_study(
            types=["pillars"],
            sizes=[4],
            models=["ideal"],
            seeds=[0],
            out=small[0].out,
            backend="serial",
            progress=False,
        )


def test_set_reaches_every_run_and_a_study_with_another_is_refused(tmp_path):
    """--set KEY=VALUE is on each run's scenario (the row is the one the
    overridden scenario flies alone), and resuming --out with another --set
    is refused: its rows came from other scenarios."""
    sets = ["planner.route=direct", "iterations=120"]
    kwargs = dict(types=["wall"], sizes=[4], models=["ideal"], seeds=[1], backend="serial")
    done = study.run_study(**kwargs, overrides=sets, out=tmp_path, progress=False)
    scenario = study.build("wall", 4, 1, sets)
    assert scenario.planner.route == "direct" and scenario.iterations == 120
    alone = simulate(scenario, "ideal").metrics
    (row,) = done.rows
    assert row["iterations_completed"] == alone["iterations_completed"] <= 120
    assert row["formation_error_final"] == pytest.approx(alone["formation_error_final"], abs=0)
    assert json.loads((tmp_path / study.SPEC_FILE).read_text())["set"] == sets
    with pytest.raises(ScenarioError, match="--out .*other set"):
        study.run_study(**kwargs, overrides=sets[1:], out=tmp_path, progress=False)


# --- the command line -----------------------------------------------------------


def _script():
    spec = importlib.util.spec_from_file_location("obstacle_study_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "args, flag",
    [
        (["--types", "pillars,forest"], "--types"),
        (["--models", "ideal,mpc"], "--models"),
        (["--sizes", "4,x"], "--sizes"),
        (["--sizes", "1"], "--sizes"),
        (["--seeds", "5:2"], "--seeds"),
        (["--fields", "0"], "--fields"),
        (["--fields", "abc"], "--fields"),
        (["--workers", "0"], "--workers"),
        (["--fields", "2", "--seeds", "0:2"], "--seeds"),
        (["--local", "--address", "auto"], "--local"),
    ],
)
def test_bad_flags_are_one_line_and_exit_2(args, flag, capsys):
    try:
        code = _script().main(args)
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    assert code == 2
    err = capsys.readouterr()
    lines = err.err.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0], err.err
    assert err.out == ""


def test_bad_flag_from_the_shell_has_no_traceback():
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--types", "forest"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "--types" in done.stderr
    assert "Traceback" not in done.stderr


# --- the full study: issue 16's bar ---------------------------------------------


# Runs known to miss the bar, each named with why (docs/limitations.md): held
# to failing, so that one that starts passing is taken off the list.
OPEN_RUNS: dict[tuple, str] = {}  # none now (pillars N = 16 LQR seed 32 re-forms)


@pytest.mark.slow
def test_full_study_meets_the_issue_bar(tmp_path):
    """Over 50 fields per type and N in {4, 6, 8, 16}, ideal and physical with LQR
    and PID: >= 95% success per cell, no collision, none stalled (but the
    OPEN_RUNS), and the physical/ideal median iteration ratio at most 1.3
    (issue 16)."""
    done = study.run_study(out=tmp_path / "full", progress=False)
    bad, excused = [], []  # excused: the cells of the open runs that stalled
    for row in done.rows:
        key = (row["type"], row["agents"], row["model"], row["seed"])
        if key in OPEN_RUNS and study.success(row):
            bad.append(f"{key}: passes now; take it off OPEN_RUNS ({OPEN_RUNS[key]})")
        elif key in OPEN_RUNS and row.get("status") == "stalled":
            excused.append(key[:3])
    for c in done.summary:
        where = f"{c['type']} N={c['agents']} {c['model']}"
        if c["success_rate"] < 0.95:
            bad.append(f"{where}: success {c['success_rate']:.0%}")
        stalled = c["stalled"] - excused.count((c["type"], c["agents"], c["model"]))
        if c["collisions"] or stalled:
            bad.append(f"{where}: {c['collisions']} collisions, {stalled} stalled")
        ratio = c["iteration_ratio_median"]
        if c["model"] != "ideal" and (ratio is None or ratio > 1.3):
            bad.append(f"{where}: iteration ratio {ratio}")
    assert not bad, "\n".join(bad) + "\n" + done.table
