"""Obstacle fields: obstacles generated from a scenario's seed.

A scenario's `[[obstacle_fields]]` tables (schema.ObstacleField) each make a
list of plain obstacles (schema.Obstacle) that join the listed ones in
`Scenario.all_obstacles`: a pillar forest (upright cylinders placed at random
with a minimum gap), a wall with openings, or a box maze drawn as a grid
string. Field i draws from its own random stream of the scenario seed, so the
same scenario and seed give the same field, and adding a field does not move
the others.

A field that cannot be built is refused in one line naming its key: an
opening, gap or maze cell narrower than 2 x swarm.safety_distance (the safety
filter keeps every waypoint that far from each obstacle surface, so nothing
narrower can be flown through), or more pillars than fit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from swarm_mj.common.errors import ScenarioError

if TYPE_CHECKING:
    from swarm_mj.scenario.schema import ObstacleField, Scenario

# Entropy mixed into the scenario seed for the fields' streams (distinct from
# the run's streams, swarm_mj/sim/streams.py, which spawn from the bare seed).
FIELD_STREAM = 0xF1E1D
# Random placements tried per pillar before the field is refused as too full.
ATTEMPTS_PER_PILLAR = 200
FREE, BOX = ".", "#"

Fail = Callable[[str, str], None]
# An obstacle as the keys of one [[obstacles]] table (schema.Obstacle(**it)).
Obstacle = dict


def generate_fields(s: Scenario) -> list[Obstacle]:
    """Every obstacle of `s.obstacle_fields`, in field order, as the keys of
    an [[obstacles]] table (schema.py builds them: it imports this module)."""
    passage = 2.0 * s.swarm.safety_distance
    out: list[Obstacle] = []
    for i, field in enumerate(s.obstacle_fields):
        where = f"obstacle_fields[{i}]"

        def fail(key: str, message: str, where=where) -> None:
            raise ScenarioError(f"{s.source}: {where}.{key}: {message}")

        rng = np.random.default_rng([s.seed, FIELD_STREAM, i])
        made = _GENERATORS[field.kind](field, rng, passage, fail, _keep_clear(s))
        out += [{**o, "name": f"{field.kind}{i}.{k}"} for k, o in enumerate(made)]
    return out


def _keep_clear(s: Scenario) -> np.ndarray:
    """(K, 3) points no pillar may stand near: the mission's start, end and goal,
    and the listed start positions."""
    ms = s.mission
    points = [p for p in (ms.start, ms.end, ms.goal) if p is not None]
    if isinstance(s.swarm.start, tuple):
        points += list(s.swarm.start)
    return np.array(points, float).reshape(-1, 3)


def _narrow(width: float, passage: float) -> str:
    return (
        f"{width:g} m is narrower than a vehicle can pass: 2 x swarm.safety_distance "
        f"= {passage:g} m"
    )


def pillars(
    f: ObstacleField, rng: np.random.Generator, passage: float, fail: Fail, clear: np.ndarray
) -> list[Obstacle]:
    """Upright cylinders in `f.region`, radii uniform in `f.radius`, at least
    `f.min_gap` apart (surface to surface) and from the mission's points."""
    (x0, y0, z0), (x1, y1, z1) = f.region
    lo_r, hi_r = f.radius
    gap = passage if f.min_gap is None else f.min_gap
    if gap < passage:
        fail("min_gap", _narrow(gap, passage))
    if 2 * hi_r > min(x1 - x0, y1 - y0):
        fail("radius", f"a pillar of radius {hi_r:g} m does not fit in the region")
    if f.count is not None:
        key, n = "count", f.count
    else:
        key, n = "density", round(f.density * (x1 - x0) * (y1 - y0))
    centers = np.zeros((n, 2))
    radii = np.zeros(n)
    placed = 0
    for _ in range(ATTEMPTS_PER_PILLAR * n):
        if placed == n:
            break
        r = rng.uniform(lo_r, hi_r)
        c = rng.uniform([x0 + r, y0 + r], [x1 - r, y1 - r])
        if placed and np.min(np.hypot(*(centers[:placed] - c).T) - radii[:placed] - r) < gap:
            continue
        if len(clear) and np.min(np.hypot(*(clear[:, :2] - c).T)) - r < gap:
            continue
        centers[placed], radii[placed] = c, r
        placed += 1
    if placed < n:
        fail(
            key,
            f"only {placed} of {n} pillars (radius {lo_r:g}-{hi_r:g} m) fit in the region "
            f"with min_gap {gap:g} m",
        )
    z = 0.5 * (z0 + z1)
    return [
        dict(kind="cylinder", center=(float(cx), float(cy), z), radius=float(r), height=z1 - z0)
        for (cx, cy), r in zip(centers, radii, strict=True)
    ]


def wall(
    f: ObstacleField, rng: np.random.Generator, passage: float, fail: Fail, clear: np.ndarray
) -> list[Obstacle]:
    """Boxes along `f.along`, centred on `f.center`, with openings of widths
    `f.gaps` at `f.gap_centers` (offsets from the centre; default evenly spaced)."""
    half = 0.5 * f.length
    widths = np.array(f.gaps)
    if f.gap_centers is None:
        at = -half + f.length * np.arange(1, len(widths) + 1) / (len(widths) + 1)
    elif len(f.gap_centers) != len(widths):
        fail("gap_centers", f"expected {len(widths)} (one per gap), got {len(f.gap_centers)}")
    else:
        at = np.array(f.gap_centers)
    for w in widths:
        if w < passage:
            fail("gaps", _narrow(float(w), passage))
    order = np.argsort(at, kind="stable")
    lo, hi = at[order] - widths[order] / 2, at[order] + widths[order] / 2
    if lo[0] < -half or hi[-1] > half:
        fail("gaps", f"an opening reaches past the wall's ends (length {f.length:g} m)")
    if np.any(lo[1:] < hi[:-1]):
        fail("gaps", "two openings overlap")
    axis = 0 if f.along == "x" else 1
    out = []
    for a, b in zip(np.r_[-half, hi], np.r_[lo, half], strict=True):
        if b - a <= 1e-9:
            continue
        center, size = list(f.center), [f.thickness] * 2 + [f.height]
        center[axis] += float(0.5 * (a + b))
        size[axis] = float(b - a)
        out.append(dict(kind="box", center=tuple(center), size=tuple(size)))
    return out


def maze(
    f: ObstacleField, rng: np.random.Generator, passage: float, fail: Fail, clear: np.ndarray
) -> list[Obstacle]:
    """One box per run of '#' in each row of `f.grid`; the first row is the
    highest y, and the grid's lowest corner is `f.origin`."""
    if f.cell < passage:
        fail("cell", _narrow(f.cell, passage))
    rows = [row.rstrip() for row in f.grid.strip("\n").splitlines()]
    for i, row in enumerate(rows):
        bad = set(row) - {FREE, BOX, " "}
        if bad:
            use = f"use {BOX!r} for a box, {FREE!r} for free"
            fail("grid", f"row {i + 1} has {sorted(bad)[0]!r}: {use}")
    if not any(BOX in row for row in rows):
        fail("grid", f"no {BOX!r} cell: the maze would be empty")
    ox, oy, oz = f.origin
    c = f.cell
    out = []
    for i, row in enumerate(rows):
        y = oy + (len(rows) - 1 - i + 0.5) * c
        j = 0
        while j < len(row):
            if row[j] != BOX:
                j += 1
                continue
            k = j
            while k < len(row) and row[k] == BOX:
                k += 1
            center = (ox + 0.5 * (j + k) * c, y, oz + 0.5 * f.height)
            out.append(dict(kind="box", center=center, size=((k - j) * c, c, f.height)))
            j = k
    return out


_GENERATORS = {"pillars": pillars, "wall": wall, "maze": maze}
