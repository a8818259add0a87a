"""Parameter sweeps and Monte Carlo studies on Ray: one task per run.

    swarm-mj sweep SCENARIO --seeds 0:100 [--grid KEY=V1,V2,... ...] [--set KEY=VALUE ...]
                   [--model ideal|physical] [--controller lqr|pid|se3] [--out DIR]
                   [--address auto|HOST:PORT] [--workers N] [--force]

    from swarm_mj import sweep
    done = sweep("formation-square", seeds=range(100), grid={"swarm.comm_range": [3, 5, 8]})
    done.rows[0]["convergence_iteration"]

A sweep runs the product of the grid's values (each a dotted scenario key, as
`--set` takes) and the seeds; each run is one Ray task that calls `simulate`
and returns one row of scalar metrics, but physical runs, which go in blocks of
one cell's seeds, each block one task flying its runs as worlds of one scene
(swarm_mj/sim/worlds.py; the same rows, in about a third of the time). The sweep's folder holds

    sweep.json    the specification: the scenario file's table, overrides, model,
                  controller, versions, the last invocation's grid, seeds and cells,
                  and every invocation's command, grid and seeds
    results.csv   one row per run, appended as runs finish (COLUMNS below); when all
                  are done the runs asked for first, in grid-and-seed order
    summary.md    of the runs asked for: success rate and mean / median / 95th
                  percentile of the main metrics per grid cell (swarm_mj/studies/sweep_summary.py)
    <key>.png     one figure per swept parameter (metrics.png without a grid)

A run that fails is a row with its status ("collision", "diverged", "error"
for an exception in the run, ...), never the end of the sweep. Running the same
sweep again skips the runs already in the table, so an interrupted sweep
finishes where it stopped; runs lost to the cluster (a worker or node that
died) are rows with status "lost" and are run again. Seeds and grid values may
be added to a sweep (a value equal to an earlier one, 3 for 3.0, is that one);
its scenario, overrides, model, controller, grid keys and derived values may not.

Ray is an optional dependency: `pip install -e '.[ray]'`. Without `address`
the sweep starts a local Ray instance with one worker per core (`workers`
sets the number); `address="auto"` or "HOST:PORT" joins a running cluster, whose
nodes need swarm-mj installed (the same version). A relative vehicle path is
made absolute on the machine that starts the sweep.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import itertools
import json
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_mj.common.files import check_replaceable, write_atomic
from swarm_mj.common.paths import vehicle_path
from swarm_mj.common.progress import Progress
from swarm_mj.scenario import (
    Scenario,
    ScenarioError,
    build_scenario,
    parse_overrides,
    parse_value,
    read_scenario,
)
from swarm_mj.sim.models import model as get_model
from swarm_mj.sim.simulate import simulate, status_detail, vehicle_radius, versions
from swarm_mj.studies.sweep_summary import SUMMARY_FILE, TABLE_FILE, value_text, write_summary

SPEC_FILE = "sweep.json"
SPEC_FORMAT = 1
INSTALL_RAY = "pip install -e '.[ray]' in a checkout, or pip install 'swarm-mj[ray]'"

# Statuses a run can end with that say nothing about the scenario: run again on resume.
RETRIED = ("lost",)


class SweepError(ScenarioError):
    """A sweep that cannot start: bad seeds or grid, no Ray, an unreachable cluster,
    or an output folder that holds another sweep."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep: the runs finished so far are in the table."""

    def __init__(self, done: int, total: int, out: Path):
        super().__init__()
        self.done, self.total, self.out = done, total, out


# --- the table ---------------------------------------------------------------


@dataclass(frozen=True)
class Column:
    name: str
    kind: type  # int, float, bool or str: how the CSV text reads back
    source: str | None = None  # the dotted metric it holds (default: its name)
    compute: Callable[[dict], Any] | None = None  # or how it follows from the metrics

    def get(self, metrics: dict) -> Any:
        if self.compute is not None:
            return self.compute(metrics)
        value: Any = metrics
        for key in (self.source or self.name).split("."):
            if not isinstance(value, dict):
                return None
            value = value.get(key)
        return value


def _collisions(metrics: dict) -> int | None:
    c = metrics.get("collisions")
    return None if c is None else c["agent_agent"] + c["agent_obstacle"] + c["ground"]


def _failed(key: str) -> Callable[[dict], Any]:
    return lambda m: m.get(key) if m.get("status", "ok") != "ok" else None


# One row per run after the grid values and the seed. Metrics of the physical
# model are empty for ideal runs; a run that raised has only status and error.
# tests/test_sweeps.py checks that every scalar metric is here or in OMITTED.
COLUMNS = (
    Column("status", str),
    Column("detail", str, compute=lambda m: status_detail(m) if m["status"] != "ok" else None),
    Column("error", str),
    Column("iterations_completed", int),
    Column("convergence_iteration", int),
    Column("formation_error_final", float),
    Column("formation_error_mean", float),
    Column("min_interagent_distance", float),
    Column("min_obstacle_clearance", float),
    Column("collisions", int, compute=_collisions),  # agent-agent, agent-obstacle and ground
    Column("collisions_agent_agent", int, "collisions.agent_agent"),
    Column("collisions_agent_obstacle", int, "collisions.agent_obstacle"),
    Column("collisions_ground", int, "collisions.ground"),
    Column("lost_vehicles", int, "collisions.lost_vehicle"),
    Column("goal_reached", bool),
    Column("leader_goal_error", float),
    Column("swarm_spread", float),
    Column("leader_tracking_rmse", float),
    Column("leader_switches", int),
    Column("final_leader", int),
    Column("disconnected_iterations", int),
    Column("single_file_iterations", int),
    Column("delivered_link_share", float, "communication.delivered_link_share"),
    Column("jointly_connected", bool, "communication.jointly_connected"),
    Column("tracking_rmse", float),
    Column("far_from_reference_share", float),
    Column("failure_iteration", int, compute=_failed("iteration")),
    Column("failure_agent", int, compute=_failed("agent")),
    Column("failure_time_s", float, compute=_failed("time_s")),
    Column("warnings", int, compute=lambda m: len(m["warnings"]) if "warnings" in m else None),
    Column("sim_time_s", float),
    Column("wall_time_s", float),
    Column("node", str),  # the Ray node that ran it (its id's first 12 hex digits)
)
# Scalar metrics left out of the table: fixed by the sweep's specification (or a
# grid column when swept), or a derived constant of the scenario.
OMITTED = (
    "scenario",
    "model",
    "seed",
    "agents",
    "method",
    "mission",
    "iterations",
    "controller",
    "physics_dt_s",
    "arrival_radius",
    "reference_offset",
    "vehicle_radius",
    "min_obstacle_distance",  # min_obstacle_clearance plus the vehicle radius
    "setup_time_s",
    "collisions.events",
    "communication.link_drop_probability",
    "communication.horizon_iterations",
    "communication.not_jointly_connected_iterations",
    "communication.first_not_jointly_connected_iteration",
)


def row_from_metrics(metrics: dict) -> dict[str, Any]:
    """The table's columns (without grid values and seed) of a run's metrics."""
    return {c.name: c.get(metrics) for c in COLUMNS}


def _text(value: Any) -> str:
    """A cell: empty for None, true/false, floats exactly (repr round-trips)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _read(text: str, kind: type) -> Any:
    if text == "":
        return None
    if kind is bool:
        return text == "true"
    if kind is str:
        return text
    return int(text) if kind is int else float(text)


# --- the specification -------------------------------------------------------


def parse_seeds(spec: str | int | Iterable[int]) -> tuple[int, ...]:
    """Seeds from 'START:STOP' (STOP excluded), a comma list ('1,4,9') or a mix
    ('0:10,20'); or from an int or an iterable of ints."""
    if isinstance(spec, int) and not isinstance(spec, bool):
        spec = [spec]
    if isinstance(spec, str):
        seeds: list[int] = []
        for part in spec.split(","):
            part = part.strip()
            try:
                bounds = [int(x) for x in part.split(":")]
            except ValueError:
                bounds = []
            if len(bounds) not in (1, 2):
                raise SweepError(
                    f"--seeds {spec}: expected START:STOP or a comma list of seeds, e.g. 0:100"
                )
            if len(bounds) == 2 and bounds[1] <= bounds[0]:
                raise SweepError(f"--seeds {spec}: {part} is an empty range")
            seeds += range(*bounds) if len(bounds) == 2 else bounds
    else:
        seeds = list(spec)
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise SweepError(f"seeds: expected non-negative integers, got {s!r}")
    if not seeds:
        raise SweepError("seeds: no seeds given")
    if len(set(seeds)) != len(seeds):
        dup = next(s for s in seeds if seeds.count(s) > 1)
        raise SweepError(f"seeds: seed {dup} is given twice")
    return tuple(seeds)


def split_values(text: str) -> list[str]:
    """'3,5,8' or '[0,0,1],[0,0,2]' or '"a,b",c': commas outside brackets and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    parts.append(text[start:].strip())
    return parts


def parse_grid(items: Mapping[str, Iterable[Any]] | Iterable[str] | None) -> dict[str, list]:
    """{'swarm.agents': [4, 8]} from a mapping or from 'KEY=V1,V2' strings."""
    if items is None:
        return {}
    grid: dict[str, list] = {}
    pairs: Iterable[tuple[str, Any]]
    if isinstance(items, Mapping):
        pairs = items.items()
    else:
        pairs = []
        for item in items:
            if "=" not in item:
                raise SweepError(f"--grid {item}: expected KEY=V1,V2,..., e.g. swarm.agents=4,8")
            key, values = item.split("=", 1)
            texts = split_values(values)
            if any(t == "" for t in texts):
                raise SweepError(f"--grid {item}: an empty value")
            pairs.append((key.strip(), [parse_value(t) for t in texts]))
    for key, values in pairs:
        values = [values] if isinstance(values, str) else [_plain(v) for v in values]
        if key in grid:
            raise SweepError(f"--grid {key}: given twice")
        if key == "seed":
            raise SweepError("--grid seed: the seeds are --seeds")
        if not values:
            raise SweepError(f"--grid {key}: no values")
        for v in values:
            try:
                json.dumps(v, allow_nan=False)
            except (TypeError, ValueError):
                raise SweepError(
                    f"--grid {key}: {v!r} is not a number, text, bool or list"
                ) from None
        for i, v in enumerate(values):
            if any(_same(v, w) for w in values[:i]):
                raise SweepError(f"--grid {key}: {value_text(v)} is given twice")
        grid[key] = values
    return grid


def _plain(value: Any) -> Any:
    """numpy scalars as Python numbers (np.float64(3.0) -> 3.0)."""
    return value.item() if type(value).__module__ == "numpy" and hasattr(value, "item") else value


def _same(a: Any, b: Any) -> bool:
    """One value, however spelt: 3 and 3.0, [1, 2] and [1.0, 2.0] (not true and 1)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    return a == b


def same_spelling(grid: dict[str, list], earlier: Mapping[str, list]) -> dict[str, list]:
    """`grid` with each value that equals one of an earlier invocation's written
    as that one was (3 as 3.0), so that its runs are found in the table."""
    out = {}
    for key, values in grid.items():
        before = earlier.get(key, [])
        out[key] = [next((w for w in before if _same(v, w)), v) for v in values]
    return out


@dataclass(frozen=True)
class Run:
    cell: int  # index into Sweep.cells
    seed: int


@dataclass
class Sweep:
    """A sweep's specification; `Sweep.create` checks it and builds every cell's scenario."""

    scenario: str  # as given: a built-in name or a path
    raw: dict[str, Any]  # the scenario file's table
    label: str
    seeds: tuple[int, ...]
    grid: dict[str, list]
    model: str = "ideal"
    controller: str = "lqr"
    overrides: dict[str, Any] = field(default_factory=dict)  # applied to every run
    cells: list[dict[str, Any]] = field(default_factory=list)  # grid values per cell
    scenarios: list[Scenario] = field(default_factory=list, repr=False)

    @classmethod
    def create(
        cls,
        scenario: str | Path,
        *,
        seeds,
        grid=None,
        model: str = "ideal",
        controller: str = "lqr",
        overrides=None,
        derive: Callable[[dict[str, Any]], Mapping[str, Any]] | None = None,
    ) -> Sweep:
        from controllers import CONTROLLERS

        try:
            get_model(model)
        except ScenarioError as exc:
            raise SweepError(str(exc)) from None
        if controller not in CONTROLLERS:
            raise SweepError(CONTROLLERS.unknown(controller))
        raw, label = read_scenario(scenario)
        grid = parse_grid(grid)
        overrides = parse_overrides(overrides)
        for key in grid:
            if key in overrides:
                raise SweepError(f"--grid {key}: also given with --set")
        if "seed" in overrides:
            raise SweepError("--set seed: the seeds are --seeds")
        spec = cls(
            str(scenario), raw, label, parse_seeds(seeds), grid, model, controller, overrides
        )
        for values in itertools.product(*grid.values()):
            cell = dict(zip(grid, values, strict=True))
            extra = dict(derive(cell)) if derive is not None else {}
            spec.cells.append({**cell, **extra})
            spec.scenarios.append(spec._check_cell(cell, extra))
        return spec

    def _check_cell(self, cell: dict[str, Any], extra: dict[str, Any]) -> Scenario:
        where = ", ".join(f"{k}={value_text(v)}" for k, v in cell.items())
        try:
            scenario = build_scenario(self.raw, {**self.overrides, **cell, **extra}, self.label)
            vehicle = vehicle_path(scenario.swarm.vehicle)
            if vehicle.is_file() and not vehicle.is_absolute():
                swarm = dataclasses.replace(scenario.swarm, vehicle=str(vehicle.resolve()))
                scenario = scenario.replace(swarm=swarm)
            vehicle_radius(scenario)
            get_model(self.model).validate(scenario)
        except ScenarioError as exc:
            raise SweepError(f"grid cell {where}: {exc}" if where else str(exc)) from None
        return scenario

    @property
    def name(self) -> str:
        return str(self.raw.get("name") or Path(self.scenario).stem)

    def runs(self) -> list[Run]:
        return [Run(c, s) for c in range(len(self.cells)) for s in self.seeds]

    def key(self, run: Run) -> tuple[str, ...]:
        cell = self.cells[run.cell]
        return (*(value_text(cell[k]) for k in self.grid), str(run.seed))

    def columns(self) -> list[str]:
        return [*self.grid, "seed", *(c.name for c in COLUMNS)]

    def identity(self) -> dict[str, Any]:
        """What a sweep's table depends on, apart from which runs it holds."""
        return {
            "model": self.model,
            "controller": self.controller,
            "scenario_table": self.raw,
            "overrides": self.overrides,
            "grid_keys": list(self.grid),
            "columns": self.columns(),
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "format": SPEC_FORMAT,
            "scenario": self.scenario,
            "source": self.label,
            **self.identity(),
            "grid": self.grid,
            "seeds": list(self.seeds),
            "cells": self.cells,
            "versions": versions(),
        }


# --- one run, in a worker -------------------------------------------------


def run_one(scenario: Scenario, seed: int, model: str, controller: str) -> dict[str, Any]:
    """One run as a row of the table (without grid values). An exception is a
    row too (status "error"), so that a sweep never stops on one run."""
    try:
        result = simulate(scenario, model, seed=seed, controller=controller)
    except Exception as exc:  # noqa: BLE001 - the row says what went wrong
        return row_from_metrics({"status": "error", "error": one_line(exc)})
    return row_from_metrics(result.metrics)


def run_block(scenario: Scenario, seeds: list[int], controller: str) -> list[dict[str, Any]]:
    """A cell's physical runs for `seeds` as worlds of one scene
    (swarm_mj/sim/worlds.py): the rows `run_one` gives, one per seed. Should
    the block fail as a whole, each run is flown alone, its error its own row."""
    from swarm_mj.sim.simulate import with_seed
    from swarm_mj.sim.worlds import fly_worlds

    try:
        results = fly_worlds([with_seed(scenario, s) for s in seeds], controller, threads=1)
    except Exception:  # noqa: BLE001 - each run alone says which failed and why
        return [run_one(scenario, s, "physical", controller) for s in seeds]
    return [row_from_metrics(r.metrics) for r in results]


def _remote_runs(
    scenario: Scenario, seeds: list[int], model: str, controller: str
) -> list[dict[str, Any]]:
    """One task's rows: a block of physical runs (`run_block`), or one run."""
    import ray

    if len(seeds) > 1:
        rows = run_block(scenario, seeds, controller)
    else:
        rows = [run_one(scenario, seeds[0], model, controller)]
    node = ray.get_runtime_context().get_node_id()[:12]
    return [{**row, "node": node} for row in rows]


def blocks_of(todo: list[Run], model: str, cpus: int) -> list[list[Run]]:
    """The tasks of a sweep: physical runs of one cell in blocks of worlds
    (at most MAX_WORLDS; small enough that every CPU gets two), every other
    run alone."""
    from swarm_mj.sim.worlds import MAX_WORLDS

    if model != "physical":
        return [[run] for run in todo]
    cells: dict[int, list[Run]] = {}
    for run in todo:
        cells.setdefault(run.cell, []).append(run)
    size = max(1, min(MAX_WORLDS, -(-len(todo) // (2 * max(1, cpus)))))
    return [runs[i : i + size] for runs in cells.values() for i in range(0, len(runs), size)]


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# --- the sweep's folder ------------------------------------------------------


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a sweep's results.csv, typed (None for empty cells). Grid
    columns read as TOML values (4, 2.5, true, [1, 2]), else as text."""
    path = Path(path)
    kinds = {c.name: c.kind for c in COLUMNS}
    kinds["seed"] = int
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return [
            {
                k: _read(v, kinds[k]) if k in kinds else (parse_value(v) if v else None)
                for k, v in row.items()
            }
            for row in reader
        ]


class Table:
    """results.csv, appended one flushed row at a time. `fields`: the columns
    after the run's key (a study may add its own to COLUMNS)."""

    def __init__(self, path: Path, columns: list[str], fields: tuple[Column, ...] = COLUMNS):
        self.path, self.columns, self.fields = path, columns, fields
        self.rows: dict[tuple[str, ...], list[str]] = {}  # run key -> cells, in file order
        if path.exists():
            self._load()
        else:
            write_atomic(path, _csv_line(columns))

    def _load(self) -> None:
        lines = _complete_lines(self.path)
        if not lines or lines[0] != self.columns:
            raise SweepError(f"{self.path}: its columns are not this sweep's (use --force)")
        self.rows = _done_rows(lines)
        self._rewrite(list(self.rows))  # drop cut and retried rows before appending

    def _rewrite(self, keys: list[tuple[str, ...]]) -> None:
        text = _csv_line(self.columns) + "".join(_csv_line(self.rows[k]) for k in keys)
        write_atomic(self.path, text)

    def __contains__(self, key: tuple[str, ...]) -> bool:
        return key in self.rows

    def append(self, key: tuple[str, ...], row: dict[str, Any]) -> None:
        cells = [*key, *(_text(row.get(c.name)) for c in self.fields)]
        with self.path.open("a", newline="") as f:
            f.write(_csv_line(cells))
        self.rows[key] = cells

    def sort(self, order: list[tuple[str, ...]]) -> None:
        """Rows in `order` first, then any others (from earlier invocations)."""
        wanted = [k for k in order if k in self.rows]
        seen = set(wanted)
        self._rewrite(wanted + [k for k in self.rows if k not in seen])

    def row(self, key: tuple[str, ...], grid_values: Mapping[str, Any]) -> dict[str, Any]:
        """A row typed, its grid values the ones given (not read back from text)."""
        cells = self.rows[key]
        seed = self.columns.index("seed")
        typed = {
            c.name: _read(t, c.kind) for c, t in zip(self.fields, cells[seed + 1 :], strict=True)
        }
        return {**grid_values, "seed": int(cells[seed]), **typed}


def _complete_lines(path: Path) -> list[list[str]]:
    """The CSV's rows, without a last line cut by a crash (it has no newline)."""
    text = path.read_text()
    return list(csv.reader(io.StringIO(text[: text.rfind("\n") + 1])))


def _done_rows(lines: list[list[str]]) -> dict[tuple[str, ...], list[str]]:
    """The finished rows of a table (header first) by run key: whole, and not
    of a status that is run again."""
    header = lines[0]
    seed, status = header.index("seed"), header.index("status")
    return {
        (*cells[:seed], cells[seed]): cells
        for cells in lines[1:]
        if len(cells) == len(header) and cells[status] not in RETRIED
    }


def _csv_line(cells: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


_IDENTITY_WORDS = {
    "scenario_table": "scenario (the file's content differs)",
    "overrides": "set of --set values",
    "grid_keys": "set of --grid keys",
    "columns": "table layout (another swarm-mj version)",
}
# Files that do not make a folder someone else's: the CLI's traceback log.
_OURS = {"error.log"}


def read_saved_spec(out: Path) -> dict[str, Any] | None:
    """The sweep.json in `out`, or None without one."""
    saved = out / SPEC_FILE
    if not saved.is_file():
        return None
    try:
        old = json.loads(saved.read_text())
    except ValueError:
        old = None
    if not isinstance(old, dict):
        raise SweepError(f"{saved}: not a sweep specification (use --force)")
    return old


def prepare_out(out: Path, spec: Sweep, force: bool, old: dict | None) -> dict[str, Any]:
    """Check that `out` is new, empty, or holds this sweep (`old`, its sweep.json);
    returns the spec to save. With `force`, `out` must be empty or hold a sweep."""

    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out}: exists and is not a folder")
    others = [p.name for p in out.iterdir() if p.name not in _OURS] if out.is_dir() else []
    if others and not (out / SPEC_FILE).is_file():
        if force:
            raise SweepError(f"--out {out}: --force replaces a sweep, and this folder holds none")
        raise SweepError(f"--out {out}: a folder that does not hold a sweep (no {SPEC_FILE})")
    fresh = spec.to_json()
    fresh["invocations"] = []
    if force:
        if out.exists():
            check_replaceable(out)
        return fresh
    if old is None:
        return fresh
    for key, value in spec.identity().items():
        if old.get(key) != json.loads(json.dumps(value)):
            what = _IDENTITY_WORDS.get(key, key)
            raise SweepError(
                f"--out {out}: holds a sweep with another {what} (use another --out, or --force)"
            )
    # A cell run before must be the same scenario now (a `derive` that changed).
    before = {_cell_text(spec, c): c for c in old.get("cells", [])}
    for cell in spec.cells:
        earlier = before.get(_cell_text(spec, cell))
        if earlier is not None and earlier != json.loads(json.dumps(cell)):
            raise SweepError(
                f"--out {out}: holds a sweep whose cell {_cell_text(spec, cell)} had other "
                "derived values (use another --out, or --force)"
            )
    table = out / TABLE_FILE
    if table.is_file():
        lines = _complete_lines(table)
        if not lines or lines[0] != spec.columns():
            raise SweepError(f"{table}: its columns are not this sweep's (use --force)")
    fresh["invocations"] = old.get("invocations", [])
    return fresh


def _cell_text(spec: Sweep, cell: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={value_text(cell[k])}" for k in spec.grid) or "(no grid)"


@dataclass
class SweepResult:
    """What a sweep left: its folder, the rows of the runs it was asked for (in
    grid-and-seed order), how many it ran now and how many it found done, and
    notes (e.g. a table begun with other versions)."""

    out: Path
    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    wall_time_s: float
    summary: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def failed(self) -> int:
        return sum(r["status"] != "ok" for r in self.rows)


def default_out(scenario: str | Path, model: str) -> Path:
    return Path(f"sweep-{Path(str(scenario)).stem}-{model}")


def sweep(
    scenario: str | Path,
    *,
    seeds,
    grid=None,
    model: str = "ideal",
    controller: str = "lqr",
    overrides=None,
    out: str | Path | None = None,
    address: str | None = None,
    workers: int | None = None,
    force: bool = False,
    progress: bool = True,
    derive: Callable[[dict[str, Any]], Mapping[str, Any]] | None = None,
    summary: bool = True,
    command: str | None = None,
) -> SweepResult:
    """Run `scenario` for every grid cell and seed on Ray; see the module's docstring.

    `grid` maps dotted keys to lists of values (or is a list of 'KEY=V1,V2'
    strings); `overrides` apply to every run; `derive(cell)` may add overrides
    that follow from a cell's values (e.g. a start box that grows with
    swarm.agents). With Ray already initialised in this process the sweep uses
    that connection and leaves it open; otherwise it joins `address` or starts
    a local instance with `workers` CPUs (default: all) and shuts it down after.
    """
    start = time.perf_counter()
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise SweepError(f"--workers: expected a positive integer, got {workers!r}")
    out = Path(out) if out is not None else default_out(scenario, model)
    old = None if force else read_saved_spec(out)
    grid = parse_grid(grid)
    if old is not None and isinstance(old.get("grid"), dict):
        grid = same_spelling(grid, old["grid"])
    spec = Sweep.create(
        scenario,
        seeds=seeds,
        grid=grid,
        model=model,
        controller=controller,
        overrides=overrides,
        derive=derive,
    )
    saved = prepare_out(out, spec, force, old)
    runs = spec.runs()
    keys = [spec.key(r) for r in runs]
    # The runs done, read without changing the table (prepare_out checked its header).
    table_file = out / TABLE_FILE
    existing = (
        set() if force or not table_file.is_file() else _done_rows(_complete_lines(table_file))
    )
    todo = [r for r, k in zip(runs, keys, strict=True) if k not in existing]
    notes = []
    if old is not None and old.get("versions") != versions():
        notes.append(
            f"{out / TABLE_FILE}: begun with other versions ({_version_change(old)}); "
            "its earlier rows may differ from what these would give"
        )
    ray = _import_ray() if todo else None
    with _ray_session(ray, address, workers) as cpus:
        # Only now, with everything checked and Ray up, is the folder touched.
        if force and out.exists():
            import shutil

            shutil.rmtree(out)
        out.mkdir(parents=True, exist_ok=True)
        saved["invocations"].append(
            {
                "command": command or f"sweeps.sweep({spec.scenario!r}, ...)",
                "seeds": list(spec.seeds),
                "grid": spec.grid,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "runs": len(runs),
                "to_run": len(todo),
            }
        )
        write_atomic(out / SPEC_FILE, json.dumps(saved, indent=1) + "\n")
        table = Table(out / TABLE_FILE, spec.columns())
        todo = [r for r, k in zip(runs, keys, strict=True) if k not in table]
        if todo:
            (out / SUMMARY_FILE).unlink(missing_ok=True)  # stale until every run is done
            _execute(ray, spec, todo, table, cpus, address, workers, out, progress)
        table.sort(keys)
    rows = [
        table.row(k, {g: spec.cells[r.cell][g] for g in spec.grid})
        for r, k in zip(runs, keys, strict=True)
        if k in table
    ]
    wall = time.perf_counter() - start
    result = SweepResult(out, rows, len(todo), len(runs) - len(todo), wall, notes=notes)
    if summary:
        result.summary = write_summary(spec, rows, out)
    return result


def _version_change(old: dict) -> str:
    now, then = versions(), old.get("versions") or {}
    changed = [f"{k} {then.get(k)} -> {v}" for k, v in now.items() if then.get(k) != v]
    return ", ".join(changed)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise SweepError(f"sweeps run on Ray, which is not installed: {INSTALL_RAY}") from None
    return ray


def _check_address(address: str) -> None:
    """HOST:PORT must answer: Ray itself retries an unreachable one for minutes."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or "://" in address or not port.isdigit():
        return  # "auto", ray://..., or something Ray will refuse itself
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
    except OSError as exc:
        raise SweepError(
            f"--address {address}: no Ray cluster answers there ({exc.strerror or exc})"
        ) from None


class _ray_session:
    """Ray for the length of a sweep: an existing connection as it is, else a
    cluster at `address`, else a new local instance; yields the CPUs it has."""

    def __init__(self, ray, address: str | None, workers: int | None):
        self.ray, self.address, self.workers = ray, address, workers
        self.started = False

    def __enter__(self) -> int:
        ray = self.ray
        if ray is None:
            return 0
        if not ray.is_initialized():
            import logging

            options: dict[str, Any] = {
                "logging_level": logging.WARNING,
                "log_to_driver": False,
                "include_dashboard": False,
            }
            if self.address is None:
                # "local": a new instance, never a cluster someone started with
                # `ray start`; num_cpus None lets Ray count the CPUs this process may use.
                options.update(address="local", num_cpus=self.workers)
                options["object_store_memory"] = 256 * 1024**2  # rows are small
            else:
                _check_address(self.address)
                options["address"] = self.address
            handlers = _signal_handlers()
            try:
                ray.init(**options)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = f"--address {self.address}: " if self.address else ""
                raise SweepError(f"{where}cannot start or join Ray: {one_line(exc)}") from None
            finally:
                _restore(handlers)  # ray.init's SIGTERM handler exits without a word
            self.started = True
        return max(int(ray.cluster_resources().get("CPU", 1)), 1)

    def __exit__(self, *exc) -> None:
        if self.started:
            self.ray.shutdown()


def _execute(
    ray, spec: Sweep, todo: list[Run], table: Table, cpus, address, workers, out, progress
):
    """Submit the runs as tasks and append each row as it arrives. A local
    instance gets two runs per CPU in flight, so that none waits for the
    driver; on a cluster `workers`, when given, is the most in flight."""
    task = ray.remote(num_cpus=1, scheduling_strategy="SPREAD")(_remote_runs)
    scenarios = [ray.put(s) for s in spec.scenarios]
    window = workers if address is not None and workers else 2 * cpus
    pending: dict[Any, list[Run]] = {}
    queue = iter(blocks_of(todo, spec.model, cpus))
    bar = Progress(len(todo), f"sweep {spec.name} ({spec.model})") if progress else None
    before = len(table.rows)

    def submit() -> None:
        for block in itertools.islice(queue, window - len(pending)):
            seeds = [run.seed for run in block]
            ref = task.remote(scenarios[block[0].cell], seeds, spec.model, spec.controller)
            pending[ref] = block

    try:
        with _stop_signals() as stop:
            _wait_and_write(ray, pending, submit, table, spec, bar, stop)
    except KeyboardInterrupt:
        # The tasks still in flight end with the driver (Ray kills what an owner
        # that left had submitted), or with the local instance.
        raise SweepInterrupted(len(table.rows) - before, len(todo), out) from None
    finally:
        if bar is not None:
            bar.close()


def _wait_and_write(ray, pending: dict, submit, table: Table, spec: Sweep, bar, stop) -> None:
    done = 0
    for block, rows in ray_rows(ray, pending, submit, stop):
        # A task's rows: one per run, or one row (an error, a lost worker) for all.
        rows = rows if isinstance(rows, list) else [rows] * len(block)
        for run, row in zip(block, rows, strict=True):
            table.append(spec.key(run), row)
            done += 1
        if bar is not None:
            bar.update(done)


def ray_rows(ray, pending: dict, submit, stop):
    """Yield (what a task was submitted for, its row) as Ray tasks finish.
    `pending`: task ref -> what it runs, topped up by `submit()` after each
    wait; `stop` (`_stop_signals`' flag) is read between the short waits. A
    task that raised is a row with status "error", one whose worker or node
    died a row with status "lost"."""
    submit()
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
        for ref in ready:
            item = pending.pop(ref)
            try:
                row = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:  # raised outside run_one: every time
                row = {"status": "error", "error": one_line(exc.cause or exc)}
            except ray.exceptions.RayError as exc:  # the worker or node died
                row = {"status": "lost", "error": one_line(exc)}
            yield item, row
        if stop.is_set():
            raise KeyboardInterrupt
        submit()


def _signal_handlers() -> dict | None:
    if threading.current_thread() is not threading.main_thread():
        return None
    return {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}


def _restore(handlers: dict | None) -> None:
    for sig, handler in (handlers or {}).items():
        signal.signal(sig, signal.SIG_DFL if handler is None else handler)


@contextlib.contextmanager
def _stop_signals():
    """Ctrl-C and SIGTERM stop the sweep between rows: the handler only sets a
    flag that the loop reads between its (short) waits, since an exception
    raised inside one of Ray's calls can bring its core worker down. A second
    Ctrl-C stops at once. An ignored SIGINT (`nohup`, `&`) stays ignored; the
    handlers from before come back after, and a signal that came after the
    loop's last look at the flag still stops the sweep. Yields the flag."""
    flag = threading.Event()
    handlers = _signal_handlers()
    if handlers is None:
        yield flag
        return

    def stop(signum, frame):
        if flag.is_set():
            raise KeyboardInterrupt
        flag.set()

    signal.signal(signal.SIGTERM, stop)
    if handlers[signal.SIGINT] is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, stop)
    try:
        yield flag
    finally:
        _restore(handlers)
    if flag.is_set():  # the signal came after the loop's last look at the flag
        raise KeyboardInterrupt


def progress_note(result: SweepResult) -> str:
    """One line: how many runs, how many failed, and where the table is."""
    total = len(result.rows)
    return (
        f"{total} runs ({result.ran} run now, {result.skipped} already done), "
        f"{total - result.failed} ok, {result.failed} failed, in {result.wall_time_s:.1f} s; "
        f"table {result.out / TABLE_FILE}"
    )


__all__ = [
    "COLUMNS",
    "Sweep",
    "SweepError",
    "SweepInterrupted",
    "SweepResult",
    "read_table",
    "sweep",
]
