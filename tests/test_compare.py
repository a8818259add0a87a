"""`swarm-mj compare`: the ideal and the physical model(s) on one scenario and seed,
with numbers that match separate `swarm-mj run` calls."""

import json
import shlex

import numpy as np
import pytest
from cli_helper import cli as _cli

from controllers import CONTROLLERS
from swarm_mj.studies.compare import deviation, report_markdown


def _check_against_runs(tmp_path, scenario, iterations, controllers):
    sets = [] if iterations is None else ["--set", f"iterations={iterations}"]
    cmp = _cli(
        "compare",
        scenario,
        "--controller",
        controllers,
        "--seed",
        "3",
        *sets,
        "--out",
        "c",
        cwd=tmp_path,
    )
    assert cmp.returncode == 0, cmp.stderr
    out = tmp_path / "c"
    data = json.loads((out / "comparison.json").read_text())
    report = (out / "report.md").read_text()
    labels = ["ideal"] + [
        f"physical-{c}" for c in (list(CONTROLLERS) if controllers == "both" else [controllers])
    ]
    assert list(data["runs"]) == labels
    for name in ("report.md", "trajectories.png", "deviation.png"):
        assert (out / name).stat().st_size > 0
    for label in labels:
        # the run on its own, by the command the report gives for it
        argv = shlex.split(data["commands"][label])[1:] + ["--json"]
        alone = _cli(*argv, cwd=tmp_path)
        assert alone.returncode == 0, alone.stderr
        m = json.loads(alone.stdout)
        saved = json.loads((out / label / "metrics.json").read_text())
        for mm in (m, saved):
            mm.pop("wall_time_s"), mm.pop("setup_time_s")
        assert m == saved, label
        row = data["runs"][label]
        for key in (
            "formation_error_final",
            "convergence_iteration",
            "min_interagent_distance",
            "min_obstacle_clearance",
            "leader_tracking_rmse",
            "goal_reached",
            "status",
        ):
            assert row[key] == m[key], (label, key)
        assert row["collisions"] == sum(
            m["collisions"][k] for k in ("agent_agent", "agent_obstacle", "ground")
        )
        assert row["formation_error_mean"] == pytest.approx(
            np.mean(m["formation_error"]), rel=1e-12
        )
        if label != "ideal":
            assert row["tracking_rmse"] == m["tracking_rmse"]
            assert f"{m['tracking_rmse']:.4f}" in report
            dev = data["deviation_from_ideal"][label]
            with (
                np.load(out / "ideal" / "trajectory.npz") as a,
                np.load(out / label / "trajectory.npz") as b,
            ):
                dist = np.linalg.norm(b["positions"] - a["positions"], axis=2)
            assert dev["max_distance"] == pytest.approx(dist.max(), rel=1e-12)
            assert dev["mean_distance"] == pytest.approx(dist.mean(), rel=1e-12)
            assert f"{dev['mean_distance']:.3f}" in report
        assert f"{m['min_interagent_distance']:.3f}" in report
    return data


def test_compare_tracking_sinusoidal_matches_separate_runs(tmp_path):
    data = _check_against_runs(tmp_path, "tracking-sinusoidal", 120, "lqr")
    assert data["runs"]["physical-lqr"]["status"] == "ok"


def test_compare_corridor_matches_separate_runs(tmp_path):
    data = _check_against_runs(tmp_path, "corridor", 160, "pid")
    # through the gap by then, without touching the walls
    assert data["runs"]["physical-pid"]["min_obstacle_clearance"] > 0.1
    assert data["runs"]["physical-pid"]["collisions"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["tracking-sinusoidal", "corridor"])
def test_compare_full_length_both_controllers_matches_separate_runs(tmp_path, scenario):
    data = _check_against_runs(tmp_path, scenario, None, "both")
    for label in ("physical-lqr", "physical-pid"):
        assert data["runs"][label]["goal_reached"]


def test_deviation_of_a_shifted_copy():
    rng = np.random.default_rng(1)
    positions = rng.normal(size=(30, 5, 3))
    ideal = {"positions": positions, "active": np.ones((30, 5), dtype=bool)}
    same = deviation(ideal, ideal, 0.1)
    assert same["mean_distance"] == same["max_distance"] == same["far_share"] == 0.0
    shifted = {**ideal, "positions": positions + [0.0, 0.3, 0.4]}
    d = deviation(ideal, shifted, 0.1)
    assert d["mean_distance"] == pytest.approx(0.5) and d["max_distance"] == pytest.approx(0.5)
    assert d["far_share"] == 1.0 and d["mean_distance_centred"] == pytest.approx(0.0, abs=1e-12)
    one = positions.copy()
    one[12, 3] += [1.0, 0.0, 0.0]
    d = deviation(ideal, {**ideal, "positions": one}, 0.1)
    assert (d["max_at_iteration"], d["max_agent"], d["max_at_time_s"]) == (12, 3, 1.2)
    assert d["far_share"] == pytest.approx(1 / 150)
    # a lost vehicle is left out from when it is inactive in either run
    active = np.ones((30, 5), dtype=bool)
    active[12:, 3] = False
    d = deviation({**ideal, "active": active}, {**ideal, "positions": one}, 0.1)
    assert d["max_distance"] == 0.0


def test_compare_user_errors_write_nothing(tmp_path):
    (tmp_path / "taken").mkdir()
    for args in (
        ["compare", "formation-square", "--out", "taken"],
        ["compare", "formation-square", "--controller", "mpc", "--out", "x"],
        ["compare", "no-such-scenario", "--out", "x"],
        ["compare", "formation-square", "--set", "swarm.agents=1", "--out", "x"],
        ["compare", "formation-square", "--size", "100", "--out", "x"],
    ):
        out = _cli(*args, cwd=tmp_path)
        assert out.returncode == 2, (args, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"], args


def test_report_lists_every_run_and_figure():
    empty = (
        "formation_error_final",
        "formation_error_mean",
        "convergence_iteration",
        "convergence_time_s",
        "min_obstacle_clearance",
        "tracking_rmse",
        "far_from_reference_share",
    )
    run = dict.fromkeys(empty)
    run.update(
        status="ok",
        min_interagent_distance=1.0,
        collisions=0,
        leader_tracking_rmse=0.0,
        reference_offset=0.0,
        goal_reached=True,
        leader_goal_error=0.0,
        wall_time_s=0.1,
    )
    data = {
        "scenario": "s",
        "seed": 0,
        "runs": {"ideal": run},
        "deviation_from_ideal": {},
        "commands": {"ideal": "swarm-mj run s"},
        "figures": {"trajectories": "trajectories.png"},
        "resolved_scenario": {"planner": {"max_speed": 1.5, "step": 0.7}},
    }
    text = report_markdown(data)
    assert "| goal reached | yes |" in text and "![trajectories](trajectories.png)" in text
    assert "`swarm-mj run s`" in text
