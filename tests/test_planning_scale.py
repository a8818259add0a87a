"""The planning layer on edge lists: the same results as the dense (N, N) laws,
and an iteration whose memory grows with the links, not with N^2."""

import tracemalloc

import numpy as np
import pytest
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components

from swarm_mj.planning import consensus, newton, repulsion, topology
from swarm_mj.planning.formations import desired_distances, pattern_offsets
from swarm_mj.planning.planner import Planner
from swarm_mj.planning.topology import Graph, JointConnectivity
from swarm_mj.studies.bench import hover_scenario

REP = dict(gain=0.05, c_r=1.0, mu=2.0)


def _swarm(seed, n=None):
    rng = np.random.default_rng(seed)
    n = n or int(rng.integers(2, 80))
    return rng, rng.uniform(0.0, 4.0, (n, 3))


# ----------------------------------------------------------------- dense references


def _dense_repulsion(x, eps_r, newton_dir):
    unit, dist = newton.pair_directions(x)
    if newton_dir:
        direction = -newton.newton_direction(dist[..., None] * unit)
        norm = np.linalg.norm(direction, axis=-1, keepdims=True)
        unit = np.where(norm > 1e-12, direction / np.maximum(norm, 1e-12), unit)
    mag = repulsion.repulsion_magnitude(dist, eps_r, **REP)
    np.fill_diagonal(mag, 0.0)
    return np.einsum("ij,ijk->ik", mag, unit)


def _dense_separate(x, min_distance, movable, passes=30):
    x = x.copy()
    goal = min_distance * (1.0 + 1e-4)
    for _ in range(passes):
        unit, dist = newton.pair_directions(x)
        deficit = np.where(dist < goal, goal - dist, 0.0)
        np.fill_diagonal(deficit, 0.0)
        if not deficit.any():
            break
        share = np.where(movable[None, :], 0.5, 1.0) * movable[:, None]
        x += np.einsum("ij,ijk->ik", 1.01 * deficit * share, unit)
    return x


# ----------------------------------------------------------------- graphs


@pytest.mark.parametrize("seed", range(20))
def test_communication_graph_is_the_dense_adjacency(seed):
    rng, x = _swarm(seed)
    active = rng.random(len(x)) > 0.2
    r = rng.uniform(0.3, 3.0)
    dense = topology.pairwise_distances(x) < r
    np.fill_diagonal(dense, False)
    dense &= active[:, None] & active[None, :]
    g = topology.communication_graph(x, r, active)
    np.testing.assert_array_equal(g.dense(), dense)
    assert g.links == dense.sum() // 2
    assert np.all(np.diff(g.src * len(x) + g.dst) > 0)  # sorted as np.nonzero lists them


@pytest.mark.parametrize("seed", range(20))
def test_components_match_scipy(seed):
    rng, x = _swarm(seed)
    active = rng.random(len(x)) > 0.3
    adj = topology.adjacency(x, rng.uniform(0.3, 2.0))
    sub = adj[np.ix_(active, active)]
    expected = connected_components(csr_array(sub), directed=False)[0] if sub.size else 0
    assert topology.components(adj, active) == expected
    assert topology.components(Graph.from_dense(adj), active) == expected
    labels = topology.component_labels(adj)
    _, scipy_labels = connected_components(csr_array(adj), directed=False)
    for c in np.unique(scipy_labels):  # the same partition
        assert np.unique(labels[scipy_labels == c]).size == 1


def test_agents_with_non_finite_positions_have_no_links_and_poison_no_one():
    x = np.array([[0.0, 0, 0], [0.5, 0, 0], [np.nan, 0, 0], [9.0, 9, 9]])
    g = topology.communication_graph(x, 2.0)
    assert g.dense().tolist() == [
        [False, True, False, False],
        [True, False, False, False],
        [False] * 4,
        [False] * 4,
    ]
    push = repulsion.agent_repulsion(x, 1.0, **REP)
    assert np.all(np.isfinite(push[[0, 1, 3]]))


@pytest.mark.parametrize("n", [2, 5, 17, topology.DENSE_BELOW - 1])
def test_the_dense_candidate_search_lists_the_trees_edges(n):
    # Small swarms compare all pairs instead of building a k-d tree: the same
    # edges in the same (src, dst) order, so every per-agent sum is unchanged.
    rng = np.random.default_rng(n)
    x = rng.uniform(0.0, 3.0, (n, 3))
    x[rng.random(n) < 0.1] = np.nan  # non-finite agents have no pairs in either
    for r in (0.4, 1.5, 10.0):
        dense = topology.near_graph(x, r)
        tree = Graph.from_pairs(n, *topology.near_pairs(x, r))
        np.testing.assert_array_equal(dense.src, tree.src)
        np.testing.assert_array_equal(dense.dst, tree.dst)


def test_graph_sums_are_those_of_one_bincount_per_column():
    rng = np.random.default_rng(1)
    for n in (4, 30, 200):  # from np.add.at (few values) to one flat bincount (many)
        g = topology.near_graph(rng.uniform(0, 4, (n, 3)), 1.5)
        for k in (1, 3, 6):
            v = rng.normal(size=(g.src.size, k)) * 10.0 ** rng.uniform(-8, 8, (g.src.size, k))
            per_column = [np.bincount(g.src, weights=v[:, c], minlength=n) for c in range(k)]
            np.testing.assert_array_equal(g.sum(v), np.stack(per_column, axis=-1))
    assert not g.degree().flags.writeable  # kept per graph: callers must not change it


def test_the_planners_connectivity_is_that_of_its_graph_in_range():
    # The planner keeps the last answer while the graph and the active agents
    # stay the same: it must still follow every change of either.
    s = hover_scenario(9, 4.0)
    s = s.replace(faults=s.faults.__class__(**{**s.faults.__dict__, "leader_loss_iteration": 6}))
    rng = np.random.default_rng(2)
    x = np.asarray(s.swarm.start) * 1.4  # grid neighbours at the edge of range
    planner = Planner(s, x, np.random.default_rng(0))
    seen = set()
    for _ in range(25):
        x = x + rng.normal(0.0, 0.08, x.shape)
        active = planner.active.copy()
        out = planner.step(x)
        if planner.active.sum() < active.sum():
            active = planner.active.copy()  # the leader was lost at this iteration
        g = topology.communication_graph(x, s.swarm.comm_range, active)
        assert out.connected == topology.is_connected(g, active)
        assert out.links == g.links
        seen.add(out.connected)
    assert seen == {True, False}  # both answers came up


def test_drop_links_drops_the_same_links_in_either_form():
    _, x = _swarm(0, 40)
    adj = topology.adjacency(x, 2.0)
    dense = topology.drop_links(adj, 0.4, np.random.default_rng(7))
    graph = topology.drop_links(Graph.from_dense(adj), 0.4, np.random.default_rng(7))
    np.testing.assert_array_equal(graph.dense(), dense)


def test_joint_connectivity_matches_the_union_of_the_last_graphs():
    rng = np.random.default_rng(3)
    n, horizon = 12, 4
    joint = JointConnectivity(n, horizon)
    history = []
    for k in range(60):
        x = rng.uniform(0, 4, (n, 3))
        adj = topology.adjacency(x, 1.8) if k % 7 else np.zeros((n, n), bool)  # blackouts
        active = np.ones(n, bool)
        active[rng.integers(n)] = k < 30
        history.append(adj)
        union = np.any(history[-horizon:], axis=0)
        expected = None if k + 1 < horizon else topology.is_connected(union, active)
        assert joint.update(k, Graph.from_dense(adj), active) == expected


# ----------------------------------------------------------------- laws


@pytest.mark.parametrize("seed", range(15))
def test_edge_laws_equal_the_dense_laws(seed):
    rng, x = _swarm(seed)
    n = len(x)
    slots = pattern_offsets("grid", n, 1.0)
    d = desired_distances(slots)
    adj = topology.adjacency(x, 1.5)
    g = Graph.from_dense(adj)
    d_edges = np.linalg.norm(slots[g.src] - slots[g.dst], axis=-1)
    np.testing.assert_array_equal(d_edges, d[adj])  # per-edge d_ij, bit for bit
    weights = adj.astype(float)
    count = np.maximum(weights.sum(axis=1), 1.0)
    mean, has = consensus.neighbour_mean(x, g)
    np.testing.assert_allclose(mean, (weights @ x) / count[:, None], atol=1e-12)
    np.testing.assert_array_equal(has, adj.any(axis=1))
    # attraction (eq 10) and distance error (eq 19) against the (N, N, 3) forms
    y = x[:, None, :] - newton.target_points(x, d)
    direction = newton.newton_direction(y / 2.0) * 2.0
    scale = np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 0.5)
    dense_step = np.einsum("ij,ijk->ik", weights, direction / scale) / count[:, None]
    np.testing.assert_allclose(
        newton.attraction_step(x, d_edges, g, 0.5, 2.0), dense_step, atol=1e-12
    )
    dist = topology.pairwise_distances(x)
    zeta = (weights * np.abs(d - dist)).sum(axis=1) / count
    np.testing.assert_allclose(newton.distance_error(x, d_edges, g), zeta, atol=1e-12)
    for newton_dir in (False, True):
        np.testing.assert_allclose(
            repulsion.agent_repulsion(x, 1.0, newton=newton_dir, **REP),
            _dense_repulsion(x, 1.0, newton_dir),
            atol=1e-12,
        )
    movable = rng.random(n) > 0.2
    squeezed = x * 0.3  # plenty of pairs closer than the safety distance
    np.testing.assert_allclose(
        repulsion.separate(squeezed, 0.5, movable=movable),
        _dense_separate(squeezed, 0.5, movable),
        atol=1e-12,
    )


def test_separate_finds_pairs_that_were_far_apart_before_the_passes():
    # Three fixed agents shove agent 3 1.2 m in one pass, into agent 4, which
    # was 1.5 m away: beyond the first candidate pairs, so they must be renewed.
    x = np.array([[-0.1, 0, 0], [-0.1, 0.01, 0], [-0.1, -0.01, 0], [0.0, 0, 0], [1.5, 0, 0]])
    movable = np.array([False, False, False, True, True])
    out = repulsion.separate(x, 0.5, movable=movable)
    np.testing.assert_allclose(out, _dense_separate(x, 0.5, movable), atol=1e-12)
    assert np.linalg.norm(out[4] - out[3]) >= 0.5
    assert out[4, 0] > 1.5  # agent 4 was pushed


# ----------------------------------------------------------------- the whole step


@pytest.mark.parametrize("method", ["consensus", "paper"])
def test_a_large_swarm_step_allocates_no_pair_arrays(method):
    """2048 agents: an (N, N) float array alone would be 32 MiB, (N, N, 3) 96 MiB."""
    n = 2048
    s = hover_scenario(n, 1.0)
    s = s.replace(planner=s.planner.__class__(**{**s.planner.__dict__, "method": method}))
    x = np.asarray(s.swarm.start) + np.random.default_rng(0).normal(0, 0.05, (n, 3))
    planner = Planner(s, x, np.random.default_rng(0))
    planner.step(x)
    tracemalloc.start()
    try:
        out = planner.step(x)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * 2**20, f"peak {peak / 2**20:.1f} MiB"
    assert out.connected and out.links == topology.communication_graph(x, 1.5).links
