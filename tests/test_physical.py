"""The physical model: the paper's waypoints flown by MuJoCo quadrotors."""

import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest

import swarm_mj
from controllers import CONTROLLERS
from controllers.reference import (
    ReferenceGenerator,
    acceleration_limit,
    reference_bandwidth,
    sampled_response,
)
from controllers.vehicle import tilt_time, vehicle_params
from swarm_mj.common.paths import vehicle_path
from swarm_mj.planning.consensus import delayed_gain_bound
from swarm_mj.scenario import builtin_scenarios, load_scenario
from swarm_mj.scenario.vehicle_size import collision_radius
from swarm_mj.sim.physical import lagged_feedforward, physical_scenario
from swarm_mj.studies.flightcheck import check


def _free_of_contacts(m):
    c = m["collisions"]
    return c["agent_agent"] == c["agent_obstacle"] == c["ground"] == 0


# The default run flies the scenarios that exercise the most (the sinusoid, the
# corridor, one formation) with both controllers; every built-in scenario with
# both controllers is in the slow set (`make test-all`, or
# `python scripts/physical_check.py`).
FAST = [
    ("tracking-sinusoidal", "lqr"),
    ("tracking-sinusoidal", "pid"),
    ("corridor", "lqr"),
    ("corridor", "pid"),
    ("formation-triangle", "pid"),
]
# (scenario, controller) -> why it fails (docs/limitations.md): a strict
# xfail, so that a fix shows as XPASS. None open: the PID's aggregation, the
# last, passes since its leader steps on from its last waypoint.
OPEN: dict[tuple[str, str], str] = {}
EVERY = [
    pytest.param(s, c, marks=pytest.mark.xfail(strict=True, reason=OPEN[s, c]))
    if (s, c) in OPEN
    else (s, c)
    for s in builtin_scenarios()
    for c in CONTROLLERS
    if (s, c) not in FAST
]


def _assert_passes(row):
    assert not row["failed"], row


@pytest.mark.parametrize(("scenario", "controller"), FAST)
def test_physical_flight_meets_the_criteria(scenario, controller):
    _assert_passes(check(scenario, controller))


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "controller"), EVERY)
def test_every_builtin_scenario_flies_with_both_controllers(scenario, controller):
    _assert_passes(check(scenario, controller))


def test_the_criteria_can_fail():
    # Too slow a swarm for its horizon: the formation has not converged.
    row = check("formation-square", "lqr", overrides=["planner.max_speed=0.2"])
    assert "formation_error" in row["failed"]


def test_physical_runs_use_the_default_speed_bound():
    m = swarm_mj.simulate("formation-square", model="physical", overrides={"iterations": 2}).metrics
    assert m["resolved_scenario"]["planner"]["max_speed"] == 1.5
    assert m["resolved_scenario"]["planner"]["min_altitude"] is None  # the safety distance


@pytest.mark.parametrize("delay", [0, 1, 2, 3, 5])
def test_the_delayed_consensus_loop_is_stable_below_its_gain_bound_only(delay):
    # x(k+1) = x(k) - g x(k - d): decays below delayed_gain_bound(d), grows above.
    bound = delayed_gain_bound(delay)
    for gain, grows in ((0.97 * bound, False), (1.03 * bound, True)):
        x = [1.0] * (delay + 1)
        for _ in range(3000):
            x.append(x[-1] - gain * x[-1 - delay])
        assert (abs(x[-1]) > 1.0) == grows, (delay, gain)


def test_the_gain_bound_through_a_response_of_one_or_a_delay_is_the_closed_form():
    one = delayed_gain_bound(1.74, lambda omega: np.ones_like(omega, dtype=complex))
    assert one == pytest.approx(delayed_gain_bound(1.74), rel=1e-6)
    late = delayed_gain_bound(0.5, lambda omega: np.exp(-1.5j * omega))
    assert late == pytest.approx(delayed_gain_bound(2.0), rel=1e-6)
    # A response that leads so much that the phase never reaches -pi: bounded
    # at the Nyquist frequency, where e^(j omega) - 1 = -2.
    assert delayed_gain_bound(0.0, lambda omega: np.exp(0.5j * omega)) == pytest.approx(2.0)


def test_a_planner_period_that_is_not_whole_physics_steps_is_refused_in_one_line():
    for period in (0.001, 0.003):  # shorter than a step; not a whole number of them
        with pytest.raises(swarm_mj.ScenarioError, match="planner.dt: .* whole number"):
            swarm_mj.simulate(
                "formation-square", "physical", overrides={"planner.dt": period, "iterations": 2}
            )


@pytest.mark.parametrize("bandwidth, delay", [(20.0, 0), (20.0, 1), (9.7, 1), (14.3, 2), (7.0, 3)])
def test_the_consensus_loop_through_the_tracking_filter_is_stable_below_its_bound_only(
    bandwidth, delay
):
    # The loop the planner closes on its vehicles: waypoints x(k+1) = x(k) - g y,
    # y where the compiled tracking filter's reference is `delay` periods late.
    # Its bound is not the closed form (the filter adds lead near the planner's
    # Nyquist frequency and gain near w).
    period, dt = 0.1, 0.002

    def response(omega):
        return sampled_response(period, dt, bandwidth, omega)

    bound = delayed_gain_bound(delay, response)
    gains = bound * np.array([0.98, 1.02])
    ref = ReferenceGenerator(np.zeros((2, 3)), period, dt, bandwidth=bandwidth)
    x = np.zeros((2, 3))
    x[:, 0] = 1.0
    seen = [ref.position] * (delay + 1)
    for _ in range(400):
        x = x - gains[:, None] * seen[-1 - delay]
        ref.new_waypoint(x)
        for _ in range(round(period / dt)):
            ref.step()
        seen.append(ref.position)
    late = np.abs(np.array(seen[-50:])[:, :, 0]).max(axis=0)
    assert late[0] < 0.5 and late[1] > 1.0, (bound, late)  # from 1


def _closest_waypoints(result, to_leader=False) -> float:
    """m: the closest two waypoints of an iteration came (one of them the
    leader's, with to_leader)."""
    w = result.trajectory["waypoints"]
    d = np.linalg.norm(w[:, :, None] - w[:, None], axis=-1)
    d[:, np.arange(w.shape[1]), np.arange(w.shape[1])] = np.inf
    if to_leader:
        d = d[np.arange(len(w)), result.trajectory["leader"][: len(w)]]
    return float(d.min())


def test_a_tracking_leader_gives_way_where_a_follower_cannot_make_room(monkeypatch):
    """tracking-sinusoidal, seed 40, SE(3): a new leader flies at its path
    through a follower whose vehicle lags, so the speed bound holds the
    follower's waypoint short of making room. The leader takes the rest, and
    every pair of waypoints keeps the safety distance (1.06 of it); held to
    its path regardless, two come to 0.81 of it. Of SE(3)'s seeds 0-59, five
    come short so (0.58-0.98; seed 20, the first found, 0.93). (The PID's
    seed 1 came to 0.62 of it before its jerk feed-forward, 0.97 since.)"""
    from swarm_mj.planning.planner import Planner

    def fly():
        return swarm_mj.simulate("tracking-sinusoidal", model="physical", seed=40, controller="se3")

    safety = load_scenario("tracking-sinusoidal").swarm.safety_distance
    r = fly()
    assert _closest_waypoints(r) >= safety * (1 - 1e-3)
    assert r.metrics["leader_tracking_rmse"] < 0.10
    monkeypatch.setattr(Planner, "_leader_gives_way", lambda self, w, *_: w[self.leader])
    assert _closest_waypoints(fly()) < 0.95 * safety


def test_a_leader_flying_to_its_point_gives_way_to_a_follower_it_meets(monkeypatch):
    """aggregation, seed 11, SE(3): the leader, flying to its point at 1 m/s
    and held there by the safety filter, met a follower head-on that could
    not make it room within the speed bound; their waypoints came to 0.28 m
    and the vehicles collided. Where the leader gives way they do not."""
    from swarm_mj.planning.planner import Planner

    def fly():
        return swarm_mj.simulate("aggregation", model="physical", seed=11, controller="se3")

    r = fly()
    assert r.metrics["collisions"]["agent_agent"] == 0
    safety = load_scenario("aggregation").swarm.safety_distance
    assert _closest_waypoints(r, to_leader=True) >= safety * 0.999
    monkeypatch.setattr(Planner, "_leader_gives_way", lambda self, w, *_: w[self.leader])
    assert fly().metrics["collisions"]["agent_agent"] > 0


def test_the_flown_run_on_is_the_vehicle_s_and_a_file_s_own_is_kept():
    """The run-on kept between closing vehicles comes from the vehicle: its
    tilt time, the reference's acceleration bound, and the safety distance
    less its diameter, each rounded the cautious way; the ideal model has
    none; a file's own values stay."""
    s = load_scenario("aggregation")
    params = vehicle_params(mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie"))))
    a = acceleration_limit(params)
    flown = physical_scenario(s).planner
    assert a - 1e-3 < flown.braking_deceleration <= a
    assert tilt_time(params, a) <= flown.braking_delay < tilt_time(params, a) + 1e-3
    room = s.swarm.safety_distance - 2 * collision_radius(str(vehicle_path("crazyflie")))
    assert room - 1e-3 < flown.braking_room <= room
    ideal = s.planner
    assert (ideal.braking_deceleration, ideal.braking_delay, ideal.braking_room) == (None,) * 3
    own = load_scenario("aggregation", {"planner.braking_deceleration": 3.0})
    assert physical_scenario(own).planner.braking_deceleration == 3.0
    assert physical_scenario(own).planner.braking_delay == flown.braking_delay


def test_vehicles_closing_on_each_other_stop_short_of_touching():
    """Aggregation, seed 51, PID: two vehicles close head-on at the speed bound
    until their waypoints are the safety distance apart, and each runs on
    past its waypoint towards the other. With the run-on kept between their
    waypoints they stop short; with it switched off (a vehicle that would stop
    at once) they collide. (Seed 3 showed it before the PID's jerk
    feed-forward; of seeds 0-59 seed 51 is the one that does since.)"""

    def fly(overrides):
        return swarm_mj.simulate(
            "aggregation", model="physical", seed=51, controller="pid", overrides=overrides
        ).metrics

    m = fly({})
    assert m["collisions"]["agent_agent"] == 0 and m["status"] == "ok"
    diameter = 2 * collision_radius(str(vehicle_path("crazyflie")))
    assert m["min_interagent_distance"] > diameter
    stops_at_once = {"planner.braking_delay": 0.0, "planner.braking_deceleration": 1e4}
    assert fly(stops_at_once)["collisions"]["agent_agent"] > 0


def test_the_flown_consensus_gain_is_what_the_vehicle_s_lag_allows(tmp_path):
    from models.generate import random_spec, write_vehicle

    flown = physical_scenario(load_scenario("formation-square"))
    assert 0.6 < flown.planner.step <= 0.7  # the Crazyflie: about the method's 0.7
    # A 1.8 kg vehicle on 0.4 m arms with 65 ms motors tilts for 0.33 s: over
    # three planner periods, where 0.7 would answer errors it has not removed.
    heavy = str(write_vehicle(random_spec(20), tmp_path))
    s = load_scenario("formation-square", {"swarm.vehicle": heavy})
    params = vehicle_params(mujoco.MjModel.from_xml_path(heavy))
    assert tilt_time(params, acceleration_limit(params)) > 3 * s.planner.dt
    assert 0.3 < physical_scenario(s).planner.step < 0.45
    # A file's own step is flown as set; the other methods keep theirs.
    own = load_scenario("formation-square", {"swarm.vehicle": heavy, "planner.step": 0.9})
    assert physical_scenario(own).planner.step == 0.9
    paper = load_scenario("formation-square", {"swarm.vehicle": heavy, "planner.method": "paper"})
    assert physical_scenario(paper).planner.step is None


def test_physical_runs_are_deterministic_and_record_states():
    a = swarm_mj.simulate("formation-snake", model="physical", overrides={"iterations": 20})
    b = swarm_mj.simulate("formation-snake", model="physical", overrides={"iterations": 20})
    np.testing.assert_array_equal(a.trajectory["positions"], b.trajectory["positions"])
    states = a.trajectory["states"]
    assert states.shape == (100, 4, 7)  # 2 s at 50 Hz: position and quaternion per vehicle
    np.testing.assert_allclose(np.linalg.norm(states[..., 3:], axis=-1), 1.0, atol=1e-9)


def test_cli_runs_the_physical_model():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm_mj.cli.main",
            "run",
            "formation-snake",
            "--model",
            "physical",
            "--controller",
            "lqr",
            "--set",
            "iterations=10",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    m = json.loads(out.stdout)
    assert m["model"] == "physical" and m["controller"] == "lqr" and "tracking_rmse" in m


@pytest.mark.parametrize("path", ["compiled", "python"])
def test_a_diverging_run_stops_and_says_so(monkeypatch, path):
    from swarm_mj.sim import kernels
    from swarm_mj.sim.kernels import FlightLoop

    if path == "python":  # MuJoCo stepped from Python, one compiled call a step
        monkeypatch.setattr(kernels, "mj_step_address", lambda: None)
        real = FlightLoop.step

        def broken(self, **flags):  # a controller that blows up
            out = real(self, **flags)
            broken.calls += flags["control"]
            if broken.calls > 300:
                self.thrust[:] = np.nan  # the rotors follow a NaN command
            return out

        broken.calls = 0
        monkeypatch.setattr(FlightLoop, "step", broken)
    else:  # whole periods compiled, MuJoCo's step included
        real_fly = FlightLoop.fly

        def broken_fly(self, first, steps, step0, *args, **kwargs):
            out = real_fly(self, first, steps, step0, *args, **kwargs)
            if step0 + out[0] + 1 >= 300:
                self.thrust[:] = np.nan
            return out

        monkeypatch.setattr(FlightLoop, "fly", broken_fly)
    r = swarm_mj.simulate("formation-snake", model="physical", overrides={"iterations": 20})
    m, t = r.metrics, r.trajectory
    # 300 good commands are 6 planner periods of 50 steps: iteration 6 goes bad.
    assert m["status"] == "diverged" and m["iteration"] == 6 and 0 <= m["agent"] < 4
    # The command went bad after step 300 (0.600 s); MuJoCo flags the state it leads to.
    assert m["iterations_completed"] == 6 and 0.602 <= m["time_s"] <= 0.606
    assert np.isfinite(m["formation_error_final"])
    # Stopped at the bad step: MuJoCo's reset of the state is not recorded, and
    # the record holds the last good positions.
    assert len(t["states"]) == 30  # 6 periods at 50 Hz
    assert np.all(t["positions"][7:] == t["positions"][6])


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_heavier_vehicle_flies_the_swarm_with_the_same_code(controller):
    heavy = ["iterations=200", "swarm.vehicle=research_quad", "swarm.safety_distance=0.8"]
    row = check("formation-square", controller, overrides=heavy)
    # The 1 kg vehicle's slower turns keep it further behind the swarm's
    # reference than the Crazyflie (about 6% of samples beyond 0.15 m with
    # LQR): held to the other criteria.
    assert set(row["failed"]) <= {"far_from_reference"}, row
    assert row["tracking_rmse"] < 0.10
    m = swarm_mj.simulate(
        "formation-square", model="physical", overrides=[*heavy[1:], "iterations=1"]
    )
    m = m.metrics
    assert m["vehicle_radius"] > 0.2  # it really is the 1 kg vehicle


def test_the_feedforward_scales_with_the_vehicle_s_tracking_filter():
    crazyflie = load_scenario("formation-square")
    heavy = load_scenario("formation-square", overrides=["swarm.vehicle=research_quad"])
    assert lagged_feedforward(crazyflie) == 0.5  # its filter is the planner's pace
    params = vehicle_params(mujoco.MjModel.from_xml_path(str(vehicle_path("research_quad"))))
    share = reference_bandwidth(0.1, params) * 0.1 / 2.0
    assert share < 0.5
    assert lagged_feedforward(heavy) == pytest.approx(0.5 * share, abs=1e-3)
    assert lagged_feedforward(heavy) == 0.229  # docs/physical.md: its filter at 9.2 rad/s
    assert physical_scenario(heavy).planner.feedforward == lagged_feedforward(heavy)
    # The scenario's own value is flown as it is.
    own = load_scenario(
        "formation-square", overrides=["swarm.vehicle=research_quad", "planner.feedforward=0.4"]
    )
    assert physical_scenario(own).planner.feedforward == 0.4


def test_a_slow_vehicle_s_formed_swarm_holds_still_with_the_scaled_feedforward():
    # research_quad (filter 9.2 rad/s), PID: at the full share of 0.5 the
    # formed swarm kept moving (0.38 m/s mean speed over its last 10 s).
    over = ["iterations=300", "swarm.vehicle=research_quad", "swarm.safety_distance=0.8"]

    def late_speed(seed, extra=()):
        overrides = [*over, *extra]
        r = swarm_mj.simulate(
            "formation-square", "physical", controller="pid", seed=seed, overrides=overrides
        )
        p = r.trajectory["positions"]
        return float(np.linalg.norm(np.diff(p[200:], axis=0), axis=-1).mean() / 0.1)

    seeds = range(6)
    assert max(late_speed(s) for s in seeds) < 0.02
    # The full share keeps most of them moving (0.31-0.42 m/s on four of six).
    full = [late_speed(s, ["planner.feedforward=0.5"]) for s in seeds]
    assert sum(v > 0.1 for v in full) >= 3, full


def test_a_lost_leader_falls_and_its_ground_contact_is_counted():
    r = swarm_mj.simulate(
        "formation-square",
        model="physical",
        overrides={"iterations": 60, "faults.leader_loss_iteration": 20, "leader.switch_every": 0},
    )
    m, t = r.metrics, r.trajectory
    # Its fall is counted, apart from the swarm's collisions.
    assert m["collisions"]["lost_vehicle"] >= 1 and m["collisions"]["ground"] == 0
    assert t["positions"][-1, 0, 2] < 0.1  # motors stopped: it fell
    assert not t["active"][-1, 0] and t["leader"][-1] != 0
    assert m["status"] == "ok"  # the lost vehicle is out of the swarm, not a failure of it


class _FakeState:
    """The few MjData fields the failure checks read, for N vehicles."""

    def __init__(self, n):
        self.qpos = np.tile([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0], n)
        self.qvel = np.zeros(6 * n)


def _failure(state, n, reference=None):
    """(code, agent) of the compiled step's failure check, vehicles at rest on
    their references (default: where they are)."""
    from controllers.pid import design_pid
    from controllers.vehicle import load_vehicle
    from swarm_mj.common.paths import vehicle_path
    from swarm_mj.sim.kernels import FlightLoop

    params = load_vehicle(vehicle_path("crazyflie"))
    start = state.qpos.reshape(n, 7)[:, :3].copy() if reference is None else reference
    adr = np.column_stack([7 * np.arange(n), 6 * np.arange(n), np.arange(n)])
    loop = FlightLoop(
        "pid", design_pid(params), params, start, adr, 0.002, 0.1, 1.5, 5.0,
        far=0.15, runaway_speed=50.0, runaway_distance=10.0,
    )  # fmt: skip
    # MuJoCo's warning counts as a run binds them (a strided view: an array of
    # another layout would compile the step again)
    warnings = mujoco.MjData(mujoco.MjModel.from_xml_string("<mujoco/>")).warning.number
    loop.bind(state.qpos, state.qvel, np.zeros((n, 6)), warnings)
    return loop.step(score=True, control=False, measured=False, check=True)


def test_a_flipped_or_runaway_vehicle_is_caught_at_the_step():
    from swarm_mj.sim.kernels import FLIPPED, OK, RUNAWAY

    state = _FakeState(3)
    assert _failure(state, 3) == (OK, -1)
    state.qpos[7 + 3 : 7 + 7] = [0.0, 1.0, 0.0, 0.0]  # vehicle 1 upside down (180 deg about x)
    assert _failure(state, 3) == (FLIPPED, 1)
    state = _FakeState(3)
    state.qvel[12:15] = [0.0, 0.0, -80.0]  # vehicle 2 at 80 m/s: finite, but no quadrotor
    assert _failure(state, 3) == (RUNAWAY, 2)
    state = _FakeState(3)
    reference = state.qpos.reshape(3, 7)[:, :3].copy()
    state.qpos[0] += 11.0  # vehicle 0 11 m from its reference: the controller has lost it
    assert _failure(state, 3, reference) == (RUNAWAY, 0)


class _FakeContacts:
    def __init__(self, pairs):
        self.ncon = len(pairs)
        self.contact = type(
            "C", (), {"geom": np.array(pairs).reshape(-1, 2), "pos": np.zeros((len(pairs), 3))}
        )


def test_a_flickering_contact_counts_once():
    from swarm_mj.sim.contacts import ContactCounter

    scene = type(
        "S",
        (),
        {
            "geom_agent": np.array([-1, 0, 1]),  # geom 0 the floor, 1 and 2 two vehicles
            "model": type("M", (), {"ngeom": 3}),
            "obstacle_geoms": np.array([], int),
            "floor_geom": 0,
        },
    )
    counter = ContactCounter(scene, 0.002)
    # A vehicle resting on the floor: the contact comes and goes every other step.
    for step in range(1, 200):
        counter.update(_FakeContacts([(0, 1)] if step % 2 else []), step)
    assert counter.counts["ground"] == 1
    # Lifted off for a while (more than the debounce) and down again: a second contact.
    for step in range(200, 260):
        counter.update(_FakeContacts([]), step)
    counter.update(_FakeContacts([(0, 1), (1, 2)]), 260)
    assert counter.counts["ground"] == 2 and counter.counts["agent_agent"] == 1


def test_a_lost_vehicle_hitting_a_live_one_is_a_collision():
    from swarm_mj.sim.contacts import ContactCounter

    scene = type(
        "S",
        (),
        {
            "geom_agent": np.array([-1, 0, 1, 2]),  # the floor, then three vehicles
            "model": type("M", (), {"ngeom": 4}),
            "obstacle_geoms": np.array([], int),
            "floor_geom": 0,
        },
    )
    counter = ContactCounter(scene, 0.002, 50)
    live = np.array([False, True, True])  # vehicle 0 is lost (falling)
    counter.update(_FakeContacts([(1, 2)]), 120, live)  # it hits vehicle 1
    counter.update(_FakeContacts([(1, 2), (0, 1)]), 121, live)  # and the floor
    assert counter.counts["agent_agent"] == 1 and counter.counts["lost_vehicle"] == 1
    (event,) = counter.events
    assert event["agents"] == [0, 1] and event["iteration"] == 2  # step 120 of 50 per iteration


def test_an_aggregation_leader_flies_to_its_point_at_the_mission_speed_whatever_its_lag():
    # Its target steps on from its last waypoint, mission.speed * dt towards
    # the point, not from its vehicle, which lags behind that waypoint.
    s = load_scenario("aggregation")
    t = swarm_mj.simulate(s, model="physical", controller="pid").trajectory
    lead, w, target = t["leader"], t["waypoints"], t["leader_target"]
    goal, stride = np.asarray(s.mission.goal), s.mission.speed * s.planner.dt
    k = np.arange(1, len(lead))
    last = w[k - 1, lead[k]]  # the leader's waypoint of the iteration before
    away = np.linalg.norm(goal - last, axis=1) > stride
    assert away.sum() > 50  # most of the run is spent on the way
    steps = np.linalg.norm(target[k] - last, axis=1)
    np.testing.assert_allclose(steps[away], stride, rtol=1e-12)
    arrived = np.linalg.norm(target[k][~away] - goal, axis=1)
    np.testing.assert_allclose(arrived, 0.0, atol=1e-12)
    lag = np.linalg.norm(t["positions"][k, lead[k]] - last, axis=1)
    assert np.median(lag[away]) > 0.02  # the vehicle does lag its waypoint


def test_a_tracking_leader_flies_its_path_whatever_its_lag():
    # Its waypoints step from its last waypoint, so they are the path itself
    # (its peak speed, 1.3 m/s, is within the 1.5 m/s bound), not a path slowed
    # by the vehicle lagging behind it.
    t = swarm_mj.simulate(
        "tracking-sinusoidal", model="physical", overrides={"iterations": 40}
    ).trajectory
    lead = t["leader"]
    steady = np.flatnonzero(lead[1:] == lead[:-1]) + 1  # no hand-over at k
    on_path = t["waypoints"][steady, lead[steady]]
    np.testing.assert_allclose(on_path, t["leader_target"][steady], atol=1e-12)
    pos = t["positions"][1:][steady, lead[steady]]
    assert np.linalg.norm(pos - on_path, axis=1).max() > 0.01  # the vehicle does lag


@pytest.mark.parametrize("vehicle", ["crazyflie", "research_quad", "third-party"])
def test_the_physics_scene_steps_as_the_full_one(vehicle, tmp_path):
    """Without its visual geoms and sensors, fused into one body per vehicle, the
    scene the physical model flies moves exactly as the one that is rendered
    (its one sensor counts the contacts). Also on issue 15's third-party file
    (1.3 kg, its centre of mass off its origin and its axes turned)."""
    import mujoco

    from models.generate import THIRD_PARTY, write_vehicle
    from swarm_mj.common.paths import vehicle_path
    from swarm_mj.sim.scene import build_swarm_scene

    third_party = vehicle == "third-party"
    path = write_vehicle(THIRD_PARTY, tmp_path) if third_party else vehicle_path(vehicle)
    start = np.array([[0.0, 0.0, 1.5], [1.0, 0.0, 1.5], [0.0, 1.0, 0.05]])  # one on the floor
    full = build_swarm_scene(path, start)
    lean = build_swarm_scene(path, start, visual=False)
    assert lean.model.ngeom < full.model.ngeom and lean.model.nsensor == 1  # contacts
    assert lean.model.nsite == 0 < full.model.nsite  # nothing in the flight reads a site
    assert lean.model.nbody == len(start) + 1  # the world and one body per vehicle
    # A vehicle whose inertia sits at its origin on its own axes (the
    # Crazyflie; not research_quad, 7 mm off) flies as a "simple" body: a
    # diagonal mass matrix, as the vehicle file alone compiles it.
    solo = mujoco.MjModel.from_xml_path(str(path))
    assert (lean.model.body_simple[lean.body_ids] == solo.body_simple[1]).all()
    assert solo.body_simple[1] == (vehicle == "crazyflie")
    rng = np.random.default_rng(3)
    qpos = full.model.qpos0.copy()
    for i in range(len(start)):
        quat = rng.normal(size=4)
        qpos[7 * i + 3 : 7 * i + 7] = quat / np.linalg.norm(quat)
    wrench = np.column_stack([rng.normal(0, 0.05, (3, 3)), rng.normal(0, 1e-4, (3, 3))])
    out = []
    for scene in (full, lean):
        data = mujoco.MjData(scene.model)
        data.qpos[:], data.qvel[:] = qpos, rng.normal(0, 1, 18) if not out else out[0][2]
        data.xfrc_applied[scene.body_ids] = wrench
        velocity = data.qvel.copy()
        mujoco.mj_step(scene.model, data, nstep=200)
        out.append((data.qpos.copy(), data.qvel.copy(), velocity))
    np.testing.assert_allclose(out[1][0], out[0][0], atol=1e-12)
    np.testing.assert_allclose(out[1][1], out[0][1], atol=1e-10)


def test_contacts_of_one_step_are_counted_once_each_in_mujocos_order():
    from swarm_mj.sim.contacts import ContactCounter

    scene = type(
        "S",
        (),
        {
            # geom 0 the floor, 1 an obstacle, 2-5 four vehicles
            "geom_agent": np.array([-1, -1, 0, 1, 2, 3]),
            "model": type("M", (), {"ngeom": 6}),
            "obstacle_geoms": np.array([1]),
            "floor_geom": 0,
        },
    )
    counter = ContactCounter(scene, 0.002)
    # A box on a plane gives several contact points: still one contact.
    pairs = [(4, 1), (0, 2), (2, 0), (3, 5), (0, 2), (5, 3), (1, 4)]
    live = np.array([True, True, True, False])
    counter.update(_FakeContacts(pairs), 1, live)
    assert counter.counts == {"agent_agent": 1, "agent_obstacle": 1, "ground": 1, "lost_vehicle": 0}
    assert [(e["kind"], e["agents"]) for e in counter.events] == [
        ("agent_obstacle", [2]),
        ("ground", [0]),
        ("agent_agent", [1, 3]),  # lost vehicle 3 hit live vehicle 1: a collision
    ]
    counter.update(_FakeContacts(pairs), 2, live)  # the same contacts go on: nothing new
    assert sum(counter.counts.values()) == 3


def test_a_vehicle_file_changed_between_runs_is_read_again(tmp_path):
    # The set-up keeps a file's parameters while it is unchanged; a file
    # rewritten in place (another vehicle, same path) is read afresh.
    import os

    from models.generate import random_spec, write_vehicle
    from swarm_mj.sim.physical import vehicle_of

    path = write_vehicle(random_spec(3), tmp_path / "a")
    s = load_scenario("formation-square", overrides=[f"swarm.vehicle={path}"])
    first = vehicle_of(s)
    assert vehicle_of(s) is first  # kept
    assert not first.thrust_max.flags.writeable  # shared, so read-only
    other = write_vehicle(random_spec(20), tmp_path / "b")
    os.replace(other, path)
    again = vehicle_of(s)
    fresh = vehicle_params(mujoco.MjModel.from_xml_path(str(path)))
    assert again.mass == fresh.mass != first.mass
    np.testing.assert_array_equal(again.thrust_max, fresh.thrust_max)
