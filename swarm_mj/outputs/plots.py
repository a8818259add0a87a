"""Figures in the style of the paper's (matplotlib, written as PNG)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: figures are files
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from swarm_mj.sim.simulate import Result  # noqa: E402


def _box_faces(center, size):
    c, h = np.asarray(center), np.asarray(size) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    v = c + corners * h
    idx = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    return [v[i] for i in idx]


def _formation_outline(points: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Final positions ordered around their centroid (the formation's outline)."""
    c = points.mean(axis=0)
    angle = np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0])
    return points[np.argsort(angle)]


def plot_trajectories(result: Result, path: str | Path, *, title: str | None = None) -> Path:
    """3-D paths (Fig. 1, 3, 4): start and end markers, dashed paths, the final
    formation shape, the leader's reference path, and the obstacles."""
    traj, s = result.trajectory, result.scenario
    pos, leaders = traj["positions"], traj["leader"]
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    colors = plt.cm.tab10(np.arange(s.agents) % 10)
    for i in range(s.agents):
        ax.plot(
            *pos[:, i].T,
            "--",
            color=colors[i],
            lw=1.2,
            label=f"UAV {i}" if s.agents <= 10 else None,
        )
    ax.scatter(*pos[0].T, marker="*", s=90, color="tab:blue", label="start", depthshade=False)
    ax.scatter(*pos[-1].T, marker="s", s=50, color="tab:orange", label="end", depthshade=False)
    final_leader = int(leaders[-1])
    ax.scatter(
        *pos[-1, final_leader],
        marker="o",
        s=120,
        facecolor="none",
        edgecolor="gold",
        linewidth=2.5,
        label="final leader",
        depthshade=False,
    )
    if s.mission.kind == "tracking":
        ax.plot(*traj["leader_target"].T, ":", color="gold", lw=2, label="leader reference")
    if s.swarm.formation != "none" and s.agents >= 3:
        outline = _formation_outline(pos[-1, traj["active"][-1]], traj["slots"])
        ax.add_collection3d(Poly3DCollection([outline], alpha=0.25, facecolor="lightcoral"))
    _draw_obstacles(ax, s.all_obstacles)
    _equal_axes(ax, pos.reshape(-1, 3))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title or f"{s.name} ({result.model}, {s.planner.method}, seed {s.seed})")
    ax.legend(loc="upper left", fontsize=7)
    return _save(fig, path)


def _draw_obstacles(ax, obstacles) -> None:
    for o in obstacles:
        if o.kind == "box":
            ax.add_collection3d(
                Poly3DCollection(
                    _box_faces(o.center, o.size),
                    alpha=0.15,
                    facecolor="grey",
                    edgecolor="k",
                    linewidth=0.3,
                )
            )
        else:
            theta = np.linspace(0, 2 * np.pi, 30)
            z = np.array([o.center[2] - o.height / 2, o.center[2] + o.height / 2])
            xs = o.center[0] + o.radius * np.cos(theta)
            ys = o.center[1] + o.radius * np.sin(theta)
            ax.plot_surface(
                np.tile(xs, (2, 1)),
                np.tile(ys, (2, 1)),
                np.repeat(z[:, None], 30, 1),
                alpha=0.2,
                color="grey",
            )


def plot_from_above(result: Result, path: str | Path, *, title: str | None = None) -> Path:
    """The x-y plane seen from above: every agent's path, start and end markers,
    the mission's goal, and the obstacles' footprints (a field's layout)."""
    from matplotlib.patches import Circle, Rectangle

    traj, s = result.trajectory, result.scenario
    pos = traj["positions"]
    fig, ax = plt.subplots(figsize=(9, 6))
    for o in s.all_obstacles:
        if o.kind == "box":
            (cx, cy, _), (sx, sy, _) = o.center, o.size
            ax.add_patch(Rectangle((cx - sx / 2, cy - sy / 2), sx, sy, color="grey", alpha=0.6))
        else:
            ax.add_patch(Circle(o.center[:2], o.radius, color="grey", alpha=0.6))
    colors = plt.cm.tab10(np.arange(s.agents) % 10)
    for i in range(s.agents):
        ax.plot(*pos[:, i, :2].T, "--", color=colors[i], lw=1.0)
    ax.scatter(*pos[0, :, :2].T, marker="*", s=70, color="tab:blue", label="start", zorder=3)
    ax.scatter(*pos[-1, :, :2].T, marker="s", s=35, color="tab:orange", label="end", zorder=3)
    if s.mission.goal is not None:
        ax.scatter(*s.mission.goal[:2], marker="x", s=90, color="k", label="goal", zorder=3)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.set_title(title or f"{s.name} ({result.model}, seed {s.seed}), from above")
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


# Line style of each model in the comparison figures.
MODEL_STYLES = {"ideal": ":", "physical-lqr": "-", "physical-pid": "--"}


def plot_compare_trajectories(
    runs: Mapping[str, Result], path: str | Path, *, title: str = ""
) -> Path:
    """Fig. 1/3/4-style 3-D paths of several runs of one scenario on the same
    axes: a colour per vehicle, a line style per run, start (star) and end
    (square) markers, the ideal run's final formation shape and the obstacles."""
    first = next(iter(runs.values()))
    s = first.scenario
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    colors = plt.cm.tab10(np.arange(s.agents) % 10)
    pts = []
    for label, r in runs.items():
        traj = r.trajectory
        pos = traj["positions"]
        pts.append(pos.reshape(-1, 3))
        style = MODEL_STYLES.get(label, "-.")
        for i in range(s.agents):
            ax.plot(*pos[:, i].T, style, color=colors[i], lw=1.1)
        ax.plot([], [], style, color="k", label=label)  # one legend entry per run
        ax.scatter(*pos[-1].T, marker="s", s=30, color=colors, depthshade=False)
    pos0 = first.trajectory["positions"][0]
    ax.scatter(*pos0.T, marker="*", s=90, color=colors, label="start", depthshade=False)
    ax.scatter([], [], marker="s", s=30, color="grey", label="end")
    traj = first.trajectory
    if s.mission.kind == "tracking":
        ax.plot(
            *traj["leader_target"].T,
            "-",
            color="gold",
            lw=2.5,
            alpha=0.6,
            label="leader reference (ideal)",
        )
    if s.swarm.formation != "none" and s.agents >= 3:
        outline = _formation_outline(traj["positions"][-1, traj["active"][-1]], traj["slots"])
        ax.add_collection3d(Poly3DCollection([outline], alpha=0.25, facecolor="lightcoral"))
    _draw_obstacles(ax, s.all_obstacles)
    _equal_axes(ax, np.concatenate(pts))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title or s.name)
    ax.legend(loc="upper left", fontsize=7)
    return _save(fig, path)


def _curve_styles(labels: list[str]) -> dict[str, tuple]:
    """(colour, line style) per label: labels "GROUP, RUN" get a colour per group
    and the run's line style (MODEL_STYLES); other labels a colour each."""
    groups = list(dict.fromkeys(label.rsplit(", ", 1)[0] for label in labels))
    out = {}
    for n, label in enumerate(labels):
        group, _, run = label.rpartition(", ")
        if group:
            out[label] = (f"C{groups.index(group) % 10}", MODEL_STYLES.get(run, "-"))
        else:
            out[label] = (f"C{n % 10}", MODEL_STYLES.get(label, "-"))
    return out


def plot_deviation(
    deviations: Mapping[str, Mapping], dt: float, path: str | Path, *, title: str = ""
) -> Path:
    """Distance of each physical run's vehicles from their ideal counterparts
    against time: the mean over vehicles (solid) and the largest (thin)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for n, (label, d) in enumerate(deviations.items()):
        mean, top = np.asarray(d["per_iteration_mean"]), np.asarray(d["per_iteration_max"])
        t = np.arange(mean.size) * dt
        color = f"C{n}"
        ax.plot(t, mean, color=color, lw=1.6, label=f"{label}: mean over vehicles")
        ax.plot(t, top, color=color, lw=0.8, alpha=0.7, label=f"{label}: largest")
    threshold = next(iter(deviations.values()))["far_threshold"]
    ax.axhline(threshold, color="tab:red", ls="--", lw=1, label=f"{threshold:g} m")
    return _finish(fig, ax, path, "time [s]", "distance from the ideal run [m]", title)


def _equal_axes(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1.0)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(max(0.0, mid[2] - half), mid[2] + half)


def plot_formation_error(
    curves: Mapping[str, np.ndarray], path: str | Path, *, title: str = "Formation error"
) -> Path:
    """Mean formation error against iteration (Fig. 2), with the paper's 20% at
    iteration 20 and zero at iteration 50 marked. `curves`: label -> errors (K+1,)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    styles = _curve_styles(list(curves))
    for label, err in curves.items():
        color, style = styles[label]
        ax.plot(np.arange(len(err)), 100 * np.asarray(err), style, color=color, lw=1.5, label=label)
    _paper_marks(ax, "20% (paper, iteration 20)")
    return _finish(fig, ax, path, "iteration", "mean formation error [%]", title)


def plot_error_spread(errors: np.ndarray, path: str | Path, *, title: str) -> Path:
    """Median and 5-95% band of the formation error over many seeds (S, K+1)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    k = np.arange(errors.shape[1])
    lo, med, hi = np.percentile(100 * errors, [5, 50, 95], axis=0)
    ax.fill_between(k, lo, hi, alpha=0.3, label="5-95% of seeds")
    ax.plot(k, med, lw=1.8, label="median")
    _paper_marks(ax, "20%")
    ax.set_yscale("symlog", linthresh=1.0)
    return _finish(fig, ax, path, "iteration", "mean formation error [%]", title)


def _paper_marks(ax, label: str) -> None:
    """The paper's claim on the formation error: 20% at iteration 20, zero at 50."""
    ax.axvline(20, color="grey", ls=":", lw=1)
    ax.axvline(50, color="grey", ls=":", lw=1)
    ax.axhline(20, color="tab:red", ls="--", lw=1, label=label)


def _finish(fig, ax, path, xlabel: str, ylabel: str, title: str, legend_size=8, ncol=1) -> Path:
    """Labels, a floor at zero, grid and legend of a line plot; then save it."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size, ncol=ncol)
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_series(
    series: Mapping[str, np.ndarray],
    dt: float,
    path: str | Path,
    *,
    ylabel: str,
    title: str = "",
    start: float = 0.0,
) -> Path:
    """One curve per label against time (samples `dt` apart from `start`)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    styles = _curve_styles(list(series))
    for label, values in series.items():
        values = np.asarray(values)
        color, style = styles[label]
        t = start + np.arange(values.size) * dt
        ax.plot(t, values, style, color=color, lw=1.3, label=label)
    return _finish(fig, ax, path, "time [s]", ylabel, title, legend_size=7, ncol=2)
