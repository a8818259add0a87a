"""The physical model: the planner's waypoints flown by MJCF quadrotors in MuJoCo.

Each planner iteration reads the measured positions from MuJoCo (closed loop),
produces waypoints under the speed bound, and the controller tracks the
reference between them for one planner period at the physics rate: the
compiled step of `swarm_mj.sim.kernels` (reference, control law, mixer, rotor
wrench and lag through `xfrc_applied`, scoring: each law's one compiled
definition, O(N)) and `mj_step`, a whole period in one compiled call
(`kernels.fly`) unless the sensing is faulty. Collisions are
counted from MuJoCo's contacts; a vehicle that flips or a state that diverges
is reported in the metrics' `status`.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from controllers import CONTROLLERS
from controllers.estimator import ACCEL_NOISE, KalmanFilter
from controllers.interface import References, SwarmController, VehicleState
from controllers.mixer import mix
from controllers.reference import acceleration_limit, reference_bandwidth, sampled_response
from controllers.vehicle import VehicleError, VehicleParams, tilt_time, vehicle_params
from swarm_mj.common.errors import UserCodeError
from swarm_mj.common.paths import vehicle_path
from swarm_mj.planning.consensus import delayed_gain_bound
from swarm_mj.planning.interface import Observation
from swarm_mj.planning.methods import METHODS
from swarm_mj.planning.planner import PlannerStep, speed_bound
from swarm_mj.scenario import Scenario, ScenarioError
from swarm_mj.scenario.vehicle_size import vehicle_file, vehicle_radius
from swarm_mj.sim.contacts import ContactCounter
from swarm_mj.sim.faults import Sensor, Wind
from swarm_mj.sim.kernels import FLIPPED, OK, UNSTABLE, FlightLoop
from swarm_mj.sim.planners import new_planner
from swarm_mj.sim.record import IterationRecord, StateRecord
from swarm_mj.sim.stall import StallWatch
from swarm_mj.sim.streams import STREAM_NOISE, STREAM_WIND
from swarm_mj.sim.user_controller import UserControl, UserController, is_user_controller

# Speed bound (m/s) for physical runs whose scenario sets none: the paper's
# unbounded jumps cannot be flown; 1.5 m/s is above the tracking paths' peak speed (1.3).
DEFAULT_MAX_SPEED = 1.5
RECORD_HZ = 50.0  # rate of the full-state record (for videos)
FAR_FROM_REFERENCE = 0.15  # m, Crazyswarm2's simulated-flight tolerance
RUNAWAY_SPEED = 50.0  # m/s: no quadrotor of this kind flies this fast (a runaway)
RUNAWAY_DISTANCE = 10.0  # m from its reference: the controller has lost the vehicle
# The coarsest physics step for a controller whose fastest closed-loop pole is
# p (rad/s): dt |p| <= POLE_STEP. The law holds its output over a step, a
# delay of about dt / 2, which costs a phase of |p| dt / 2 at the pole's
# frequency: 0.5 keeps that to 14 degrees, a quarter of a 60-degree margin.
POLE_STEP = 0.5


def physical_defaults(scenario: Scenario) -> dict[str, float]:
    """The planner values the physical model flies where the scenario sets none."""
    pl = scenario.planner
    params = vehicle_of(scenario)
    out = {}
    if speed_bound(scenario) is None:
        out["max_speed"] = DEFAULT_MAX_SPEED
    # Vehicles closing on each other run on past their waypoints: at speed c
    # about c tilt_time + c^2 / (2 a), a the reference's acceleration bound
    # (swarm_mj/planning/repulsion.py, run_on_margin). Rounded to 0.001 the
    # cautious way (values a scenario file can repeat).
    if pl.braking_deceleration is None or pl.braking_delay is None:
        deceleration = acceleration_limit(params)
        if pl.braking_deceleration is None:
            out["braking_deceleration"] = math.floor(deceleration * 1e3) / 1e3
        if pl.braking_delay is None:
            out["braking_delay"] = math.ceil(tilt_time(params, deceleration) * 1e3) / 1e3
    if pl.braking_room is None:
        diameter = 2.0 * vehicle_radius(scenario.swarm.vehicle, scenario.source)
        out["braking_room"] = max(
            math.floor((scenario.swarm.safety_distance - diameter) * 1e3) / 1e3, 0.0
        )
    # The method's step for vehicles fed their measured positions (the
    # consensus gain 0.7: see swarm_mj/planning/methods.py); a user's planner
    # does not read planner.step.
    flown_step = METHODS[pl.method].flown_step if pl.method in METHODS else None
    if flown_step is not None and pl.step is None:
        out["step"] = min(flown_step, lagged_step(scenario, params))
    if pl.method == "consensus" and pl.feedforward is None:
        out["feedforward"] = lagged_feedforward(scenario, params)
    return out


def lagged_feedforward(scenario: Scenario, params: VehicleParams | None = None) -> float:
    """The share of the neighbours' last displacements the consensus feeds
    forward (`Consensus.default_feedforward`, 0.5) times the vehicle's
    tracking filter's bandwidth over the planner's pace (`reference_bandwidth`
    over 2 / period; one for the Crazyflie at a period of 0.1 s), rounded down to 0.001. The
    displacements are measured motion, which a slower filter lets trail its
    waypoints for longer: with the slowed filter and the full share a
    research_quad swarm flown by the PID kept moving after it had formed
    (0.38 m/s mean speed over the last 10 s of formation-square; 0.000 at a
    share of 0.25 or less; docs/physical.md, "Tracking filter"). `params`:
    the scenario's vehicle's (`vehicle_of`), if already read."""
    params = params or vehicle_of(scenario)
    period = scenario.planner.dt
    share = reference_bandwidth(period, params) * period / 2.0
    return math.floor(METHODS["consensus"].default_feedforward * share * 1e3) / 1e3


def lagged_step(scenario: Scenario, params: VehicleParams | None = None) -> float:
    """The consensus gain the vehicle's lag allows: `delayed_gain_bound` for a
    delay of the vehicle's `tilt_time` to the reference's largest acceleration,
    in planner iterations, through the tracking filter the loop flies
    (`reference_bandwidth`, `sampled_response`), rounded down to 0.001 (a value a
    scenario file can repeat). The planner sees the vehicles where they are,
    not where it sent them: a gain that corrects the whole error each
    iteration answers errors the vehicles have not had time to remove yet, and
    the swarm oscillates (docs/physical.md, "Consensus gain"). The Crazyflie:
    0.686 (its filter adds nothing at its delay's frequency); research_quad
    0.457 (0.505 without the filter); a 1.8 kg vehicle on 0.4 m arms with
    65 ms motors 0.341 (0.413). `params`: the scenario's vehicle's
    (`vehicle_of`), if already read."""
    params = params or vehicle_of(scenario)
    period, dt = scenario.planner.dt, scenario.physics.timestep
    delay = tilt_time(params, acceleration_limit(params)) / period
    bandwidth = reference_bandwidth(period, params)
    # A period that is not a whole number of physics steps the run refuses (one
    # line, when it builds its scene); until then the gain is the closed form's.
    if physics_steps(period, dt) is None:
        bound = delayed_gain_bound(delay)
    else:
        bound = _filtered_gain_bound(period, dt, bandwidth, delay)
    return math.floor(bound * 1e3) / 1e3


@functools.lru_cache(maxsize=64)
def _filtered_gain_bound(period: float, dt: float, bandwidth: float, delay: float) -> float:
    """`delayed_gain_bound` through the tracking filter's `sampled_response`,
    kept: the response over its 4096 frequencies is 8 ms a run, half of a
    physical run's set-up, which a block of worlds pays per world."""
    return delayed_gain_bound(delay, lambda omega: sampled_response(period, dt, bandwidth, omega))


def physics_steps(period: float, dt: float) -> int | None:
    """The physics steps of `dt` (s) in a planner period (s); None where the
    period is not a whole number of them."""
    steps = round(period / dt)
    return steps if steps >= 1 and abs(steps * dt - period) <= 1e-9 else None


def physical_scenario(scenario: Scenario) -> Scenario:
    """The scenario as flown: with a speed bound and the method's flown step if it
    has none (`physical_defaults`)."""
    added = physical_defaults(scenario)
    if not added:
        return scenario
    planner = scenario.planner.__class__(**{**scenario.planner.__dict__, **added})
    return scenario.replace(planner=planner)


def vehicle_of(scenario: Scenario) -> VehicleParams:
    """The parameters of the scenario's vehicle MJCF (controllers/vehicle.py);
    a one-line ScenarioError naming swarm.vehicle for one the controllers
    cannot fly."""
    path = vehicle_file(scenario.swarm.vehicle, scenario.source)
    try:
        stat = path.stat()
        key = (stat.st_ino, stat.st_mtime_ns, stat.st_ctime_ns, stat.st_size)
        return _vehicle_file_params(str(path.resolve()), key)
    except VehicleError as exc:
        raise ScenarioError(f"{scenario.source}: swarm.vehicle: {path}: {exc}") from None


@functools.lru_cache(maxsize=32)
def _vehicle_file_params(path: str, stat: tuple[int, ...]) -> VehicleParams:
    """`vehicle_params` of the MJCF file at `path`, kept while the file is
    unchanged (`stat`: its inode, modification and change times and size): a
    run's set-up reads it twice, and a block of worlds per world (2 ms each:
    11% of a block's wall time at 64 worlds of 4). A change to a file it
    includes, not to it, is not seen within one process. Its arrays are
    read-only, as they are shared."""
    import mujoco

    params = vehicle_params(mujoco.MjModel.from_xml_path(path))
    for value in vars(params).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return params


def check_vehicle(scenario: Scenario) -> None:
    """Refuse a vehicle MJCF the controllers cannot fly (see controllers/vehicle.py),
    and a degraded motor the vehicle does not have."""
    rotors = vehicle_of(scenario).rotor_names
    for i, d in enumerate(scenario.faults.motor_degradation):
        if d.motor >= len(rotors):
            raise ScenarioError(
                f"{scenario.source}: faults.motor_degradation[{i}].motor: must be < "
                f"{len(rotors)} (the vehicle's rotors: {', '.join(rotors)}), got {d.motor}"
            )


def check_timestep(scenario: Scenario, controller: str, design, dt: float) -> None:
    """Refuse a physics step too coarse for the controller's fastest closed-loop
    pole on the vehicle (`POLE_STEP`); a law without `fastest_pole` is not judged."""
    fastest = getattr(CONTROLLERS[controller].load(), "fastest_pole", None)
    if fastest is None:
        return
    pole = fastest(design)
    if not pole * dt <= POLE_STEP:
        raise ScenarioError(
            f"{scenario.source}: physics.timestep: {dt:g} s is too coarse for the {controller} "
            f"controller on this vehicle: its fastest closed-loop pole is {pole:.3g} rad/s and "
            f"dt x |pole| must be at most {POLE_STEP:g} (dt <= {POLE_STEP / pole:.2g} s)"
        )


def vehicle_timestep_warning(scenario: Scenario) -> str | None:
    """The warning for a vehicle file that declares another physics step than the run's."""
    import mujoco

    path = vehicle_path(scenario.swarm.vehicle)
    declared = mujoco.MjModel.from_xml_path(str(path)).opt.timestep
    if abs(declared - scenario.physics.timestep) <= 1e-12:
        return None
    return (
        f"physics.timestep: the run steps at {scenario.physics.timestep:g} s; the vehicle file "
        f"{path.name} declares {declared:g} s, which is not used"
    )


# ------------------------------------------------------------ FlightLoop and design
# Every call into kernels.FlightLoop and the controller design, each in one place.


def _design(controller: str, vehicle, params):
    """The controller's design for the vehicle, by its registry entry."""
    return CONTROLLERS[controller].design(vehicle)


def _new_loop(
    scenario: Scenario, controller: str | None, design, params, start, adr, dt
) -> FlightLoop:
    return FlightLoop(
        controller,
        design,
        params,
        start,
        adr,
        dt,
        scenario.planner.dt,
        speed_bound(scenario),
        acceleration_limit(params),
        far=FAR_FROM_REFERENCE,
        runaway_speed=RUNAWAY_SPEED,
        runaway_distance=RUNAWAY_DISTANCE,
    )


def _vehicle_model(scenario: Scenario):
    """The vehicle file compiled at the run's physics step (whatever step the
    file declares: issue 15), which the controllers are designed for."""
    import mujoco

    vehicle = mujoco.MjModel.from_xml_path(str(vehicle_path(scenario.swarm.vehicle)))
    vehicle.opt.timestep = scenario.physics.timestep
    return vehicle


def _adr(scene) -> np.ndarray:
    """(N, 3) each vehicle's qpos address, qvel address and root body id."""
    return np.column_stack([scene.qpos_adr, scene.qvel_adr, scene.body_ids])


def _builtin_loop(scenario: Scenario, controller: str, vehicle, scene, start, dt) -> FlightLoop:
    """The built-in `controller` designed for `vehicle` (its step checked
    against dt) and the compiled loop over the scene's vehicles from `start`."""
    params = vehicle_params(vehicle)
    design = _design(controller, vehicle, params)
    check_timestep(scenario, controller, design, dt)
    return _new_loop(scenario, controller, design, params, start, _adr(scene), dt)


def _bind(loop: FlightLoop, data, warnings) -> None:
    loop.bind(data.qpos, data.qvel, data.xfrc_applied, warnings)


def _bind_mujoco(loop: FlightLoop, model, data, scene) -> bool:
    contact_count = data.sensordata[scene.contact_count :][:1]
    return loop.bind_mujoco(model, data, contact_count, scene.body_ids)


def _loop_step(loop: FlightLoop, *, score: bool, control: bool, measured: bool, check: bool):
    """One compiled step (see kernels.step): (failure code, agent)."""
    return loop.step(score=score, control=control, measured=measured, check=check)


def _loop_fly(
    loop: FlightLoop, first, steps, step0, record_every, *, touching, check, wind, states
):
    """Compiled physics steps from `first` (see kernels.fly), sampling the
    state into `states` (a StateRecord): (step, failure code, agent)."""
    record = (states.poses, states.errors, states.times, states.count)
    return loop.fly(first, steps, step0, record_every, touching, check, wind, record=record)


# ------------------------------------------------------------------ the flight


class PhysicalRun:
    """One physical run: the scene, the flight loop, the sensing, the planner and
    what is recorded and scored, iteration by iteration (the protocol of
    swarm_mj/sim/runs.py: `observe`, then `advance` with the waypoints).

    `controller`: a built-in's name (`controllers.CONTROLLERS`), or a user's
    controller (controllers/interface.py): `package.module:ClassName`, a class
    or an instance. `streams`: the run's random generators
    (`swarm_mj.sim.streams.random_streams`); `method`: the planning method
    (see `Planner`); None: the scenario's.
    """

    def __init__(self, scenario: Scenario, controller, x0: np.ndarray, streams, method=None):
        # A user's controller (None: a built-in law, compiled into the loop).
        self.user = UserController.of(controller) if is_user_controller(controller) else None
        if self.user is None and controller not in CONTROLLERS:
            raise ScenarioError(CONTROLLERS.unknown(controller))
        self.scenario = scenario
        self.controller = controller if self.user is None else self.user.name
        self._build_scene(x0)
        self._build_loop()
        self._build_sensing(streams)
        n = self.n
        self.planner = new_planner(scenario, x0, streams, method)
        self.watch = StallWatch.of(scenario, self.planner)
        self.record_every = max(1, round(1.0 / (RECORD_HZ * self.dt)))
        self.record = IterationRecord(scenario.iterations, n, scenario.planner.dt, self.position)
        # The state at RECORD_HZ (written by the compiled loop, or here).
        self.states = StateRecord(scenario.iterations * self.steps // self.record_every + 1, n)
        self.contacts = ContactCounter(self.scene, self.dt, self.steps)
        self.status: dict = {"status": "ok"}
        self.done = 0
        # The last completed iteration and what was scored up to it, in one tuple
        # (one store: Ctrl-C cannot fall between its parts); an interrupted run is
        # scored on the iterations it completed.
        self.saved = (0, self.loop.accumulators(), self.contacts.checkpoint(), self.status)
        self.warnings = self.data.warning.number  # a view: MuJoCo's counts as they change
        _bind(self.loop, self.data, self.warnings)
        self.physics_step = 0  # the last physics step taken
        self.stepped = False  # before the first step, qacc is mj_forward's (no thrust yet)
        self.healthy = True  # no vehicle failure yet (checked every step until one)
        self.fly_period = self._choose_period()
        self.live = np.ones(n, dtype=bool)
        self._measured = (self.position, self.velocity)  # what this iteration measured

    # -------------------------------------------------------------- set-up

    def _build_scene(self, x0: np.ndarray) -> None:
        """The swarm's MuJoCo scene at the scenario's physics step, and its indices."""
        import mujoco

        from swarm_mj.sim.scene import build_swarm_scene

        scenario = self.scenario
        path = vehicle_path(scenario.swarm.vehicle)
        self.vehicle = _vehicle_model(scenario)
        timestep = scenario.physics.timestep
        # visual=False: see its doc.
        self.scene = build_swarm_scene(path, x0, scenario.all_obstacles, visual=False)
        self.model = self.scene.model
        self.model.opt.timestep = timestep
        self.data = mujoco.MjData(self.model)
        self.n, self.dt = len(x0), self.model.opt.timestep
        self.steps = physics_steps(scenario.planner.dt, self.dt)
        if self.steps is None:
            raise ScenarioError(
                f"{scenario.source}: planner.dt: {scenario.planner.dt:g} s is not a whole "
                f"number of physics steps ({self.dt:g} s)"
            )
        scene = self.scene
        self.pos_idx = scene.qpos_adr[:, None] + np.arange(3)
        self.vel_idx = scene.qvel_adr[:, None] + np.arange(3)
        self.record_idx = np.c_[self.pos_idx, scene.qpos_adr[:, None] + np.arange(3, 7)]
        mujoco.mj_forward(self.model, self.data)

    @property
    def position(self) -> np.ndarray:
        return self.data.qpos[self.pos_idx]

    @property
    def velocity(self) -> np.ndarray:
        return self.data.qvel[self.vel_idx]

    def poses(self) -> np.ndarray:
        """(N, 7) x y z qw qx qy qz of every vehicle now."""
        return self.data.qpos[self.record_idx]

    def _build_loop(self) -> None:
        """The controller's design (or the user's controller) and the compiled
        flight loop, with weak motors."""
        scene, scenario, dt = self.scene, self.scenario, self.dt
        if self.user is None:
            self.loop = _builtin_loop(
                scenario, self.controller, self.vehicle, scene, self.position, dt
            )
        else:  # the loop without a law; the user's thrusts reach it each step
            params = vehicle_params(self.vehicle)
            self.loop = _new_loop(scenario, None, None, params, self.position, _adr(scene), dt)
            self.user_control = UserControl(
                self.user,
                params,
                self.n,
                self.dt,
                scene.qpos_adr[:, None] + np.arange(3, 7),
                scene.qvel_adr[:, None] + np.arange(3, 6),
            )
        for d in self.scenario.faults.motor_degradation:
            self.loop.efficiency[d.agent, d.motor] = d.factor

    def _build_sensing(self, streams) -> None:
        """Wind, the sensor (noise, delay) and, with noise, the state estimator."""
        faults, n, dt = self.scenario.faults, self.n, self.dt
        self.wind = Wind(faults.wind, n, dt, streams[STREAM_WIND])
        self.delay = round(faults.measurement_delay / dt)
        self.noise_rng = streams[STREAM_NOISE]
        self.sensor = Sensor(
            self.position,
            self.velocity,
            position_noise=faults.position_noise,
            velocity_noise=faults.velocity_noise,
            delay=self.delay,
            rng=self.noise_rng,
        )
        self.estimator = None
        if faults.position_noise > 0 or faults.velocity_noise > 0:
            self.estimator = KalmanFilter(
                self.position,
                self.velocity,
                dt,
                position_std=faults.position_noise,
                velocity_std=faults.velocity_noise,
            )
        self.sensing = not self.sensor.clean  # else the compiled step reads the true state

    def _choose_period(self):
        """How a planner period is flown; the one place that decides.

        Faulty sensing and a user's controller run per physics step in Python
        (the sensor model and the filter are numpy, the controller is the
        user's); otherwise whole periods run compiled where MuJoCo's C step can
        be reached."""
        if self.user is not None or self.sensing:
            return self._fly_period_stepped
        if _bind_mujoco(self.loop, self.model, self.data, self.scene):
            return self._fly_period_compiled
        return self._fly_period_stepped

    # -------------------------------------------------------------- flying

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """What the vehicles know of their positions and velocities now."""
        position, velocity = self.sensor.read(self.position, self.velocity)
        if self.estimator is None:
            return position, velocity
        # The accelerometer: the acceleration of the last step (zero at the
        # start, hovering), plus vibration noise.
        n = self.n
        accel = self.data.qacc[self.vel_idx] if self.stepped else np.zeros((n, 3))
        accel = accel + ACCEL_NOISE * self.noise_rng.standard_normal((n, 3))
        return self.estimator.update(accel, position, velocity)

    def observe(self) -> Observation:
        """The planner's observation of this iteration, from the measured state."""
        self._measured = self.measure()
        return self.planner.observe(*self._measured)

    def advance(self, proposed: np.ndarray) -> bool:
        """The iteration with the `proposed` waypoints (N, 3) m, guarded by the
        runner, flown for one planner period. True: the run stopped (a
        divergence, or a stall)."""
        k = self.done
        self._plan(k, self.planner.advance(proposed))
        self.fly_period(k)
        if self._diverged(k):
            return True
        self.record.reached(k, self.position, self.planner.active)
        self.done = k + 1
        self.saved = (self.done, self.loop.accumulators(), self.contacts.checkpoint(), self.status)
        return self._stalled()

    def stop(self, error: UserCodeError | None = None) -> None:
        """Ctrl-C, or a user's code that raised (`error`): back to the last
        completed iteration's checkpoint."""
        self._interrupted(error)

    def _plan(self, k: int, out: PlannerStep) -> None:
        """Iteration k's waypoints handed to the loop, and the first step's commands."""
        loop = self.loop
        position, velocity = self._measured
        self.record.step(k, out)
        self.live = self.planner.active
        loop.set_live(self.live)  # a lost vehicle's motors stop
        loop.new_waypoint(out.positions)
        if self.sensing:
            loop.measured[:, :3], loop.measured[:, 3:] = position, velocity
        if self.user is None:
            _loop_step(loop, score=False, control=True, measured=self.sensing, check=False)
        else:
            self._user_command(k, position, velocity)

    def _user_command(self, k: int, position, velocity) -> None:
        """The user's controller's thrusts for the next physics step, applied by
        the compiled loop (rotor wrench and lag, as for the built-ins)."""
        loop = self.loop
        loop.commands[:] = self.user_control.commands(k, self.data, position, velocity, loop)
        loop.apply_commands()

    def _fly_period_compiled(self, k: int) -> None:
        """The period in compiled code, MuJoCo's step included; back here only
        for what needs Python (see kernels.fly)."""
        steps, wind = self.steps, self.wind
        gusts = None if wind.calm else np.stack([wind.step().copy() for _ in range(steps)])
        s = 0
        while s < steps:
            s, code, agent = _loop_fly(
                self.loop,
                s,
                steps,
                k * steps,
                self.record_every,
                touching=self.contacts.previous,
                check=self.healthy,
                wind=gusts,
                states=self.states,
            )
            if self._after_step(k, k * steps + s + 1, code, agent, sampled=True):
                break
            s += 1

    def _fly_period_stepped(self, k: int) -> None:
        """The period one physics step at a time: MuJoCo's step from Python and
        one compiled call a step (scoring, sensing, control)."""
        import mujoco

        model, data, loop, wind = self.model, self.data, self.loop, self.wind
        body_ids, sensing, last = self.scene.body_ids, self.sensing, self.steps - 1
        user = self.user is not None
        mj_step = mujoco.mj_step  # looked up once: called every step
        for s in range(self.steps):
            if not wind.calm:
                data.xfrc_applied[body_ids, :3] += wind.step()
            mj_step(model, data)
            self.stepped = True
            control = s < last  # the next step's commands; the last is the planner's
            if sensing and control:
                loop.measured[:, :3], loop.measured[:, 3:] = self.measure()
            code, agent = _loop_step(
                loop, score=True, control=control and not user, measured=sensing,
                check=self.healthy,
            )  # fmt: skip
            if user and control and code != UNSTABLE:  # scored: the references are this step's
                if sensing:
                    self._user_command(k, loop.measured[:, :3], loop.measured[:, 3:])
                else:
                    self._user_command(k, self.position, self.velocity)
            if self._after_step(k, k * self.steps + s + 1, code, agent):
                break

    def _after_step(self, k: int, step: int, code: int, agent: int, sampled=False) -> bool:
        """The Python side of physics step `step`: a failure, contacts, the
        record (unless the compiled loop `sampled` it). True: MuJoCo reset a
        bad state; stop before recording it."""
        self.physics_step = step
        if code == UNSTABLE:
            return True
        data = self.data
        if code != OK:
            self.healthy = False
            self.status = failure(code, k, agent, step * self.dt, data.qpos[self.pos_idx[agent]])
        if data.ncon or self.contacts.previous:
            self.contacts.update(data, step, self.live)
        if not sampled and step % self.record_every == 0:
            self.states.add(data.qpos[self.record_idx], step * self.dt, self.loop.error)
        return False

    def _diverged(self, k: int) -> bool:
        """True if a state went bad in iteration k: the status says so, and the
        record holds the last finite state to the end."""
        scene = self.scene
        bad = _diverged_agent(self.data, scene.qpos_adr, scene.qvel_adr, self.warnings)
        if bad is None:
            return False
        self.status = {
            "status": "diverged",
            "iteration": k,
            "agent": bad,
            "time_s": round(self.physics_step * self.dt, 9),
            "iterations_completed": k,
            "first_failure": None if self.status["status"] == "ok" else self.status,
        }
        # Metrics are scored on the last finite state, held to the end of the
        # record; `status` says what happened.
        self.record.hold(k)
        self.done = self.scenario.iterations
        return True

    def _stalled(self) -> bool:
        """True if the run has made no progress for `mission.stall_time`: the
        status says so (an earlier vehicle failure kept as `first_failure`);
        the record ends at the last iteration flown."""
        stalled = None if self.watch is None else self.watch.update(self.done, self.position)
        if stalled is None:
            return False
        self.status = with_earlier(stalled, self.status)
        return True

    def _interrupted(self, error: UserCodeError | None = None) -> None:
        """Ctrl-C, or a user's code that raised (`error`): back to the last
        completed iteration's checkpoint."""
        done, accumulators, checkpoint, earlier = self.saved
        self.done = done
        self.loop.restore_accumulators(accumulators)
        self.contacts.restore(checkpoint)
        status = {"status": "interrupted", "iterations_completed": done}
        self.status = with_earlier(status if error is None else error.status(done), earlier)
        self.states.until(done * self.scenario.planner.dt + 1e-9)

    # -------------------------------------------------------------- results

    def outcome(self) -> tuple:
        """(trajectory, planner, status, contacts, extra metrics)."""
        trajectory = self.record.as_dict(self.planner.slots, self.done)
        return (
            state_arrays(trajectory, self.states.arrays()), self.planner, self.status,
            self.contacts.summary(), self._extra(),
        )  # fmt: skip

    def _extra(self) -> dict:
        """The physical model's own metrics."""
        extra = physical_metrics(self.loop.accumulators(), self.controller, self.dt, self.data)
        if self.scenario.faults.measurement_delay:
            extra["measurement_delay_steps"] = self.delay
            extra["measurement_delay_s"] = self.delay * self.dt  # as applied, in whole steps
        return extra


def failure(code: int, k: int, agent: int, time_s: float, position) -> dict:
    """The status of a vehicle that flipped or ran away (`code`, kernels)
    at iteration k, time `time_s` and `position` (3,) m."""
    return {
        "status": "flipped" if code == FLIPPED else "runaway",
        "iteration": k,
        "agent": agent,
        "time_s": round(time_s, 9),
        "position": [float(v) for v in position],
    }


def with_earlier(status: dict, earlier: dict) -> dict:
    """`status`, of a run that stopped, keeping what had gone wrong before
    (`earlier`, a run's status) as its `first_failure`."""
    if earlier["status"] != "ok":
        status["first_failure"] = earlier
    return status


def state_arrays(trajectory: dict, sampled: tuple) -> dict:
    """The trajectory with the state record's arrays: `sampled` is
    StateRecord.arrays()' (times, poses, errors)."""
    times, poses, errors = sampled
    trajectory["state_time_s"] = times
    trajectory["states"] = poses  # x y z qw qx qy qz, RECORD_HZ
    trajectory["tracking_error"] = np.linalg.norm(errors, axis=2)  # m, from the reference
    return trajectory


def physical_metrics(accumulators: tuple, controller: str, dt: float, data) -> dict:
    """The physical model's own metrics from the tracking `accumulators`
    (sum of squared errors, samples, samples far from the reference) and
    MuJoCo's warning counts in `data`."""
    import mujoco

    sq_err, samples, far = accumulators
    # Warnings that leave the state finite but the physics suspect (a full
    # contact buffer drops contacts): reported, not fatal.
    warnings = {
        name.removeprefix("mjWARN_").lower(): int(data.warning[w].number)
        for name, w in mujoco.mjtWarning.__members__.items()
        if name != "mjNWARNING" and w not in _INSTABILITY and data.warning[w].number
    }
    return {
        "tracking_rmse": float(np.sqrt(sq_err / max(samples, 1))),
        # Crazyswarm2's simulated flight test: the share of samples off the reference.
        "far_from_reference_share": far / max(samples, 1),
        "controller": controller,
        "physics_dt_s": dt,
        "mujoco_warnings": warnings,
    }


def make_controller(name: str, model, n: int, dt: float) -> SwarmController:
    """The named controller (a name in `controllers.CONTROLLERS`) for N
    vehicles, designed on the single-vehicle `model`, through the public
    interface (controllers/interface.py): `compute(state, references)` gives
    the rotor thrust commands (N, 4), through the mixer (when rotors saturate,
    thrust and roll/pitch come first); the same compiled law the physical loop
    runs. Also callable as (position, quat, rot, velocity, rate, rotor thrust,
    p_ref, v_ref, a_ref). `.vehicle` (and `.params`) is the vehicle's."""
    return _Control(CONTROLLERS.lookup(name), model, n, dt)


class _Control(SwarmController):
    """A built-in law's numpy form as a `SwarmController` (its design needs the
    MuJoCo model, e.g. the LQR's linearisation, hence `make_controller`)."""

    def __init__(self, entry, model, n: int, dt: float):
        super().__init__(vehicle_params(model), n, dt)
        self.design = entry.design(model)
        self.params = self.vehicle
        self.law = entry.load().Law(self.design, n, dt)

    def compute(self, state: VehicleState, references: References) -> np.ndarray:
        return self(
            state.positions, state.quaternions, state.rotations, state.velocities,
            state.body_rates, state.rotor_thrusts, references.positions,
            references.velocities, references.accelerations,
        )  # fmt: skip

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
