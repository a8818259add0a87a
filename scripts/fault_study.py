"""The swarm under injected faults, against the same scenario without them.

    python scripts/fault_study.py [--controller lqr|pid|se3|both] [--workers N] [--out FILE.md]

Flies each case of CASES in the physical model (scenario seeds) and prints one
markdown table: status, formation error over the last quarter of the run,
leader and vehicle tracking RMSE, share of samples more than 0.15 m from the
reference, goal, the swarm's collisions, contacts of lost vehicles, and
whether the communication graph stayed jointly connected. The acceptance
criteria of `swarm_mj.studies.flightcheck` are listed as failed where a case misses one.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from controllers import CONTROLLERS

NOISE_AND_WIND = {
    "faults.position_noise": 0.02,
    "faults.wind.force": [0.03, 0.0, 0.0],
    "faults.wind.gust_std": 0.01,
}
CASES = [
    ("tracking-sinusoidal", "healthy", {}),
    ("tracking-sinusoidal", "2 cm position noise", {"faults.position_noise": 0.02}),
    ("tracking-sinusoidal", "0.03 N steady wind", {"faults.wind.force": [0.03, 0.0, 0.0]}),
    ("tracking-sinusoidal", "0.01 N gusts (2 s)", {"faults.wind.gust_std": 0.01}),
    ("tracking-sinusoidal", "noise + wind + gusts", NOISE_AND_WIND),
    ("tracking-sinusoidal", "20 ms measurement delay", {"faults.measurement_delay": 0.02}),
    ("tracking-sinusoidal", "leader lost at 150", {"faults.leader_loss_iteration": 150}),
    (
        "tracking-sinusoidal",
        "motor at 80% (agent 1)",
        {"faults.motor_degradation": {"agent": 1, "motor": 0, "factor": 0.8}},
    ),
    ("tracking-linear", "noise + wind + gusts", NOISE_AND_WIND),
    ("tracking-sawtooth", "noise + wind + gusts", NOISE_AND_WIND),
    ("corridor", "healthy", {}),
    ("corridor", "leader lost at 120 (in the file)", {"faults.leader_loss_iteration": 120}),
    ("corridor", "noise + wind + gusts", NOISE_AND_WIND),
    ("formation-square", "healthy", {}),
    ("formation-square", "30% link loss", {"faults.link_drop_probability": 0.3}),
    ("formation-square", "blackout of 30 at 20", {"faults.blackout": {"start": 20, "length": 30}}),
]


def run_case(case: tuple, controller: str) -> dict:
    from swarm_mj.sim.simulate import simulate
    from swarm_mj.studies.flightcheck import evaluate, flown_iterations

    scenario, label, faults = case
    m = simulate(
        scenario,
        model="physical",
        controller=controller,
        overrides={**flown_iterations(scenario), **faults},
    ).metrics
    return {
        **evaluate(m),
        "case": label,
        "lost_vehicle_contacts": m["collisions"]["lost_vehicle"],
        "jointly_connected": m["communication"]["jointly_connected"],
    }


def table(rows: list[dict]) -> str:
    from swarm_mj.studies.compare import cell

    lines = [
        "| scenario | fault | controller | status | form. err. late | leader RMSE [m] "
        "| tracking RMSE [m] | > 0.15 m | goal | collisions | lost-vehicle contacts "
        "| jointly connected | failed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['case']} | {r['controller']} | {r['status']} "
            f"| {cell(r['formation_error_late'], '.3f')} "
            f"| {cell(r['leader_tracking_rmse'], '.3f')} | {r['tracking_rmse']:.3f} "
            f"| {r['far_from_reference_share']:.1%} | {cell(r['goal_reached'], '')} "
            f"| {r['contacts']} | {r['lost_vehicle_contacts']} "
            f"| {cell(r['jointly_connected'], '')} | {', '.join(r['failed']) or '-'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--controller", choices=(*CONTROLLERS, "both"), default="both")
    parser.add_argument("--workers", type=int, default=0, help="default: one per core")
    parser.add_argument("--out", type=Path, help="also write the table to this file")
    args = parser.parse_args(argv)
    controllers = tuple(CONTROLLERS) if args.controller == "both" else (args.controller,)
    jobs = [(case, c) for case in CASES for c in controllers]
    workers = args.workers or multiprocessing.cpu_count()
    start = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(run_case, case, c) for case, c in jobs]
        rows = []
        for i, future in enumerate(futures, 1):
            rows.append(future.result())
            print(f"\r{i}/{len(jobs)} runs", end="", file=sys.stderr, flush=True)
    print(f"\r{len(jobs)} runs in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    text = table(rows)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
