"""Scalability, which the paper's conclusion leaves open: how convergence,
collisions and tracking error change with swarm size (4 to 64 agents) and
communication range, for both formation methods.

Random starts keep the same density at every size: the start box's side
grows with sqrt(N) (2 m x sqrt(N) in x and y, 1 to 3 m up), so that a start
connected at 3 m can be drawn for 64 agents. The square formation is, for N
agents, a grid of ceil(sqrt(N)) columns 2 m apart. Three sweeps on Ray
(swarm_mj/studies/sweeps.py), each a folder with results.csv, summary.md and one
figure per swept parameter:

    OUT/formation/  formation-square, 150 iterations: convergence iteration and
                    collisions, every size x range x method, integrator model
    OUT/tracking/   tracking-sinusoidal: the formation error while the swarm
                    follows the leader (mean over the run), same grid
    OUT/physical/   tracking-sinusoidal with MuJoCo quadrotors (LQR): tracking
                    error against the reference and contacts, sizes 4, 16, 64
                    at the 8 m range, both methods
    OUT/README.md   the command and the three summaries' outcome tables

Interrupted, the same command finishes only what is missing.

    python scripts/scalability_study.py                      # about 10 min on 2 cores
    python scripts/scalability_study.py --seeds 0:100 --address auto   # on a cluster
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm_mj.scenario import ScenarioError  # noqa: E402
from swarm_mj.studies import sweeps  # noqa: E402

SIZES = (4, 8, 16, 32, 64)
RANGES = (3.0, 4.0, 6.0, 8.0)  # m; the grid's diagonal neighbours are 2.83 m apart
METHODS = ("consensus", "paper")
PHYSICAL_SIZES = (4, 16, 64)
PHYSICAL_RANGE = 8.0  # m, the built-in scenarios'
GRID = {
    "swarm.agents": list(SIZES),
    "swarm.comm_range": list(RANGES),
    "planner.method": list(METHODS),
}


def start_box(cell: dict) -> dict:
    """The same start density at every size: the box's side grows with sqrt(N)."""
    half = math.sqrt(cell["swarm.agents"])
    return {"swarm.start_box": [[-half, -half, 1.0], [half, half, 3.0]]}


# name: (scenario, model, grid, overrides, seeds argument)
STUDIES = {
    "formation": ("formation-square", "ideal", GRID, {"iterations": 150}, "seeds"),
    "tracking": ("tracking-sinusoidal", "ideal", GRID, {}, "seeds"),
    "physical": (
        "tracking-sinusoidal",
        "physical",
        {"swarm.agents": list(PHYSICAL_SIZES), "planner.method": list(METHODS)},
        {"swarm.comm_range": PHYSICAL_RANGE},
        "physical_seeds",
    ),
}


def readme(summaries: dict[str, str], command: str, wall: float) -> str:
    lines = [
        "# Scalability: swarm size and communication range, both formation methods",
        "",
        f"Command: `{command}` ({wall:.0f} s for the runs this invocation made).",
        "",
        "Random starts at one density for every size (start box 2 m x sqrt(N) wide, "
        "1-3 m up); the square is a grid of ceil(sqrt(N)) columns 2 m apart.",
        "",
    ]
    for name, text in summaries.items():
        begin = text.index("## Outcomes")
        end = text.find("\n## ", begin + 3)
        outcomes = text[begin : end if end >= 0 else None]
        lines += [
            f"## {name}: [{name}/summary.md]({name}/summary.md)",
            "",
            outcomes.replace("## Outcomes", "").strip(),
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0:20", help="ideal-model seeds (default: 0:20)")
    parser.add_argument("--physical-seeds", default="0:4", help="physical seeds (default: 0:4)")
    parser.add_argument("--out", type=Path, default=Path("results/scalability"))
    parser.add_argument("--address", help="a running Ray cluster (default: a local instance)")
    parser.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    parser.add_argument("--only", choices=STUDIES, action="append", help="run only these sweeps")
    args = parser.parse_args(argv)
    command = "python scripts/scalability_study.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    start = time.perf_counter()
    results = {}
    try:
        for name, (scenario, model, grid, overrides, seeds) in STUDIES.items():
            if args.only and name not in args.only:
                continue
            print(f"{name}: {scenario} ({model})", flush=True)
            results[name] = sweeps.sweep(
                scenario,
                seeds=getattr(args, seeds),
                grid=grid,
                model=model,
                overrides=overrides,
                derive=start_box,
                out=args.out / name,
                address=args.address,
                workers=args.workers,
                command=command,
            )
            print(f"  {sweeps.progress_note(results[name])}", flush=True)
    except sweeps.SweepInterrupted as stop:
        print(f"interrupted after {stop.done} of {stop.total} runs; run again to finish")
        return 130
    except ScenarioError as exc:
        print(f"scalability_study: error: {exc}", file=sys.stderr)
        return 2
    # Every sweep on disk, run now or by an earlier invocation (--only).
    summaries = {
        name: (args.out / name / "summary.md").read_text()
        for name in STUDIES
        if (args.out / name / "summary.md").is_file()
    }
    (args.out / "README.md").write_text(readme(summaries, command, time.perf_counter() - start))
    print(f"written to {args.out}/README.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
