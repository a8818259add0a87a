"""The obstacle study (issue 16): goal missions through random obstacle fields,
for several swarm sizes, in the ideal model and the physical one.

    from swarm_mj.studies import obstacle_study as study
    done = study.run_study(types=["pillars"], sizes=[4, 6], models=["ideal", "lqr"],
                           seeds=range(10), out="results/obstacles")
    done.table  # markdown, one row per (type, N, model), then the failing runs

Each run is BASE (a goal mission to (14, 0, 1.5) with leader switching every
25 iterations) with one field drawn from the run's seed (field seed = scenario
seed): `pillars` (the issue's forest: a [[obstacle_fields]] pillars table,
generated from the scenario seed), `wall` (one or two openings, widths and
places drawn here) or `maze` (a grid of box posts, some joined into walls,
drawn here, with 2-cell corridors and a checked passage from start to goal).

A model is `ideal` or a controller's name (the physical model flown by it);
every physical run has its ideal twin (same field, seed and N), the baseline
of its iteration ratio. The rows go to OUT/results.csv as they finish (the
sweep's table: swarm_mj/studies/sweeps.py), so an interrupted study resumes
where it stopped; runs go to Ray when it is installed (a local instance or a
cluster), else to local processes.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import multiprocessing
from collections import deque
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_mj.common.errors import ScenarioError
from swarm_mj.common.files import write_atomic
from swarm_mj.common.progress import Progress
from swarm_mj.scenario import Scenario, build_scenario
from swarm_mj.studies import sweeps

TYPES = ("pillars", "wall", "maze")
SIZES = (4, 6, 8, 16)
MODELS = ("ideal", "lqr", "pid")
SUCCESS_ERROR = 0.05  # the issue's bar for "re-formed": final formation error below it
GOAL = (14.0, 0.0, 1.5)
# The issue's scenario: goal mission, leader switching every 25 iterations,
# max speed 1 m/s, spacing 1.5 m, safety distance 0.4 m; 900 iterations leave
# time to reach the goal and re-form. The start box lies before the fields (x < 0).
BASE: dict[str, Any] = {
    "name": "obstacle-study",
    "iterations": 900,
    "swarm": {
        "agents": 4,
        "spacing": 1.5,
        "safety_distance": 0.4,
        "start": "random",
        "start_box": [[-4.0, -4.0, 1.0], [0.0, 4.0, 3.0]],
    },
    "leader": {"id": 0, "switch_every": 25},
    "mission": {"kind": "goal", "goal": list(GOAL)},
    # The leader's way planned round the known obstacles (planning/route.py):
    # steering straight at the goal, it stalls at a wall whose opening is off
    # the line (docs/methods.md, "The goal-seeking leader's route").
    "planner": {"max_speed": 1.0, "route": "planned"},
}
# The issue's pillars: 5-8 of radius 0.2-0.45 m, 1.6 m apart, between x = 1 and 10 m.
PILLARS = {"x": (1.0, 10.0), "y": (-4.0, 4.0), "count": (5, 8), "radius": (0.2, 0.45), "gap": 1.6}
# A wall across the way at x in 4-8 m, 16 m long (y -8..8), with 1 or 2 openings
# of 1.6-3 m (the pillars' gap at least) within 5 m of the axis.
WALL = {"x": (4.0, 8.0), "length": 16.0, "openings": (1, 2), "width": (1.6, 3.0), "spread": 5.0}
# A maze of 11 x 11 cells of 0.9 m between x = 1 and 10.9 m: box posts every
# third cell (so corridors are 2 cells, 1.8 m, wide), each present with
# POST_SHARE, and neighbouring posts joined into walls with JOIN_SHARE.
MAZE = {"cells": 11, "cell": 0.9, "origin": (1.0, -4.95, 0.0), "post": 0.7, "join": 0.35}
FIELD_STREAM = 0x0B57  # the study's draws for walls and mazes, mixed into the seed


# --- the fields ----------------------------------------------------------------


def field_table(kind: str, seed: int) -> dict[str, Any]:
    """The [[obstacle_fields]] table of field type `kind` for `seed`."""
    rng = np.random.default_rng([seed, FIELD_STREAM])
    if kind == "pillars":
        p = PILLARS
        return {
            "kind": "pillars",
            "region": [[p["x"][0], p["y"][0], 0.0], [p["x"][1], p["y"][1], 3.0]],
            "count": int(rng.integers(p["count"][0], p["count"][1] + 1)),
            "radius": list(p["radius"]),
            "min_gap": p["gap"],
        }
    if kind == "wall":
        w = WALL
        n = int(rng.integers(w["openings"][0], w["openings"][1] + 1))
        widths = rng.uniform(*w["width"], size=n)
        while True:  # openings that do not overlap (at least 1 m of wall between)
            at = np.sort(rng.uniform(-w["spread"], w["spread"], size=n))
            if n == 1 or np.all(np.diff(at) - 0.5 * (widths[1:] + widths[:-1]) > 1.0):
                break
        return {
            "kind": "wall",
            "center": [float(rng.uniform(*w["x"])), 0.0, 1.5],
            "along": "y",
            "length": w["length"],
            "gaps": [float(v) for v in widths],
            "gap_centers": [float(v) for v in at],
        }
    if kind == "maze":
        m = MAZE
        return {
            "kind": "maze",
            "origin": list(m["origin"]),
            "cell": m["cell"],
            "grid": maze_grid(rng, m["cells"], m["cells"], m["post"], m["join"]),
        }
    raise ScenarioError(f"--types: unknown field type {kind!r} (choose from {', '.join(TYPES)})")


def maze_grid(rng: np.random.Generator, rows: int, cols: int, post: float, join: float) -> str:
    """A grid string (rows top to bottom, '#' a box): posts on every third cell
    from the second, joined to the next post right or down (filling the two
    cells between) at random; redrawn until a 2-cell-wide way leads from the
    first column to the last."""
    while True:
        box = np.zeros((rows, cols), bool)
        at = [(i, j) for i in range(2, rows - 1, 3) for j in range(2, cols - 1, 3)]
        for i, j in at:
            if rng.random() < post:
                box[i, j] = True
        for i, j in at:
            if not box[i, j]:
                continue
            if j + 3 < cols and box[i, j + 3] and rng.random() < join:
                box[i, j + 1 : j + 3] = True
            if i + 3 < rows and box[i + 3, j] and rng.random() < join:
                box[i + 1 : i + 3, j] = True
        if box.any() and wide_passage(box):
            return "\n".join("".join("#" if b else "." for b in row) for row in box)


def wide_passage(box: np.ndarray) -> bool:
    """Whether a 2 x 2 cell square can slide from the grid's first column to its
    last through free cells (a way at least 2 cells wide)."""
    free = ~box
    square = free[:-1, :-1] & free[1:, :-1] & free[:-1, 1:] & free[1:, 1:]
    rows, cols = square.shape
    seen = np.zeros_like(square)
    todo = deque((i, 0) for i in range(rows) if square[i, 0])
    for i, j in todo:
        seen[i, j] = True
    while todo:
        i, j = todo.popleft()
        if j == cols - 1:
            return True
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < rows and 0 <= b < cols and square[a, b] and not seen[a, b]:
                seen[a, b] = True
                todo.append((a, b))
    return False


def scenario_table(kind: str, agents: int, seed: int) -> dict[str, Any]:
    """BASE with `agents` and the field of `kind` drawn for `seed`."""
    raw = copy.deepcopy(BASE)
    raw["name"] = f"obstacle-study-{kind}"
    raw["seed"] = seed
    raw["swarm"]["agents"] = agents
    raw["obstacle_fields"] = [field_table(kind, seed)]
    return raw


def build(kind: str, agents: int, seed: int, overrides: Sequence[str] = ()) -> Scenario:
    """The scenario of one run; `overrides`: the study's --set KEY=VALUE items."""
    raw = scenario_table(kind, agents, seed)
    label = f"obstacle study ({kind}, N = {agents}, seed {seed})"
    return build_scenario(raw, list(overrides), label)


# --- one run -------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    kind: str
    agents: int
    model: str  # "ideal" or a controller's name (the physical model)
    seed: int
    overrides: tuple[str, ...] = ()  # --set KEY=VALUE, on every run of the study

    def key(self) -> tuple[str, ...]:
        return (self.kind, str(self.agents), self.model, str(self.seed))


KEYS = ["type", "agents", "model", "seed"]
# The sweep's columns, then the iteration the swarm was first at the goal in formation.
FIELDS = (*sweeps.COLUMNS, sweeps.Column("goal_iteration", int))


def goal_iteration(result, tolerance: float) -> int | None:
    """First iteration k at which the leader is within `tolerance` of the goal and
    the formation error is below SUCCESS_ERROR; None if never. (The goal mission's
    hand-over keeps the target point: swarm_mj/planning/planner.py, RELATIVE_HANDOVER.)"""
    traj, m = result.trajectory, result.metrics
    error = m["formation_error"]
    if error is None:
        return None
    pos = traj["positions"]  # (K + 1, N, 3): x(0) .. x(K)
    lead = traj["leader"]  # (K,): the leader of iteration k, which gives x(k + 1)
    goal = np.asarray(result.scenario.mission.goal, float)
    near = np.linalg.norm(pos[1:][np.arange(lead.size), lead] - goal, axis=1) <= tolerance
    ok = near & (np.asarray(error)[1:] < SUCCESS_ERROR)
    hit = np.flatnonzero(ok)
    return int(hit[0]) + 1 if hit.size else None


def run_job(job: Job) -> dict[str, Any]:
    """One run as a row (FIELDS); an exception is a row with status "error"."""
    from swarm_mj.sim.simulate import simulate

    try:
        scenario = build(job.kind, job.agents, job.seed, job.overrides)
        physical = job.model != "ideal"
        result = simulate(
            scenario,
            "physical" if physical else "ideal",
            controller=job.model if physical else "lqr",
        )
    except Exception as exc:  # noqa: BLE001 - the row says what went wrong
        return {"status": "error", "error": sweeps.one_line(exc)}
    row = sweeps.row_from_metrics(result.metrics)
    row["goal_iteration"] = goal_iteration(result, scenario.mission.tolerance)
    return row


def _remote_job(job: Job) -> dict[str, Any]:
    import ray

    row = run_job(job)
    row["node"] = ray.get_runtime_context().get_node_id()[:12]
    return row


# --- the study -----------------------------------------------------------------


def check_choice(flag: str, values: Iterable[str], allowed: Sequence[str], what: str) -> list:
    values = list(values)
    if not values:
        raise ScenarioError(f"{flag}: give at least one {what}")
    for v in values:
        if v not in allowed:
            raise ScenarioError(f"{flag}: unknown {what} {v!r} (choose from {', '.join(allowed)})")
    if len(set(values)) != len(values):
        raise ScenarioError(f"{flag}: {next(v for v in values if values.count(v) > 1)!r} twice")
    return values


def check_sizes(sizes: Iterable[Any]) -> list[int]:
    out = []
    for n in sizes:
        if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= 256:
            raise ScenarioError(f"--sizes: expected swarm sizes from 2 to 256, got {n!r}")
        out.append(n)
    if not out:
        raise ScenarioError("--sizes: give at least one swarm size")
    return out


def model_names() -> tuple[str, ...]:
    from controllers import CONTROLLERS

    return ("ideal", *CONTROLLERS)


def jobs_for(types, sizes, models, seeds, overrides: Sequence[str] = ()) -> list[Job]:
    """Every run, in table order; each physical run's ideal twin included."""
    need = ["ideal", *[m for m in models if m != "ideal"]]
    sets = tuple(overrides)
    return [Job(t, n, m, s, sets) for t in types for n in sizes for m in need for s in seeds]


def spec_of(types, sizes, models, seeds, overrides: Sequence[str] = ()) -> dict[str, Any]:
    from swarm_mj.sim.simulate import versions

    return {
        "base": BASE,
        "set": list(overrides),
        "fields": {"pillars": PILLARS, "wall": WALL, "maze": MAZE},
        "types": list(types),
        "sizes": list(sizes),
        "models": list(models),
        "seeds": list(seeds),
        "versions": versions(),
    }


SPEC_FILE = "study.json"


def _check_out(out: Path, spec: dict[str, Any], force: bool) -> None:
    """`out` is new, or holds this study's (same BASE, --set, fields and versions):
    its rows are reused; another study's is refused in one line."""
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out {out}: exists and is not a folder")
    saved = out / SPEC_FILE
    if force or not saved.is_file():
        if not force and out.is_dir() and (out / sweeps.TABLE_FILE).exists():
            raise ScenarioError(f"--out {out}: holds a table but no {SPEC_FILE} (use --force)")
        return
    try:
        old = json.loads(saved.read_text())
    except ValueError:
        old = {}
    same = json.loads(json.dumps({k: spec[k] for k in ("base", "set", "fields", "versions")}))
    for key, value in same.items():
        if old.get(key, [] if key == "set" else None) != value:
            raise ScenarioError(
                f"--out {out}: holds a study with other {key} (use another --out, or --force)"
            )


@dataclass
class StudyResult:
    out: Path | None
    rows: list[dict[str, Any]]
    ran: int
    table: str = ""
    summary: list[dict[str, Any]] = field(default_factory=list)
    failures: list[dict[str, Any]] = field(default_factory=list)


def run_study(
    *,
    types: Iterable[str] = TYPES,
    sizes: Iterable[int] = SIZES,
    models: Iterable[str] = MODELS,
    seeds: Iterable[int] | str = range(50),
    overrides: Sequence[str] = (),
    out: str | Path | None = None,
    workers: int | None = None,
    backend: str = "auto",
    address: str | None = None,
    force: bool = False,
    figures: bool = True,
    progress: bool = True,
) -> StudyResult:
    """Fly every (type, N, model, seed) and summarise (module docstring).
    backend: "ray", "local" (processes), "serial" (this process), or "auto"
    (Ray when installed or when `address` is given, else local). overrides:
    KEY=VALUE items set on every run's scenario (the --set of `swarm-mj run`)."""
    types = check_choice("--types", types, TYPES, "field type")
    models = check_choice("--models", models, model_names(), "model")
    sizes = check_sizes(sizes)
    seeds = sweeps.parse_seeds(seeds)
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise ScenarioError(f"--workers: expected a positive integer, got {workers!r}")
    if backend not in ("auto", "ray", "local", "serial"):
        raise ScenarioError(f"backend: expected auto, ray, local or serial, got {backend!r}")
    overrides = tuple(overrides)
    jobs = jobs_for(types, sizes, models, seeds, overrides)
    for kind in types:  # every field can be built (one line naming the key if not)
        for s in seeds:
            build(kind, max(sizes), s, overrides)
    spec = spec_of(types, sizes, models, seeds, overrides)
    if out is not None:
        out = Path(out)
        _check_out(out, spec, force)
        out.mkdir(parents=True, exist_ok=True)
        if force:
            (out / sweeps.TABLE_FILE).unlink(missing_ok=True)
        table = sweeps.Table(out / sweeps.TABLE_FILE, [*KEYS, *(c.name for c in FIELDS)], FIELDS)
        write_atomic(out / SPEC_FILE, json.dumps(spec, indent=1) + "\n")
    else:
        table = None
    rows: dict[tuple[str, ...], dict[str, Any]] = {}
    todo = []
    for job in jobs:
        if table is not None and job.key() in table:
            rows[job.key()] = _typed(table, job)
        else:
            todo.append(job)
    for job, row in _execute(todo, backend, workers, address, progress):
        if table is not None:
            table.append(job.key(), row)
        rows[job.key()] = row
    if table is not None:
        table.sort([j.key() for j in jobs])
    ordered = [{**_job_cells(j), **rows[j.key()]} for j in jobs]
    result = StudyResult(out, ordered, len(todo))
    result.summary = summarise(ordered, types, sizes, models)
    result.failures = failures(ordered)
    result.table = markdown(result.summary, result.failures)
    if out is not None:
        write_atomic(out / "table.md", result.table + "\n")
        write_atomic(
            out / "summary.json",
            json.dumps({"cells": result.summary, "failures": result.failures}, indent=1) + "\n",
        )
        if figures:
            write_figures(result, types, sizes, models, out)
    return result


def _job_cells(job: Job) -> dict[str, Any]:
    return {"type": job.kind, "agents": job.agents, "model": job.model, "seed": job.seed}


def _typed(table: sweeps.Table, job: Job) -> dict[str, Any]:
    row = table.row(job.key(), {})
    return {k: v for k, v in row.items() if k != "seed"}


def _execute(jobs: list[Job], backend: str, workers, address, progress):
    """Yield (job, row) as runs finish."""
    if not jobs:
        return
    if backend == "auto":
        try:
            import ray  # noqa: F401

            backend = "ray"
        except ImportError:
            backend = "local"
    bar = Progress(len(jobs), "obstacle study") if progress else None
    done = 0
    try:
        if backend == "serial" or (backend == "local" and workers == 1):
            for job in jobs:
                yield job, run_job(job)
                done += 1
                if bar is not None:
                    bar.update(done)
        elif backend == "local":
            count = workers or multiprocessing.cpu_count()
            context = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(count, mp_context=context)
            try:
                futures = {pool.submit(run_job, job): job for job in jobs}
                for future in as_completed(futures):
                    yield futures[future], future.result()
                    done += 1
                    if bar is not None:
                        bar.update(done)
            finally:  # Ctrl-C: the runs not started are dropped, not flown
                pool.shutdown(wait=True, cancel_futures=True)
        else:
            yield from _on_ray(jobs, workers, address, bar)
    finally:
        if bar is not None:
            bar.close()


def _on_ray(jobs: list[Job], workers, address, bar):
    """The runs as Ray tasks, two per CPU in flight (as swarm_mj/studies/sweeps.py
    submits them), on the local instance or cluster that sweeps would use; a
    Ctrl-C is read between Ray's calls (sweeps._stop_signals), never inside one."""
    ray = sweeps._import_ray()
    with sweeps._ray_session(ray, address, workers) as cpus, sweeps._stop_signals() as stop:
        task = ray.remote(num_cpus=1, scheduling_strategy="SPREAD")(_remote_job)
        queue = iter(jobs)
        pending: dict[Any, Job] = {}

        def submit() -> None:
            for job in itertools.islice(queue, 2 * cpus - len(pending)):
                pending[task.remote(job)] = job

        for done, (job, row) in enumerate(sweeps.ray_rows(ray, pending, submit, stop), 1):
            if bar is not None:
                bar.update(done)
            yield job, row


# --- the table -----------------------------------------------------------------


def failed_criteria(row: dict[str, Any]) -> list[str]:
    """What a run missed of the issue's bar (empty: a success)."""
    out = []
    status = row.get("status")
    if status != "ok":
        detail = row.get("detail") or row.get("error")
        out.append(f"status {status}" + (f" ({detail})" if detail else ""))
    if not row.get("goal_reached"):
        out.append("goal not reached")
    err = row.get("formation_error_final")
    if err is None or err >= SUCCESS_ERROR:
        out.append("final error " + ("-" if err is None else f"{err:.3f}") + f" >= {SUCCESS_ERROR}")
    if row.get("collisions"):
        out.append(f"{row['collisions']} collisions")
    return out


def success(row: dict[str, Any]) -> bool:
    return not failed_criteria(row)


def iteration_ratios(rows: list[dict[str, Any]]) -> dict[tuple, float]:
    """(type, N, model, seed) -> the run's goal iteration over its ideal twin's,
    where both reached the goal in formation."""
    ideal = {(r["type"], r["agents"], r["seed"]): r for r in rows if r["model"] == "ideal"}
    out = {}
    for r in rows:
        twin = ideal.get((r["type"], r["agents"], r["seed"]))
        if twin is None or r.get("goal_iteration") is None or not twin.get("goal_iteration"):
            continue
        out[(r["type"], r["agents"], r["model"], r["seed"])] = (
            r["goal_iteration"] / twin["goal_iteration"]
        )
    return out


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def summarise(rows, types, sizes, models) -> list[dict[str, Any]]:
    """One dict per (type, N, model): the table's row."""
    ratios = iteration_ratios(rows)
    need = ["ideal", *[m for m in models if m != "ideal"]]
    out = []
    for t in types:
        for n in sizes:
            for m in need:
                cell = [r for r in rows if (r["type"], r["agents"], r["model"]) == (t, n, m)]
                errs = [r["formation_error_final"] for r in cell]
                errs = [e for e in errs if e is not None]
                clear = [r["min_obstacle_clearance"] for r in cell]
                clear = [c for c in clear if c is not None]
                rat = [ratios[(t, n, m, r["seed"])] for r in cell if (t, n, m, r["seed"]) in ratios]
                out.append(
                    {
                        "type": t,
                        "agents": n,
                        "model": m,
                        "runs": len(cell),
                        "successes": sum(success(r) for r in cell),
                        "success_rate": sum(success(r) for r in cell) / len(cell),
                        "collisions": sum(r.get("collisions") or 0 for r in cell),
                        "stalled": sum(r.get("status") == "stalled" for r in cell),
                        "final_error_median": _median(errs),
                        "final_error_max": max(errs) if errs else None,
                        "iteration_ratio_median": _median(rat),
                        "iteration_ratios": len(rat),
                        "min_clearance": min(clear) if clear else None,
                    }
                )
    return out


def failures(rows) -> list[dict[str, Any]]:
    return [
        {**{k: r[k] for k in ("type", "agents", "model", "seed")}, "cause": failed_criteria(r)}
        for r in rows
        if not success(r)
    ]


def _num(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def markdown(summary, fails) -> str:
    lines = [
        "| field | N | model | runs | success | collisions | stalled | final error median "
        "| final error max | iteration ratio median | min clearance [m] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary:
        ratio = "(baseline)"
        if c["model"] != "ideal":
            ratio = f"{_num(c['iteration_ratio_median'], '.2f')} (n={c['iteration_ratios']})"
        lines.append(
            f"| {c['type']} | {c['agents']} | {c['model']} | {c['runs']} "
            f"| {c['success_rate']:.0%} | {c['collisions']} | {c['stalled']} "
            f"| {_num(c['final_error_median'], '.3f')} | {_num(c['final_error_max'], '.3f')} "
            f"| {ratio} | {_num(c['min_clearance'], '.3f')} |"
        )
    lines += ["", f"Failing runs: {len(fails)}"]
    if fails:
        lines.append("")
    for f in fails:
        lines.append(
            f"- {f['type']} N={f['agents']} {f['model']} seed {f['seed']}: {'; '.join(f['cause'])}"
        )
    return "\n".join(lines)


# --- figures -------------------------------------------------------------------


def write_figures(result: StudyResult, types, sizes, models, out: Path) -> list[Path]:
    """Per field type: OUT/TYPE.png (success rate against N per model, and the
    physical/ideal iteration ratios) and OUT/TYPE-example.png (the first seed's
    field from above with the ideal paths at the smallest N)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarm_mj.outputs.plots import plot_from_above
    from swarm_mj.sim.simulate import simulate

    ratios = iteration_ratios(result.rows)
    need = ["ideal", *[m for m in models if m != "ideal"]]
    written = []
    for t in types:
        fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
        for m in need:
            rate = [
                next(
                    c["success_rate"]
                    for c in result.summary
                    if (c["type"], c["agents"], c["model"]) == (t, n, m)
                )
                for n in sizes
            ]
            a.plot(sizes, [100 * r for r in rate], "o-", label=m)
        a.axhline(95, color="k", lw=0.8, ls=":", label="95% (issue 16)")
        a.set(xlabel="swarm size N", ylabel="success [%]", ylim=(-2, 102), title=f"{t}: success")
        a.set_xticks(sizes)
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
        physical = [m for m in need if m != "ideal"]
        data, labels = [], []
        for m in physical:
            for n in sizes:
                data.append([v for k, v in ratios.items() if k[:3] == (t, n, m)])
                labels.append(f"{m}\nN={n}")
        if data and any(data):
            b.boxplot([d if d else [math.nan] for d in data], tick_labels=labels)
            b.axhline(1.3, color="k", lw=0.8, ls=":", label="1.3 (issue 16)")
            b.legend(fontsize=8)
        else:
            b.text(0.5, 0.5, "no physical runs", ha="center", va="center", transform=b.transAxes)
        b.set(ylabel="goal iterations, physical / ideal", title=f"{t}: iteration ratio")
        b.grid(alpha=0.3)
        fig.tight_layout()
        path = out / f"{t}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
        seed = result.rows[0]["seed"]
        example = simulate(build(t, min(sizes), seed), "ideal")
        written.append(
            plot_from_above(
                example,
                out / f"{t}-example.png",
                title=f"{t} field, seed {seed}, N = {min(sizes)}, ideal model",
            )
        )
    return written
