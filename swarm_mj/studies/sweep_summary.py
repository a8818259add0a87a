"""A sweep's summary: success rate and mean / median / 95th percentile of the
main metrics per grid cell (summary.md), and one figure per swept parameter."""

from __future__ import annotations

import itertools
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from swarm_mj.common.files import write_atomic
from swarm_mj.sim.models import model as get_model

TABLE_FILE, SUMMARY_FILE = "results.csv", "summary.md"  # in a sweep's folder


def value_text(value: Any) -> str:
    """A grid value as its column shows it (and as a run's key holds it)."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return json.dumps(value, separators=(",", ":"))


# The metrics summarised, when any run of the sweep has them.
MAIN = (
    ("convergence_iteration", "convergence iteration (converged runs)", "{:.1f}"),
    ("formation_error_final", "final formation error", "{:.3g}"),
    ("formation_error_mean", "formation error, mean over the run", "{:.3g}"),
    ("min_interagent_distance", "minimum inter-agent distance (m)", "{:.3f}"),
    ("collisions", "collisions per run", "{:.2f}"),
    ("leader_tracking_rmse", "leader tracking RMSE (m)", "{:.3f}"),
    ("tracking_rmse", "physical tracking RMSE against the reference (m)", "{:.3f}"),
    ("wall_time_s", "wall time per run (s)", "{:.2f}"),
)
MAX_LINES = 10  # lines per panel before the other parameters are pooled


def stats(values: list[float]) -> dict[str, float] | None:
    """n, mean, median and 95th percentile (numpy's linear interpolation)."""
    if not values:
        return None
    a = np.asarray(values, float)
    return {
        "n": a.size,
        "mean": float(a.mean()),
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
    }


def _values(rows: list[dict], key: str) -> list[float]:
    return [float(r[key]) for r in rows if r.get(key) is not None]


def _cells(spec, rows: list[dict]) -> list[tuple[dict[str, Any], list[dict]]]:
    """(grid values, rows) per cell, in the grid's order; empty cells left out."""

    keys = list(spec.grid)
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(value_text(r[k]) for k in keys), []).append(r)
    out = []
    for cell in spec.cells:
        values = {k: cell[k] for k in keys}
        got = groups.get(tuple(value_text(v) for v in values.values()))
        if got:
            out.append((values, got))
    return out


def _share(rows: list[dict], test) -> float:
    return sum(1 for r in rows if test(r)) / len(rows)


def _present(rows: list[dict]) -> list[tuple[str, str, str]]:
    return [m for m in MAIN if any(r.get(m[0]) is not None for r in rows)]


def summary_markdown(spec, rows: list[dict], figures: list[str]) -> str:

    keys = list(spec.grid)
    cells = _cells(spec, rows)
    seeds = spec.seeds
    if len(seeds) > 1 and list(seeds) == list(range(seeds[0], seeds[-1] + 1)):
        seed_text = f"seeds {seeds[0]} to {seeds[-1]}"
    else:
        seed_text = (
            "seeds " + ", ".join(map(str, seeds[:10])) + (", ..." if len(seeds) > 10 else "")
        )
    model = get_model(spec.model).label(spec.controller, sep=", ")
    lines = [
        f"# Sweep: {spec.name} ({model})",
        "",
        f"{len(rows)} runs: {len(cells)} grid cells x {len(seeds)} seeds ({seed_text}).",
    ]
    if spec.overrides:
        sets = ", ".join(f"`{k}={value_text(v)}`" for k, v in spec.overrides.items())
        lines.append(f"Every run: {sets}.")
    lines += [
        f"The runs, one row each: [{TABLE_FILE}]({TABLE_FILE}); the specification: sweep.json.",
        "",
        "## Outcomes",
        "",
        "ok: no collision, ground contact, divergence, flip or error. Statistics below are "
        "over every run that has the metric (failed runs included, runs that raised have none).",
        "",
    ]
    formation = any(r.get("formation_error_final") is not None for r in rows)
    head = [*keys, "runs", "ok", "goal reached"] + (["converged"] if formation else [])
    lines += _table_head([*head, "failures"])
    for values, group in cells:
        failures = Counter(r["status"] for r in group if r["status"] != "ok")
        cols = [value_text(v) for v in values.values()]
        cols += [str(len(group)), f"{_share(group, lambda r: r['status'] == 'ok'):.0%}"]
        cols.append(f"{_share(group, lambda r: bool(r.get('goal_reached'))):.0%}")
        if formation:
            cols.append(
                f"{_share(group, lambda r: r.get('convergence_iteration') is not None):.0%}"
            )
        cols.append(", ".join(f"{s} {n}" for s, n in sorted(failures.items())) or "-")
        lines.append("| " + " | ".join(cols) + " |")
    for key, title, fmt in _present(rows):
        lines += ["", f"## {title}", ""]
        lines += _table_head([*keys, "n", "mean", "median", "p95"])
        for values, group in cells:
            s = stats(_values(group, key))
            cols = [value_text(v) for v in values.values()]
            if s is None:
                cols += ["0", "-", "-", "-"]
            else:
                cols += [str(s["n"]), *(fmt.format(s[q]) for q in ("mean", "median", "p95"))]
            lines.append("| " + " | ".join(cols) + " |")
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{Path(f).stem}]({f})" for f in figures]
    errors = Counter(r["error"] for r in rows if r.get("error"))
    if errors:
        lines += ["", "## Errors", ""]
        lines += [f"- {n} x {text}" for text, n in errors.most_common(10)]
    return "\n".join(lines) + "\n"


def _table_head(cols: list[str]) -> list[str]:
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]


def write_summary(spec, rows: list[dict], out: Path) -> str:
    """Write summary.md and the figures into `out`; returns the markdown."""

    figures = write_figures(spec, rows, out) if rows else []
    text = summary_markdown(spec, rows, figures)
    write_atomic(out / SUMMARY_FILE, text)
    return text


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def write_figures(spec, rows: list[dict], out: Path) -> list[str]:
    """One figure per swept parameter (metrics.png, histograms, without a grid)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # A metric that is zero to rounding in every run (no collisions; the ideal
    # leader's tracking error) stays in the tables but gets no panel.
    metrics = [m for m in _present(rows) if max(map(abs, _values(rows, m[0]))) > 1e-9]
    panels = [("success", "success rate (status ok)", "{:.0%}"), *metrics]
    names = []
    if not spec.grid:
        if not metrics:  # every run raised: nothing to draw
            return []
        fig, axes = _axes(plt, len(metrics))
        for ax, (key, title, _) in zip(axes, metrics, strict=False):
            ax.hist(_values(rows, key), bins=20, color="tab:blue", alpha=0.8)
            ax.set_title(title, fontsize=9)
            ax.set_ylabel("runs")
        _save(plt, fig, out / "metrics.png", f"{spec.name}: {len(rows)} seeds")
        return ["metrics.png"]
    for key, values in spec.grid.items():
        numeric = _numeric(values)
        values = sorted(values) if numeric else values
        others = [k for k in spec.grid if k != key]
        combos = list(itertools.product(*(spec.grid[k] for k in others)))
        pooled = len(combos) > MAX_LINES
        if pooled:
            combos = [None]
        x = np.asarray(values, float) if numeric else np.arange(len(values), dtype=float)
        fig, axes = _axes(plt, len(panels))
        for ax, (metric, title, _) in zip(axes, panels, strict=False):
            for combo in combos:
                chosen = rows
                label = "all other cells" if pooled else "all runs"
                if combo is not None and others:
                    want = dict(zip(others, combo, strict=True))
                    chosen = [
                        r
                        for r in rows
                        if all(value_text(r[k]) == value_text(v) for k, v in want.items())
                    ]
                    label = ", ".join(
                        f"{k.split('.')[-1]}={value_text(v)}" for k, v in want.items()
                    )
                _line(ax, x, values, key, metric, chosen, label, value_text)
            ax.set_title(title, fontsize=9)
            if metric == "success":
                ax.set_ylim(-0.05, 1.05)
            if numeric and min(values) > 0 and max(values) / min(values) >= 8:
                ax.set_xscale("log", base=2)
            ax.set_xticks(x, [value_text(v) for v in values])
            ax.set_xlabel(key)
        legend = len(combos) > 1 or pooled
        if legend:
            handles, labels = axes[0].get_legend_handles_labels()
            fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), fontsize=8)
        name = f"{key}.png"
        spread = "median, band 5th-95th percentile"
        spread += " (other parameters pooled)" if pooled else ""
        lines = -(-len(combos) // 4) if legend else 0
        _save(plt, fig, out / name, f"{spec.name}: against {key}; {spread}", lines)
        names.append(name)
    return names


def _line(ax, x, values, key, metric, rows, label, value_text) -> None:
    mid, lo, hi, xs = [], [], [], []
    for xi, v in zip(x, values, strict=True):
        at = [r for r in rows if value_text(r[key]) == value_text(v)]
        if not at:
            continue
        if metric == "success":
            share = _share(at, lambda r: r["status"] == "ok")
            mid.append(share), lo.append(share), hi.append(share), xs.append(xi)
            continue
        got = _values(at, metric)
        if got:
            xs.append(xi)
            mid.append(float(np.median(got)))
            lo.append(float(np.percentile(got, 5)))
            hi.append(float(np.percentile(got, 95)))
    if not xs:
        return
    (line,) = ax.plot(xs, mid, marker="o", ms=3, lw=1.2, label=label)
    if metric != "success":
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.15, lw=0)


def _axes(plt, n: int):
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax in flat:
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    return fig, flat[:n]


def _save(plt, fig, path: Path, title: str, legend_lines: int = 0) -> None:
    fig.suptitle(title, fontsize=10)
    # Room at the bottom for the figure's legend, about 0.22 inch a line.
    fig.tight_layout(rect=(0, 0.22 * legend_lines / fig.get_figheight(), 1, 1))
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
