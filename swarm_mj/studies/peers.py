"""Peer simulators timed beside swarm-mj (`swarm-mj bench --against NAME`).

Each runs in a child process of the same interpreter: Crazyflow must be
imported before SciPy with `SCIPY_ARRAY_API=1` set, which would change SciPy
for swarm-mj's own run if it shared the process.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

from swarm_mj.common.errors import ScenarioError

PEERS = ("crazyflow",)
INSTALL = "pip install -e '.[peers]' (or: pip install crazyflow)"


def check_available(name: str) -> None:
    """Refuse, in one line, a peer that is not installed."""
    if importlib.util.find_spec(name) is None:
        raise ScenarioError(f"--against {name}: {name} is not installed; {INSTALL}")


def crazyflow_steps_per_second(positions, seconds: float, repeats: int, rate_hz: int) -> dict:
    """Crazyflow's jitted closed loop (its Mellinger state controller at its
    own rates, `Sim.step` over the whole run in one `jax.lax.scan`, no
    contacts) hovering at `positions` ((N, 3) m) at `rate_hz` physics steps
    per second: {"steps_per_s": median of `repeats` after a compiling warm-up,
    "hover_error_m": the largest distance from the grid at the end}."""
    check_available("crazyflow")
    env = {**os.environ, "SCIPY_ARRAY_API": "1", "JAX_PLATFORMS": "cpu"}
    grid = json.dumps(np.asarray(positions, float).tolist())
    cmd = [sys.executable, "-m", __name__, "crazyflow", grid, str(seconds)]
    cmd += [str(repeats), str(rate_hz)]
    # In a folder of its own: MuJoCo writes MUJOCO_LOG.TXT into the working
    # folder on Crazyflow's model warnings.
    with tempfile.TemporaryDirectory() as folder:
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=folder)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"crazyflow failed: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _crazyflow(pos: np.ndarray, seconds: float, repeats: int, rate_hz: int) -> dict:
    import statistics
    import time

    import crazyflow  # noqa: F401 - first, before anything imports SciPy
    import jax
    import jax.numpy as jnp
    from crazyflow.control import Control
    from crazyflow.sim import Sim

    agents = len(pos)
    sim = Sim(n_worlds=1, n_drones=agents, control=Control.state, freq=rate_hz, device="cpu")
    sim.reset()
    states = sim.data.states
    sim.data = sim.data.replace(
        states=states.replace(pos=jnp.asarray(pos, dtype=states.pos.dtype)[None])
    )
    # Crazyflow's full state command: x y z, velocity, acceleration, the
    # attitude quaternion xyzw (only its yaw is used) and body rates.
    cmd = np.zeros((1, agents, 16))
    cmd[0, :, :3] = pos
    cmd[0, :, 12] = 1.0
    sim.state_control(cmd)
    steps = max(1, round(seconds * rate_hz))
    for _ in range(2):  # compiles the scan; the second call, on data a step has flagged, again
        sim.step(steps)
        jax.block_until_ready(sim.data.states.pos)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        sim.step(steps)
        jax.block_until_ready(sim.data.states.pos)
        rates.append(steps / (time.perf_counter() - start))
    error = float(np.linalg.norm(np.asarray(sim.data.states.pos[0]) - pos, axis=1).max())
    return {"steps_per_s": statistics.median(rates), "hover_error_m": error}


if __name__ == "__main__":
    name, grid, seconds, repeats, rate = sys.argv[1:6]
    assert name == "crazyflow", name
    pos = np.array(json.loads(grid), dtype=float)
    print(json.dumps(_crazyflow(pos, float(seconds), int(repeats), int(rate))))
