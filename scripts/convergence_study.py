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


def classify(formation: str, method: str, seed: int, overrides: list[str]) -> dict:
    """Why a seed misses the claim: run it to 300 iterations and look at the tail.

    slow: below 1% by iteration 300, just late; disconnected: the graph was split
    for most of the run (the paper assumes it is not); local minimum: stalled
    (mean step over the last 50 iterations under 1 mm) above 1%; chatter: still
    moving but not converging. `singular` is the share of neighbour pairs in the first
    50 iterations whose Newton step met a singular pivot.
    """
    sets = [f"planner.method={method}", "iterations=300", *overrides]
    result = swarm_mj.simulate(f"formation-{formation}", seed=seed, overrides=sets)
    err = np.asarray(result.metrics["formation_error"])
    pos = result.trajectory["positions"]
    tail_step = float(np.linalg.norm(np.diff(pos[-51:], axis=0), axis=2).mean())
    split = int(np.count_nonzero(~result.trajectory["connected"]))
    if err[-1] < 0.01:
        kind = "slow"
    elif split > len(err) // 2:
        kind = "disconnected"
    elif tail_step < 1e-3:
        kind = "local minimum"
    else:
        kind = "chatter"
    return {"kind": kind, "error_300": float(err[-1]), "singular": _singular_share(result)}


def _singular_share(result) -> float:
    from swarm_mj.planning.formations import desired_distances
    from swarm_mj.planning.newton import SINGULAR_TOL, target_points
    from swarm_mj.planning.topology import adjacency

    s = result.scenario
    unit = s.planner.potential_unit or s.swarm.spacing
    desired = desired_distances(result.trajectory["slots"])
    hits = pairs = 0
    for x in result.trajectory["positions"][:50]:
        adj = adjacency(x, s.swarm.comm_range)
        y = (x[:, None, :] - target_points(x, desired)) / unit
        singular = (np.abs(y[..., 1] + 1) < SINGULAR_TOL) | (np.abs(y[..., 2] + 1) < SINGULAR_TOL)
        hits += int((singular & adj).sum())
        pairs += int(adj.sum())
    return hits / max(pairs, 1)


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
            failures.append(
                {
                    "seed": seed,
                    "error_20": float(err[20]),
                    "error_50": float(err[50]),
                    **classify(formation, method, seed, overrides or []),
                }
            )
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
        f"  {'slow':>5} {'split':>5} {'minimum':>7} {'chatter':>7} {'singular':>8}"
    )
    for r in rows:
        kinds = [f["kind"] for f in r["failures"]]
        singular = np.mean([f["singular"] for f in r["failures"]]) if kinds else 0.0
        print(
            f"{r['method']:<10} {r['formation']:<9} {r['below_0.20_at_20']:>9.0%} "
            f"{r['below_0.01_at_50']:>9.0%} {r['both']:>7.0%}  {kinds.count('slow'):>5} "
            f"{kinds.count('disconnected'):>5} "
            f"{kinds.count('local minimum'):>7} {kinds.count('chatter'):>7} {singular:>8.1%}"
        )
    print("\nslow / split / minimum / chatter: failing seeds that reach 1% by iteration 300,")
    print("lose connectivity, stall above 1%, or keep moving without converging; singular: share")
    print(
        "of their neighbour pairs whose Newton step met a singular Jacobian (first 50 iterations)."
    )
    for r in rows:
        if r["failures"]:
            listed = ", ".join(f"{f['seed']}:{f['kind'].split()[-1]}" for f in r["failures"][:10])
            more = "" if len(r["failures"]) <= 10 else f" (+{len(r['failures']) - 10} more)"
            print(f"  {r['method']} {r['formation']}: {listed}{more}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
