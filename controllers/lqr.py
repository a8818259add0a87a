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

from dataclasses import dataclass

import control
import mujoco
import numpy as np

from controllers.rows import body_z_up, clip_rows
from controllers.vehicle import VehicleParams, vehicle_params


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


INTEGRAL_SLOWDOWN = 10.0  # as controllers/pid.py
# The integral runs only while the position error is within its linear range
# (ERROR_LIMITS) and the velocity error is below INTEGRAL_SPEED (m/s): a steady
# offset, not a step's transient, which would wind it up. The extra position
# error it makes is bounded by INTEGRAL_LIMIT (m).
INTEGRAL_SPEED = 0.1
INTEGRAL_LIMIT = 0.2


def integrate_position_error(
    design: LQRDesign,
    integral: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    ref_position: np.ndarray,
    ref_velocity: np.ndarray,
    dt: float,
) -> np.ndarray:
    """The integral (N, 3) of the position error (m s) after one step of `dt`."""
    e = position - ref_position
    inside = (np.linalg.norm(e, axis=1, keepdims=True) < ERROR_LIMITS["position"]) & (
        np.abs(velocity - ref_velocity) < INTEGRAL_SPEED
    )
    integral = np.where(inside, integral + e * dt, integral)
    bound = INTEGRAL_LIMIT * design.integral_time
    return np.clip(integral, -bound, bound)


# Saturations applied before the linear law: position error (m), velocity error
# (m/s), fed-forward acceleration (in g). Within them the law stays within the
# small-angle regime it was designed for (0.3 m x K gives about 0.35 rad of tilt).
ERROR_LIMITS = {"position": 0.3, "velocity": 1.0, "acceleration": 0.5}


def rotation_vector(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) of unit quaternions (N, 4), the short way round."""
    q = np.where(quat_wxyz[:, :1] < 0.0, -quat_wxyz, quat_wxyz)
    v = q[:, 1:]
    s = np.linalg.norm(v, axis=1)
    angle = 2.0 * np.arctan2(s, q[:, 0])
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * scale[:, None]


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
    """Rotor thrust commands (N, 4) for N vehicles.

    position, velocity (N, 3) world; quat_wxyz (N, 4); body_rate (N, 3) body
    frame; thrust (N, 4) the rotors' present thrusts; references (N, 3);
    integral (N, 3) the position error's integral (`integrate_position_error`).
    The reference acceleration is fed forward as the attitude and collective
    thrust that produce it at small angles (yaw held at zero). The linear law is
    only valid near hover, so the position and velocity errors and the fed-forward
    acceleration are saturated (`ERROR_LIMITS`) before it: far from the
    reference the vehicle flies towards it at bounded tilt instead of flipping.
    """
    p = design.params
    g = p.gravity
    ref_acceleration = clip_rows(ref_acceleration, ERROR_LIMITS["acceleration"] * g)
    position = ref_position + clip_rows(position - ref_position, ERROR_LIMITS["position"])
    velocity = ref_velocity + clip_rows(velocity - ref_velocity, ERROR_LIMITS["velocity"])
    ref_angle = np.column_stack(
        [-ref_acceleration[:, 1] / g, ref_acceleration[:, 0] / g, np.zeros(len(position))]
    )
    ref_thrust = design.hover_command + ref_acceleration[:, 2:3] * design.thrust_per_acceleration
    error = position - ref_position
    if integral is not None:
        error = error + integral / design.integral_time
    parts = [
        error,
        rotation_vector(quat_wxyz) - ref_angle,
        velocity - ref_velocity,
        body_rate,
    ]
    if design.gain.shape[1] > 12:  # lagged rotors: their thrusts are states too
        parts.append(thrust - ref_thrust)
    deviation = np.concatenate(parts, axis=1)
    command = ref_thrust - deviation @ design.gain.T
    # The linear law asks for vertical force; a tilted vehicle gets only cos(tilt)
    # of its thrust upwards, so the collective is divided by it (up to 60 degrees).
    collective = command.sum(axis=1)
    extra = collective * (1.0 / np.clip(body_z_up(quat_wxyz), 0.5, 1.0) - 1.0)
    return command + extra[:, None] * design.collective_share
