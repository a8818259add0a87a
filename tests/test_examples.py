"""The examples in examples/ run and do what they say."""

import sys
from pathlib import Path

import pytest

import swarm_mj

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture
def examples_importable(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


@pytest.mark.parametrize("seed", [0, 1])
def test_olfati_saber_flocking_flies_the_corridor_in_the_physical_model(examples_importable, seed):
    """examples/flocking.py as a user planner (`flocking:OlfatiSaber`) through
    the built-in corridor's 1.6 m gap: the leader reaches the goal, the flock
    arrives with it, nothing touches, and no two vehicles come within the
    safety distance."""
    r = swarm_mj.simulate(
        "corridor", "physical", seed=seed, overrides={"planner.method": "flocking:OlfatiSaber"}
    )
    m = r.metrics
    assert m["status"] == "ok" and m["method"] == "flocking:OlfatiSaber"
    assert m["goal_reached"], (m["leader_goal_error"], m["swarm_spread"])
    c = m["collisions"]
    assert c["agent_agent"] == c["agent_obstacle"] == c["ground"] == 0
    assert m["min_interagent_distance"] >= r.scenario.swarm.safety_distance
    # It went through the gap (x in [-1, 1], |y| < 0.8), not round the walls.
    x = r.trajectory["positions"]
    in_gap = (abs(x[..., 0]) < 1.0) & (abs(x[..., 1]) < 0.8)
    assert in_gap.any(axis=0).all()


def test_the_flocking_example_main_prints_its_metrics(capsys):
    sys.path.insert(0, str(EXAMPLES))
    try:
        import flocking

        m = flocking.main()
    finally:
        sys.path.remove(str(EXAMPLES))
    out = capsys.readouterr().out
    assert "goal_reached" in out and m["goal_reached"] is True
