"""Initial positions x(0): explicit, or random in the start box.

Random starts are drawn so that the problem is the paper's: agents at least the
safety distance apart, clear of obstacles, and with a connected communication
graph (the paper assumes one; a swarm that starts split cannot agree).
"""

from __future__ import annotations

import numpy as np

from swarm_mj.planning.obstacles import signed_distances
from swarm_mj.planning.planner import obstacle_set
from swarm_mj.planning.topology import adjacency, is_connected, pairwise_distances
from swarm_mj.scenario import Scenario, ScenarioError

_ATTEMPTS = 200  # whole-swarm redraws before giving up
_CANDIDATES = 64  # candidate points drawn per agent and attempt


def initial_positions(scenario: Scenario, rng: np.random.Generator, radius: float) -> np.ndarray:
    """x(0) (N, 3) m. `radius` is the vehicle's collision radius (m)."""
    sw = scenario.swarm
    obstacles = obstacle_set(scenario, known_only=False)
    min_gap = max(sw.safety_distance, 2.0 * radius)
    if isinstance(sw.start, tuple):
        x = np.asarray(sw.start, dtype=float)
        d = pairwise_distances(x)
        np.fill_diagonal(d, np.inf)
        i, j = np.unravel_index(np.argmin(d), d.shape)
        if d[i, j] < sw.safety_distance:
            raise ScenarioError(
                f"{scenario.source}: swarm.start: agents {min(i, j)} and {max(i, j)} start "
                f"{d[i, j]:.3g} m apart, closer than swarm.safety_distance "
                f"({sw.safety_distance:g} m)"
            )
        low = int(np.argmin(x[:, 2]))
        if x[low, 2] < radius:
            raise ScenarioError(
                f"{scenario.source}: swarm.start: agent {low} starts at z = {x[low, 2]:g} m, "
                f"below the floor plus the vehicle radius ({radius:.3g} m)"
            )
        if not is_connected(adjacency(x, sw.comm_range)):
            raise ScenarioError(
                f"{scenario.source}: swarm.start: the agents do not form one connected graph "
                f"at swarm.comm_range = {sw.comm_range:g} m"
            )
        if obstacles.count:
            dist = signed_distances(x, obstacles)
            bad = np.argwhere(dist < radius)
            if bad.size:
                a, o = bad[0]
                raise ScenarioError(
                    f"{scenario.source}: swarm.start: agent {a} starts inside or touching "
                    f"obstacles[{_obstacle_index(scenario, o)}]"
                )
        return x

    lo, hi = (np.asarray(c, dtype=float) for c in sw.start_box)
    if lo[2] < radius:
        raise ScenarioError(
            f"{scenario.source}: swarm.start_box: its lowest z ({lo[2]:g} m) is less than the "
            f"vehicle radius ({radius:.3g} m) above the floor"
        )
    clearance = max(radius, sw.safety_distance)
    for _ in range(_ATTEMPTS):
        x = _dart_throw(rng, sw.agents, lo, hi, min_gap, obstacles, clearance)
        if x is not None and is_connected(adjacency(x, sw.comm_range)):
            return x
    raise ScenarioError(
        f"{scenario.source}: swarm.start_box: could not place {sw.agents} agents "
        f"{min_gap:g} m apart, clear of obstacles and with a connected graph "
        f"(comm_range {sw.comm_range:g} m); enlarge the box or the range"
    )


def _dart_throw(rng, n, lo, hi, min_gap, obstacles, clearance) -> np.ndarray | None:
    """Place agents one by one, each at the first candidate far enough from the rest."""
    placed = np.empty((n, 3))
    for i in range(n):
        cand = rng.uniform(lo, hi, size=(_CANDIDATES, 3))
        ok = np.ones(_CANDIDATES, dtype=bool)
        if i:
            gaps = np.linalg.norm(cand[:, None, :] - placed[None, :i, :], axis=-1)
            ok &= gaps.min(axis=1) >= min_gap
        if obstacles.count:
            dist = signed_distances(cand, obstacles)
            ok &= dist.min(axis=1) >= clearance
        hits = np.flatnonzero(ok)
        if hits.size == 0:
            return None
        placed[i] = cand[hits[0]]
    return placed


def _obstacle_index(scenario: Scenario, column: int) -> int:
    """Map a column of `nearest_points` (boxes first) back to the scenario's list."""
    order = [i for i, o in enumerate(scenario.all_obstacles) if o.kind == "box"] + [
        i for i, o in enumerate(scenario.all_obstacles) if o.kind == "cylinder"
    ]
    return order[column]
