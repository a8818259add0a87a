"""The Gymnasium single-agent view: every vehicle's action at once, the agents'
observations and actions concatenated ("swarm_mj/Swarm-v0", docs/rl.md)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from swarm_mj.env import spaces as sp
from swarm_mj.env.task import RENDER_MODES, EnvOptions, SwarmTask, check_render_mode, env_scenario


class SwarmEnv(gym.Env):
    """The whole swarm as one Gymnasium agent.

    Observation (N x D,) float32: the agents' local observations, agent by
    agent; action (N x 3,) (or MultiDiscrete for discrete moves); reward: the
    sum of the live agents' rewards; the episode terminates when every agent's
    has ended (by default at the first collision or flip: terminate = "all").
    `info` holds each reward component summed over the agents.
    """

    metadata = {"render_modes": list(RENDER_MODES)}

    def __init__(
        self,
        scenario="formation-square",
        model: str = "ideal",
        *,
        seed: int | None = None,
        overrides=None,
        render_mode: str | None = None,
        terminate: str = "all",
        **options,
    ):
        self.render_mode = check_render_mode(render_mode)
        scenario = env_scenario(scenario, seed=seed, overrides=overrides)
        self.task = SwarmTask(scenario, model, EnvOptions(terminate=terminate, **options))
        n = self.task.n
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.task.dt)}
        one = sp.observation_space(self.task)
        self.observation_space = spaces.Box(
            np.tile(one.low, n), np.tile(one.high, n), dtype=np.float32
        )
        act = sp.action_space(self.task)
        if isinstance(act, spaces.Discrete):
            self.action_space = spaces.MultiDiscrete(np.full(n, act.n))
        else:
            self.action_space = spaces.Box(
                np.tile(act.low, n), np.tile(act.high, n), dtype=np.float32
            )

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # Gymnasium's generator: seeded as the episode
        obs, _ = self.task.reset(seed)
        return obs.ravel(), {}

    def step(self, action):
        task = self.task
        a = np.asarray(action)
        joint = a.astype(np.int64) if task.options.action == "discrete" else a.reshape(task.n, 3)
        live = task.live.copy()
        obs, reward, ended, truncated, parts = task.step(joint)
        info = {k: float(np.sum(v[live])) for k, v in parts.items() if v.dtype != bool}
        info.update({k: int(np.count_nonzero(v)) for k, v in parts.items() if v.dtype == bool})
        terminated = bool(not task.live.any() and not truncated)
        return obs.ravel(), float(reward.sum()), terminated, bool(truncated), info

    def render(self):
        return self.task.render(self.render_mode)

    def close(self) -> None:
        self.task.close()
