"""The swarm-mj command line, run as a user would (a subprocess)."""

import json
import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from cli_helper import cli as swarm_mj


def test_list_names_every_builtin():
    out = swarm_mj("list")
    assert out.returncode == 0
    names = [line.split()[0] for line in out.stdout.splitlines()]
    assert "formation-square" in names and "corridor" in names and len(names) == 8


def test_run_json_prints_the_metrics():
    out = swarm_mj("run", "formation-square", "--seed", "5", "--set", "iterations=60", "--json")
    assert out.returncode == 0, out.stderr
    m = json.loads(out.stdout)
    assert m["scenario"] == "formation-square" and m["seed"] == 5 and m["iterations"] == 60
    assert len(m["formation_error"]) == 61
    for key in (
        "status",
        "formation_error_final",
        "convergence_iteration",
        "min_interagent_distance",
        "min_obstacle_clearance",
        "collisions",
        "goal_reached",
        "leader_goal_error",
        "sim_time_s",
        "wall_time_s",
        "setup_time_s",
        "model",
        "agents",
    ):
        assert key in m
    assert set(m["collisions"]) >= {"agent_agent", "agent_obstacle", "ground"}


def test_run_out_writes_metrics_and_trajectory_identically(tmp_path):
    for name in ("a", "b"):
        out = swarm_mj("run", "corridor", "--seed", "2", "--out", str(tmp_path / name))
        assert out.returncode == 0, out.stderr
    a, b = (json.loads((tmp_path / n / "metrics.json").read_text()) for n in ("a", "b"))
    for m in (a, b):
        m.pop("wall_time_s"), m.pop("setup_time_s")
    assert a == b
    traj = np.load(tmp_path / "a" / "trajectory.npz")
    assert traj["positions"].shape == (a["iterations"] + 1, 4, 3)
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["metrics.json", "trajectory.npz"]


def test_existing_out_folder_needs_force(tmp_path):
    out_dir = tmp_path / "run"
    assert swarm_mj("run", "formation-snake", "--out", str(out_dir)).returncode == 0
    again = swarm_mj("run", "formation-snake", "--out", str(out_dir))
    assert again.returncode == 2 and "--force" in again.stderr
    forced = swarm_mj("run", "formation-snake", "--seed", "1", "--out", str(out_dir), "--force")
    assert forced.returncode == 0
    assert json.loads((out_dir / "metrics.json").read_text())["seed"] == 1


@pytest.mark.parametrize(
    "args",
    [
        ["run", "no-such-scenario"],
        ["run", "formation-square", "--set", "swarm.agents=1"],
        ["run", "formation-square", "--set", "swarm.agnets=5"],
        ["run", "formation-square", "--set", "noequals"],
        ["run", "formation-square", "--seed", "x"],
        ["run", "formation-square", "--model", "quantum"],
        ["run", "formation-square", "--set", "swarm.vehicle=missing.xml"],
        ["run", "formation-square", "--seed", "-1"],
        ["frobnicate"],
    ],
)
def test_user_errors_exit_2_with_one_line_and_write_nothing(tmp_path, args):
    out_dir = tmp_path / "out"
    out = swarm_mj(*args, "--out", str(out_dir)) if args[0] == "run" else swarm_mj(*args)
    assert out.returncode == 2
    assert out.stderr.startswith("swarm-mj: error:")
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert not out_dir.exists()
    assert list(tmp_path.iterdir()) == []


def test_bad_file_message_names_file_and_field(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\niterations = 10\n[swarm]\nagents = 4\nspacing = -1\n')
    out = swarm_mj("run", str(path))
    assert out.returncode == 2
    assert str(path) in out.stderr and "swarm.spacing" in out.stderr


def test_show_prints_the_resolved_scenario():
    out = swarm_mj("show", "tracking-sinusoidal", "--set", "swarm.agents=6")
    assert out.returncode == 0
    s = json.loads(out.stdout)
    assert s["swarm"]["agents"] == 6 and s["mission"]["trajectory"] == "sinusoidal"


def test_show_annotated_prints_toml_with_units_and_docs():
    out = swarm_mj("show", "tracking-sinusoidal", "--set", "swarm.agents=6", "--annotated")
    assert out.returncode == 0, out.stderr
    raw = tomllib.loads(out.stdout)
    assert raw["swarm"]["agents"] == 6 and raw["mission"]["trajectory"] == "sinusoidal"
    assert "period = 8.0  # [s] period of the path" in out.stdout


@pytest.mark.parametrize("kind", ["out_is_a_file", "parent_is_a_file", "file_with_force"])
def test_bad_out_paths_are_refused_before_running(tmp_path, kind):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    out_dir, extra = {
        "out_is_a_file": (afile, []),
        "parent_is_a_file": (afile / "a" / "b", []),
        "file_with_force": (afile, ["--force"]),
    }[kind]
    out = swarm_mj("run", "formation-square", "--out", str(out_dir), *extra, cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "--out" in out.stderr
    assert afile.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_the_package_chooses_headless_rendering_unless_the_user_did():
    code = "import os, swarm_mj, mujoco; print(os.environ['MUJOCO_GL'])"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "egl"
    env["MUJOCO_GL"] = "glfw"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "glfw"


@pytest.mark.parametrize("where", [".", ".."])
def test_out_holding_the_current_folder_is_refused_even_with_force(tmp_path, where):
    here = tmp_path / "work"
    here.mkdir()
    (here / "keep.txt").write_text("mine")
    out = swarm_mj("run", "formation-square", "--out", where, "--force", cwd=here)
    assert out.returncode == 2 and "current folder" in out.stderr, out.stderr
    assert (here / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]
