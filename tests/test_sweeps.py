"""Sweeps on Ray (swarm_mj/studies/sweeps.py): the table holds what individual `simulate`
calls give, failed runs are rows, an interrupted sweep finishes only what is
missing, and the summary's statistics are numpy's.

The tests that need Ray share one local instance (2 CPUs) started here, in one
xdist worker (`--dist loadgroup`); only the interrupted CLI starts its own
beside it, with one worker, as a user's command would."""

from __future__ import annotations

import csv
import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_helper import start_cli

import swarm_mj
from swarm_mj.studies import sweeps
from swarm_mj.studies.sweep_summary import stats, summary_markdown, write_figures

RAY = pytest.mark.xdist_group("ray")
UNTIMED = {"wall_time_s", "node"}  # the only columns that differ between identical runs


@pytest.fixture(scope="module")
def ray_local():
    import ray

    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        object_store_memory=100 * 1024**2,
    )
    yield ray
    ray.shutdown()


def expected_row(scenario, seed, overrides, model="ideal", controller="lqr"):
    result = swarm_mj.simulate(
        scenario, model, seed=seed, overrides=overrides, controller=controller
    )
    return sweeps.row_from_metrics(result.metrics)


def same(row: dict, expected: dict) -> None:
    for column in sweeps.COLUMNS:
        if column.name not in UNTIMED:
            assert row[column.name] == expected[column.name], column.name


def timeless(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in UNTIMED} for r in rows]


@RAY
def test_the_table_holds_what_individual_runs_give(ray_local, tmp_path):
    grid = {"swarm.comm_range": [4.0, 8.0], "planner.method": ["consensus", "paper"]}
    done = sweeps.sweep(
        "formation-square", seeds="0:3", grid=grid, out=tmp_path / "s", progress=False
    )
    assert (done.ran, done.skipped, len(done.rows)) == (12, 0, 12)
    table = sweeps.read_table(tmp_path / "s" / "results.csv")
    assert timeless(table) == timeless(done.rows)  # sorted into grid-and-seed order
    order = [(r["swarm.comm_range"], r["planner.method"], r["seed"]) for r in table]
    assert order == [
        (c, m, s) for c in (4.0, 8.0) for m in ("consensus", "paper") for s in (0, 1, 2)
    ]
    for row in table:
        sets = [
            f"swarm.comm_range={row['swarm.comm_range']}",
            f"planner.method={row['planner.method']}",
        ]
        same(row, expected_row("formation-square", row["seed"], sets))
        assert row["status"] == "ok" and row["node"]
    spec = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert spec["grid"] == grid and spec["seeds"] == [0, 1, 2] and spec["model"] == "ideal"
    assert spec["scenario_table"]["name"] == "formation-square"
    assert spec["versions"]["mujoco"] and len(spec["invocations"]) == 1
    summary = (tmp_path / "s" / "summary.md").read_text()
    assert done.summary == summary and "| 4.0 | paper | 3 | 100% |" in summary
    assert {p.name for p in (tmp_path / "s").glob("*.png")} == {
        "swarm.comm_range.png",
        "planner.method.png",
    }


@RAY
def test_physical_rows_match_individual_runs(ray_local, tmp_path):
    sets = ["iterations=20"]
    done = sweeps.sweep(
        "formation-square",
        seeds=[0, 5],
        model="physical",
        controller="pid",
        overrides=sets,
        out=tmp_path / "p",
        progress=False,
    )
    assert [r["seed"] for r in done.rows] == [0, 5]
    for row in done.rows:
        expected = expected_row("formation-square", row["seed"], sets, "physical", "pid")
        same(row, expected)
        assert row["tracking_rmse"] is not None and row["status"] == "ok"


@RAY
def test_physical_runs_fly_as_blocks_of_worlds_with_the_rows_of_runs_alone(ray_local, tmp_path):
    """Eight seeds of two cells on two CPUs: blocks of two worlds, each block
    one task (sweeps.blocks_of); every row is its run's alone."""
    sets = ["iterations=20"]
    grid = ["swarm.comm_range=6,8"]
    done = sweeps.sweep(
        "formation-square", seeds="0:4", grid=grid, model="physical", overrides=sets,
        out=tmp_path / "b", progress=False,
    )  # fmt: skip
    assert len(done.rows) == 8
    for row in done.rows:
        cell = [f"swarm.comm_range={row['swarm.comm_range']}"]
        same(row, expected_row("formation-square", row["seed"], sets + cell, "physical"))
        assert row["status"] == "ok" and row["node"]


def test_physical_sweeps_go_in_blocks_of_one_cell_and_the_rest_alone():
    runs = [sweeps.Run(cell, seed) for cell in (0, 1) for seed in range(10)]
    blocks = sweeps.blocks_of(runs, "physical", cpus=2)
    assert [len(b) for b in blocks] == [5, 5, 5, 5]  # two tasks per CPU
    assert all(len({r.cell for r in b}) == 1 for b in blocks)
    assert [r for b in blocks for r in b] == runs  # every run once, in order
    assert sweeps.blocks_of(runs, "ideal", cpus=2) == [[r] for r in runs]
    many = [sweeps.Run(0, seed) for seed in range(200)]
    assert max(len(b) for b in sweeps.blocks_of(many, "physical", cpus=2)) == 30  # MAX_WORLDS


@RAY
def test_a_run_that_fails_is_a_row_and_the_sweep_goes_on(ray_local, tmp_path):
    # Four agents 0.5 m apart do not fit in a 0.2 m box: the start fails in the
    # worker (the box itself is valid, so the sweep starts).
    tiny = "[[0, 0, 1], [0.2, 0.2, 1.2]]"
    done = sweeps.sweep(
        "formation-square",
        seeds="0:2",
        grid=[f"swarm.start_box={tiny},[[-4, -4, 1], [4, 4, 3]]"],
        out=tmp_path / "f",
        progress=False,
    )
    status = [r["status"] for r in done.rows]
    assert status == ["error", "error", "ok", "ok"] and done.failed == 2
    bad = done.rows[0]
    assert bad["error"].startswith("ScenarioError: ") and "start" in bad["error"]
    assert bad["formation_error_final"] is None and bad["node"]
    assert "error 2" in done.summary and "## Errors" in done.summary


def _rows_written(table: Path) -> int:
    if not table.is_file():
        return 0
    return max(len(table.read_text().splitlines()) - 1, 0)


# Run in the interrupted sweep's process before the command: from its 4th row
# on, a row waits (30 s at most) for a signal to have reached the process (the
# byte Python's C handler writes to the wakeup fd). Without it the test raced
# the sweep's end: signalled after the other 37 runs and Ray's shutdown (some
# 10 s, more on a loaded machine), the CLI had already exited 0, and
# Popen.send_signal sends nothing to a process that has ended. A signal that
# is lost still fails the test.
_HOLD_AT_3_ROWS = f"""
import os, select, signal
import {sweeps.__name__} as sweeps
_came, _w = os.pipe()
os.set_blocking(_w, False)
signal.set_wakeup_fd(_w)
_append = sweeps.Table.append
def _held(self, key, row):
    if len(self.rows) >= 3:
        select.select([_came], [], [], 30)
    _append(self, key, row)
sweeps.Table.append = _held
"""


@RAY
def test_an_interrupted_sweep_runs_only_what_is_missing(ray_local, tmp_path):
    out = tmp_path / "i"
    args = ["tracking-sinusoidal", "--seeds", "0:12", "--out", str(out)]
    # The CLI in its own process, with its own local Ray instance, stopped with
    # Ctrl-C once a few rows are in (and held there until the signal comes).
    proc = start_cli("sweep", *args, "--workers", "1", before=_HOLD_AT_3_ROWS)
    start = time.monotonic()
    while (at_signal := _rows_written(out / "results.csv")) < 3 and proc.poll() is None:
        assert time.monotonic() < start + 120, "the sweep wrote no rows"
        time.sleep(0.05)
    waited = time.monotonic() - start
    running = proc.poll() is None
    proc.send_signal(signal.SIGINT)
    printed, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (
        f"exit {proc.returncode}; {at_signal} rows at the signal, after {waited:.1f} s, "
        f"{'running' if running else 'already ended'}; "
        f"{_rows_written(out / 'results.csv')} rows in the end; stderr {err[-400:]!r}; "
        f"stdout {printed[-400:]!r}"
    )
    assert "run the same command again" in err and "Traceback" not in err
    first = _rows_written(out / "results.csv")
    assert 3 <= first < 12
    assert not (out / "summary.md").exists()  # no summary of a sweep half done

    again = sweeps.sweep("tracking-sinusoidal", seeds="0:12", out=out, progress=False)
    assert (again.ran, again.skipped) == (12 - first, first)
    assert [r["seed"] for r in again.rows] == list(range(12))
    whole = sweeps.sweep("tracking-sinusoidal", seeds="0:12", out=tmp_path / "w", progress=False)
    assert timeless(again.rows) == timeless(whole.rows)
    assert len(json.loads((out / "sweep.json").read_text())["invocations"]) == 2

    # Nothing left: no Ray, the summary is written again from the table.
    third = sweeps.sweep("tracking-sinusoidal", seeds="0:12", out=out, progress=False)
    assert (third.ran, third.skipped) == (0, 12)


@RAY
def test_cut_and_lost_rows_are_run_again_and_seeds_can_be_added(ray_local, tmp_path):
    out = tmp_path / "c"
    sweeps.sweep("formation-triangle", seeds="0:4", out=out, progress=False)
    table = out / "results.csv"
    lines = table.read_text().splitlines(keepends=True)
    reader = list(csv.reader(lines))
    status = reader[0].index("status")
    lost = reader[2]
    lost[status] = "lost"  # as a row of a worker that died
    text = lines[0] + lines[1] + sweeps._csv_line(lost) + lines[3] + lines[4][:20]  # cut row
    table.write_text(text)
    again = sweeps.sweep("formation-triangle", seeds="0:6", out=out, progress=False)
    assert (again.ran, again.skipped) == (4, 2)  # the lost and the cut rows, and seeds 4 and 5
    assert [r["status"] for r in again.rows] == ["ok"] * 6
    assert len(table.read_text().splitlines()) == 7


@RAY
def test_the_cli_prints_the_summary_and_a_rerun_starts_no_ray(ray_local, tmp_path, capsys):
    from swarm_mj.cli.main import main

    args = ["sweep", "aggregation", "--seeds", "0:2", "--grid", "swarm.agents=4,6"]
    args += ["--out", str(tmp_path / "a")]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "# Sweep: aggregation (ideal)" in out and "4 runs (4 run now, 0 already done)" in out
    assert main(args) == 0
    assert "4 runs (0 run now, 4 already done)" in capsys.readouterr().out


@RAY
def test_grid_values_added_later_and_spelt_otherwise_run_only_what_is_new(ray_local, tmp_path):
    out = tmp_path / "g"
    first = sweeps.sweep(
        "formation-square", seeds="0:2", grid=["swarm.comm_range=4,8"], out=out, progress=False
    )
    assert first.ran == 4
    # 4.0 is the 4 run before; 6 is new. The table keeps 4's spelling.
    grid = {"swarm.comm_range": [4.0, 6, 8]}
    again = sweeps.sweep("formation-square", seeds="0:2", grid=grid, out=out, progress=False)
    assert (again.ran, again.skipped) == (2, 4)
    assert [r["swarm.comm_range"] for r in again.rows] == [4, 4, 6, 6, 8, 8]
    assert "| 6 | 2 | 100% |" in again.summary
    # A smaller request summarises only itself; the table keeps every row.
    only = sweeps.sweep("formation-square", seeds=[1], grid=grid, out=out, progress=False)
    assert only.ran == 0 and len(only.rows) == 3
    assert len(sweeps.read_table(out / "results.csv")) == 6


@RAY
def test_a_sweep_whose_every_run_raised_still_has_a_summary(ray_local, tmp_path):
    tiny = "swarm.start_box=[[0, 0, 1], [0.2, 0.2, 1.2]]"
    done = sweeps.sweep(
        "formation-square", seeds="0:3", overrides=[tiny], out=tmp_path / "e", progress=False
    )
    assert [r["status"] for r in done.rows] == ["error"] * 3
    assert "| 3 | 0% |" in done.summary and not list((tmp_path / "e").glob("*.png"))


def test_without_ray_the_command_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    from swarm_mj.cli.main import main

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    out = tmp_path / "x"
    assert main(["sweep", "formation-square", "--seeds", "0:2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm-mj: error: ") and "pip install -e '.[ray]'" in err
    assert not out.exists()


# Not run outcomes: the scenario and versions (in sweep.json), MuJoCo's warning
# counts by name (keys vary by run; the table counts `warnings`).
NOT_OUTCOMES = {"resolved_scenario", "versions", "mujoco_warnings"}


def _scalar_metrics(metrics: dict, prefix: str = "") -> set[str]:
    names = set()
    for key, value in metrics.items():
        if key in NOT_OUTCOMES:
            continue
        if isinstance(value, dict):
            names |= _scalar_metrics(value, f"{prefix}{key}.")
        elif not isinstance(value, list):
            names.add(prefix + key)
    return names


def test_every_scalar_metric_is_a_column_or_left_out_on_purpose():
    held = {c.source or c.name for c in sweeps.COLUMNS if c.compute is None}
    ideal = swarm_mj.simulate("corridor", overrides=["iterations=10"]).metrics
    physical = swarm_mj.simulate("formation-square", "physical", overrides=["iterations=5"])
    names = _scalar_metrics(ideal) | _scalar_metrics(physical.metrics)
    assert {"collisions.agent_agent", "tracking_rmse", "min_obstacle_clearance"} <= names
    missing = names - held - set(sweeps.OMITTED)
    assert not missing, f"add these to sweeps.COLUMNS or OMITTED: {sorted(missing)}"


def test_seeds_and_grid_parse_as_documented():
    assert sweeps.parse_seeds("0:3,7") == (0, 1, 2, 7) and sweeps.parse_seeds(5) == (5,)
    assert sweeps.parse_seeds(range(2)) == (0, 1)
    grid = sweeps.parse_grid(["swarm.start_box=[[0,0,1],[1,1,2]],[[0,0,1],[2,2,3]]", "a.b=1,x"])
    assert grid == {
        "swarm.start_box": [[[0, 0, 1], [1, 1, 2]], [[0, 0, 1], [2, 2, 3]]],
        "a.b": [1, "x"],
    }
    for bad in ("1,1", "", "-1"):
        with pytest.raises(sweeps.SweepError, match="seed"):
            sweeps.parse_seeds(bad)


def test_derived_overrides_follow_the_cell():
    spec = sweeps.Sweep.create(
        "formation-square",
        seeds=[0],
        grid={"swarm.agents": [4, 9]},
        derive=lambda cell: {"swarm.spacing": 1.0 + cell["swarm.agents"] / 10},
    )
    assert [s.swarm.spacing for s in spec.scenarios] == [1.4, 1.9]
    assert spec.cells[1] == {"swarm.agents": 9, "swarm.spacing": 1.9}


def _fake_rows(spec, rng) -> list[dict]:
    rows = []
    for cell in spec.cells:
        for seed in spec.seeds:
            row = {c.name: None for c in sweeps.COLUMNS}
            row.update({k: cell[k] for k in spec.grid}, seed=seed)
            row["status"] = "ok" if rng.random() < 0.8 else "collision"
            row["convergence_iteration"] = int(rng.integers(5, 40)) if rng.random() < 0.9 else None
            row["min_interagent_distance"] = float(rng.uniform(0.3, 2.0))
            row["wall_time_s"] = float(rng.uniform(0.01, 0.1))
            rows.append(row)
    return rows


def test_the_summary_statistics_are_numpys(tmp_path):
    spec = sweeps.Sweep.create(
        "formation-square", seeds=range(20), grid={"swarm.comm_range": [3.0, 5.0, 8.0]}
    )
    rows = _fake_rows(spec, np.random.default_rng(3))
    text = summary_markdown(spec, rows, [])
    for rng_value in (3.0, 5.0, 8.0):
        cell = [r for r in rows if r["swarm.comm_range"] == rng_value]
        ok = sum(r["status"] == "ok" for r in cell) / len(cell)
        conv = [r["convergence_iteration"] for r in cell if r["convergence_iteration"] is not None]
        s = stats(conv)
        assert s["mean"] == np.mean(conv) and s["p95"] == np.percentile(conv, 95)
        assert f"| {rng_value!r} | 20 | {ok:.0%} |" in text
        numbers = " | ".join(f"{s[q]:.1f}" for q in ("mean", "median", "p95"))
        assert f"| {rng_value!r} | {len(conv)} | {numbers} |" in text
    assert "tracking RMSE" not in text  # no run has it


def test_one_figure_per_swept_parameter_and_pooled_when_crowded(tmp_path):
    grid = {"swarm.agents": [4, 8, 16, 32], "swarm.comm_range": [3.0, 5.0, 8.0]}
    grid["planner.method"] = ["consensus", "paper"]  # 6 lines per agents panel
    spec = sweeps.Sweep.create("formation-square", seeds=range(5), grid=grid)
    rows = _fake_rows(spec, np.random.default_rng(0))
    names = write_figures(spec, rows, tmp_path)
    assert names == [f"{k}.png" for k in grid]
    assert all((tmp_path / n).stat().st_size > 10_000 for n in names)
    seeds_only = sweeps.Sweep.create("formation-square", seeds=range(5))
    assert write_figures(
        seeds_only, _fake_rows(seeds_only, np.random.default_rng(1)), tmp_path
    ) == ["metrics.png"]


def test_rows_read_back_as_they_were_written(tmp_path):
    columns = ["swarm.agents", "seed", *(c.name for c in sweeps.COLUMNS)]
    table = sweeps.Table(tmp_path / "t.csv", columns)
    row = {c.name: None for c in sweeps.COLUMNS}
    row.update(status="error", error='ValueError: a, "quoted"\tthing', goal_reached=False)
    row.update(min_interagent_distance=0.1 + 0.2, convergence_iteration=7)
    table.append(("4", "3"), row)
    (back,) = sweeps.read_table(tmp_path / "t.csv")
    assert back == {"swarm.agents": 4, "seed": 3, **row}
    assert os.path.getsize(tmp_path / "t.csv") > 0


@RAY
def test_the_scalability_study_runs_its_grid(ray_local, tmp_path):
    import importlib.util

    path = Path(__file__).parents[1] / "scripts" / "scalability_study.py"
    loaded = importlib.util.spec_from_file_location("scalability_study", path)
    study = importlib.util.module_from_spec(loaded)
    loaded.loader.exec_module(study)
    out = tmp_path / "scal"
    assert study.main(["--seeds", "0:1", "--only", "formation", "--out", str(out)]) == 0
    rows = sweeps.read_table(out / "formation" / "results.csv")
    assert len(rows) == len(study.SIZES) * len(study.RANGES) * len(study.METHODS)
    cells = json.loads((out / "formation" / "sweep.json").read_text())["cells"]
    sides = {c["swarm.agents"]: c["swarm.start_box"][1][0] * 2 for c in cells}
    assert sides == {n: pytest.approx(2 * np.sqrt(n)) for n in study.SIZES}  # one density
    assert "## formation" in (out / "README.md").read_text()
    # The physical sweep's cells are valid too (checked without flying them).
    scenario, model, grid, overrides, _ = study.STUDIES["physical"]
    spec = sweeps.Sweep.create(
        scenario, seeds=[0], grid=grid, model=model, overrides=overrides, derive=study.start_box
    )
    assert len(spec.scenarios) == len(study.PHYSICAL_SIZES) * len(study.METHODS)
