"""Run the paper's experiments and write every result, figure and report.

    python scripts/demo.py --out results [--seeds 100]

For each built-in scenario: the ideal (integrator) model with the default
formation method, plus the paper's method on the formation scenarios; a 3-D
trajectory figure and a formation-error figure per run; the convergence claim
over many seeds; and `README.md`, an index linking everything. The output
folder is built aside and swapped in when complete.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import convergence_study  # noqa: E402

import swarm_mj  # noqa: E402
from swarm_mj.plots import plot_error_spread, plot_formation_error, plot_trajectories  # noqa: E402

FORMATIONS = ("square", "triangle", "snake")


def _row(name: str, r: swarm_mj.Result, folder: str) -> str:
    m = r.metrics
    error = "-" if m["formation_error"] is None else f"[error]({folder}/formation_error.png)"

    def f(v, fmt):
        return "-" if v is None else fmt.format(v)

    return (
        f"| [{name}]({folder}/) | {m['method']} | {f(m['formation_error_final'], '{:.2e}')} "
        f"| {f(m['convergence_iteration'], '{}')} | {m['min_interagent_distance']:.2f} "
        f"| {f(m['min_obstacle_clearance'], '{:.2f}')} | {m['goal_reached']} "
        f"| {m['leader_switches']} | [paths]({folder}/trajectories.png) | {error} |"
    )


def run_experiments(out: Path) -> list[str]:
    rows = []
    for name in swarm_mj.builtin_scenarios():
        methods = ("consensus", "paper") if name.startswith("formation-") else ("consensus",)
        curves = {}
        for method in methods:
            folder = name if method == "consensus" else f"{name}-paper"
            result = swarm_mj.simulate(name, overrides={"planner.method": method})
            result.save(out / folder)
            plot_trajectories(result, out / folder / "trajectories.png")
            if result.metrics["formation_error"] is not None:
                curves[method] = result.metrics["formation_error"]
                plot_formation_error(
                    {method: curves[method]},
                    out / folder / "formation_error.png",
                    title=f"{name} ({method})",
                )
            rows.append(_row(folder, result, folder))
            print(f"  {folder:<26} final error {result.metrics['formation_error_final']}")
        if len(curves) > 1:
            plot_formation_error(curves, out / f"{name}-methods.png", title=f"{name}: both methods")
    return rows


def run_claim(out: Path, seeds: int) -> list[str]:
    lines = [
        f"Seeds 0-{seeds - 1}, random leader switching on; claim: error < 20% at iteration 20 "
        "and < 1% at iteration 50.",
        "",
        "| method | formation | < 20% at 20 | < 1% at 50 | both | failing seeds (why) | spread |",
        "|---|---|---|---|---|---|---|",
    ]
    for method in ("consensus", "paper"):
        for formation in FORMATIONS:
            r = convergence_study.claim_rates(formation, method, range(seeds))
            errors = np.array(
                [
                    swarm_mj.simulate(
                        f"formation-{formation}",
                        seed=s,
                        overrides={"planner.method": method, "iterations": 80},
                    ).metrics["formation_error"]
                    for s in range(min(seeds, 50))
                ]
            )
            fig = f"claim-{formation}-{method}.png"
            plot_error_spread(
                errors, out / fig, title=f"{formation}, {method}: {len(errors)} seeds"
            )
            kinds = [f["kind"] for f in r["failures"]]
            why = ", ".join(f"{kinds.count(k)} {k}" for k in sorted(set(kinds))) or "-"
            lines.append(
                f"| {method} | {formation} | {r['below_0.20_at_20']:.0%} | "
                f"{r['below_0.01_at_50']:.0%} | {r['both']:.0%} | {why} | [figure]({fig}) |"
            )
            print(f"  claim {method:<9} {formation:<8} both {r['both']:.0%}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--seeds", type=int, default=100, help="seeds for the claim (default 100)")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    start = time.perf_counter()
    out = args.out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    build = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        print("experiments (ideal model):")
        rows = run_experiments(build)
        print(f"convergence claim over {args.seeds} seeds:")
        claim = run_claim(build, args.seeds)
        took = time.perf_counter() - start
        index = [
            "# swarm-mj results",
            "",
            "Written by `make demo` "
            f"(`python scripts/demo.py --out {args.out} --seeds {args.seeds}`)"
            f" in {took:.0f} s, swarm-mj {swarm_mj.__version__}.",
            "",
            "## The paper's experiments on the ideal (integrator) model",
            "",
            "| run | method | final error | converged at | min distance [m] "
            "| min clearance [m] | goal | leader switches | figure | figure |",
            "|---|---|---|---|---|---|---|---|---|---|",
            *rows,
            "",
            "Each folder holds `metrics.json`, `trajectory.npz` and its figures. "
            "`*-methods.png` compares the two formation methods on the same seed.",
            "",
            "## The convergence claim (paper Fig. 2)",
            "",
            *claim,
            "",
        ]
        (build / "README.md").write_text("\n".join(index))
        (build / "summary.json").write_text(json.dumps({"seconds": took}, indent=2))
        if out.exists():
            shutil.rmtree(out)
        build.rename(out)
    except BaseException:
        shutil.rmtree(build, ignore_errors=True)
        raise
    print(f"wrote {out}/README.md in {took:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
