"""The paper's experiments end to end, as the scripts in scripts/ run them.

Each experiment runs its scenarios in the ideal model and the physical model
(both controllers by default) on the same seed, through `swarm_mj.studies.compare`,
and writes under its output folder:

    OUT/README.md                  the experiment's index: numbers, links
    OUT/<figure>.png               the experiment's own figure (e.g. Fig. 2)
    OUT/<scenario>/report.md       the comparison (see swarm_mj/studies/compare.py)
    OUT/<scenario>/<run>/          metrics.json, trajectory.npz, trajectories.png,
                                   video.mp4 (the runs given a video)

Scenarios run in parallel worker processes (`--workers`, default: one per
core); every run is seeded, so the numbers do not depend on the order.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers import CONTROLLERS


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    scenarios: tuple[str, ...]
    iterations: int | None = None  # None: the scenario file's
    camera: str = "chase"
    speed: float = 1.0  # simulated seconds per second of video
    note: str = ""


EXPERIMENTS = {
    e.name: e
    for e in (
        Experiment(
            "aggregation",
            "Aggregation under a time-varying topology (paper eq 3-4)",
            ("aggregation",),
        ),
        Experiment(
            "formation",
            "Aggregation and formation: square, triangle, snake (paper Fig. 1 and 2)",
            ("formation-square", "formation-triangle", "formation-snake"),
            iterations=150,
            note="Flown 150 iterations (the files say 80): the physical swarm, at most "
            "1.5 m/s, forms about 30 iterations after the ideal one.",
        ),
        Experiment(
            "tracking",
            "Swarm tracking along linear, sawtooth and sinusoidal paths (paper Fig. 3)",
            ("tracking-linear", "tracking-sawtooth", "tracking-sinusoidal"),
            speed=2.0,
        ),
        Experiment(
            "corridor",
            "Social foraging through a narrow corridor (paper Fig. 4)",
            ("corridor",),
            camera="both",
            speed=2.0,
        ),
    )
}
PAPER_SCENARIOS = tuple(s for e in EXPERIMENTS.values() for s in e.scenarios)


@dataclass(frozen=True)
class Task:
    """One scenario of an experiment, as a worker process runs it."""

    scenario: str
    folder: Path
    controllers: tuple[str, ...]
    seed: int | None
    overrides: tuple[str, ...]
    video_labels: tuple[str, ...]
    video_options: tuple


def run_task(task: Task, progress: bool = False) -> dict:
    """Compare the scenario's models and write its folder; returns comparison.json's data.
    `progress`: progress bars of each run and render (on a terminal)."""
    from swarm_mj.studies.compare import compare

    start = time.perf_counter()
    comparison = compare(
        task.scenario,
        task.controllers,
        seed=task.seed,
        overrides=task.overrides,
        progress=progress,
    )
    videos = {label: list(task.video_options) for label in task.video_labels}
    comparison.write(task.folder, videos=videos, progress=progress)
    data = json.loads((task.folder / "comparison.json").read_text())
    data["folder"] = task.folder.name  # the scenario's name may be overridden
    data["task_seconds"] = time.perf_counter() - start
    return data


def video_labels(spec: str, controllers: tuple[str, ...]) -> tuple[str, ...]:
    """Labels of the runs to render, from --video-of."""
    from swarm_mj.scenario import ScenarioError
    from swarm_mj.studies.compare import run_label

    labels = ("ideal", *(run_label("physical", c) for c in controllers))
    if spec == "all":
        return labels
    if spec == "physical":
        return labels[1:2]
    wanted = tuple(v.strip() for v in spec.split(",") if v.strip())
    for v in wanted:
        if v not in labels:
            raise ScenarioError(f"--video-of: {v!r} is not one of {', '.join(labels)}")
    return wanted


def make_tasks(
    experiment: Experiment,
    root: Path,
    *,
    names=None,
    controllers: tuple[str, ...] = tuple(CONTROLLERS),
    seed: int | None = None,
    iterations: int | None = None,
    overrides=(),
    videos=(),
    video_options=(),
) -> list[Task]:
    """One task per scenario of the experiment (`names`: a subset), writing into
    root/<scenario>; `iterations` replaces the experiment's own; `videos`: the
    labels of the runs to render with each of `video_options`. The experiment's
    own iterations come before the user's overrides (which win over it), an
    explicit `iterations` after them."""
    own = (f"iterations={experiment.iterations}",) if experiment.iterations else ()
    given = (f"iterations={iterations}",) if iterations is not None else ()
    overrides = own + tuple(overrides) + given
    return [
        Task(
            name,
            root / name,
            tuple(controllers),
            seed,
            overrides,
            tuple(videos),
            tuple(video_options),
        )
        for name in (names or experiment.scenarios)
    ]


def check_tasks(tasks: list[Task]) -> None:
    """Load and validate every task's scenario (ScenarioError names what is wrong)."""
    from swarm_mj.scenario import load_scenario
    from swarm_mj.sim.simulate import vehicle_radius, with_seed

    for task in tasks:
        scenario = load_scenario(task.scenario, list(task.overrides))
        if task.seed is not None:
            with_seed(scenario, task.seed)
        vehicle_radius(scenario)  # the vehicle MJCF exists and compiles


def task_work(task: Task) -> float:
    """The work of a task in `progress.WORK` units (its runs and its frames)."""
    from swarm_mj.common.progress import WORK
    from swarm_mj.outputs.render import frame_count
    from swarm_mj.scenario import load_scenario
    from swarm_mj.sim.models import MODELS

    s = load_scenario(task.scenario, list(task.overrides))
    runs = MODELS["ideal"].weight + MODELS["physical"].weight * len(task.controllers)
    seconds = s.iterations * s.planner.dt
    frames = sum(frame_count(seconds, o) for o in task.video_options)
    return s.iterations * runs + WORK["frame"] * frames * len(task.video_labels)


def run_tasks(tasks: list[Task], workers: int = 0, *, label: str = "") -> list[dict]:
    """Run tasks, in worker processes when more than one; results in task order.

    Workers are spawned, not forked: a forked child would share the parent's
    OpenGL state. The workers' progress adds up in one bar (on a terminal),
    and a line on stderr says when each task is done."""
    import multiprocessing
    import sys
    from concurrent.futures import FIRST_COMPLETED, wait

    from swarm_mj.common.progress import Progress

    workers = workers or os.cpu_count() or 1
    workers = max(1, min(workers, len(tasks)))
    results: dict[int, dict] = {}
    start = time.perf_counter()
    bar = None

    def report(i: int) -> None:
        if bar is not None:
            bar.clear()
        seconds = time.perf_counter() - start
        print(
            f"  [{len(results)}/{len(tasks)}] {label}{tasks[i].scenario} done ({seconds:.0f} s)",
            file=sys.stderr,
            flush=True,
        )

    if workers == 1:
        for i, task in enumerate(tasks):
            results[i] = run_task(task, progress=True)
            report(i)
        return [results[i] for i in range(len(tasks))]

    context = multiprocessing.get_context("spawn")
    counter = context.Value("d", 0.0)
    bar = Progress(sum(task_work(t) for t in tasks), "  all runs and renders", percent=True)
    with ProcessPoolExecutor(
        workers, mp_context=context, initializer=_init_worker, initargs=(counter,)
    ) as pool:
        futures = {pool.submit(run_task, t, True): i for i, t in enumerate(tasks)}
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                for future in done:
                    results[futures[future]] = future.result()
                    report(futures[future])
                bar.update(counter.value)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        finally:
            bar.close()
    return [results[i] for i in range(len(tasks))]


def _init_worker(counter) -> None:
    """A worker reports its progress to the parent's counter, and on Ctrl-C
    exits at once without a traceback of its own (the parent, interrupted too,
    removes the staging folder)."""
    import signal

    from swarm_mj.common.progress import report_to

    report_to(counter)
    signal.signal(signal.SIGINT, lambda signum, frame: os._exit(130))


def finish(experiment: Experiment, root: Path, results: list[dict], command: str) -> list[str]:
    """The experiment's own figures and its README.md, from the scenarios'
    outputs; returns the figures' file names."""
    figures = experiment_figures(experiment, root, results)
    (root / "README.md").write_text(index_markdown(experiment, results, figures, command))
    return figures


def experiment_figures(experiment: Experiment, root: Path, results: list[dict]) -> list[str]:
    from swarm_mj.outputs import plots

    names = []
    curves, tracking = {}, {}
    for data in results:
        for label in data["runs"]:
            metrics = json.loads((root / data["folder"] / label / "metrics.json").read_text())
            key = f"{data['folder'].split('-', 1)[-1]}, {label}"
            if metrics["formation_error"] is not None:
                curves[key] = metrics["formation_error"]
            if metrics["mission"] == "tracking":
                tracking[key] = _leader_error(root / data["folder"] / label)
    if experiment.name == "formation" and curves:
        plots.plot_formation_error(
            curves, root / "formation_error.png", title="Formation error (paper Fig. 2)"
        )
        names.append("formation_error.png")
    if tracking:
        dt = results[0]["resolved_scenario"]["planner"]["dt"]
        plots.plot_series(
            tracking,
            dt,
            root / "leader_tracking_error.png",
            start=dt,  # sample k is the error at x(k+1)
            ylabel="leader's distance to its reference [m]",
            title="Leader tracking error (paper Fig. 3)",
        )
        names.append("leader_tracking_error.png")
    return names


def _leader_error(run_folder: Path) -> np.ndarray:
    with np.load(run_folder / "trajectory.npz") as t:
        pos, leader, target = t["positions"], t["leader"], t["leader_target"]
    return np.linalg.norm(pos[1:][np.arange(leader.size), leader] - target, axis=1)


def index_markdown(
    experiment: Experiment, results: list[dict], figures: list[str], command: str
) -> str:
    from swarm_mj.studies.compare import cell

    lines = [
        f"# {experiment.title}",
        "",
        f"Written by `{command}`. {experiment.note}".rstrip(),
        "",
        "| scenario | run | status | final formation error | converged at | "
        "min distance [m] | min clearance [m] | collisions | leader RMSE [m] | goal | "
        "deviation from ideal: mean / max [m] | video |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for data in results:
        name = data["folder"]
        for label, run in data["runs"].items():
            dev = data["deviation_from_ideal"].get(label)
            dev_text = (
                "-" if dev is None else (f"{dev['mean_distance']:.3f} / {dev['max_distance']:.3f}")
            )
            videos = data.get("videos", {}).get(label, [])
            video = ", ".join(f"[{Path(v).name}]({name}/{v})" for v in videos) or "-"
            lines.append(
                f"| [{name}]({name}/report.md) | {label} | {run['status']} | "
                f"{cell(run['formation_error_final'], '.4f')} | "
                f"{cell(run['convergence_iteration'], 'd')} | "
                f"{run['min_interagent_distance']:.3f} | "
                f"{cell(run['min_obstacle_clearance'], '.3f')} | {run['collisions']} | "
                f"{run['leader_tracking_rmse']:.4f} | {cell(run['goal_reached'], '')} | "
                f"{dev_text} | {video} |"
            )
    lines += ["", "## Figures", ""]
    for fig in figures:
        lines += [f"![{fig}]({fig})", ""]
    for data in results:
        name = data["folder"]
        lines += [f"### {name}", ""]
        lines += [f"![{key}]({name}/{fig})" for key, fig in data["figures"].items()]
        lines.append("")
    return "\n".join(lines)
