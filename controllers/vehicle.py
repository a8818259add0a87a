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

import math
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
    rotors = _rotor_actuators(model, bodies, name)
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
    dyn = model.actuator_dyntype[rotors]
    lo, hi = model.actuator_ctrlrange[rotors].T
    lagged = dyn == mujoco.mjtDyn.mjDYN_FILTEREXACT
    mass = float(model.body_subtreemass[root])
    inertia = _subtree_inertia(model, data, bodies, root, body_rot)
    params = VehicleParams(
        mass=mass,
        inertia=inertia,
        gravity=float(np.linalg.norm(model.opt.gravity)),
        timestep=float(model.opt.timestep),
        rotor_pos=rel,
        rotor_torque=gear[:, 5].copy(),
        thrust_min=lo.copy(),
        thrust_max=hi.copy(),
        motor_tau=np.where(lagged, model.actuator_dynprm[rotors, 0], 0.0),
        rotor_names=tuple(model.actuator(a).name or f"actuator {a}" for a in rotors),
    )
    check_layout(params, name)
    check_hover(params, name)
    return params


# Hover with margin: each rotor must be able to give this many times its own
# hover thrust. Level flight at the largest tilt the built-in laws command
# (0.8 g of horizontal acceleration, controllers/pid.py ERROR_LIMITS) needs
# sqrt(1 + 0.8^2) = 1.28 times the hover collective; the attitude loop needs
# torque on top of it, about a tenth of hover: 1.4 in all (a symmetric vehicle:
# thrust-to-weight at least 1.4).
MIN_HOVER_HEADROOM = 1.4
# Smallest singular value of the allocation, rows scaled to unit lever (thrust
# per N, torques per N m of arm and of the largest yaw coefficient), below
# which the rotors cannot give thrust, roll, pitch and yaw independently.
LAYOUT_TOLERANCE = 1e-6


def _rotor_actuators(model: mujoco.MjModel, bodies: np.ndarray, name: str) -> list[int]:
    """The vehicle's rotor actuators; VehicleError naming any of the wrong kind."""
    trn = mujoco.mjtTrn
    rotors = []
    for a in range(model.nu):
        label = model.actuator(a).name or f"actuator {a}"
        kind, target = int(model.actuator_trntype[a]), model.actuator_trnid[a, 0]
        if kind == trn.mjTRN_SITE:
            if model.site_bodyid[target] not in bodies:
                continue
        else:
            on_vehicle = (
                kind in (trn.mjTRN_JOINT, trn.mjTRN_JOINTINPARENT)
                and model.jnt_bodyid[target] in bodies
            ) or (kind == trn.mjTRN_BODY and target in bodies)
            if on_vehicle:
                raise VehicleError(
                    f"{name}: {label} acts through a {_enum(trn(kind))} transmission; a rotor "
                    "is an actuator on a site of the vehicle (site=..., thrust along its z)"
                )
            continue
        problem = _actuator_kind(model, a)
        if problem:
            raise VehicleError(f"{name}: {label} {problem}")
        rotors.append(a)
    if len(rotors) != 4:
        raise VehicleError(
            f"{name}: expected 4 rotor actuators on sites of the vehicle, found {len(rotors)}"
        )
    return rotors


def _enum(value) -> str:
    return str(getattr(value, "name", value)).split("_", 1)[-1].lower()


def _actuator_kind(model: mujoco.MjModel, a: int) -> str | None:
    """Why actuator `a` is not a rotor (thrust = control, or its exact lag), or None."""
    bias = mujoco.mjtBias(int(model.actuator_biastype[a]))
    if bias != mujoco.mjtBias.mjBIAS_NONE:
        prm = model.actuator_biasprm[a]
        if prm[1] != 0:
            return (
                "is a position servo (bias on the transmission's length); a rotor's thrust "
                "is its control: use <motor>, or <general> with gain 1 and no bias"
            )
        if prm[2] != 0:
            return (
                "is a velocity servo (bias on the transmission's velocity); a rotor's thrust "
                "is its control: use <motor>, or <general> with gain 1 and no bias"
            )
        return f"has a bias ({_enum(bias)}, {prm[0]:g}); a rotor's thrust is its control: no bias"
    gain = mujoco.mjtGain(int(model.actuator_gaintype[a]))
    if gain != mujoco.mjtGain.mjGAIN_FIXED or not np.isclose(model.actuator_gainprm[a, 0], 1.0):
        return (
            f"has gain {_enum(gain)} {model.actuator_gainprm[a, 0]:g}; "
            "a rotor's thrust is its control: gain fixed 1"
        )
    dyn = mujoco.mjtDyn(int(model.actuator_dyntype[a]))
    if dyn not in (mujoco.mjtDyn.mjDYN_NONE, mujoco.mjtDyn.mjDYN_FILTEREXACT):
        return (
            f"has dyntype {_enum(dyn)}; a rotor's thrust is its control (none) or its "
            "exact first-order lag (filterexact)"
        )
    return None


def check_layout(params: VehicleParams, name: str = "vehicle") -> None:
    """VehicleError, naming the rotors and the cause, if the allocation cannot
    give collective thrust, roll, pitch and yaw torque independently."""
    a = params.allocation
    xy = params.rotor_pos[:, :2]
    arm = float(np.max(np.linalg.norm(xy, axis=1)))
    k_max = float(np.max(np.abs(params.rotor_torque)))
    scale = np.array([1.0, arm or 1.0, arm or 1.0, k_max or 1.0])[:, None]
    if np.linalg.svd(a / scale, compute_uv=False).min() > LAYOUT_TOLERANCE:
        return
    names = params.rotor_names
    k = params.rotor_torque
    every = ", ".join(names)
    if k_max == 0:
        raise VehicleError(f"{name}: no rotor has a yaw torque (gear[5] = 0 on {every}): no yaw")
    plane = np.column_stack([np.ones(4), xy / (arm or 1.0)])
    if arm == 0 or np.linalg.svd(plane, compute_uv=False).min() < LAYOUT_TOLERANCE:
        raise VehicleError(
            f"{name}: the rotors {every} lie on one line through the centre of mass: no torque "
            "about that line"
        )
    sign = np.sign(k)
    if abs(sign.sum()) == 4:
        raise VehicleError(
            f"{name}: the yaw gears of all rotors ({every}) have the same sign; two rotors "
            "must spin each way, the diagonal ones alike"
        )
    diagonal = _diagonals(xy)
    for i in range(4):
        for j in range(i + 1, 4):
            if sign[i] == sign[j] and sign[i] != 0 and (i, j) not in diagonal:
                pairs = " and ".join(f"{names[p]} with {names[q]}" for p, q in diagonal)
                raise VehicleError(
                    f"{name}: yaw gears of {names[i]} and {names[j]} have the same sign "
                    f"on the same side; diagonal rotors must spin alike ({pairs})"
                )
    raise VehicleError(
        f"{name}: the rotors {every} cannot give collective thrust, roll, pitch and yaw "
        "torque independently (their allocation matrix is singular: positions "
        f"{np.round(params.rotor_pos[:, :2], 4).tolist()} m, yaw gears {k.tolist()})"
    )


def _diagonals(xy: np.ndarray) -> list[tuple[int, int]]:
    """The two pairs of rotors across the centre: (i, j) with the other two on
    opposite sides of the line through them."""
    out = []
    for i in range(4):
        for j in range(i + 1, 4):
            rest = [r for r in range(4) if r not in (i, j)]
            d = xy[j] - xy[i]
            side = [d[0] * (xy[r] - xy[i])[1] - d[1] * (xy[r] - xy[i])[0] for r in rest]
            if side[0] * side[1] < 0:
                out.append((i, j))
    return out


def check_hover(params: VehicleParams, name: str = "vehicle") -> None:
    """VehicleError if a rotor cannot hold its share of hover with margin
    (`MIN_HOVER_HEADROOM`), or would need a thrust below its range."""
    hover = params.hover_rotor_thrusts
    names = params.rotor_names
    low = np.flatnonzero(hover < params.thrust_min - 1e-12)
    if low.size:
        r = int(low[0])
        raise VehicleError(
            f"{name}: {names[r]} would have to give {hover[r]:.4g} N to hover, below its "
            f"range [{params.thrust_min[r]:g}, {params.thrust_max[r]:g}] N: the centre of mass "
            "lies outside the rotors"
        )
    share = hover / params.thrust_max
    r = int(np.argmax(share))
    if share[r] * MIN_HOVER_HEADROOM > 1.0:
        tw = float(np.sum(params.thrust_max)) / params.hover_thrust
        raise VehicleError(
            f"{name}: thrust-to-weight {tw:.2f} is too low: {names[r]} hovers at "
            f"{share[r]:.0%} of its {params.thrust_max[r]:.4g} N; hovering with margin needs "
            f"at most {1 / MIN_HOVER_HEADROOM:.0%} ({MIN_HOVER_HEADROOM:g} times the hover "
            "thrust: level flight at the controllers' largest tilt, and torque)"
        )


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


# Share of the roll/pitch authority a tilt is planned with in `tilt_time` (the
# rest is the attitude loop's to correct with: pid.BRAKE_SHARE's half).
TILT_AUTHORITY = 0.5


def tilt_time(params: VehicleParams, acceleration: float) -> float:
    """s: how long the vehicle needs to tilt from level to where its lift gives
    a horizontal `acceleration` (m/s^2, at atan(a / g)): a bang-bang turn
    under TILT_AUTHORITY of its weaker roll/pitch angular acceleration
    authority, plus its motor lag; from the compiled model's rotor positions,
    thrust range, inertia and motor time constants. Until then it cannot
    follow a reference that asks for that acceleration (the Crazyflie: 0.17 s
    for 0.8 g)."""
    tilt = math.atan(acceleration / params.gravity)
    alpha = TILT_AUTHORITY * float(angular_acceleration_authority(params)[:2].min())
    return 2.0 * math.sqrt(tilt / alpha) + float(np.max(params.motor_tau))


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
