"""Metrics of a recorded run, computed from the trajectory alone (pure numpy).

The same functions score the ideal and the physical model, so their numbers
compare directly.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from swarm_mj.planning.obstacles import ObstacleSet, signed_distances

CONVERGED = 0.01  # formation error below which a formation counts as reached
_CHUNK = 64  # time samples per vectorised block (bounds memory for large N)
_MAX_EVENTS = 50  # collision events listed in full


def _chunks(count: int) -> Iterator[slice]:
    for start in range(0, count, _CHUNK):
        yield slice(start, min(start + _CHUNK, count))


def _distances(block: np.ndarray) -> np.ndarray:
    diff = block[:, :, None, :] - block[:, None, :, :]
    return np.sqrt(np.einsum("tijk,tijk->tij", diff, diff))


def formation_error(positions: np.ndarray, desired: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Per sample (T,): mean over active pairs of | ||x_i - x_j|| - d_ij | / d_ij.

    positions (T, N, 3) m, desired (N, N) m, active (T, N) bool.
    """
    n = desired.shape[0]
    upper = np.triu(np.ones((n, n), dtype=bool), k=1) & (desired > 0)
    out = np.empty(positions.shape[0])
    for sl in _chunks(positions.shape[0]):
        dist = _distances(positions[sl])
        pairs = upper[None] & active[sl, :, None] & active[sl, None, :]
        rel = np.abs(dist - desired) / np.where(desired > 0, desired, 1.0)
        count = pairs.sum(axis=(1, 2))
        out[sl] = np.where(count > 0, (rel * pairs).sum(axis=(1, 2)) / np.maximum(count, 1), 0.0)
    return out


def slot_residuals(positions: np.ndarray, slots: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(..., N) m: each active agent's distance from its slot in the pattern
    `slots` (..., N, 3) fitted to the active `positions` (..., N, 3) by the
    best translation and orthogonal map (least squares, Procrustes); 0 for
    inactive agents (`active` (..., N) bool) and where fewer than two are
    active. Like the formation error it ignores where the swarm is, how it is
    turned and mirrored, and is zero exactly when the formation error is;
    unlike it, it costs O(N).

    Leading axes are independent swarms (a block's worlds, one call for all),
    each the same bits as alone: every sum is a reduction along an axis that
    is not the last, which numpy adds in index order whatever the leading
    shape (tests/test_stalled.py), where a matmul's BLAS may not."""
    p = np.asarray(positions, dtype=float)
    s = np.asarray(slots, dtype=float)
    on = np.asarray(active, dtype=bool)
    n = p.shape[-2]
    if on.all():  # the usual case: no masks (the same sums: a mask only selects)
        if n < 2:
            return np.zeros(p.shape[:-1])
        a = s - np.add.reduce(s, axis=-2, keepdims=True) / n
        b = p - np.add.reduce(p, axis=-2, keepdims=True) / n
        fitted = None
    else:
        w = on[..., None]
        count = np.add.reduce(w, axis=-2, keepdims=True)  # (..., 1, 1)
        fitted = count >= 2
        count = np.maximum(count, 1)
        s = np.broadcast_to(s, p.shape)
        a = np.where(w, s - np.add.reduce(np.where(w, s, 0.0), axis=-2, keepdims=True) / count, 0.0)
        b = np.where(w, p - np.add.reduce(np.where(w, p, 0.0), axis=-2, keepdims=True) / count, 0.0)
    h = np.add.reduce(a[..., :, :, None] * b[..., :, None, :], axis=-3)  # (..., 3, 3): a^T b
    # min ||a R - b|| over orthogonal R: R = u vt
    u, _, vt = np.linalg.svd(h if fitted is None else np.where(fitted, h, np.eye(3)))
    rotation = np.add.reduce(u[..., :, :, None] * vt[..., None, :, :], axis=-2)
    r = b - np.add.reduce(a[..., :, :, None] * rotation[..., None, :, :], axis=-2)
    out = np.sqrt(np.add.reduce(r * r, axis=-1))
    return out if fitted is None else np.where(on & fitted[..., 0], out, 0.0)


def agent_formation_errors(
    x: np.ndarray, desired: np.ndarray, active: np.ndarray, distances: np.ndarray | None = None
) -> np.ndarray:
    """(N,): each active agent's share of `formation_error` at one sample: the mean
    over its active partners j of | ||x_i - x_j|| - d_ij | / d_ij (0 for an
    inactive agent or one without partners). x (N, 3) m, desired (N, N) m,
    active (N,) bool; `distances` (N, N) m: x's, if already known. O(N^2)."""
    pairs = active[:, None] & active[None, :] & (desired > 0)
    if distances is None:
        distances = _distances(x[None])[0]
    rel = np.abs(distances - desired) / np.where(desired > 0, desired, 1.0)
    count = pairs.sum(axis=1)
    return np.where(count > 0, (rel * pairs).sum(axis=1) / np.maximum(count, 1), 0.0)


def convergence_iteration(error: np.ndarray, threshold: float = CONVERGED) -> int | None:
    """First index from which `error` stays below `threshold`; None if never."""
    above = np.flatnonzero(error >= threshold)
    if above.size == 0:
        return 0
    first = int(above[-1]) + 1
    return first if first < error.size else None


def min_pair_distance(positions: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Per sample (T,): smallest centre-to-centre distance between active agents (m)."""
    n = positions.shape[1]
    out = np.empty(positions.shape[0])
    for sl in _chunks(positions.shape[0]):
        dist = _distances(positions[sl])
        mask = active[sl, :, None] & active[sl, None, :] & ~np.eye(n, dtype=bool)[None]
        out[sl] = np.where(mask, dist, np.inf).min(axis=(1, 2))
    return out


def obstacle_distance(positions: np.ndarray, obstacles: ObstacleSet) -> np.ndarray:
    """(T, N): signed distance from each agent's centre to the nearest obstacle surface (m)."""
    t, n, _ = positions.shape
    if not obstacles.count:
        return np.full((t, n), np.inf)
    dist = signed_distances(positions.reshape(-1, 3), obstacles)
    return dist.min(axis=1).reshape(t, n)


def sphere_contacts(pair_distance, obstacle_distance, altitude, radius: float) -> tuple:
    """(pairs, obstacles, ground) bool: the vehicle spheres of `radius` (m)
    touching, from their centres' distances: to each other (`pair_distance`),
    to the nearest obstacle surface, and their altitude (m). The ideal
    model's contacts (`collisions`; the physical model has MuJoCo's)."""
    return pair_distance < 2.0 * radius, obstacle_distance < radius, altitude < radius


def collisions(
    positions: np.ndarray,
    active: np.ndarray,
    radius: float,
    obstacle_dist: np.ndarray,
    dt: float,
) -> dict:
    """Contact onsets of vehicle spheres of `radius`: agent-agent, agent-obstacle, ground.

    `obstacle_dist` (T, N) is `obstacle_distance` of the same positions.
    Counted once per contact (when it starts), with the time and place of each.
    """
    n = positions.shape[1]
    events: list[dict] = []
    counts = {"agent_agent": 0, "agent_obstacle": 0, "ground": 0}
    iu, ju = np.triu_indices(n, k=1)
    prev_pairs = np.zeros(iu.size, dtype=bool)
    prev_obst = np.zeros(n, dtype=bool)
    prev_ground = np.zeros(n, dtype=bool)
    obst_dist = obstacle_dist
    for sl in _chunks(positions.shape[0]):
        dist = _distances(positions[sl])[:, iu, ju]
        both = active[sl][:, iu] & active[sl][:, ju]
        pair_hit, obst_hit, ground_hit = sphere_contacts(
            dist, obst_dist[sl], positions[sl, :, 2], radius
        )
        pair_hit &= both
        obst_hit &= active[sl]
        ground_hit &= active[sl]
        for offset in range(pair_hit.shape[0]):
            t = sl.start + offset
            for kind, hit, prev, who in (
                ("agent_agent", pair_hit[offset], prev_pairs, None),
                ("agent_obstacle", obst_hit[offset], prev_obst, "agent"),
                ("ground", ground_hit[offset], prev_ground, "agent"),
            ):
                onset = np.flatnonzero(hit & ~prev)
                counts[kind] += onset.size
                for idx in onset[: max(0, _MAX_EVENTS - len(events))]:
                    if who is None:
                        agents = [int(iu[idx]), int(ju[idx])]
                        place = (positions[t, iu[idx]] + positions[t, ju[idx]]) / 2.0
                    else:
                        agents = [int(idx)]
                        place = positions[t, idx]
                    events.append(
                        {
                            "kind": kind,
                            "iteration": t,
                            "time_s": round(t * dt, 9),
                            "agents": agents,
                            "position": [float(v) for v in place],
                        }
                    )
                prev[:] = hit
    return {**counts, "events": events}
