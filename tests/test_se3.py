"""Geometric tracking control on SE(3) (controllers/se3.py): the law's closed
forms, its placed poles, and the swarm flown with it. Hover, 1 m steps and
1 kHz against 500 Hz are in tests/test_flight.py (over the registry), the
compiled loop against the numpy law in tests/test_kernels.py."""

import mujoco
import numpy as np
import pytest

import swarm_mj
from controllers.se3 import (
    SE3Controller,
    attitude_errors,
    design,
    design_se3,
    desired_rotations,
)
from controllers.vehicle import vehicle_params
from swarm_mj.common.paths import vehicle_path
from swarm_mj.sim.rotors import quat_to_mat

VEHICLES = ("crazyflie", "research_quad")


def _model(vehicle):
    return mujoco.MjModel.from_xml_path(str(vehicle_path(vehicle)))


def _random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    return quat_to_mat(q / np.linalg.norm(q, axis=1, keepdims=True))


def _axis_angle(axis, angle):
    """Rodrigues: rotations (N, 3, 3) about unit axes (N, 3) by angles (N,)."""
    k = np.zeros((len(axis), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k -= k.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * k @ k


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_hover_needs_exactly_m_g_and_no_torque(vehicle):
    model = _model(vehicle)
    params = vehicle_params(model)
    n = 3
    law = SE3Controller(design(model), n, params.timestep)
    p = np.array([[0.0, 0.0, 1.0], [2.0, -1.0, 3.0], [-4.0, 0.5, 0.2]])
    zero = np.zeros((n, 3))
    hover = np.tile(params.hover_rotor_thrusts, (n, 1))
    for _ in range(3):  # and it stays so: no state of the law drifts
        w = law.update(p, np.tile(np.eye(3), (n, 1, 1)), zero, zero, p, zero, zero, hover)
        np.testing.assert_allclose(w[:, 0], params.mass * params.gravity, rtol=1e-12)
        np.testing.assert_allclose(w[:, 1:], 0.0, atol=1e-15)


def test_the_attitude_error_is_zero_at_the_desired_rotation_and_antisymmetric():
    rng = np.random.default_rng(11)
    r, rd = _random_rotations(rng, 500), _random_rotations(rng, 500)
    np.testing.assert_allclose(attitude_errors(r, r), 0.0, atol=1e-15)
    np.testing.assert_allclose(attitude_errors(r, rd), -attitude_errors(rd, r), atol=1e-15)
    # Closed form: R = R_d exp(theta u^) gives e_R = sin(theta) u (body frame),
    # the paper's error function's gradient on SO(3).
    axis = rng.normal(size=(500, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, np.pi, 500)
    rotated = rd @ _axis_angle(axis, angle)
    np.testing.assert_allclose(
        attitude_errors(rotated, rd), np.sin(angle)[:, None] * axis, atol=1e-12
    )


def test_the_desired_rotation_is_orthonormal_along_the_force_at_heading_zero():
    rng = np.random.default_rng(5)
    force = rng.normal(size=(500, 3)) + [0.0, 0.0, 2.5]
    force = force[force[:, 2] > 0.1]
    rd = desired_rotations(force)
    np.testing.assert_allclose(rd.transpose(0, 2, 1) @ rd, np.tile(np.eye(3), (len(rd), 1, 1)),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(np.linalg.det(rd), 1.0, atol=1e-12)
    b3 = force / np.linalg.norm(force, axis=1, keepdims=True)
    np.testing.assert_allclose(rd[:, :, 2], b3, atol=1e-12)
    # b2d is perpendicular to world x, so b1d lies in the plane of world x and
    # b3d: heading zero, as close to world x as b3d allows.
    np.testing.assert_allclose(rd[:, 0, 1], 0.0, atol=1e-12)
    assert np.all(rd[:, 0, 0] > 0)


def _assert_same_roots(actual, desired):
    """Each desired root has its own actual root within 1e-6 (order-free)."""
    actual = list(actual)
    assert len(actual) == len(desired)
    for root in desired:
        nearest = int(np.argmin(np.abs(np.array(actual) - root)))
        assert abs(actual.pop(nearest) - root) < 1e-6 * max(1.0, abs(root))


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_the_linearised_law_has_the_placed_poles(vehicle):
    """The lateral chain x -> pitch -> lagged torque, with the rotors' lag
    sped up by the thrust loop to tau / (1 + kappa) = the design lag."""
    params = vehicle_params(_model(vehicle))
    gains = design_se3(params)
    tau = gains.design_lag
    assert tau * (1 + gains.thrust_loop) == pytest.approx(params.motor_tau.max(), rel=1e-12)
    g = params.gravity
    kp, kd, kr, kw = gains.kp[0], gains.kd[0], gains.kr[1], gains.kw[1]
    # States x, v, theta, omega, alpha; theta_d = (-kp x - kd v) / g.
    lateral = np.array(
        [
            [0, 1, 0, 0, 0],
            [0, 0, g, 0, 0],
            [0, 0, 0, 1, 0],
            [0, 0, 0, 0, 1],
            [-kr * kp / g, -kr * kd / g, -kr, -kw, -1],
        ]
    )
    lateral[4] /= tau
    _assert_same_roots(np.linalg.eigvals(lateral), gains.poles["lateral"])
    vertical = np.array([[0, 1, 0], [0, 0, 1], [-gains.kp[2] / tau, -gains.kd[2] / tau, -1 / tau]])
    _assert_same_roots(np.linalg.eigvals(vertical), gains.poles["vertical"])
    for poles in gains.poles.values():
        assert np.all(poles.real < 0)
        assert -poles.real.sum() == pytest.approx(1 / tau)


@pytest.mark.parametrize("scenario", ["formation-square", "tracking-sinusoidal"])
def test_the_swarm_flies_with_se3(scenario):
    m = swarm_mj.simulate(scenario, "physical", controller="se3").metrics
    assert m["status"] == "ok" and m["controller"] == "se3"
    c = m["collisions"]
    assert c["agent_agent"] == c["agent_obstacle"] == c["ground"] == 0
    assert m["far_from_reference_share"] <= 0.05
