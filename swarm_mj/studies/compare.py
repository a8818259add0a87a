"""The ideal (integrator) model against the physical model(s) on one scenario and seed.

    comparison = compare("tracking-sinusoidal", controllers=("lqr", "pid"))
    comparison.write("runs/sine-compare")   # report.md, comparison.json, figures, runs

The ideal model is run on the scenario *as flown*: with the speed bound the
physical model applies when the file sets none (`planner.max_speed`, see
swarm_mj/sim/physical.py), so the deviation between them measures the vehicles and
their controllers, not the bound.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers import CONTROLLERS
from swarm_mj.common.files import staged_folder
from swarm_mj.scenario import Scenario, ScenarioError, load_scenario
from swarm_mj.sim.models import model as get_model
from swarm_mj.sim.physical import FAR_FROM_REFERENCE, physical_defaults, physical_scenario
from swarm_mj.sim.simulate import Result, simulate, status_detail, with_seed


def run_label(model: str, controller: str | None = None) -> str:
    """ "ideal", "physical-lqr", "physical-pid": a run's name and folder."""
    return get_model(model).label(controller)


def deviation(ideal: dict, physical: dict, dt: float) -> dict[str, Any]:
    """How far each physical vehicle is from its ideal counterpart, at every
    planner iteration (positions x(k), (K+1, N, 3)), over vehicles active in both."""
    a, b = np.asarray(ideal["positions"]), np.asarray(physical["positions"])
    both = np.asarray(ideal["active"]) & np.asarray(physical["active"])
    dist = np.linalg.norm(b - a, axis=2)  # (K + 1, N)
    live = dist[both]
    k, agent = np.unravel_index(int(np.argmax(np.where(both, dist, -np.inf))), dist.shape)
    per_iteration = np.where(both, dist, np.nan)
    # The same with each run's centroid removed: the shape's own deviation, without
    # the drift of the whole swarm (a formation's place depends on the hand-overs).
    w = both[:, :, None]
    ca = (a * w).sum(axis=1, keepdims=True) / np.maximum(w.sum(axis=1, keepdims=True), 1)
    cb = (b * w).sum(axis=1, keepdims=True) / np.maximum(w.sum(axis=1, keepdims=True), 1)
    centred = np.linalg.norm((b - cb) - (a - ca), axis=2)[both]
    return {
        "mean_distance": float(live.mean()),
        "max_distance": float(live.max()),
        "max_at_iteration": int(k),
        "max_at_time_s": round(float(k * dt), 9),
        "max_agent": int(agent),
        "final_mean_distance": float(np.nanmean(per_iteration[-1])),
        "mean_distance_centred": float(centred.mean()),
        "far_share": float(np.mean(live > FAR_FROM_REFERENCE)),
        "far_threshold": FAR_FROM_REFERENCE,
        "per_iteration_mean": np.nanmean(per_iteration, axis=1).tolist(),
        "per_iteration_max": np.nanmax(per_iteration, axis=1).tolist(),
    }


def summary(result: Result) -> dict[str, Any]:
    """The numbers of a run the report tabulates (a subset of its metrics, plus
    the mean formation error and the convergence time)."""
    m = result.metrics
    err = m["formation_error"]
    conv = m["convergence_iteration"]
    dt = result.scenario.planner.dt
    c = m["collisions"]
    return {
        "status": m["status"],
        "status_detail": None if m["status"] == "ok" else status_detail(m),
        "warnings": m["warnings"],
        "formation_error_final": m["formation_error_final"],
        "formation_error_mean": None if err is None else float(np.mean(err)),
        "convergence_iteration": conv,
        "convergence_time_s": None if conv is None else round(conv * dt, 9),
        "min_interagent_distance": m["min_interagent_distance"],
        "min_obstacle_clearance": m["min_obstacle_clearance"],
        "collisions": c["agent_agent"] + c["agent_obstacle"] + c["ground"],
        "collisions_by_kind": {k: c[k] for k in ("agent_agent", "agent_obstacle", "ground")},
        "leader_tracking_rmse": m["leader_tracking_rmse"],
        "reference_offset": m["reference_offset"],
        "tracking_rmse": m.get("tracking_rmse"),
        "far_from_reference_share": m.get("far_from_reference_share"),
        "goal_reached": m["goal_reached"],
        "leader_goal_error": m["leader_goal_error"],
        "wall_time_s": m["wall_time_s"],
    }


@dataclass
class Comparison:
    """The runs of one comparison (label -> Result, "ideal" first) and the
    deviation of each physical run from the ideal one."""

    scenario: Scenario  # as flown
    runs: dict[str, Result]
    deviations: dict[str, dict[str, Any]]
    source: str  # the scenario as given: a built-in name or a path
    overrides: tuple[str, ...]
    # Planner values the file left unset that the physical model's defaults
    # filled in (the ideal run flies them too): {"max_speed": 1.5, ...}.
    physical_defaults: dict[str, float] = dataclasses.field(default_factory=dict)

    def commands(self) -> dict[str, str]:
        """The `swarm-mj run` command that gives each run's metrics on its own."""
        base = ["swarm-mj", "run", self.source]
        sets = [f"--set={o}" for o in self.overrides]
        for key, value in self.physical_defaults.items():  # for the ideal run
            sets.append(f"--set=planner.{key}={value!r}")
        out = {}
        for label, r in self.runs.items():
            model = ["--model", r.model]
            if get_model(r.model).controlled:
                model += ["--controller", r.metrics["controller"]]
            out[label] = shlex.join(base + model + ["--seed", str(self.scenario.seed)] + sets)
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario.name,
            "source": self.source,
            "seed": self.scenario.seed,
            "overrides": list(self.overrides),
            "runs": {label: summary(r) for label, r in self.runs.items()},
            "deviation_from_ideal": self.deviations,
            "commands": self.commands(),
            "resolved_scenario": self.scenario.to_dict(),
        }

    def write(self, out: str | Path, *, force: bool = False, videos=None, progress=False) -> Path:
        """Write report.md, comparison.json, the figures and each run's folder
        (metrics.json, trajectory.npz, and video.mp4 for the runs named in
        `videos`: {label: VideoOptions or a list of them}) into `out`, complete or not at all."""
        with staged_folder(out, force=force) as tmp:
            self.write_into(tmp, videos=videos or {}, progress=progress)
        return Path(out)

    def write_into(self, folder: Path, *, videos: dict, progress: bool = False) -> None:
        """As `write`, into an existing folder."""
        from swarm_mj.outputs import plots
        from swarm_mj.outputs.render import render_video, video_name

        written: dict[str, list] = {}
        for label, r in self.runs.items():
            (folder / label).mkdir()
            r.write(folder / label)
            plots.plot_trajectories(r, folder / label / "trajectories.png")
            written[label] = []
            options = videos.get(label, [])
            for opt in options if isinstance(options, list | tuple) else [options]:
                name = video_name(opt)
                render_video(
                    self.scenario,
                    r.trajectory,
                    folder / label / name,
                    opt,
                    label=label.replace("-", " "),
                    progress=progress,
                )
                written[label].append(name)
        figures = self.figures(folder)
        data = self.to_json()
        data["figures"] = figures
        data["videos"] = {k: [f"{k}/{n}" for n in v] for k, v in written.items() if v}
        (folder / "comparison.json").write_text(json.dumps(data, indent=2) + "\n")
        (folder / "report.md").write_text(report_markdown(data))

    def figures(self, folder: Path) -> dict[str, str]:
        from swarm_mj.outputs import plots

        s = self.scenario
        out = {"trajectories": "trajectories.png"}
        plots.plot_compare_trajectories(
            self.runs, folder / "trajectories.png", title=f"{s.name}, seed {s.seed}"
        )
        curves = {
            label: r.metrics["formation_error"]
            for label, r in self.runs.items()
            if r.metrics["formation_error"] is not None
        }
        if curves:
            out["formation_error"] = "formation_error.png"
            plots.plot_formation_error(
                curves, folder / "formation_error.png", title=f"{s.name}: formation error"
            )
        if self.deviations:
            out["deviation"] = "deviation.png"
            plots.plot_deviation(
                self.deviations,
                s.planner.dt,
                folder / "deviation.png",
                title=f"{s.name}: physical against ideal",
            )
        return out


def compare(
    scenario: str | Path,
    controllers: tuple[str, ...] = tuple(CONTROLLERS),
    *,
    seed: int | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    progress: bool = False,
) -> Comparison:
    """Run the ideal model and the physical model with each controller on the
    same scenario (a built-in name or a path) and seed."""
    for c in controllers:
        if c not in CONTROLLERS:
            raise ScenarioError(CONTROLLERS.unknown(c))
    overrides = tuple(overrides)
    loaded = load_scenario(scenario, list(overrides))
    if seed is not None:
        loaded = with_seed(loaded, seed)
    flown = physical_scenario(loaded)
    runs = {"ideal": simulate(flown, "ideal", progress=progress)}
    for c in controllers:
        label = run_label("physical", c)
        runs[label] = simulate(flown, "physical", controller=c, progress=progress)
    ideal = runs["ideal"].trajectory
    deviations = {
        label: deviation(ideal, r.trajectory, flown.planner.dt)
        for label, r in runs.items()
        if get_model(r.model).controlled
    }
    added = physical_defaults(loaded)
    return Comparison(flown, runs, deviations, str(scenario), overrides, added)


def cell(value, spec: str) -> str:
    """A table cell: "-" for a missing number, yes/no for a flag."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return format(value, spec)


# (row title, key, format) of the per-model table.
ROWS = (
    ("status", "status", ""),
    ("final formation error", "formation_error_final", ".4f"),
    ("mean formation error", "formation_error_mean", ".4f"),
    ("converged at iteration", "convergence_iteration", "d"),
    ("converged at time [s]", "convergence_time_s", ".1f"),
    ("min inter-agent distance [m]", "min_interagent_distance", ".3f"),
    ("min obstacle clearance [m]", "min_obstacle_clearance", ".3f"),
    ("collisions", "collisions", "d"),
    ("leader tracking RMSE [m]", "leader_tracking_rmse", ".4f"),
    ("hand-over offset of the reference [m]", "reference_offset", ".3f"),
    ("vehicle tracking RMSE [m]", "tracking_rmse", ".4f"),
    (f"samples > {FAR_FROM_REFERENCE:g} m from reference", "far_from_reference_share", ".1%"),
    ("goal reached", "goal_reached", ""),
    ("leader goal error [m]", "leader_goal_error", ".3f"),
    ("wall time [s]", "wall_time_s", ".2f"),
)


def _step(planner: dict[str, Any]) -> str:
    return "the method's default" if planner["step"] is None else format(planner["step"], "g")


def report_markdown(data: dict[str, Any]) -> str:
    """report.md from `Comparison.to_json()` (plus its figures and videos)."""
    labels = list(data["runs"])
    lines = [
        f"# {data['scenario']}: ideal against physical",
        "",
        f"Seed {data['seed']}. The ideal model flies the scenario as the physical model "
        "does, with the same speed bound "
        f"({data['resolved_scenario']['planner']['max_speed']:g} m/s) and planner step "
        f"({_step(data['resolved_scenario']['planner'])}), so the deviation below "
        "is the vehicles' and controllers' own.",
        "",
        "## Per model",
        "",
        "| | " + " | ".join(labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for title, key, spec in ROWS:
        cells = [cell(data["runs"][label][key], spec) for label in labels]
        if key == "status":  # where and when it went wrong
            details = [data["runs"][label].get("status_detail") for label in labels]
            cells = [f"{c} ({d})" if d else c for c, d in zip(cells, details, strict=True)]
        lines.append(f"| {title} | " + " | ".join(cells) + " |")
    for label in labels:
        for warning in data["runs"][label].get("warnings", []):
            lines.append(f"\nWarning ({label}): {warning}")
    lines += [
        "",
        "Formation error: mean over pairs of | ||x_i - x_j|| - d_ij | / d_ij at each iteration; "
        "converged: from the first iteration after which it stays below 1%. "
        "Vehicle tracking RMSE: every vehicle against its reference at the physics rate "
        "(physical model only; the ideal model reaches each waypoint exactly).",
        "",
    ]
    dev = data["deviation_from_ideal"]
    if dev:
        lines += [
            "## Deviation of each physical run from the ideal one",
            "",
            "Distance between corresponding vehicles at each planner iteration. Each leader "
            "switch moves the mission's reference by the displacement between the old and "
            "the new leader's last waypoints (the paper's relative hand-over), so a swarm "
            "that lags its waypoints ends up with a differently shifted path (see the "
            "hand-over offset above): the last column removes each run's centroid first, "
            "leaving the deviation of the shape itself.",
            "",
            "| run | mean [m] | max [m] | max at | final mean [m] | share > "
            f"{next(iter(dev.values()))['far_threshold']:g} m | mean, centroids aligned [m] |",
            "|---|---|---|---|---|---|---|",
        ]
        for label, d in dev.items():
            lines.append(
                f"| {label} | {d['mean_distance']:.3f} | {d['max_distance']:.3f} | "
                f"UAV {d['max_agent']}, iteration {d['max_at_iteration']} | "
                f"{d['final_mean_distance']:.3f} | {d['far_share']:.1%} | "
                f"{d['mean_distance_centred']:.3f} |"
            )
        lines.append("")
    lines += ["## Figures", ""]
    for key, name in data.get("figures", {}).items():
        lines += [f"![{key}]({name})", ""]
    videos = data.get("videos", {})
    if videos:
        lines += ["## Videos", ""]
        for label, names in videos.items():
            lines += [f"- {label}: " + ", ".join(f"[{Path(n).name}]({n})" for n in names)]
        lines.append("")
    lines += ["## Each run on its own", ""]
    for label, cmd in data["commands"].items():
        lines += [f"- {label} (`{label}/`): `{cmd}`"]
    lines.append("")
    return "\n".join(lines)
