"""Cascaded PID: gains placed on the compiled model's hover linearisation."""

import mujoco
import numpy as np
import pytest

from controllers import rows
from controllers.lqr import design_lqr
from controllers.pid import (
    ERROR_LIMITS,
    LAG_SPEEDUP,
    TORQUE_SHARE,
    PIDController,
    design_pid,
)
from controllers.vehicle import angular_acceleration_authority, vehicle_params
from swarm_mj.common.paths import vehicle_path


def _plant(vehicle):
    """g and the motor lag as MuJoCo's own linearisation of one physics step sees them."""
    model = mujoco.MjModel.from_xml_path(str(vehicle_path(vehicle)))
    lin = design_lqr(model)
    dt = model.opt.timestep
    g = lin.A[6, 4] / dt  # pitch -> x acceleration
    tau = -dt / np.log1p(-lin.B[12, 0])  # rotor command -> thrust blend per step
    return vehicle_params(model), g, tau


def _assert_same_roots(actual, desired):
    """Each desired root has its own actual root within 1e-6 (order-free)."""
    actual = list(actual)
    for root in desired:
        nearest = int(np.argmin(np.abs(np.array(actual) - root)))
        assert abs(actual.pop(nearest) - root) < 1e-6 * max(1.0, abs(root))


@pytest.mark.parametrize("vehicle", ["crazyflie", "research_quad"])
def test_the_linearised_cascade_has_the_placed_poles(vehicle):
    params, g, tau = _plant(vehicle)
    gains = design_pid(params)
    assert gains.design_lag == pytest.approx(tau, rel=1e-4)
    kp, kd, _ = gains.lateral
    ka, kr, kdd = gains.attitude[0], gains.rate[0], gains.rate_derivative
    # States x, v, theta, omega, alpha (lagged angular acceleration).
    lateral = np.array(
        [
            [0, 1, 0, 0, 0],
            [0, 0, g, 0, 0],
            [0, 0, 0, 1, 0],
            [0, 0, 0, 0, 1],
            [-kr * ka * kp / g, -kr * ka * kd / g, -kr * ka, -kr, -kdd - 1],
        ]
    )
    lateral[4] /= tau
    _assert_same_roots(np.linalg.eigvals(lateral), gains.poles["lateral"])
    pole_sum = -gains.poles["lateral"].real.sum()
    assert 1 / tau * (1 - 1e-6) <= pole_sum <= LAG_SPEEDUP / tau * (1 + 1e-6)
    # The attitude loop asks at most the rotors' angular acceleration about one
    # axis at full tilt.
    tilt = np.arctan(ERROR_LIMITS["tilt_acceleration"])
    one_axis = TORQUE_SHARE * angular_acceleration_authority(params)[:2].min()
    assert kr * ka * tilt <= one_axis * (1 + 1e-9) or (pole_sum == pytest.approx(1 / tau))
    kp, kd, _ = gains.vertical
    kdd_z = gains.vertical_acceleration
    vertical = np.array([[0, 1, 0], [0, 0, 1], [-kp / tau, -kd / tau, -(1 + kdd_z) / tau]])
    _assert_same_roots(np.linalg.eigvals(vertical), gains.poles["vertical"])
    ka, kr = gains.attitude[2], gains.rate[2]
    yaw = np.array([[0, 1, 0], [0, 0, 1], [-kr * ka / tau, -kr / tau, -(1 + kdd) / tau]])
    _assert_same_roots(np.linalg.eigvals(yaw), gains.poles["yaw"])
    for poles in gains.poles.values():
        assert np.all(poles.real < 0)


def test_faster_motors_and_more_authority_give_faster_loops():
    cf = vehicle_params(mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie"))))

    def variant(**changes):
        return design_pid(cf.__class__(**{**cf.__dict__, **changes})).poles["lateral"]

    strong = {"inertia": cf.inertia / 100}  # authority to spare: the lag alone sets it
    np.testing.assert_allclose(
        variant(motor_tau=cf.motor_tau / 2, **strong), 2 * variant(**strong), rtol=1e-9
    )
    # With its real rotors, halving the lag speeds the loop up less: the
    # rotors' angular acceleration caps it.
    faster = -variant(motor_tau=cf.motor_tau / 2).real.sum()
    nominal = -variant().real.sum()
    assert nominal < faster < 2 * nominal


def test_hover_needs_exactly_m_g_and_no_torque():
    params = vehicle_params(mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie"))))
    pid = PIDController(design_pid(params), 3, params.timestep)
    p = np.tile([0.0, 0.0, 1.0], (3, 1))
    zero = np.zeros((3, 3))
    wrench = pid.update(p, np.tile(np.eye(3), (3, 1, 1)), zero, zero, p, zero, zero)
    np.testing.assert_allclose(wrench[:, 0], params.mass * params.gravity)
    np.testing.assert_allclose(wrench[:, 1:], 0.0, atol=1e-15)


def test_the_position_loop_runs_at_100_hz():
    params = vehicle_params(mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie"))))
    pid = PIDController(design_pid(params), 1, params.timestep)
    assert pid.position_every * params.timestep == pytest.approx(0.01)
    p, zero, eye = np.array([[0.0, 0, 1]]), np.zeros((1, 3)), np.eye(3)[None]
    first = pid.update(p, eye, zero, zero, p, zero, zero)
    # The reference moves, but the held position-loop output does not change
    # until the next 100 Hz tick.
    moved = p + [[0.0, 0.0, 0.1]]
    held = [pid.update(p, eye, zero, zero, moved, zero, zero)[0, 0] for _ in range(4)]
    np.testing.assert_allclose(held, first[0, 0])
    assert pid.update(p, eye, zero, zero, moved, zero, zero)[0, 0] > first[0, 0]


@pytest.mark.parametrize("yaw", [0.0, 0.5 * np.pi])
def test_the_reference_s_jerk_is_fed_forward_as_the_turn_of_the_lift(yaw, monkeypatch):
    """At hover, a reference whose acceleration starts to grow along x at a jerk
    j asks the body z axis to turn towards x at j / g about world y (pid.
    jerk_turn: b3 x j / |a + g|): a body rate, fed to the rate loop as its
    command, so the torque about that axis grows by J kr j / g (and by the
    attitude loop's share of the step's turn, ka dt of it); without the
    feed-forward (a jerk limit of 0) there is none. Yawed a quarter turn, world
    y is the body's x: the same turn is a roll."""
    params = vehicle_params(mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie"))))
    gains, dt, g = design_pid(params), params.timestep, params.gravity
    jerk = 0.2 * g  # within the limit (1 g/s)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]])  # body to world
    p, zero = np.array([[0.0, 0, 1]]), np.zeros((1, 3))

    def wrench():
        pid = PIDController(gains, 1, dt)
        pid.update(p, rot, zero, zero, p, zero, zero)  # the position loop's tick
        a_ref = np.array([[jerk * dt, 0.0, 0.0]])
        return pid.update(p, rot, zero, zero, p, zero, a_ref)[0]

    fed = wrench()
    monkeypatch.setattr(rows, "JERK_LIMIT", 0.0)
    plain = wrench()
    turn = rot[0].T @ [0.0, jerk / g, 0.0]  # rad/s in the body frame
    axis = int(np.argmax(np.abs(turn)))
    gain = gains.rate[axis] * (1.0 + gains.attitude[axis] * dt)
    expected = params.inertia[axis, axis] * gain * turn[axis]
    np.testing.assert_allclose(fed - plain, np.eye(4)[1 + axis] * expected, rtol=1e-3, atol=1e-12)


def test_roll_pitch_and_yaw_at_their_limits_at_once_fit_the_rotors(tmp_path):
    """Every corner of the rate loop's limits (+-roll, +-pitch, +-yaw), mixed
    by the inverse allocation, moves each rotor from hover by at most its margin
    (roll and pitch within TORQUE_SHARE of it), and some rotor uses all of it:
    the limits are the largest that fit, over the built-ins and generated
    vehicles of both layouts."""
    import itertools

    from models.generate import random_spec, write_vehicle

    files = [vehicle_path(v) for v in ("crazyflie", "research_quad")]
    files += [write_vehicle(random_spec(s), tmp_path) for s in range(12)]
    for path in files:
        p = vehicle_params(mujoco.MjModel.from_xml_path(str(path)))
        limit = design_pid(p).angular_acceleration_limit
        hover = p.hover_rotor_thrusts
        margin = np.minimum(hover - p.thrust_min, p.thrust_max - hover)
        inv = np.linalg.inv(p.allocation)
        worst_rp, worst = np.zeros(4), np.zeros(4)
        for signs in itertools.product((-1, 1), repeat=3):
            torque = np.diag(p.inertia) * limit * signs
            rp = np.abs(inv[:, 1:3] @ torque[:2])
            worst_rp = np.maximum(worst_rp, rp)
            worst = np.maximum(worst, np.abs(inv[:, 1:] @ torque))
        assert (worst_rp <= TORQUE_SHARE * margin * (1 + 1e-9)).all(), path
        assert (worst <= margin * (1 + 1e-9)).all(), path
        assert np.isclose(worst_rp / margin, TORQUE_SHARE).any(), path


def test_the_desired_tilt_stays_within_the_tilt_limit_whatever_the_vertical_loop_asks():
    """Braking a climb asks for little lift; the horizontal part is then cut
    with it, so the desired body z stays within atan(tilt_limit) of vertical
    (a bound on the horizontal acceleration alone allowed up to 83 degrees)."""
    model = mujoco.MjModel.from_xml_path(str(vehicle_path("research_quad")))
    gains = design_pid(vehicle_params(model))
    rng = np.random.default_rng(0)
    n = 200
    pid = PIDController(gains, n, model.opt.timestep)
    pos = rng.uniform(-1, 1, (n, 3))
    vel = rng.uniform(-3, 3, (n, 3))
    ref = pos + rng.uniform(-5, 5, (n, 3))
    a_ref = rng.uniform(-10, 10, (n, 3))
    rot = np.broadcast_to(np.eye(3), (n, 3, 3))
    pid.update(pos, rot, vel, np.zeros((n, 3)), ref, np.zeros((n, 3)), a_ref)
    b3 = pid.state["b3_des"]
    tilt = np.arccos(np.clip(b3[:, 2], -1, 1))
    limit = np.arctan(ERROR_LIMITS["tilt_acceleration"])
    assert tilt.max() <= limit + 1e-9
    assert tilt.max() > 0.99 * limit  # the bound is reached: the test can see it
    assert (pid.state["held_acc"][:, 2] < 0).any()  # some asked to brake a climb
