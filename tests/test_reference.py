"""The reference generator between planner waypoints: on time where it can be,
within the vehicle's bounds always."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.reference import REFERENCE_AUTHORITY, ReferenceGenerator, acceleration_limit
from controllers.vehicle import load_vehicle
from swarm_mj.common.paths import vehicle_path

PERIOD, DT = 0.1, 0.002
STEPS = round(PERIOD / DT)


def _fly(waypoints, **bounds):
    """All reference samples (K * STEPS, N, 3) x (p, v, a) for waypoints (K, N, 3)."""
    ref = ReferenceGenerator(waypoints[0], PERIOD, DT, **bounds)
    out = []
    for w in waypoints[1:]:
        ref.new_waypoint(w)
        out += [tuple(x.copy() for x in ref.step()) for _ in range(STEPS)]
    p, v, a = (np.array(x) for x in zip(*out, strict=True))
    return np.concatenate([waypoints[:1], p]), v, a


def test_position_velocity_and_acceleration_are_consistent():
    rng = np.random.default_rng(0)
    waypoints = np.cumsum(rng.normal(scale=0.1, size=(30, 3, 3)), axis=0)
    p, v, a = _fly(waypoints, max_speed=1.5, max_acceleration=5.0)
    np.testing.assert_allclose(np.diff(p, axis=0) / DT, v, atol=1e-9)
    v_all = np.concatenate([np.zeros((1, 3, 3)), v])
    np.testing.assert_allclose(np.diff(v_all, axis=0) / DT, a, atol=1e-6)
    # Continuous: no velocity jump larger than one step of the bounded acceleration.
    assert np.abs(np.diff(v, axis=0)).max() <= 5.0 * DT + 1e-9


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    jump=st.floats(0.01, 2.0),
    vmax=st.floats(0.2, 3.0),
    amax=st.floats(0.5, 10.0),
)
def test_speed_and_acceleration_never_exceed_the_bounds(seed, jump, vmax, amax):
    # Waypoints that jump anywhere, as after a hand-over: the bounds still hold
    # at every physics step (the old Hermite reference reached 4/3 of the speed
    # bound and ~100 m/s^2 here).
    rng = np.random.default_rng(seed)
    waypoints = rng.uniform(-jump, jump, size=(12, 4, 3))
    _, v, a = _fly(waypoints, max_speed=vmax, max_acceleration=amax)
    assert np.linalg.norm(v, axis=-1).max() <= vmax * (1 + 1e-9)
    assert np.linalg.norm(a, axis=-1).max() <= amax * (1 + 1e-9)


def test_a_feasible_path_is_followed_on_time():
    # A slow sinusoid (peak 0.6 m/s, 0.7 m/s^2): waypoints are reached at the
    # end of their period, as the integrator model assumes.
    t = np.arange(0, 8.0 + PERIOD / 2, PERIOD)
    waypoints = np.stack([0.3 * t, 0.5 * np.sin(1.2 * t), np.ones_like(t)], axis=-1)[:, None]
    waypoints[0] = waypoints[1] - [0.3 * PERIOD, 0.6 * PERIOD, 0]  # start on the path
    p, _, _ = _fly(waypoints, max_speed=1.5, max_acceleration=4.9)
    at_waypoints = p[STEPS::STEPS]
    late = np.linalg.norm(at_waypoints[20:] - waypoints[1:][20:], axis=-1)
    assert late.max() < 0.005


def test_without_new_waypoints_it_settles_on_the_last_one():
    ref = ReferenceGenerator(np.zeros((1, 3)), PERIOD, DT, max_speed=1.0, max_acceleration=4.0)
    ref.new_waypoint(np.array([[0.5, 0.0, 0.0]]))
    trace = np.array([ref.step()[0][0, 0] for _ in range(2000)])
    assert trace[-1] == pytest.approx(0.5, abs=1e-6)
    assert trace.max() < 0.5 + 0.05  # little overshoot on the way


def test_acceleration_limit_comes_from_the_model():
    cf = load_vehicle(vehicle_path("crazyflie"))
    up = cf.thrust_max.sum() / cf.mass - cf.gravity  # thrust-to-weight ~2: about g
    assert acceleration_limit(cf) == pytest.approx(REFERENCE_AUTHORITY * min(cf.gravity, up))


def test_the_filter_is_no_faster_than_the_vehicle_can_tilt(tmp_path):
    """w = min(2 / period, TILT_SQUARED_BANDWIDTH / tilt time^2): the Crazyflie
    keeps the planner's pace, a slow heavy vehicle a filter slower by the
    square of its tilt time, a slow planner its own pace."""
    import mujoco

    from controllers.reference import (
        TILT_SQUARED_BANDWIDTH,
        acceleration_limit,
        reference_bandwidth,
    )
    from controllers.vehicle import tilt_time, vehicle_params
    from models.generate import random_spec, write_vehicle
    from swarm_mj.common.paths import vehicle_path

    def params(path):
        return vehicle_params(mujoco.MjModel.from_xml_path(str(path)))

    crazyflie = params(vehicle_path("crazyflie"))
    heavy = params(write_vehicle(random_spec(20), tmp_path))  # 1.8 kg, 0.4 m arms
    # Exactly the planner's pace: 0.61 / 0.174^2 = 20.1 leaves it 0.5% of room,
    # so a change to its tilt time shows here.
    assert reference_bandwidth(0.1, crazyflie) == 20.0
    tilt = tilt_time(heavy, acceleration_limit(heavy))
    assert tilt > 0.3
    assert reference_bandwidth(0.1, heavy) == pytest.approx(TILT_SQUARED_BANDWIDTH / tilt**2)
    assert reference_bandwidth(0.1, heavy) < 0.3 * reference_bandwidth(0.1, crazyflie)
    assert reference_bandwidth(1.0, crazyflie) == 2.0  # a slow planner: its own pace
