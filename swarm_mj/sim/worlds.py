"""Many worlds per process: K physical runs of the same shape flown together.

For sweeps and Monte Carlo: K scenarios (seeds, grid points) with the same
vehicle, swarm size, physics and planner steps, speed bound and controller go
into one MuJoCo scene, K swarms that cannot touch (each world's vehicles and
obstacles have a collision bit of their own; the floor has all of them),
stepped by one `mj_step` and one compiled control loop over all K N vehicles
(`kernels.fly`). Each world keeps what makes it a run of its own: its planner
(run in Python, world by world), its random streams, its record, contacts,
stall watch, status and scores, read from its vehicles alone. Without
contacts between its vehicles and the others' (there are none: the bits) and
with MuJoCo's per-tree dynamics, a world's motion is its single run's, bit
for bit (tests/test_worlds.py): its metrics equal `simulate`'s.

Blocks of at most MAX_WORLDS worlds (one collision bit each) fly in threads:
the compiled loop releases the GIL while it steps, so one block's planners
run while another's physics does.

    results = fly_worlds([scenario.replace(seed=s) for s in range(64)], "lqr")

A scenario a world cannot fly as its single run would (noisy or delayed
sensing, a user's controller; `batchable` says why) is flown by `simulate`,
and so is a block whose physics went unstable (MuJoCo resets the whole
scene's state: every world of the block is flown again alone).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from swarm_mj.common.errors import UserCodeError
from swarm_mj.common.machine import cores
from swarm_mj.common.paths import vehicle_path
from swarm_mj.planning.planner import speed_bound
from swarm_mj.scenario import Scenario
from swarm_mj.sim.contacts import ContactCounter
from swarm_mj.sim.faults import Wind
from swarm_mj.sim.kernels import OK, UNSTABLE
from swarm_mj.sim.metrics import slot_residuals
from swarm_mj.sim.models import model as get_model
from swarm_mj.sim.physical import (
    RECORD_HZ,
    _bind,
    _bind_mujoco,
    _builtin_loop,
    _diverged_agent,
    _loop_fly,
    _loop_step,
    _vehicle_model,
    failure,
    physical_metrics,
    state_arrays,
    with_earlier,
)
from swarm_mj.sim.planners import ask, new_planner
from swarm_mj.sim.record import IterationRecord, StateRecord
from swarm_mj.sim.simulate import Result, finish, simulate, start_of
from swarm_mj.sim.stall import StallWatch
from swarm_mj.sim.streams import STREAM_WIND
from swarm_mj.sim.user_controller import is_user_controller

# Worlds per scene: one collision bit each of MuJoCo's 32 (contype and
# conaffinity are ints), the floor's bit pattern has all of them.
MAX_WORLDS = 30
ALL_WORLDS = (1 << MAX_WORLDS) - 1


class _Alone(Exception):
    """The block cannot fly as one (MuJoCo reset its state, its vehicle file
    has collision bits of its own, no compiled MuJoCo step): its worlds are
    flown alone."""


def batchable(scenario: Scenario, controller) -> str | None:
    """Why `scenario` cannot be a world of a block (None: it can)."""
    f = scenario.faults
    if is_user_controller(controller):
        return "a user's controller runs per physics step in Python"
    if f.position_noise > 0 or f.velocity_noise > 0 or f.measurement_delay > 0:
        return "noisy or delayed sensing runs per physics step in Python"
    return None


def block_key(scenario: Scenario, controller: str) -> tuple:
    """Scenarios with the same key can share a scene and a control loop."""
    return (
        str(vehicle_path(scenario.swarm.vehicle)),
        scenario.agents,
        scenario.physics.timestep,
        scenario.planner.dt,
        speed_bound(scenario),
        controller,
    )


def fly_worlds(
    scenarios: list[Scenario], controller: str = "lqr", *, threads: int | None = None
) -> list[Result]:
    """The physical runs of `scenarios`, in their order, as `simulate` returns
    them: blocks of worlds where they can share a scene (`block_key`), each
    alone otherwise. `threads`: blocks flown side by side (default: one per
    core)."""
    entry = get_model("physical")
    prepared = [start_of(s, entry) for s in scenarios]
    results: list[Result | None] = [None] * len(scenarios)
    groups: dict[tuple, list[int]] = {}
    for i, (scenario, *_rest) in enumerate(prepared):
        if batchable(scenario, controller) is None:
            groups.setdefault(block_key(scenario, controller), []).append(i)
        else:
            results[i] = simulate(scenario, "physical", controller=controller)
    blocks = []
    for members in groups.values():
        # Even blocks: K worlds over ceil(K / MAX_WORLDS) scenes.
        count = -(-len(members) // MAX_WORLDS)
        blocks += [members[b::count] for b in range(count)]
    threads = threads or min(len(blocks), cores())

    def fly_block(members: list[int]) -> list[tuple[int, Result]]:
        try:
            block = _Block([prepared[i] for i in members], controller)
            return list(zip(members, block.fly(), strict=True))
        except _Alone:
            return [
                (i, simulate(prepared[i][0], "physical", controller=controller)) for i in members
            ]

    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        for done in pool.map(fly_block, blocks):
            for i, result in done:
                results[i] = result
    return results


# ------------------------------------------------------------------ a block of worlds


@dataclass
class _World:
    """One run of a block: the part of the scene that is its own (its vehicles
    `agents`, a slice of the block's) and everything a run keeps."""

    scenario: Scenario
    radius: float
    agents: slice
    planner: object
    watch: object
    record: IterationRecord
    contacts: ContactCounter
    wind: Wind
    status: dict
    done: int = 0
    healthy: bool = True
    finished: bool = False
    scores: tuple = (0.0, 0, 0)  # the tracking accumulators at its last iteration
    metrics: dict | None = None  # the physical model's own, when it finished

    states: StateRecord | None = None  # the block's, all worlds' vehicles

    def outcome(self) -> tuple:
        """(trajectory, planner, status, contacts, extra), as PhysicalRun's:
        the block's state samples of its vehicles, up to its last iteration."""
        trajectory = self.record.as_dict(self.planner.slots, self.done)
        end = self.done * self.scenario.planner.dt + 1e-9
        sampled = self.states.arrays(self.agents, end)
        return (
            state_arrays(trajectory, sampled), self.planner, self.status,
            self.contacts.summary(), dict(self.metrics),
        )  # fmt: skip


class _Block:
    """K worlds in one scene, flown iteration by iteration together."""

    def __init__(self, prepared: list[tuple], controller: str):
        import mujoco

        from swarm_mj.sim.scene import build_swarm_scene

        t_setup = time.perf_counter()
        first = prepared[0][0]
        self.controller = controller
        n = first.agents
        starts = np.concatenate([x0 for *_rest, x0 in prepared])
        obstacles = [o for scenario, *_rest in prepared for o in scenario.all_obstacles]
        path = vehicle_path(first.swarm.vehicle)
        scene = build_swarm_scene(path, starts, tuple(obstacles), visual=False)
        self.scene, self.model = scene, scene.model
        dt = first.physics.timestep
        self.model.opt.timestep = dt
        self._separate(prepared)
        self.data = mujoco.MjData(self.model)
        self.dt, self.steps = dt, round(first.planner.dt / dt)
        self.pos_idx = scene.qpos_adr[:, None] + np.arange(3)
        self.vel_idx = scene.qvel_adr[:, None] + np.arange(3)
        mujoco.mj_forward(self.model, self.data)
        self.loop = _builtin_loop(first, controller, _vehicle_model(first), scene, starts, dt)
        self.warnings = self.data.warning.number
        _bind(self.loop, self.data, self.warnings)
        if not _bind_mujoco(self.loop, self.model, self.data, scene):
            raise _Alone  # no compiled MuJoCo step here: fly each alone
        self.record_every = max(1, round(1.0 / (RECORD_HZ * dt)))
        self.worlds = []
        obstacle_start = 0
        for w, (scenario, radius, streams, x0) in enumerate(prepared):
            agents = slice(w * n, (w + 1) * n)
            planner = new_planner(scenario, x0, streams, None)
            count = len(scenario.all_obstacles)
            own = replace(
                scene,
                geom_agent=np.where(
                    (scene.geom_agent >= agents.start) & (scene.geom_agent < agents.stop),
                    scene.geom_agent - agents.start,
                    -1,
                ),
                obstacle_geoms=scene.obstacle_geoms[obstacle_start : obstacle_start + count],
            )
            obstacle_start += count
            for d in scenario.faults.motor_degradation:
                self.loop.efficiency[agents.start + d.agent, d.motor] = d.factor
            self.worlds.append(
                _World(
                    scenario=scenario,
                    radius=radius,
                    agents=agents,
                    planner=planner,
                    watch=StallWatch.of(scenario, planner),
                    record=IterationRecord(scenario.iterations, n, scenario.planner.dt, x0),
                    contacts=ContactCounter(own, dt, self.steps),
                    wind=Wind(scenario.faults.wind, n, dt, streams[STREAM_WIND]),
                    status={"status": "ok"},
                )
            )
        # Each world's scores on its first vehicle.
        self.loop.state["score_into"] = np.arange(len(starts)) // n * n
        self.waypoints = starts.copy()
        self.live = np.ones(len(starts), dtype=bool)
        self.windy = any(not w.wind.calm for w in self.worlds)
        iterations = max(w.scenario.iterations for w in self.worlds)
        self.states = StateRecord(iterations * self.steps // self.record_every + 1, len(starts))
        for w in self.worlds:
            w.states = self.states
        self.setup_s = time.perf_counter() - t_setup

    def _separate(self, prepared) -> None:
        """Each world's own collision bit on its vehicles' and obstacles'
        colliding geoms; every bit on the floor. A vehicle file with bits of
        its own (to keep its parts apart) cannot be told apart so."""
        m, scene = self.model, self.scene
        n = prepared[0][0].agents
        colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        mine = colliding & (scene.geom_agent >= 0)
        if (
            not np.all(m.geom_contype[mine] == m.geom_conaffinity[mine])
            or np.unique(m.geom_contype[mine]).size > 1
        ):
            raise _Alone
        bits = np.zeros(m.ngeom, dtype=np.int64)
        bits[mine] = 1 << (scene.geom_agent[mine] // n)
        k = 0
        for w, (scenario, *_rest) in enumerate(prepared):
            for _ in scenario.all_obstacles:
                bits[scene.obstacle_geoms[k]] = 1 << w
                k += 1
        bits[scene.floor_geom] = ALL_WORLDS
        keep = colliding & (bits != 0)
        m.geom_contype[keep] = bits[keep]
        m.geom_conaffinity[keep] = bits[keep]
        # MuJoCo's broad phase filters by each body's bits too (the OR of its
        # geoms', set when compiled): without them the worlds' contacts are lost.
        for field in ("contype", "conaffinity"):
            body = np.zeros(m.nbody, dtype=np.int64)
            np.bitwise_or.at(body, m.geom_bodyid, getattr(m, f"geom_{field}").astype(np.int64))
            getattr(m, f"body_{field}")[:] = body

    # -------------------------------------------------------------- flying

    def fly(self) -> list[Result]:
        t_loop = time.perf_counter()
        iterations = max(w.scenario.iterations for w in self.worlds)
        for k in range(iterations):
            self._plan(k)
            self._fly_period(k)
            if (
                _diverged_agent(self.data, self.scene.qpos_adr, self.scene.qvel_adr, self.warnings)
                is not None
            ):
                raise _Alone
            running = [w for w in self.worlds if not w.finished]
            residuals = self._slot_residuals(running)
            for w in running:
                self._reached(w, k, residuals.get(id(w)))
            if all(w.finished for w in self.worlds):
                break
        wall = (time.perf_counter() - t_loop) / len(self.worlds)
        setup = self.setup_s / len(self.worlds)
        return [finish(w, "physical", setup_s=setup, wall_s=wall) for w in self.worlds]

    def _plan(self, k: int) -> None:
        """Every running world's waypoints from its measured state, then the
        first step's commands for all."""
        for w in self.worlds:
            if w.finished:
                continue
            a = w.agents
            position, velocity = self.data.qpos[self.pos_idx[a]], self.data.qvel[self.vel_idx[a]]
            planner = w.planner
            try:
                out = planner.advance(ask(planner, planner.observe(position, velocity)))
            except UserCodeError as exc:  # a user's planner raised: the world ends there
                w.status = with_earlier(exc.status(w.done), w.status)
                self._end(w)
                continue
            w.record.step(k, out)
            self.waypoints[a] = out.positions
            self.live[a] = planner.active
        self.loop.set_live(self.live)
        self.loop.new_waypoint(self.waypoints)
        _loop_step(self.loop, score=False, control=True, measured=False, check=False)

    def _fly_period(self, k: int) -> None:
        steps = self.steps
        gusts = None
        if self.windy:
            gusts = np.zeros((steps, len(self.live), 3))
            for w in self.worlds:
                if not w.wind.calm:
                    gusts[:, w.agents] = np.stack([w.wind.step().copy() for _ in range(steps)])
        s = 0
        while s < steps:
            touching = any(w.contacts.previous for w in self.worlds)
            check = any(w.healthy and not w.finished for w in self.worlds)
            s, code, agent = _loop_fly(
                self.loop, s, steps, k * steps, self.record_every,
                touching=touching, check=check, wind=gusts, states=self.states,
            )  # fmt: skip
            if code == UNSTABLE:
                raise _Alone
            self._after_step(k, k * steps + s + 1, code, agent)
            s += 1

    def _after_step(self, k: int, step: int, code: int, agent: int) -> None:
        data, n = self.data, self.worlds[0].scenario.agents
        if code != OK:
            w = self.worlds[agent // n]
            w.healthy = False
            self.loop.state["watched"][w.agents] = 0.0  # as a run stops looking
            position = data.qpos[self.pos_idx[agent]]
            w.status = failure(code, k, agent % n, step * self.dt, position)
        for w in self.worlds:  # the compiled loop has sampled the state
            if not w.finished and (data.ncon or w.contacts.previous):
                w.contacts.update(data, step, self.live[w.agents])

    def _slot_residuals(self, running: list[_World]) -> dict[int, np.ndarray]:
        """The stall watches' slot residuals of the `running` worlds, fitted in
        one call for all (`metrics.slot_residuals`, each world's own bits):
        {id(world): (N,) m}."""
        fitted = [w for w in running if w.watch is not None and w.watch.fits_slots]
        if not fitted:
            return {}
        residuals = slot_residuals(
            np.stack([self.data.qpos[self.pos_idx[w.agents]] for w in fitted]),
            np.stack([w.planner.slots for w in fitted]),
            np.stack([w.planner.active for w in fitted]),
        )
        return {id(w): r for w, r in zip(fitted, residuals, strict=True)}

    def _reached(self, w: _World, k: int, residuals: np.ndarray | None = None) -> None:
        position = self.data.qpos[self.pos_idx[w.agents]]
        w.record.reached(k, position, w.planner.active)
        w.done = k + 1
        w.scores = self.loop.accumulators(w.agents.start)
        stalled = None if w.watch is None else w.watch.update(w.done, position, residuals)
        if stalled is not None:
            w.status = with_earlier(stalled, w.status)
            self._end(w)
        elif w.done >= w.scenario.iterations:
            self._end(w)

    def _end(self, w: _World) -> None:
        """The world's run is over: its scores are kept, its vehicles hover
        at their last waypoints (apart from the others') until the block ends."""
        w.finished = True
        w.metrics = physical_metrics(w.scores, self.controller, self.dt, self.data)
        self.loop.state["watched"][w.agents] = 0.0
