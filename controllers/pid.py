"""Cascaded PID control with gains placed on the compiled vehicle model.

The cascade, at Crazyflie-like rates:

    position loop (100 Hz):   a = a_ref + kp e + kd de/dt + ki int(e)    (x, y and z gains)
                              + kdd_z (a_ref - a_measured) on z
                              thrust = m (a + g z) . b3,   b3 desired along a + g z
                              (tilt first, then yaw to zero)
    attitude loop (physics):  rate_cmd = ka * attitude error            (body frame)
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

from dataclasses import dataclass

import numpy as np

from controllers.rows import clip_rows
from controllers.vehicle import VehicleParams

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
POSITION_RATE = 100.0  # Hz, the Crazyflie's position loop
LAG_SPEEDUP = 2.0  # pole sum of every channel in units of 1/tau (1 + kdd); 3 was unstable
# Share of the rotors' angular acceleration authority the rate loop may ask for;
# beyond it the mixer would cut the request anyway, and a loop that keeps
# asking for more than it gets (the 1 kg vehicle's did, 5x over) oscillates.
TORQUE_SHARE = 0.8
# Share of that the attitude loop plans to brake with (the rest is the rate
# loop's to correct with): see _sqrt_controller.
BRAKE_SHARE = 0.5
MIN_LAG = 5.0  # the design lag is at least this many physics steps (no-lag rotors)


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


def design_pid(params: VehicleParams, position_rate: float = POSITION_RATE) -> PIDGains:
    """Place the poles of the cascade for the vehicle `params` (from its MJCF)."""
    tau = max(float(np.max(params.motor_tau)), MIN_LAG * params.timestep)
    alpha_limit = TORQUE_SHARE * angular_acceleration_authority(params)
    pole_sum = _attitude_pole_sum(tau, alpha_limit[:2].min())
    c, lateral_poles = _place(LATERAL_POLES, pole_sum)
    kdd = tau * c[1] - 1.0
    kr_rp = tau * c[2]
    ka_rp = c[3] / c[2]
    kd_xy, kp_xy = c[4] / c[3], c[5] / c[3]
    c, vertical_poles = _place(VERTICAL_POLES, LAG_SPEEDUP / tau)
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


def _attitude_pole_sum(tau: float, alpha_limit: float) -> float:
    """Pole sum (1/s) of the lateral channel: LAG_SPEEDUP / tau, unless that makes
    the attitude loop's natural frequency sqrt(kr ka) so high that the largest
    tilt (`ERROR_LIMITS`) would ask for more angular acceleration than the
    rotors give (sqrt(kr ka) <= sqrt(alpha_limit / tilt)); never below 1 / tau
    (kdd >= 0). The Crazyflie keeps 2 / tau; the 1 kg vehicle, with a quarter of
    its angular authority, gets about 1.3 / tau (at 2 / tau it flipped in the swarm).
    """
    pole_sum = LAG_SPEEDUP / tau
    c, _ = _place(LATERAL_POLES, pole_sum)
    frequency = np.sqrt(tau * c[3])  # sqrt(kr ka), grows as pole_sum^1.5
    tilt = np.arctan(ERROR_LIMITS["tilt_acceleration"])
    allowed = np.sqrt(alpha_limit / tilt)
    if frequency > allowed:
        pole_sum *= (allowed / frequency) ** (2.0 / 3.0)
    return max(pole_sum, 1.0 / tau)


def angular_acceleration_authority(params: VehicleParams) -> np.ndarray:
    """(3,) rad/s^2: the angular acceleration about each body axis the rotors can
    give from hover (each rotor moved by the smaller of its margins up and down),
    from the model's rotor positions, thrust range, yaw torques and inertia."""
    hover = params.hover_rotor_thrusts
    margin = np.minimum(hover - params.thrust_min, params.thrust_max - hover)
    lever = np.abs(
        np.column_stack([params.rotor_pos[:, 1], params.rotor_pos[:, 0], params.rotor_torque])
    )
    return (margin @ lever) / np.diag(params.inertia)


def _sqrt_controller(error: np.ndarray, gain: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Rate command gain * error near zero, and beyond where that would ask for
    more angular acceleration than `accel` to stop in time, the rate from which
    `accel` stops exactly at zero error: sqrt(2 accel (|e| - d/2)), d = accel / gain^2.
    (ArduPilot's sqrt_controller; continuous in value and slope at |e| = d.)"""
    linear = accel / gain**2
    mag = np.abs(error)
    shaped = np.sign(error) * np.sqrt(2.0 * accel * np.maximum(mag - 0.5 * linear, 0.0))
    return np.where(mag <= linear, gain * error, shaped)


def _attitude_error(rot: np.ndarray, b3_des: np.ndarray) -> np.ndarray:
    """Tilt-prioritised attitude error (N, 3), body frame: roll/pitch turning the
    body z axis onto `b3_des` (N, 3), and the yaw error to heading zero.

    Tilt and yaw are kept apart (as in Brescianini and D'Andrea's tilt-prioritised
    control): a yaw error, which the rotors correct slowly and the mixer sheds
    first, must not leak into the roll/pitch the vehicle needs to stay up.
    """
    b3 = rot[:, :, 2]
    axis = np.cross(b3, b3_des)  # world frame, perpendicular to b3
    sin = np.linalg.norm(axis, axis=1)
    cos = np.einsum("ni,ni->n", b3, b3_des)
    angle = np.arctan2(sin, cos)
    tilt = axis * (angle / np.maximum(sin, 1e-12))[:, None]
    tilt = np.einsum("nji,nj->ni", rot, tilt)  # into the body frame; its z part is zero
    yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    tilt[:, 2] = -yaw
    return tilt


class PIDController:
    """The cascade for N vehicles; call `update` once per physics step.

    The position loop runs every `position_period` (rounded to whole physics
    steps) and its thrust and attitude are held in between; the attitude and
    rate loops run every step.
    """

    def __init__(self, gains: PIDGains, n: int, dt: float):
        self.gains = gains
        self.dt = dt
        self.position_every = max(1, round(gains.position_period / dt))
        self.integral = np.zeros((n, 3))
        self._acceleration = np.zeros((n, 3))  # held output of the position loop
        self._b3_des = np.tile([0.0, 0.0, 1.0], (n, 1))
        self._steps = 0
        self._last_rate: np.ndarray | None = None
        self._last_vz: np.ndarray | None = None
        # Per-axis gains [x, y, z] of the position loop.
        self._kp, self._kd, self._ki = (
            np.array([lat, lat, vert])
            for lat, vert in zip(gains.lateral, gains.vertical, strict=True)
        )
        speed = ERROR_LIMITS["approach_speed"]
        self.position_limit = (  # m, horizontal and vertical
            speed * gains.lateral[1] / gains.lateral[0],
            speed * gains.vertical[1] / gains.vertical[0],
        )

    def _position_loop(self, position, velocity, p_ref, v_ref, a_ref) -> None:
        g = self.gains
        grav = g.params.gravity
        e = p_ref - position
        lateral_limit, vertical_limit = self.position_limit
        inside = np.column_stack(
            [
                np.repeat(np.linalg.norm(e[:, :2], axis=1, keepdims=True) < lateral_limit, 2, 1),
                np.abs(e[:, 2:]) < vertical_limit,
            ]
        )
        e[:, :2] = clip_rows(e[:, :2], lateral_limit)
        e[:, 2] = np.clip(e[:, 2], -vertical_limit, vertical_limit)
        de = clip_rows(v_ref - velocity, ERROR_LIMITS["velocity"])
        inside &= np.abs(de) < INTEGRAL_SPEED
        kp, kd, ki = self._kp, self._kd, self._ki
        period = self.position_every * self.dt
        self.integral = np.where(inside, self.integral + e * period, self.integral)
        bound = INTEGRAL_LIMIT * grav / ki
        self.integral = np.clip(self.integral, -bound, bound)
        a_ff = clip_rows(a_ref, ERROR_LIMITS["feedforward"] * grav)
        a = a_ff + kp * e + kd * de + ki * self.integral
        # The measured vertical acceleration, from the velocity over one period.
        vz = velocity[:, 2].copy()
        a_z = np.zeros_like(vz) if self._last_vz is None else (vz - self._last_vz) / period
        self._last_vz = vz
        a[:, 2] += g.vertical_acceleration * (a_ff[:, 2] - a_z)
        # Bounded tilt: the horizontal part is clipped, the vertical kept.
        a[:, :2] = clip_rows(a[:, :2], ERROR_LIMITS["tilt_acceleration"] * grav)
        a[:, 2] = np.maximum(a[:, 2], -0.9 * grav)  # never ask to fall freely or invert
        self._acceleration = a
        b3 = a + [0.0, 0.0, grav]
        b3 /= np.linalg.norm(b3, axis=1, keepdims=True)
        self._b3_des = b3

    def update(self, position, rot, velocity, body_rate, p_ref, v_ref, a_ref) -> np.ndarray:
        """Wrench (N, 4): collective thrust (N) and body torques (N m), for the mixer.

        position, velocity (N, 3) world; rot (N, 3, 3) body-to-world; body_rate
        (N, 3) body frame; references (N, 3).
        """
        if self._steps % self.position_every == 0:
            self._position_loop(position, velocity, p_ref, v_ref, a_ref)
        self._steps += 1
        g, p = self.gains, self.gains.params
        # Thrust along the present body z: the projection tilts lift into the
        # asked-for direction and compensates the loss of lift when tilted.
        thrust = p.mass * np.einsum(
            "ni,ni->n", self._acceleration + [0, 0, p.gravity], rot[:, :, 2]
        )
        rate_cmd = _sqrt_controller(
            _attitude_error(rot, self._b3_des),
            g.attitude,
            BRAKE_SHARE * g.angular_acceleration_limit,
        )
        # The gyro's derivative: the angular acceleration the rotors now give.
        last = body_rate if self._last_rate is None else self._last_rate
        self._last_rate = body_rate.copy()
        alpha = g.rate * (rate_cmd - body_rate) - g.rate_derivative * (body_rate - last) / self.dt
        limit = g.angular_acceleration_limit
        alpha = np.clip(alpha, -limit, limit)
        j_rate = body_rate @ p.inertia.T
        torque = alpha @ p.inertia.T + np.cross(body_rate, j_rate)
        return np.column_stack([np.maximum(thrust, 0.0), torque])
