"""Every registered controller flies both built-in vehicles with the same code and no
vehicle-specific gains: hover, 1 m steps, and the same path at 1 kHz as at 500 Hz."""

import re

import mujoco
import numpy as np
import pytest

from controllers import CONTROLLERS
from swarm_mj.common.paths import vehicle_path
from swarm_mj.planning.trajectories import trajectory_point
from swarm_mj.studies.flightcheck import fly, load, step_response

VEHICLES = ("crazyflie", "research_quad")
HOVER = np.array([0.0, 0.0, 1.0])  # the hover keyframe's position


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_hover_is_held_within_1_cm_for_10_s(vehicle, controller):
    trace = fly(load(vehicle), controller, HOVER, 10.0)
    assert np.abs(trace - HOVER).max() < 0.01


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("vehicle", VEHICLES)
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_1_m_step_overshoot_below_10_percent_and_settling_below_2_5_s(vehicle, controller, axis):
    model = load(vehicle)
    target = HOVER.copy()
    target[axis] += 1.0
    trace = fly(model, controller, target, 5.0)
    overshoot, settling = step_response(trace, axis, model.opt.timestep, start=HOVER[axis])
    assert overshoot < 0.10
    assert settling < 2.5
    assert np.abs(trace[-1] - target).max() < 0.02


def _sinusoid(k):
    kw = dict(start=HOVER, end=np.array([4.0, 0.0, 1.0]), speed=0.5, amplitude=0.5, period=4.0)
    return trajectory_point("sinusoidal", k * 0.1, **kw)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_same_path_is_flown_at_1_khz_as_at_500_hz(controller):
    slow = fly(load("crazyflie", 0.002), controller, _sinusoid, 8.0)
    fast = fly(load("crazyflie", 0.001), controller, _sinusoid, 8.0)
    gap = np.abs(slow - fast[1::2]).max()  # compare at the same instants
    assert gap < 0.01
    assert np.ptp(slow[:, 1]) > 0.8  # it really flew the sinusoid


def test_pid_integral_removes_the_offset_of_an_unmodelled_payload():
    # Designed on the nominal Crazyflie, flown 10% heavier: the integral term
    # must bring it back to its hover point (a PD loop would hang 3 cm low).
    nominal = load("crazyflie")
    heavy = load("crazyflie")
    heavy.body_mass[1] *= 1.10
    trace = fly(heavy, "pid", HOVER, 15.0, design_model=nominal)
    assert np.abs(trace[-500:] - HOVER).max() < 0.01


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_vehicle_whose_rotors_have_no_lag_flies_too(controller):
    # A user's MJCF may declare thrust actuators without dynamics (na = 0):
    # the LQR then has 12 states, the PID designs for a lag of a few steps.
    xml = vehicle_path("crazyflie").read_text()
    xml = xml.replace('dyntype="filterexact" dynprm="0.072" ', "")
    xml = re.sub(r' act="[^"]*"', "", xml)
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.na == 0
    target = HOVER + [1.0, 0.0, 0.0]
    trace = fly(model, controller, target, 5.0)
    overshoot, settling = step_response(trace, 0, model.opt.timestep)
    assert overshoot < 0.10 and settling < 2.5
