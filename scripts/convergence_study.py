"""The paper's formation claim (Fig. 2) over many random seeds, for both methods.

Claim: the mean formation error is below 20% after 20 iterations and zero
(here: below 1%) after 50. For each formation and method this prints the share
of seeds meeting each half of the claim and lists the seeds that fail.

    python scripts/convergence_study.py --seeds 200
    python scripts/convergence_study.py --method paper --set planner.adaptive=true
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

import swarm_mj
from swarm_mj.scenario import ScenarioError

FORMATIONS = ("square", "triangle", "snake")


def claim_rates(
    formation: str, method: str, seeds: range, overrides: list[str] | None = None
) -> dict:
    """Share of seeds meeting the claim, and the failing seeds with their errors."""
    at20, at50, failures = [], [], []
    for seed in seeds:
        sets = [f"planner.method={method}", "iterations=50", *(overrides or [])]
        result = swarm_mj.simulate(f"formation-{formation}", seed=seed, overrides=sets)
        err = np.asarray(result.metrics["formation_error"])
        ok20, ok50 = bool(err[20] < 0.20), bool(err[50] < 0.01)
        at20.append(ok20)
        at50.append(ok50)
        if not (ok20 and ok50):
            failures.append({"seed": seed, "error_20": float(err[20]), "error_50": float(err[50])})
    return {
        "formation": formation,
        "method": method,
        "seeds": len(seeds),
        "below_0.20_at_20": float(np.mean(at20)),
        "below_0.01_at_50": float(np.mean(at50)),
        "both": float(np.mean(np.logical_and(at20, at50))),
        "failures": failures,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100, help="seeds 0..N-1 (default 100)")
    parser.add_argument("--method", choices=("consensus", "paper", "both"), default="both")
    parser.add_argument("--formation", choices=(*FORMATIONS, "all"), default="all")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--json", action="store_true", help="print the rates as JSON")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    methods = ("consensus", "paper") if args.method == "both" else (args.method,)
    formations = FORMATIONS if args.formation == "all" else (args.formation,)
    try:
        rows = [claim_rates(f, m, range(args.seeds), args.set) for m in methods for f in formations]
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(
        f"{'method':<10} {'formation':<9} {'<0.20@20':>9} {'<0.01@50':>9} {'both':>7}"
        "  failing seeds"
    )
    for r in rows:
        seeds = ", ".join(str(f["seed"]) for f in r["failures"][:12])
        more = "" if len(r["failures"]) <= 12 else f" (+{len(r['failures']) - 12})"
        print(
            f"{r['method']:<10} {r['formation']:<9} {r['below_0.20_at_20']:>9.0%} "
            f"{r['below_0.01_at_50']:>9.0%} {r['both']:>7.0%}  {seeds}{more}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
