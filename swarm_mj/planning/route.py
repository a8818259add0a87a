"""A goal-seeking leader's way round the known obstacles.

The paper's leader knows only its goal and steers straight at it, pushed off
obstacles by repulsion. That finds a gap on the line to the goal, but not one
off it: in front of a wall whose opening is to the side, the pull and the push
balance and the swarm stops for good (issue 16: half of the generated walls
and mazes at N = 4). `Route` is a navigation function instead: the shortest
distance to the goal over a horizontal grid at the goal's height, through
cells at least the clearance from every known obstacle (a wavefront over
8-connected cells, relaxed with whole-array shifts). The leader aims at the
point `lookahead` metres down its slope; where there is no way (the goal or
the leader enclosed) it steers straight, as in the paper.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_mj.planning.obstacles import ObstacleSet, signed_distances

# The grid's cells are this share of the clearance, and a cell is free when its
# centre is within half a cell of the clearance: a gap twice the clearance wide
# (the narrowest the fields allow) keeps a lane one cell wide.
CELL_SHARE = 0.5
MARGIN = 4.0  # m of grid beyond the goal, the start and the obstacles
MAX_CELLS = 400_000  # a larger grid is coarsened to this many cells
_NEIGHBOURS = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]


class Route:
    """Distance to `goal` (3,) m round `obstacles`, keeping `clearance` (m),
    over a grid covering `points` (K, 3) too (the swarm's start)."""

    def __init__(
        self, goal: np.ndarray, obstacles: ObstacleSet, clearance: float, points: np.ndarray
    ):
        self.goal = np.asarray(goal, float)
        corners = [self.goal[None, :2], np.asarray(points, float)[:, :2]]
        if len(obstacles.box_center):
            corners += [
                obstacles.box_center[:, :2] - obstacles.box_half[:, :2],
                obstacles.box_center[:, :2] + obstacles.box_half[:, :2],
            ]
        if len(obstacles.cyl_center):
            r = obstacles.cyl_radius[:, None]
            corners += [obstacles.cyl_center[:, :2] - r, obstacles.cyl_center[:, :2] + r]
        span = np.concatenate(corners)
        self.lo = span.min(axis=0) - MARGIN
        extent = span.max(axis=0) + MARGIN - self.lo
        cell = CELL_SHARE * clearance
        cell = max(cell, math.sqrt(extent[0] * extent[1] / MAX_CELLS))
        self.cell = cell
        self.shape = tuple(int(n) for n in np.ceil(extent / cell).astype(int) + 1)
        i, j = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        centres = np.stack(
            [self.lo[0] + i * cell, self.lo[1] + j * cell, np.full(i.shape, self.goal[2])], axis=-1
        ).reshape(-1, 3)
        d = signed_distances(centres, obstacles)
        free = d.min(axis=1, initial=np.inf) >= clearance - 0.5 * cell
        self.free = free.reshape(self.shape)
        self.distance = self._wavefront()

    def _index(self, p: np.ndarray) -> tuple[int, int]:
        ij = np.rint((np.asarray(p[:2]) - self.lo) / self.cell).astype(int)
        return int(np.clip(ij[0], 0, self.shape[0] - 1)), int(np.clip(ij[1], 0, self.shape[1] - 1))

    def _wavefront(self) -> np.ndarray:
        dist = np.full(self.shape, np.inf)
        g = self._index(self.goal)
        if not self.free[g]:
            return dist  # the goal itself is enclosed: no way, straight
        dist[g] = 0.0
        padded = np.full((self.shape[0] + 2, self.shape[1] + 2), np.inf)
        while True:
            padded[1:-1, 1:-1] = dist
            best = dist.copy()
            for di, dj in _NEIGHBOURS:
                step = self.cell * math.hypot(di, dj)
                shifted = padded[1 + di : 1 + di + self.shape[0], 1 + dj : 1 + dj + self.shape[1]]
                np.minimum(best, shifted + step, out=best)
            best[~self.free] = np.inf
            if np.array_equal(best, dist):
                return dist
            dist = best

    def aim(self, position: np.ndarray, lookahead: float) -> np.ndarray | None:
        """(3,) the farthest point, up to `lookahead` m down the slope from
        `position`, that a straight line from `position` reaches through free
        cells (so the leader does not cut a corner into an obstacle's
        clearance); the goal once it is that near. None where no way leads
        to the goal."""
        i, j = self._index(position)
        if not np.isfinite(self.distance[i, j]):
            i, j = self._nearest_reached(i, j)
            if i < 0:
                return None
        cells = [(i, j)]
        for _ in range(max(1, round(lookahead / self.cell))):
            if self.distance[cells[-1]] == 0.0:
                break
            a, b = cells[-1]
            cells.append(
                min(
                    (
                        (a + di, b + dj)
                        for di, dj in _NEIGHBOURS
                        if 0 <= a + di < self.shape[0] and 0 <= b + dj < self.shape[1]
                    ),
                    key=lambda c: self.distance[c],
                )
            )
        for c in reversed(cells[1:]):
            point = self._point(c)
            if self._in_sight(position, point):
                return self.goal.copy() if self.distance[c] == 0.0 else point
        return self._point(cells[1]) if len(cells) > 1 else self.goal.copy()

    def _point(self, c: tuple[int, int]) -> np.ndarray:
        return np.array(
            [self.lo[0] + c[0] * self.cell, self.lo[1] + c[1] * self.cell, self.goal[2]]
        )

    def _in_sight(self, a: np.ndarray, b: np.ndarray) -> bool:
        """The straight line from a to b crosses free cells only (sampled at
        half a cell)."""
        n = max(2, int(np.ceil(np.linalg.norm(b[:2] - a[:2]) / (0.5 * self.cell))) + 1)
        u = np.linspace(0.0, 1.0, n)[:, None]
        ij = np.rint((a[:2] + u * (b[:2] - a[:2]) - self.lo) / self.cell).astype(int)
        ij = np.clip(ij, 0, np.array(self.shape) - 1)
        return bool(self.free[ij[:, 0], ij[:, 1]].all())

    def _nearest_reached(self, i: int, j: int, reach: int = 8) -> tuple[int, int]:
        """The nearest cell within `reach` cells with a way to the goal; (-1, -1): none
        (the leader pushed into an obstacle's clearance by the safety filter)."""
        a, b = max(0, i - reach), max(0, j - reach)
        window = self.distance[a : i + reach + 1, b : j + reach + 1]
        reached = np.argwhere(np.isfinite(window))
        if not len(reached):
            return -1, -1
        k = np.argmin(np.hypot(reached[:, 0] + a - i, reached[:, 1] + b - j))
        return int(reached[k, 0] + a), int(reached[k, 1] + b)
