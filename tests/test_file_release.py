"""The single file's rules against deadlock (issue 16; docs/methods.md,
"Narrow passages"): the file starts at its head, a follower in it hears
forward, an agent cut off from the leader is led by the pattern, and a
blocked follower heads up the trail. Each rule is held on a study field it
was needed on, and the trail's geometry in closed form."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_mj
from swarm_mj.planning import methods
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
    ("blocked", "wall", 8, 10),  # a follower pressed against the wall
    ("cut off", "pillars", 8, 16),  # followers out of the leader's reach held by eq 2
    ("hears forward", "pillars", 8, 0),  # agents held by pillars held back the file
    ("leader starts", "pillars", 6, 36),  # files started and ended before the field
]


def _switched_off(rule: str, monkeypatch) -> None:
    if rule == "leader starts":  # any agent within range starts the file, as before
        monkeypatch.setattr(methods.Method, "_leader_near", lambda self, obs: True)
    elif rule == "hears forward":
        monkeypatch.setattr(methods.Method, "_file_links", lambda self, graph: graph)
    elif rule == "cut off":
        monkeypatch.setattr(methods.Method, "_cut_off", lambda self, graph: np.zeros(self.n, bool))
    else:  # every follower's way counts as clear while the pattern leads
        led = methods.Method._led_by_the_pattern

        def unblocked(self, x, wanted, slots, obs):
            with monkeypatch.context() as m:
                m.setattr(methods.Method, "_clear", lambda self, a, b, o: np.ones(len(a), bool))
                led(self, x, wanted, slots, obs)

        monkeypatch.setattr(methods.Method, "_led_by_the_pattern", unblocked)


@pytest.mark.parametrize(
    ("kind", "agents", "seed"),
    [("wall", 8, 10), ("pillars", 8, 16), ("pillars", 8, 0), ("maze", 8, 10), ("pillars", 6, 36)],
)
def test_a_file_gets_through_the_field_it_once_stalled_in(kind, agents, seed):
    m = _fly(kind, agents, seed)
    assert not _missed(m), _missed(m)


@pytest.mark.parametrize(("rule", "kind", "agents", "seed"), NEEDS)
def test_without_the_rule_the_file_stalls_there(rule, kind, agents, seed, monkeypatch):
    """The same field with one rule switched off stalls: the test above holds
    the rules, not the fields."""
    _switched_off(rule, monkeypatch)
    m = _fly(kind, agents, seed)
    assert m["status"] == "stalled" and _missed(m)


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


def test_in_the_file_a_follower_hears_only_those_ahead():
    # Leader 0; agent 3 let go to its slot; the file: 1 (1.5 m back), 2 (3 m).
    stub = _Stub(4, 0, np.array([np.nan, 1.5, 3.0, np.nan]))
    g = stub._file_links(_complete(4))
    hears = {a: set(g.dst[g.src == a].tolist()) for a in range(4)}
    assert hears[1] == {0, 3} and hears[2] == {0, 1, 3} and hears[3] == {0}


def test_cut_off_is_no_chain_of_links_to_the_leader():
    g = Graph.from_pairs(5, np.array([0, 2]), np.array([1, 3]))  # 0-1, 2-3, 4 alone
    np.testing.assert_array_equal(
        _Stub(5, 0, np.full(5, np.nan))._cut_off(g), [False, False, True, True, True]
    )


@pytest.mark.parametrize(("agents", "model"), [(8, "ideal"), (16, "ideal"), (8, "physical")])
def test_the_built_in_corridor_re_forms_past_its_gap_at_any_size(agents, model):
    """Issue 16's bar: the corridor (its spacing and gap kept) with 8 and 16
    agents reaches the goal and re-forms; before the file's rules both sizes
    stalled with the file still strung out behind the gap."""
    overrides = {"swarm.agents": agents, "iterations": 900}
    m = swarm_mj.simulate("corridor", model=model, overrides=overrides).metrics
    assert not _missed(m), _missed(m)
