"""Reinforcement-learning environments on swarm_mj's runs (docs/rl.md): a
learned policy takes the planner's place, flown and scored as a planner is.

    from swarm_mj.env import parallel_env
    env = parallel_env("formation-square", model="physical")   # PettingZoo ParallelEnv
    obs, infos = env.reset(seed=0)

    import gymnasium, swarm_mj.env
    env = gymnasium.make("swarm_mj/Swarm-v0", scenario="formation-square", model="ideal")

Needs the `rl` extra: pip install 'swarm-mj[rl]' (gymnasium, pettingzoo).
"""

from __future__ import annotations

try:
    import gymnasium
    import pettingzoo  # noqa: F401
except ImportError as exc:  # pragma: no cover - said as the CLI says a missing extra
    raise ImportError(
        f"swarm_mj.env needs the rl extra ({exc.name} is not installed): pip install 'swarm-mj[rl]'"
    ) from None

from swarm_mj.env.parallel import SwarmParallelEnv
from swarm_mj.env.single import SwarmEnv
from swarm_mj.env.task import ACTIONS, MOVES, REWARD_WEIGHTS, EnvOptions, SwarmTask

ENV_ID = "swarm_mj/Swarm-v0"


def parallel_env(scenario="formation-square", model: str = "ideal", **options) -> SwarmParallelEnv:
    """The PettingZoo ParallelEnv of `scenario` (a built-in name, a TOML path
    or a `Scenario`) on `model` ("ideal" or "physical"); `options`: seed,
    overrides, render_mode and `EnvOptions`' fields."""
    return SwarmParallelEnv(scenario, model, **options)


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="swarm_mj.env.single:SwarmEnv")

__all__ = [
    "ACTIONS",
    "ENV_ID",
    "MOVES",
    "REWARD_WEIGHTS",
    "EnvOptions",
    "SwarmEnv",
    "SwarmParallelEnv",
    "SwarmTask",
    "parallel_env",
]
