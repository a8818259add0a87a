"""LQR position control designed with python-control on the hover linearisation
of the compiled vehicle model.

The linearisation is MuJoCo's own: `mjd_transitionFD` differentiates one
physics step of the vehicle's MJCF (rotor actuators and their lag included)
at hover, giving the discrete-time A (16 x 16) and B (16 x 4) of the state
[position (3), rotation vector (3), linear velocity (3, world),
angular velocity (3, body), rotor thrusts (4)] and the rotor commands (12 x 12
and no rotor states for a vehicle whose rotors have no lag).
`control.dlqr` turns Bryson's-rule weights into the gain K. Nothing here is
tuned for one vehicle: the weights are tolerances in SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from controllers import mixer
from controllers.compiled import WORK_COLUMNS, WORK_ROWS, decorators
from controllers.mixer import to_wrench
from controllers.reference import STATE as REFERENCE_STATE
from controllers.rows import clip, row_scale, z_up
from controllers.vehicle import VehicleParams, vehicle_params

compiled, inlined = decorators(__file__)


@dataclass(frozen=True)
class LQRTolerances:
    """Bryson's rule: the deviation of each quantity that costs as much as any other."""

    position: float = 0.05  # m
    angle: float = 0.3  # rad
    velocity: float = 0.5  # m/s
    rate: float = 3.0  # rad/s
    thrust: float = 0.12  # fraction of the hover thrust per rotor


@dataclass(frozen=True)
class LQRDesign:
    gain: np.ndarray  # (4, 16) K, u = u_hover - K x; (4, 12) for rotors without lag
    hover_command: np.ndarray  # (4,) N per rotor
    A: np.ndarray  # (16, 16) discrete-time, one physics step
    B: np.ndarray  # (16, 4)
    Q: np.ndarray
    R: np.ndarray
    riccati: np.ndarray  # (16, 16) S, the solution of the discrete algebraic Riccati equation
    closed_loop_poles: np.ndarray  # eigenvalues of A - B K
    params: VehicleParams
    thrust_per_acceleration: np.ndarray  # (4,) N per m/s^2: each rotor's share of m a_z
    # s: the integral of the position error enters the law as an extra position
    # error of integral / integral_time (PI action on position; see
    # `integrate_position_error`).
    integral_time: float

    @property
    def collective_share(self) -> np.ndarray:
        """(4,) rotor thrusts per newton of collective thrust, with no torque."""
        return self.thrust_per_acceleration / self.params.mass


def design_lqr(model: mujoco.MjModel, tolerances: LQRTolerances = LQRTolerances()) -> LQRDesign:
    """Linearise the single-vehicle `model` at hover and solve the discrete LQR."""
    params = vehicle_params(model)
    if model.nv != 6 or model.na not in (0, 4):
        raise ValueError(
            "design_lqr needs the model of one vehicle: a free joint and 4 rotors, "
            "all lagged or none"
        )
    data = mujoco.MjData(model)
    hover = params.hover_rotor_thrusts
    data.qpos[:] = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    if model.na:
        data.act[:] = hover
    data.ctrl[:] = hover
    mujoco.mj_forward(model, data)
    # State: 12 rigid-body deviations, then the 4 lagged rotor thrusts if any.
    nx = 12 + model.na
    a = np.zeros((nx, nx))
    b = np.zeros((nx, 4))
    mujoco.mjd_transitionFD(model, data, 1e-6, True, a, b, None, None)
    t = tolerances
    q = np.diag(
        np.concatenate(
            [
                np.full(3, t.position**-2),
                np.full(3, t.angle**-2),
                np.full(3, t.velocity**-2),
                np.full(3, t.rate**-2),
                np.zeros(model.na),  # rotor thrusts are penalised through the input
            ]
        )
    )
    r = np.diag((t.thrust * hover) ** -2.0)
    import control  # here: importing it (and scipy.signal) takes 2 s, paid by a design only

    k, s, poles = control.dlqr(a, b, q, r)
    # Integral action as slow as the PID's: a zero INTEGRAL_SLOWDOWN times
    # slower than the slowest closed-loop pole, so it removes steady offsets
    # (wind, a heavier payload, a weak motor) without reshaping the response.
    slowest = float(np.min(-np.log(np.abs(np.asarray(poles, complex))) / model.opt.timestep))
    return LQRDesign(
        gain=np.asarray(k),
        hover_command=hover,
        A=a,
        B=b,
        Q=q,
        R=r,
        riccati=np.asarray(s),
        closed_loop_poles=np.asarray(poles),
        params=params,
        thrust_per_acceleration=np.linalg.solve(params.allocation, [1.0, 0, 0, 0]) * params.mass,
        integral_time=INTEGRAL_SLOWDOWN / slowest,
    )


def fastest_pole(design: LQRDesign) -> float:
    """rad/s: the magnitude of the fastest closed-loop pole, as a continuous
    pole s = ln(z) / dt of the discrete design's z."""
    z = np.asarray(design.closed_loop_poles, complex)
    with np.errstate(divide="ignore"):
        return float(np.max(np.abs(np.log(z)))) / design.params.timestep


def design(model: mujoco.MjModel) -> LQRDesign:
    """The registry's design (controllers/__init__.py): `design_lqr` with the default tolerances."""
    return design_lqr(model)


INTEGRAL_SLOWDOWN = 10.0  # as controllers/pid.py
# The integral runs only while the position error is within its linear range
# (ERROR_LIMITS) and the velocity error is below INTEGRAL_SPEED (m/s): a steady
# offset, not a step's transient, which would wind it up. The extra position
# error it makes is bounded by INTEGRAL_LIMIT (m).
INTEGRAL_SPEED = 0.1
INTEGRAL_LIMIT = 0.2
# Saturations applied before the linear law: position error (m), velocity error
# (m/s), fed-forward acceleration (in g). Within them the law stays within the
# small-angle regime it was designed for (0.3 m x K gives about 0.35 rad of tilt).
ERROR_LIMITS = {"position": 0.3, "velocity": 1.0, "acceleration": 0.5}

# Per vehicle: the reference (controllers/reference.py), the position error's
# integral (m s) and the rotors' present thrusts (N).
STATE = [*REFERENCE_STATE[:3], ("integral", "f8", 3), ("thrust", "f8", 4)]
# The law's constants (one record): the design's, and the limits above as
# they are when the record is filled (`fill_constants`).
CONSTANTS = [
    ("lqr_gain", "f8", (4, 16)),  # K, its first lqr_columns columns
    ("lqr_columns", "i8"),
    ("lqr_hover", "f8", 4),
    ("lqr_thrust_per_acceleration", "f8", 4),
    ("lqr_collective_share", "f8", 4),
    ("lqr_integral_time", "f8"),
    ("lqr_gravity", "f8"),
    ("lqr_position_limit", "f8"),
    ("lqr_velocity_limit", "f8"),
    ("lqr_acceleration_limit", "f8"),  # g
    ("lqr_integral_speed", "f8"),
    ("lqr_integral_limit", "f8"),
]


def fill_constants(record, design: LQRDesign, dt: float | None = None) -> None:
    """Write the law's `CONSTANTS` into `record` (any record that has them): the
    design's, and this module's limits as they are now. (`dt`: the step, as
    the other laws take it; the LQR's is in its design.)"""
    gain = np.asarray(design.gain, dtype=float)
    record["lqr_gain"] = 0.0
    record["lqr_gain"][:, : gain.shape[1]] = gain
    record["lqr_columns"] = gain.shape[1]
    record["lqr_hover"] = design.hover_command
    record["lqr_thrust_per_acceleration"] = design.thrust_per_acceleration
    record["lqr_collective_share"] = design.collective_share
    record["lqr_integral_time"] = design.integral_time
    record["lqr_gravity"] = design.params.gravity
    record["lqr_position_limit"] = ERROR_LIMITS["position"]
    record["lqr_velocity_limit"] = ERROR_LIMITS["velocity"]
    record["lqr_acceleration_limit"] = ERROR_LIMITS["acceleration"]
    record["lqr_integral_speed"] = INTEGRAL_SPEED
    record["lqr_integral_limit"] = INTEGRAL_LIMIT


def constants(design: LQRDesign) -> np.ndarray:
    """A record (1,) of `CONSTANTS` for `design`."""
    out = np.zeros(1, np.dtype(CONSTANTS))
    fill_constants(out[0], design)
    return out


@inlined
def rotation_vector_of(q, out):
    """The rotation vector (3,) into `out` of the unit quaternion q (w, x, y, z),
    the short way round."""
    sign = -1.0 if q[0] < 0.0 else 1.0
    vx, vy, vz = sign * q[1], sign * q[2], sign * q[3]
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    angle = 2.0 * math.atan2(s, sign * q[0])
    scale = angle / s if s > 1e-12 else 2.0
    out[0] = vx * scale
    out[1] = vy * scale
    out[2] = vz * scale


@inlined
def lqr_command(s, c, pos, q, vel, rate, out, work):
    """Rotor thrust commands (4,) into `out` for vehicle `s` (its reference,
    integral and rotor thrusts) at position, quaternion, velocity and body rate
    (pos, q, vel, rate); scratch rows 7-12 of `work`.

    The reference acceleration is fed forward as the attitude and collective
    thrust that produce it at small angles (yaw held at zero). The linear law is
    only valid near hover, so the position and velocity errors and the
    fed-forward acceleration are saturated (`ERROR_LIMITS`) before it: far from
    the reference the vehicle flies towards it at bounded tilt instead of
    flipping. The integral enters as an extra position error of integral /
    integral_time.
    """
    g = c.lqr_gravity
    lim_p = c.lqr_position_limit
    lim_v = c.lqr_velocity_limit
    lim_a = c.lqr_acceleration_limit * g
    ra = work[7]
    k = row_scale(s.ref_a[0], s.ref_a[1], s.ref_a[2], lim_a)
    for a in range(3):
        ra[a] = s.ref_a[a] * k
    ep = work[8]
    ev = work[9]
    kp = row_scale(pos[0] - s.ref_p[0], pos[1] - s.ref_p[1], pos[2] - s.ref_p[2], lim_p)
    kv = row_scale(vel[0] - s.ref_v[0], vel[1] - s.ref_v[1], vel[2] - s.ref_v[2], lim_v)
    for a in range(3):
        # (ref + clip(x - ref)) - ref: the clipped state's error
        ep[a] = (s.ref_p[a] + (pos[a] - s.ref_p[a]) * kp) - s.ref_p[a]
        ev[a] = (s.ref_v[a] + (vel[a] - s.ref_v[a]) * kv) - s.ref_v[a]
        ep[a] += s.integral[a] / c.lqr_integral_time
    rv = work[12]
    rotation_vector_of(q, rv)
    dev = work[10]
    ref_angle = (-ra[1] / g, ra[0] / g, 0.0)
    for a in range(3):
        dev[a] = ep[a]
        dev[3 + a] = rv[a] - ref_angle[a]
        dev[6 + a] = ev[a]
        dev[9 + a] = rate[a]
    ref_thrust = work[11]
    for r in range(4):
        ref_thrust[r] = c.lqr_hover[r] + ra[2] * c.lqr_thrust_per_acceleration[r]
        dev[12 + r] = s.thrust[r] - ref_thrust[r]  # used by a lagged design's last columns
    collective = 0.0
    for r in range(4):
        acc = 0.0
        for j in range(c.lqr_columns):
            acc += dev[j] * c.lqr_gain[r, j]
        out[r] = ref_thrust[r] - acc
        collective += out[r]
    # The linear law asks for vertical force; a tilted vehicle gets only cos(tilt)
    # of its thrust upwards, so the collective is divided by it (up to 60 degrees).
    extra = collective * (1.0 / clip(z_up(q), 0.5, 1.0) - 1.0)
    for r in range(4):
        out[r] += extra * c.lqr_collective_share[r]


@inlined
def lqr_integrate(s, c, pos, vel, dt, work):
    """Vehicle `s`'s integral of the position error after one step of `dt`, from
    the raw (unclipped) errors; scratch row 12 of `work`."""
    e = work[12]
    for a in range(3):
        e[a] = pos[a] - s.ref_p[a]
    small = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) < c.lqr_position_limit
    bound = c.lqr_integral_limit * c.lqr_integral_time
    for a in range(3):
        value = s.integral[a]
        if small and abs(vel[a] - s.ref_v[a]) < c.lqr_integral_speed:
            value = value + e[a] * dt
        s.integral[a] = clip(value, -bound, bound)


@inlined
def lqr_law(s, c, pos, q, vel, rate, dt, out, work):
    """One step of the law for vehicle `s`: the wrench (T, tx, ty, tz) into
    `out` (4,) of `lqr_command`'s rotor thrusts, then the integral advanced by
    `dt`; scratch rows 7-13 of `work`."""
    lqr_command(s, c, pos, q, vel, rate, out, work)
    lqr_integrate(s, c, pos, vel, dt, work)
    wrench = work[13]
    to_wrench(c, out, wrench)
    for r in range(4):
        out[r] = wrench[r]


@compiled
def _laws(st, constants, position, quat, velocity, rate, dt, out):
    c = constants[0]
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    for i in range(st.shape[0]):
        lqr_law(st[i], c, position[i], quat[i], velocity[i], rate[i], dt, out[i], work)


class LQRController:
    """The law for N vehicles with its integral; call once per physics step of `dt`
    (`lqr_law` over the vehicles). The rotor thrusts it reads are given per call."""

    def __init__(self, design: LQRDesign, n: int, dt: float):
        self.design, self.dt = design, dt
        self.state = np.zeros(n, np.dtype(STATE))
        self.constants = np.zeros(1, np.dtype(CONSTANTS + mixer.CONSTANTS))
        fill_constants(self.constants[0], design)
        mixer.fill_constants(self.constants[0], design.params.allocation)

    @property
    def integral(self) -> np.ndarray:
        return self.state["integral"].copy()

    def update(
        self, position, quat, velocity, body_rate, thrust, p_ref, v_ref, a_ref
    ) -> np.ndarray:
        """Wrench (N, 4): collective thrust (N) and body torques (N m), for the mixer."""
        st = self.state
        st["ref_p"], st["ref_v"], st["ref_a"] = p_ref, v_ref, a_ref
        if np.shape(thrust)[-1]:  # rotors without lag have no thrust state (N, 0)
            st["thrust"] = thrust
        out = np.empty((len(st), 4))
        _laws(st, self.constants, _rows(position), _rows(quat), _rows(velocity),
              _rows(body_rate), float(self.dt), out)  # fmt: skip
        return out

    def wrench(self, position, quat, rot, velocity, body_rate, thrust, p_ref, v_ref, a_ref):
        """`update`, with the arguments every registered law's numpy form takes."""
        return self.update(position, quat, velocity, body_rate, thrust, p_ref, v_ref, a_ref)


Law = LQRController  # the registry's numpy form of the law (controllers/__init__.py)


@compiled
def _commands(st, constants, position, quat, velocity, rate, out):
    c = constants[0]
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    for i in range(st.shape[0]):
        lqr_command(st[i], c, position[i], quat[i], velocity[i], rate[i], out[i], work)


@compiled
def _integrate(st, constants, position, velocity, dt):
    c = constants[0]
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    for i in range(st.shape[0]):
        lqr_integrate(st[i], c, position[i], velocity[i], dt, work)


@compiled
def _rotation_vectors(quat, out):
    for i in range(quat.shape[0]):
        rotation_vector_of(quat[i], out[i])


def _rows(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


def _state(ref_position, ref_velocity, ref_acceleration=None, integral=None, thrust=None):
    st = np.zeros(len(ref_position), np.dtype(STATE))
    st["ref_p"], st["ref_v"] = ref_position, ref_velocity
    for name, value in (("ref_a", ref_acceleration), ("integral", integral), ("thrust", thrust)):
        if value is not None and np.shape(value)[-1]:  # rotors without lag: thrust (N, 0)
            st[name] = value
    return st


def integrate_position_error(
    design: LQRDesign,
    integral: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    ref_position: np.ndarray,
    ref_velocity: np.ndarray,
    dt: float,
) -> np.ndarray:
    """The integral (N, 3) of the position error (m s) after one step of `dt`
    (`lqr_integrate` over the vehicles)."""
    st = _state(ref_position, ref_velocity, integral=integral)
    _integrate(st, constants(design), _rows(position), _rows(velocity), float(dt))
    return st["integral"].copy()


def rotation_vector(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) of unit quaternions (N, 4), the short way round."""
    q = _rows(quat_wxyz)
    out = np.empty((len(q), 3))
    _rotation_vectors(q, out)
    return out


def lqr_commands(
    design: LQRDesign,
    position: np.ndarray,
    quat_wxyz: np.ndarray,
    velocity: np.ndarray,
    body_rate: np.ndarray,
    thrust: np.ndarray,
    ref_position: np.ndarray,
    ref_velocity: np.ndarray,
    ref_acceleration: np.ndarray,
    integral: np.ndarray | None = None,
) -> np.ndarray:
    """Rotor thrust commands (N, 4) for N vehicles (`lqr_command` over them).

    position, velocity (N, 3) world; quat_wxyz (N, 4); body_rate (N, 3) body
    frame; thrust (N, 4) the rotors' present thrusts; references (N, 3);
    integral (N, 3) the position error's integral (`integrate_position_error`;
    None: zero).
    """
    st = _state(ref_position, ref_velocity, ref_acceleration, integral, thrust)
    out = np.empty((len(st), 4))
    _commands(st, constants(design), _rows(position), _rows(quat_wxyz), _rows(velocity),
              _rows(body_rate), out)  # fmt: skip
    return out
