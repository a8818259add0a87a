"""LQR designed on the model's hover linearisation: closed-form checks (flight
tests for both controllers are in test_flight.py)."""

import mujoco
import numpy as np
import pytest

from controllers.lqr import design_lqr, rotation_vector
from swarm_mj.common.paths import vehicle_path

MODEL = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
DESIGN = design_lqr(MODEL)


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
