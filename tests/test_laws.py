"""Unit tests of each law of the planning layer, on small hand-checked cases."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_mj.planning import consensus, leader, newton, repulsion, topology
from swarm_mj.planning.formations import desired_distances, pattern_offsets
from swarm_mj.planning.obstacles import ObstacleSet, nearest_points, push_out, signed_distances
from swarm_mj.planning.trajectories import step_towards, trajectory_point

# ----------------------------------------------------------------- topology


def test_adjacency_uses_strict_range_and_no_self_loops():
    x = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]])
    adj = topology.adjacency(x, comm_range=2.0)
    assert adj.tolist() == [[False, True, False], [True, False, False], [False, False, False]]
    assert not topology.is_connected(adj)
    assert topology.is_connected(topology.adjacency(x, comm_range=2.01))
    # Exactly at the range is not a link (strict <, as in the paper).
    assert not topology.adjacency(x, comm_range=1.0)[0, 1]


def test_inactive_agents_have_no_links_and_do_not_count_for_connectivity():
    x = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    active = np.array([True, False, True])
    adj = topology.adjacency(x, 1.5, active)
    assert not adj[1].any() and not adj[:, 1].any()
    assert topology.components(adj, active) == 2


# ----------------------------------------------------------------- consensus (eq 3-4)


def test_aggregation_keeps_leader_on_target_and_moves_followers_to_neighbour_mean():
    x = np.array([[0.0, 0, 0], [2.0, 0, 0], [0.0, 2, 0], [10.0, 10, 10]])
    adj = topology.adjacency(x, 3.0)
    target = np.array([0.5, 0.5, 0.0])
    nxt = consensus.aggregation_step(x, adj, leader=0, leader_target=target)
    np.testing.assert_allclose(nxt[0], target)
    np.testing.assert_allclose(nxt[1], (x[0] + x[2]) / 2)  # neighbours of 1: {0, 2}
    np.testing.assert_allclose(nxt[2], (x[0] + x[1]) / 2)
    np.testing.assert_allclose(nxt[3], x[3])  # isolated: stays put (eq 2)


def test_formation_consensus_fixed_point_is_the_pattern_around_the_leader():
    slots = pattern_offsets("square", 4, 2.0)
    x = slots + np.array([1.0, 2.0, 3.0])
    adj = topology.adjacency(x, 10.0)
    nxt = consensus.formation_consensus_step(x, slots, adj, 0, x[0], gain=1.0)
    np.testing.assert_allclose(nxt, x, atol=1e-12)


def test_formation_consensus_converges_from_random_start():
    rng = np.random.default_rng(3)
    slots = pattern_offsets("polygon", 7, 2.0)
    x = rng.uniform(-5, 5, size=(7, 3))
    for _ in range(200):  # slowest mode contracts by 1 - 0.8/6 per iteration
        adj = topology.adjacency(x, 100.0)
        x = consensus.formation_consensus_step(x, slots, adj, 2, x[2], gain=0.8)
    np.testing.assert_allclose(x - x[2], slots - slots[2], atol=1e-6)


# ----------------------------------------------------------------- newton (eq 5-21)


def test_potential_is_zero_only_at_target_and_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    assert np.allclose(newton.attraction_potential(np.zeros(3)), 0.0)
    y = rng.normal(size=(20, 3))
    jac = newton.attraction_jacobian(y)
    h = 1e-6
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        fd = (newton.attraction_potential(y + e) - newton.attraction_potential(y - e)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, axis], fd, atol=1e-6)


def test_newton_direction_solves_the_linear_system_off_the_singular_planes():
    rng = np.random.default_rng(1)
    y = rng.uniform(-0.5, 0.5, size=(50, 3))
    step = newton.newton_direction(y)
    jac = newton.attraction_jacobian(y)
    residual = np.einsum("nij,nj->ni", jac, step) + newton.attraction_potential(y)
    np.testing.assert_allclose(residual, 0.0, atol=1e-12)


def test_newton_direction_points_to_the_target_near_it():
    rng = np.random.default_rng(2)
    y = rng.normal(size=(200, 3)) * 0.3  # agent within ~0.5 of its target
    step = newton.newton_direction(y)
    assert np.all(np.einsum("ni,ni->n", step, -y) > 0)


def test_newton_direction_is_finite_and_descending_on_the_singular_plane():
    # y2 = -1 and y3 = -1 make the Jacobian singular.
    y = np.array([[0.7, -1.0, 0.3], [0.2, 0.4, -1.0], [1.5, -1.0, -1.0], [0.3, -0.95, 0.1]])
    step = newton.newton_direction(y)
    assert np.all(np.isfinite(step))
    f = newton.attraction_potential(y)
    grad = np.einsum("nji,nj->ni", newton.attraction_jacobian(y), f)  # J^T F
    assert np.all(np.einsum("ni,ni->n", step, grad) < 0)  # descent direction of |F|^2
    # Continuous across the plane: just on either side gives nearly the same step.
    side = np.array([[0.7, -1.0 + 1e-9, 0.3], [0.7, -1.0 - 1e-9, 0.3]])
    a, b = newton.newton_direction(side)
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_target_points_lie_at_desired_distance_and_handle_coincident_agents():
    x = np.array([[0.0, 0, 0], [3.0, 0, 0], [3.0, 0, 0]])
    d = np.full((3, 3), 2.0)
    t = newton.target_points(x, d)
    np.testing.assert_allclose(t[1, 0], [2.0, 0, 0])  # on the ray from 0 through 1
    for i, j in [(1, 2), (2, 1)]:  # coincident pair: still at distance d from j
        assert np.linalg.norm(t[i, j] - x[j]) == pytest.approx(2.0)
    assert np.allclose(t[1, 2] - x[2], -(t[2, 1] - x[1]))  # and they separate


def test_attraction_step_vanishes_at_the_formation_and_is_unit_far_from_it():
    slots = pattern_offsets("square", 4, 2.0)
    d = desired_distances(slots)
    adj = ~np.eye(4, dtype=bool)
    np.testing.assert_allclose(newton.attraction_step(slots, d, adj, 0.5), 0.0, atol=1e-12)
    # With saturation 0 (eq 10 literally) every term is a unit vector, however
    # near or far: with a single neighbour the step is that term.
    pair = np.array([[0.0, 0.0, 0.0], [7.0, 1.0, 0.5]])
    one = np.array([[False, True], [True, False]])
    for scale in (0.01, 1.0, 100.0):
        step = newton.attraction_step(pair * scale, np.full((2, 2), 2.0), one, 0.0)
        np.testing.assert_allclose(np.linalg.norm(step, axis=1), 1.0)
    # With saturation the term shrinks linearly once within it of the target.
    near = np.array([[0.0, 0.0, 0.0], [2.1, 0.0, 0.0]])
    step = newton.attraction_step(near, np.full((2, 2), 2.0), one, 0.5)
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), 0.1 / 0.5, rtol=0.05)


def test_adaptive_step_is_eq_20_with_a_bounded_exponent():
    lam = newton.adaptive_step(
        0.5, np.array([1.0, 0.2, 9.0]), np.array([1.0, 0.4, 0.0]), exponent_limit=0.5
    )
    np.testing.assert_allclose(lam, [0.5, 0.5 * np.exp(-0.2), 0.5 * np.exp(0.5)])


def test_distance_error_is_eq_19():
    x = np.array([[0.0, 0, 0], [3.0, 0, 0], [0.0, 1, 0]])
    d = np.full((3, 3), 2.0)
    adj = np.array([[0, 1, 1], [1, 0, 0], [1, 0, 0]], dtype=bool)
    np.testing.assert_allclose(newton.distance_error(x, d, adj), [(1 + 1) / 2, 1.0, 1.0])


# ----------------------------------------------------------------- repulsion (eq 14-18)

REP = dict(gain=0.05, c_r=1.0, mu=2.0)


def test_repulsion_is_zero_beyond_the_safety_distance_and_continuous_at_it():
    eps = 1.0
    r = np.array([eps + 1e-9, eps, 2.0, 10.0])
    assert np.all(repulsion.repulsion_magnitude(r, eps, **REP) == 0.0)
    assert repulsion.repulsion_magnitude(eps - 1e-9, eps, **REP) == pytest.approx(0.0, abs=1e-8)
    inside = repulsion.repulsion_magnitude(np.linspace(0.05, eps - 1e-3, 50), eps, **REP)
    assert np.all(inside > 0) and np.all(np.diff(inside) < 0)  # grows as agents close in


def test_agent_repulsion_pushes_apart_and_ignores_agents_out_of_range():
    x = np.array([[0.0, 0, 0], [0.5, 0, 0], [5.0, 0, 0]])
    for newton_dir in (False, True):
        push = repulsion.agent_repulsion(x, 1.0, newton=newton_dir, **REP)
        assert push[0, 0] < 0 < push[1, 0]
        np.testing.assert_allclose(push[2], 0.0)


def test_prioritised_step_respects_the_limit_and_lets_repulsion_win():
    attraction = np.array([[1.0, 0, 0]])
    push = np.array([[-0.06, 0, 0]])
    step = repulsion.prioritised_step(attraction, push, 0.1)
    assert np.linalg.norm(step) <= 0.1 + 1e-12
    assert step[0, 0] <= 0.1 - 2 * 0.06 + 1e-12


def test_separate_restores_the_safety_distance_and_keeps_fixed_agents_fixed():
    x = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0.05, 0]])
    movable = np.array([False, True, True])
    out = repulsion.separate(x, 0.5, movable=movable)
    d = topology.pairwise_distances(out)
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 0.5 - 1e-6
    np.testing.assert_allclose(out[0], x[0])


def test_the_run_on_margin_is_each_vehicle_s_stopping_distance_towards_the_other():
    """Closed form: c delay + c^2 / (2 a) of each vehicle's speed towards the
    other, less the room; nothing for vehicles flying side by side or apart."""
    x = np.array([[0.0, 0, 1], [1.0, 0, 1], [0.0, 3.0, 1], [1.0, 3.0, 1]])
    v = np.array([[1.5, 0.3, 0], [-0.5, 0, 0], [0, 1.0, 0], [0, 1.0, 0]])
    g = topology.near_graph(x, 1.5)
    delay, a, room = 0.2, 8.0, 0.1
    out = repulsion.run_on_margin(g, x, v, delay, a, room)
    margin = {(i, j): m for i, j, m in zip(g.src, g.dst, out, strict=True)}
    head_on = (1.5 * delay + 1.5**2 / (2 * a)) + (0.5 * delay + 0.5**2 / (2 * a)) - room
    assert margin[0, 1] == pytest.approx(head_on) and margin[1, 0] == pytest.approx(head_on)
    assert margin[2, 3] == margin[3, 2] == 0.0  # side by side
    out = repulsion.run_on_margin(g, x, -v, delay, a, room)  # flying apart
    assert not np.any(out[(g.src < 2) & (g.dst < 2)])


def test_separate_keeps_the_margin_on_top_of_the_distance_for_the_pairs_that_need_it():
    x = np.array([[0.0, 0, 0], [0.6, 0, 0], [0.0, 2.0, 0], [0.6, 2.0, 0]])
    movable = np.ones(4, bool)

    def margin(g):
        return np.where((g.src < 2) & (g.dst < 2), 0.3, 0.0)  # the first pair only

    out = repulsion.separate(x, 0.5, movable=movable, margin=margin, margin_max=0.3)
    assert np.linalg.norm(out[1] - out[0]) >= 0.8 - 1e-6
    np.testing.assert_allclose(out[2:], x[2:])  # already apart: untouched
    np.testing.assert_allclose(out[:2].mean(axis=0), x[:2].mean(axis=0))  # half each


# ----------------------------------------------------------------- obstacles

BOX = ObstacleSet(
    np.array([[0.0, 0, 0]]), np.array([[1.0, 2.0, 3.0]]), np.zeros((0, 3)), np.zeros(0), np.zeros(0)
)
CYL = ObstacleSet(
    np.zeros((0, 3)), np.zeros((0, 3)), np.array([[0.0, 0, 1.0]]), np.array([0.5]), np.array([1.0])
)


def test_box_nearest_points_outside_and_inside():
    x = np.array([[3.0, 0, 0], [0.9, 0, 0], [2.0, 3.0, 0]])
    pts, dist = nearest_points(x, BOX)
    np.testing.assert_allclose(pts[:, 0], [[1.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]])
    np.testing.assert_allclose(dist[:, 0], [2.0, -0.1, np.sqrt(2.0)])


def test_cylinder_nearest_points_side_cap_and_inside():
    x = np.array([[2.0, 0, 1.0], [0.1, 0, 3.0], [0.0, 0.4, 1.0], [1.5, 0, 3.0]])
    pts, dist = nearest_points(x, CYL)
    np.testing.assert_allclose(
        pts[:, 0], [[0.5, 0, 1.0], [0.1, 0, 2.0], [0, 0.5, 1.0], [0.5, 0, 2.0]]
    )
    np.testing.assert_allclose(dist[:, 0], [1.5, 1.0, -0.1, np.sqrt(2.0)])


def test_signed_distances_are_nearest_points_distances_bit_for_bit():
    """The distance-only query runs the same operations: the same bits, for
    points outside, inside, on the axis and on a face of boxes and cylinders."""
    rng = np.random.default_rng(7)
    obstacles = ObstacleSet(
        box_center=rng.uniform(-2, 2, (3, 3)),
        box_half=rng.uniform(0.2, 1.0, (3, 3)),
        cyl_center=rng.uniform(-2, 2, (4, 3)),
        cyl_radius=rng.uniform(0.2, 0.8, 4),
        cyl_half_height=rng.uniform(0.5, 2.0, 4),
    )
    x = np.concatenate(
        [
            rng.uniform(-4, 4, (500, 3)),
            obstacles.cyl_center,  # on the axis, inside
            obstacles.box_center + obstacles.box_half * [1, 0, 0],  # on a face
        ]
    )
    _, want = nearest_points(x, obstacles)
    got = signed_distances(x, obstacles)
    assert (want < 0).any() and (want > 0).any()
    np.testing.assert_array_equal(got, want)
    for kinds in (obstacles, BOX, CYL, ObstacleSet.empty()):
        np.testing.assert_array_equal(signed_distances(x, kinds), nearest_points(x, kinds)[1])


def test_push_out_keeps_the_margin():
    x = np.array([[1.1, 0, 0], [0.5, 0.0, 0.0], [3.0, 0, 0]])
    out = push_out(x, BOX, 0.5, movable=np.ones(3, dtype=bool))
    _, dist = nearest_points(out, BOX)
    assert np.all(dist[:, 0] >= 0.5 - 1e-9)
    np.testing.assert_allclose(out[2], x[2])


# ----------------------------------------------------------------- leader


def test_switching_hands_the_target_over():
    old, new = np.array([1.0, 0, 0]), np.array([3.0, 1, 0])
    offset = leader.hand_over(np.zeros(3), old, new, relative=True)
    np.testing.assert_allclose(offset, new - old)  # same path, shifted to the new leader
    np.testing.assert_allclose(leader.hand_over(np.zeros(3), old, new, relative=False), 0.0)


def test_switch_schedule_and_successor():
    assert [k for k in range(31) if leader.switch_due(k, 10)] == [10, 20, 30]
    assert not any(leader.switch_due(k, 0) for k in range(50))
    rng = np.random.default_rng(0)
    active = np.array([True, True, False, True])
    picks = {leader.random_successor(rng, 0, active) for _ in range(100)}
    assert picks == {1, 3}


def test_reelection_picks_the_nearest_active_agent():
    x = np.array([[0.0, 0, 0], [5.0, 0, 0], [1.0, 0, 0], [0.5, 0, 0]])
    active = np.array([False, True, True, False])
    assert leader.reelect(x, 0, active) == 2


# ----------------------------------------------------------------- patterns, trajectories


@pytest.mark.parametrize("name", ["snake", "triangle", "square", "polygon", "v", "grid"])
@pytest.mark.parametrize("n", [2, 3, 4, 5, 9, 16, 50])
def test_patterns_have_the_spacing_between_nearest_slots(name, n):
    slots = pattern_offsets(name, n, 2.0)
    assert slots.shape == (n, 3)
    np.testing.assert_allclose(slots.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(slots[:, 2], 0.0)  # planar
    d = desired_distances(slots)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_allclose(d.min(axis=1), 2.0, rtol=1e-9)  # nearest neighbour at spacing


def test_paper_square_for_four_agents():
    d = desired_distances(pattern_offsets("square", 4, 2.0))
    assert sorted(np.round(d[np.triu_indices(4, 1)], 6)) == [2, 2, 2, 2, 2.828427, 2.828427]


@pytest.mark.parametrize("kind", ["linear", "sawtooth", "sinusoidal"])
def test_trajectories_start_and_end_on_the_path(kind):
    start, end = np.array([0.0, 0, 1]), np.array([10.0, 0, 1])
    kw = dict(start=start, end=end, speed=0.5, amplitude=1.5, period=5.0)
    np.testing.assert_allclose(trajectory_point(kind, 0.0, **kw), start, atol=1e-12)
    np.testing.assert_allclose(
        trajectory_point(kind, 20.0, **kw), end, atol=1e-12
    )  # 10 m at 0.5 m/s
    np.testing.assert_allclose(trajectory_point(kind, 99.0, **kw), end, atol=1e-12)
    t = np.linspace(0, 30, 301)
    pts = trajectory_point(kind, t, **kw)
    assert np.all(np.abs(pts[:, 1]) <= 1.5 + 1e-9)
    np.testing.assert_allclose(pts[:, 0], np.minimum(t * 0.5, 10.0))
    assert np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) < 0.1 * (0.5 + 2 * np.pi * 1.5 / 5))


def test_the_sawtooth_is_the_triangle_wave_of_arcsin_sin():
    """The sawtooth's lateral offset, written in closed form (machine-independent
    bits), is (2 / pi) arcsin(sin(2 pi t / period)) times the amplitude."""
    start, end = np.array([0.0, 0, 1]), np.array([10.0, 0, 1])
    t = np.linspace(0.0, 20.0, 4001)  # 10 m at 0.5 m/s: 4 periods of 5 s
    pts = trajectory_point(
        "sawtooth", t, start=start, end=end, speed=0.5, amplitude=1.5, period=5.0
    )
    want = 1.5 * (2.0 / np.pi) * np.arcsin(np.sin(2.0 * np.pi * t / 5.0))
    np.testing.assert_allclose(pts[:, 1], want, atol=1e-12)


def test_step_towards_is_bounded():
    p = step_towards(np.zeros(3), np.array([3.0, 4.0, 0.0]), 1.0)
    np.testing.assert_allclose(p, [0.6, 0.8, 0.0])
    np.testing.assert_allclose(step_towards(np.zeros(3), np.ones(3), 10.0), np.ones(3))


# ----------------------------------------------------------------- properties

positions = arrays(
    np.float64,
    st.tuples(st.integers(3, 8), st.just(3)),
    elements=st.floats(-6, 6, allow_nan=False, allow_subnormal=False),
)


def _distinct(x):
    d = topology.pairwise_distances(x)
    np.fill_diagonal(d, np.inf)
    return d.min() > 1e-3


@settings(max_examples=60, deadline=None)
@given(positions, st.randoms(use_true_random=False))
def test_laws_do_not_depend_on_the_order_of_agents(x, rnd):
    if not _distinct(x):
        return
    n = x.shape[0]
    perm = np.array(rnd.sample(range(n), n))
    slots = pattern_offsets("polygon", n, 2.0)
    d = desired_distances(slots)
    adj = topology.adjacency(x, 5.0)
    adj_p = topology.adjacency(x[perm], 5.0)
    np.testing.assert_array_equal(adj_p, adj[np.ix_(perm, perm)])
    lead = 0
    lead_p = int(np.flatnonzero(perm == lead)[0])
    target = x[lead] + 0.1
    a = consensus.formation_consensus_step(x, slots, adj, lead, target)
    b = consensus.formation_consensus_step(x[perm], slots[perm], adj_p, lead_p, target)
    np.testing.assert_allclose(b, a[perm], atol=1e-9)
    a = newton.attraction_step(x, d, adj, 0.5, 2.0)
    b = newton.attraction_step(x[perm], d[np.ix_(perm, perm)], adj_p, 0.5, 2.0)
    np.testing.assert_allclose(b, a[perm], atol=1e-9)
    a = repulsion.agent_repulsion(x, 1.0, **REP)
    b = repulsion.agent_repulsion(x[perm], 1.0, **REP)
    np.testing.assert_allclose(b, a[perm], atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(positions, positions, st.floats(0.01, 3.0))
def test_prioritised_step_never_exceeds_the_speed_bound(a, p, limit):
    n = min(a.shape[0], p.shape[0])
    step = repulsion.prioritised_step(a[:n], p[:n], limit)
    assert np.all(np.linalg.norm(step, axis=1) <= limit * (1 + 1e-12))


# ----------------------------------------------------------------- the whole planner step

from swarm_mj.planning.planner import Planner  # noqa: E402
from swarm_mj.scenario import from_dict  # noqa: E402


def _planner(x, offsets, leader_id, method, max_speed):
    raw = {
        "name": "p",
        "iterations": 10,
        "swarm": {
            "agents": len(x),
            "formation": "offsets",
            "offsets": offsets.tolist(),
            "comm_range": 5.0,
            "safety_distance": 0.3,
            "start": x.tolist(),
        },
        "leader": {"id": leader_id},
        "planner": {"method": method, "max_speed": max_speed},
    }
    return Planner(from_dict(raw), x, np.random.default_rng(0))


starts = arrays(
    np.float64,
    st.tuples(st.integers(3, 7), st.just(3)),
    elements=st.floats(0.5, 5.0, allow_nan=False, allow_subnormal=False),
)


@settings(max_examples=40, deadline=None)
@given(
    starts,
    st.randoms(use_true_random=False),
    st.sampled_from(["consensus", "paper"]),
    st.one_of(st.none(), st.floats(0.2, 3.0)),
)
def test_planner_step_is_order_independent_and_bounded(x, rnd, method, max_speed):
    n = x.shape[0]
    d = topology.pairwise_distances(x)
    np.fill_diagonal(d, np.inf)
    if d.min() < 0.35:
        return
    offsets = pattern_offsets("polygon", n, 1.0)
    perm = np.array(rnd.sample(range(n), n))
    a = _planner(x, offsets, 0, method, max_speed)
    b = _planner(x[perm], offsets[perm], int(np.flatnonzero(perm == 0)[0]), method, max_speed)
    xa, xb = x.copy(), x[perm].copy()
    for _ in range(5):
        na, nb = a.step(xa).positions, b.step(xb).positions
        if max_speed is not None:
            assert np.all(np.linalg.norm(na - xa, axis=1) <= max_speed * 0.1 * (1 + 1e-9))
        xa, xb = na, nb
        np.testing.assert_allclose(xb, xa[perm], atol=1e-7)
