"""models/ and the built-in scenarios are found from an installed wheel too."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_mj.common.paths import models_dir, vehicle_path

ROOT = Path(__file__).resolve().parent.parent


def test_models_found_in_the_checkout():
    assert models_dir() == ROOT / "models"
    assert vehicle_path("crazyflie").is_file()


def test_models_and_scenarios_found_from_an_installed_wheel(tmp_path):
    wheels, target = tmp_path / "wheels", tmp_path / "site"
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(ROOT),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = wheels.glob("swarm_mj-*.whl")
    install = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(target),
            str(wheel),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert install.returncode == 0, install.stderr[-2000:]
    code = (
        "import swarm_mj, swarm_mj.common.paths as p;"
        f"assert swarm_mj.__file__.startswith({str(target)!r}), swarm_mj.__file__;"
        f"assert str(p.models_dir()).startswith({str(target)!r}), p.models_dir();"
        "assert p.vehicle_path('crazyflie').is_file();"
        "r = swarm_mj.simulate('formation-square', overrides={'iterations': 5});"
        "print(r.metrics['vehicle_radius'])"
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    run = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert float(run.stdout) == pytest.approx(0.0667, abs=1e-4)
