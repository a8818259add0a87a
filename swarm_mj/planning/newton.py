"""The paper's formation control (eq 5-21): target sets, the polynomial attraction
potential, its Newton direction, and the adaptive step.

The 2-D potential of eq 8 has a typo; we use the reading of PAPER-NOTES.md, with
the natural 3-D extension of the same triangular structure, evaluated in
coordinates y = x - t relative to the target t (the polynomial is not
translation invariant):

    F(y) = [y1 (y2 + 1),  y2 (y3 + 1),  y3]

Its Jacobian is upper triangular with diagonal (y2 + 1, y3 + 1, 1), singular on
the planes y2 = -1 and y3 = -1 (one metre "below" the target in y or z).
"""

from __future__ import annotations

import numpy as np

from swarm_mj.planning.topology import Graph, as_graph, edge_values, row_norms

# Pivots closer to zero than this (in metres) count as singular: there the exact
# Newton step is replaced by a damped (Levenberg-Marquardt) one.
SINGULAR_TOL = 0.1


def attraction_potential(y: np.ndarray) -> np.ndarray:
    """F(y) (..., 3) of eq 8 in 3-D, zero exactly at y = 0."""
    y1, y2, y3 = y[..., 0], y[..., 1], y[..., 2]
    return np.stack([y1 * (y2 + 1.0), y2 * (y3 + 1.0), y3], axis=-1)


def attraction_jacobian(y: np.ndarray) -> np.ndarray:
    """dF/dy (..., 3, 3)."""
    y1, y2, y3 = y[..., 0], y[..., 1], y[..., 2]
    one, zero = np.ones_like(y1), np.zeros_like(y1)
    return np.stack(
        [
            np.stack([y2 + 1.0, y1, zero], axis=-1),
            np.stack([zero, y3 + 1.0, y2], axis=-1),
            np.stack([zero, zero, one], axis=-1),
        ],
        axis=-2,
    )


def newton_direction(y: np.ndarray, singular_tol: float = SINGULAR_TOL) -> np.ndarray:
    """A = -J(y)^-1 F(y) (eq 11), (..., 3), for y = x - t.

    Solved in closed form by back substitution on the triangular Jacobian. Where
    a pivot is within `singular_tol` of zero, the damped step
    -(J^T J + mu I)^-1 J^T F with mu = singular_tol^2 is used instead: it is
    finite, continuous across the singular plane itself, and still a descent
    direction of |F|^2 (it differs from the exact step where the switch happens,
    |pivot| = singular_tol).
    """
    y = np.asarray(y, dtype=float)
    y1, y2, y3 = y[..., 0], y[..., 1], y[..., 2]
    a, b = y2 + 1.0, y3 + 1.0
    singular = (np.abs(a) < singular_tol) | (np.abs(b) < singular_tol)
    any_singular = np.count_nonzero(singular)  # (cheaper than np.any on tiny arrays)
    if any_singular:  # else the pivots are safe as they are
        a = np.where(singular, 1.0, a)
        b = np.where(singular, 1.0, b)
    step = np.empty(y.shape)  # filled by column: np.stack costs ~10 us on tiny arrays
    step[..., 2] = -y3
    step[..., 1] = d2 = -y2 / b
    step[..., 0] = -y1 - y1 * d2 / a
    if any_singular:
        ys = y[singular]
        jac = attraction_jacobian(ys)
        f = attraction_potential(ys)
        jt = np.swapaxes(jac, -1, -2)
        lhs = jt @ jac + (singular_tol**2) * np.eye(3)
        rhs = -(jt @ f[..., None])
        step[singular] = np.linalg.solve(lhs, rhs)[..., 0]
    return step


def _spiral(n: int) -> np.ndarray:
    """Points (n, 3) on a golden-angle spiral: distinct per index, so e_i - e_j != 0 for i != j."""
    k = np.arange(n) + 0.5
    theta = np.pi * (1.0 + 5.0**0.5) * k
    zc = 1.0 - 2.0 * k / n
    rc = np.sqrt(1.0 - zc**2)
    return np.column_stack([rc * np.cos(theta), rc * np.sin(theta), zc])


def edge_directions(
    positions: np.ndarray, src: np.ndarray, dst: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors from x_dst to x_src (E, 3) and distances (E,), per edge.

    Coincident agents get a fixed antisymmetric direction from their indices, so
    eq 6 stays defined and the pair separates deterministically.
    """
    diff = positions[src] - positions[dst]
    dist = row_norms(diff)
    return edge_units(diff, dist, src, dst, positions.shape[0]), dist


def edge_units(
    diff: np.ndarray, dist: np.ndarray, src: np.ndarray, dst: np.ndarray, n: int
) -> np.ndarray:
    """The unit vectors of `edge_directions` from its differences x_src - x_dst
    (E, 3) and distances (E,) on `n` agents: for callers that look at the
    distances first, and often need no directions (or only some)."""
    coincident = dist < 1e-9
    unit = diff / np.where(coincident, 1.0, dist)[:, None]
    if np.count_nonzero(coincident):  # rare: the spiral only then (cheaper than .any())
        e = _spiral(n)
        fallback = e[src[coincident]] - e[dst[coincident]]
        fallback /= np.maximum(np.linalg.norm(fallback, axis=-1, keepdims=True), 1e-12)
        unit[coincident] = fallback
    return unit


def pair_directions(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors u_ij from x_j to x_i (N, N, 3) and distances (N, N)
    (`edge_directions` over every ordered pair)."""
    n = positions.shape[0]
    src, dst = np.indices((n, n)).reshape(2, -1)
    unit, dist = edge_directions(positions, src, dst)
    return unit.reshape(n, n, 3), dist.reshape(n, n)


def target_points(positions: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """t_ij = x_j + d_ij (x_i - x_j)/||x_i - x_j|| (eq 6), (N, N, 3): the point at the
    desired distance from j on the ray from j through i."""
    unit, _ = pair_directions(positions)
    return positions[None, :, :] + desired[..., None] * unit


def attraction_step(
    positions: np.ndarray,
    desired: np.ndarray,
    neighbours: np.ndarray | Graph,
    saturation: float,
    unit: float = 1.0,
) -> np.ndarray:
    """Delta x_a (eq 10) for every agent (N, 3).

    Each neighbour j contributes its Newton direction A_ij normalised as
    A_ij / max(||A_ij||, saturation): a unit vector far from the target as in
    eq 10, but shrinking linearly within `saturation` metres so the step vanishes
    at the goal instead of chattering (saturation = 0 is eq 10 literally). The
    contributions are averaged over the neighbours rather than summed, so the
    step does not grow with the swarm size.

    The polynomial is evaluated in coordinates of `unit` metres: the paper gives
    no unit, and in metres its singular planes sit 1 m from every target, which
    bends the Newton directions of agents a few metres away (see
    scripts/convergence_study.py for the effect).

    `neighbours`: (N, N) bool or a `Graph`; `desired`: (N, N) m, or (E,) per
    edge of the Graph. Only the links are evaluated: O(E), not O(N^2).
    """
    g = as_graph(neighbours)
    d = edge_values(desired, g)
    u, _ = edge_directions(positions, g.src, g.dst)
    target = positions[g.dst] + d[:, None] * u  # t_ij of eq 6
    direction = newton_direction((positions[g.src] - target) / unit) * unit
    norm = row_norms(direction, keepdims=True)
    scale = np.maximum(norm, saturation)
    contrib = np.where(scale > 0.0, direction / np.where(scale > 0.0, scale, 1.0), 0.0)
    return g.sum(contrib) / np.maximum(g.degree(), 1.0)[:, None]


def distance_error(
    positions: np.ndarray, desired: np.ndarray, neighbours: np.ndarray | Graph
) -> np.ndarray:
    """zeta_i (eq 19), (N,): the mean over neighbours of | d_ij - ||x_i - x_j|| | in metres
    (the printed eq 19 subtracts a vector from a scalar; this is its evident intent).
    `desired` and `neighbours` as in `attraction_step`."""
    g = as_graph(neighbours)
    dist = row_norms(positions[g.src] - positions[g.dst])  # as edge_directions, no directions
    err = g.sum(np.abs(edge_values(desired, g) - dist))
    return err / np.maximum(g.degree(), 1.0)


def adaptive_step(
    p: float, zeta: np.ndarray, zeta_prev: np.ndarray, *, exponent_limit: float
) -> np.ndarray:
    """lambda_i = p exp(c_i), c_i = zeta_i(k) - zeta_i(k-1) (eq 20-21), (N,).

    The exponent is clipped to +-exponent_limit: an unbounded exp explodes when
    the error jumps (e.g. on a leader switch).
    """
    change = np.clip(zeta - zeta_prev, -exponent_limit, exponent_limit)
    return p * np.exp(change)


def plane_step(
    positions: np.ndarray, slots: np.ndarray, neighbours: np.ndarray | Graph
) -> np.ndarray:
    """Vertical step (N,) that imposes the pattern's plane: consensus on z - p_z.

    The paper imposes planar final formations (section 4). Distances alone
    cannot do it quickly: a planar framework is flexible out of its plane to
    first order, so distance errors from out-of-plane offsets only decay like
    1/k. Agreeing on altitude (relative to the slots) removes that mode.
    """
    g = as_graph(neighbours)
    rel = positions[:, 2] - slots[:, 2]
    count = g.degree()
    mean = g.sum(rel[g.dst]) / np.maximum(count, 1.0)
    return np.where(count > 0, mean - rel, 0.0)
