"""The physical closed loop's per-step work, compiled with numba.

At the physics rate, calling the numpy modules one function at a time costs
about 0.9 ms per step whatever N (some fifty small-array calls; MuJoCo's own
step is 10 us at N = 4: see docs/performance.md). So one compiled call per
physics step does all of it for the whole swarm, composing the laws where
they are defined (each once, compiled: controllers/compiled.py): the
reference generator's step (controllers/reference.py), the scoring of the
step just taken, the control law (controllers/lqr.py, pid.py or se3.py,
by its registry code: controllers/__init__.py), the mixer
(controllers/mixer.py) and the rotors' wrench and lag (swarm_mj/sim/rotors.py).
The numpy API of those modules runs the same functions.

`fly` goes further: a whole planner period in one call, MuJoCo's own C
`mj_step` called from compiled code between the steps (through its address in
the library the bindings loaded), back in Python only for what needs it: a
contact, a failure, the 50 Hz record. Where that address cannot be found the
loop calls `step` once per physics step instead.

Every array the kernel keeps is allocated once per run by `FlightLoop`: the
per-vehicle state is one structured array (N,) of `STATE`, whose fields are
the laws' own; the gains and limits one record of `CONSTANTS`, filled from
the designs and the controller modules' limits when the run begins; the run's
accumulators one record of `SCALARS`. Compiled once per machine and cached
(numba's cache=True, with a stamp that covers the laws' files): the first
physical run on a fresh install takes about 27 s, most of it compiling (on a
2-core AMD EPYC, see docs/performance.md), later processes load it in well under one.
"""

from __future__ import annotations

import ctypes
import functools
import os
import time
from collections import namedtuple

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from controllers import CONTROLLERS, lqr, mixer, pid, reference, se3
from controllers.compiled import WORK_COLUMNS, WORK_ROWS, decorators, fields
from controllers.reference import ReferenceGains
from controllers.rows import z_up
from controllers.vehicle import VehicleParams
from swarm_mj.sim import rotors

_compiled, _inlined = decorators(__file__, depends=(rotors.__file__,))
# `fly` releases the GIL while it steps (MuJoCo's C step included): blocks of
# worlds fly side by side in threads (swarm_mj/sim/worlds.py).
_released = numba.njit(error_model="numpy", cache=True, nogil=True)

# The loop's own per-vehicle fields: the position error after the last step;
# the run's scores (squared errors, samples far from the reference, samples),
# added up on the first vehicle of the vehicle's run (`score_into`, its index:
# 0 for a run alone, each world's own in a block of worlds, swarm_mj/sim/
# worlds.py), so that a world adds them up in the order its run alone does;
# 1.0 while its failures are looked for (a world whose vehicle failed stops
# looking, as a run does).
LOOP_STATE = [
    ("error", "f8", 3),
    ("score_into", "i8"),
    ("score_sq_err", "f8"),
    ("score_far", "f8"),
    ("score_samples", "f8"),
    ("watched", "f8"),
]
# Per vehicle: every law's state, and the loop's own.
STATE = np.dtype(fields(reference.STATE, lqr.STATE, pid.STATE, se3.STATE, rotors.STATE, LOOP_STATE))
# The loop's own constants: the physics step and the failure and scoring bounds.
LOOP_CONSTANTS = [
    ("dt", "f8"),
    ("far_sq", "f8"),
    ("runaway_speed_sq", "f8"),
    ("runaway_distance_sq", "f8"),
]
CONSTANTS = np.dtype(
    fields(
        reference.CONSTANTS,
        lqr.CONSTANTS,
        pid.CONSTANTS,
        se3.CONSTANTS,
        mixer.CONSTANTS,
        rotors.CONSTANTS,
        LOOP_CONSTANTS,
    )
)
# The run's clock and step count.
SCALARS = np.dtype(
    [
        ("time", "f8"),  # s, time along the path segment
        ("steps", "f8"),  # physics steps the controller has run (PID: position loop every few)
        ("first", "f8"),  # 1.0 before the controller's first step (no last gyro reading yet)
    ]
)

# Codes `step` returns.
OK, UNSTABLE, FLIPPED, RUNAWAY = 0, 1, 2, 3
# The control laws' branches (their registry codes).
LQR, PID = CONTROLLERS["lqr"].code, CONTROLLERS["pid"].code
SE3 = CONTROLLERS["se3"].code
# A controller outside the loop (a user's, in Python): its rotor thrusts come
# through `apply_commands`, never through `step`'s control.
USER = -1
# MuJoCo's warnings of a state gone bad (it resets the state when it sees one).
_BAD_QACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_BAD_QVEL = int(mujoco.mjtWarning.mjWARN_BADQVEL)
_BAD_QPOS = int(mujoco.mjtWarning.mjWARN_BADQPOS)

# The arrays a step reads and writes, bound once per run (`FlightLoop.bind`):
# qpos, qvel, xfrc_applied and the warning counts of mjData; adr (N, 3) each
# vehicle's qpos and qvel address and root body id; measured (N, 6) the sensed
# position and velocity; state (N,) of STATE; scalars (1,) of SCALARS;
# constants (1,) of CONSTANTS.
Bound = namedtuple("Bound", "qpos qvel xfrc warnings adr measured state scalars constants")
# What `fly` needs of MuJoCo (`FlightLoop.bind_mujoco`): the scene's
# contact-count sensor (a view), the vehicles' body ids, and the C addresses
# of mj_step, the model and the data.
Mujoco = namedtuple("Mujoco", "contacts bodies mj_step model data")


@_compiled
def step(b, score, control, use_measured, check, controller):
    """One physics step of the closed loop for the whole swarm, on the bound
    arrays `b`.

    score: the step just taken: advance the reference and add the squared
    errors of live vehicles; check: also look for a failed vehicle; control:
    the commands for the next step, into xfrc_applied, and advance the rotor
    lag. The sensed state (`b.measured`) is used instead of the true state
    when `use_measured`. `controller`: the law's registry code. Returns (code,
    agent): OK, UNSTABLE (MuJoCo flagged bad qacc, qvel or qpos and reset the
    state), FLIPPED or RUNAWAY and the first vehicle it happened to.
    """
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    rot = np.empty((3, 3))
    return _step(b, score, control, use_measured, check, controller, work, rot)


@_compiled
def _step(b, score, control, use_measured, check, controller, work, rot):
    """`step`'s body, on the caller's scratch arrays. The laws are inlined
    into it (a call per vehicle passing a dozen arrays would cost their
    reference counts); it is called, once per physics step, by `step` and
    `fly`: inlined into both it was compiled twice, and a fresh install's
    first run took 75 s instead of 27 (docs/performance.md)."""
    qpos, qvel, xfrc, adr, st = b.qpos, b.qvel, b.xfrc, b.adr, b.state
    sc = b.scalars[0]
    c = b.constants[0]
    n = st.shape[0]
    code, agent = OK, -1
    pos, vel, rate, q, cmd = work[18], work[19], work[20], work[21], work[22]
    if score:
        warnings = b.warnings
        if warnings[_BAD_QACC] or warnings[_BAD_QVEL] or warnings[_BAD_QPOS]:
            return UNSTABLE, -1
        sc.time += c.dt
        t = sc.time
        flipped, runaway = -1, -1
        for i in range(n):
            s = st[i]
            reference.reference_step(s, c, t, work)
            pa, va = adr[i, 0], adr[i, 1]
            err_sq = 0.0
            for a in range(3):
                e = qpos[pa + a] - s.ref_p[a]
                s.error[a] = e
                err_sq += e * e
            if s.live > 0.0:
                world = st[s.score_into]
                world.score_sq_err += err_sq
                if err_sq > c.far_sq:
                    world.score_far += 1.0
                world.score_samples += 1.0
                if check and s.watched > 0.0:
                    if flipped < 0 and z_up(qpos[pa + 3 : pa + 7]) < 0.0:
                        flipped = i
                    v_sq = qvel[va] ** 2 + qvel[va + 1] ** 2 + qvel[va + 2] ** 2
                    if runaway < 0 and (
                        v_sq > c.runaway_speed_sq or err_sq > c.runaway_distance_sq
                    ):
                        runaway = i
        if flipped >= 0:
            code, agent = FLIPPED, flipped
        elif runaway >= 0:
            code, agent = RUNAWAY, runaway
    if not control:
        return code, agent
    first = sc.first > 0.0
    run_position = False
    if controller == PID:
        run_position = int(sc.steps) % int(c.pid_position_every) == 0
    for i in range(n):
        s = st[i]
        pa, va, body = adr[i, 0], adr[i, 1], adr[i, 2]
        for a in range(3):
            if use_measured:
                pos[a] = b.measured[i, a]
                vel[a] = b.measured[i, 3 + a]
            else:
                pos[a] = qpos[pa + a]
                vel[a] = qvel[va + a]
            rate[a] = qvel[va + 3 + a]
        for a in range(4):
            q[a] = qpos[pa + 3 + a]
        rotors.rotation(q, rot)
        if controller == LQR:
            lqr.lqr_law(s, c, pos, q, vel, rate, c.dt, cmd, work)
        elif controller == SE3:
            se3.se3_law(s, c, pos, rot, vel, rate, first, cmd, work)
        else:
            pid.pid_update(s, c, pos, rot, vel, rate, run_position, first, cmd, work)
        mixer.mix_one(cmd, c, c.rotor_lo, c.rotor_hi, cmd, work)
        # The rotors' wrench from their present thrust, then the lag towards the command.
        rotors.rotor_wrench(s, c, rot, xfrc[body], work)
        rotors.rotor_lag(s, c, cmd)
    sc.steps += 1.0
    sc.first = 0.0
    return code, agent


@_compiled
def apply_commands(b, commands):
    """The control half of `step` for a controller that is not compiled in (a
    user's, run from Python): the rotors' wrench from their present thrust
    into xfrc_applied, then the lag towards `commands` (N, 4), rotor thrusts
    clamped to their range; no law and no mixer (the controller returns rotor
    thrusts). The same rotor functions `step` calls, vehicle by vehicle."""
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    rot = np.empty((3, 3))
    qpos, adr, st = b.qpos, b.adr, b.state
    c = b.constants[0]
    q = work[21]
    for i in range(st.shape[0]):
        s = st[i]
        for a in range(4):
            q[a] = qpos[adr[i, 0] + 3 + a]
        rotors.rotation(q, rot)
        rotors.rotor_wrench(s, c, rot, b.xfrc[adr[i, 2]], work)
        rotors.rotor_lag(s, c, commands[i])
    b.scalars[0].steps += 1.0
    b.scalars[0].first = 0.0


@_compiled
def new_waypoint(st, scalars, constants, waypoint):
    """The reference's next path segment for every vehicle, towards `waypoint` (N, 3)."""
    c = constants[0]
    for i in range(st.shape[0]):
        reference.new_segment(st[i], c, waypoint[i])
    scalars[0].time = 0.0


@intrinsic
def _call_mj_step(typingctx, function, model, data):
    """Call `void mj_step(const mjModel*, mjData*)` at the address `function`
    (all three int64 addresses): MuJoCo's step from compiled code."""

    def codegen(context, builder, signature, args):
        address, m, d = args
        pointer = ir.IntType(8).as_pointer()
        signature_ = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        target = builder.inttoptr(address, signature_.as_pointer())
        builder.call(target, [builder.inttoptr(m, pointer), builder.inttoptr(d, pointer)])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.int64), codegen


@_released
def fly(b, m, wind, first, steps, step0, record_every, touching, check, controller, record):
    """Physics steps `first`, first + 1, ... of a planner period of `steps`, each
    `mj_step` (through its C address, with the model's and data's: `m`) then
    `step`'s scoring and the next step's commands (none after the last), all
    here, on the bound arrays `b`.

    Every `record_every`-th step of the run (`step0` + s + 1 the step's
    number) the vehicles' poses, tracking errors and the time go into
    `record` (poses (S, N, 7), errors (S, N, 3), times (S,), count (1,):
    record.StateRecord's arrays). Stops after the step that needs the
    caller: MuJoCo flagged a bad state (not recorded), a vehicle failed
    (when `check`), a contact exists now or did at the last step
    (`touching`; `m.contacts` is the scene's contact-count sensor), or the
    period ends. `wind` (steps, N, 3): forces added to the rotor wrench of
    `m.bodies` before each step (empty: calm). Returns (s, code, agent): the
    last step taken and `step`'s code for it.
    """
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    rot = np.empty((3, 3))
    xfrc, bodies, contacts = b.xfrc, m.bodies, m.contacts
    last = steps - 1
    # True and False, typed as booleans rather than as the literals: `_step` is
    # then compiled once, for `step` (whose flags come from Python) and here.
    scored, unmeasured = steps > 0, steps < 0
    for s in range(first, steps):
        if wind.shape[0]:
            for i in range(bodies.shape[0]):
                for a in range(3):
                    xfrc[bodies[i], a] += wind[s, i, a]
        _call_mj_step(m.mj_step, m.model, m.data)
        code, agent = _step(b, scored, s < last, unmeasured, check, controller, work, rot)
        if code == UNSTABLE:
            return s, code, agent
        number = step0 + s + 1
        if number % record_every == 0:
            _record(b, record, number * b.constants[0].dt)
        if code != OK or contacts[0] > 0 or touching:
            return s, code, agent
    return last, OK, -1


@_inlined
def _record(b, record, time):
    """One sample of every vehicle's pose and tracking error, at `time` (s)."""
    poses, errors, times, count = record
    k = count[0]
    if k >= times.shape[0]:
        return  # full (cannot happen: sized for the run)
    qpos, adr, st = b.qpos, b.adr, b.state
    for i in range(st.shape[0]):
        for a in range(7):
            poses[k, i, a] = qpos[adr[i, 0] + a]
        for a in range(3):
            errors[k, i, a] = st[i].error[a]
    times[k] = time
    count[0] = k + 1


@functools.cache
def mj_step_address() -> int | None:
    """The C address of `mj_step` in the MuJoCo library the bindings loaded (the
    same file opened again is the same library), or None where it cannot be
    found: then the loop steps MuJoCo from Python."""
    folder = os.path.dirname(mujoco.__file__)
    for name in sorted(os.listdir(folder)):
        if not name.startswith(("libmujoco", "mujoco")) or not (
            ".so" in name or name.endswith((".dylib", ".dll"))
        ):
            continue
        try:
            library = ctypes.CDLL(os.path.join(folder, name))
            return ctypes.cast(library.mj_step, ctypes.c_void_p).value
        except (OSError, AttributeError):
            continue
    return None


def _struct_address(wrapped) -> int | None:
    """The C address of the mjModel or mjData behind a binding object, or None.

    The bindings have no public accessor for it; `_address` is the attribute
    their maintainers point to for C interop (google-deepmind/mujoco issues
    983, 2453, 2564), so it is read here and only here.
    """
    return getattr(wrapped, "_address", None)


class FlightLoop:
    """The buffers of one physical run and the compiled step over them.

    Args:
      controller: a name in the registry `controllers.CONTROLLERS`; design:
        what its design function made of the vehicle (`LQRDesign`, `PIDGains`).
        None (and design None): a controller outside the loop, whose rotor
        thrusts each step are written into `commands` and applied by
        `apply_commands`.
      params: the vehicle's parameters; start (N, 3): where the vehicles
        hover; adr (N, 3): each vehicle's qpos address, qvel address and root
        body id; dt: the physics step; period, max_speed, max_acceleration:
        the reference generator's (controllers/reference.py).
      far, runaway_speed, runaway_distance: the scoring's and the failure
        check's bounds (m, m/s, m).
    """

    def __init__(
        self,
        controller: str,
        design,
        params: VehicleParams,
        start: np.ndarray,
        adr: np.ndarray,
        dt: float,
        period: float,
        max_speed: float | None,
        max_acceleration: float | None,
        *,
        far: float,
        runaway_speed: float,
        runaway_distance: float,
    ):
        entry = None if controller is None else CONTROLLERS.lookup(controller)
        self.controller = USER if entry is None else entry.code
        self.adr = np.ascontiguousarray(adr, dtype=np.int64)
        st = np.zeros(len(start), STATE)
        for name in ("ref_p", "p0", "p1"):
            st[name] = start
        st["thrust"] = params.hover_rotor_thrusts
        st["efficiency"] = 1.0
        st["b3_des"][:, 2] = 1.0
        st["live"] = 1.0
        st["watched"] = 1.0
        self.state = st
        self.scalars = np.zeros(1, SCALARS)
        self.scalars["first"] = 1.0
        self.measured = np.zeros((len(start), 6))
        self.commands = np.zeros((len(start), 4))  # N, an outside controller's (USER)
        # Wall time in `fly`: physics, reference, law, mixer, rotors and scoring,
        # what a peer's jitted closed loop does (`swarm-mj bench`).
        self.flight_s = 0.0
        self.constants = np.zeros(1, CONSTANTS)
        c = self.constants[0]
        gains = ReferenceGains.for_bandwidth(reference.reference_bandwidth(period, params))
        reference.fill_constants(c, gains, period, dt, max_speed, max_acceleration)
        mixer.fill_constants(c, params.allocation)
        rotors.fill_constants(c, params, dt)
        if entry is not None:
            entry.load().fill_constants(c, design, dt)
        c["dt"] = dt
        c["far_sq"] = far**2
        c["runaway_speed_sq"] = runaway_speed**2
        c["runaway_distance_sq"] = runaway_distance**2

    # Named views of the state, for the code around the loop.
    @property
    def thrust(self) -> np.ndarray:
        return self.state["thrust"]

    @property
    def efficiency(self) -> np.ndarray:
        return self.state["efficiency"]

    @property
    def error(self) -> np.ndarray:
        """(N, 3) position - reference after the last scored step."""
        return self.state["error"]

    @property
    def reference(self) -> np.ndarray:
        return self.state["ref_p"]

    def set_live(self, live: np.ndarray) -> None:
        self.state["live"] = live

    def accumulators(self, first: int = 0) -> tuple[float, int, int]:
        """(sum of squared errors, samples, samples far from the reference) of
        the run whose scores add up on vehicle `first` (LOOP_STATE)."""
        s = self.state[first]
        return float(s["score_sq_err"]), int(s["score_samples"]), int(s["score_far"])

    def restore_accumulators(self, saved: tuple[float, int, int]) -> None:
        s = self.state[0]
        s["score_sq_err"], s["score_samples"], s["score_far"] = saved

    def new_waypoint(self, waypoint: np.ndarray) -> None:
        new_waypoint(
            self.state, self.scalars, self.constants, np.ascontiguousarray(waypoint, dtype=float)
        )

    def bind(self, qpos, qvel, xfrc_applied, warnings) -> None:
        """The arrays of mjData the step reads and writes (views, taken once):
        qpos, qvel, xfrc_applied and the warning counts (`data.warning.number`)."""
        self._bound = Bound(
            qpos, qvel, xfrc_applied, warnings, self.adr, self.measured, self.state,
            self.scalars, self.constants,
        )  # fmt: skip
        # Compile (first use on this machine) or load the cached code now, in
        # the set-up, not in the first step of the loop.
        step(self._bound, False, False, False, False, self.controller)
        if self.controller == USER:  # and `apply_commands`, on no vehicle
            nobody = self._bound._replace(state=self.state[:0], scalars=self.scalars.copy())
            apply_commands(nobody, self.commands[:0])

    def step(self, *, score: bool, control: bool, measured: bool, check: bool) -> tuple[int, int]:
        """The compiled `step` on the bound arrays (see there): score the step
        just taken, compute the next step's commands, from the `measured` state
        (else the true one), checking for a failed vehicle."""
        if control and self.controller == USER:
            raise ValueError("an outside controller's commands go through apply_commands")
        return step(self._bound, score, control, measured, check, self.controller)

    def apply_commands(self) -> None:
        """The compiled `apply_commands` on the bound arrays, with `commands`."""
        apply_commands(self._bound, self.commands)

    def bind_mujoco(self, model, data, contacts: np.ndarray, bodies: np.ndarray) -> bool:
        """Let `fly` step MuJoCo itself: the compiled model and data, the view of
        the scene's contact-count sensor and the vehicles' body ids. False (and
        `fly` unavailable) where MuJoCo's C step cannot be reached."""
        address = mj_step_address()
        m, d = _struct_address(model), _struct_address(data)
        if address is None or m is None or d is None:
            return False
        self._mujoco = Mujoco(contacts, np.ascontiguousarray(bodies, dtype=np.int64), address, m, d)
        self._calm = np.zeros((0, len(bodies), 3))
        nothing = (np.zeros((0, len(bodies), 7)), np.zeros((0, len(bodies), 3)), np.zeros(0))
        self.fly(0, 0, 0, 1, False, False, record=(*nothing, np.zeros(1, np.int64)))  # compile now
        return True

    def fly(
        self,
        first: int,
        steps: int,
        step0: int,
        record_every: int,
        touching: bool,
        check: bool,
        wind: np.ndarray | None = None,
        *,
        record: tuple,
    ) -> tuple[int, int, int]:
        """The compiled `fly` on the bound arrays (see there); `wind` (steps, N, 3)
        or None; `record`: (poses, errors, times, count), the arrays of a
        `record.StateRecord`."""
        forces = self._calm if wind is None else wind
        start = time.perf_counter()
        out = fly(
            self._bound, self._mujoco, forces, first, steps, step0, record_every, touching,
            check, self.controller, record,
        )  # fmt: skip
        self.flight_s += time.perf_counter() - start
        return out
