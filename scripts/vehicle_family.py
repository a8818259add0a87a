"""The pass table of issue 15's vehicle family: generated vehicles
(models/generate.py) flown by every built-in controller: hover, 1 m steps
against the derived settling bound, 1 kHz against 500 Hz, and the two swarm
scenarios in the physical model (swarm_mj/studies/vehicles.py).

    python scripts/vehicle_family.py --seeds 0:30,third_party --out docs/vehicle-family.md
    python scripts/vehicle_family.py --seeds 0:5 --controllers pid --no-swarm
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # models/ is a top-level package of the checkout

from controllers import CONTROLLERS  # noqa: E402
from models.generate import THIRD_PARTY, random_spec, write_vehicle  # noqa: E402
from swarm_mj.common.progress import Progress  # noqa: E402
from swarm_mj.studies.vehicles import failures, single_vehicle, swarm  # noqa: E402

COLUMNS = [
    ("vehicle", "{}"),
    ("mass_kg", "{:.3f}"),
    ("arm_m", "{:.3f}"),
    ("tw", "{:.2f}"),
    ("lag_ms", "{:.0f}"),
    ("layout", "{}"),
    ("asym", "{}"),
    ("controller", "{}"),
    ("hover_mm", "{:.2f}"),
    ("over_x", "{:.1%}"),
    ("over_y", "{:.1%}"),
    ("over_z", "{:.1%}"),
    ("settle_x_s", "{:.2f}"),
    ("settle_y_s", "{:.2f}"),
    ("settle_z_s", "{:.2f}"),
    ("bound_xy_s", "{:.2f}"),
    ("bound_z_s", "{:.2f}"),
    ("gap_mm", "{:.2f}"),
    ("square_far", "{:.1%}"),
    ("sinus_far", "{:.1%}"),
    ("contacts", "{}"),
    ("failed", "{}"),
]


def seeds(text: str) -> list[str]:
    """'0:30' -> seeds 0..29; 'third_party' or a comma list of either."""
    out = []
    for part in text.split(","):
        if ":" in part:
            a, b = part.split(":")
            out += [str(s) for s in range(int(a), int(b))]
        elif part:
            out.append(part)
    return out


def row_for(seed: str, controller: str, folder: Path, with_swarm: bool) -> dict:
    spec = THIRD_PARTY if seed == "third_party" else random_spec(int(seed))
    path = write_vehicle(spec, folder)
    r = single_vehicle(path, controller)
    if with_swarm:
        r.update(swarm(path, controller))
    fails = failures(r)
    s = "formation-square"
    t = "tracking-sinusoidal"
    return {
        "vehicle": spec.name,
        "mass_kg": spec.mass,
        "arm_m": spec.arm,
        "tw": spec.thrust_to_weight,
        "lag_ms": spec.motor_lag * 1000,
        "layout": spec.layout,
        "asym": "yes" if len(set(spec.arm_scale)) > 1 else "no",
        "controller": controller,
        "hover_mm": r["hover_m"] * 1000,
        "over_x": r["overshoot_x"],
        "over_y": r["overshoot_y"],
        "over_z": r["overshoot_z"],
        "settle_x_s": r["settling_x_s"],
        "settle_y_s": r["settling_y_s"],
        "settle_z_s": r["settling_z_s"],
        "bound_xy_s": r["bound_x_s"],
        "bound_z_s": r["bound_z_s"],
        "gap_mm": r["path_gap_m"] * 1000,
        "square_far": r.get(f"{s}_far", float("nan")),
        "sinus_far": r.get(f"{t}_far", float("nan")),
        "contacts": r.get(f"{s}_contacts", 0) + r.get(f"{t}_contacts", 0),
        "failed": " ".join(fails) or "-",
    }


def _fmt(row: dict) -> list[str]:
    return [fmt.format(row[name]) for name, fmt in COLUMNS]


def markdown(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(n for n, _ in COLUMNS) + " |"]
    lines.append("|" + "---|" * len(COLUMNS))
    lines += ["| " + " | ".join(_fmt(r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def summary(rows: list[dict]) -> str:
    """Worst case of each measured column, per controller."""
    worst = ["hover_mm", "over_x", "over_y", "over_z", "gap_mm", "square_far", "sinus_far"]
    lines = ["| controller | rows | failed | " + " | ".join(worst) + " | settle/bound max |"]
    lines.append("|" + "---|" * (len(worst) + 4))
    fmt = dict(COLUMNS)
    for c in dict.fromkeys(r["controller"] for r in rows):
        mine = [r for r in rows if r["controller"] == c]
        ratio = max(
            max(r["settle_x_s"] / r["bound_xy_s"], r["settle_y_s"] / r["bound_xy_s"],
                r["settle_z_s"] / r["bound_z_s"])
            for r in mine
        )  # fmt: skip
        cells = [fmt[k].format(max(r[k] for r in mine)) for k in worst]
        failed = sum(r["failed"] != "-" for r in mine)
        lines.append(f"| {c} | {len(mine)} | {failed} | " + " | ".join(cells) + f" | {ratio:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0:30", help="e.g. 0:30, or 0:5,third_party")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--no-swarm", action="store_true", help="single-vehicle checks only")
    parser.add_argument("--out", default="vehicle_family.md", help="the markdown table")
    parser.add_argument("--csv", default=None, help="also the rows as CSV, to this path")
    args = parser.parse_args(argv)
    controllers = [c for c in args.controllers.split(",") if c]
    for c in controllers:
        if c not in CONTROLLERS:
            print(f"error: {CONTROLLERS.unknown(c, '--controllers')}", file=sys.stderr)
            return 2
    todo = [(s, c) for s in seeds(args.seeds) for c in controllers]
    rows = []
    bar = Progress(len(todo), "vehicles")
    with tempfile.TemporaryDirectory() as folder:
        for i, (seed, controller) in enumerate(todo):
            rows.append(row_for(seed, controller, Path(folder), not args.no_swarm))
            bar.update(i + 1)
    bar.close()
    out = Path(args.out)
    text = markdown(rows) + "\nWorst case per controller:\n\n" + summary(rows)
    command = "python scripts/vehicle_family.py " + " ".join(argv or sys.argv[1:])
    out.write_text(f"# Vehicle family pass table\n\nGenerated by `{command}`.\n\n" + text)
    if args.csv:
        with Path(args.csv).open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=[n for n, _ in COLUMNS])
            w.writeheader()
            w.writerows(rows)
    print(text)
    return 1 if any(r["failed"] != "-" for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
