"""Communication topology: who hears whom at iteration k (time-varying)."""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """(N, N) Euclidean distances between the rows of `positions` (N, 3), in metres."""
    diff = positions[:, None, :] - positions[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def adjacency(
    positions: np.ndarray, comm_range: float, active: np.ndarray | None = None
) -> np.ndarray:
    """(N, N) bool: j is a neighbour of i when ||x_i - x_j|| < comm_range.

    The graph is recomputed from the current positions every iteration, which is
    what makes it time-varying. Inactive agents (lost vehicles) have no links.
    No self-loops.
    """
    adj = pairwise_distances(positions) < comm_range
    np.fill_diagonal(adj, False)
    if active is not None:
        adj &= active[:, None] & active[None, :]
    return adj


def components(adj: np.ndarray, active: np.ndarray | None = None) -> int:
    """Number of connected components among the active agents."""
    if active is not None:
        adj = adj[np.ix_(active, active)]
    if adj.shape[0] == 0:
        return 0
    count, _ = connected_components(csr_array(adj), directed=False)
    return int(count)


def is_connected(adj: np.ndarray, active: np.ndarray | None = None) -> bool:
    """True when every active agent can reach every other through the graph."""
    return components(adj, active) <= 1


def drop_links(adj: np.ndarray, probability: float, rng: np.random.Generator) -> np.ndarray:
    """`adj` with each undirected link lost independently with `probability`
    (both directions together: a lost packet exchange, not a one-way link)."""
    n = adj.shape[0]
    keep = np.triu(rng.random((n, n)) >= probability, k=1)
    return adj & (keep | keep.T)


class JointConnectivity:
    """Whether the union of the communication graphs over the last `horizon`
    iterations is connected: the joint-connectivity condition under which
    consensus converges on a switching topology (Jadbabaie et al., 2003).

    O(N^2) per iteration: the last iteration each link was up, per pair.
    """

    def __init__(self, agents: int, horizon: int):
        self.horizon = horizon
        self.last_up = np.full((agents, agents), -horizon - 1, dtype=np.int64)

    def update(self, k: int, adj: np.ndarray, active: np.ndarray) -> bool | None:
        """Record the graph of iteration k; None until `horizon` iterations are seen."""
        self.last_up[adj] = k
        if k + 1 < self.horizon:
            return None
        if is_connected(adj, active):  # the union contains this graph
            return True
        return is_connected(k - self.last_up < self.horizon, active)
