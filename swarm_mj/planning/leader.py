"""Leader selection: a fixed leader, random switching every K iterations, hand-over
of the target on every switch, and re-election when the leader is lost.

Only the leader knows the mission target. On a switch the target is handed over:
for missions defined by a path (formation holding, tracking) the new leader takes
the path shifted by the displacement between the two leaders, so the swarm keeps
flying the same path in formation; for missions defined by a point (goal,
aggregation) the new leader takes the point itself.

A goal mission re-forms with the leader's slot on the goal, so its leaders are
drawn from the agents whose slot put there keeps the whole pattern clear of
the obstacles (`fitting`).
"""

from __future__ import annotations

import numpy as np

from swarm_mj.planning.obstacles import ObstacleSet, signed_distances

# Slot positions checked per call of `fitting` (bounds its temporary arrays).
_FIT_POINTS = 1 << 16


def switch_due(iteration: int, switch_every: int) -> bool:
    """True at the iterations where a random leader switch happens (never at k = 0)."""
    return switch_every > 0 and iteration > 0 and iteration % switch_every == 0


def fitting(
    goal: np.ndarray, slots: np.ndarray, obstacles: ObstacleSet, clearance: float
) -> np.ndarray:
    """(N,) bool: for each agent, whether the pattern `slots` (N, 3) placed with
    its slot on `goal` (3,) keeps every slot at least `clearance` (m) from the
    surfaces of `obstacles`."""
    n = len(slots)
    fits = np.empty(n, dtype=bool)
    block = max(1, _FIT_POINTS // n)
    for start in range(0, n, block):
        lead = slots[start : start + block]
        placed = goal + slots[None, :, :] - lead[:, None, :]  # (B, N, 3)
        d = signed_distances(placed.reshape(-1, 3), obstacles)
        nearest = d.min(axis=1, initial=np.inf).reshape(len(lead), n).min(axis=1)
        fits[start : start + block] = nearest >= clearance
    return fits


def random_successor(rng: np.random.Generator, current: int, active: np.ndarray) -> int:
    """A new leader drawn uniformly among the active agents other than `current`
    (`active`: (N,) bool, the agents that may lead)."""
    candidates = np.flatnonzero(active)
    candidates = candidates[candidates != current]
    if candidates.size == 0:
        return current
    return int(rng.choice(candidates))


def reelect(positions: np.ndarray, lost: int, active: np.ndarray) -> int:
    """The active agent nearest to the lost leader's last position (lowest id on ties)."""
    candidates = np.flatnonzero(active)
    if candidates.size == 0:
        raise ValueError("no active agent left to elect as leader")
    dist = np.linalg.norm(positions[candidates] - positions[lost], axis=1)
    return int(candidates[np.argmin(dist)])


def hand_over(
    offset: np.ndarray, old_position: np.ndarray, new_position: np.ndarray, *, relative: bool
) -> np.ndarray:
    """The reference offset (3,) the new leader adds to the mission reference.

    relative: the path is shifted by the leaders' displacement (new - old);
    absolute: the new leader takes the same target point (offset unchanged).
    """
    if relative:
        return offset + (new_position - old_position)
    return offset.copy()
