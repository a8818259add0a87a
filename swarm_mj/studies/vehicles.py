"""Issue 15's acceptance of one vehicle MJCF under one controller: hover, 1 m
steps against a settling bound derived from the vehicle's authority, the same
path at 1 kHz as at 500 Hz, and the two swarm scenarios in the physical model.

Settling bound (docs/physical.md, "Vehicles"): a 1 m step cannot be flown
faster than the minimum-time (bang-bang) manoeuvre under the acceleration the
vehicle can command, 2 sqrt(d / a_max), plus the time its rotors need to
follow the two switches of the command (each about `LAG_SWITCHES` lags: one
motor lag for the thrust, one more for a lateral step, whose tilt is a
torque's integral). A controller that is not bang-bang (no overshoot, linear
near the target) needs a few times that: the bound is SETTLE_MULTIPLE times the
minimum, and never below the issue's 2.5 s.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.reference import acceleration_limit
from controllers.vehicle import VehicleParams, vehicle_params
from swarm_mj.planning.trajectories import trajectory_point
from swarm_mj.studies.flightcheck import FAR_SHARE_LIMIT, check, fly, load, step_response

HOVER_LIMIT = 0.01  # m over 10 s
OVERSHOOT_LIMIT = 0.10
SETTLE_LIMIT = 2.5  # s, the issue's, where the vehicle's authority allows it
SETTLE_MULTIPLE = 2.5  # the derived bound: this many times the minimum-time step
LAG_SWITCHES = 2.0  # a bang-bang step switches twice; each costs a lag
PATH_GAP_LIMIT = 0.01  # m, 1 kHz against 500 Hz
STEP = 1.0  # m
SCENARIOS = ("formation-square", "tracking-sinusoidal")


def max_acceleration(params: VehicleParams) -> np.ndarray:
    """(3,) m/s^2 the vehicle's reference may ask for along x, y, z: the
    reference generator's bound (controllers/reference.acceleration_limit, a
    share of the smaller of g and the climb authority (T/W - 1) g)."""
    a = acceleration_limit(params)
    return np.array([a, a, a])


def minimum_step_time(params: VehicleParams, axis: int, size: float = STEP) -> float:
    """s: the bang-bang step of `size` under `max_acceleration`, plus the
    rotors' lag at its switches (a lateral step's tilt: one lag more)."""
    a = float(max_acceleration(params)[axis])
    tau = float(np.max(params.motor_tau))
    lags = LAG_SWITCHES * (1 if axis == 2 else 2)
    return 2.0 * math.sqrt(size / a) + lags * tau


def settling_bound(params: VehicleParams, axis: int, size: float = STEP) -> float:
    """s: the 2% settling time a step on `axis` must meet (see the module doc)."""
    return max(SETTLE_LIMIT, SETTLE_MULTIPLE * minimum_step_time(params, axis, size))


def _sinusoid(k: int, start: np.ndarray) -> np.ndarray:
    kw = dict(end=start + [3.0, 0.0, 0.0], speed=0.5, amplitude=0.5, period=4.0)
    return trajectory_point("sinusoidal", k * 0.1, start=start, **kw)


def single_vehicle(path, controller: str, paths: bool = True) -> dict:
    """Hover, steps and (`paths`) 1 kHz / 500 Hz paths of the vehicle at `path`
    (flown from its hover keyframe at the physics step 2 ms)."""
    model = load(str(path), 0.002)
    params = vehicle_params(model)
    hover = model.key("hover").qpos[:3].copy()
    dt = model.opt.timestep
    row: dict = {"controller": controller}
    row["hover_m"] = float(np.abs(fly(model, controller, hover, 10.0) - hover).max())
    for axis, name in enumerate("xyz"):
        bound = settling_bound(params, axis)
        target = hover.copy()
        target[axis] += STEP
        trace = fly(model, controller, target, bound + 1.0)
        overshoot, settling = step_response(trace, axis, dt, size=STEP, start=hover[axis])
        row[f"overshoot_{name}"] = float(overshoot)
        row[f"settling_{name}_s"] = float(settling)
        row[f"bound_{name}_s"] = bound
    if not paths:
        return row
    slow = fly(model, controller, lambda k: _sinusoid(k, hover), 8.0)
    fast = fly(load(str(path), 0.001), controller, lambda k: _sinusoid(k, hover), 8.0)
    row["path_gap_m"] = float(np.abs(slow - fast[1::2]).max())
    return row


def swarm(path, controller: str, scenarios=SCENARIOS) -> dict:
    """far_from_reference_share, status and contacts of each swarm scenario,
    flown with the safety distance the project scales to the vehicle
    (swarm_mj/scenario/vehicle_size.py)."""
    row = {}
    for name in scenarios:
        r = check(name, controller, overrides=[f"swarm.vehicle={path}"])
        row[f"{name}_far"] = r["far_from_reference_share"]
        row[f"{name}_status"] = r["status"]
        row[f"{name}_contacts"] = r["contacts"]
    return row


def failures(row: dict) -> list[str]:
    """The criteria a row (single_vehicle and/or swarm) fails."""
    out = []
    if "hover_m" in row and row["hover_m"] >= HOVER_LIMIT:
        out.append("hover")
    for a in "xyz":
        if f"overshoot_{a}" in row:
            if row[f"overshoot_{a}"] >= OVERSHOOT_LIMIT:
                out.append(f"overshoot_{a}")
            if row[f"settling_{a}_s"] >= row[f"bound_{a}_s"]:
                out.append(f"settling_{a}")
    if "path_gap_m" in row and row["path_gap_m"] >= PATH_GAP_LIMIT:
        out.append("1khz_vs_500hz")
    for name in SCENARIOS:
        if f"{name}_far" in row:
            if row[f"{name}_far"] > FAR_SHARE_LIMIT:
                out.append(f"{name}_far")
            if row[f"{name}_status"] != "ok":
                out.append(f"{name}_status")
            if row[f"{name}_contacts"]:
                out.append(f"{name}_contacts")
    return out
