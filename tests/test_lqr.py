"""LQR designed on the model's hover linearisation: closed-form checks and flight."""

import mujoco
import numpy as np
import pytest

from controllers.lqr import design_lqr, lqr_commands, rotation_vector
from swarm_mj.paths import models_dir, vehicle_path

MODEL = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
DESIGN = design_lqr(MODEL)
# The heavier vehicle flies with the same code and the same default tolerances.
HEAVY = mujoco.MjModel.from_xml_path(str(models_dir() / "research_quad" / "research_quad.xml"))
VEHICLES = {"crazyflie": (MODEL, DESIGN), "research_quad": (HEAVY, design_lqr(HEAVY))}


def test_gain_solves_the_discrete_riccati_equation():
    a, b, q, r, s, k = DESIGN.A, DESIGN.B, DESIGN.Q, DESIGN.R, DESIGN.riccati, DESIGN.gain
    bsb = r + b.T @ s @ b
    residual = a.T @ s @ a - a.T @ s @ b @ np.linalg.solve(bsb, b.T @ s @ a) + q - s
    assert np.abs(residual).max() < 1e-6 * np.abs(s).max()
    np.testing.assert_allclose(k, np.linalg.solve(bsb, b.T @ s @ a), rtol=1e-6, atol=1e-9)
    assert np.all(np.abs(np.linalg.eigvals(a - b @ k)) < 1.0)


def test_scalar_integrator_matches_the_closed_form():
    # x+ = x + dt u with cost q x^2 + r u^2: s solves s = q + s - s^2 dt^2 / (r + s dt^2).
    import control

    dt, q, r = 0.01, 4.0, 1.0
    k, s, _ = control.dlqr(np.array([[1.0]]), np.array([[dt]]), np.array([[q]]), np.array([[r]]))
    s_closed = (q + np.sqrt(q * q + 4 * q * r / dt**2)) / 2
    assert s[0, 0] == pytest.approx(s_closed, rel=1e-9)
    assert k[0, 0] == pytest.approx(s_closed * dt / (r + s_closed * dt**2), rel=1e-9)


def test_linearisation_is_the_hover_physics():
    dt, p = MODEL.opt.timestep, DESIGN.params
    a, b = DESIGN.A, DESIGN.B
    np.testing.assert_allclose(a[0:3, 6:9], dt * np.eye(3), rtol=1e-4)  # position <- velocity
    # A tilt about x (roll) accelerates in -y, about y (pitch) in +x, by g per radian.
    assert a[7, 3] == pytest.approx(-p.gravity * dt, rel=1e-3)
    assert a[6, 4] == pytest.approx(p.gravity * dt, rel=1e-3)
    # A rotor command reaches the rotor thrust through the lag: 1 - exp(-dt / tau).
    np.testing.assert_allclose(np.diag(b[12:16]), -np.expm1(-dt / p.motor_tau), rtol=1e-6)


def test_rotation_vector():
    angle, axis = 0.3, np.array([0.0, 0.6, 0.8])
    q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])[None]
    np.testing.assert_allclose(rotation_vector(q), angle * axis[None])
    np.testing.assert_allclose(rotation_vector(-q), angle * axis[None])  # same rotation
    np.testing.assert_allclose(rotation_vector(np.array([[1.0, 0, 0, 0]])), 0.0)


def _lqr_step(model, design, data, p_ref, v_ref, a_ref):
    """One physics step of one vehicle under LQR towards the (1, 3) references."""
    data.ctrl[:] = lqr_commands(
        design,
        data.qpos[None, :3],
        data.qpos[None, 3:7],
        data.qvel[None, :3],
        data.qvel[None, 3:6],
        data.act[None],
        p_ref,
        v_ref,
        a_ref,
    )[0]
    mujoco.mj_step(model, data)


def _fly(vehicle, ref, seconds):
    model, design = VEHICLES[vehicle]
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    zero = np.zeros((1, 3))
    trace = []
    for _ in range(int(seconds / model.opt.timestep)):
        _lqr_step(model, design, data, ref[None], zero, zero)
        trace.append(data.qpos[:3].copy())
    return np.array(trace), model.opt.timestep


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_lqr_holds_hover_within_1_cm_for_10_s(vehicle):
    trace, _ = _fly(vehicle, np.array([0.0, 0.0, 1.0]), 10.0)
    assert np.abs(trace - [0.0, 0.0, 1.0]).max() < 0.01


@pytest.mark.parametrize("vehicle", VEHICLES)
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_lqr_step_of_1_m_overshoot_and_settling(vehicle, axis):
    ref = np.array([0.0, 0.0, 1.0])
    ref[axis] += 1.0
    trace, dt = _fly(vehicle, ref, 5.0)
    resp = trace[:, axis] - (1.0 if axis == 2 else 0.0)
    t = np.arange(1, len(resp) + 1) * dt
    assert resp.max() - 1.0 < 0.10  # overshoot below 10%
    outside = np.flatnonzero(np.abs(resp - 1.0) > 0.02)
    assert t[outside[-1]] < 2.5  # 2% settling time


def _track_path(timestep, seconds=8.0):
    """One vehicle flying 10 Hz waypoints on a sinusoid through the reference generator."""
    from controllers.reference import ReferenceGenerator
    from swarm_mj.planning.trajectories import trajectory_point

    model = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
    model.opt.timestep = timestep
    design = design_lqr(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    kw = dict(
        start=np.array([0.0, 0.0, 1.0]),
        end=np.array([4.0, 0.0, 1.0]),
        speed=0.5,
        amplitude=0.5,
        period=4.0,
    )
    ref = ReferenceGenerator(data.qpos[None, :3].copy(), 0.1)
    steps = round(0.1 / timestep)
    out = []
    for k in range(int(seconds / 0.1)):
        ref.new_waypoint(trajectory_point("sinusoidal", (k + 1) * 0.1, **kw)[None])
        for s in range(steps):
            _lqr_step(model, design, data, *ref.sample(s * timestep))
        out.append(data.qpos[:3].copy())
    return np.array(out)


def test_lqr_flies_the_same_path_at_1_khz_as_at_500_hz():
    slow, fast = _track_path(0.002), _track_path(0.001)
    assert np.abs(slow - fast).max() < 0.01
    assert np.ptp(slow[:, 1]) > 0.8  # it really flew the sinusoid
