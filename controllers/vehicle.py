"""A quadrotor's physical parameters, read from its compiled MuJoCo model.

Controllers never hold physical constants of their own: mass, inertia,
gravity, rotor geometry, spin directions, thrust limits, motor lag and the
physics timestep all come from here, so a user's own MJCF flies with the same
code. Conventions (see models/crazyflie/README.md): a free-floating root body;
four `general` actuators on sites of that body whose gear is
(0, 0, 1, 0, 0, k_i): thrust along body z, k_i the yaw torque per newton
(its sign the spin direction); the control range is the thrust range (N) and
the activation, if any, is the lagged thrust (dyntype filterexact, time
constant dynprm[0]); gain 1, no bias.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np


class VehicleError(ValueError):
    """The model does not follow the quadrotor conventions."""


@dataclass(frozen=True)
class VehicleParams:
    mass: float  # kg, of the whole vehicle subtree
    inertia: np.ndarray  # (3, 3) kg m^2, about the centre of mass, body frame
    gravity: float  # m/s^2, magnitude
    timestep: float  # s, physics step of the model
    rotor_pos: np.ndarray  # (R, 3) m, rotor centres relative to the CoM, body frame
    rotor_torque: np.ndarray  # (R,) N m per N: yaw reaction, signed by spin direction
    thrust_min: np.ndarray  # (R,) N
    thrust_max: np.ndarray  # (R,) N
    motor_tau: np.ndarray  # (R,) s, first-order lag (0: none)
    rotor_names: tuple[str, ...]

    @property
    def hover_thrust(self) -> float:
        """Collective thrust (N) that balances gravity: m g."""
        return self.mass * self.gravity

    @property
    def hover_rotor_thrusts(self) -> np.ndarray:
        """Rotor thrusts (R,) N that give m g and no torque (equal only if symmetric)."""
        return np.linalg.solve(self.allocation, [self.hover_thrust, 0.0, 0.0, 0.0])

    @property
    def allocation(self) -> np.ndarray:
        """(4, R): [collective thrust, torque x, torque y, torque z] = A @ rotor thrusts."""
        x, y = self.rotor_pos[:, 0], self.rotor_pos[:, 1]
        return np.stack([np.ones_like(x), y, -x, self.rotor_torque])


def vehicle_params(model: mujoco.MjModel, body: str | int | None = None) -> VehicleParams:
    """Parameters of the quadrotor rooted at `body` (default: the first free body)."""
    root = root_body(model, body)
    name = model.body(root).name or f"body {root}"
    bodies = subtree(model, root)
    rotors = [
        a
        for a in range(model.nu)
        if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_SITE
        and model.site_bodyid[model.actuator_trnid[a, 0]] in bodies
    ]
    if len(rotors) != 4:
        raise VehicleError(
            f"{name}: expected 4 rotor actuators on sites of the vehicle, found {len(rotors)}"
        )
    gear = model.actuator_gear[rotors]
    if not np.allclose(gear[:, :5], [0, 0, 1, 0, 0]):
        raise VehicleError(f"{name}: rotor gear must be (0, 0, 1, 0, 0, k): thrust along site z")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    # Rotor centres relative to the centre of mass, and thrust axes, in the body
    # frame (not the principal-axes frame of the inertia, which may be rotated).
    body_rot = data.xmat[root].reshape(3, 3)
    sites = model.actuator_trnid[rotors, 0]
    rel = (data.site_xpos[sites] - data.xipos[root]) @ body_rot
    axes = np.stack([data.site_xmat[s].reshape(3, 3)[:, 2] for s in sites]) @ body_rot
    if not np.allclose(axes, [0, 0, 1], atol=1e-6):
        raise VehicleError(f"{name}: rotor sites must have their z axis along the body's z axis")
    limited = model.actuator_ctrllimited[rotors].astype(bool)
    if not limited.all():
        raise VehicleError(f"{name}: rotor actuators need a ctrlrange (the thrust range, N)")
    if not (
        np.all(model.actuator_gaintype[rotors] == mujoco.mjtGain.mjGAIN_FIXED)
        and np.allclose(model.actuator_gainprm[rotors, 0], 1.0)
        and np.all(model.actuator_biastype[rotors] == mujoco.mjtBias.mjBIAS_NONE)
    ):
        raise VehicleError(f"{name}: rotor actuators need gain 1 and no bias (thrust = control)")
    dyn = model.actuator_dyntype[rotors]
    if not np.all(np.isin(dyn, [mujoco.mjtDyn.mjDYN_NONE, mujoco.mjtDyn.mjDYN_FILTEREXACT])):
        raise VehicleError(
            f"{name}: rotor dyntype must be none or filterexact (the exact first-order lag)"
        )
    lo, hi = model.actuator_ctrlrange[rotors].T
    lagged = dyn == mujoco.mjtDyn.mjDYN_FILTEREXACT
    mass = float(model.body_subtreemass[root])
    inertia = _subtree_inertia(model, data, bodies, root, body_rot)
    return VehicleParams(
        mass=mass,
        inertia=inertia,
        gravity=float(np.linalg.norm(model.opt.gravity)),
        timestep=float(model.opt.timestep),
        rotor_pos=rel,
        rotor_torque=gear[:, 5].copy(),
        thrust_min=lo.copy(),
        thrust_max=hi.copy(),
        motor_tau=np.where(lagged, model.actuator_dynprm[rotors, 0], 0.0),
        rotor_names=tuple(model.actuator(a).name for a in rotors),
    )


def load_vehicle(path: str | Path) -> VehicleParams:
    """Compile a vehicle MJCF and read its parameters."""
    return vehicle_params(mujoco.MjModel.from_xml_path(str(path)))


def root_body(model: mujoco.MjModel, body: str | int | None = None) -> int:
    """The vehicle's root body: `body`, or the first free-floating body."""
    if body is not None:
        return model.body(body).id
    for b in range(1, model.nbody):
        if model.body_parentid[b] == 0 and model.body_jntnum[b] > 0:
            if model.jnt_type[model.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE:
                return b
    raise VehicleError("the model has no free-floating body")


def subtree(model: mujoco.MjModel, root: int) -> np.ndarray:
    """Ids of `root` and every body below it (MuJoCo orders children after parents)."""
    inside = np.zeros(model.nbody, dtype=bool)
    inside[root] = True
    for b in range(root + 1, model.nbody):
        inside[b] = inside[model.body_parentid[b]]
    return np.flatnonzero(inside)


def _subtree_inertia(model, data, bodies, root: int, body_rot: np.ndarray) -> np.ndarray:
    """Inertia (3, 3) of the whole subtree about its CoM, in the root body's frame."""
    com = data.subtree_com[root]
    total = np.zeros((3, 3))
    for b in bodies:
        rot = data.ximat[b].reshape(3, 3)
        local = rot @ np.diag(model.body_inertia[b]) @ rot.T
        r = data.xipos[b] - com
        total += local + model.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
    return body_rot.T @ total @ body_rot
