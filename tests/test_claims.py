"""The paper's convergence claim (Fig. 2) over many random seeds, with random
leader switching on: below 20% formation error at iteration 20, below 1% at 50.
"""

import numpy as np
import pytest

import swarm_mj

SEEDS = range(100)


def _rates(formation: str, method: str) -> tuple[float, float, float]:
    ok20, ok50 = [], []
    for seed in SEEDS:
        r = swarm_mj.simulate(
            f"formation-{formation}",
            seed=seed,
            overrides={"iterations": 50, "planner.method": method},
        )
        assert r.scenario.leader.switch_every > 0  # the claim is with switching leaders
        err = np.asarray(r.metrics["formation_error"])
        ok20.append(err[20] < 0.20)
        ok50.append(err[50] < 0.01)
    both = np.logical_and(ok20, ok50)
    return float(np.mean(ok20)), float(np.mean(ok50)), float(np.mean(both))


@pytest.mark.parametrize("formation", ["square", "triangle", "snake"])
def test_consensus_method_meets_the_claim_on_95_percent_of_seeds(formation):
    at20, at50, both = _rates(formation, "consensus")
    assert both >= 0.95, (at20, at50, both)


# The paper method does not meet the claim (docs/methods.md): these
# floors hold it near its measured level (seeds 0-99: square 74%/70%, triangle
# 87%/95%, snake 78%/64% at iterations 20/50, from scripts/convergence_study.py)
# so that a change making it worse fails.
PAPER_FLOOR = {"square": (0.65, 0.60), "triangle": (0.80, 0.85), "snake": (0.70, 0.55)}


@pytest.mark.parametrize("formation", ["square", "triangle", "snake"])
def test_paper_method_holds_its_measured_rates(formation):
    at20, at50, _ = _rates(formation, "paper")
    floor20, floor50 = PAPER_FLOOR[formation]
    assert at20 >= floor20 and at50 >= floor50, (at20, at50)
