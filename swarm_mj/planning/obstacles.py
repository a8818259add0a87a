"""Obstacles as solids: axis-aligned boxes and vertical cylinders.

`nearest_points` gives, for every agent and obstacle, the nearest point on the
obstacle's surface and the signed distance to it (negative inside), which is
what obstacle repulsion and clearance metrics need.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObstacleSet:
    """Obstacles in array form. Boxes: centre (B, 3) and half edge lengths (B, 3), m.
    Cylinders (vertical): centre of the solid (C, 3), radius (C,), half height (C,), m."""

    box_center: np.ndarray
    box_half: np.ndarray
    cyl_center: np.ndarray
    cyl_radius: np.ndarray
    cyl_half_height: np.ndarray

    @classmethod
    def empty(cls) -> ObstacleSet:
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))

    @property
    def count(self) -> int:
        return len(self.box_center) + len(self.cyl_center)


def nearest_points(positions: np.ndarray, obstacles: ObstacleSet) -> tuple[np.ndarray, np.ndarray]:
    """Nearest surface points (N, M, 3) and signed distances (N, M), boxes first."""
    if not obstacles.count:
        return _none(positions)
    pts_b, dist_b = _boxes(positions, obstacles.box_center, obstacles.box_half)
    pts_c, dist_c = _cylinders(
        positions, obstacles.cyl_center, obstacles.cyl_radius, obstacles.cyl_half_height
    )
    return np.concatenate([pts_b, pts_c], axis=1), np.concatenate([dist_b, dist_c], axis=1)


def signed_distances(positions: np.ndarray, obstacles: ObstacleSet) -> np.ndarray:
    """`nearest_points`' signed distances (N, M) alone, by the same operations
    (the same bits), without the surface points: what clearance checks need,
    at about 60% of the cost (a planner's way checks sample hundreds of
    points: 0.17 against 0.29 ms for 800 points and 6 cylinders)."""
    if not obstacles.count:
        return _none(positions)[1]
    dist_b = _boxes(positions, obstacles.box_center, obstacles.box_half, surface=False)[1]
    dist_c = _cylinders(
        positions,
        obstacles.cyl_center,
        obstacles.cyl_radius,
        obstacles.cyl_half_height,
        surface=False,
    )[1]
    return np.concatenate([dist_b, dist_c], axis=1)


def gaps(obstacles: ObstacleSet, index: np.ndarray) -> np.ndarray:
    """(K, K) m: the distance between each two of the obstacles `index` (K,)
    (boxes first, as `ObstacleSet` orders them), 0 where they touch or overlap.

    Every obstacle is an upright prism: a rectangle (a box) or a disc (a
    cylinder) in x-y over an interval in z, so two are apart by the hypot of
    their x-y and z distances. In x-y each is a rectangle of half sides h
    grown by a radius r (a box: r = 0; a cylinder: h = 0), and two such are
    apart by the rectangles' distance less both radii.
    """
    c = len(obstacles.cyl_center)
    index = np.asarray(index, dtype=int)
    centre = np.concatenate([obstacles.box_center, obstacles.cyl_center])[index]
    cyl_half = np.column_stack([np.zeros((c, 2)), obstacles.cyl_half_height])
    half = np.concatenate([obstacles.box_half, cyl_half])[index]
    radius = np.concatenate([np.zeros(len(obstacles.box_center)), obstacles.cyl_radius])[index]
    apart = np.maximum(
        np.abs(centre[:, None, :] - centre[None, :, :]) - half[:, None, :] - half[None, :, :], 0.0
    )  # (K, K, 3): per axis, how far the prisms' extents are apart
    planar = np.hypot(apart[..., 0], apart[..., 1]) - radius[:, None] - radius[None, :]
    return np.hypot(np.maximum(planar, 0.0), apart[..., 2])


# m: obstacles nearer each other than this touch (a wall of boxes placed by
# arithmetic is apart by the rounding of its coordinates), and leave no gap.
TOUCHING = 1e-6


def narrow_pairs(
    obstacles: ObstacleSet, index: np.ndarray, width: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, m): the pairs of the obstacles `index` (entries of it, i < j in
    its order) whose `gaps` are below `width` m but that do not touch."""
    index = np.asarray(index, dtype=int)
    apart = gaps(obstacles, index)
    a, b = np.triu_indices(index.size, 1)
    shut = (apart[a, b] > TOUCHING) & (apart[a, b] < width)
    return index[a[shut]], index[b[shut]], apart[a[shut], b[shut]]


def _none(x: np.ndarray):
    """No obstacles of a kind: skips a dozen array operations on empty arrays,
    a fixed cost that dominated the planner step of small swarms."""
    return np.zeros((x.shape[0], 0, 3)), np.zeros((x.shape[0], 0))


# Both solids are computed per coordinate, on (N, M) arrays: the same bits as
# the (N, M, 3) form with its norms over the last axis, at a quarter of the
# cost (slices and concatenations of the last axis dominated it).


def _boxes(x: np.ndarray, center: np.ndarray, half: np.ndarray, surface: bool = True):
    """(nearest surface points (N, B, 3), or None without `surface`; signed distances (N, B))."""
    if not len(center):
        return _none(x)
    rel = [x[:, None, k] - center[None, :, k] for k in range(3)]  # 3 x (N, B)
    clamped = [np.clip(rel[k], -half[:, k], half[:, k]) for k in range(3)]
    gap = [rel[k] - clamped[k] for k in range(3)]
    outside = np.sqrt(gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2])
    # Inside: push the point out through the nearest face.
    depth = [half[:, k] - np.abs(rel[k]) for k in range(3)]  # to each face pair, >= 0 inside
    inside = outside == 0.0
    nearest = np.minimum(np.minimum(depth[0], depth[1]), depth[2])
    signed = np.where(inside, -nearest, outside)
    if not surface:
        return None, signed
    # The first face of least depth (np.argmin's choice), moved onto the face.
    face_x = (depth[0] <= depth[1]) & (depth[0] <= depth[2])
    face_y = ~face_x & (depth[1] <= depth[2])
    faces = (face_x, face_y, ~face_x & ~face_y)
    points = []
    for k in range(3):
        on_face = np.where(rel[k] >= 0.0, half[:, k], -half[:, k])
        proj = np.where(faces[k], on_face, rel[k])
        points.append(np.where(inside, proj, clamped[k]) + center[None, :, k])
    return np.stack(points, axis=-1), signed


def _cylinders(
    x: np.ndarray, center: np.ndarray, radius: np.ndarray, half_h: np.ndarray, surface: bool = True
):
    """(nearest surface points (N, C, 3), or None without `surface`; signed distances (N, C))."""
    if not len(center):
        return _none(x)
    rx, ry, rz = (x[:, None, k] - center[None, :, k] for k in range(3))  # (N, C) each
    rho = np.sqrt(rx * rx + ry * ry)
    # Radial unit vector; an agent exactly on the axis takes +x.
    on_axis = rho == 0.0
    safe = np.where(on_axis, 1.0, rho)
    ux, uy = np.where(on_axis, 1.0, rx / safe), np.where(on_axis, 0.0, ry / safe)
    rho_c = np.minimum(rho, radius)
    z_c = np.clip(rz, -half_h, half_h)
    dx, dy, dz = rx - ux * rho_c, ry - uy * rho_c, rz - z_c
    outside = np.sqrt(dx * dx + dy * dy + dz * dz)
    inside = outside == 0.0
    side = radius - rho
    top = half_h - rz
    bottom = rz + half_h
    signed = np.where(inside, -np.minimum(side, np.minimum(top, bottom)), outside)
    if not surface:
        return None, signed
    # Inside: out through the side or the nearer cap, whichever is nearer.
    to_side = (side <= top) & (side <= bottom)
    cap_z = np.where(top <= bottom, half_h, -half_h)
    inside_pt = (
        np.where(to_side, ux * radius, rx),
        np.where(to_side, uy * radius, ry),
        np.where(to_side, rz, cap_z),
    )
    outside_pt = (ux * rho_c, uy * rho_c, z_c)
    points = [np.where(inside, inside_pt[k], outside_pt[k]) + center[None, :, k] for k in range(3)]
    return np.stack(points, axis=-1), signed


def push_out(
    positions: np.ndarray, obstacles: ObstacleSet, margin: float, movable: np.ndarray
) -> np.ndarray:
    """Safety filter: move points closer than `margin` (m) to an obstacle surface
    (or inside one) out to `margin`, along the outward normal of the nearest
    surface. Repeated a few times for points near two obstacles at once."""
    x = positions.copy()
    if not obstacles.count:
        return x
    for _ in range(3):
        surface, dist = nearest_points(x, obstacles)
        nearest = np.argmin(dist, axis=1)
        d = dist[np.arange(x.shape[0]), nearest]
        bad = (d < margin) & movable
        if not bad.any():
            break
        s = surface[np.arange(x.shape[0]), nearest]
        away = x - s
        norm = np.linalg.norm(away, axis=-1, keepdims=True)
        unit = np.where(d[:, None] < 0.0, -1.0, 1.0) * away / np.maximum(norm, 1e-12)
        x[bad] = s[bad] + margin * unit[bad]
    return x
