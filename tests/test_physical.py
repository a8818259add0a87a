"""The physical model: the paper's waypoints flown by MuJoCo quadrotors (LQR)."""

import json
import subprocess
import sys

import numpy as np
import pytest

import swarm_mj


def _free_of_contacts(m):
    c = m["collisions"]
    return c["agent_agent"] == c["agent_obstacle"] == c["ground"] == 0


@pytest.mark.parametrize("formation", ["square", "triangle", "snake"])
def test_physical_formations_converge_without_contacts(formation):
    r = swarm_mj.simulate(f"formation-{formation}", model="physical", overrides={"iterations": 150})
    m = r.metrics
    assert m["status"] == "ok" and _free_of_contacts(m)
    assert np.max(m["formation_error"][120:]) < 0.05
    assert m["resolved_scenario"]["planner"]["max_speed"] == 1.5  # the physical default bound


def test_physical_sinusoidal_tracking():
    m = swarm_mj.simulate("tracking-sinusoidal", model="physical").metrics
    assert m["status"] == "ok" and _free_of_contacts(m)
    assert m["leader_tracking_rmse"] < 0.10
    assert np.max(m["formation_error"][60:]) < 0.05
    assert m["tracking_rmse"] < 0.10
    assert m["goal_reached"]


def test_physical_corridor_is_passed_with_zero_contacts():
    r = swarm_mj.simulate("corridor", model="physical")
    m = r.metrics
    assert m["status"] == "ok" and _free_of_contacts(m)
    assert m["goal_reached"] and m["formation_error_final"] < 0.02
    assert m["min_obstacle_clearance"] > 0.3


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
            "swarm_mj.cli",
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


def test_a_diverging_run_stops_and_says_so(monkeypatch):
    import swarm_mj.physical as physical

    real = physical.lqr_commands

    def broken(*args, **kwargs):  # a controller that blows up after a while
        cmd = real(*args, **kwargs)
        broken.calls += 1
        return cmd * (np.nan if broken.calls > 300 else 1.0)

    broken.calls = 0
    monkeypatch.setattr(physical, "lqr_commands", broken)
    r = swarm_mj.simulate("formation-snake", model="physical", overrides={"iterations": 20})
    m, t = r.metrics, r.trajectory
    # 300 good commands are 6 planner periods of 50 steps: iteration 6 goes bad.
    assert m["status"] == "diverged" and m["iteration"] == 6 and 0 <= m["agent"] < 4
    assert np.isfinite(m["formation_error_final"])
    # Stopped at the bad step: MuJoCo's reset of the state is not recorded, and
    # the record holds the last good positions.
    assert len(t["states"]) == 30  # 6 periods at 50 Hz
    assert np.all(t["positions"][7:] == t["positions"][6])


def test_the_heavier_vehicle_flies_the_swarm_with_the_same_code():
    r = swarm_mj.simulate(
        "formation-square",
        model="physical",
        overrides={
            "iterations": 150,
            "swarm.vehicle": "research_quad",
            "swarm.safety_distance": 0.8,
        },
    )
    m = r.metrics
    assert m["vehicle_radius"] > 0.2  # it really is the 1 kg vehicle
    assert m["status"] == "ok" and _free_of_contacts(m)
    assert np.max(m["formation_error"][120:]) < 0.05


def test_a_lost_leader_falls_and_its_ground_contact_is_counted():
    r = swarm_mj.simulate(
        "formation-square",
        model="physical",
        overrides={"iterations": 60, "faults.leader_loss_iteration": 20, "leader.switch_every": 0},
    )
    m, t = r.metrics, r.trajectory
    assert m["collisions"]["ground"] >= 1  # the counter does count
    assert m["collisions"]["events"][0]["agents"] == [0]
    assert t["positions"][-1, 0, 2] < 0.1  # motors stopped: it fell
    assert not t["active"][-1, 0] and t["leader"][-1] != 0
    assert m["status"] == "ok"  # the lost vehicle is out of the swarm, not a failure of it
