"""Every built-in scenario flown by the physical model with each controller,
checked against the physical layer's acceptance criteria (see
swarm_mj/studies/flightcheck.py: no contacts, formation error after convergence below
0.05, sinusoid leader RMSE below 0.10 m, goals reached, at most 5% of samples
more than 0.15 m from the reference). Exits 1 if any run fails. Columns
beside the criteria: `clear`, the closest an agent came to an obstacle's
surface, and `gap`, the closest two agents came (centres, m).

    python scripts/physical_check.py                       # all scenarios, lqr and pid
    python scripts/physical_check.py --controllers pid --scenarios corridor --json
    python scripts/physical_check.py --set planner.step=1.0   # an override for every run
"""

from __future__ import annotations

import argparse
import json
import sys

from controllers import CONTROLLERS
from swarm_mj.scenario import ScenarioError, builtin_scenarios
from swarm_mj.studies.flightcheck import check


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default=",".join(builtin_scenarios()))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--seed", type=int, default=None, help="default: each scenario's own")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    controllers = [c for c in args.controllers.split(",") if c]
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad:
        print(f"error: {CONTROLLERS.unknown(bad[0], '--controllers')}")
        return 2
    rows = []
    header = (
        f"{'scenario':20s} {'ctrl':4s} {'status':8s} {'cont':>4s} {'form':>6s} {'leader':>6s} "
        f"{'track':>6s} {'far':>6s} {'goal':>5s} {'clear':>6s} {'gap':>6s} {'wall':>6s}  failed"
    )
    if not args.json:
        print(header)
    for scenario in [s for s in args.scenarios.split(",") if s]:
        for controller in controllers:
            try:
                row = check(scenario, controller, args.seed, overrides=args.set)
            except ScenarioError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            rows.append(row)
            if not args.json:
                print(
                    f"{scenario:20s} {controller:4s} {row['status']:8s} {row['contacts']:4d} "
                    f"{_fmt(row['formation_error_late'], '6.3f')} "
                    f"{_fmt(row['leader_tracking_rmse'], '6.3f')} {row['tracking_rmse']:6.3f} "
                    f"{row['far_from_reference_share']:6.1%} {_fmt(row['goal_reached'], '>5')} "
                    f"{_fmt(row['min_obstacle_clearance'], '6.3f')} "
                    f"{_fmt(row['min_interagent_distance'], '6.3f')} {row['wall_s']:5.1f}s  "
                    f"{','.join(row['failed']) or '-'}",
                    flush=True,
                )
    if args.json:
        print(json.dumps(rows, indent=1))
    return 1 if any(r["failed"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
