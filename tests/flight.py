"""One vehicle flown by the runtime's controllers (swarm_mj.physical) through its
own MJCF actuators: the helper the flight tests share."""

import mujoco
import numpy as np

from controllers.mixer import mix
from controllers.reference import ReferenceGenerator
from swarm_mj.paths import vehicle_path
from swarm_mj.physical import make_controller


def load(vehicle: str, timestep: float | None = None) -> mujoco.MjModel:
    model = mujoco.MjModel.from_xml_path(str(vehicle_path(vehicle)))
    if timestep is not None:
        model.opt.timestep = timestep
    return model


def fly(model, controller, reference, seconds, design_model=None):
    """Positions (steps, 3) after each physics step from the hover keyframe.

    reference: a fixed position (3,), or a function k -> waypoint (3,) called
    every 0.1 s and smoothed by the reference generator, as in the swarm.
    design_model: the model the controller is designed on (default: `model`).
    """
    dt = model.opt.timestep
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    control = make_controller(controller, design_model or model, 1, dt)
    p = control.params
    zero = np.zeros((1, 3))
    ref = ReferenceGenerator(data.qpos[None, :3].copy(), 0.1, dt) if callable(reference) else None
    steps_per_waypoint = round(0.1 / dt)
    trace = []
    for step in range(round(seconds / dt)):
        if ref is None:
            p_ref, v_ref, a_ref = np.asarray(reference, float)[None], zero, zero
        else:
            if step % steps_per_waypoint == 0:
                ref.new_waypoint(np.asarray(reference(step // steps_per_waypoint + 1))[None])
            p_ref, v_ref, a_ref = ref.position, ref.velocity, ref.acceleration
        wrench = control(
            data.qpos[None, :3],
            data.qpos[None, 3:7],
            data.qvel[None, :3],
            data.qvel[None, 3:6],
            data.act[None],
            p_ref,
            v_ref,
            a_ref,
        )
        data.ctrl[:] = mix(wrench[:, 0], wrench[:, 1:], p.allocation, p.thrust_min, p.thrust_max)[0]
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
