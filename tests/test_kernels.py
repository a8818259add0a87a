"""The compiled closed loop (swarm_mj/sim/kernels.py) and the laws it composes.

Each law is defined once (controllers/compiled.py): the numpy API and the
loop run the same compiled functions. What is tested here: the laws against
closed forms; the loop's composition of them (order, state, scoring) against
the numpy API's; `fly` against the per-step path; limits and gains reaching
the compiled code when a run begins; the disk cache's stamp covering the
laws' files."""

import math
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

import swarm_mj
from controllers import CONTROLLERS, UnknownController, compiled, lqr, pid, rows, se3
from controllers.lqr import design_lqr, integrate_position_error
from controllers.reference import ReferenceGenerator, acceleration_limit, reference_bandwidth
from controllers.rows import clip_rows
from controllers.vehicle import vehicle_params
from swarm_mj.common.paths import vehicle_path
from swarm_mj.sim import kernels
from swarm_mj.sim.physical import make_controller
from swarm_mj.sim.rotors import RotorForces, quat_to_mat

N = 6
PERIOD, STEPS = 0.1, 50
TIMINGS = ("wall_time_s", "setup_time_s", "versions")


def _random_states(rng, n, count, start):
    """`count` (qpos, qvel) of n free bodies (7 + 6 per body), near `start`,
    tilted up to about 70 degrees, some far off the reference."""
    for _ in range(count):
        qpos = np.zeros(7 * n)
        qvel = np.zeros(6 * n)
        for i in range(n):
            far = rng.random() < 0.3
            qpos[7 * i : 7 * i + 3] = start[i] + rng.normal(0, 1.0 if far else 0.05, 3)
            axis = rng.normal(size=3)
            angle = rng.uniform(0, 1.2)
            quat = np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis / np.linalg.norm(axis)]
            qpos[7 * i + 3 : 7 * i + 7] = quat * (1 if rng.random() < 0.5 else -1)
            qvel[6 * i : 6 * i + 3] = rng.normal(0, 2.0 if far else 0.05, 3)
            qvel[6 * i + 3 : 6 * i + 6] = rng.normal(0, 3.0, 3)
        yield qpos, qvel


def _warning_counts(model):
    """MuJoCo's warning counts as a run binds them (`data.warning.number`, a
    strided view): an array of another layout would compile the step again."""
    return mujoco.MjData(model).warning.number


def _loop(controller, model, start, adr, dt, amax):
    params = vehicle_params(model)
    return kernels.FlightLoop(
        controller, CONTROLLERS[controller].design(model), params, start, adr, dt, PERIOD,
        1.5, amax, far=0.15, runaway_speed=50.0, runaway_distance=10.0,
    )  # fmt: skip


@pytest.mark.parametrize("vehicle", ["crazyflie", "research_quad"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_compiled_step_composes_the_laws_as_the_numpy_api_does(vehicle, controller):
    """Reference, law, mixer, rotors and scoring, called one by one through the
    numpy API, against the loop's one compiled call per step: the same
    functions in the same order, so the same numbers, bit for bit, over random
    states that drive every saturation (a lost vehicle, a weak motor)."""
    model = mujoco.MjModel.from_xml_path(str(vehicle_path(vehicle)))
    params = vehicle_params(model)
    dt = model.opt.timestep
    rng = np.random.default_rng(7)
    start = rng.uniform(-3, 3, (N, 3)) + [0, 0, 4]
    adr = np.column_stack([7 * np.arange(N), 6 * np.arange(N), np.arange(N) + 1])
    amax = acceleration_limit(params)

    control = make_controller(controller, model, N, dt)
    ref = ReferenceGenerator(start, PERIOD, dt, 1.5, amax, reference_bandwidth(PERIOD, params))
    rotors = RotorForces(params, adr[:, 2], adr[:, 0], dt)
    rotors.efficiency = np.ones((N, 4))
    rotors.efficiency[2, 1] = 0.6
    loop = _loop(controller, model, start, adr, dt, amax)
    loop.efficiency[:] = rotors.efficiency
    live = np.ones(N, dtype=bool)
    live[4] = False  # a lost vehicle: its motors stop
    rotors.lost = ~live
    loop.set_live(live)

    xfrc = np.zeros((N + 1, 6))
    warnings = _warning_counts(model)
    sq_err, samples, far = 0.0, 0, 0
    states = _random_states(rng, N, 3 * (STEPS + 1), start)
    for _ in range(3):
        waypoint = start + rng.normal(0, 0.4, (N, 3))
        ref.new_waypoint(waypoint)
        loop.new_waypoint(waypoint)
        qpos, qvel = next(states)
        for s in range(STEPS):
            data = SimpleNamespace(qpos=qpos, qvel=qvel, xfrc_applied=np.zeros((N + 1, 6)))
            pos = qpos.reshape(N, 7)[:, :3]
            quat = qpos.reshape(N, 7)[:, 3:]
            vel, rate = qvel.reshape(N, 6)[:, :3], qvel.reshape(N, 6)[:, 3:]
            cmd = control(
                pos, quat, quat_to_mat(quat), vel, rate, rotors.thrust,
                ref.position, ref.velocity, ref.acceleration,
            )  # fmt: skip
            rotors.apply(data, cmd)
            if s == 0:  # later steps' commands come with the last step's score
                loop.bind(qpos, qvel, xfrc, warnings)
                loop.step(score=False, control=True, measured=False, check=False)
            np.testing.assert_array_equal(xfrc, data.xfrc_applied)
            np.testing.assert_array_equal(loop.thrust, rotors.thrust)
            # The next state, then the reference's step and the score.
            qpos, qvel = next(states)
            err = qpos.reshape(N, 7)[:, :3] - ref.step()[0]
            e2 = np.einsum("ni,ni->n", err[live], err[live])
            sq_err += e2.sum()
            far += int(np.count_nonzero(e2 > 0.15**2))
            samples += int(live.sum())
            last = s == STEPS - 1
            loop.bind(qpos, qvel, xfrc, warnings)
            code, _ = loop.step(score=True, control=not last, measured=False, check=False)
            assert code == kernels.OK
            np.testing.assert_array_equal(loop.reference, ref.position)
            np.testing.assert_array_equal(loop.error, err)
    got = loop.accumulators()
    assert got[0] == pytest.approx(sq_err, rel=1e-12)  # summed in another order
    assert got[1:] == (samples, far)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_swarm_hovering_on_its_reference_stays_at_hover(controller):
    """The closed form of hover: each body gets m g up and no torque, and the
    rotors stay at the hover thrust."""
    model = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
    params = vehicle_params(model)
    n, dt = 3, model.opt.timestep
    start = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 2.0]])
    adr = np.column_stack([7 * np.arange(n), 6 * np.arange(n), np.arange(n)])
    loop = _loop(controller, model, start, adr, dt, acceleration_limit(params))
    loop.new_waypoint(start)
    qpos = np.concatenate([np.r_[p, 1.0, 0.0, 0.0, 0.0] for p in start])
    qvel = np.zeros(6 * n)
    xfrc = np.zeros((n, 6))
    loop.bind(qpos, qvel, xfrc, _warning_counts(model))
    for _ in range(5):
        loop.step(score=True, control=True, measured=False, check=True)
        weight = params.mass * params.gravity
        np.testing.assert_allclose(xfrc[:, 2], weight, rtol=1e-9)
        np.testing.assert_allclose(xfrc[:, [0, 1, 3, 4, 5]], 0.0, atol=1e-9 * weight)
        np.testing.assert_allclose(loop.thrust, np.tile(params.hover_rotor_thrusts, (n, 1)))
        np.testing.assert_array_equal(loop.error, 0.0)


def test_the_rotor_lag_is_the_exact_first_order_step():
    model = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
    params = vehicle_params(model)
    dt, tau = model.opt.timestep, params.motor_tau
    rotors = RotorForces(params, np.array([1, 2]), np.array([0, 7]), dt)
    rotors.lost = np.array([False, True])
    hover = params.hover_rotor_thrusts
    command = np.tile(hover * 1.1, (2, 1))
    data = SimpleNamespace(qpos=np.tile([0, 0, 1, 1.0, 0, 0, 0], 2), xfrc_applied=np.zeros((3, 6)))
    for k in range(1, 6):
        rotors.apply(data, command)
        decay = np.exp(-k * dt / tau)
        np.testing.assert_allclose(rotors.thrust[0], command[0] + (hover - command[0]) * decay)
        np.testing.assert_allclose(rotors.thrust[1], hover * decay)  # a lost vehicle's: to zero


def test_the_lqr_integral_runs_inside_its_range_and_is_bounded():
    model = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
    design = design_lqr(model)
    ref = np.zeros((3, 3))
    position = np.array([[0.01, -0.02, 0.0], [1.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    velocity = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    got = integrate_position_error(design, np.zeros((3, 3)), position, velocity, ref, ref, 0.1)
    np.testing.assert_array_equal(got[0], position[0] * 0.1)  # inside: e dt
    np.testing.assert_array_equal(got[1], 0.0)  # a position error beyond the limit
    np.testing.assert_array_equal(got[2], [0.01 * 0.1, 0.0, 0.0])  # too fast in y only
    bound = lqr.INTEGRAL_LIMIT * design.integral_time
    big = integrate_position_error(
        design, np.full((3, 3), 2 * bound), position, velocity, ref, ref, 0.1
    )
    np.testing.assert_array_equal(big, bound)


def test_the_row_clip_scales_to_the_limit_and_keeps_the_direction():
    rng = np.random.default_rng(3)
    v = rng.normal(0, 2, (200, 3))
    out = clip_rows(v, 1.5)
    norms = np.linalg.norm(v, axis=1)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), np.minimum(norms, 1.5))
    np.testing.assert_allclose(out * norms[:, None], v * np.linalg.norm(out, axis=1)[:, None])
    assert clip_rows(v, None) is v


FLY_CASES = [
    ("tracking-sinusoidal", "lqr"),
    ("tracking-sinusoidal", "pid"),
    ("formation-square", "lqr"),
    ("corridor", "pid"),
    ("formation-square", "se3"),
    ("corridor", "se3"),
]


@pytest.mark.parametrize(("scenario", "controller"), FLY_CASES)
def test_fly_equals_the_per_step_path(monkeypatch, scenario, controller):
    """`fly` (whole periods compiled, MuJoCo's C step called from them) and the
    per-step path (MuJoCo stepped from Python, `FlightLoop.step` once a step)
    run the same compiled step on the same state in the same order: metrics
    and trajectories equal bit for bit."""
    overrides = {"iterations": 20}
    flown = swarm_mj.simulate(scenario, "physical", overrides=overrides, controller=controller)
    monkeypatch.setattr(kernels, "mj_step_address", lambda: None)
    calls = []
    real = kernels.FlightLoop.step
    monkeypatch.setattr(
        kernels.FlightLoop, "step", lambda self, **flags: calls.append(1) or real(self, **flags)
    )
    stepped = swarm_mj.simulate(scenario, "physical", overrides=overrides, controller=controller)
    assert len(calls) > 20 * 50  # it did run per step
    a = {k: v for k, v in flown.metrics.items() if k not in TIMINGS}
    b = {k: v for k, v in stepped.metrics.items() if k not in TIMINGS}
    assert a == b
    assert flown.trajectory.keys() == stepped.trajectory.keys()
    for key, value in flown.trajectory.items():
        np.testing.assert_array_equal(value, stepped.trajectory[key], err_msg=key)


@pytest.mark.parametrize(
    ("module", "name", "value", "controller"),
    [
        (lqr, "INTEGRAL_LIMIT", 0.0, "lqr"),  # no integral action
        (pid, "INTEGRAL_LIMIT", 0.0, "pid"),
        (lqr, "ERROR_LIMITS", {**lqr.ERROR_LIMITS, "position": 0.02}, "lqr"),
        (rows, "JERK_LIMIT", 0.0, "se3"),  # no W_d feedforward
        (rows, "JERK_LIMIT", 0.0, "pid"),  # no jerk feed-forward
    ],
    ids=["lqr-integral", "pid-integral", "lqr-position", "se3-jerk", "pid-jerk"],
)
def test_a_limit_changed_at_run_time_changes_the_flight(
    monkeypatch, module, name, value, controller
):
    """Limits reach the compiled loop as fields of its constants, filled when a
    run begins: a change to the controller module's limit changes the physical
    flight (cached compiled code notwithstanding), and undoing it restores it."""

    def rmse():
        m = swarm_mj.simulate(
            "tracking-sinusoidal", "physical", overrides={"iterations": 20}, controller=controller
        ).metrics
        return m["tracking_rmse"], m["leader_tracking_rmse"]

    before = rmse()
    monkeypatch.setattr(module, name, value)
    changed = rmse()
    monkeypatch.undo()
    assert changed != before
    assert rmse() == before


def test_the_cache_stamp_covers_the_files_a_law_calls_into(tmp_path):
    """numba's cache sees only the cached function's own file; the laws' stamp
    also covers the controllers package and the declared dependencies."""
    law, other = tmp_path / "law.py", tmp_path / "other.py"
    law.write_text("x = 1\n")
    other.write_text("y = 1\n")
    compiled.decorators(str(law), depends=(str(other),))
    before = compiled.laws_digest(str(law))
    assert compiled.laws_digest(str(law)) == before
    other.write_text("y = 2  # a changed law\n")
    assert compiled.laws_digest(str(law)) != before
    assert compiled.laws_digest(kernels.__file__) != compiled.laws_digest(lqr.__file__)
    stamp = kernels.step._cache._impl.locator.get_source_stamp()
    assert stamp[1] == compiled.laws_digest(kernels.__file__)


def test_the_registry_names_the_controllers_and_refuses_others():
    assert list(CONTROLLERS) == ["lqr", "pid", "se3"] and "pid" in CONTROLLERS
    assert {CONTROLLERS[c].code for c in CONTROLLERS} == {kernels.LQR, kernels.PID, kernels.SE3}
    with pytest.raises(UnknownController, match=r"^controller: 'mpc' is not one of lqr, pid, se3$"):
        CONTROLLERS.lookup("mpc")
    model = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
    assert isinstance(CONTROLLERS["pid"].design(model), pid.PIDGains)
    assert math.isfinite(CONTROLLERS["lqr"].design(model).integral_time)
    assert isinstance(CONTROLLERS["se3"].design(model), se3.SE3Gains)


def test_the_jerk_turns_the_thrust_axis_by_its_part_across_it_and_no_faster_than_its_limit():
    """rows.jerk_rate (the PID's jerk feed-forward and the SE(3) law's W_d):
    the thrust axis b3 turns at b3 x j / lift, so a jerk along b3 does not
    turn it and one across it does at |j| / lift, towards j; beyond the limit
    the jerk is clipped to it; the first step has no jerk; the last
    acceleration becomes this step's."""
    jerk_rate = rows.jerk_rate
    rng = np.random.default_rng(3)
    dt, lift, out = 0.002, 9.81, np.zeros(3)
    for _ in range(200):
        b3 = rng.normal(size=3)
        b3 /= np.linalg.norm(b3)
        across = np.cross(b3, rng.normal(size=3))
        across *= rng.uniform(0.1, 5.0) / np.linalg.norm(across)  # m/s^3
        along = rng.normal() * b3
        last, now = rng.normal(size=3), np.zeros(3)
        now[:] = last + (across + along) * dt
        kept = last.copy()
        jerk_rate(now, kept, 1.0, dt, False, b3, 1e3, lift, out)
        np.testing.assert_allclose(out, np.cross(b3, across) / lift, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(out), np.linalg.norm(across) / lift, rtol=1e-6)
        assert np.all(kept == now)
        limit = 0.5 * np.linalg.norm(across + along)
        jerk_rate(now, last.copy(), 1.0, dt, False, b3, limit, lift, out)
        scale = limit / np.linalg.norm(across + along)
        np.testing.assert_allclose(out, scale * np.cross(b3, across) / lift, atol=1e-9)
        jerk_rate(now, last.copy(), 1.0, dt, True, b3, 1e3, lift, out)
        assert not out.any()


def test_a_row_inside_its_bound_is_scaled_by_exactly_what_the_root_would_give():
    # row_scale skips the root and the division inside the bound; the factor
    # must be norm_scale's, bit for bit, at the bound and a few ulps off it too.
    from controllers.rows import norm_scale, row_scale

    rng = np.random.default_rng(7)
    cases = [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (3.0, 4.0, 0.0, 5.0), (1.0, 0, 0, np.inf)]
    cases += [(0.0, 0.0, 1e-13, 1e-13), (1e-13, 0.0, 0.0, 5e-13)]
    for v in rng.normal(size=(2000, 3)) * rng.choice([1e-6, 1e-2, 1.0, 1e3], (2000, 1)):
        norm = math.sqrt(v @ v)
        for limit in (norm, np.nextafter(norm, 0), np.nextafter(norm, np.inf), 2 * norm, norm / 2):
            cases.append((*v, limit))
    for x, y, z, limit in cases:
        want = norm_scale(math.sqrt(x * x + y * y + z * z), limit)
        assert row_scale(x, y, z, limit) == want, (x, y, z, limit)
