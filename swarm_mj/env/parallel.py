"""The PettingZoo `ParallelEnv`: one agent per vehicle ("uav_0", ...), each
acting for its own waypoint (docs/rl.md)."""

from __future__ import annotations

import numpy as np
from pettingzoo import ParallelEnv

from swarm_mj.env import spaces as sp
from swarm_mj.env.task import RENDER_MODES, EnvOptions, SwarmTask, check_render_mode, env_scenario


class SwarmParallelEnv(ParallelEnv):
    """A swarm_mj scenario as a PettingZoo parallel environment.

    `parallel_env(scenario, model, seed=..., overrides=..., render_mode=...,
    **options)`: `options` are `EnvOptions`' fields. `env.task` is the engine
    (swarm_mj/env/task.py): `env.task.result()` gives the episode's metrics
    as `simulate` does.
    """

    metadata = {
        "name": "swarm_mj_v0",
        "render_modes": list(RENDER_MODES),
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario="formation-square",
        model: str = "ideal",
        *,
        seed: int | None = None,
        overrides=None,
        render_mode: str | None = None,
        **options,
    ):
        self.render_mode = check_render_mode(render_mode)
        self.task = SwarmTask(
            env_scenario(scenario, seed=seed, overrides=overrides), model, EnvOptions(**options)
        )
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.task.dt)}
        self.possible_agents = [f"uav_{i}" for i in range(self.task.n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        # One space object per agent, the same at every call (PettingZoo seeds each).
        agents = self.possible_agents
        self._observation_spaces = {a: sp.observation_space(self.task) for a in agents}
        self._action_spaces = {a: sp.action_space(self.task) for a in agents}
        self.state_space = sp.state_space(self.task)

    def observation_space(self, agent: str):
        return self._observation_spaces[agent]

    def action_space(self, agent: str):
        return self._action_spaces[agent]

    @property
    def scenario(self):
        """The scenario as the episode flies it."""
        return self.task.scenario

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, _ = self.task.reset(seed)
        self.agents = list(self.possible_agents)
        return {a: obs[i] for i, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions: dict):
        task, agents = self.task, self.agents
        missing = [a for a in agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for {', '.join(missing)}")
        if task.options.action == "discrete":
            joint = np.zeros(task.n, dtype=np.int64)
        else:
            joint = np.zeros((task.n, 3))
        for a in agents:
            joint[self._index[a]] = actions[a]
        obs, reward, ended, truncated, info = task.step(joint)
        # Python numbers, each array converted once (infos compare and print plainly).
        columns = {k: v.tolist() for k, v in info.items()}
        rewards, ends = reward.tolist(), ended.tolist()
        rows = [(a, self._index[a]) for a in agents]
        out = (
            {a: obs[i] for a, i in rows},
            {a: rewards[i] for a, i in rows},
            {a: ends[i] for a, i in rows},
            dict.fromkeys(agents, bool(truncated)),
            {a: {k: c[i] for k, c in columns.items()} for a, i in rows},
        )
        self.agents = [a for a in agents if task.live[self._index[a]]]
        return out

    def state(self) -> np.ndarray:
        return self.task.state()

    def render(self):
        return self.task.render(self.render_mode)

    def close(self) -> None:
        self.task.close()
