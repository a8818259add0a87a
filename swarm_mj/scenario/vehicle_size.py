"""A vehicle's size, read from its compiled MJCF: the sphere the ideal model
treats it as, and the safety distance a scenario keeps where it sets none."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from swarm_mj.common.errors import ScenarioError
from swarm_mj.common.paths import vehicle_path

# swarm.safety_distance where a scenario sets none: 0.5 m (the paper's
# experiments, section 4), or, for a wider vehicle, its diameter plus room for
# both vehicles of a pair to be off their waypoints by the far-from-reference
# tolerance (0.15 m each, Crazyswarm2's simulated-flight test).
DEFAULT_SAFETY_DISTANCE = 0.5  # m
SAFETY_MARGIN = 2 * 0.15  # m


@functools.lru_cache(maxsize=16)
def collision_radius(mjcf_path: str) -> float:
    """Radius (m) of the sphere about the root body's origin that bounds its collision geoms.

    Collision geoms are those that can collide (contype or conaffinity set). The
    integrator model treats each vehicle as this sphere.
    """
    import mujoco  # the planning layer stays MuJoCo-free; only this reader needs it

    from controllers.vehicle import root_body, subtree

    path = Path(mjcf_path)
    model = mujoco.MjModel.from_xml_path(str(path))
    root = root_body(model)
    collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    in_vehicle = np.isin(model.geom_bodyid, subtree(model, root))
    geoms = np.flatnonzero(collides & in_vehicle)
    if geoms.size == 0:
        raise ValueError(f"{path}: the vehicle has no collision geoms")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    # Geom centres relative to the root body, plus each geom's bounding radius.
    rel = data.geom_xpos[geoms] - data.xpos[root]
    return float(np.max(np.linalg.norm(rel, axis=1) + model.geom_rbound[geoms]))


def vehicle_file(vehicle: str, source: str) -> Path:
    """The MJCF file of `swarm.vehicle` (a built-in name or a path); a
    one-line ScenarioError naming the field where there is none."""
    path = vehicle_path(vehicle)
    if not path.is_file():
        raise ScenarioError(f"{source}: swarm.vehicle: no such vehicle or MJCF file: {path}")
    return path


def vehicle_radius(vehicle: str, source: str) -> float:
    """`collision_radius` of the scenario's `swarm.vehicle` (a built-in name or a
    path); a one-line ScenarioError naming the field for a missing or bad file."""
    path = vehicle_file(vehicle, source)
    try:
        return collision_radius(str(path.resolve()))
    except ValueError as exc:  # MuJoCo's compile errors span lines: keep one
        reason = " ".join(str(exc).split())
        raise ScenarioError(f"{source}: swarm.vehicle: {path}: {reason}") from None


def default_safety_distance(radius: float) -> float:
    """m: the safety distance for a vehicle of collision radius `radius` (m)."""
    # Rounded up to the millimetre: a value a scenario file can repeat.
    return max(DEFAULT_SAFETY_DISTANCE, math.ceil((2.0 * radius + SAFETY_MARGIN) * 1e3) / 1e3)
