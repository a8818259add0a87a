"""The physical layer's acceptance criteria, applied to one flown scenario.

A run passes when all that apply hold:
  - status "ok" and no MuJoCo contact (agent-agent, agent-obstacle, ground);
  - formation error after convergence (the largest over the last quarter of
    the run) below 0.05; formation missions are flown FORMATION_ITERATIONS
    (their files stop at 80, the paper's Fig. 2 horizon, but the physical
    swarm, lagging its waypoints, converges later: about iteration 80 instead
    of 50 for formation-snake);
  - leader tracking RMSE below 0.10 m along the sinusoidal trajectory;
  - the goal reached (corridor, aggregation);
  - Crazyswarm2's simulated flight test: at most 5% of samples more than
    0.15 m from the reference.

`scripts/physical_check.py` runs it over every built-in scenario. One vehicle's
hover and step responses (`fly`, `step_response`) are the other half:
`scripts/step_response.py`.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from controllers.reference import ReferenceGenerator, reference_bandwidth
from controllers.vehicle import vehicle_params
from swarm_mj.common.paths import vehicle_path
from swarm_mj.scenario import load_scenario
from swarm_mj.sim.rotors import quat_to_mat
from swarm_mj.sim.simulate import simulate

FORMATION_LIMIT = 0.05  # formation error after convergence
LEADER_LIMIT = 0.10  # m, leader tracking RMSE
FAR_SHARE_LIMIT = 0.05  # share of samples more than 0.15 m from the reference
FORMATION_ITERATIONS = 150


def check(
    scenario: str, controller: str, seed: int | None = None, overrides: list[str] | None = None
) -> dict:
    """Fly one scenario; returns its numbers and the criteria it failed."""
    start = time.perf_counter()
    overrides = [f"{k}={v}" for k, v in flown_iterations(scenario).items()] + list(overrides or [])
    m = simulate(
        scenario, model="physical", controller=controller, seed=seed, overrides=overrides
    ).metrics
    row = evaluate(m)
    row["wall_s"] = round(time.perf_counter() - start, 1)
    return row


def flown_iterations(scenario: str) -> dict[str, int]:
    """The override `check` flies a scenario with: formation missions for
    FORMATION_ITERATIONS, the others for their file's own length ({})."""
    if load_scenario(scenario).mission.kind == "formation":
        return {"iterations": FORMATION_ITERATIONS}
    return {}


def evaluate(m: dict) -> dict:
    """The criteria applied to the metrics of a physical run (flown for as many
    iterations as `check` flies)."""
    c = m["collisions"]
    row = {
        "scenario": m["scenario"],
        "controller": m["controller"],
        "status": m["status"],
        "contacts": c["agent_agent"] + c["agent_obstacle"] + c["ground"],
        "formation_error_late": None,
        "leader_tracking_rmse": m.get("leader_tracking_rmse"),
        "tracking_rmse": m["tracking_rmse"],
        "far_from_reference_share": m["far_from_reference_share"],
        "goal_reached": m.get("goal_reached"),
        "min_obstacle_clearance": m.get("min_obstacle_clearance"),
        "min_interagent_distance": m.get("min_interagent_distance"),
    }
    if m.get("formation_error") is not None:
        err = np.asarray(m["formation_error"])
        row["formation_error_late"] = float(err[-max(1, len(err) // 4) :].max())
    failed = []
    if row["status"] != "ok":
        failed.append("status")
    if row["contacts"]:
        failed.append("contacts")
    if row["formation_error_late"] is not None and row["formation_error_late"] >= FORMATION_LIMIT:
        failed.append("formation_error")
    # The bound is for the sinusoid; the others are reported.
    sinusoid = m["resolved_scenario"]["mission"].get("trajectory") == "sinusoidal"
    if sinusoid and row["leader_tracking_rmse"] >= LEADER_LIMIT:
        failed.append("leader_tracking")
    if row["goal_reached"] is False:
        failed.append("goal")
    if row["far_from_reference_share"] > FAR_SHARE_LIMIT:
        failed.append("far_from_reference")
    row["failed"] = failed
    return row


# ----------------------------------------------------------------- one vehicle


def load(vehicle: str, timestep: float | None = None) -> mujoco.MjModel:
    """The compiled MJCF of a built-in vehicle (or a path), optionally re-stepped."""
    model = mujoco.MjModel.from_xml_path(str(vehicle_path(vehicle)))
    if timestep is not None:
        model.opt.timestep = timestep
    return model


def fly(model, controller, reference, seconds, design_model=None, period=0.1):
    """Positions (steps, 3) after each physics step from the hover keyframe.

    reference: a fixed position (3,), or a function k -> waypoint (3,) called
    every `period` s and smoothed by the reference generator, as in the swarm.
    design_model: the model the controller is designed on (default: `model`).
    """
    dt = model.opt.timestep
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    from swarm_mj.sim.physical import make_controller

    control = make_controller(controller, design_model or model, 1, dt)
    zero = np.zeros((1, 3))
    ref = None
    if callable(reference):
        # The flight loop's filter for this vehicle (its bounds aside).
        bandwidth = reference_bandwidth(period, vehicle_params(design_model or model))
        ref = ReferenceGenerator(data.qpos[None, :3].copy(), period, dt, bandwidth=bandwidth)
    steps_per_waypoint = round(period / dt)
    trace = []
    for step in range(round(seconds / dt)):
        if ref is None:
            p_ref, v_ref, a_ref = np.asarray(reference, float)[None], zero, zero
        else:
            if step % steps_per_waypoint == 0:
                ref.new_waypoint(np.asarray(reference(step // steps_per_waypoint + 1))[None])
            p_ref, v_ref, a_ref = ref.position, ref.velocity, ref.acceleration
        quat = data.qpos[None, 3:7]
        data.ctrl[:] = control(
            data.qpos[None, :3],
            quat,
            quat_to_mat(quat),
            data.qvel[None, :3],
            data.qvel[None, 3:6],
            data.act[None],
            p_ref,
            v_ref,
            a_ref,
        )[0]
        mujoco.mj_step(model, data)
        if ref is not None:
            ref.step()
        trace.append(data.qpos[:3].copy())
    return np.array(trace)


def step_response(trace, axis, dt, size=1.0, start=0.0):
    """(overshoot as a fraction, 2% settling time in s) of a step on `axis`."""
    resp = (trace[:, axis] - start) / size
    t = np.arange(1, len(resp) + 1) * dt
    outside = np.flatnonzero(np.abs(resp - 1.0) > 0.02)
    return resp.max() - 1.0, (t[outside[-1]] if outside.size else 0.0)
