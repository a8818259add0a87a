"""Run every paper experiment in both models, and write every result, video,
figure and report under one folder with an index.

    python scripts/demo.py --out results [--seeds 100] [--no-video] [--workers N]

1. The paper's experiments (aggregation, formation, tracking, corridor; see
   swarm_mj/studies/experiments.py) in the ideal and the physical model with both
   controllers on the scenario seeds: per scenario a comparison report,
   figures, metrics, trajectories, and a video of the LQR flight.
2. The ideal (integrator) model with both formation methods on every built-in
   scenario, as the paper runs it (no speed bound).
3. The paper's convergence claim (Fig. 2) over many seeds.

`README.md` indexes everything. The output folder is built aside and swapped
in when complete; the experiments run in worker processes, one per core.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import convergence_study  # noqa: E402

import swarm_mj  # noqa: E402
from controllers import CONTROLLERS  # noqa: E402
from swarm_mj.common.files import staged_folder  # noqa: E402
from swarm_mj.outputs.plots import plot_error_spread, plot_formation_error, plot_trajectories  # noqa: E402
from swarm_mj.outputs.render import VideoOptions  # noqa: E402
from swarm_mj.sim.physical import FAR_FROM_REFERENCE  # noqa: E402
from swarm_mj.studies import experiments  # noqa: E402
from swarm_mj.studies.compare import cell  # noqa: E402

# Playback speed of the demo's videos (simulated seconds per second of video):
# about 10 s of video per scenario keeps `make demo` near 10 minutes on 2 cores.
DEMO_SPEED = {"aggregation": 1.5, "formation": 1.5, "tracking": 3.0, "corridor": 3.0}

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


def run_paper_experiments(out: Path, args) -> tuple[list[str], dict]:
    """Every experiment in both models; returns the index lines and the deviation table."""
    tasks = []
    for name, e in experiments.EXPERIMENTS.items():
        cameras = ("chase", "overview") if e.camera == "both" else (e.camera,)
        w, h = args.size
        options = [
            VideoOptions(width=w, height=h, fps=args.fps, camera=c, speed=DEMO_SPEED[name])
            for c in cameras
        ]
        tasks += [
            (name, t)
            for t in experiments.make_tasks(
                e,
                out / name,
                iterations=args.iterations,
                videos=("physical-lqr",) if args.video else (),
                video_options=options if args.video else (),
            )
        ]
    experiments.check_tasks([t for _, t in tasks])
    for name in experiments.EXPERIMENTS:
        (out / name).mkdir()
    # Longest first (the corridor, with two videos), so the workers finish together.
    order = sorted(range(len(tasks)), key=lambda i: -experiments.task_work(tasks[i][1]))
    done = experiments.run_tasks([tasks[i][1] for i in order], args.workers)
    results = {i: r for i, r in zip(order, done, strict=True)}
    lines, deviations = [], {}
    for name, e in experiments.EXPERIMENTS.items():
        mine = [results[i] for i, (n, _) in enumerate(tasks) if n == name]
        figures = experiments.finish(e, out / name, mine, "python scripts/demo.py (make demo)")
        shown = ", ".join(f"[{Path(f).stem.replace('_', ' ')}]({name}/{f})" for f in figures)
        lines += [f"- [{e.title}]({name}/README.md)" + (f": {shown}" if shown else "")]
        for data in mine:
            deviations[data["folder"]] = (name, data)
    return lines, deviations


def deviation_table(deviations: dict) -> list[str]:
    lines = [
        f"| scenario | controller | mean [m] | max [m] | share > {FAR_FROM_REFERENCE:g} m | "
        "mean, centroids aligned [m] | leader RMSE [m] | final formation error | "
        "collisions | goal | video | figures |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario, (folder, data) in deviations.items():
        for label, d in data["deviation_from_ideal"].items():
            run = data["runs"][label]
            where = f"{folder}/{scenario}"
            videos = data.get("videos", {}).get(label, [])
            video = ", ".join(f"[{Path(v).name}]({where}/{v})" for v in videos)
            # the comparison's figures on the first row of a scenario, this run's paths on each
            shared = (
                data["figures"].items() if label == next(iter(data["deviation_from_ideal"])) else ()
            )
            figures = [f"[{key.replace('_', ' ')}]({where}/{f})" for key, f in shared]
            figures.append(f"[{label} paths]({where}/{label}/trajectories.png)")
            if shared:
                figures.append(f"[ideal paths]({where}/ideal/trajectories.png)")
            lines.append(
                f"| [{scenario}]({folder}/{scenario}/report.md) | {label.split('-')[-1]} | "
                f"{d['mean_distance']:.3f} | {d['max_distance']:.3f} | {d['far_share']:.1%} | "
                f"{d['mean_distance_centred']:.3f} | {run['leader_tracking_rmse']:.3f} | "
                f"{cell(run['formation_error_final'], '.4f')} | {run['collisions']} | "
                f"{cell(run['goal_reached'], '')} | {video or '-'} | "
                f"{', '.join(figures)} |"
            )
    return lines


def main(argv: list[str] | None = None) -> int:
    from swarm_mj.cli.main import Parser, bounded, check_out, guarded, non_negative_int, video_size

    parser = Parser(prog="scripts/demo.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results"), help="default: results")
    parser.add_argument(
        "--seeds", type=bounded(int, 1, 10**5), default=100, help="seeds for the claim (100)"
    )
    parser.add_argument(
        "--video", action=argparse.BooleanOptionalAction, default=True, help="default: on"
    )
    parser.add_argument("--size", type=video_size, default=(1280, 720), help="default: 1280x720")
    parser.add_argument("--fps", type=bounded(int, 1, 240), default=30, help="default: 30")
    parser.add_argument(
        "--iterations",
        type=bounded(int, 1, 10**6),
        help="replace every experiment's iterations (for a quick look)",
    )
    parser.add_argument("--workers", type=non_negative_int, default=0, help="default: one per core")
    args = parser.parse_args(argv)

    def command(args) -> int:
        # `make demo` replaces the last results: the folder is only swapped when complete.
        check_out(args.out, force=True)
        start = time.perf_counter()
        with staged_folder(args.out, force=True) as build:
            took = build_results(build, args, argv, start)
        print(f"wrote {args.out}/README.md in {took:.0f} s")
        return 0

    return guarded(command, args)


def build_results(build: Path, args, argv, start: float) -> float:
    """Everything into `build`; returns the seconds it took."""
    names = ", ".join(CONTROLLERS)
    print(f"paper experiments, ideal and physical ({names}):", flush=True)
    experiment_links, deviations = run_paper_experiments(build, args)
    t_experiments = time.perf_counter() - start
    print("ideal model, both formation methods:", flush=True)
    (build / "ideal").mkdir()
    rows = run_experiments(build / "ideal")
    print(f"convergence claim over {args.seeds} seeds:", flush=True)
    (build / "claim").mkdir()
    claim = run_claim(build / "claim", args.seeds)
    took = time.perf_counter() - start
    shown = " ".join(sys.argv[1:] if argv is None else argv)
    index = [
        "# swarm-mj results",
        "",
        f"Written by `python scripts/demo.py {shown}` (`make demo`) in {took:.0f} s "
        f"({t_experiments:.0f} s for the experiments in both models), "
        f"swarm-mj {swarm_mj.__version__}.",
        "",
        "## The paper's experiments, ideal against physical",
        "",
        *experiment_links,
        "",
        "Deviation of each physical run from the ideal run of the same scenario and "
        "seed (distance between corresponding vehicles at each planner iteration; "
        "the ideal run flies the same speed bound and consensus gain). Each leader "
        "switch shifts the mission's path by the displacement between the two "
        "leaders' last waypoints (the paper's relative hand-over), so the lagging "
        "physical swarm ends on a "
        "differently shifted path: the column with centroids aligned is the shape's "
        "own deviation.",
        "",
        *deviation_table(deviations),
        "",
        "## The ideal (integrator) model as in the paper, both formation methods",
        "",
        "| run | method | final error | converged at | min distance [m] "
        "| min clearance [m] | goal | leader switches | figure | figure |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *[r.replace("](", "](ideal/") for r in rows],
        "",
        "Each folder holds `metrics.json`, `trajectory.npz` and its figures. "
        "Both formation methods on the same seed: "
        + ", ".join(
            f"[{p.name.removesuffix('-methods.png')}](ideal/{p.name})"
            for p in sorted((build / "ideal").glob("*-methods.png"))
        )
        + ".",
        "",
        "## The convergence claim (paper Fig. 2)",
        "",
        *[c.replace("](", "](claim/") for c in claim],
        "",
    ]
    (build / "README.md").write_text("\n".join(index))
    (build / "summary.json").write_text(
        json.dumps({"seconds": took, "experiments_seconds": t_experiments}, indent=2)
    )
    return took


if __name__ == "__main__":
    raise SystemExit(main())
