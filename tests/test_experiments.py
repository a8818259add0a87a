"""The experiment scripts and the demo, run headless as a user would, at low
resolution and a few iterations."""

import functools
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import imageio.v2 as imageio
import pytest

from controllers import CONTROLLERS
from swarm_mj.studies.experiments import EXPERIMENTS, PAPER_SCENARIOS

ROOT = Path(__file__).resolve().parent.parent
SMALL_VIDEO = ["--size", "64x48", "--fps", "5"]
QUICK = ["--iterations", "12", *SMALL_VIDEO, "--workers", "1"]


def _script(name, *args, cwd):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}  # headless
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / f"{name}.py"), *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
    )


def test_the_experiments_cover_the_papers_seven_scenarios_and_aggregation():
    assert set(PAPER_SCENARIOS) == {
        "aggregation",
        "formation-square",
        "formation-triangle",
        "formation-snake",
        "tracking-linear",
        "tracking-sawtooth",
        "tracking-sinusoidal",
        "corridor",
    }


def _check_experiment(root, name, index, controllers, seconds, speed):
    """The experiment `name`'s files under `root`, flown for `seconds` with
    `controllers`, its videos (the LQR flight's) at `speed`, linked from `index`."""
    experiment = EXPERIMENTS[name]
    labels = ["ideal", *(f"physical-{c}" for c in controllers)]
    for scenario in experiment.scenarios:
        folder = root / scenario
        data = json.loads((folder / "comparison.json").read_text())
        assert list(data["runs"]) == labels
        assert f"({scenario}/report.md)" in index
        for run in labels:
            assert (folder / run / "metrics.json").is_file()
            assert (folder / run / "trajectory.npz").is_file()
            assert (folder / run / "trajectories.png").stat().st_size > 0
        for figure in data["figures"].values():
            assert (folder / figure).stat().st_size > 0
        cameras = (
            ["video.mp4", "video-overview.mp4"] if experiment.camera == "both" else ["video.mp4"]
        )
        assert data["videos"] == {"physical-lqr": [f"physical-lqr/{c}" for c in cameras]}
        for c in cameras:
            reader = imageio.get_reader(folder / "physical-lqr" / c)
            frames = [f for f in reader]
            reader.close()
            # the flight at 5 fps, at the playback speed
            assert len(frames) == int(seconds * 5 / speed + 1e-9) + 1
            assert frames[0].shape == (48, 64, 3)
            assert f"({scenario}/physical-lqr/{c})" in index


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_every_script_has_its_help(tmp_path, name):
    help_ = _script(name, "--help", cwd=tmp_path)
    assert help_.returncode == 0 and "--no-video" in help_.stdout


def test_a_script_runs_headless_and_writes_everything(tmp_path):
    """The corridor's script (two cameras); every experiment's files are checked
    in the demo's output below, which runs them all."""
    out = _script("corridor", "--out", "o", "--controller", "lqr", *QUICK, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    root = tmp_path / "o"
    index = (root / "README.md").read_text()
    # 12 iterations of 0.1 s
    _check_experiment(root, "corridor", index, ["lqr"], 1.2, EXPERIMENTS["corridor"].speed)
    assert not list(tmp_path.glob(".o.*")), "a staging folder was left behind"


def test_workers_do_not_change_the_numbers(tmp_path):
    args = ["--only", "square,snake", "--controller", "pid", "--no-video", "--iterations", "15"]
    one = _script("formation", "--out", "one", *args, "--workers", "1", cwd=tmp_path)
    two = _script("formation", "--out", "two", *args, "--workers", "2", cwd=tmp_path)
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    for scenario in ("formation-square", "formation-snake"):
        a, b = (
            json.loads((tmp_path / d / scenario / "comparison.json").read_text())
            for d in ("one", "two")
        )
        for d in (a, b):
            for run in d["runs"].values():
                run.pop("wall_time_s")
        assert a["runs"] == b["runs"] and a["deviation_from_ideal"] == b["deviation_from_ideal"]
    assert not (tmp_path / "one" / "formation-triangle").exists()


def test_set_overrides_win_and_a_renamed_scenario_keeps_its_folder(tmp_path):
    args = ["--only", "square", "--controller", "lqr", "--no-video", "--workers", "1"]
    out = _script(
        "formation",
        "--out",
        "o",
        *args,
        "--set",
        "iterations=7",
        "--set",
        "name=mine",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads((tmp_path / "o" / "formation-square" / "comparison.json").read_text())
    assert data["scenario"] == "mine" and data["resolved_scenario"]["iterations"] == 7
    assert "(formation-square/report.md)" in (tmp_path / "o" / "README.md").read_text()
    again = _script(
        "formation", "--out", "p", *args, "--set", "iterations=7", "--iterations", "9", cwd=tmp_path
    )
    assert again.returncode == 0, again.stderr
    data = json.loads((tmp_path / "p" / "formation-square" / "comparison.json").read_text())
    assert data["resolved_scenario"]["iterations"] == 9  # --iterations comes last


@pytest.mark.parametrize(
    "args",
    [
        ["--only", "hexagon"],
        ["--only", ","],
        ["--iterations", "0"],
        ["--no-video", "--camera", "overview"],
        ["--controller", "mpc"],
        ["--video-of", "physical-mpc"],
        ["--size", "64x"],
        ["--fps", "0"],
        ["--seed", "-3"],
        ["--set", "swarm.agents=1"],
    ],
)
def test_script_user_errors_exit_2_and_write_nothing(tmp_path, args):
    out = _script("formation", "--out", "o", *QUICK, *args, cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert list(tmp_path.iterdir()) == []


def s_folder(scenario):
    return next(name for name, e in EXPERIMENTS.items() if scenario in e.scenarios)


DEMO = pytest.mark.xdist_group("demo")  # one worker runs the demo once for these tests
DEMO_ITERATIONS = 8


@functools.cache
def _demo_script():
    spec = importlib.util.spec_from_file_location("demo_script", ROOT / "scripts" / "demo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("demo")
    out = _script(
        "demo",
        "--out",
        "r",
        "--seeds",
        "2",
        "--iterations",
        str(DEMO_ITERATIONS),
        *SMALL_VIDEO,
        cwd=cwd,
    )
    assert out.returncode == 0, out.stderr
    return cwd / "r"


@DEMO
@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_the_demo_writes_every_experiment_s_files(demo, name):
    index = (demo / name / "README.md").read_text()
    seconds = DEMO_ITERATIONS * 0.1
    speed = _demo_script().DEMO_SPEED[name]
    _check_experiment(demo / name, name, index, list(CONTROLLERS), seconds, speed)


@DEMO
def test_demo_writes_an_index_that_links_every_file(demo):
    root = demo
    index = (root / "README.md").read_text()
    for scenario in PAPER_SCENARIOS:
        # one row of the deviation table per controller
        link = f"[{scenario}]({s_folder(scenario)}/{scenario}/report.md)"
        assert index.count(link) == len(CONTROLLERS)
    links = [part.split(")", 1)[0] for part in index.split("](")[1:]]
    assert links, "no links"
    for link in links:
        assert (root / link).exists(), link
    videos = sorted(p.relative_to(root).as_posix() for p in root.rglob("*.mp4"))
    assert len(videos) == 9  # the LQR flight of each scenario, the corridor from two cameras
    # the index links every video, figure and report
    for pattern in ("*.mp4", "*.png", "report.md"):
        for path in root.rglob(pattern):
            assert f"]({path.relative_to(root).as_posix()})" in index, path
    for experiment in EXPERIMENTS:
        sub = (root / experiment / "README.md").read_text()
        for link in [part.split(")", 1)[0] for part in sub.split("](")[1:]]:
            assert (root / experiment / link).exists(), link
