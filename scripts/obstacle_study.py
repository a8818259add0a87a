"""The obstacle study of issue 16: random fields x swarm sizes x models.

    python scripts/obstacle_study.py [--types pillars,wall,maze] [--sizes 4,6,8,16]
        [--models ideal,lqr,pid] [--fields 50 | --seeds A:B] [--out DIR]
        [--workers N] [--local] [--address auto|HOST:PORT] [--force]

Each run is a goal mission to (14, 0, 1.5) through one field drawn from the
run's seed (swarm_mj/studies/obstacle_study.py); a model is `ideal` or a
controller (the physical model flown by it), and every physical run is
compared with its ideal twin. Prints the table (per field type, N and model:
success rate, collisions, stalls, final formation error, physical/ideal
iterations to the goal, minimum clearance) and every failing run with its
cause; with --out, writes DIR/table.md, results.csv (one row per run, resumed
on the next invocation), summary.json and per field type DIR/TYPE.png and
DIR/TYPE-example.png. Runs go to Ray when it is installed (a local instance,
or the cluster at --address), else (or with --local) to local processes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm_mj.scenario import ScenarioError  # noqa: E402
from swarm_mj.studies import obstacle_study as study  # noqa: E402

NAME = "obstacle_study"


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse adds the usage)
        print(f"{NAME}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _list(flag: str, text: str) -> list[str]:
    items = [t.strip() for t in text.split(",")]
    if any(not t for t in items):
        raise ScenarioError(f"{flag} {text}: an empty item")
    return items


def _sizes(text: str) -> list[int]:
    try:
        return [int(t) for t in _list("--sizes", text)]
    except ValueError:
        raise ScenarioError(f"--sizes {text}: expected integers, e.g. 4,6,8,16") from None


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog=NAME, description=__doc__.split("\n\n")[0])
    p.add_argument("--types", default=",".join(study.TYPES), help="field types")
    p.add_argument("--sizes", default=",".join(map(str, study.SIZES)), help="swarm sizes")
    p.add_argument("--models", default=",".join(study.MODELS), help="ideal and/or controllers")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--fields", type=int, help="fields per type: seeds 0..K-1 (default 50)")
    which.add_argument("--seeds", help="field seeds, START:STOP or a comma list")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a scenario key on every run, e.g. planner.route=direct (repeatable)",
    )
    p.add_argument("--out", type=Path, help="write the table, rows and figures here")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument("--local", action="store_true", help="local processes even with Ray")
    p.add_argument("--address", help="a running Ray cluster (auto or HOST:PORT)")
    p.add_argument("--force", action="store_true", help="start --out over")
    args = p.parse_args(argv)
    try:
        if args.fields is not None and args.fields < 1:
            raise ScenarioError(f"--fields {args.fields}: expected a positive count")
        if args.local and args.address:
            raise ScenarioError("--local: cannot be combined with --address")
        seeds = args.seeds if args.seeds is not None else list(range(args.fields or 50))
        done = study.run_study(
            types=_list("--types", args.types),
            sizes=_sizes(args.sizes),
            models=_list("--models", args.models),
            seeds=seeds,
            overrides=args.set,
            out=args.out,
            workers=args.workers,
            backend="local" if args.local else "auto",
            address=args.address,
            force=args.force,
        )
    except ScenarioError as exc:
        print(f"{NAME}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{NAME}: interrupted; the finished runs are in --out", file=sys.stderr)
        return 130
    print(done.table)
    if args.out is not None:
        print(f"written to {args.out} ({done.ran} runs now)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
