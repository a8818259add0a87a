"""The command line of the experiment scripts (scripts/formation.py, tracking.py,
corridor.py, aggregation.py): flags, tasks from them, and the guarded run.
The experiments themselves are `swarm_mj.studies.experiments`."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from controllers import CONTROLLERS
from swarm_mj.cli.main import (
    Parser,
    add_video_arguments,
    bounded,
    check_out,
    guarded,
    non_negative_int,
    video_options,
)
from swarm_mj.common.files import staged_folder
from swarm_mj.scenario import ScenarioError
from swarm_mj.studies.experiments import (
    EXPERIMENTS,
    Experiment,
    Task,
    check_tasks,
    finish,
    make_tasks,
    run_tasks,
    video_labels,
)


def build_parser(experiment: Experiment, prog: str | None = None) -> argparse.ArgumentParser:
    short = {s: s.split("-", 1)[-1] for s in experiment.scenarios}
    parser = Parser(
        prog=prog or f"scripts/{experiment.name}.py",
        description=f"{experiment.title}: the ideal and the physical model on the same "
        "seed, with videos, figures and a report per scenario. " + experiment.note,
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results") / experiment.name,
        help=f"output folder (default: results/{experiment.name})",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing --out folder")
    if len(experiment.scenarios) > 1:
        parser.add_argument(
            "--only",
            default=",".join(short.values()),
            help=f"comma-separated subset of {', '.join(short.values())} (default: all)",
        )
    parser.add_argument("--seed", type=non_negative_int, help="replace the scenarios' seeds")
    parser.add_argument(
        "--controller",
        choices=(*CONTROLLERS, "both"),
        default="both",
        help="physical model's controller(s); default: both",
    )
    default_iterations = experiment.iterations or "the scenario file's"
    parser.add_argument(
        "--iterations",
        type=bounded(int, 1, 10**6),
        help=f"planner iterations (default: {default_iterations}; after --set)",
    )
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--video-of",
        help="runs given a video: comma-separated of ideal, physical-lqr, physical-pid, "
        "or 'physical' (the first physical run, the default) or 'all'",
    )
    parser.add_argument(
        "--workers",
        type=non_negative_int,
        default=0,
        help="worker processes (default: one per core, at most one per scenario)",
    )
    add_video_arguments(
        parser,
        "render videos (default: on)",
        video=True,
        camera=experiment.camera,
        speed=experiment.speed,
    )
    return parser


def tasks_from_args(experiment: Experiment, args, root: Path) -> list[Task]:
    """The experiment's tasks from the script's flags, writing into `root`."""
    names = list(experiment.scenarios)
    if getattr(args, "only", None) is not None:
        short = {s.split("-", 1)[-1]: s for s in experiment.scenarios}
        chosen = [v.strip() for v in args.only.split(",") if v.strip()]
        if not chosen:
            raise ScenarioError(f"--only: no scenario named (one of {', '.join(short)})")
        for v in chosen:
            if v not in short:
                raise ScenarioError(f"--only: {v!r} is not one of {', '.join(short)}")
        names = [short[v] for v in chosen]
    controllers = tuple(CONTROLLERS) if args.controller == "both" else (args.controller,)
    return make_tasks(
        experiment,
        root,
        names=names,
        controllers=controllers,
        seed=args.seed,
        iterations=args.iterations,
        overrides=args.set,
        videos=video_labels(args.video_of or "physical", controllers) if args.video else (),
        video_options=video_options(args),
    )


def main(name: str, argv: list[str] | None = None) -> int:
    """The command line of scripts/<name>.py."""
    experiment = EXPERIMENTS[name]
    args = build_parser(experiment).parse_args(argv)

    def command(args) -> int:
        check_out(args.out, args.force)
        start = time.perf_counter()
        check_tasks(tasks_from_args(experiment, args, args.out))  # before anything is written
        with staged_folder(args.out, force=args.force) as root:
            tasks = tasks_from_args(experiment, args, root)
            results = run_tasks(tasks, args.workers)
            shown = " ".join(sys.argv[1:] if argv is None else argv)
            finish(experiment, root, results, f"python scripts/{name}.py {shown}".strip())
        print(f"wrote {args.out}/README.md in {time.perf_counter() - start:.0f} s")
        return 0

    return guarded(command, args)
