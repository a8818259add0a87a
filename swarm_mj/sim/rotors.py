"""Rotor forces of a whole swarm through `xfrc_applied`, O(N) per step.

Each vehicle's four rotors behave exactly as its MJCF actuators declare (see
controllers/vehicle.py): the commanded thrust is clamped to the rotor's range,
the actual thrust follows it with a first-order lag integrated exactly
(MuJoCo's `filterexact`), and each rotor pushes along body z at its position
with the yaw reaction torque of its spin direction. As in MuJoCo, the force of
a step comes from the thrust at the start of that step.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from controllers.compiled import decorators
from controllers.rows import clip
from controllers.vehicle import VehicleParams

compiled, inlined = decorators(__file__)

# Per vehicle: the actual rotor thrusts (N), the thrust delivered per
# commanded newton (a degraded motor < 1), 1.0 for a vehicle in the swarm and
# 0.0 for a lost one (motors stopped).
STATE = [("thrust", "f8", 4), ("efficiency", "f8", 4), ("live", "f8")]
# The rotors' constants (one record): thrust range, the lag's blend per step
# (the fraction of the way to the command covered in one step; 1: no lag), and
# the map from rotor thrusts to body torque.
CONSTANTS = [
    ("rotor_lo", "f8", 4),
    ("rotor_hi", "f8", 4),
    ("rotor_blend", "f8", 4),
    ("rotor_torque", "f8", (3, 4)),
]


def lag_blend(tau: np.ndarray, timestep: float) -> np.ndarray:
    """(4,) the fraction of the way to the command a lag of `tau` covers in a step."""
    return np.where(tau > 0, -np.expm1(-timestep / np.where(tau > 0, tau, 1.0)), 1.0)


def fill_constants(record, params: VehicleParams, timestep: float) -> None:
    """Write the rotors' `CONSTANTS` into `record` (any record that has them)."""
    record["rotor_lo"], record["rotor_hi"] = params.thrust_min, params.thrust_max
    record["rotor_blend"] = lag_blend(params.motor_tau, timestep)
    record["rotor_torque"] = params.allocation[1:]


@inlined
def rotation(q, rot):
    """The rotation matrix (3, 3) into `rot` of the quaternion q (w, x, y, z)."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    rot[0, 0] = 1.0 - 2.0 * (yy + zz)
    rot[0, 1] = 2.0 * (xy - wz)
    rot[0, 2] = 2.0 * (xz + wy)
    rot[1, 0] = 2.0 * (xy + wz)
    rot[1, 1] = 1.0 - 2.0 * (xx + zz)
    rot[1, 2] = 2.0 * (yz - wx)
    rot[2, 0] = 2.0 * (xz - wy)
    rot[2, 1] = 2.0 * (yz + wx)
    rot[2, 2] = 1.0 - 2.0 * (xx + yy)


@inlined
def rotor_wrench(s, c, rot, wrench, work):
    """The world-frame force and torque (6,) into `wrench` (a row of
    xfrc_applied) of vehicle `s`'s present rotor thrusts at orientation `rot`;
    scratch rows 23-24 of `work`."""
    thrusts, torque = work[23], work[24]
    total = 0.0
    for r in range(4):
        thrusts[r] = s.thrust[r] * s.efficiency[r]
        total += thrusts[r]
    for a in range(3):
        torque[a] = 0.0
        for r in range(4):
            torque[a] += c.rotor_torque[a, r] * thrusts[r]
    for a in range(3):
        wrench[a] = rot[a, 2] * total
        wrench[3 + a] = rot[a, 0] * torque[0] + rot[a, 1] * torque[1] + rot[a, 2] * torque[2]


@inlined
def rotor_lag(s, c, command):
    """One step of vehicle `s`'s rotor lag towards `command` (4,), clamped to the
    rotors' range; a lost vehicle's towards zero."""
    for r in range(4):
        target = clip(command[r], c.rotor_lo[r], c.rotor_hi[r]) if s.live > 0.0 else 0.0
        s.thrust[r] += c.rotor_blend[r] * (target - s.thrust[r])


@compiled
def _rotations(quat, out):
    for i in range(quat.shape[0]):
        rotation(quat[i], out[i])


@compiled
def _apply(st, constants, rot, command, xfrc, body_ids):
    c = constants[0]
    work = np.empty((25, 16))
    for i in range(st.shape[0]):
        rotor_wrench(st[i], c, rot[i], xfrc[body_ids[i]], work)
        rotor_lag(st[i], c, command[i])


def quat_to_mat(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) from quaternions (N, 4) in MuJoCo's w, x, y, z order."""
    q = np.ascontiguousarray(quat_wxyz, dtype=float)
    out = np.empty((q.shape[0], 3, 3))
    _rotations(q, out)
    return out


class RotorForces:
    """Lagged rotor thrusts (N, 4) of N identical vehicles and the wrench they apply.

    Args:
      params: the vehicle's parameters (from its MJCF).
      body_ids: (N,) the vehicles' root bodies in the composed model.
      qpos_adr: (N,) the start of each vehicle's free-joint qpos.
      thrust: (N, 4) initial actual rotor thrusts (N); default: hover.
    """

    def __init__(
        self,
        params: VehicleParams,
        body_ids: np.ndarray,
        qpos_adr: np.ndarray,
        timestep: float,
        thrust: np.ndarray | None = None,
    ):
        n = len(body_ids)
        self.body_ids = np.ascontiguousarray(body_ids, dtype=np.int64)
        self.quat_idx = np.asarray(qpos_adr)[:, None] + np.arange(3, 7)
        self.constants = np.zeros(1, np.dtype(CONSTANTS))
        fill_constants(self.constants[0], params, timestep)
        hover = np.tile(params.hover_rotor_thrusts, (n, 1))
        self.thrust = hover if thrust is None else np.array(thrust, float)
        self.lost = np.zeros(n, dtype=bool)  # vehicles whose motors have stopped
        # Thrust actually delivered per commanded newton (a degraded motor < 1);
        # the controllers do not know it. None: all healthy.
        self.efficiency: np.ndarray | None = None

    def apply(
        self, data: mujoco.MjData, command: np.ndarray, rot: np.ndarray | None = None
    ) -> None:
        """Write this step's wrench into `data.xfrc_applied`, then advance the lag.

        `command` (N, 4) is the commanded rotor thrust (N); call before `mj_step`.
        The wrench replaces whatever `xfrc_applied` held (add other forces after).
        `rot` (N, 3, 3): the vehicles' present orientations, if already computed.
        """
        if rot is None:
            rot = quat_to_mat(data.qpos[self.quat_idx])
        st = np.zeros(len(self.thrust), np.dtype(STATE))
        st["thrust"] = self.thrust
        st["efficiency"] = 1.0 if self.efficiency is None else self.efficiency
        st["live"] = ~self.lost
        command = np.ascontiguousarray(command, dtype=float)
        _apply(st, self.constants, np.ascontiguousarray(rot, dtype=float), command,
               data.xfrc_applied, self.body_ids)  # fmt: skip
        self.thrust = st["thrust"].copy()
