"""examples/pd_attitude.py, a user's controller written against the public
interface, flies the built-in scenarios in the physical model on both shipped
vehicles, over several seeds (its gains come from the vehicle it is given)."""

from pathlib import Path

import pytest

import swarm_mj
from swarm_mj.common.userclass import import_class

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
VEHICLES = ["crazyflie", "research_quad"]


@pytest.fixture
def pd_attitude(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    return import_class("pd_attitude:PDAttitude", "controller")


def assert_flies(scenario, vehicle, seed, cls):
    """No contact, no flip, at most 5% of samples beyond 0.15 m of the
    reference (the acceptance bound of issue 15), status ok, every iteration."""
    m = swarm_mj.simulate(
        scenario, "physical", seed=seed, overrides={"swarm.vehicle": vehicle}, controller=cls
    ).metrics
    assert m["status"] == "ok", m["status"]
    c = m["collisions"]
    assert c["agent_agent"] == c["agent_obstacle"] == c["ground"] == 0
    assert m["far_from_reference_share"] <= 0.05, m["far_from_reference_share"]
    assert m["iterations_completed"] == m["iterations"]


@pytest.mark.parametrize("vehicle", VEHICLES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_pd_attitude_example_flies_formation_square(pd_attitude, vehicle, seed):
    assert_flies("formation-square", vehicle, seed, pd_attitude)


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_the_pd_attitude_example_flies_tracking_sinusoidal(pd_attitude, vehicle):
    assert_flies("tracking-sinusoidal", vehicle, 0, pd_attitude)


def test_the_lag_speed_up_follows_the_vehicles_authority(pd_attitude):
    """The speed-up on the motor lag is where the attitude bandwidth meets the
    rotors' angular authority, within its bounds: the Crazyflie (slow motors,
    ample authority) gets more than the 1 kg quad (a quarter of the authority);
    no requested torque step of TILT_ERROR exceeds the authority, lead counted."""
    import pd_attitude as module

    from controllers.vehicle import load_vehicle
    from swarm_mj.common.paths import vehicle_path

    made = {}
    for name in VEHICLES:
        p = load_vehicle(vehicle_path(name))
        ctl = pd_attitude(p, 4, 0.002)
        lo, hi = module.LAG_SPEEDUP
        assert lo <= ctl.speedup <= hi
        alpha = ctl._angular_authority(p)
        assert (ctl.lead * ctl.k_rot * module.TILT_ERROR <= alpha * (1 + 1e-9)).all()
        made[name] = ctl
    assert made["crazyflie"].speedup > made["research_quad"].speedup
