"""Communication topology: who hears whom at iteration k (time-varying).

Graphs are edge lists (`Graph`) found with a k-d tree, so an iteration costs
O(links) rather than O(N^2) (below DENSE_BELOW agents by comparing all pairs,
which lists the same edges for less fixed cost); the (N, N) bool matrices of
`adjacency` remain for callers that want one, and every function here takes
either form.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree


def row_norms(v: np.ndarray, *, keepdims: bool = False) -> np.ndarray:
    """np.linalg.norm(v, axis=-1) by the same operations, so the same bits,
    without its argument handling (a fixed ~5 us a call on tiny arrays)."""
    return np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=keepdims))


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """(N, N) Euclidean distances between the rows of `positions` (N, 3), in metres."""
    diff = positions[:, None, :] - positions[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def near_pairs(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs (i, j), i < j, for every pair closer than `radius` (m).

    A superset: the tree's own distances may round differently from ours, so it
    is asked for a hair more and callers apply their strict threshold to the
    distances they compute. Agents with non-finite positions have no pairs (as
    in the dense form, where their distances are NaN).
    """
    x = np.asarray(positions, dtype=float)
    ids = np.flatnonzero(np.isfinite(x).all(axis=1))
    # An unbalanced tree builds faster and queries as fast for spread-out swarms.
    tree = cKDTree(x[ids], balanced_tree=False)
    pairs = tree.query_pairs(radius * (1.0 + 1e-9), output_type="ndarray")
    return ids[pairs[:, 0]], ids[pairs[:, 1]]


# Below this many agents `near_graph` compares all pairs: building and querying
# a k-d tree costs ~80 us even for 4 agents, the dense form a few small calls
# (they break even at about 64 agents).
DENSE_BELOW = 64

# Per-edge values below which `Graph.sum` uses np.add.at rather than bincount.
_ADD_AT_BELOW = 300


def near_graph(positions: np.ndarray, radius: float) -> Graph:
    """Both directions of the `near_pairs` candidates: filter it with
    `Graph.subgraph` for each range it serves (one tree, one sort)."""
    x = np.asarray(positions, dtype=float)
    n = x.shape[0]
    if n < DENSE_BELOW:
        # The same superset as the tree's, from squared distances; non-finite
        # positions give NaN or inf, so no pairs. np.nonzero lists the edges in
        # (src, dst) order, as from_pairs sorts them.
        diff = x[:, None, :] - x[None, :, :]
        mask = np.add.reduce(diff * diff, axis=-1) < (radius * (1.0 + 1e-9)) ** 2
        mask &= _off_diagonal(n)
        return Graph(n, *mask.nonzero())
    i, j = near_pairs(x, radius)
    return Graph.from_pairs(n, i, j)


@lru_cache(maxsize=8)
def _off_diagonal(n: int) -> np.ndarray:
    """(n, n) bool, False on the diagonal only (read-only; cheaper to apply
    than np.fill_diagonal)."""
    mask = ~np.eye(n, dtype=bool)
    mask.flags.writeable = False
    return mask


@dataclass(frozen=True, eq=False)  # arrays do not compare as a truth value
class Graph:
    """A graph on `n` agents as directed edges: dst[e] is a neighbour of src[e].

    Edges are sorted by (src, dst), as np.nonzero lists a matrix, so per-agent
    sums run over the neighbours in index order whichever form built the graph.
    """

    n: int
    src: np.ndarray
    dst: np.ndarray
    _degree: np.ndarray | None = field(default=None, init=False, repr=False)

    @classmethod
    def from_pairs(cls, n: int, i: np.ndarray, j: np.ndarray) -> Graph:
        """The undirected graph of the pairs (i, j): both directions of each."""
        src, dst = np.concatenate([i, j]), np.concatenate([j, i])
        order = np.argsort(src * n + dst)
        return cls(n, src[order], dst[order])

    @classmethod
    def from_dense(cls, adj: np.ndarray) -> Graph:
        src, dst = np.nonzero(adj)
        return cls(adj.shape[0], src, dst)

    @classmethod
    def empty(cls, n: int) -> Graph:
        return cls(n, np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp))

    @property
    def links(self) -> int:
        """Undirected links, as adj.sum() // 2 counts them."""
        return self.src.size // 2

    def dense(self) -> np.ndarray:
        adj = np.zeros((self.n, self.n), dtype=bool)
        adj[self.src, self.dst] = True
        return adj

    def same_edges(self, other: Graph) -> bool:
        """The same edge list, in the same order."""
        # count_nonzero of the differences: a fraction of np.array_equal's cost
        # on small arrays.
        return (
            self.n == other.n
            and self.src.size == other.src.size
            and not np.count_nonzero(self.src != other.src)
            and not np.count_nonzero(self.dst != other.dst)
        )

    def subgraph(self, keep: np.ndarray) -> Graph:
        """The edges where `keep` (per edge) is True."""
        return Graph(self.n, self.src[keep], self.dst[keep])

    def degree(self) -> np.ndarray:
        """Neighbours per agent (N,), float as the means divide by it (read-only:
        found once per graph, as several laws of an iteration divide by it)."""
        if self._degree is None:  # (functools.cached_property costs more than bincount)
            degree = np.bincount(self.src, minlength=self.n).astype(float)
            degree.flags.writeable = False
            object.__setattr__(self, "_degree", degree)
        return self._degree

    def sum(self, edge_values: np.ndarray) -> np.ndarray:
        """Per-agent sums, (N,) or (N, K), of per-edge values, (E,) or (E, K),
        over each agent's edges (in edge order)."""
        v = np.asarray(edge_values, dtype=float)
        if v.ndim == 1:
            return np.bincount(self.src, weights=v, minlength=self.n)
        # Each agent's row adds its edges in edge order, from zero, in both forms
        # (the sums of one bincount per column, bit for bit): np.add.at is the
        # cheaper call for a few values, one bincount over the flattened
        # (agent, column) bins for many.
        k = v.shape[1]
        if v.size < _ADD_AT_BELOW:
            out = np.zeros((self.n, k))
            np.add.at(out, self.src, v)
            return out
        bins = (self.src[:, None] * k + np.arange(k)).ravel()
        return np.bincount(bins, weights=v.ravel(), minlength=self.n * k).reshape(self.n, k)


def as_graph(neighbours: np.ndarray | Graph) -> Graph:
    """A `Graph` from either form (an (N, N) bool matrix or a Graph)."""
    return neighbours if isinstance(neighbours, Graph) else Graph.from_dense(neighbours)


def edge_values(matrix: np.ndarray, graph: Graph) -> np.ndarray:
    """Per-edge values (E,) of an (N, N) matrix; per-edge values pass through."""
    m = np.asarray(matrix, dtype=float)
    return m[graph.src, graph.dst] if m.ndim == 2 else m


def communication_graph(
    positions: np.ndarray,
    comm_range: float,
    active: np.ndarray | None = None,
    *,
    candidates: Graph | None = None,
) -> Graph:
    """j is a neighbour of i when ||x_i - x_j|| < comm_range (see `adjacency`).

    `candidates`: a `near_graph` for at least this range (one tree can serve
    several ranges); found here when not given.
    """
    x = np.asarray(positions, dtype=float)
    g = near_graph(x, comm_range) if candidates is None else candidates
    diff = x[g.src] - x[g.dst]
    keep = np.sqrt(np.einsum("ij,ij->i", diff, diff)) < comm_range  # as pairwise_distances
    if active is not None and np.count_nonzero(active) < g.n:  # (all active: no mask)
        keep &= active[g.src] & active[g.dst]
    return g.subgraph(keep)


def adjacency(
    positions: np.ndarray, comm_range: float, active: np.ndarray | None = None
) -> np.ndarray:
    """(N, N) bool: j is a neighbour of i when ||x_i - x_j|| < comm_range.

    The graph is recomputed from the current positions every iteration, which is
    what makes it time-varying. Inactive agents (lost vehicles) have no links.
    No self-loops.
    """
    return communication_graph(positions, comm_range, active).dense()


def component_labels(graph: np.ndarray | Graph) -> np.ndarray:
    """Per agent (N,), the lowest index in its connected component (undirected).

    Min-label hooking with pointer jumping, vectorised over the edges: a few
    rounds of O(E) even for large swarms, without the fixed cost of building a
    scipy sparse matrix (which dominated small swarms).
    """
    g = as_graph(graph)
    labels = np.arange(g.n)
    while True:
        ls, ld = labels[g.src], labels[g.dst]
        low = np.minimum(ls, ld)
        hooked = labels.copy()  # each root takes the lowest root it touches
        np.minimum.at(hooked, ls, low)
        np.minimum.at(hooked, ld, low)
        # (Equality as no differences: same shapes, and count_nonzero costs a
        # fraction of np.array_equal or .all() on small arrays.)
        while True:  # point every agent straight at its root
            jumped = hooked[hooked]
            if not np.count_nonzero(jumped != hooked):
                break
            hooked = jumped
        if not np.count_nonzero(hooked != labels):
            return labels
        labels = hooked


def reached_from(graph: np.ndarray | Graph, source: int) -> np.ndarray:
    """(N,) bool: the agents whose links chain back to `source` (an agent
    hears the `dst` of its edges: information flows dst -> src). On a
    symmetric graph, the source's connected component."""
    g = as_graph(graph)
    reached = np.zeros(g.n, dtype=bool)
    reached[source] = True
    while True:
        hears = g.src[reached[g.dst] & ~reached[g.src]]
        if not hears.size:
            return reached
        reached[hears] = True


def components(adj: np.ndarray | Graph, active: np.ndarray | None = None) -> int:
    """Number of connected components among the active agents."""
    g = as_graph(adj)
    if active is None or np.count_nonzero(active) == g.n:  # nothing to leave out
        return int(np.count_nonzero(component_labels(g) == np.arange(g.n)))
    g = g.subgraph(active[g.src] & active[g.dst])
    # A component's label is its lowest member, an active agent: count those.
    return int(np.count_nonzero(component_labels(g)[active] == np.flatnonzero(active)))


def is_connected(adj: np.ndarray | Graph, active: np.ndarray | None = None) -> bool:
    """True when every active agent can reach every other through the graph."""
    return components(adj, active) <= 1


def drop_links(
    adj: np.ndarray | Graph, probability: float, rng: np.random.Generator
) -> np.ndarray | Graph:
    """`adj` with each undirected link lost independently with `probability`
    (both directions together: a lost packet exchange, not a one-way link).
    Returns the form it was given.

    The draw is one uniform per ordered pair, (N, N), whatever the graph: the
    same random stream, so the same links drop, as before there were edge lists.
    """
    g = as_graph(adj)
    draw = rng.random((g.n, g.n))
    lo, hi = np.minimum(g.src, g.dst), np.maximum(g.src, g.dst)
    out = g.subgraph((draw[lo, hi] >= probability) & (lo != hi))  # the upper triangle decides
    return out if isinstance(adj, Graph) else out.dense()


class JointConnectivity:
    """Whether the union of the communication graphs over the last `horizon`
    iterations is connected: the joint-connectivity condition under which
    consensus converges on a switching topology (Jadbabaie et al., 2003).

    Keeps the graphs of the last `horizon` iterations and joins them only when
    the current one is disconnected: O(links) per iteration.
    """

    def __init__(self, agents: int, horizon: int):
        self.n = agents
        self.horizon = horizon
        self.recent: deque[tuple[int, Graph]] = deque()  # (iteration, graph), oldest first

    def update(
        self,
        k: int,
        adj: np.ndarray | Graph,
        active: np.ndarray,
        *,
        connected: bool | None = None,
    ) -> bool | None:
        """Record the graph of iteration k; None until `horizon` iterations are seen.

        `connected`: is_connected(adj, active) when the caller has it already.
        """
        g = as_graph(adj)
        while self.recent and k - self.recent[0][0] >= self.horizon:  # iterations come in order
            self.recent.popleft()
        self.recent.append((k, g))
        if k + 1 < self.horizon:
            return None
        if connected is None:
            connected = is_connected(g, active)
        if connected:  # the union contains this graph
            return True
        src = np.concatenate([h.src for _, h in self.recent])
        dst = np.concatenate([h.dst for _, h in self.recent])
        return is_connected(Graph(self.n, src, dst), active)  # repeated links are harmless
