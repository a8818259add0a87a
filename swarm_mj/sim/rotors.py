"""Rotor forces of a whole swarm through `xfrc_applied`, O(N) per step.

Each vehicle's four rotors behave exactly as its MJCF actuators declare (see
controllers/vehicle.py): the commanded thrust is clamped to the rotor's range,
the actual thrust follows it with a first-order lag integrated exactly
(MuJoCo's `filterexact`), and each rotor pushes along body z at its position
with the yaw reaction torque of its spin direction. As in MuJoCo, the force of
a step comes from the thrust at the start of that step.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controllers.vehicle import VehicleParams


def quat_to_mat(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) from quaternions (N, 4) in MuJoCo's w, x, y, z order."""
    q = quat_wxyz / np.sqrt(np.einsum("ni,ni->n", quat_wxyz, quat_wxyz))[:, None]
    w, x, y, z = q.T
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    out = np.empty((q.shape[0], 3, 3))
    out[:, 0, 0] = 1.0 - 2.0 * (yy + zz)
    out[:, 0, 1] = 2.0 * (xy - wz)
    out[:, 0, 2] = 2.0 * (xz + wy)
    out[:, 1, 0] = 2.0 * (xy + wz)
    out[:, 1, 1] = 1.0 - 2.0 * (xx + zz)
    out[:, 1, 2] = 2.0 * (yz - wx)
    out[:, 2, 0] = 2.0 * (xz - wy)
    out[:, 2, 1] = 2.0 * (yz + wx)
    out[:, 2, 2] = 1.0 - 2.0 * (xx + yy)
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
        self.body_ids = np.asarray(body_ids)
        self.quat_idx = np.asarray(qpos_adr)[:, None] + np.arange(3, 7)
        self.lo, self.hi = params.thrust_min, params.thrust_max
        # Fraction of the way to the command covered in one step (1: no lag).
        tau = params.motor_tau
        self.blend = np.where(tau > 0, -np.expm1(-timestep / np.where(tau > 0, tau, 1.0)), 1.0)
        self.torque_map = params.allocation[1:]  # (3, 4): rotor thrusts -> body torque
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
        thrust = self.thrust if self.efficiency is None else self.thrust * self.efficiency
        total = thrust.sum(axis=1)
        torque_body = thrust @ self.torque_map.T
        data.xfrc_applied[self.body_ids, :3] = rot[:, :, 2] * total[:, None]
        data.xfrc_applied[self.body_ids, 3:] = np.einsum("nij,nj->ni", rot, torque_body)
        target = np.clip(command, self.lo, self.hi)
        target[self.lost] = 0.0
        self.thrust += self.blend * (target - self.thrust)
