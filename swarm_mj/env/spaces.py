"""Gymnasium spaces of a `SwarmTask`'s observations, actions and state (docs/rl.md)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from swarm_mj.env.kernels import NEIGHBOUR, OWN
from swarm_mj.env.task import MOVES, SwarmTask


def observation_space(task: SwarmTask, seed: int | None = None) -> spaces.Box:
    """One agent's observation: (D,) float32; masks in [0, 1], obstacle
    distances within the horizon, the rest unbounded (m, m/s)."""
    low = np.full(task.observation_size, -np.inf, dtype=np.float32)
    high = np.full(task.observation_size, np.inf, dtype=np.float32)
    start = OWN + NEIGHBOUR * task.options.neighbours
    low[OWN + 6 : start : NEIGHBOUR], high[OWN + 6 : start : NEIGHBOUR] = 0.0, 1.0  # masks
    high[start + 3 :: 5] = task.options.horizon  # obstacle distances (signed: may be < 0)
    low[start + 4 :: 5], high[start + 4 :: 5] = 0.0, 1.0  # obstacle masks
    return spaces.Box(low, high, dtype=np.float32, seed=seed)


def action_space(task: SwarmTask, seed: int | None = None) -> spaces.Space:
    """One agent's action: a displacement (m) within +-max_step per axis, a
    velocity (m/s) within +-max_speed, or one of the discrete MOVES."""
    kind = task.options.action
    if kind == "discrete":
        return spaces.Discrete(len(MOVES), seed=seed)
    bound = task.max_step if kind == "displacement" else task.max_speed
    return spaces.Box(-bound, bound, shape=(3,), dtype=np.float32, seed=seed)


def state_space(task: SwarmTask) -> spaces.Box:
    """The global state (8N + 3,) float32 (`SwarmTask.state`)."""
    n = task.n
    low = np.full(task.state_size, -np.inf, dtype=np.float32)
    high = np.full(task.state_size, np.inf, dtype=np.float32)
    low[6 * n : 8 * n], high[6 * n : 8 * n] = 0.0, 1.0  # live agents, leader one-hot
    return spaces.Box(low, high, dtype=np.float32)
