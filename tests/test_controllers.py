"""Vehicle parameters from the compiled model, and the mixer."""

import mujoco
import numpy as np
import pytest

from controllers.mixer import mix
from controllers.vehicle import VehicleError, load_vehicle, vehicle_params
from swarm_mj.common.paths import vehicle_path

CF = load_vehicle(vehicle_path("crazyflie"))


def test_parameters_come_from_the_model():
    model = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
    assert CF.mass == model.body_subtreemass[1]
    assert CF.hover_thrust == pytest.approx(model.body_subtreemass[1] * 9.81)
    np.testing.assert_allclose(np.diag(CF.inertia), model.body_inertia[1])
    np.testing.assert_allclose(np.linalg.norm(CF.rotor_pos[:, :2], axis=1), 0.046, rtol=1e-4)
    assert CF.timestep == model.opt.timestep
    np.testing.assert_allclose(CF.motor_tau, model.actuator_dynprm[:, 0])


def test_allocation_maps_rotor_thrusts_to_wrench():
    f = np.array([0.1, 0.0, 0.0, 0.0])  # rotor 1 alone: front right
    total, tx, ty, tz = CF.allocation @ f
    assert total == pytest.approx(0.1)
    assert tx < 0 and ty < 0  # right side up: roll negative; front up: pitch negative
    assert tz == pytest.approx(0.1 * CF.rotor_torque[0])


def test_mixer_is_exact_when_the_request_fits():
    rng = np.random.default_rng(0)
    thrust = rng.uniform(0.2, 0.35, 50)
    torque = rng.normal(size=(50, 3)) * [2e-4, 2e-4, 5e-5]
    f = mix(thrust, torque, CF.allocation, CF.thrust_min, CF.thrust_max)
    wrench = f @ CF.allocation.T
    np.testing.assert_allclose(wrench[:, 0], thrust, atol=1e-12)
    np.testing.assert_allclose(wrench[:, 1:], torque, atol=1e-12)


def test_mixer_saturates_yaw_first_then_roll_pitch():
    hover = np.array([CF.hover_thrust])
    big_yaw = np.array([[0.0, 0.0, 0.01]])  # far beyond what the rotors can give
    f = mix(hover, big_yaw, CF.allocation, CF.thrust_min, CF.thrust_max)
    w = f @ CF.allocation.T
    assert w[0, 0] == pytest.approx(CF.hover_thrust)  # thrust kept
    assert 0 < w[0, 3] < 0.01  # yaw reduced
    assert np.all(f >= CF.thrust_min - 1e-12) and np.all(f <= CF.thrust_max + 1e-12)
    # Roll beyond the limits: direction of roll kept, scaled; yaw dropped entirely.
    req = np.array([[0.05, 0.0, 0.002]])
    f = mix(hover, req, CF.allocation, CF.thrust_min, CF.thrust_max)
    w = f @ CF.allocation.T
    assert w[0, 1] > 0 and abs(w[0, 2]) < 1e-12 and abs(w[0, 3]) < 1e-9
    assert np.all(f >= -1e-12) and np.all(f <= CF.thrust_max + 1e-12)


def test_a_model_without_four_rotors_is_rejected():
    xml = """<mujoco><worldbody><body name="b"><freejoint/><geom size="0.1"/>
    <site name="s"/></body></worldbody><actuator>
    <general site="s" gear="0 0 1 0 0 0" ctrlrange="0 1"/></actuator></mujoco>"""
    with pytest.raises(VehicleError, match="expected 4 rotor actuators"):
        vehicle_params(mujoco.MjModel.from_xml_string(xml))
