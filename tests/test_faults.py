"""Injected faults ([faults]): the fault models themselves, and the swarm's
tolerance of them in the ideal and the physical model."""

import numpy as np
import pytest

import swarm_mj
from controllers.estimator import KalmanFilter
from swarm_mj.planning.topology import JointConnectivity, adjacency, drop_links
from swarm_mj.scenario import WindSpec
from swarm_mj.sim.faults import Sensor, Wind
from swarm_mj.studies.flightcheck import check

# ----------------------------------------------------------------- fault models


def test_links_drop_independently_with_the_given_probability():
    rng = np.random.default_rng(0)
    full = adjacency(np.random.default_rng(1).uniform(0, 1, (30, 3)), 10.0)
    kept = np.stack([drop_links(full, 0.3, rng) for _ in range(200)])
    assert np.array_equal(kept, kept.transpose(0, 2, 1))  # a link is lost both ways
    assert not kept[:, np.eye(30, dtype=bool)].any()
    share = kept.sum() / (200 * full.sum())
    # 87,000 link draws: the kept share is 0.7 within 4 standard deviations.
    assert abs(share - 0.7) < 4 * np.sqrt(0.21 / (200 * full.sum() / 2))


def test_joint_connectivity_is_over_the_horizon():
    # Three agents in a line; only one of the two links is up at a time.
    a, b = np.zeros((3, 3), bool), np.zeros((3, 3), bool)
    a[0, 1] = a[1, 0] = True
    b[1, 2] = b[2, 1] = True
    live = np.ones(3, bool)
    for horizon, expected in ((1, False), (2, True)):
        joint = JointConnectivity(3, horizon)
        seen = [joint.update(k, (a, b)[k % 2], live) for k in range(6)]
        assert seen[horizon - 1 :] == [expected] * (7 - horizon)
    joint = JointConnectivity(3, 3)  # a blackout of 3 iterations after connected ones
    seen = [joint.update(k, a | b if k < 3 else a & b, live) for k in range(8)]
    assert seen == [None, None, True, True, True, False, False, False]


def test_the_sensor_delays_by_whole_samples_and_adds_the_noise_asked_for():
    truth = np.arange(20.0)[:, None, None] * np.ones((1, 2, 3))
    sensor = Sensor(truth[0], -truth[0], position_noise=0.0, velocity_noise=0.0, delay=3, rng=None)
    read = [sensor.read(x, -x) for x in truth]
    positions, velocities = (np.stack([r[i] for r in read]) for i in (0, 1))
    np.testing.assert_array_equal(positions[3:], truth[:-3])
    np.testing.assert_array_equal(velocities[3:], -truth[:-3])
    np.testing.assert_array_equal(positions[:3], np.zeros((3, 2, 3)))  # the initial state, held
    noisy = Sensor(
        np.zeros((50, 3)),
        np.zeros((50, 3)),
        position_noise=0.02,
        velocity_noise=0.1,
        delay=0,
        rng=np.random.default_rng(0),
    )
    p, v = zip(*(noisy.read(np.zeros((50, 3)), np.zeros((50, 3))) for _ in range(200)), strict=True)
    assert np.std(p) == pytest.approx(0.02, rel=0.03)
    assert np.std(v) == pytest.approx(0.1, rel=0.03)
    clean = Sensor(truth[0], None, position_noise=0.0, velocity_noise=0.0, delay=0, rng=None)
    x = truth[5]
    assert clean.read(x)[0] is x  # no fault: the true array, untouched


def test_gusts_have_the_given_spread_and_correlation_time():
    dt, tau = 0.01, 0.5
    spec = WindSpec(force=(0.03, 0.0, -0.01), gust_std=0.02, gust_time=tau)
    wind = Wind(spec, 200, dt, np.random.default_rng(0))
    forces = np.stack([wind.step().copy() for _ in range(1000)])  # (T, 200, 3)
    gust = forces - np.array(spec.force)
    assert gust.mean() == pytest.approx(0.0, abs=1e-3)
    assert gust.std() == pytest.approx(0.02, rel=0.05)
    lag = round(tau / dt)
    corr = np.mean(gust[lag:] * gust[:-lag]) / gust.var()
    assert corr == pytest.approx(np.exp(-1.0), abs=0.05)
    steady = Wind(WindSpec(force=(0.03, 0.0, 0.0)), 4, dt, np.random.default_rng(0))
    np.testing.assert_array_equal(steady.step(), np.tile([0.03, 0.0, 0.0], (4, 1)))
    assert Wind(WindSpec(), 4, dt, None).calm


def test_the_kalman_filter_estimates_better_than_it_measures():
    dt, n, steps = 0.002, 100, 3000
    rng = np.random.default_rng(0)
    t = np.arange(1, steps + 1) * dt
    # A swing of 1 m at 0.5 Hz on every axis, measured with 2 cm of noise.
    w = np.pi
    p = np.sin(w * t)[:, None, None] * np.ones((1, n, 3))
    v = w * np.cos(w * t)[:, None, None] * np.ones((1, n, 3))
    a = -(w**2) * p
    kf = KalmanFilter(p[0] * 0, v[0] * 0 + w, dt, position_std=0.02, velocity_std=0.0)
    errors = []
    for k in range(steps):
        measured = p[k] + 0.02 * rng.standard_normal((n, 3))
        est, vel = kf.update(a[k] + 0.5 * rng.standard_normal((n, 3)), measured)
        errors.append((est - p[k], vel - v[k]))
    pos_err, vel_err = (np.array([e[i] for e in errors[500:]]) for i in (0, 1))
    assert np.std(pos_err) < 0.5 * 0.02  # better than the sensor
    assert abs(np.mean(pos_err)) < 1e-3  # and unbiased
    assert np.std(vel_err) < 0.1  # m/s, with no velocity sensor at all


# ----------------------------------------------------------------- the swarm with faults


def _late(m):
    err = np.asarray(m["formation_error"])
    return float(err[-max(1, len(err) // 4) :].max())


def _no_swarm_collisions(m):
    c = m["collisions"]
    return c["agent_agent"] == c["agent_obstacle"] == c["ground"] == 0


FORMATIONS = ["formation-square", "formation-triangle", "formation-snake"]
LINK_LOSS = {"faults.link_drop_probability": 0.3, "iterations": 150}


def _slow_but_first(params):
    """The first parameter in the default run, the others in the slow set."""
    return [params[0], *(pytest.param(p, marks=pytest.mark.slow) for p in params[1:])]


@pytest.mark.parametrize("scenario", _slow_but_first(FORMATIONS))
def test_formation_is_reached_with_30_percent_link_loss_ideal(scenario):
    # At the physical model's speed bound, every seed forms.
    for seed in range(30):
        m = swarm_mj.simulate(
            scenario, seed=seed, overrides={**LINK_LOSS, "planner.max_speed": 1.5}
        ).metrics
        assert m["status"] == "ok" and m["convergence_iteration"] is not None, seed
        assert m["communication"]["jointly_connected"], seed
        assert m["communication"]["delivered_link_share"] == pytest.approx(0.7, abs=0.06)


@pytest.mark.parametrize("scenario", _slow_but_first(FORMATIONS))
def test_unbounded_jumps_can_strand_an_agent_and_the_run_says_so(scenario):
    # The paper's unbounded jumps: an agent whose links all drop stays while
    # its neighbours jump metres away, out of range for good (3-4 seeds in
    # 100). Every run that does not form has lost joint connectivity, and says so.
    formed = 0
    for seed in range(50):
        m = swarm_mj.simulate(scenario, seed=seed, overrides=LINK_LOSS).metrics
        if m["convergence_iteration"] is not None:
            formed += 1
        else:
            assert not m["communication"]["jointly_connected"], seed
            assert "disconnected" in m["warnings"][0], seed
    assert formed >= 45


def test_formation_is_reached_with_30_percent_link_loss_physical():
    m = swarm_mj.simulate("formation-square", model="physical", overrides=LINK_LOSS).metrics
    assert m["status"] == "ok" and _no_swarm_collisions(m)
    assert _late(m) < 0.05  # the physical model's criterion
    assert m["communication"]["jointly_connected"]


def test_a_blackout_longer_than_the_horizon_is_reported():
    base = {"iterations": 150, "faults.connectivity_horizon": 10}
    short = swarm_mj.simulate(
        "formation-square", overrides={**base, "faults.blackout": {"start": 5, "length": 9}}
    ).metrics
    assert short["communication"]["jointly_connected"] and short["warnings"] == []
    long = swarm_mj.simulate(
        "formation-square", overrides={**base, "faults.blackout": {"start": 5, "length": 30}}
    ).metrics
    c = long["communication"]
    assert not c["jointly_connected"]
    # Windows of 10 iterations inside iterations 5-34 hold no link at all: 21 of them.
    assert c["first_not_jointly_connected_iteration"] == 14
    assert c["not_jointly_connected_iterations"] == 21
    assert "disconnected" in long["warnings"][0] and "connectivity_horizon" in long["warnings"][0]
    # The swarm froze during the blackout and still formed after it.
    assert long["convergence_iteration"] is not None and long["convergence_iteration"] > 35


def test_a_run_shorter_than_the_horizon_is_not_judged_and_says_so():
    m = swarm_mj.simulate(
        "formation-square",
        overrides={
            "iterations": 30,
            "faults.connectivity_horizon": 50,
            "faults.blackout": {"start": 0, "length": 30},
        },
    ).metrics
    assert m["communication"]["jointly_connected"] is None
    assert "not judged" in m["warnings"][0]


@pytest.mark.parametrize(("scenario", "loss"), [("tracking-sinusoidal", 150), ("corridor", 120)])
def test_the_swarm_survives_its_leader_mid_mission_physical(scenario, loss):
    r = swarm_mj.simulate(
        scenario, model="physical", overrides={"faults.leader_loss_iteration": loss}
    )
    m, t = r.metrics, r.trajectory
    lost = int(t["leader"][loss - 1])
    assert not t["active"][-1, lost] and t["leader"][-1] != lost
    assert t["positions"][-1, lost, 2] < 0.1  # its motors stopped: it fell
    assert m["status"] == "ok" and m["goal_reached"]
    assert _no_swarm_collisions(m) and m["collisions"]["lost_vehicle"] >= 1
    err = np.asarray(m["formation_error"])  # among the survivors
    assert err[-1] < 0.05
    # Re-formed: the last disturbance (a leader switch) settles below 0.05.
    assert np.median(err[loss + 50 :]) < 0.05


@pytest.mark.parametrize("controller", ["lqr", "pid"])
def test_tracking_meets_its_tolerances_in_noise_and_wind(controller):
    faults = [
        "faults.position_noise=0.02",
        "faults.wind.force=[0.03, 0.0, 0.0]",  # N, a tenth of the Crazyflie's weight
        "faults.wind.gust_std=0.01",
    ]
    row = check("tracking-sinusoidal", controller, overrides=faults)
    assert not row["failed"], row


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["tracking-linear", "tracking-sawtooth"])
@pytest.mark.parametrize("controller", ["lqr", "pid"])
def test_every_tracking_scenario_meets_its_tolerances_in_noise_and_wind(scenario, controller):
    faults = [
        "faults.position_noise=0.02",
        "faults.wind.force=[0.03, 0.0, 0.0]",
        "faults.wind.gust_std=0.01",
    ]
    row = check(scenario, controller, overrides=faults)
    assert not row["failed"], row


def test_steady_wind_is_worked_off_by_integral_action():
    # A swarm holding its square in a steady wind of 0.036 N.
    r = swarm_mj.simulate(
        "formation-square",
        model="physical",
        overrides={
            "iterations": 300,
            "faults.wind.force": [0.03, -0.02, 0.0],
            "swarm.start": [[0, 0, 2], [2, 0, 2], [0, 2, 2], [2, 2, 2]],
        },
    )
    error = r.trajectory["tracking_error"]  # m, at 50 Hz
    first, last = error[:100].mean(), error[-100:].mean()  # the first and last 2 s
    assert first > 0.05  # blown off its reference
    assert last < 0.05 and last < 0.5 * first


WALL = """
name = "unmapped-wall"
iterations = 160
[swarm]
agents = 4
comm_range = 8.0
start = [[0.0, 0.0, 2.0], [-2.0, 0.0, 2.0], [0.0, 2.0, 2.0], [-2.0, 2.0, 2.0]]
[mission]
kind = "tracking"
trajectory = "linear"
end = [12.0, 0.0, 2.0]
[[obstacles]]
kind = "box"
center = [5.0, 0.0, 2.5]
size = [0.2, 20.0, 5.0]
known = false   # the planner does not know it is there
"""


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_a_crash_is_reported_with_its_time_and_place(tmp_path, model):
    path = tmp_path / "wall.toml"
    path.write_text(WALL)
    m = swarm_mj.simulate(path, model=model).metrics
    assert m["status"] == "collision" and m["kind"] == "agent_obstacle"
    assert m["collisions"]["agent_obstacle"] >= 1 and not m["goal_reached"]
    # At the wall's face (x = 4.9), when the first vehicle gets there at 0.5 m/s.
    assert 4.6 < m["position"][0] < 5.0 and 5.0 < m["time_s"] < 9.0
    first = m["collisions"]["events"][0]
    assert first["time_s"] == m["time_s"] and first["agents"] == [m["agent"]]
    # The ideal model samples x(k) (iteration k); the physical model's contact at
    # physics step s belongs to the iteration that step is part of.
    step = round(m["time_s"] / 0.002)
    assert m["iteration"] == (round(m["time_s"] / 0.1) if model == "ideal" else (step - 1) // 50)


@pytest.mark.parametrize("controller", _slow_but_first(["lqr", "pid"]))
def test_a_weaker_motor_still_flies(controller):
    weak = {"iterations": 150, "faults.motor_degradation": {"agent": 1, "motor": 0, "factor": 0.8}}
    r = swarm_mj.simulate(
        "formation-square", model="physical", controller=controller, overrides=weak
    )
    healthy = swarm_mj.simulate(
        "formation-square", model="physical", controller=controller, overrides={"iterations": 150}
    )
    assert r.metrics["status"] == "ok" and _no_swarm_collisions(r.metrics)
    assert _late(r.metrics) < 0.05
    # It is really weaker: vehicle 1 now tracks worst of the four, and worse than healthy.
    error = r.trajectory["tracking_error"].mean(axis=0)
    assert np.argmax(error) == 1
    assert error[1] > 1.2 * healthy.trajectory["tracking_error"].mean(axis=0)[1]


def test_a_delayed_measurement_still_flies():
    r = swarm_mj.simulate(
        "tracking-sinusoidal",
        model="physical",
        overrides={"iterations": 150, "faults.measurement_delay": 0.02},
    )
    assert r.metrics["status"] == "ok" and r.metrics["measurement_delay_steps"] == 10
    assert r.metrics["leader_tracking_rmse"] < 0.10


def test_the_ideal_model_says_which_faults_it_ignores():
    faults = {"faults.measurement_delay": 0.2, "faults.wind.force": [0.03, 0.0, 0.0]}
    m = swarm_mj.simulate("formation-square", overrides={"iterations": 150, **faults})
    healthy = swarm_mj.simulate("formation-square", overrides={"iterations": 150})
    np.testing.assert_array_equal(m.trajectory["positions"], healthy.trajectory["positions"])
    (warning,) = m.metrics["warnings"]
    assert "faults.wind, faults.measurement_delay: no effect in the ideal model" in warning


def test_faults_are_reproducible_and_independent():
    faults = {
        "iterations": 40,
        "faults.link_drop_probability": 0.3,
        "faults.position_noise": 0.02,
        "faults.wind.gust_std": 0.01,
    }
    a = swarm_mj.simulate("formation-square", model="physical", overrides=faults)
    b = swarm_mj.simulate("formation-square", model="physical", overrides=faults)
    for key in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[key], b.trajectory[key], err_msg=key)
    # Each fault has its own random stream: link drops alone draw the same drops.
    drops = {"iterations": 40, "faults.link_drop_probability": 0.3}
    c = swarm_mj.simulate("formation-square", overrides=drops)
    d = swarm_mj.simulate("formation-square", overrides={**drops, "faults.position_noise": 0.02})
    assert not np.array_equal(c.trajectory["positions"], d.trajectory["positions"])
    assert np.all(c.trajectory["links"] == 6) and np.all(d.trajectory["links"] == 6)
    np.testing.assert_array_equal(c.trajectory["links_up"], d.trajectory["links_up"])


def test_a_scenario_with_faults_round_trips_through_its_resolved_form():
    from swarm_mj.scenario import from_dict, load_scenario

    s = load_scenario(
        "corridor",
        [
            "faults.link_drop_probability=0.3",
            "faults.blackout=[{start = 5, length = 20}, {start = 100, length = 3}]",
            "faults.wind.force=[0.03, 0.0, 0.0]",
            "faults.wind.gust_std=0.01",
            "faults.motor_degradation={agent = 1, motor = 2, factor = 0.7}",
            "faults.measurement_delay=0.02",
        ],
    )
    assert len(s.faults.blackout) == 2 and s.faults.motor_degradation[0].factor == 0.7
    raw = {k: v for k, v in s.to_dict().items() if k != "source"}
    assert from_dict(raw, source=s.source) == s
