"""Running a scenario on a model (swarm_mj/sim/models.py), and the result it returns."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_mj.common.errors import UserClassError
from swarm_mj.common.files import staged_folder
from swarm_mj.common.progress import Progress
from swarm_mj.planning.planner import Planner, narrow_gaps, obstacle_set
from swarm_mj.planning.trajectories import duration
from swarm_mj.scenario import Scenario, ScenarioError, load_scenario
from swarm_mj.scenario.vehicle_size import vehicle_radius as read_vehicle_radius
from swarm_mj.sim import metrics as m
from swarm_mj.sim.models import MODELS  # noqa: F401  (re-exported: `choices=MODELS`)
from swarm_mj.sim.models import model as get_model
from swarm_mj.sim.runs import fly
from swarm_mj.sim.stall import arrival_radius
from swarm_mj.sim.start import initial_positions
from swarm_mj.sim.streams import STREAM_START, random_streams


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM under the CLI) during a run. `result` is the partial
    run, its status "interrupted" and its trajectory cut at the last complete
    iteration; None when no iteration had completed."""

    def __init__(self, result: Result | None):
        super().__init__()
        self.result = result


def versions() -> dict[str, str]:
    """The versions a result depends on (bit-identical only for the same ones)."""
    import platform

    import mujoco
    import scipy

    from swarm_mj.common.version import __version__

    return {
        "swarm_mj": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "mujoco": mujoco.__version__,
    }


@dataclass
class Result:
    """A finished run: the scenario, its metrics (JSON-ready) and the recorded trajectory."""

    scenario: Scenario
    model: str
    metrics: dict[str, Any]
    trajectory: dict[str, np.ndarray] = field(repr=False)

    def save(self, out_dir: str | Path, *, force: bool = False) -> Path:
        """Write `metrics.json` and `trajectory.npz` into `out_dir`.

        Written into a temporary folder beside it and moved into place when
        complete, so an interrupted save leaves nothing half-written. An existing
        folder is replaced only with `force`.
        """
        with staged_folder(out_dir, force=force) as tmp:
            self.write(tmp)
        return Path(out_dir)

    @classmethod
    def load(cls, folder: str | Path) -> Result:
        """A saved run (`metrics.json` and `trajectory.npz` in `folder`)."""
        from swarm_mj.scenario import from_dict

        folder = Path(folder)
        for name in ("metrics.json", "trajectory.npz"):
            if not (folder / name).is_file():
                raise ScenarioError(f"{folder}: no {name} (not a saved run)")
        try:
            metrics = json.loads((folder / "metrics.json").read_text())
            raw = dict(metrics["resolved_scenario"])
        except (ValueError, KeyError, TypeError):
            raise ScenarioError(f"{folder / 'metrics.json'}: not the metrics of a run") from None
        raw.pop("source", None)
        # A user's planner need not be importable where a saved run is read.
        scenario = from_dict(raw, source=str(folder / "metrics.json"), imports=False)
        with np.load(folder / "trajectory.npz") as t:
            trajectory = {key: t[key] for key in t.files}
        return cls(
            scenario=scenario, model=metrics["model"], metrics=metrics, trajectory=trajectory
        )

    def write(self, folder: str | Path) -> None:
        """Write `metrics.json` and `trajectory.npz` into an existing `folder`."""
        folder = Path(folder)
        (folder / "metrics.json").write_text(json.dumps(self.metrics, indent=2) + "\n")
        np.savez_compressed(folder / "trajectory.npz", **self.trajectory)


def vehicle_radius(scenario: Scenario) -> float:
    """The collision radius (m) of the scenario's vehicle; refuses a safety
    distance below the vehicle's diameter."""
    radius = read_vehicle_radius(scenario.swarm.vehicle, scenario.source)
    if scenario.swarm.safety_distance < 2.0 * radius:
        raise ScenarioError(
            f"{scenario.source}: swarm.safety_distance: {scenario.swarm.safety_distance:g} m is "
            f"less than the vehicle's diameter ({2.0 * radius:.3g} m)"
        )
    return radius


def with_seed(scenario: Scenario, seed: int) -> Scenario:
    """The scenario with its seed replaced (a non-negative integer)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"seed: expected a non-negative integer, got {seed!r}")
    return scenario.replace(seed=seed)


def simulate(
    scenario: Scenario | str | Path,
    model: str = "ideal",
    *,
    seed: int | None = None,
    overrides: dict[str, Any] | list[str] | None = None,
    controller: Any = "lqr",
    progress: bool = False,
    planner: type | object | None = None,
) -> Result:
    """Run a scenario and return its `Result`.

    `scenario` is a `Scenario`, a built-in name or a TOML path; `overrides` are
    dotted keys applied when loading by name or path; `seed` replaces the
    scenario's seed; `controller` flies the physical model: a built-in's name
    (`controllers.CONTROLLERS`) or a user's controller
    (`controllers.interface.SwarmController`): `"package.module:ClassName"`, the
    class, or an instance built for this run's N and physics step; `progress`
    shows a progress bar on a terminal. `planner`: the planning method instead
    of the scenario's `planner.method`: a class (built as the scenario's would
    be, with its `[planner.params]`) or a ready instance (its state carries
    over if it is used twice); the scenario then names it `module:ClassName`.
    """
    t_setup = time.perf_counter()
    scenario = loaded(scenario, overrides, seed)
    if planner is not None:
        scenario = with_planner(scenario, planner)
    entry = get_model(model)

    run = open_run(scenario, entry, controller, planner)
    scenario = run.scenario
    # Composing and compiling the scene and designing the controller are set-up,
    # not the loop (at N = 64 they take longer than 2 s of flight).
    setup_s = time.perf_counter() - t_setup

    bar = None
    if progress:
        bar = Progress(scenario.iterations, f"{scenario.name} ({model})", weight=entry.weight)
    t_loop = time.perf_counter()
    try:
        fly(run, scenario.iterations, bar)
    finally:
        if bar is not None:
            bar.close()
    wall_s = time.perf_counter() - t_loop
    return finish(run, model, setup_s=setup_s, wall_s=wall_s)


def loaded(scenario: Scenario | str | Path, overrides=None, seed: int | None = None) -> Scenario:
    """A `Scenario`, a built-in name or a TOML path as a `Scenario`, with the
    `overrides` (dotted keys, when loading by name or path) and `seed`."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    elif overrides:
        raise ValueError("overrides apply when loading: pass a name or path, or use load_scenario")
    return scenario if seed is None else with_seed(scenario, seed)


def open_run(scenario: Scenario, entry, controller: Any = "lqr", planner=None):
    """The model `entry`'s run of a loaded scenario (swarm_mj/sim/runs.py), at
    its iteration 0: the scenario checked and prepared for the model, its
    random streams and start positions. `run.scenario` is the scenario as
    flown, `run.radius` the vehicle's collision radius."""
    scenario, radius, streams, x = start_of(scenario, entry)
    run = entry.open(scenario, x, streams, controller, planner)
    run.radius = radius
    return run


def start_of(scenario: Scenario, entry) -> tuple:
    """(the scenario as the model `entry` flies it, the vehicle's collision
    radius, the run's random streams, x(0) (N, 3) m)."""
    radius = vehicle_radius(scenario)
    scenario = entry.prepare(scenario)
    streams = random_streams(scenario.seed)
    return scenario, radius, streams, initial_positions(scenario, streams[STREAM_START], radius)


def finish(run, model: str, *, setup_s: float | None = None, wall_s: float | None = None) -> Result:
    """The `Result` of a run: its metrics scored on what it completed (as
    `simulate` scores it). Interrupted: raised with the partial result."""
    scenario = run.scenario
    trajectory, planner, status, contacts, extra = run.outcome()
    if status["status"] == "interrupted" and status["iterations_completed"] == 0:
        raise Interrupted(None)
    if status["status"] == "error" and status["iterations_completed"] == 0:
        # Nothing completed to keep: the user's class cannot fly this scenario.
        raise UserClassError(f"{scenario.source}: {status['error']} (at iteration 0)")
    metrics = score(scenario, model, planner, trajectory, run.radius, contacts, status)
    metrics.update(extra)
    metrics["warnings"] = planner.notes + run_warnings(scenario, model, metrics)
    metrics.update(setup_time_s=setup_s, wall_time_s=wall_s)
    result = Result(scenario=scenario, model=model, metrics=metrics, trajectory=trajectory)
    if status["status"] == "interrupted":
        raise Interrupted(result)
    return result


def with_planner(scenario: Scenario, planner: type | object) -> Scenario:
    """The scenario naming `planner` (a class or an instance) as its method."""
    from dataclasses import replace

    from swarm_mj.planning.methods import METHODS, method_name

    name = method_name(planner)
    if not callable(getattr(planner, "step", None)):
        raise UserClassError(f"planner: {name}: has no step(obs) method (planning/interface.py)")
    if name in METHODS and scenario.planner.params:
        raise ScenarioError(
            f"{scenario.source}: planner.params: the built-in method {name!r} takes no params"
        )
    return scenario.replace(planner=replace(scenario.planner, method=name))


def final_target(scenario: Scenario, planner: Planner) -> np.ndarray:
    """Where the leader should be at the end of the mission (after hand-overs)."""
    ms = scenario.mission
    if ms.kind == "tracking":
        t_end = duration(planner.path_start, np.asarray(ms.end, float), ms.speed)
        return planner.reference(int(np.ceil(t_end / planner.dt))) + planner.offset
    if ms.kind == "formation":
        point = planner.anchor if ms.goal is None else np.asarray(ms.goal, float)
        return point + planner.offset
    return np.asarray(ms.goal, float) + planner.offset


def score(
    scenario: Scenario,
    model: str,
    planner: Planner,
    traj: dict[str, np.ndarray],
    radius: float,
    contacts: dict | None = None,
    status: dict | None = None,
) -> dict[str, Any]:
    """The metrics of a recorded run (docs/metrics.md lists every key).

    `contacts`: collisions counted by the physics (MuJoCo's contacts); without
    them they are counted from the vehicle spheres along the trajectory.
    `status`: how the run ended ("ok", "interrupted", "diverged", or a vehicle
    that "flipped", with where and when); a collision or ground contact of a
    live vehicle that came first becomes the status.
    """
    ms, sw = scenario.mission, scenario.swarm
    pos, active = traj["positions"], traj["active"]
    obstacles = obstacle_set(scenario, known_only=False)
    final_leader = int(traj["leader"][-1])

    if sw.formation == "none":
        error, conv = None, None
    else:
        error = m.formation_error(pos, planner.desired, active)
        conv = m.convergence_iteration(error)
    obst = m.obstacle_distance(pos, obstacles)
    obst_min = float(np.where(active, obst, np.inf).min())
    goal = final_target(scenario, planner)
    leader_err = float(np.linalg.norm(pos[-1, final_leader] - goal))
    # The swarm has arrived when the leader is at its target, every active agent
    # is within the arrival radius of it, and the swarm is still one graph.
    spread = float(np.linalg.norm(pos[-1, active[-1]] - goal, axis=1).max())
    arrival = arrival_radius(scenario, planner.slots, final_leader)
    reached = leader_err <= ms.tolerance and spread <= arrival and bool(traj["connected"][-1])
    lead_idx = traj["leader"]
    tracking = pos[1:][np.arange(lead_idx.size), lead_idx] - traj["leader_target"]
    status = status or {"status": "ok"}
    done = status.get("iterations_completed", lead_idx.size)
    if contacts is None:
        contacts = m.collisions(pos, active, radius, obst, scenario.planner.dt)
    outcome = run_status(status, contacts)

    return {
        "scenario": scenario.name,
        "model": model,
        "seed": scenario.seed,
        "agents": scenario.agents,
        "method": scenario.planner.method,
        "mission": ms.kind,
        **outcome,
        "warnings": [],  # run_warnings, once the model's own metrics are in
        "iterations": scenario.iterations,
        "iterations_completed": done,
        "formation_error": None if error is None else error.tolist(),
        "formation_error_final": None if error is None else float(error[-1]),
        "formation_error_mean": None if error is None else float(error.mean()),
        "convergence_iteration": conv,
        "min_interagent_distance": float(m.min_pair_distance(pos, active).min()),
        "min_obstacle_distance": obst_min if np.isfinite(obst_min) else None,
        "min_obstacle_clearance": obst_min - radius if np.isfinite(obst_min) else None,
        "collisions": contacts,
        "communication": communication_metrics(scenario, traj),
        "goal_reached": bool(reached),
        "leader_goal_error": leader_err,
        "swarm_spread": spread,
        "arrival_radius": arrival,
        "reference_offset": float(np.linalg.norm(planner.offset)),
        "leader_tracking_rmse": float(np.sqrt(np.mean(np.sum(tracking**2, axis=1)))),
        "leader_switches": int(np.count_nonzero(np.diff(lead_idx))),
        "final_leader": final_leader,
        "disconnected_iterations": int(np.count_nonzero(~traj["connected"])),
        "single_file_iterations": int(np.count_nonzero(traj["single_file"])),
        "vehicle_radius": radius,
        "sim_time_s": done * scenario.planner.dt,
        "wall_time_s": None,
        "setup_time_s": None,
        "versions": versions(),
        "resolved_scenario": scenario.to_dict(),
    }


# What ends a run, or a vehicle's part in it, most severe first: a run that
# stopped says why; otherwise the first thing that went wrong, in time.
_STOPPED = ("interrupted", "diverged", "error", "stalled")
_CONTACT_STATUS = {"agent_agent": "collision", "agent_obstacle": "collision", "ground": "ground"}


def run_status(status: dict, contacts: dict) -> dict[str, Any]:
    """The metrics' status keys: `status`, and for a failure the `iteration`,
    `agent`, `time_s` and, where known, the `position`, and for a contact its
    `kind` and the agents `involved`. A run that stopped (interrupted,
    diverged, a user's code raised: error) keeps what had gone wrong before as `first_failure`."""
    if status["status"] in _STOPPED:
        out = {k: v for k, v in status.items() if k != "first_failure"}
        earlier = _first_failure(status.get("first_failure") or {"status": "ok"}, contacts)
        if earlier["status"] != "ok" and ("time_s" not in out or earlier["time_s"] < out["time_s"]):
            out["first_failure"] = earlier
        return out
    return _first_failure(status, contacts)


def _first_failure(status: dict, contacts: dict) -> dict[str, Any]:
    candidates = [] if status["status"] == "ok" else [dict(status)]
    if contacts["events"]:
        first = contacts["events"][0]  # in time order
        candidates.append(
            {
                "status": _CONTACT_STATUS[first["kind"]],
                "kind": first["kind"],
                "iteration": first["iteration"],
                "agent": first["agents"][0],
                "involved": first["agents"],
                "time_s": first["time_s"],
                "position": first["position"],
            }
        )
    if not candidates:
        return {"status": "ok"}
    return min(candidates, key=lambda c: c["time_s"])


def status_detail(m: dict) -> str:
    """Where and when a run went wrong, from its metrics: 'agent 1, iteration 72, ...'."""
    parts = []
    if m.get("status") == "stalled":
        parts.append(
            f"no progress from iteration {m['last_progress']} to {m['stalled_at']} "
            f"of {m['iterations']}"
        )
        parts.append("agents " + ", ".join(str(a) for a in m["stalled_agents"]))
        parts.append("swarm centroid at ({:.2f}, {:.2f}, {:.2f}) m".format(*m["place"]))
        if m.get("held_by"):
            parts.append("the leader held by " + _obstacles_named(m["held_by"]))
    if "kind" in m:
        parts.append(m["kind"].replace("_", "-"))
    if "involved" in m and len(m["involved"]) > 1:
        parts.append("agents " + " and ".join(str(a) for a in m["involved"]))
    elif "agent" in m:
        parts.append(f"agent {m['agent']}")
    if "iteration" in m:
        parts.append(f"iteration {m['iteration']}")
    if "error" in m:
        parts.append(m["error"])
    if "iterations_completed" in m and m["status"] in ("interrupted", "error"):
        parts.append(f"after {m['iterations_completed']} of {m['iterations']} iterations")
    if "time_s" in m:
        parts.append(f"t = {m['time_s']:g} s")
    if m.get("position") is not None:
        parts.append("at ({:.2f}, {:.2f}, {:.2f}) m".format(*m["position"]))
    return ", ".join(parts)


def communication_metrics(scenario: Scenario, traj: dict[str, np.ndarray]) -> dict[str, Any]:
    """Links that carried messages, and joint connectivity over the horizon."""
    joint = traj["jointly_connected"]
    horizon = scenario.faults.connectivity_horizon
    bad = np.flatnonzero(~joint)
    in_range = int(traj["links"].sum())
    judged = joint.size >= horizon  # a run shorter than the horizon is not judged
    return {
        "link_drop_probability": scenario.faults.link_drop_probability,
        "delivered_link_share": float(traj["links_up"].sum() / in_range) if in_range else None,
        "horizon_iterations": horizon,
        "jointly_connected": bool(bad.size == 0) if judged else None,
        "not_jointly_connected_iterations": int(bad.size),
        "first_not_jointly_connected_iteration": int(bad[0]) if bad.size else None,
    }


def _obstacles_named(names: list[str]) -> str:
    return ("obstacle " if len(names) == 1 else "obstacles ") + ", ".join(names)


GAPS_NAMED = 3  # the narrowest gaps a warning names


def gap_warnings(scenario: Scenario) -> list[str]:
    """Listed obstacles closer to each other than twice the safety distance:
    the safety filter keeps every waypoint that far from each, so no waypoint
    passes between them (generated fields refuse such gaps themselves)."""
    safety = scenario.swarm.safety_distance
    shut = narrow_gaps(scenario, 2.0 * safety)
    if not shut:
        return []
    named = ", ".join(f"{a} and {b} {w:.2f} m" for a, b, w in shut[:GAPS_NAMED])
    more = f" (and {len(shut) - GAPS_NAMED} more)" if len(shut) > GAPS_NAMED else ""
    return [
        f"known obstacles closer together than twice swarm.safety_distance ({2 * safety:g} m), "
        f"between which the safety filter leaves no room for a waypoint: {named}{more}"
    ]


def stall_warnings(scenario: Scenario, metrics: dict[str, Any]) -> list[str]:
    """Why a stalled run's leader is held, where the scenario can say: a gap
    the safety filter shuts, or a straight route into obstacles."""
    if metrics.get("status") != "stalled" or not metrics.get("held_by"):
        return []
    safety = scenario.swarm.safety_distance
    gap = metrics.get("narrow_gap")
    if gap is not None:
        text = (
            f"the swarm stalled at a {gap['width_m']:.2f} m gap between obstacles "
            f"{gap['between'][0]} and {gap['between'][1]}, narrower than twice "
            f"swarm.safety_distance ({2 * safety:g} m): the safety filter keeps every waypoint "
            f"{safety:g} m from each known obstacle; lower swarm.safety_distance (its "
            "default grows with the vehicle) or widen the gap"
        )
    else:
        text = f"the swarm stalled with its leader held by {_obstacles_named(metrics['held_by'])}"
    if scenario.planner.route == "direct":
        text += (
            '; its leader steers straight at the goal (planner.route = "direct", the '
            'paper\'s), and planner.route = "planned" finds a way round the known obstacles '
            "where there is one"
        )
    return [text]


def run_warnings(scenario: Scenario, model: str, metrics: dict[str, Any]) -> list[str]:
    """What a reader of the numbers must know: assumptions the run broke, faults
    that the model does not represent or rounded, and MuJoCo's own warnings."""
    out = []
    c = metrics["communication"]
    f = scenario.faults
    lossy = f.link_drop_probability > 0 or bool(f.blackout)
    if c["jointly_connected"] is None and lossy:
        out.append(
            f"the run is shorter than faults.connectivity_horizon ({c['horizon_iterations']} "
            "iterations): joint connectivity under link loss was not judged"
        )
    if c["jointly_connected"] is False:
        out.append(
            f"the union of the communication graphs over {c['horizon_iterations']} iterations "
            f"was disconnected at {c['not_jointly_connected_iterations']} iterations, from "
            f"iteration {c['first_not_jointly_connected_iteration']}: consensus is not "
            "guaranteed there (faults.connectivity_horizon)"
        )
    out += get_model(model).warnings(scenario)
    out += gap_warnings(scenario)
    out += stall_warnings(scenario, metrics)
    applied = metrics.get("measurement_delay_s")
    if applied is not None and abs(applied - f.measurement_delay) > 1e-12:
        out.append(
            f"faults.measurement_delay: {f.measurement_delay:g} s was applied as "
            f"{metrics['measurement_delay_steps']} physics steps ({applied:g} s)"
        )
    for name, count in metrics.get("mujoco_warnings", {}).items():
        out.append(f"MuJoCo warned {count} times: {name}")
    return out
