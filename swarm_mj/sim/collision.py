"""What the ideal model needs from a vehicle MJCF, read from the compiled model."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np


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
