"""Cascaded PID control with gains placed on the compiled vehicle model.

The cascade, at Crazyflie-like rates:

    position loop (100 Hz):   a = a_ref + kp e + kd de/dt + ki int(e)    (x, y and z gains)
                              + kdd_z (a_ref - a_measured) on z
                              thrust = m (a + g z) . b3,   b3 desired along a + g z
                              (tilt first, then yaw to zero)
    attitude loop (physics):  rate_cmd = ka * attitude error + w_ff     (body frame)
                              w_ff = b3 x jerk_ref / |a + g|, the turn the
                              reference's jerk asks for (SE(3)'s W_d)
    rate loop (physics):      torque = J (kr (rate_cmd - rate) - kdd d(rate)/dt) + rate x J rate

and the mixer after it. No gain is typed in: each is solved from the closed
loop's characteristic polynomial on the linearised vehicle, whose slowest
part is the motor lag tau. Without the rate loop's D term (the derivative of
the gyro, i.e. the angular acceleration the lagged rotors produce) the sum of
the poles could not move from -1/tau; with it the sum is (1 + kdd)/tau. The
vertical loop does the same with the measured vertical acceleration (kdd_z). The
pole *patterns* are fixed here, scaled so their real parts sum to
LAG_SPEEDUP/tau. So the gains follow the model's motor time constant, mass and
inertia, and a vehicle with faster motors gets faster loops by itself.

Linearised about hover, with the thrust lag tau (first-order, on every rotor):
    roll/pitch + lateral: tau s^5 + (1+kdd) s^4 + kr s^3 + kr ka s^2 + kr ka kd s + kr ka kp
    vertical position:    tau s^3 + (1+kdd_z) s^2 + kd s + kp
    yaw:                  tau s^3 + (1+kdd) s^2 + kr s + kr ka
(per unit inertia and mass; the lateral loop asks for tilt a / g).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers import rows
from controllers.compiled import WORK_COLUMNS, WORK_ROWS, decorators
from controllers.reference import STATE as REFERENCE_STATE
from controllers.rows import body_torque, clip, jerk_rate, row_scale
from controllers.vehicle import VehicleParams, angular_acceleration_authority, vehicle_params

compiled, inlined = decorators(__file__)

# Pole patterns, normalised to real parts of mean 1 (they are scaled to sum to
# LAG_SPEEDUP / tau). Lateral: found by a search minimising the linear 2%
# settling time of a step subject to under 5% overshoot and a damping ratio of
# at least 0.5 for every pole (`python scripts/pid_poles.py` repeats it): 0.75 s
# for tau = 72 ms, 1.5% overshoot. (Without the damping bound the search found
# a pair at zeta 0.35 that settled faster but let the attitude oscillate and
# flip a vehicle in the aggregation scenario; zeta >= 0.7 tracked too slowly.)
LATERAL_POLES = np.array([0.96, 1.0 + 1.3j, 1.0 - 1.3j, 1.02 + 1.26j, 1.02 - 1.26j])
VERTICAL_POLES = np.array([1.0, 1.0 + 0.3j, 1.0 - 0.3j])  # well damped: no overshoot
YAW_POLES = np.array([1.0, 1.0 + 0.3j, 1.0 - 0.3j])
# Integral action: a zero this many times slower than the slowest pole, so it
# removes steady errors (a heavier payload, wind) without reshaping the step.
INTEGRAL_SLOWDOWN = 10.0
# The integrator runs only while the position error is within its linear
# range (not clipped, see ERROR_LIMITS) and the velocity error below
# INTEGRAL_SPEED (m/s): a steady offset, not the transient of a step, which
# would wind it up. Its share of the commanded acceleration is bounded (in g,
# enough for a 20% heavier vehicle).
INTEGRAL_SPEED = 0.1
INTEGRAL_LIMIT = 0.2
# Saturations before the linear law: the position error is clipped where
# kp e = kd v for this approach speed (m/s), so far from its reference a
# vehicle closes in at about that speed whatever its gains; the velocity error
# (m/s); the fed-forward reference acceleration (in g; 0.8 left 8-10% of
# samples more than 0.15 m off the reference in the formation scenarios); the
# whole horizontal acceleration asked for (in g: about 39 degrees of tilt; 0.5
# left 11-14% off, 1.0 put vehicles on the ground).
ERROR_LIMITS = {
    "approach_speed": 0.7,
    "velocity": 1.0,
    "feedforward": 0.5,
    "tilt_acceleration": 0.8,
}
# The reference's jerk is fed forward as a body rate (`jerk_turn`), clipped to
# rows.JERK_LIMIT, as the SE(3) law's W_d.
POSITION_RATE = 100.0  # Hz, the Crazyflie's position loop
LAG_SPEEDUP = 2.0  # pole sum of every channel in units of 1/tau (1 + kdd); 3 was unstable
# Share of the rotors' angular acceleration authority the rate loop may ask for;
# beyond it the mixer would cut the request anyway, and a loop that keeps
# asking for more than it gets (the 1 kg vehicle's did, 5x over) oscillates.
TORQUE_SHARE = 0.8
# Share of that the attitude loop plans to brake with (the rest is the rate
# loop's to correct with): see _sqrt_controller.
BRAKE_SHARE = 0.5
# The design lag is at least this (s): a file of plain motors models no lag,
# but no propeller changes its thrust much faster; a fixed time, not a number
# of physics steps, so the gains (and the path flown) do not depend on the step.
MIN_LAG = 0.02


def _place(pattern: np.ndarray, pole_sum: float) -> tuple[np.ndarray, np.ndarray]:
    """Monic characteristic polynomial (highest power first) and its poles."""
    poles = -pattern * pole_sum / pattern.real.sum()
    return np.real(np.poly(poles)), poles


@dataclass(frozen=True)
class PIDGains:
    lateral: tuple[float, float, float]  # kp (1/s^2), kd (1/s), ki (1/s^3)
    vertical: tuple[float, float, float]
    attitude: np.ndarray  # (3,) ka, 1/s: rate per radian of attitude error, body axes
    rate: np.ndarray  # (3,) kr, 1/s: angular acceleration per rad/s of rate error
    rate_derivative: float  # kdd: angular acceleration fed back per measured one
    vertical_acceleration: float  # kdd_z: vertical acceleration fed back per measured one
    poles: dict[str, np.ndarray]  # the placed closed-loop poles of each channel
    design_lag: float  # s, the tau the gains were placed for
    params: VehicleParams
    position_period: float  # s
    angular_acceleration_limit: np.ndarray  # (3,) rad/s^2 the rate loop may ask, body axes

    @property
    def position_gains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(kp, kd, ki), each (3,) per axis [x, y, z], of the position loop."""
        kp, kd, ki = (
            np.array([lat, lat, vert])
            for lat, vert in zip(self.lateral, self.vertical, strict=True)
        )
        return kp, kd, ki

    def position_limit(self) -> tuple[float, float]:
        """m, horizontal and vertical: where the position error is clipped
        (kp e = kd v at ERROR_LIMITS' approach speed, as it is now)."""
        speed = ERROR_LIMITS["approach_speed"]
        return (
            speed * self.lateral[1] / self.lateral[0],
            speed * self.vertical[1] / self.vertical[0],
        )

    def position_every(self, dt: float) -> int:
        """Physics steps of `dt` per run of the position loop."""
        return max(1, round(self.position_period / dt))


def design_pid(params: VehicleParams, position_rate: float = POSITION_RATE) -> PIDGains:
    """Place the poles of the cascade for the vehicle `params` (from its MJCF)."""
    # The pole sum is sized on each axis's authority alone (a tilt step about
    # one axis, `_attitude_pole_sum`); the rate loop's clip is the joint limit,
    # which holds when roll, pitch and yaw ask at once.
    tau, speedup, pole_sum, _ = lateral_design(params)
    alpha_limit = angular_acceleration_limit(params)
    c, lateral_poles = _place(LATERAL_POLES, pole_sum)
    kdd = tau * c[1] - 1.0
    kr_rp = tau * c[2]
    ka_rp = c[3] / c[2]
    kd_xy, kp_xy = c[4] / c[3], c[5] / c[3]
    c, vertical_poles = _place(VERTICAL_POLES, speedup / tau)
    kdd_z, kd_z, kp_z = tau * c[1] - 1.0, tau * c[2], tau * c[3]
    c, yaw_poles = _place(YAW_POLES, pole_sum)  # the same kdd as roll and pitch
    kr_yaw, ka_yaw = tau * c[2], c[3] / c[2]

    def integral(kp, poles):
        return kp * np.abs(poles.real).min() / INTEGRAL_SLOWDOWN

    return PIDGains(
        lateral=(kp_xy, kd_xy, integral(kp_xy, lateral_poles)),
        vertical=(kp_z, kd_z, integral(kp_z, vertical_poles)),
        attitude=np.array([ka_rp, ka_rp, ka_yaw]),
        rate=np.array([kr_rp, kr_rp, kr_yaw]),
        rate_derivative=kdd,
        vertical_acceleration=kdd_z,
        poles={"lateral": lateral_poles, "vertical": vertical_poles, "yaw": yaw_poles},
        design_lag=tau,
        params=params,
        position_period=1.0 / position_rate,
        angular_acceleration_limit=alpha_limit,
    )


def lateral_design(params: VehicleParams) -> tuple[float, float, float, np.ndarray]:
    """The lateral channel's design for the vehicle `params`: the design lag tau
    (s), the speed-up of the other channels (their pole sum in units of
    1 / tau), the lateral pole sum (1/s) and the angular acceleration limit
    (3,) rad/s^2 of each axis alone (TORQUE_SHARE of its authority: the SE(3)
    law's clip, controllers/se3.py; the PID clips to the joint
    `angular_acceleration_limit`)."""
    lag = float(np.max(params.motor_tau))
    tau = max(lag, MIN_LAG)
    # The D terms (kdd, kdd_z: the measured accelerations fed back) speed up a
    # loop beyond its lag's pole sum 1 / tau; rotors faster than the design lag
    # answer them within one step, which they would then drive at the step
    # rate (the path would depend on the physics step): such rotors get none.
    speedup = LAG_SPEEDUP if lag >= MIN_LAG else 1.0
    alpha_limit = TORQUE_SHARE * angular_acceleration_authority(params)
    pole_sum = min(_attitude_pole_sum(tau, alpha_limit[:2].min()), speedup / tau)
    if pole_sum * tau < 1.0:
        # The rotors' authority allows less than the lag's own pole sum 1 / tau
        # (kdd >= 0): the loops are designed as for rotors that slow, kdd = 0.
        tau = 1.0 / pole_sum
    return tau, speedup, pole_sum, alpha_limit


def _attitude_pole_sum(tau: float, alpha_limit: float) -> float:
    """Pole sum (1/s) of the lateral channel: LAG_SPEEDUP / tau, unless that makes
    the attitude loop's natural frequency sqrt(kr ka) so high that the largest
    tilt (`ERROR_LIMITS`) would ask for more angular acceleration than the
    rotors give (sqrt(kr ka) <= sqrt(alpha_limit / tilt)); below 1 / tau the
    design lag is raised to match (`design_pid`). The Crazyflie keeps 2 / tau;
    the 1 kg vehicle, with a quarter of its angular authority, gets about
    1.3 / tau (at 2 / tau it flipped in the swarm).
    """
    pole_sum = LAG_SPEEDUP / tau
    c, _ = _place(LATERAL_POLES, pole_sum)
    frequency = np.sqrt(tau * c[3])  # sqrt(kr ka), grows as pole_sum^1.5
    tilt = np.arctan(ERROR_LIMITS["tilt_acceleration"])
    allowed = np.sqrt(alpha_limit / tilt)
    if frequency > allowed:
        pole_sum *= (allowed / frequency) ** (2.0 / 3.0)
    return pole_sum


def angular_acceleration_limit(params: VehicleParams) -> np.ndarray:
    """(3,) rad/s^2 the rate loop may ask about each body axis, chosen jointly
    so that roll, pitch and yaw all at their limits at once stay within every
    rotor's margin from hover (the mixer's inverse allocation): roll and pitch
    share TORQUE_SHARE of the margin, yaw (which the mixer sheds first) the
    rest. Per axis alone each could take the whole margin; in a diagonal move
    on an X layout roll and pitch then asked for twice what the rotors give
    together, the mixer cut both and the attitude loop oscillated."""
    hover = params.hover_rotor_thrusts
    margin = np.minimum(hover - params.thrust_min, params.thrust_max - hover)  # (R,) N
    # Rotor thrust (N) per rad/s^2 about each axis: the inverse allocation's
    # torque columns times the inertia. Over the margin: the share of each
    # rotor's margin one rad/s^2 takes.
    use = np.abs(np.linalg.inv(params.allocation)[:, 1:]) * np.diag(params.inertia)
    use = use / margin[:, None]
    roll_pitch = TORQUE_SHARE / use[:, :2].sum(axis=1).max()
    yaw = (1.0 - TORQUE_SHARE) / use[:, 2].max()
    return np.array([roll_pitch, roll_pitch, yaw])


def fastest_pole(gains: PIDGains) -> float:
    """rad/s: the magnitude of the fastest placed closed-loop pole."""
    return float(max(np.abs(p).max() for p in gains.poles.values()))


def design(model) -> PIDGains:
    """The registry's design (controllers/__init__.py): `design_pid` on the model's parameters."""
    return design_pid(vehicle_params(model))


# Per vehicle: the reference (controllers/reference.py), the position error's
# integral, the position loop's held output (acceleration and desired body z),
# the last gyro reading and the last vertical velocity.
STATE = [
    *REFERENCE_STATE[:3],
    ("integral", "f8", 3),
    ("held_acc", "f8", 3),
    ("b3_des", "f8", 3),
    ("last_rate", "f8", 3),
    ("last_vz", "f8"),
    ("last_ref_a", "f8", 3),  # the reference's acceleration at the last step
    ("ff_scale", "f8"),  # the fed-forward acceleration's clip factor
    ("lift", "f8"),  # m/s^2, |a + g| of the position loop's output
]
# The cascade's constants (one record): the gains, and the limits of this
# module as they are when the record is filled (`fill_constants`).
CONSTANTS = [
    ("pid_kp", "f8", 3),
    ("pid_kd", "f8", 3),
    ("pid_ki", "f8", 3),
    ("pid_ka", "f8", 3),
    ("pid_kr", "f8", 3),
    ("pid_alpha", "f8", 3),  # angular acceleration limit
    ("pid_brake", "f8", 3),  # angular acceleration the attitude loop plans to brake with
    ("pid_inertia", "f8", (3, 3)),
    ("pid_lateral_limit", "f8"),
    ("pid_vertical_limit", "f8"),
    ("pid_position_every", "f8"),
    ("pid_kdd", "f8"),
    ("pid_kdd_z", "f8"),
    ("pid_mass", "f8"),
    ("pid_gravity", "f8"),
    ("pid_dt", "f8"),
    ("pid_velocity_limit", "f8"),
    ("pid_feedforward_limit", "f8"),  # g
    ("pid_tilt_limit", "f8"),  # g
    ("pid_jerk_limit", "f8"),  # g/s
    ("pid_integral_speed", "f8"),
    ("pid_integral_limit", "f8"),  # g
]


def fill_constants(record, gains: PIDGains, dt: float) -> None:
    """Write the cascade's `CONSTANTS` into `record` (any record that has them):
    the gains', and this module's limits as they are now."""
    p = gains.params
    record["pid_kp"], record["pid_kd"], record["pid_ki"] = gains.position_gains
    record["pid_ka"], record["pid_kr"] = gains.attitude, gains.rate
    record["pid_alpha"] = gains.angular_acceleration_limit
    record["pid_brake"] = BRAKE_SHARE * gains.angular_acceleration_limit
    record["pid_inertia"] = p.inertia
    record["pid_lateral_limit"], record["pid_vertical_limit"] = gains.position_limit()
    record["pid_position_every"] = gains.position_every(dt)
    record["pid_kdd"], record["pid_kdd_z"] = gains.rate_derivative, gains.vertical_acceleration
    record["pid_mass"], record["pid_gravity"], record["pid_dt"] = p.mass, p.gravity, dt
    record["pid_velocity_limit"] = ERROR_LIMITS["velocity"]
    record["pid_feedforward_limit"] = ERROR_LIMITS["feedforward"]
    record["pid_tilt_limit"] = ERROR_LIMITS["tilt_acceleration"]
    record["pid_jerk_limit"] = rows.JERK_LIMIT
    record["pid_integral_speed"] = INTEGRAL_SPEED
    record["pid_integral_limit"] = INTEGRAL_LIMIT


def constants(gains: PIDGains, dt: float) -> np.ndarray:
    """A record (1,) of `CONSTANTS` for `gains` stepped every `dt`."""
    out = np.zeros(1, np.dtype(CONSTANTS))
    fill_constants(out[0], gains, dt)
    return out


@inlined
def pid_position_loop(s, c, pos, vel, first, work):
    """The position loop of vehicle `s`: its integral, held acceleration and
    desired body z; `first`: no last vertical velocity yet. Scratch rows 7-10."""
    g = c.pid_gravity
    lat, vert = c.pid_lateral_limit, c.pid_vertical_limit
    e = work[7]
    for a in range(3):
        e[a] = s.ref_p[a] - pos[a]
    inside_xy = math.sqrt(e[0] * e[0] + e[1] * e[1]) < lat
    inside = (inside_xy, inside_xy, abs(e[2]) < vert)
    k = row_scale(e[0], e[1], 0.0, lat)
    e[0] *= k
    e[1] *= k
    e[2] = clip(e[2], -vert, vert)
    de = work[8]
    for a in range(3):
        de[a] = s.ref_v[a] - vel[a]
    k = row_scale(de[0], de[1], de[2], c.pid_velocity_limit)
    period = c.pid_position_every * c.pid_dt
    for a in range(3):
        de[a] *= k
        integral = s.integral[a]
        if inside[a] and abs(de[a]) < c.pid_integral_speed:
            integral = integral + e[a] * period
        bound = c.pid_integral_limit * g / c.pid_ki[a]
        s.integral[a] = clip(integral, -bound, bound)
    k = row_scale(s.ref_a[0], s.ref_a[1], s.ref_a[2], c.pid_feedforward_limit * g)
    s.ff_scale = k
    ff = work[9]
    acc = work[10]
    for a in range(3):
        ff[a] = s.ref_a[a] * k
        acc[a] = ff[a] + c.pid_kp[a] * e[a] + c.pid_kd[a] * de[a] + c.pid_ki[a] * s.integral[a]
    # The measured vertical acceleration, from the velocity over one period.
    a_z = 0.0 if first else (vel[2] - s.last_vz) / period
    s.last_vz = vel[2]
    acc[2] += c.pid_kdd_z * (ff[2] - a_z)
    # Bounded tilt: the vertical part is kept (never asking to fall freely or
    # invert), the horizontal clipped to tilt_limit times the lift that is left
    # (at most g): the tilt stays within atan(tilt_limit) whatever the vertical
    # loop asks (as PX4 limits it). A horizontal bound of tilt_limit g alone let
    # a vehicle braking a climb (lift near 0) ask for up to 83 degrees, and flip.
    acc[2] = max(acc[2], -0.9 * g)
    k = row_scale(acc[0], acc[1], 0.0, c.pid_tilt_limit * min(g, acc[2] + g))
    acc[0] *= k
    acc[1] *= k
    b = (acc[0], acc[1], acc[2] + g)
    norm = math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    s.lift = norm
    for a in range(3):
        s.held_acc[a] = acc[a]
        s.b3_des[a] = b[a] / norm


@inlined
def sqrt_controller(error, gain, accel):
    """Rate command gain * error near zero, and beyond where that would ask for
    more angular acceleration than `accel` to stop in time, the rate from which
    `accel` stops exactly at zero error: sqrt(2 accel (|e| - d/2)), d = accel / gain^2.
    (ArduPilot's sqrt_controller; continuous in value and slope at |e| = d.)"""
    linear = accel / gain**2
    mag = abs(error)
    if mag <= linear:
        return gain * error
    return math.copysign(1.0, error) * math.sqrt(2.0 * accel * max(mag - 0.5 * linear, 0.0))


@inlined
def attitude_error(rot, b3_des, err):
    """Tilt-prioritised attitude error (3,) into `err`, body frame: roll/pitch
    turning the body z axis onto `b3_des`, and the yaw error to heading zero.

    Tilt and yaw are kept apart (as in Brescianini and D'Andrea's tilt-prioritised
    control): a yaw error, which the rotors correct slowly and the mixer sheds
    first, must not leak into the roll/pitch the vehicle needs to stay up.
    """
    b3 = (rot[0, 2], rot[1, 2], rot[2, 2])
    d = (b3_des[0], b3_des[1], b3_des[2])
    axis = (  # world frame, perpendicular to b3
        b3[1] * d[2] - b3[2] * d[1],
        b3[2] * d[0] - b3[0] * d[2],
        b3[0] * d[1] - b3[1] * d[0],
    )
    sin = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    cos = b3[0] * d[0] + b3[1] * d[1] + b3[2] * d[2]
    k = math.atan2(sin, cos) / max(sin, 1e-12)
    for a in range(2):  # into the body frame; its z part is zero
        err[a] = (rot[0, a] * axis[0] + rot[1, a] * axis[1] + rot[2, a] * axis[2]) * k
    err[2] = -math.atan2(rot[1, 0], rot[0, 0])


@inlined
def jerk_turn(s, c, rot, first, held, rate_ff, work):
    """The turn of b3_des the reference's jerk asks for (`rows.jerk_rate`, as
    the SE(3) law's W_d): w = b3_des x j / |a + g|, into `rate_ff` (3,) in
    the body frame. b3_des, `held` from an earlier run of the position loop
    (not computed at this step, from this step's reference), turns with it
    step by step, so the attitude loop does not pull back what the rate is
    turning. Scratch row 12."""
    d = s.b3_des
    w = work[12]  # world frame
    limit = c.pid_jerk_limit * c.pid_gravity
    jerk_rate(s.ref_a, s.last_ref_a, s.ff_scale, c.pid_dt, first, d, limit, s.lift, w)
    if held:
        turn = (w[1] * d[2] - w[2] * d[1], w[2] * d[0] - w[0] * d[2], w[0] * d[1] - w[1] * d[0])
        for a in range(3):
            d[a] += c.pid_dt * turn[a]
        norm = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        for a in range(3):
            d[a] /= norm
    for a in range(3):
        rate_ff[a] = rot[0, a] * w[0] + rot[1, a] * w[1] + rot[2, a] * w[2]


@inlined
def pid_update(s, c, pos, rot, vel, rate, run_position, first, out, work):
    """The cascade for vehicle `s`: the wrench (T, tx, ty, tz) into `out` (4,),
    from position, orientation (3, 3), velocity and body rate; the position
    loop runs when `run_position`; `first`: the cascade's first step (no last
    readings). Scratch rows 7-14 of `work`."""
    if run_position:
        pid_position_loop(s, c, pos, vel, first, work)
    g = c.pid_gravity
    # Thrust along the present body z: the projection tilts lift into the
    # asked-for direction and compensates the loss of lift when tilted.
    thrust = c.pid_mass * (
        s.held_acc[0] * rot[0, 2] + s.held_acc[1] * rot[1, 2] + (s.held_acc[2] + g) * rot[2, 2]
    )
    rate_ff = work[13]
    jerk_turn(s, c, rot, first, not run_position, rate_ff, work)
    err = work[11]
    attitude_error(rot, s.b3_des, err)
    alpha = work[12]
    for a in range(3):
        rate_cmd = sqrt_controller(err[a], c.pid_ka[a], c.pid_brake[a])
        if a < 2:  # the fed-forward turn (no yaw is asked)
            rate_cmd += rate_ff[a]
        # The gyro's derivative: the angular acceleration the rotors now give.
        last = rate[a] if first else s.last_rate[a]
        value = c.pid_kr[a] * (rate_cmd - rate[a]) - c.pid_kdd * (rate[a] - last) / c.pid_dt
        alpha[a] = clip(value, -c.pid_alpha[a], c.pid_alpha[a])
        s.last_rate[a] = rate[a]
    out[0] = max(thrust, 0.0)
    body_torque(c.pid_inertia, rate, alpha, out, work[13], work[14])


@compiled
def _update(st, constants, position, rot, velocity, rate, run_position, first, out):
    c = constants[0]
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    for i in range(st.shape[0]):
        pid_update(st[i], c, position[i], rot[i], velocity[i], rate[i], run_position, first,
                   out[i], work)  # fmt: skip


class PIDController:
    """The cascade for N vehicles; call `update` once per physics step.

    The position loop runs every `position_period` (rounded to whole physics
    steps) and its thrust and attitude are held in between; the attitude and
    rate loops run every step (`pid_update` over the vehicles).
    """

    def __init__(self, gains: PIDGains, n: int, dt: float):
        self.gains = gains
        self.dt = dt
        self.position_every = gains.position_every(dt)
        self.position_limit = gains.position_limit()  # m, horizontal and vertical
        self.state = np.zeros(n, np.dtype(STATE))
        self.state["b3_des"][:, 2] = 1.0
        self.constants = constants(gains, dt)
        self._steps = 0

    @property
    def integral(self) -> np.ndarray:
        return self.state["integral"].copy()

    def update(self, position, rot, velocity, body_rate, p_ref, v_ref, a_ref) -> np.ndarray:
        """Wrench (N, 4): collective thrust (N) and body torques (N m), for the mixer.

        position, velocity (N, 3) world; rot (N, 3, 3) body-to-world; body_rate
        (N, 3) body frame; references (N, 3).
        """
        st = self.state
        st["ref_p"], st["ref_v"], st["ref_a"] = p_ref, v_ref, a_ref
        out = np.empty((len(st), 4))
        rows = [np.ascontiguousarray(x, dtype=float) for x in (position, rot, velocity, body_rate)]
        _update(st, self.constants, *rows, self._steps % self.position_every == 0,
                self._steps == 0, out)  # fmt: skip
        self._steps += 1
        return out

    def wrench(self, position, quat, rot, velocity, body_rate, thrust, p_ref, v_ref, a_ref):
        """`update`, with the arguments every registered law's numpy form takes."""
        return self.update(position, rot, velocity, body_rate, p_ref, v_ref, a_ref)


Law = PIDController  # the registry's numpy form of the law (controllers/__init__.py)
