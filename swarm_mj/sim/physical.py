"""The physical model: the planner's waypoints flown by MJCF quadrotors in MuJoCo.

Each planner iteration reads the measured positions from MuJoCo (closed loop),
produces waypoints under the speed bound, and the controller tracks the
reference between them for one planner period at the physics rate: the
compiled step of `swarm_mj.sim.kernels` (reference, control law, mixer, rotor
wrench and lag through `xfrc_applied`, scoring: the numpy modules
transcribed, O(N)) and `mj_step`, a whole period in one compiled call
(`kernels.fly`) unless the sensing is faulty. Collisions are
counted from MuJoCo's contacts; a vehicle that flips or a state that diverges
is reported in the metrics' `status`.
"""

from __future__ import annotations

import numpy as np

from controllers import CONTROLLERS
from controllers.estimator import ACCEL_NOISE, KalmanFilter
from controllers.mixer import mix
from controllers.reference import acceleration_limit
from controllers.vehicle import VehicleError, vehicle_params
from swarm_mj.common.paths import vehicle_path
from swarm_mj.planning.planner import Planner
from swarm_mj.scenario import Scenario, ScenarioError
from swarm_mj.sim.faults import Sensor, Wind
from swarm_mj.sim.kernels import FLIPPED, OK, UNSTABLE, FlightLoop
from swarm_mj.sim.record import IterationRecord

# Speed bound (m/s) for physical runs whose scenario sets none: the paper's
# unbounded jumps cannot be flown; 1.5 m/s is above the tracking paths' peak speed (1.3).
DEFAULT_MAX_SPEED = 1.5
RECORD_HZ = 50.0  # rate of the full-state record (for videos)
FAR_FROM_REFERENCE = 0.15  # m, Crazyswarm2's simulated-flight tolerance
RUNAWAY_SPEED = 50.0  # m/s: no quadrotor of this kind flies this fast (a runaway)
RUNAWAY_DISTANCE = 10.0  # m from its reference: the controller has lost the vehicle
CONTACT_DEBOUNCE = 0.02  # s: a contact lost for less than this and found again is the same one


# Consensus gain for physical runs whose scenario sets no planner.step. The
# paper's full jump (gain 1, eq 4) makes followers answer each other's lag: fed
# with measured positions that trail their waypoints, two followers of a
# 3-vehicle swarm ping-pong by about 10 cm every iteration (formation error
# over the last quarter 0.086 after the corridor's leader is lost, LQR). At
# 0.7 it is 0.000 (0.5 too), and over the built-in scenarios the tracking
# RMSE falls 10-35% with both controllers (`python scripts/physical_check.py
# --set planner.step=1.0` gives the numbers at the full jump).
DEFAULT_CONSENSUS_GAIN = 0.7


def physical_defaults(scenario: Scenario) -> dict[str, float]:
    """The planner values the physical model flies where the scenario sets none."""
    pl = scenario.planner
    out = {}
    if pl.max_speed is None:
        out["max_speed"] = DEFAULT_MAX_SPEED
    if pl.method == "consensus" and pl.step is None:
        out["step"] = DEFAULT_CONSENSUS_GAIN
    return out


def physical_scenario(scenario: Scenario) -> Scenario:
    """The scenario as flown: with a speed bound and a consensus gain if it has none."""
    added = physical_defaults(scenario)
    if not added:
        return scenario
    planner = scenario.planner.__class__(**{**scenario.planner.__dict__, **added})
    return scenario.replace(planner=planner)


def check_vehicle(scenario: Scenario) -> None:
    """Refuse a vehicle MJCF the controllers cannot fly (see controllers/vehicle.py),
    and a degraded motor the vehicle does not have."""
    import mujoco

    path = vehicle_path(scenario.swarm.vehicle)
    try:
        params = vehicle_params(mujoco.MjModel.from_xml_path(str(path)))
    except VehicleError as exc:
        raise ScenarioError(f"{scenario.source}: swarm.vehicle: {path}: {exc}") from None
    rotors = params.rotor_names
    for i, d in enumerate(scenario.faults.motor_degradation):
        if d.motor >= len(rotors):
            raise ScenarioError(
                f"{scenario.source}: faults.motor_degradation[{i}].motor: must be < "
                f"{len(rotors)} (the vehicle's rotors: {', '.join(rotors)}), got {d.motor}"
            )


def run_physical(scenario: Scenario, controller: str, x0: np.ndarray, streams, progress=None):
    """Fly the scenario; returns (trajectory, planner, status, contacts, extra metrics).

    `streams`: the run's random generators (`swarm_mj.sim.streams.random_streams`).
    """
    import time

    import mujoco

    from swarm_mj.sim.scene import build_swarm_scene
    from swarm_mj.sim.streams import STREAM_LEADER, STREAM_LINKS, STREAM_NOISE, STREAM_WIND

    t_setup = time.perf_counter()

    if controller not in CONTROLLERS:
        raise ScenarioError(CONTROLLERS.unknown(controller))
    path = vehicle_path(scenario.swarm.vehicle)
    vehicle = mujoco.MjModel.from_xml_path(str(path))
    timestep = scenario.physics.timestep or vehicle.opt.timestep
    vehicle.opt.timestep = timestep  # the controllers are designed for the step they run at
    scene = build_swarm_scene(path, x0, scenario.obstacles, visual=False)  # see its doc
    model = scene.model
    model.opt.timestep = timestep
    data = mujoco.MjData(model)
    n, dt = len(x0), model.opt.timestep
    steps = round(scenario.planner.dt / dt)
    if steps < 1 or abs(steps * dt - scenario.planner.dt) > 1e-9:
        raise ScenarioError(
            f"{scenario.source}: planner.dt: {scenario.planner.dt:g} s is not a whole number "
            f"of physics steps ({dt:g} s)"
        )
    pos_idx = scene.qpos_adr[:, None] + np.arange(3)
    quat_idx = scene.qpos_adr[:, None] + np.arange(3, 7)
    vel_idx = scene.qvel_adr[:, None] + np.arange(3)
    mujoco.mj_forward(model, data)

    params = vehicle_params(vehicle)
    design = CONTROLLERS[controller].design(vehicle)
    adr = np.column_stack([scene.qpos_adr, scene.qvel_adr, scene.body_ids])
    loop = FlightLoop(
        controller,
        design,
        params,
        data.qpos[pos_idx],
        adr,
        dt,
        scenario.planner.dt,
        scenario.planner.max_speed,
        acceleration_limit(params),
        far=FAR_FROM_REFERENCE,
        runaway_speed=RUNAWAY_SPEED,
        runaway_distance=RUNAWAY_DISTANCE,
    )
    faults = scenario.faults
    for d in faults.motor_degradation:
        loop.efficiency[d.agent, d.motor] = d.factor
    wind = Wind(faults.wind, n, dt, streams[STREAM_WIND])
    delay = round(faults.measurement_delay / dt)
    sensor = Sensor(
        data.qpos[pos_idx],
        data.qvel[vel_idx],
        position_noise=faults.position_noise,
        velocity_noise=faults.velocity_noise,
        delay=delay,
        rng=streams[STREAM_NOISE],
    )
    estimator = None
    if faults.position_noise > 0 or faults.velocity_noise > 0:
        estimator = KalmanFilter(
            data.qpos[pos_idx],
            data.qvel[vel_idx],
            dt,
            position_std=faults.position_noise,
            velocity_std=faults.velocity_noise,
        )
    sensing = not sensor.clean  # else the compiled step reads the true state itself
    noise_rng = streams[STREAM_NOISE]
    stepped = False  # before the first step, qacc is mj_forward's (no thrust yet)

    def measure():
        """What the vehicles know of their positions and velocities now."""
        position, velocity = sensor.read(data.qpos[pos_idx], data.qvel[vel_idx])
        if estimator is None:
            return position, velocity
        # The accelerometer: the acceleration of the last step (zero at the
        # start, hovering), plus vibration noise.
        accel = data.qacc[vel_idx] if stepped else np.zeros((n, 3))
        accel = accel + ACCEL_NOISE * noise_rng.standard_normal((n, 3))
        return estimator.update(accel, position, velocity)

    planner = Planner(scenario, x0, streams[STREAM_LEADER], streams[STREAM_LINKS])

    k_total = scenario.iterations
    step = 0
    record_every = max(1, round(1.0 / (RECORD_HZ * dt)))
    record = IterationRecord(k_total, n, scenario.planner.dt, data.qpos[pos_idx])
    record_idx = np.c_[pos_idx, quat_idx]
    # (qpos, time, tracking error) at RECORD_HZ, one tuple per sample: one
    # append, so that Ctrl-C cannot land between the parts of a sample.
    recorded = []
    contacts = _ContactCounter(scene, dt, steps)
    status = {"status": "ok"}
    done = 0
    # The last completed iteration and what was scored up to it, in one tuple
    # (one store: Ctrl-C cannot fall between its parts); an interrupted run is
    # scored on the iterations it completed.
    saved = (done, loop.accumulators(), contacts.checkpoint(), status)
    warnings = data.warning.number  # a view: MuJoCo's counts as they change
    loop.bind(data.qpos, data.qvel, data.xfrc_applied, warnings)
    body_ids = scene.body_ids
    wind_calm = wind.calm
    mj_step, flight_step = mujoco.mj_step, loop.step  # looked up once: called every step
    last = steps - 1
    healthy = True  # no vehicle failure yet (checked every step until one)

    def after_step(k: int, step: int, code: int, agent: int) -> bool:
        """The Python side of physics step `step`: a failure, contacts, the
        record. True: MuJoCo reset a bad state; stop before recording it."""
        nonlocal healthy, status
        if code == UNSTABLE:
            return True
        if code != OK:
            healthy = False
            status = {
                "status": "flipped" if code == FLIPPED else "runaway",
                "iteration": k,
                "agent": agent,
                "time_s": round(step * dt, 9),
                "position": [float(v) for v in data.qpos[pos_idx[agent]]],
            }
        if data.ncon or contacts.previous:
            contacts.update(data, step, live)
        if step % record_every == 0:
            recorded.append((data.qpos[record_idx], step * dt, loop.error.copy()))
        return False

    # Faulty sensing runs per step in Python (the sensor model and the filter
    # are numpy); otherwise whole periods run compiled where MuJoCo's C step
    # can be reached.
    flying = not sensing and loop.bind_mujoco(
        model, data, data.sensordata[scene.contact_count :][:1], body_ids
    )
    live = np.ones(n, dtype=bool)
    # Composing and compiling the scene and designing the controller are set-up,
    # not the loop (at N = 64 they take longer than 2 s of flight).
    setup_s = time.perf_counter() - t_setup

    try:
        for k in range(k_total):
            if progress is not None:
                progress.update(k)
            position, velocity = measure()
            out = planner.step(position)
            record.step(k, out)
            live = planner.active
            loop.set_live(live)  # a lost vehicle's motors stop
            loop.new_waypoint(out.positions)
            if sensing:
                loop.measured[:, :3], loop.measured[:, 3:] = position, velocity
            loop.step(score=False, control=True, measured=sensing, check=False)
            if flying:
                # The period in compiled code, MuJoCo's step included; back
                # here only for what needs Python (see kernels.fly).
                gusts = None if wind_calm else np.stack([wind.step().copy() for _ in range(steps)])
                s = 0
                while s < steps:
                    s, code, agent = loop.fly(
                        s, steps, k * steps, record_every, contacts.previous, healthy, gusts
                    )
                    step = k * steps + s + 1
                    if after_step(k, step, code, agent):
                        break
                    s += 1
            else:
                for s in range(steps):
                    if not wind_calm:
                        data.xfrc_applied[body_ids, :3] += wind.step()
                    mj_step(model, data)
                    stepped = True
                    step = k * steps + s + 1
                    control = s < last  # the next step's commands; the last is the planner's
                    if sensing and control:
                        loop.measured[:, :3], loop.measured[:, 3:] = measure()
                    code, agent = flight_step(
                        score=True, control=control, measured=sensing, check=healthy
                    )
                    if after_step(k, step, code, agent):
                        break
            bad = _diverged_agent(data, scene.qpos_adr, scene.qvel_adr, warnings)
            if bad is not None:
                status = {
                    "status": "diverged",
                    "iteration": k,
                    "agent": bad,
                    "time_s": round(step * dt, 9),
                    "iterations_completed": k,
                    "first_failure": None if status["status"] == "ok" else status,
                }
                # Metrics are scored on the last finite state, held to the end
                # of the record; `status` says what happened.
                record.hold(k)
                done = k_total
                break
            record.reached(k, data.qpos[pos_idx], planner.active)
            done = k + 1
            saved = (done, loop.accumulators(), contacts.checkpoint(), status)
    except KeyboardInterrupt:
        done, accumulators, checkpoint, failure = saved
        loop.restore_accumulators(accumulators)
        contacts.restore(checkpoint)
        status = {"status": "interrupted", "iterations_completed": done}
        if failure["status"] != "ok":
            status["first_failure"] = failure
        end = done * scenario.planner.dt + 1e-9
        recorded = [sample for sample in recorded if sample[1] <= end]
    sq_err, samples, far = loop.accumulators()
    if progress is not None:
        progress.update(done)

    trajectory = record.as_dict(planner.slots, done)
    trajectory["state_time_s"] = np.array([t for _, t, _ in recorded], dtype=float)
    states = np.asarray([q for q, _, _ in recorded])
    trajectory["states"] = states.reshape(-1, n, 7)  # x y z qw qx qy qz, RECORD_HZ
    errors = np.asarray([e for _, _, e in recorded]).reshape(-1, n, 3)  # normed below
    trajectory["tracking_error"] = np.linalg.norm(errors, axis=2)  # m, from the reference
    extra = {
        "tracking_rmse": float(np.sqrt(sq_err / max(samples, 1))),
        # Crazyswarm2's simulated flight test: the share of samples off the reference.
        "far_from_reference_share": far / max(samples, 1),
        "controller": controller,
        "physics_dt_s": dt,
        "physical_setup_time_s": setup_s,
    }
    if faults.measurement_delay:
        extra["measurement_delay_steps"] = delay
        extra["measurement_delay_s"] = delay * dt  # as applied, in whole physics steps
    # Warnings that leave the state finite but the physics suspect (a full
    # contact buffer drops contacts): reported, not fatal.
    extra["mujoco_warnings"] = {
        name.removeprefix("mjWARN_").lower(): int(data.warning[w].number)
        for name, w in mujoco.mjtWarning.__members__.items()
        if name != "mjNWARNING" and w not in _INSTABILITY and data.warning[w].number
    }
    return trajectory, planner, status, contacts.summary(), extra


def make_controller(name: str, model, n: int, dt: float):
    """The named controller (a name in `controllers.CONTROLLERS`) for N
    vehicles, designed on the single-vehicle `model`: a callable (position,
    quat, rot, velocity, rate, rotor thrust, p_ref, v_ref, a_ref) -> rotor
    thrust commands (N, 4), through the mixer (when rotors saturate, thrust and
    roll/pitch come first); the same compiled law the physical loop runs.
    `.params` is the vehicle's."""
    return _Control(CONTROLLERS.lookup(name), model, n, dt)


class _Control:
    def __init__(self, entry, model, n: int, dt: float):
        self.design = entry.design(model)
        self.params = vehicle_params(model)
        self.law = entry.load().Law(self.design, n, dt)

    def __call__(self, position, quat, rot, velocity, rate, thrust, p_ref, v_ref, a_ref):
        wrench = self.law.wrench(position, quat, rot, velocity, rate, thrust, p_ref, v_ref, a_ref)
        return _mix(self.params, wrench)


def _mix(p, wrench: np.ndarray) -> np.ndarray:
    return mix(wrench[:, 0], wrench[:, 1:], p.allocation, p.thrust_min, p.thrust_max)


def _instability_warnings():
    import mujoco

    w = mujoco.mjtWarning
    return (w.mjWARN_BADQACC, w.mjWARN_BADQVEL, w.mjWARN_BADQPOS)


_INSTABILITY = _instability_warnings()
_INSTABILITY_IDS = np.array([int(w) for w in _INSTABILITY])


def _diverged_agent(data, qpos_adr: np.ndarray, qvel_adr: np.ndarray, warnings) -> int | None:
    """The vehicle whose state went bad, or None.

    MuJoCo resets the state itself when qpos, qvel or qacc become NaN, inf or
    huge, and counts a warning: the warning, not a NaN, is what is left to see.
    `warnings`: data.warning.number.
    """
    import mujoco

    if not warnings[_INSTABILITY_IDS].any() and np.isfinite(data.qpos).all():
        return None
    # lastinfo is a dof index for qacc and qvel, a qpos index for qpos.
    for kind, adr in (
        (mujoco.mjtWarning.mjWARN_BADQACC, qvel_adr),
        (mujoco.mjtWarning.mjWARN_BADQVEL, qvel_adr),
        (mujoco.mjtWarning.mjWARN_BADQPOS, qpos_adr),
    ):
        if data.warning[kind].number > 0:
            index = int(data.warning[kind].lastinfo)
            return int(np.searchsorted(adr, index, side="right") - 1)
    bad = np.flatnonzero(~np.isfinite(data.qpos))
    if bad.size:
        return int(np.searchsorted(qpos_adr, bad[0], side="right") - 1)
    return None


class _ContactCounter:
    """Contact onsets from MuJoCo: agent-agent, agent-obstacle, agent-ground.

    Contacts of lost vehicles (motors stopped: falling, or lying on the floor)
    are counted apart, as `lost_vehicle`: they are not collisions of the swarm.
    Vectorised over the step's contacts: a swarm resting on the floor touches
    it every step.
    """

    def __init__(self, scene, dt: float, steps_per_iteration: int = 1):
        self.geom_agent = np.asarray(scene.geom_agent)
        self.obstacle = np.zeros(scene.model.ngeom, dtype=bool)
        self.obstacle[scene.obstacle_geoms] = True
        self.floor = scene.floor_geom
        self.dt = dt
        self.previous = False  # any contact at the last step
        # Last step each contact was seen: one that flickers (a vehicle resting on
        # the floor, a grazing wall) is one contact, not one per reappearance.
        # Per agent for the ground and obstacles; per pair (rare) in a dict.
        agents = int(self.geom_agent.max(initial=-1)) + 1
        self.last_ground = np.full(agents, -np.inf)
        self.last_obstacle = np.full(agents, -np.inf)
        self.last_pair: dict[tuple[int, int], int] = {}
        self.debounce = max(1, round(CONTACT_DEBOUNCE / dt))
        self.steps = steps_per_iteration
        self.counts = {"agent_agent": 0, "agent_obstacle": 0, "ground": 0, "lost_vehicle": 0}
        self.events: list[dict] = []

    def update(self, data, step: int, live: np.ndarray | None = None) -> None:
        """Count the contacts of physics step `step`; `live`: (N,) the vehicles
        still in the swarm (default: all)."""
        ncon = data.ncon
        self.previous = ncon > 0
        if ncon == 0:
            return
        g0, g1 = data.contact.geom[:ncon].T
        a, b = self.geom_agent[g0], self.geom_agent[g1]
        pair = (a >= 0) & (b >= 0) & (a != b)
        single = ~pair & ((a >= 0) | (b >= 0))
        agent = np.where(a >= 0, a, b)
        other = np.where(a >= 0, g1, g0)
        ground = single & (other == self.floor)
        wall = single & ~ground & self.obstacle[other]
        onsets = []  # (contact index, kind, agents), in the order MuJoCo lists them
        for kind, mask, last in (
            ("ground", ground, self.last_ground),
            ("agent_obstacle", wall, self.last_obstacle),
        ):
            index = np.flatnonzero(mask)
            if index.size:
                # Each agent once, at its first contact of this step.
                agents, first = np.unique(agent[index], return_index=True)
                new = step - last[agents] > self.debounce
                last[agents] = step
                onsets += [
                    (int(c), kind, (int(i),))
                    for c, i in zip(index[first][new], agents[new], strict=True)
                ]
        for c in np.flatnonzero(pair):
            key = (int(min(a[c], b[c])), int(max(a[c], b[c])))
            seen = self.last_pair.get(key)
            if seen != step and (seen is None or step - seen > self.debounce):
                onsets.append((int(c), "agent_agent", key))
            self.last_pair[key] = step
        for c, kind, agents in sorted(onsets):
            if live is not None and not live[list(agents)].any():
                self.counts["lost_vehicle"] += 1  # only lost vehicles involved
                continue
            self.counts[kind] += 1
            if len(self.events) < 50:
                self.events.append(
                    {
                        "kind": kind,
                        "iteration": (step - 1) // self.steps,
                        "time_s": round(step * self.dt, 9),
                        "agents": list(agents),
                        "position": [float(v) for v in data.contact.pos[c]],
                    }
                )

    def checkpoint(self) -> tuple:
        return (
            dict(self.counts),
            len(self.events),
            self.previous,
            self.last_ground.copy(),
            self.last_obstacle.copy(),
            dict(self.last_pair),
        )

    def restore(self, checkpoint: tuple) -> None:
        counts, events, self.previous, ground, obstacle, pairs = checkpoint
        self.counts = dict(counts)
        del self.events[events:]
        self.last_ground, self.last_obstacle, self.last_pair = (
            ground.copy(),
            obstacle.copy(),
            dict(pairs),
        )

    def summary(self) -> dict:
        return {**self.counts, "events": self.events}
