"""Scalability, which the paper's conclusion leaves open: how convergence,
collisions and tracking error change with swarm size (4 to 64 agents) and
communication range, for both formation methods.

The swarm tracks the paper's sinusoidal path (tracking-sinusoidal: a square,
or for N agents a grid of ceil(sqrt(N)) columns, 2 m apart) from random
starts whose density is the built-in scenario's at every size: the start box
grows with sqrt(N) in x and y. Two sweeps on Ray (swarm_mj/sweeps.py):

    OUT/ideal/      every size x range x method, `--seeds` seeds, integrator model
    OUT/physical/   sizes 4, 16, 64 at 8 m range, both methods, `--physical-seeds`
                    seeds, MuJoCo quadrotors with the LQR controller
    OUT/README.md   the question, the command, and the two summaries' tables

Each sweep folder has results.csv (one row per run), summary.md and one figure
per swept parameter. Interrupted, the same command finishes what is missing.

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

from swarm_mj import sweeps  # noqa: E402
from swarm_mj.scenario import ScenarioError  # noqa: E402

SCENARIO = "tracking-sinusoidal"
SIZES = (4, 8, 16, 32, 64)
RANGES = (3.0, 4.0, 6.0, 8.0)
METHODS = ("consensus", "paper")
PHYSICAL_SIZES = (4, 16, 64)
PHYSICAL_RANGE = 8.0
BOX_SIDE_4 = 8.0  # m, the built-in start box's side for 4 agents
# The physical swarm takes about 30 more iterations to form than the ideal one
# (README, "The physical layer"); the path itself lasts about 270 iterations.
ITERATIONS = 300


def start_box(cell: dict) -> dict:
    """The built-in start density at any size: the box's side grows with sqrt(N)."""
    half = BOX_SIDE_4 / 2 * math.sqrt(cell["swarm.agents"] / 4)
    return {"swarm.start_box": [[-half, -half, 1.0], [half, half, 3.0]]}


def readme(ideal: sweeps.SweepResult, physical: sweeps.SweepResult, command: str, wall: float):
    lines = [
        "# Scalability: swarm size and communication range, both formation methods",
        "",
        f"Command: `{command}` ({wall:.0f} s).",
        "",
        f"Scenario `{SCENARIO}`, {ITERATIONS} iterations; random starts at the built-in "
        "density (start box side 8 m x sqrt(N/4)); formation square (a grid for N != 4).",
        "",
        f"- Ideal model: [ideal/summary.md](ideal/summary.md), {len(ideal.rows)} runs.",
        f"- Physical model (LQR): [physical/summary.md](physical/summary.md), "
        f"{len(physical.rows)} runs.",
        "",
    ]
    for name, result in (("ideal", ideal), ("physical", physical)):
        text = result.summary
        body = text[text.index("## Outcomes") :]
        body = body.replace("](", f"]({name}/").replace(f"]({name}/results.csv", "](")
        lines += [f"## {name.capitalize()} model", "", body.replace("## ", "### "), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0:20", help="ideal-model seeds (default: 0:20)")
    parser.add_argument("--physical-seeds", default="0:4", help="physical seeds (default: 0:4)")
    parser.add_argument("--out", type=Path, default=Path("results/scalability"))
    parser.add_argument("--address", help="a running Ray cluster (default: a local instance)")
    parser.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    parser.add_argument("--no-physical", action="store_true", help="the ideal sweep only")
    args = parser.parse_args(argv)
    command = "python scripts/scalability_study.py " + " ".join(argv or sys.argv[1:])
    common = {
        "overrides": {"iterations": ITERATIONS},
        "derive": start_box,
        "address": args.address,
        "workers": args.workers,
    }
    start = time.perf_counter()
    try:
        ideal = sweeps.sweep(
            SCENARIO,
            seeds=args.seeds,
            grid={
                "swarm.agents": list(SIZES),
                "swarm.comm_range": list(RANGES),
                "planner.method": list(METHODS),
            },
            out=args.out / "ideal",
            command=command,
            **common,
        )
        print(sweeps.progress_note(ideal))
        if args.no_physical:
            return 0
        physical = sweeps.sweep(
            SCENARIO,
            seeds=args.physical_seeds,
            grid={"swarm.agents": list(PHYSICAL_SIZES), "planner.method": list(METHODS)},
            model="physical",
            out=args.out / "physical",
            command=command,
            **{**common, "overrides": {**common["overrides"], "swarm.comm_range": PHYSICAL_RANGE}},
        )
        print(sweeps.progress_note(physical))
    except sweeps.SweepInterrupted as stop:
        print(f"interrupted after {stop.done} of {stop.total} runs; run again to finish")
        return 130
    except ScenarioError as exc:
        print(f"scalability_study: error: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - start
    (args.out / "README.md").write_text(readme(ideal, physical, command, wall))
    print(f"written to {args.out}/README.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
