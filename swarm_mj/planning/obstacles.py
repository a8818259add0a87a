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


def _none(x: np.ndarray):
    """No obstacles of a kind: skips a dozen array operations on empty arrays,
    a fixed cost that dominated the planner step of small swarms."""
    return np.zeros((x.shape[0], 0, 3)), np.zeros((x.shape[0], 0))


def _boxes(x: np.ndarray, center: np.ndarray, half: np.ndarray):
    if not len(center):
        return _none(x)
    rel = x[:, None, :] - center[None, :, :]  # (N, B, 3)
    clamped = np.clip(rel, -half, half)
    outside = np.linalg.norm(rel - clamped, axis=-1)
    # Inside: push the point out through the nearest face.
    depth = half - np.abs(rel)  # distance to each face pair, >= 0 inside
    inside = outside == 0.0
    face = np.argmin(depth, axis=-1)
    half_b = np.broadcast_to(half, rel.shape)
    face_rel = np.take_along_axis(rel, face[..., None], -1)
    face_half = np.take_along_axis(half_b, face[..., None], -1)
    proj = rel.copy()
    np.put_along_axis(proj, face[..., None], np.where(face_rel >= 0.0, face_half, -face_half), -1)
    surface = np.where(inside[..., None], proj, clamped)
    signed = np.where(inside, -np.min(depth, axis=-1), outside)
    return surface + center[None, :, :], signed


def _cylinders(x: np.ndarray, center: np.ndarray, radius: np.ndarray, half_h: np.ndarray):
    if not len(center):
        return _none(x)
    rel = x[:, None, :] - center[None, :, :]  # (N, C, 3)
    rho = np.linalg.norm(rel[..., :2], axis=-1)
    # Radial unit vector; an agent exactly on the axis takes +x.
    safe = np.where(rho > 0.0, rho, 1.0)
    radial = np.where((rho > 0.0)[..., None], rel[..., :2] / safe[..., None], [1.0, 0.0])
    rho_c = np.minimum(rho, radius)
    z_c = np.clip(rel[..., 2], -half_h, half_h)
    outside_pt = np.concatenate([radial * rho_c[..., None], z_c[..., None]], axis=-1)
    outside = np.linalg.norm(rel - outside_pt, axis=-1)
    inside = outside == 0.0
    side = radius - rho
    top = half_h - rel[..., 2]
    bottom = rel[..., 2] + half_h
    to_side = (side <= top) & (side <= bottom)
    side_pt = np.concatenate([radial * radius[..., None], rel[..., 2:3]], axis=-1)
    cap_z = np.where(top <= bottom, half_h, -half_h)
    cap_pt = np.concatenate([rel[..., :2], cap_z[..., None]], axis=-1)
    inside_pt = np.where(to_side[..., None], side_pt, cap_pt)
    surface = np.where(inside[..., None], inside_pt, outside_pt)
    signed = np.where(inside, -np.minimum(side, np.minimum(top, bottom)), outside)
    return surface + center[None, :, :], signed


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
