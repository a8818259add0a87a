"""`swarm-mj bench`: what it measures and prints (not how fast: that is its job)."""

import json

import numpy as np

import swarm_mj
from swarm_mj.cli.main import main
from swarm_mj.studies import bench


def test_the_bench_swarm_hovers_in_its_formation():
    scenario = bench.hover_scenario(9, 1.0)
    assert scenario.agents == 9 and scenario.iterations == 10
    r = swarm_mj.simulate(scenario, "physical")
    assert r.metrics["status"] == "ok" and r.metrics["formation_error"][0] < 1e-12
    moved = np.linalg.norm(r.trajectory["positions"][-1] - r.trajectory["positions"][0], axis=1)
    assert moved.max() < 0.05  # it hovers: the closed loop does the work of a real flight


def test_bench_rows_and_json(capsys):
    (row,) = bench.run([4], seconds=0.2, repeats=1)
    assert row.agents == 4 and row.physics_dt_s == 0.002
    assert row.bare_steps_per_s > 0 and row.loop_steps_per_s > 0
    # loop_over_bare is a ratio of two timings, so a loaded CI machine can put it anywhere:
    # only its definition is held here.
    assert row.loop_over_bare == row.bare_steps_per_s / row.loop_steps_per_s
    args = ["bench", "--agents", "4", "--seconds", "0.2", "--repeats", "1"]
    assert main([*args, "--planner-agents", "4,32", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["machine"]["cores"] >= 1 and out["rows"][0]["agents"] == 4
    assert set(out["planner_ms_per_iteration"]) == {"4", "32"}
    assert out["rows"][0]["loop_rtf"] == out["rows"][0]["loop_steps_per_s"] * 0.002
