"""Hover and 1 m step responses of each built-in vehicle with each controller,
flown from the hover keyframe through the vehicle's own MJCF actuators (the
numbers tests/test_flight.py holds: hover within 1 cm for 10 s, overshoot
below 10%, 2% settling below 2.5 s), and the path flown at 1 kHz against 500 Hz.

    python scripts/step_response.py
    python scripts/step_response.py --vehicles research_quad --controllers pid --json
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from controllers import CONTROLLERS
from swarm_mj.planning.trajectories import trajectory_point
from swarm_mj.studies.flightcheck import fly, load, step_response

HOVER = np.array([0.0, 0.0, 1.0])


def _sinusoid(k: int) -> np.ndarray:
    kw = dict(start=HOVER, end=np.array([4.0, 0.0, 1.0]), speed=0.5, amplitude=0.5, period=4.0)
    return trajectory_point("sinusoidal", k * 0.1, **kw)


def measure(vehicle: str, controller: str) -> dict:
    model = load(vehicle)
    dt = model.opt.timestep
    row = {"vehicle": vehicle, "controller": controller}
    row["hover_max_deviation_m"] = float(np.abs(fly(model, controller, HOVER, 10.0) - HOVER).max())
    for axis, name in enumerate("xyz"):
        target = HOVER.copy()
        target[axis] += 1.0
        overshoot, settling = step_response(
            fly(model, controller, target, 5.0), axis, dt, start=HOVER[axis]
        )
        row[f"step_{name}_overshoot"] = float(overshoot)
        row[f"step_{name}_settling_s"] = float(settling)
    slow = fly(load(vehicle, 0.002), controller, _sinusoid, 8.0)
    fast = fly(load(vehicle, 0.001), controller, _sinusoid, 8.0)
    row["path_1khz_vs_500hz_max_m"] = float(np.abs(slow - fast[1::2]).max())
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicles", default="crazyflie,research_quad")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    controllers = [c for c in args.controllers.split(",") if c]
    for c in controllers:
        if c not in CONTROLLERS:
            print(f"error: {CONTROLLERS.unknown(c, '--controllers')}")
            return 2
    rows = []
    if not args.json:
        print(
            f"{'vehicle':14s} {'ctrl':4s} {'hover':>7s}  "
            + "  ".join(f"{a}: over  settle" for a in "xyz")
            + "  1kHz-500Hz"
        )
    for vehicle in [v for v in args.vehicles.split(",") if v]:
        for controller in controllers:
            try:
                row = measure(vehicle, controller)
            except (FileNotFoundError, ValueError) as exc:
                print(f"error: --vehicles: {vehicle!r}: {exc}", file=sys.stderr)
                return 2
            rows.append(row)
            if not args.json:
                steps = "  ".join(
                    f"{row[f'step_{a}_overshoot']:7.1%} {row[f'step_{a}_settling_s']:5.2f}s"
                    for a in "xyz"
                )
                print(
                    f"{vehicle:14s} {controller:4s} {row['hover_max_deviation_m'] * 1000:5.2f}mm  "
                    f"{steps}  {row['path_1khz_vs_500hz_max_m'] * 1000:6.2f}mm",
                    flush=True,
                )
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
