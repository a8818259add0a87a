"""The examples in examples/ run and do what they say."""

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import swarm_mj

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture
def examples_importable(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


# Seeds 4 and 9 are those on which, in the ideal model, two followers side by
# side at the gap's mouth once held each other against the walls for good
# (before the right of way of examples/flocking.py's lattice term).
@pytest.mark.parametrize(
    "model, seed", [("ideal", 0), ("ideal", 4), ("ideal", 9), ("ideal", 11), ("physical", 1),
                    ("physical", 4), ("physical", 9)],
)  # fmt: skip
def test_olfati_saber_flocking_flies_the_corridor(examples_importable, model, seed):
    """examples/flocking.py as a user planner (`flocking:OlfatiSaber`) through
    the built-in corridor's 1.6 m gap, in both models: the leader reaches the
    goal, the flock arrives with it, nothing touches, and no two vehicles come
    within the safety distance."""
    r = swarm_mj.simulate(
        "corridor", model, seed=seed, overrides={"planner.method": "flocking:OlfatiSaber"}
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


def test_followers_side_by_side_give_way_by_rank(examples_importable):
    """The right of way breaks the symmetric tie of two followers closer than
    the lattice spacing, mirror images about the leader's path: the one behind
    (by rank) takes the whole push apart, YIELD times its share of the paper's
    reciprocal term (Olfati-Saber 2006, eq 59), and the one ahead none."""
    import flocking

    q = np.array([[0.0, 0.0, 2.0], [-3.0, -0.7, 2.0], [-3.0, 0.7, 2.0], [-6.0, 0.0, 2.0]])
    planner = flocking.OlfatiSaber(swarm_mj.load_scenario("corridor"), q, np.random.default_rng(0))
    eps, v, obs = planner.p["eps"], np.zeros_like(q), SimpleNamespace(links=np.array([[1, 2]]))
    z = q[2] - q[1]
    phi = planner.phi_alpha(flocking.sigma_norm(z, eps))
    assert phi < 0.0  # closer than d: the lattice pushes them apart
    # The paper's reciprocal push on agent 2, away from agent 1 (+y).
    reciprocal = -planner.p["c1_alpha"] * phi * flocking.sigma_grad(z, eps)
    for rank, behind, ahead in (([0, 1, 2, 3], 2, 1), ([0, 2, 1, 3], 1, 2)):
        planner.rank = np.array(rank)
        u = planner.alpha(q, v, obs)
        assert u[ahead] == pytest.approx(np.zeros(3), abs=1e-12)
        sign = 1.0 if behind == 2 else -1.0
        assert u[behind] == pytest.approx(sign * flocking.YIELD * reciprocal)


def test_the_flocking_example_main_prints_its_metrics(capsys):
    sys.path.insert(0, str(EXAMPLES))
    try:
        import flocking

        m = flocking.main()
    finally:
        sys.path.remove(str(EXAMPLES))
    out = capsys.readouterr().out
    assert "goal_reached" in out and m["goal_reached"] is True


def test_the_rl_example_learns_and_flies_its_policy_in_both_models(examples_importable, tmp_path):
    """examples/rl_formation.py, shortened: the cross-entropy method improves
    its policy in the ideal model, which is then flown in both models beside
    the built-in consensus method (the report and the figure of docs/rl.md)."""
    import json

    import rl_formation

    args = ["--generations", "4", "--population", "8", "--eval-seeds", "1", "--out", str(tmp_path)]
    assert rl_formation.main(args) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert (tmp_path / "learning_curve.png").stat().st_size > 10_000
    curve = np.array(report["curve"])  # (generations, [mean, elite])
    assert curve.shape == (4, 2) and np.all(curve[:, 1] >= curve[:, 0])
    assert curve[-1, 0] > curve[0, 0]  # the population improves on the zero policy's neighbourhood
    for model in ("ideal", "physical"):
        s = report["summary"][model]
        assert np.isfinite(s["return"]) and s["consensus_formation_error_final"] < 0.05
    gap = report["summary"]["physical"]["formation_error_final"]
    assert report["ideal_physical_gap"] == gap - report["summary"]["ideal"]["formation_error_final"]
