"""Geometric tracking control on SE(3) (Lee, Leok and McClamroch, CDC 2010),
with gains placed on the compiled vehicle model.

The law, z up (as RotorPy's SE3Control and Crazyflow write it), with the
gains per unit mass and per unit inertia (kx = m kp, kR = J kr in the paper's
terms):

    F_des = m (a_ref - kp e_p - kd e_v + g e3)           e_p = p - p_ref, e_v = v - v_ref
    f     = F_des . R e3                                 collective thrust along body z
    b3d   = F_des / |F_des|,  b2d = b3d x b1c / |.|,  b1d = b2d x b3d,  R_d = [b1d b2d b3d]
    e_R   = 1/2 vee(R_d^T R - R^T R_d),  e_W = W - R^T R_d W_d
    M     = J (-kr e_R - kw e_W) + W x J W

b1c = (1, 0, 0): the references carry no yaw (heading zero). W_d is the turn
of b3d the reference's jerk asks for (Mellinger and Kumar's h_omega,
`rows.jerk_rate`, which the PID feeds forward too; the jerk is the change of
the reference's acceleration over a step, clipped to rows.JERK_LIMIT), with
the paper's term -J (W x R^T R_d W_d); the derivative of F_des's feedback
terms (it needs the measured acceleration) is left out, so W_d is pure
feedforward and leaves the placed poles where they are. W_d' is taken as 0
(it would need the reference's snap), and its term with it.

The paper's model applies the wrench at once; here the rotors lag (tau). A
proportional loop on the rotors' present thrusts (the state the LQR also
feeds back) asks for the wrench plus kappa times what the rotors still lack
of it, which speeds their lag up to tau / (1 + kappa): kappa is the PID's
kdd (controllers/pid.py, `_attitude_pole_sum`: 1 for the Crazyflie, 0.33 for
the 1 kg vehicle, capped by its angular authority). Without it the poles'
sum stayed at 1 / tau and 21% of samples were beyond 0.15 m in
formation-square. Rotors without lag have no thrust state: kappa = 0.

Gains: no number is typed in. Linearised about hover with the rotors' thrust
lag tau (first order, on every rotor), per unit mass and inertia:

    lateral (x with pitch):  tau s^5 + s^4 + kw s^3 + kr s^2 + kr kd s + kr kp
    vertical:                tau s^3 + s^2 + kd_z s + kp_z
    yaw:                     tau s^3 + s^2 + kw_z s + kr_z

with tau the sped-up lag (below). The s^4 (s^2) coefficient is fixed by the
plant: whatever the gains, the poles' real parts sum to -1 / tau. So the gains
follow from a pole pattern scaled to that sum (the cascaded PID's patterns,
controllers/pid.py, whose lateral chain has the same form): kw = tau c2,
kr = tau c3, kd = c4 / c3, kp = c5 / c3 of the monic polynomial. The sum is
the PID's lateral one (`pid.lateral_design`): rotors without lag, or faster
than MIN_LAG (20 ms), are designed for MIN_LAG and get no thrust loop.

The paper's law has no saturations; as in the other laws, the position error,
velocity error, fed-forward acceleration and tilt are bounded before it
(`ERROR_LIMITS`), so far from its reference a vehicle closes in at bounded
speed and tilt instead of flipping. There is no integral action (the paper's
law has none): a vehicle heavier than its model hangs low by the weight
error over kp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers import mixer, rows
from controllers.compiled import WORK_COLUMNS, WORK_ROWS, decorators
from controllers.mixer import to_wrench
from controllers.pid import (
    LATERAL_POLES,
    MIN_LAG,
    VERTICAL_POLES,
    YAW_POLES,
    lateral_design,
)
from controllers.reference import STATE as REFERENCE_STATE
from controllers.rows import body_torque, jerk_rate, row_scale
from controllers.vehicle import VehicleParams, vehicle_params

compiled, inlined = decorators(__file__)

# Saturations before the law, as the PID's (controllers/pid.py, where each is
# argued): the position error is clipped where kp e = kd v at this approach
# speed (m/s); the velocity error (m/s); the fed-forward acceleration and the
# horizontal acceleration asked for (in g; 0.8 g is about 39 degrees of tilt).
ERROR_LIMITS = {
    "approach_speed": 0.7,
    "velocity": 1.0,
    "feedforward": 0.5,
    "tilt_acceleration": 0.8,
}
FALL_LIMIT = 0.9  # g: never ask to fall faster than this (b3d stays up)


@dataclass(frozen=True)
class SE3Gains:
    kp: np.ndarray  # (3,) 1/s^2, position, per unit mass, [x, y, z]
    kd: np.ndarray  # (3,) 1/s, velocity
    kr: np.ndarray  # (3,) 1/s^2, attitude error, per unit inertia, body [x, y, z]
    kw: np.ndarray  # (3,) 1/s, body rate
    poles: dict[str, np.ndarray]  # the placed closed-loop poles of each channel
    design_lag: float  # s, the rotors' lag the gains were placed for (sped up)
    thrust_loop: float  # kappa: wrench fed back per newton the rotors lag behind
    angular_acceleration_limit: np.ndarray  # (3,) rad/s^2 the law may ask, body axes
    params: VehicleParams

    def position_limit(self) -> tuple[float, float]:
        """m, horizontal and vertical: where the position error is clipped."""
        speed = ERROR_LIMITS["approach_speed"]
        return speed * self.kd[0] / self.kp[0], speed * self.kd[2] / self.kp[2]


def _place(pattern: np.ndarray, pole_sum: float) -> tuple[np.ndarray, np.ndarray]:
    """Monic characteristic polynomial (highest power first) and its poles."""
    poles = -pattern * pole_sum / pattern.real.sum()
    return np.real(np.poly(poles)), poles


def design_se3(params: VehicleParams) -> SE3Gains:
    """Place the poles of the linearised law for the vehicle `params` (from its MJCF)."""
    lag = float(np.max(params.motor_tau))
    # The PID's lateral pole sum (its lag handling: rotors without lag, or
    # faster than MIN_LAG, designed for MIN_LAG; the sum capped by the
    # angular authority). The gains are placed for the lag 1 / pole_sum.
    _, _, pole_sum, alpha_limit = lateral_design(params)
    tau = 1.0 / pole_sum
    c, lateral = _place(LATERAL_POLES, 1.0 / tau)
    kw_rp, kr_rp, kd_xy, kp_xy = tau * c[2], tau * c[3], c[4] / c[3], c[5] / c[3]
    c, vertical = _place(VERTICAL_POLES, 1.0 / tau)
    kd_z, kp_z = tau * c[2], tau * c[3]
    c, yaw = _place(YAW_POLES, 1.0 / tau)
    kw_yaw, kr_yaw = tau * c[2], tau * c[3]
    return SE3Gains(
        kp=np.array([kp_xy, kp_xy, kp_z]),
        kd=np.array([kd_xy, kd_xy, kd_z]),
        kr=np.array([kr_rp, kr_rp, kr_yaw]),
        kw=np.array([kw_rp, kw_rp, kw_yaw]),
        poles={"lateral": lateral, "vertical": vertical, "yaw": yaw},
        design_lag=tau,
        thrust_loop=_thrust_loop(lag, pole_sum),
        angular_acceleration_limit=alpha_limit,
        params=params,
    )


def _thrust_loop(lag: float, pole_sum: float) -> float:
    """kappa, which speeds rotors of lag `lag` (s) to 1 / `pole_sum`; as the
    PID's kdd, none for rotors faster than MIN_LAG (they would answer it within
    a step and chatter at the step rate) nor where the authority allows less
    than the rotors' own pole sum (the rotors are then faster than designed)."""
    if lag < MIN_LAG:
        return 0.0
    return max(lag * pole_sum - 1.0, 0.0)


def fastest_pole(gains: SE3Gains) -> float:
    """rad/s: the magnitude of the fastest placed closed-loop pole."""
    return float(max(np.abs(p).max() for p in gains.poles.values()))


def design(model) -> SE3Gains:
    """The registry's design (controllers/__init__.py): `design_se3` on the model's parameters."""
    return design_se3(vehicle_params(model))


# Per vehicle: the reference, and its acceleration at the last step (for the
# reference's jerk).
STATE = [*REFERENCE_STATE[:3], ("last_ref_a", "f8", 3), ("thrust", "f8", 4)]
# The law's constants (one record): the gains, the vehicle's mass and
# inertia, and this module's limits as they are when the record is filled.
CONSTANTS = [
    ("se3_kp", "f8", 3),
    ("se3_kd", "f8", 3),
    ("se3_kr", "f8", 3),
    ("se3_kw", "f8", 3),
    ("se3_inertia", "f8", (3, 3)),
    ("se3_mass", "f8"),
    ("se3_gravity", "f8"),
    ("se3_lateral_limit", "f8"),  # m
    ("se3_vertical_limit", "f8"),  # m
    ("se3_velocity_limit", "f8"),  # m/s
    ("se3_feedforward_limit", "f8"),  # g
    ("se3_tilt_limit", "f8"),  # g
    ("se3_fall_limit", "f8"),  # g
    ("se3_jerk_limit", "f8"),  # g/s
    ("se3_dt", "f8"),  # s
    ("se3_thrust_loop", "f8"),
    ("se3_alpha", "f8", 3),  # rad/s^2, the angular acceleration limit
]


def fill_constants(record, gains: SE3Gains, dt: float) -> None:
    """Write the law's `CONSTANTS` into `record` (any record that has them):
    the gains', the step `dt`, and this module's limits as they are now."""
    p = gains.params
    record["se3_kp"], record["se3_kd"] = gains.kp, gains.kd
    record["se3_kr"], record["se3_kw"] = gains.kr, gains.kw
    record["se3_inertia"], record["se3_mass"], record["se3_gravity"] = p.inertia, p.mass, p.gravity
    record["se3_lateral_limit"], record["se3_vertical_limit"] = gains.position_limit()
    record["se3_velocity_limit"] = ERROR_LIMITS["velocity"]
    record["se3_feedforward_limit"] = ERROR_LIMITS["feedforward"]
    record["se3_tilt_limit"] = ERROR_LIMITS["tilt_acceleration"]
    record["se3_fall_limit"] = FALL_LIMIT
    record["se3_jerk_limit"] = rows.JERK_LIMIT
    record["se3_dt"] = dt
    record["se3_thrust_loop"] = gains.thrust_loop
    record["se3_alpha"] = gains.angular_acceleration_limit


def constants(gains: SE3Gains, dt: float) -> np.ndarray:
    """A record (1,) of `CONSTANTS` and the mixer's for `gains` stepped every `dt`."""
    out = np.zeros(1, np.dtype(CONSTANTS + mixer.CONSTANTS))
    fill_constants(out[0], gains, dt)
    mixer.fill_constants(out[0], gains.params.allocation)
    return out


@inlined
def desired_rotation(f, rd):
    """R_d (3, 3) into `rd`: body z along the force `f` (3,), body x as close
    to world x (heading zero) as that allows; columns b1d, b2d, b3d."""
    n = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    b3 = (f[0] / n, f[1] / n, f[2] / n)
    # b2d = b3d x (1, 0, 0), normalised; never zero while b3d points up.
    b2 = (0.0, b3[2], -b3[1])
    m = math.sqrt(b2[1] * b2[1] + b2[2] * b2[2])
    b2 = (0.0, b2[1] / m, b2[2] / m)
    b1 = (
        b2[1] * b3[2] - b2[2] * b3[1],
        b2[2] * b3[0] - b2[0] * b3[2],
        b2[0] * b3[1] - b2[1] * b3[0],
    )
    for a in range(3):
        rd[a, 0] = b1[a]
        rd[a, 1] = b2[a]
        rd[a, 2] = b3[a]


@inlined
def attitude_error(rot, rd, err):
    """e_R = 1/2 vee(R_d^T R - R^T R_d) (3,) into `err`, body frame."""
    # (R_d^T R)[i, j] = sum_k rd[k, i] rot[k, j]; the matrix is E - E^T.
    e12, e21, e02, e20, e01, e10 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for k in range(3):
        e12 += rd[k, 1] * rot[k, 2]
        e21 += rd[k, 2] * rot[k, 1]
        e02 += rd[k, 0] * rot[k, 2]
        e20 += rd[k, 2] * rot[k, 0]
        e01 += rd[k, 0] * rot[k, 1]
        e10 += rd[k, 1] * rot[k, 0]
    # vee(S) = (S[2, 1], S[0, 2], S[1, 0]) of the skew S = (E - E^T) / 2.
    err[0] = 0.5 * (e21 - e12)
    err[1] = 0.5 * (e02 - e20)
    err[2] = 0.5 * (e10 - e01)


@inlined
def se3_law(s, c, pos, rot, vel, rate, first, out, work):
    """The wrench (f, Mx, My, Mz) into `out` (4,) for vehicle `s` (its
    reference and last reference acceleration) at position, orientation (3, 3)
    body-to-world, velocity and body rate; `first`: no last reference
    acceleration yet. Scratch rows 7-14 of `work` (R_d in rows 11-13)."""
    g = c.se3_gravity
    lat, vert = c.se3_lateral_limit, c.se3_vertical_limit
    ep, ev, acc = work[7], work[8], work[9]
    for a in range(3):
        ep[a] = pos[a] - s.ref_p[a]
        ev[a] = vel[a] - s.ref_v[a]
    k = row_scale(ep[0], ep[1], 0.0, lat)
    ep[0] *= k
    ep[1] *= k
    ep[2] = min(max(ep[2], -vert), vert)
    k = row_scale(ev[0], ev[1], ev[2], c.se3_velocity_limit)
    kf = row_scale(s.ref_a[0], s.ref_a[1], s.ref_a[2], c.se3_feedforward_limit * g)
    for a in range(3):
        acc[a] = s.ref_a[a] * kf - c.se3_kp[a] * ep[a] - c.se3_kd[a] * ev[a] * k
    k = row_scale(acc[0], acc[1], 0.0, c.se3_tilt_limit * g)
    acc[0] *= k
    acc[1] *= k
    acc[2] = max(acc[2], -c.se3_fall_limit * g)
    f = work[10]
    m = c.se3_mass
    for a in range(3):
        f[a] = m * acc[a]
    f[2] += m * g
    thrust = max(f[0] * rot[0, 2] + f[1] * rot[1, 2] + f[2] * rot[2, 2], 0.0)
    rd = work[11:14, :3]
    desired_rotation(f, rd)
    err = work[14]
    attitude_error(rot, rd, err)
    # W_d from the reference's jerk (Mellinger and Kumar 2011): the turn of
    # b3d that the fed-forward acceleration asks for, b3d x j / |F_des / m|
    # (`rows.jerk_rate`). Pure feedforward: the feedback terms' derivative is
    # left out, so the placed poles stay where they are.
    w = work[7]  # world frame
    lift = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) / m
    limit = c.se3_jerk_limit * g
    jerk_rate(s.ref_a, s.last_ref_a, kf, c.se3_dt, first, rd[:, 2], limit, lift, w)
    # R^T R_d W_d: W_d into the present body frame.
    wd = work[9]
    for a in range(3):
        wd[a] = rot[0, a] * w[0] + rot[1, a] * w[1] + rot[2, a] * w[2]
    # M = J (-kr e_R - kw e_W) + W x J W - J (W x R^T R_d W_d)   (W_d' = 0)
    alpha = work[7]
    for a in range(3):
        alpha[a] = -c.se3_kr[a] * err[a] - c.se3_kw[a] * (rate[a] - wd[a])
    alpha[0] -= rate[1] * wd[2] - rate[2] * wd[1]
    alpha[1] -= rate[2] * wd[0] - rate[0] * wd[2]
    alpha[2] -= rate[0] * wd[1] - rate[1] * wd[0]
    # At most the share of the rotors' angular authority the PID's rate loop
    # may ask (pid.TORQUE_SHARE): beyond it the mixer cuts the torque anyway,
    # and a law that keeps asking for more than it gets loses its damping.
    for a in range(3):
        alpha[a] = min(max(alpha[a], -c.se3_alpha[a]), c.se3_alpha[a])
    out[0] = thrust
    body_torque(c.se3_inertia, rate, alpha, out, work[8], work[10])
    # The rotors' thrust loop: the wrench asked for, plus kappa times what the
    # lagged rotors still lack of it (their present thrusts' wrench).
    now = work[8]
    to_wrench(c, s.thrust, now)
    for r in range(4):
        out[r] += c.se3_thrust_loop * (out[r] - now[r])


@compiled
def _laws(st, constants, position, rot, velocity, rate, first, out):
    c = constants[0]
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    for i in range(st.shape[0]):
        se3_law(st[i], c, position[i], rot[i], velocity[i], rate[i], first, out[i], work)


@compiled
def _desired(force, out):
    for i in range(force.shape[0]):
        desired_rotation(force[i], out[i])


@compiled
def _errors(rot, rd, out):
    for i in range(rot.shape[0]):
        attitude_error(rot[i], rd[i], out[i])


def _rows(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


def desired_rotations(force: np.ndarray) -> np.ndarray:
    """R_d (N, 3, 3) for desired forces (N, 3) (`desired_rotation` over them)."""
    f = _rows(force)
    out = np.empty((len(f), 3, 3))
    _desired(f, out)
    return out


def attitude_errors(rot: np.ndarray, rot_des: np.ndarray) -> np.ndarray:
    """e_R (N, 3) of orientations (N, 3, 3) against desired ones (`attitude_error`)."""
    r, rd = _rows(rot), _rows(rot_des)
    out = np.empty((len(r), 3))
    _errors(r, rd, out)
    return out


class SE3Controller:
    """The law for N vehicles (`se3_law` over them); call `update` once per
    physics step of `dt` (the reference's jerk is its acceleration's change
    over one call)."""

    def __init__(self, gains: SE3Gains, n: int, dt: float):
        self.gains, self.dt = gains, dt
        self.state = np.zeros(n, np.dtype(STATE))
        self.constants = constants(gains, dt)
        self.state["thrust"] = gains.params.hover_rotor_thrusts
        self._steps = 0

    def update(
        self, position, rot, velocity, body_rate, p_ref, v_ref, a_ref, thrust=None
    ) -> np.ndarray:
        """Wrench (N, 4): collective thrust (N) and body torques (N m), for the mixer.

        position, velocity (N, 3) world; rot (N, 3, 3) body-to-world; body_rate
        (N, 3) body frame; references (N, 3); thrust (N, 4) the rotors' present
        thrusts (None or (N, 0): rotors without lag, whose thrust loop is off).
        """
        st = self.state
        if thrust is not None and np.shape(thrust)[-1]:
            st["thrust"] = thrust
        st["ref_p"], st["ref_v"], st["ref_a"] = p_ref, v_ref, a_ref
        out = np.empty((len(st), 4))
        _laws(st, self.constants, _rows(position), _rows(rot), _rows(velocity),
              _rows(body_rate), self._steps == 0, out)  # fmt: skip
        self._steps += 1
        return out

    def wrench(self, position, quat, rot, velocity, body_rate, thrust, p_ref, v_ref, a_ref):
        """`update`, with the arguments every registered law's numpy form takes."""
        return self.update(position, rot, velocity, body_rate, p_ref, v_ref, a_ref, thrust)


Law = SE3Controller  # the registry's numpy form of the law (controllers/__init__.py)
