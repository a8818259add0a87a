"""The single file's rules against deadlock (issue 16; docs/methods.md,
"Narrow passages"): the file starts at its head, a follower in it hears the
file ahead and not the let-go, an agent cut off (as messages flow) from the
leader is led by the pattern, an agent let go flies straight to its slot
and stays let go, a blocked follower heads up the trail, an agent leaves the
file only by a way out of obstacle repulsion, and the lead goes only to
agents whose pattern fits at the goal. Each rule is held on a study field it
was needed on, and the geometry in closed form."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_mj
from swarm_mj.planning import leader, methods
from swarm_mj.planning.obstacles import ObstacleSet
from swarm_mj.planning.planner import Planner
from swarm_mj.planning.topology import Graph
from swarm_mj.sim.simulate import simulate
from swarm_mj.studies import obstacle_study as study
from swarm_mj.studies import sweeps


def _fly(kind: str, agents: int, seed: int):
    return simulate(study.build(kind, agents, seed), "ideal").metrics


def _missed(m) -> list[str]:
    """What the run missed of the study's bar (`obstacle_study.failed_criteria`)."""
    return study.failed_criteria(sweeps.row_from_metrics(m))


# Study fields (ideal) each rule was needed on: the run stalls with the rule
# switched off (docs/methods.md, "Narrow passages").
NEEDS = [
    ("cut off", "pillars", 8, 16),  # followers out of the leader's reach held by eq 2
    ("hears forward", "pillars", 16, 2),  # agents held by pillars held back the file
    ("leader starts", "pillars", 6, 1),  # files started and ended before the field
    # the file heard the let-go's offsets from their slots at the goal, tens of
    # metres, and flew back down the trail (N = 16)
    ("not the let-go", "pillars", 16, 0),
    # let-go agents whose ways only kept the safety distance met in the
    # wall's opening and held each other there
    ("out of repulsion", "wall", 16, 11),
    # an agent let go was pushed off its way by a pillar's repulsion, went
    # back in the file, behind an agent already in its slot, and stayed there
    ("let go for good", "pillars", 6, 18),
    # let go for good but flying by consensus, those far behind their slots
    # drew the others back into the field
    ("let-go by consensus", "pillars", 16, 19),
]


def _switched_off(rule: str, monkeypatch) -> None:
    if rule == "leader starts":  # any agent within range starts the file, as before
        monkeypatch.setattr(methods.Method, "_leader_near", lambda self, obs: True)
    elif rule == "hears forward":
        monkeypatch.setattr(methods.Method, "_file_links", lambda self, graph: graph)
    elif rule == "out of repulsion":  # a way to the slot is clear at the safety distance
        monkeypatch.setattr(methods.Method, "_ways_clear", _ways_keep_the_safety_distance)
    elif rule == "not the let-go":  # a follower in the file hears all ahead, let-go too
        monkeypatch.setattr(methods.Method, "_file_links", _hears_all_ahead)
    elif rule == "let go for good":  # let go only while its way counts as clear, as before
        update = methods.Method._update_pattern

        def forgetful(self, x, target, obs):
            self.let_go[:] = False
            return update(self, x, target, obs)

        monkeypatch.setattr(methods.Method, "_update_pattern", forgetful)
    elif rule == "let-go by consensus":  # the let-go agree on their offsets, as before
        led = methods.Method._led_by_the_pattern

        def by_consensus(self, x, wanted, slots, graph, obs):
            agreed = wanted.copy()
            led(self, x, wanted, slots, graph, obs)
            heard = np.isnan(self.file_arc) & ~self._cut_off(graph)  # the leader's own is reset
            wanted[heard] = agreed[heard]

        monkeypatch.setattr(methods.Method, "_led_by_the_pattern", by_consensus)
    elif rule == "cut off":
        monkeypatch.setattr(methods.Method, "_cut_off", lambda self, graph: np.zeros(self.n, bool))
    else:  # every follower's way counts as clear while the pattern leads
        led = methods.Method._led_by_the_pattern

        def unblocked(self, x, wanted, slots, graph, obs):
            with monkeypatch.context() as m:
                m.setattr(
                    methods.Method, "_clear", lambda self, a, b, o, margin: np.ones(len(a), bool)
                )
                led(self, x, wanted, slots, graph, obs)

        monkeypatch.setattr(methods.Method, "_led_by_the_pattern", unblocked)


def _ways_keep_the_safety_distance(self, x, target, obs):
    slots = self._pattern_on(target, obs)
    return self._clear(x, slots, obs.obstacles, self.scenario.swarm.safety_distance)


def _hears_all_ahead(self, graph):
    rank = np.where(np.isnan(self.file_arc), 0.5, self.file_arc + 1.0)
    rank[self.leader] = 0.0
    return graph.subgraph(rank[graph.dst] <= rank[graph.src])


# Every field of NEEDS passes with all the rules (else the test of NEEDS,
# that it misses the bar without its rule, would hold for a field that always
# fails), and so do these, which once stalled.
@pytest.mark.parametrize(
    ("kind", "agents", "seed"),
    [("wall", 8, 10), ("pillars", 8, 0), ("maze", 8, 10), ("wall", 16, 4)]
    + [need[1:] for need in NEEDS],
)
def test_a_file_gets_through_the_field_it_once_stalled_in(kind, agents, seed):
    m = _fly(kind, agents, seed)
    assert not _missed(m), _missed(m)


@pytest.mark.parametrize(("kind", "seed"), [("maze", 6), ("maze", 21)])
def test_a_blocked_follower_up_the_trail_brings_the_swarm_in_sooner(kind, seed, monkeypatch):
    """Blocked, up the trail: no study field fails without it any more (N = 8
    and 16, seeds 0-24), but without it the swarm arrives later on 27 of
    those 150 (up to 57 iterations) and earlier on 3 (up to 3); here
    (N = 16) 57 and 51 iterations later (670 and 614 with it)."""
    with_it = simulate(study.build(kind, 16, seed), "ideal")
    _switched_off("blocked", monkeypatch)
    without = simulate(study.build(kind, 16, seed), "ideal")
    tol = with_it.scenario.mission.tolerance
    arrived = [study.goal_iteration(r, tol) for r in (with_it, without)]
    assert not _missed(with_it.metrics) and arrived[0] is not None
    assert arrived[1] is None or arrived[1] - arrived[0] >= 40, arrived


@pytest.mark.parametrize(("rule", "kind", "agents", "seed"), NEEDS)
def test_without_the_rule_the_file_stalls_there(rule, kind, agents, seed, monkeypatch):
    """The same field with one rule switched off misses the bar (stalls, or
    ends short of the goal or out of formation): the test above holds the
    rules, not the fields."""
    _switched_off(rule, monkeypatch)
    m = _fly(kind, agents, seed)
    assert _missed(m)


def test_arc_on_trail_inverts_along_trail():
    """A point placed at arc s back along the trail (and past its oldest point,
    straight on along -heading) projects back to s."""
    trail = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [2, 2, 0]], float)
    heading = np.array([1.0, 0, 0])
    arcs = np.array([0.0, 0.3, 1.0, 1.7, 2.0, 3.5, 4.0, 6.25])
    points = methods._along_trail(trail, arcs, heading)
    np.testing.assert_allclose(points[-1], [-2.25, 0, 0])
    np.testing.assert_allclose(methods._arc_on_trail(trail, points, heading), arcs, atol=1e-12)
    # Off the trail: the arc of the nearest trail point.
    off = points + np.array([0.0, 0.0, 0.2])
    np.testing.assert_allclose(methods._arc_on_trail(trail, off, heading), arcs, atol=1e-12)


class _Leading:
    """The state `_start_file` reads, without a scenario."""

    _start_file = methods.Method._start_file
    _file_heading = methods.Method._file_heading

    def __init__(self, n: int, leader: int, heading):
        self.n, self.leader, self.heading = n, leader, np.asarray(heading, float)
        self.active = np.ones(n, bool)


def test_the_file_lines_up_the_way_the_swarm_came():
    """The swarm moving +x, its leader at the origin turning up and left where
    its route bends (heading (-1, 2)), the followers behind it: the file runs
    from the leader back through their centroid (-3, -2/3), not down the
    leader's heading into (1, -2), and ranks them by how far back along that
    line they are."""
    x = np.array([[0.0, 0, 1], [-4, -1, 1], [-2, -1, 1], [-3, 0, 1]])
    v = np.tile([1.0, 0, 0], (4, 1))
    lead = _Leading(4, 0, np.array([-1.0, 2, 0]) / np.sqrt(5))
    lead._start_file(x, v)
    way_back = np.array([-3.0, -2 / 3, 0]) / np.hypot(3.0, 2 / 3)
    np.testing.assert_allclose(lead.file_heading, -way_back, atol=1e-15)
    np.testing.assert_array_equal(lead.file_order, [0, 2, 3, 1])  # 2.17, 2.93, 4.12 m back
    # Past the trail's start (the leader's place), the slots lie on that line.
    slots = methods._along_trail(np.array(lead.trail), np.array([1.5, 3.0]), lead.file_heading)
    np.testing.assert_allclose(slots, x[0] + np.outer([1.5, 3.0], way_back), atol=1e-12)
    # A swarm ahead of its leader as it moves (a hand-over to an agent at the
    # back) turns back behind it, along its heading; so does one at rest
    # with its followers ahead along the heading.
    ahead = np.array([[0.0, 0, 1], [2, 1, 1], [3, -1, 1], [-1, 0, 1]])
    for moving in (v, np.zeros((4, 3))):
        lead = _Leading(4, 0, [1.0, 0, 0])
        lead._start_file(ahead, moving)
        np.testing.assert_array_equal(lead.file_heading, [1.0, 0, 0])
        np.testing.assert_array_equal(lead.file_order, [0, 2, 1, 3])


def test_the_maze_run_that_once_stalled_behind_a_box_arrives():
    """Maze, N = 8, seed 5, PID (the one physical failure of the study's
    seeds 0-19 before): lined up along the leader's heading where its route
    turned, the file's tail slots lay across a box; the last two agents were
    drawn into a pocket behind it, cut off, and the run stalled 4 m short of
    the goal. Lined up the way the swarm came, it arrives and re-forms.
    (Since the PID feeds the reference's jerk forward, none of the PID's maze
    runs at N = 8, seeds 0-19, nor the ideal model's, seeds 0-59, stalls with
    the rule switched off, so no run here shows it missing; the test above
    holds where it lines the file up.)"""
    job = study.Job("maze", 8, "pid", 5)
    assert not study.failed_criteria(study.run_job(job))


def test_the_study_s_one_stall_re_forms_now_and_stalls_without_the_let_go_rules(monkeypatch):
    """Pillars, N = 16, seed 32, LQR (the one stall of the 1800-run study
    before the two let-go rules): the leader parked on the goal, agents let
    go while their ways counted as clear flew by consensus with each other,
    went back in the file when it took them off those ways, the file's ranks
    changed from one iteration to the next, and the file churned at the goal
    until the run stalled. With the rules (either would do here) the swarm
    re-forms at the goal."""
    job = study.Job("pillars", 16, "lqr", 32)
    assert not study.failed_criteria(study.run_job(job))
    _switched_off("let go for good", monkeypatch)
    _switched_off("let-go by consensus", monkeypatch)
    row = study.run_job(job)
    assert row["status"] == "stalled", row["status"]


class _Stub:
    """The state `_file_links` and `_cut_off` read, without a scenario."""

    _file_links = methods.Method._file_links
    _cut_off = methods.Method._cut_off

    def __init__(self, n: int, leader: int, file_arc: np.ndarray):
        self.n, self.leader, self.file_arc = n, leader, file_arc
        self.active = np.ones(n, bool)


def _complete(n: int) -> Graph:
    i, j = np.triu_indices(n, 1)
    return Graph.from_pairs(n, i, j)


def test_in_the_file_a_follower_hears_only_the_file_ahead():
    # Leader 0; agents 3 and 4 let go to their slots; the file: 1 (1.5 m back), 2 (3 m).
    stub = _Stub(5, 0, np.array([np.nan, 1.5, 3.0, np.nan, np.nan]))
    g = stub._file_links(_complete(5))
    hears = {a: set(g.dst[g.src == a].tolist()) for a in range(5)}
    assert hears == {0: set(), 1: {0}, 2: {0, 1}, 3: {0, 4}, 4: {0, 3}}


def test_cut_off_is_no_chain_of_links_to_the_leader():
    g = Graph.from_pairs(5, np.array([0, 2]), np.array([1, 3]))  # 0-1, 2-3, 4 alone
    np.testing.assert_array_equal(
        _Stub(5, 0, np.full(5, np.nan))._cut_off(g), [False, False, True, True, True]
    )


def test_cut_off_follows_who_hears_whom():
    """A chain counts only the way messages flow: 3 speaks to 0 and 2 hears 3,
    but 3 hears no one (an agent hears its edges' dst)."""
    g = Graph(4, np.array([0, 1, 2]), np.array([3, 0, 3]))  # 0 and 2 hear 3, 1 hears 0
    np.testing.assert_array_equal(
        _Stub(4, 0, np.full(4, np.nan))._cut_off(g), [False, False, True, True]
    )
    # The file's links, end to end: 2 (6 m back) hears only 1 (3 m), out of the leader's range.
    stub = _Stub(3, 0, np.array([np.nan, 3.0, 6.0]))
    np.testing.assert_array_equal(
        stub._cut_off(stub._file_links(Graph.from_pairs(3, np.array([1]), np.array([2])))),
        [False, True, True],
    )


@pytest.mark.parametrize(("agents", "model"), [(8, "ideal"), (16, "ideal"), (8, "physical")])
def test_the_built_in_corridor_re_forms_past_its_gap_at_any_size(agents, model):
    """Issue 16's bar: the corridor (its spacing and gap kept) with 8 and 16
    agents reaches the goal and re-forms; before the file's rules both sizes
    stalled with the file still strung out behind the gap."""
    overrides = {"swarm.agents": agents, "iterations": 900}
    m = swarm_mj.simulate("corridor", model=model, overrides=overrides).metrics
    assert not _missed(m), _missed(m)


# --- the lead at the goal (planning/leader.py `fitting`) -----------------------


def test_a_pattern_fits_at_the_goal_where_every_slot_clears_the_obstacles():
    """A row of three slots 1 m apart, goal at the origin, a 1 m box whose face
    is at x = -2.5: with agent 2's slot on the goal the row reaches x = -2,
    0.5 m from the face; with agent 1's, x = -1 (1.5 m); agent 0's, x = 0."""
    slots = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    box = ObstacleSet(
        np.array([[-3.0, 0, 0]]), np.full((1, 3), 0.5), np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    )
    goal = np.zeros(3)
    np.testing.assert_array_equal(leader.fitting(goal, slots, box, 0.8), [True, True, False])
    np.testing.assert_array_equal(leader.fitting(goal, slots, box, 1.6), [True, False, False])
    # Blocks of candidates give the same answer as one.
    many = np.c_[np.arange(40.0), np.zeros((40, 2))]
    whole = leader.fitting(goal, many, box, 0.8)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(leader, "_FIT_POINTS", 100)
        np.testing.assert_array_equal(leader.fitting(goal, many, box, 0.8), whole)
    np.testing.assert_array_equal(np.flatnonzero(whole), [0, 1])  # the rest reach the box


def test_the_lead_goes_only_to_agents_whose_pattern_fits_at_the_goal():
    """Pillars, N = 16, seed 1: agents 3, 7, 11 and 15 (the pattern's far
    column) put it over a pillar from the goal. The designated leader then
    hands over at once (with a warning), and the random switches never draw
    them."""
    sc = study.build("pillars", 16, 1)
    fits = Planner(sc, np.zeros((sc.agents, 3)), np.random.default_rng(0)).may_lead
    assert fits.sum() == 12 and not fits[15]
    r = simulate(study.build("pillars", 16, 1, ["leader.id=15"]), "ideal")
    assert set(np.unique(r.trajectory["leader"])) <= set(np.flatnonzero(fits))
    assert r.metrics["leader_switches"] > 0
    assert any(w.startswith("leader.id: with agent 15's slot") for w in r.metrics["warnings"])
    assert not _missed(r.metrics), _missed(r.metrics)


def test_with_any_leader_drawn_the_file_stalls_at_the_goal(monkeypatch):
    """The same field with every agent allowed to lead: a leader of the far
    column parks at the goal, its pattern over a pillar, and the file never
    releases."""
    monkeypatch.setattr(Planner, "_fitting_leaders", lambda self: np.ones(self.n, bool))
    m = _fly("pillars", 16, 1)
    assert m["status"] == "stalled" and _missed(m)
