"""Repulsion from other agents and from obstacles (eq 14-18).

Eq 17 as printed subtracts a scalar from a vector; we read it (PAPER-NOTES.md)
as a magnitude along the repulsion direction,

    |R_bar|(r) = gain * (f(r) - f(eps_r)),   f(r) = 1 / ((1 + (r / C_r)^mu) r^2),

for r < eps_r and zero beyond, so the push fades continuously to zero at the
repulsion range eps_r. `gain` (m^3) turns f (1/m^2) into a step in metres.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from swarm_mj.planning.newton import edge_units, newton_direction
from swarm_mj.planning.topology import DENSE_BELOW, Graph, near_graph, row_norms

# Distances below this are treated as this (m): keeps f finite at contact.
_MIN_RANGE = 1e-3


def repulsion_magnitude(
    r: np.ndarray, eps_r: float, *, gain: float, c_r: float, mu: float
) -> np.ndarray:
    """Step length (m) pushed at distance r (m): positive inside eps_r, zero outside."""
    r = np.maximum(np.asarray(r, dtype=float), _MIN_RANGE)

    def f(x):
        return 1.0 / ((1.0 + (x / c_r) ** mu) * x**2)

    return np.where(r < eps_r, gain * (f(r) - f(eps_r)), 0.0)


def agent_repulsion(
    positions: np.ndarray,
    eps_r: float,
    *,
    gain: float,
    c_r: float,
    mu: float,
    active: np.ndarray | None = None,
    newton: bool = False,
    candidates: Graph | None = None,
) -> np.ndarray:
    """Delta x_r (eq 16) from all other agents within eps_r, (N, 3).

    Proximity is sensed, not communicated, so every agent within range counts,
    neighbour or not. `newton=True` uses the paper's direction
    R_ij = +J^-1 F(x_i - x_j) (eq 18); otherwise the radial direction.
    `candidates`: a `topology.near_graph` for at least eps_r (found here when
    not given); the push is zero beyond eps_r, so only the pairs within it are
    evaluated, in both directions (the Newton direction is not antisymmetric).
    """
    x = np.asarray(positions, dtype=float)
    g = near_graph(x, eps_r) if candidates is None else candidates
    # Distances of every candidate, then one filter (range and activity) and
    # directions for the pairs kept only.
    diff = x[g.src] - x[g.dst]
    dist = row_norms(diff)
    keep = dist < eps_r
    if active is not None and np.count_nonzero(active) < g.n:  # (all active: no mask)
        keep &= active[g.src] & active[g.dst]
    g, diff, dist = g.subgraph(keep), diff[keep], dist[keep]
    unit = edge_units(diff, dist, g.src, g.dst, x.shape[0])
    if newton:
        y = dist[..., None] * unit
        direction = -newton_direction(y)
        norm = row_norms(direction, keepdims=True)
        unit = np.where(norm > 1e-12, direction / np.maximum(norm, 1e-12), unit)
    mag = repulsion_magnitude(dist, eps_r, gain=gain, c_r=c_r, mu=mu)
    return g.sum(mag[:, None] * unit)


def obstacle_repulsion(
    positions: np.ndarray,
    surface: np.ndarray,
    signed_distance: np.ndarray,
    eps_r: float,
    *,
    gain: float,
    c_r: float,
    mu: float,
) -> np.ndarray:
    """Push (N, 3) away from every obstacle surface within eps_r.

    `surface` (N, M, 3) and `signed_distance` (N, M) come from
    `obstacles.nearest_points`; inside an obstacle the push points out through
    the nearest face at full strength.
    """
    if surface.shape[1] == 0:
        return np.zeros_like(positions)
    away = positions[:, None, :] - surface
    norm = np.linalg.norm(away, axis=-1, keepdims=True)
    unit = away / np.maximum(norm, 1e-12)
    unit = np.where(signed_distance[..., None] < 0.0, -unit, unit)
    mag = repulsion_magnitude(np.maximum(signed_distance, 0.0), eps_r, gain=gain, c_r=c_r, mu=mu)
    return np.einsum("ij,ijk->ik", mag, unit)


def ranges(
    repulsion_range: float | None, obstacle_range: float | None, safety_distance: float
) -> tuple[float, float]:
    """(eps_r, the obstacle range) in m: `planner.repulsion_range` (default twice
    the safety distance) and `planner.obstacle_range` (default eps_r)."""
    eps_r = repulsion_range or 2.0 * safety_distance
    return eps_r, obstacle_range or eps_r


def clip_norm(steps: np.ndarray, limit: float | np.ndarray | None) -> np.ndarray:
    """Scale each row of `steps` (N, 3) down to at most `limit` metres (None: unbounded)."""
    if limit is None:
        return steps
    norm = row_norms(steps, keepdims=True)
    if not isinstance(limit, float):  # skips two calls for the common scalar bound
        limit = np.asarray(limit, dtype=float).reshape(-1, 1) if np.ndim(limit) else limit
    return steps * np.minimum(1.0, limit / np.maximum(norm, 1e-12))


def prioritised_step(attraction: np.ndarray, push: np.ndarray, limit: float | None) -> np.ndarray:
    """Combine attraction and repulsion steps (N, 3) within a speed bound.

    Repulsion gets the budget first and attraction the rest, so that near an
    obstacle or another agent the push always wins: the net motion towards it
    is at most limit - 2 |push|. Unbounded when `limit` is None.
    """
    if limit is None:
        return attraction + push
    push = clip_norm(push, limit)
    budget = limit - row_norms(push)
    return push + clip_norm(attraction, budget)


def separate(
    positions: np.ndarray,
    min_distance: float,
    *,
    movable: np.ndarray,
    active: np.ndarray | None = None,
    passes: int = 30,
    margin: Callable[[Graph], np.ndarray] | None = None,
    margin_max: float = 0.0,
) -> np.ndarray:
    """Safety filter: move pairs closer than `min_distance` (m) apart, (N, 3).

    Each pass moves both agents of a violating pair away from each other by
    half the deficit (the whole deficit if the other one may not move). A few
    Jacobi passes resolve the small overlaps that repulsion leaves.
    `margin(g)`: a distance (m) per edge of g to keep on top, at most
    `margin_max` (`run_on_margin`: what moving vehicles run on).
    """
    x = positions.copy()
    n = x.shape[0]
    if active is not None and np.count_nonzero(active) == n:
        active = None  # no links to leave out
    # Aim a hair (0.01%) beyond the distance: Jacobi passes in a jam approach
    # their target from below, so this keeps the result at or above it.
    goal = min_distance * (1.0 + 1e-4)
    widest = goal + margin_max
    # Mostly no pair is too close. For a small swarm one dense candidate search
    # at the distance itself settles that for less than a pass costs (for a
    # large one, a second tree query whenever some pair is close would not).
    if n < DENSE_BELOW and not near_graph(x, widest).src.size:
        return x
    # Candidate pairs within goal + skin of where they were found (a Verlet
    # list): they hold every pair within goal until some agent has moved half
    # the skin, so the tree is rebuilt only then, not on every pass.
    skin = goal
    found_at = None
    for _ in range(passes):
        if found_at is None or row_norms(x - found_at).max(initial=0.0) > skin / 2:
            g = near_graph(x, widest + skin)
            if active is not None:
                g = g.subgraph(active[g.src] & active[g.dst])
            share = None  # found when first needed: mostly nothing is too close
            found_at = x.copy()
            edge_goal = goal if margin is None else goal + margin(g)
        diff = x[g.src] - x[g.dst]
        dist = row_norms(diff)
        deficit = np.where(dist < edge_goal, edge_goal - dist, 0.0)
        if not np.count_nonzero(deficit):  # (cheaper than .any() on tiny arrays)
            break
        if share is None:
            # i moves alone when j cannot, half when both can, not at all if i cannot.
            share = np.where(movable[g.dst], 0.5, 1.0) * movable[g.src]
        unit = edge_units(diff, dist, g.src, g.dst, n)
        # A 1% overshoot ends the passes instead of creeping up on the distance.
        x += g.sum((1.01 * deficit * share)[:, None] * unit)
    return x


def stopping_distance(speed, delay: float, deceleration: float):
    """m: how far a vehicle at `speed` (m/s) goes on before it stops, if it
    answers after `delay` (s) and then brakes at `deceleration` (m/s^2)."""
    return speed * delay + speed * speed / (2.0 * deceleration)


def run_on_margin(
    g: Graph, x: np.ndarray, v: np.ndarray, delay: float, deceleration: float, room: float
) -> np.ndarray:
    """m per edge of g: how much further apart than the safety distance the
    two vehicles' waypoints must be, so that the vehicles at x (N, 3) m,
    flying at v (N, 3) m/s (measured), stop short of touching: each one's
    `stopping_distance` at its speed towards the other, less the `room` the
    safety distance leaves them for it (the safety distance less a vehicle's
    diameter). An integrator stops at its waypoint; a vehicle runs on past
    it, and two that closed head-on at the speed bound until their waypoints
    were the safety distance apart flew into each other."""
    diff = x[g.dst] - x[g.src]
    unit = diff / np.maximum(row_norms(diff), 1e-12)[:, None]
    towards = np.maximum(np.einsum("ek,ek->e", v[g.src], unit), 0.0)
    back = np.maximum(-np.einsum("ek,ek->e", v[g.dst], unit), 0.0)
    run_on = stopping_distance(towards, delay, deceleration) + stopping_distance(
        back, delay, deceleration
    )
    return np.maximum(run_on - room, 0.0)
