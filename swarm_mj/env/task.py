"""The engine of the RL environments: a scenario's run (swarm_mj/sim/runs.py)
stepped by a policy in the planner's place, with the local observations,
rewards and terminations of docs/rl.md. Pure numpy; the PettingZoo and
Gymnasium wrappers (parallel.py, single.py) only add their spaces and APIs.

The policy proposes each agent's waypoint displacement; the runner guards it
as it guards a planner's (speed bound, safety filter, altitude floor), so a
policy is scored and flown exactly as a planner is: the same run, the same
metrics (`result()`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from swarm_mj.env.kernels import NEIGHBOUR, OWN, distance_terms, local_view, shaping_terms
from swarm_mj.planning.interface import Observation, SwarmPlanner
from swarm_mj.planning.methods import METHODS
from swarm_mj.planning.obstacles import nearest_points
from swarm_mj.planning.planner import obstacle_set, speed_bound
from swarm_mj.planning.repulsion import clip_norm
from swarm_mj.scenario import Scenario, ScenarioError
from swarm_mj.sim import metrics as m
from swarm_mj.sim.models import model as get_model
from swarm_mj.sim.physical import DEFAULT_MAX_SPEED
from swarm_mj.sim.simulate import Result, finish, loaded, open_run, with_planner, with_seed

ACTIONS = ("displacement", "velocity", "discrete")
TERMINATE = ("agent", "all")
# The reward's components (docs/rl.md), each a contribution before its weight.
REWARD_WEIGHTS = {
    "formation": 1.0,  # minus the agent's share of the formation error
    "collision": 10.0,  # minus 1 for a contact that began this iteration
    "clearance": 1.0,  # minus the shortfall below the safety distance, in units of it
    "progress": 1.0,  # the approach to its place by the leader target, in max_step
    "effort": 0.01,  # minus the squared step taken, in units of max_step
}
RENDER_MODES = ("rgb_array",)
RENDER_SIZE = (640, 480)  # rgb_array frames: small, for notebooks and RL loggers
# The discrete moves: stay, then +-x, +-y, +-z by the speed bound's step.
MOVES = np.vstack([np.zeros(3), np.repeat(np.eye(3), 2, axis=0) * np.tile([1.0, -1.0], 3)[:, None]])


@dataclass(frozen=True)
class EnvOptions:
    """What an environment observes, how it acts and how it is scored (docs/rl.md).

    action: "displacement" (m, each agent's next waypoint relative to where it
      is, within +-max_step per axis), "velocity" (m/s, flown for one planner
      period, within +-max_speed) or "discrete" (MOVES: stay or one step along
      an axis). The runner bounds the step's norm by the speed bound.
    neighbours: the k nearest agents that carried messages this iteration
      (within `swarm.comm_range`, after link drops and blackouts), padded.
    obstacles: the nearest known obstacles observed, padded.
    horizon: m, obstacles farther than this are not seen (padding's distance).
    reward: weights of REWARD_WEIGHTS' components (the rest keep their default).
    terminate: a collision or flip ends the episode of the agent ("agent": it
      is lost to the swarm, as a lost vehicle is) or of every agent ("all").
    leader_on_path: in a tracking mission the runner flies the leader along
      the path (as the built-in methods do, `leader_tracks_path`) and its
      action is not used; False: the policy flies the leader too.
    stall: end the episode (truncated) when the run stalls
      (`mission.stall_time`, as `simulate` does); off by default, since a
      learning policy stalls often.
    controller: the physical model's controller (`--controller`).
    """

    action: str = "displacement"
    neighbours: int = 4
    obstacles: int = 2
    horizon: float = 5.0
    reward: dict = field(default_factory=dict)
    terminate: str = "agent"
    leader_on_path: bool = True
    stall: bool = False
    controller: Any = "lqr"

    def __post_init__(self):
        if self.action not in ACTIONS:
            raise ScenarioError(f"action: {self.action!r} is not one of {', '.join(ACTIONS)}")
        if self.terminate not in TERMINATE:
            raise ScenarioError(
                f"terminate: {self.terminate!r} is not one of {', '.join(TERMINATE)}"
            )
        for name in ("neighbours", "obstacles"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ScenarioError(f"{name}: expected a non-negative integer, got {value!r}")
        if not (isinstance(self.horizon, int | float) and self.horizon > 0):
            raise ScenarioError(f"horizon: expected a positive number of m, got {self.horizon!r}")
        if not isinstance(self.reward, dict):
            raise ScenarioError(f"reward: expected a table of weights, got {self.reward!r}")
        for key, value in self.reward.items():
            if key not in REWARD_WEIGHTS:
                raise ScenarioError(
                    f"reward.{key}: not a reward component ({', '.join(REWARD_WEIGHTS)})"
                )
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ScenarioError(f"reward.{key}: expected a number, got {value!r}")

    @property
    def weights(self) -> dict[str, float]:
        return {**REWARD_WEIGHTS, **{k: float(v) for k, v in self.reward.items()}}


class Policy(SwarmPlanner):
    """The planning method of an environment's run: its waypoints come from the
    policy's actions (`SwarmTask.step`), never from `step`."""

    def __init__(self, scenario, initial_positions, rng, **params):
        super().__init__(scenario, initial_positions, rng)

    def step(self, obs: Observation) -> np.ndarray:
        raise RuntimeError("an environment's policy proposes the waypoints (SwarmTask.step)")


def check_render_mode(mode: str | None) -> str | None:
    if mode not in (None, *RENDER_MODES):
        raise ValueError(f"render_mode: {mode!r} is not None or 'rgb_array'")
    return mode


def builtin_policy(task: SwarmTask, name: str = "consensus") -> tuple:
    """(the built-in planning method `name`, the scenario `simulate` flies it
    on) for a reset `task`: the method built as a run of that scenario builds
    it (its flown step in the physical model), for a policy that calls it on
    `task.planner_obs` (the consistency check of docs/rl.md, `bench --env`)."""
    flown = task.scenario.replace(planner=replace(task.scenario.planner, method=name))
    method = METHODS[name](task.entry.prepare(flown), task.start.copy(), np.random.default_rng(0))
    return method, flown


def env_scenario(scenario, *, seed=None, overrides=None) -> Scenario:
    """The scenario an environment runs: loaded (a name, a TOML path or a
    `Scenario`), with `seed`, with the policy as its method, and a speed bound
    (DEFAULT_MAX_SPEED where it sets none, in both models: the action space is
    the same in both)."""
    scenario = loaded(scenario, overrides, seed)
    if speed_bound(scenario) is None:
        scenario = scenario.replace(planner=replace(scenario.planner, max_speed=DEFAULT_MAX_SPEED))
    return with_planner(scenario, Policy)


class SwarmTask:
    """One scenario's episodes, stepped with every agent's action at once.

    obs, info = task.reset(seed)            # (N, D) float32, per-agent info
    obs, reward, terminated, truncated, info = task.step(actions)
      actions: (N, 3) float ("displacement", "velocity") or (N,) int ("discrete");
      reward (N,), terminated (N,) bool, truncated: bool, info: components (N,) each.
    task.live: (N,) the agents whose episode goes on; task.planner_obs: the
    runner's Observation now (planning/interface.py); task.result(): the
    episode's `Result`, scored as `simulate` scores a run.
    """

    def __init__(self, scenario, model: str = "ideal", options: EnvOptions | None = None):
        self.options = options or EnvOptions()
        self.entry = get_model(model)
        self.model = model
        self.base = scenario  # a Scenario from env_scenario
        self.scenario = scenario  # the episode's, as flown, from the first reset
        self.n = scenario.agents
        self.max_speed = speed_bound(scenario)
        self.dt = scenario.planner.dt
        self.max_step = self.max_speed * self.dt
        self.weights = self.options.weights
        self._weights = np.array([self.weights[name] for name in REWARD_WEIGHTS])
        self._pairs = np.zeros((self.n, self.n))  # m, filled each step (kernels.distance_terms)
        self._nearest = np.zeros(self.n)
        self.obstacles = obstacle_set(scenario)  # the known ones: what the agents see
        self.all_obstacles = obstacle_set(scenario, known_only=False)  # what they hit
        k, o = self.options.neighbours, self.options.obstacles
        self.observation_size = OWN + NEIGHBOUR * k + 5 * o
        self.state_size = 8 * self.n + 3
        self.run = None
        self._renderer = None
        self._seeds = np.random.default_rng(scenario.seed)  # unseeded resets draw from it
        self._first = True  # the first unseeded reset flies the scenario's own seed

    # -------------------------------------------------------------- episodes

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]:
        """A new episode: `seed` (None: the scenario's on the first reset, then
        drawn from the last seed's sequence, so every episode is reproducible)."""
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        elif not self._first:
            seed = int(self._seeds.integers(2**31))
        self._first = False
        scenario = self.base if seed is None else with_seed(self.base, seed)
        self.run = open_run(scenario, self.entry, self.options.controller, Policy)
        self.scenario = self.run.scenario  # as flown (the model's defaults)
        method = self.run.planner.method
        method.leader_tracks_path = self.options.leader_on_path
        if not self.options.stall:
            self.run.watch = None
        self.start = self.run.position.copy()
        self.live = np.ones(self.n, dtype=bool)
        self.first_failure = None
        self.planner_obs = self.run.observe()
        self._place = self._places()
        self._distance = _norms(self.run.position - self._place)
        return self._observations(), {}

    def step(self, actions) -> tuple:
        run = self.run
        if run is None:
            raise RuntimeError("step before reset")
        if not self.live.any() or run.done >= self.scenario.iterations:
            raise RuntimeError("the episode is over: reset")
        obs, k = self.planner_obs, run.done
        step = self._displacement(actions)
        step[~self.live] = 0.0
        before = self.run.position.copy()
        stopped = run.advance(obs.positions + step)
        x = self.run.position.copy()
        live = self.live.copy()  # whose episode this step was
        # The distances, once for contacts and rewards: between agents, each
        # agent's to the nearest other live one, to the nearest obstacle surface.
        pairs, nearest = self._pairs, self._nearest
        distance_terms(x, run.planner.active, pairs, nearest)
        obstacle = m.obstacle_distance(x[None], self.all_obstacles)[0]
        touched = self._contacts(x, nearest, obstacle) & live
        flipped = self._flips() & live
        diverged = run.status.get("status") == "diverged"
        flown = run.record.waypoints[k] - before  # the step as the runner guarded it
        reward, parts = self._rewards(x, pairs, nearest, obstacle, flown, touched, live)
        ended = touched | flipped
        if diverged or (ended.any() and self.options.terminate == "all"):
            ended = live.copy()
        truncated = not ended.all() and (stopped or run.done >= self.scenario.iterations)
        self.live = np.zeros(self.n, dtype=bool) if truncated else live & ~ended
        if self.live.any():
            for agent in np.flatnonzero(ended):
                if run.planner.active[agent]:
                    run.planner.lose_agent(int(agent), x)  # a failed vehicle leaves the swarm
            self.planner_obs = run.observe()
            self._place = self._places()
            self._distance = _norms(x - self._place)
        else:  # the last observation: where the episode ended (nothing is asked of it)
            self.planner_obs = self._closing_observation()
        info = dict(parts)
        info["collided"], info["flipped"] = touched, flipped
        return self._observations(), reward, ended, truncated, info

    def render(self, mode: str | None) -> np.ndarray | None:
        """The swarm now as an image (RENDER_SIZE, 3) uint8 for the render mode
        "rgb_array", drawn by the video renderer (swarm_mj/outputs/render.py,
        chase camera); None for no render mode."""
        from swarm_mj.outputs.render import StillRenderer, VideoOptions

        if mode is None:
            return None
        if self.run is None:
            raise RuntimeError("render before reset")
        if self._renderer is None:
            width, height = RENDER_SIZE
            options = VideoOptions(width=width, height=height, camera="chase")
            self._renderer = StillRenderer(self.scenario, self.start, options)
        run, obs = self.run, self.planner_obs
        return self._renderer.draw(
            run.poses(), run.planner.active, obs.links, obs.leader, obs.leader_target,
            run.planner.single_file, obs.slots, run.done * self.dt, run.done,
        )  # fmt: skip

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def result(self) -> Result:
        """The episode so far as `simulate` returns a run: its metrics."""
        return finish(self.run, self.model)

    # -------------------------------------------------------------- actions

    def _displacement(self, actions) -> np.ndarray:
        """(N, 3) m: the waypoint steps the actions ask for, each within the
        speed bound's step (its norm; the Box's corners are clipped to it)."""
        a = np.asarray(actions)
        if self.options.action == "discrete":
            if a.shape != (self.n,) or not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"actions: expected ({self.n},) move indices, got {a.shape}")
            if ((a < 0) | (a >= len(MOVES))).any():
                raise ValueError(f"actions: move indices are 0..{len(MOVES) - 1}")
            return MOVES[a] * self.max_step
        a = np.asarray(a, dtype=float)
        if a.shape != (self.n, 3):
            raise ValueError(f"actions: expected shape ({self.n}, 3), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("actions: NaN or inf")
        step = a * self.dt if self.options.action == "velocity" else a.copy()
        return clip_norm(step, self.max_step)

    # -------------------------------------------------------------- events

    def _contacts(self, x: np.ndarray, nearest: np.ndarray, obstacle: np.ndarray) -> np.ndarray:
        """(N,) bool: the agents in a collision (another agent, an obstacle, the
        ground) that began this iteration: MuJoCo's contacts in the physical
        model, the vehicle spheres at x(k+1) in the ideal model (as the metrics
        count them)."""
        contacts = self.run.contacts
        if contacts is not None:
            touched = contacts.touched.copy()
            contacts.touched[:] = False
            return touched
        near, wall, ground = m.sphere_contacts(nearest, obstacle, x[:, 2], self.run.radius)
        return (near | wall | ground) & self.run.planner.active

    def _flips(self) -> np.ndarray:
        """(N,) bool: the vehicles that flipped or ran away this iteration
        (physical model). The run keeps checking the others: its status keeps
        the first failure, which the metrics report."""
        run, out = self.run, np.zeros(self.n, dtype=bool)
        status = run.status
        if status.get("status") in ("flipped", "runaway") and status is not self.first_failure:
            out[status["agent"]] = True
            if self.first_failure is None:
                self.first_failure = status
            run.status = self.first_failure
            run.healthy = True  # the lost vehicle is no longer checked (not live)
        return out

    # -------------------------------------------------------------- rewards

    def _places(self) -> np.ndarray:
        """(N, 3) m: each agent's place this iteration: the leader target
        shifted by its slot's offset from the leader's slot."""
        obs = self.planner_obs
        return obs.leader_target + (obs.slots - obs.slots[obs.leader])

    def _rewards(self, x, pairs, nearest, obstacle, flown, touched, live) -> tuple:
        """(N,) rewards of the live agents, and each component (REWARD_WEIGHTS)
        before its weight, at x(k+1) after the guarded steps `flown` (N, 3);
        `pairs` (N, N), `nearest` (N,) and `obstacle` (N,) are the agents'
        distances (m) from each other, from the nearest other active agent and
        from the nearest obstacle surface."""
        run, planner = self.run, self.run.planner
        parts = np.zeros((len(REWARD_WEIGHTS), self.n))  # rows in REWARD_WEIGHTS' order
        formation, collision = parts[0], parts[1]
        if self.scenario.swarm.formation != "none":  # each agent's share of the formation error
            formation -= m.agent_formation_errors(x, planner.desired, planner.active, pairs)
        collision -= touched
        shaping_terms(
            x, self._place, self._distance, flown, nearest, obstacle - run.radius,
            self.scenario.swarm.safety_distance, self.max_step, parts[2:],
        )  # fmt: skip
        parts *= live
        return self._weights @ parts, dict(zip(REWARD_WEIGHTS, parts, strict=True))

    # -------------------------------------------------------------- observations

    def _observations(self) -> np.ndarray:
        """(N, D) float32, per agent (docs/rl.md; kernels.local_view): own
        position and velocity, leader flag, leader target and own place
        relative to the agent, the k nearest neighbours that carried messages
        (relative position and velocity, mask), the nearest known obstacles
        (relative nearest surface point, distance, mask); zeros for an agent
        whose episode has ended."""
        obs, n = self.planner_obs, self.n
        out = np.zeros((n, self.observation_size))
        local = OWN + NEIGHBOUR * self.options.neighbours
        local_view(
            obs.positions, obs.velocities, obs.leader, obs.leader_target, obs.slots,
            np.ascontiguousarray(obs.links, dtype=np.int64), self.live, out[:, :local],
        )  # fmt: skip
        if self.options.obstacles:
            out[:, local:] = np.where(self.live[:, None], self._obstacle_view(obs.positions), 0.0)
        return out.astype(np.float32)

    def _obstacle_view(self, x: np.ndarray) -> np.ndarray:
        """(N, 5o): the o nearest known obstacles within the horizon, nearest
        first: the nearest surface point relative to the agent, the signed
        distance, 1; padded with zeros at the horizon's distance."""
        o, horizon, n = self.options.obstacles, self.options.horizon, self.n
        view = np.zeros((n, o, 5))
        view[:, :, 3] = horizon
        if self.obstacles.count:
            surface, dist = nearest_points(x, self.obstacles)  # (N, M, 3), (N, M)
            order = np.argsort(dist, axis=1, kind="stable")[:, :o]
            d = np.take_along_axis(dist, order, axis=1)
            seen = d <= horizon
            rel = np.take_along_axis(surface, order[..., None], axis=1) - x[:, None]
            count = order.shape[1]
            view[:, :count, :3] = np.where(seen[..., None], rel, 0.0)
            view[:, :count, 3] = np.where(seen, d, horizon)
            view[:, :count, 4] = seen
        return view.reshape(n, -1)

    def state(self) -> np.ndarray:
        """The global state (8N + 3,) float32, for centralised critics: every
        position and velocity (true), the live agents, the leader (one-hot)
        and the leader target."""
        obs, n = self.planner_obs, self.n
        lead = np.zeros(n)
        lead[obs.leader] = 1.0
        parts = [self.run.position.ravel(), self.run.velocity.ravel(), self.live, lead]
        return np.concatenate([*parts, obs.leader_target]).astype(np.float32)

    def _closing_observation(self) -> Observation:
        """The observation at the episode's end, made without opening an
        iteration: the last one's, at the positions reached."""
        x = self.run.position.copy()
        last = self.planner_obs
        velocities = (x - last.positions) / self.dt
        for a in (x, velocities):
            a.flags.writeable = False  # read-only, as the runner's (and one compiled signature)
        return replace(last, positions=x, velocities=velocities, iteration=self.run.done)


def _norms(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", a, a))
