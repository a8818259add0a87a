"""A user's controller through the public interface (controllers/interface.py):
named `module:Class` on the command line, or given to `simulate` as a class or
an instance; flown on the per-step path; refused in one line (exit 2) when it
cannot be used; a run whose controller raises ends with status `error` and
keeps what it completed."""

import json
import re
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from cli_helper import cli

import swarm_mj
from controllers import CONTROLLERS
from controllers.interface import References, SwarmController, VehicleState
from controllers.vehicle import load_vehicle, vehicle_params
from swarm_mj.common.errors import UserClassError
from swarm_mj.common.paths import vehicle_path
from swarm_mj.common.userclass import import_class
from swarm_mj.sim.physical import make_controller
from swarm_mj.sim.rotors import quat_to_mat

MODULE = "user_controllers_under_test"
# A short run of the built-in formation (10 planner periods, 500 physics steps).
SHORT = {"iterations": 10}
SOURCE = '''
import mujoco
import numpy as np

from controllers.interface import SwarmController
from swarm_mj.common.paths import vehicle_path
from swarm_mj.sim.physical import make_controller


class WrappedLQR(SwarmController):
    """The built-in LQR's numpy form, flown as a user's controller."""

    def __init__(self, vehicle, n, dt):
        super().__init__(vehicle, n, dt)
        model = mujoco.MjModel.from_xml_path(str(vehicle_path("crazyflie")))
        model.opt.timestep = dt
        self.inner = make_controller("lqr", model, n, dt)

    def compute(self, state, references):
        return self.inner.compute(state, references)


class Hover(SwarmController):
    def compute(self, state, references):
        return np.tile(self.vehicle.hover_rotor_thrusts, (self.n, 1))


class WrongShape(Hover):
    def compute(self, state, references):
        return super().compute(state, references)[:, :3]


class NotFinite(Hover):
    def compute(self, state, references):
        out = super().compute(state, references)
        out[1, 2] = np.nan
        return out


class TooStrong(Hover):
    def compute(self, state, references):
        out = super().compute(state, references)
        out[2, 3] = 2.0 * self.vehicle.thrust_max[3]
        return out


class BadInit(Hover):
    def __init__(self, vehicle, n, dt):
        raise ValueError("no gains for this vehicle")


class RaisesLater(Hover):
    def compute(self, state, references):
        if state.time > 0.25:  # in iteration 2 (0.2 s to 0.3 s)
            raise RuntimeError("lost\\n track")
        return super().compute(state, references)


class NaNLater(Hover):
    def compute(self, state, references):
        thrust = super().compute(state, references)
        if state.time > 0.25:  # in iteration 2
            thrust[1, 0] = float("nan")
        return thrust


class RaisesAtOnce(Hover):
    def compute(self, state, references):
        return 1 / 0


not_a_class = 3
'''


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    path = tmp_path_factory.mktemp("user")
    (path / f"{MODULE}.py").write_text(SOURCE)
    return path


@pytest.fixture
def here(folder, monkeypatch):
    """The test's working folder is the one holding the user's module; the
    importer puts it on sys.path, which is restored after the test."""
    monkeypatch.chdir(folder)
    monkeypatch.setattr(sys, "path", list(sys.path))
    return folder


def _same_run(a: dict, b: dict) -> None:
    for key in ("status", "far_from_reference_share", "collisions", "iterations_completed"):
        assert a[key] == b[key], key
    for key in ("tracking_rmse", "formation_error_final", "min_interagent_distance"):
        assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-15), key


def test_by_name_on_the_command_line_and_as_class_or_instance_the_same_run(here):
    """`--controller module:Class` from the working folder, `simulate(controller=
    Class)` and `simulate(controller=instance)`: one controller, one run."""
    proc = cli(
        "run", "formation-square", "--model", "physical", "--controller",
        f"{MODULE}:WrappedLQR", "--set", "iterations=10", "--json", cwd=here,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    by_name = json.loads(proc.stdout)
    assert by_name["controller"] == f"{MODULE}:WrappedLQR"
    cls = import_class(f"{MODULE}:WrappedLQR", "controller")
    by_class = swarm_mj.simulate("formation-square", "physical", overrides=SHORT, controller=cls)
    instance = cls(load_vehicle(vehicle_path("crazyflie")), 4, 0.002)
    by_instance = swarm_mj.simulate(
        "formation-square", "physical", overrides=SHORT, controller=instance
    )
    _same_run(by_name, by_class.metrics)
    _same_run(by_class.metrics, by_instance.metrics)


def test_the_built_in_lqr_as_a_user_controller_flies_as_the_compiled_one(here):
    """The LQR's numpy form runs the same compiled law functions as the loop
    (controllers/compiled.py), on the same state, references and rotor thrusts,
    and the rotors are the same functions: the per-step path differs only in
    who calls them, so the runs agree to rounding (1e-12 relative; in
    practice bit for bit)."""
    cls = import_class(f"{MODULE}:WrappedLQR", "controller")
    user = swarm_mj.simulate("formation-square", "physical", overrides=SHORT, controller=cls)
    built_in = swarm_mj.simulate("formation-square", "physical", overrides=SHORT)
    _same_run(user.metrics, built_in.metrics)
    np.testing.assert_allclose(
        user.trajectory["states"], built_in.trajectory["states"], rtol=0, atol=1e-12
    )


def _hover_state(params, n: int) -> tuple[VehicleState, References]:
    rng = np.random.default_rng(3)
    p = rng.uniform(-2, 2, (n, 3)) + [0, 0, 2]
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    zero = np.zeros((n, 3))
    thrust = np.tile(params.hover_rotor_thrusts, (n, 1))
    state = VehicleState(p, zero, q, quat_to_mat(q), zero, thrust, 0.0, np.ones(n, bool))
    return state, References(p.copy(), zero, zero, np.zeros(n))


@pytest.mark.parametrize("vehicle", ["crazyflie", "research_quad"])
@pytest.mark.parametrize("controller", [*CONTROLLERS, "example"])
def test_at_equilibrium_the_interface_asks_for_m_g_and_no_torque(vehicle, controller, monkeypatch):
    """At rest on the reference, level, rotors at hover: the commanded rotor
    thrusts give a collective m g and no torque (the closed form of hover), for
    the built-ins through the interface and for the example."""
    model = mujoco.MjModel.from_xml_path(str(vehicle_path(vehicle)))
    params = vehicle_params(model)
    n, dt = 5, model.opt.timestep
    if controller == "example":
        monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "examples"))
        law = import_class("pd_attitude:PDAttitude", "controller")(params, n, dt)
    else:
        law = make_controller(controller, model, n, dt)
    assert isinstance(law, SwarmController)
    state, refs = _hover_state(params, n)
    for _ in range(3):  # and it stays there
        thrusts = law.compute(state, refs)
        wrench = thrusts @ params.allocation.T
        np.testing.assert_allclose(wrench[:, 0], params.mass * params.gravity, rtol=1e-9)
        np.testing.assert_allclose(wrench[:, 1:], 0.0, atol=1e-9 * params.hover_thrust)


def _refused(name: str, **overrides) -> str:
    with pytest.raises(UserClassError) as err:
        swarm_mj.simulate(
            "formation-square", "physical", overrides={**SHORT, **overrides}, controller=name
        )
    text = str(err.value)
    assert "\n" not in text
    return text


REFUSALS = {
    "nosuchmodule:Thing": "no module named 'nosuchmodule' in the working folder",
    f"{MODULE}:Missing": f"module '{MODULE}' has no attribute 'Missing'",
    f"{MODULE}:not_a_class": r"not a class \(int\)",
    f"{MODULE}:BadInit": r"ClassName\(vehicle, n, dt\) raised ValueError: no gains for this",
    f"{MODULE}:WrongShape": r"shape \(4, 3\), expected \(N, R\) = \(4, 4\)",
    f"{MODULE}:NotFinite": r"nan N for vehicle 1 rotor 2 \(",
    f"{MODULE}:TooStrong": r"0\.287\d* N for vehicle 2 rotor 3 \(.*\), outside its range "
    r"\[0, 0\.1436\] N",
}


@pytest.mark.parametrize("name", REFUSALS)
def test_what_cannot_be_used_is_refused_in_one_line_naming_the_class(here, name):
    text = _refused(name)
    assert name in text
    assert re.search(REFUSALS[name], text), text


@pytest.mark.parametrize("name", ["nosuchmodule:Thing", f"{MODULE}:TooStrong"])
def test_the_command_line_refuses_it_with_exit_2_and_no_traceback(folder, name):
    proc = cli("run", "formation-square", "--model", "physical", "--controller", name,
               "--set", "iterations=2", cwd=folder)  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("swarm-mj: error: ") and name in proc.stderr


def test_a_name_that_is_neither_built_in_nor_module_class_keeps_the_choices_error():
    proc = cli("run", "formation-square", "--model", "physical", "--controller", "nosuch")
    assert proc.returncode == 2
    assert "invalid choice: 'nosuch'" in proc.stderr
    assert all(repr(name) in proc.stderr for name in CONTROLLERS)


def test_a_controller_that_raises_mid_run_ends_it_with_status_error(here):
    """Raised in iteration 2: status error with the iteration and the message,
    the two completed iterations kept (as for Ctrl-C)."""
    name = f"{MODULE}:RaisesLater"
    result = swarm_mj.simulate("formation-square", "physical", overrides=SHORT, controller=name)
    m = result.metrics
    assert m["status"] == "error"
    assert m["iteration"] == 2 and m["iterations_completed"] == 2
    assert m["error"] == f"controller {name}: RuntimeError: lost track"
    assert len(result.trajectory["positions"]) == 3  # x(0), x(1), x(2)
    assert result.trajectory["state_time_s"].max() <= 0.2 + 1e-9
    proc = cli("run", "formation-square", "--model", "physical", "--controller", name,
               "--set", "iterations=10", cwd=here)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    status = next(line for line in proc.stdout.splitlines() if line.split()[0] == "status")
    assert "error" in status and "iteration 2" in status and "lost track" in status


def test_a_controller_whose_thrusts_go_bad_mid_run_ends_it_with_status_error(here):
    """NaN in iteration 2: the same as raising; refused only at the first step."""
    name = f"{MODULE}:NaNLater"
    m = swarm_mj.simulate("formation-square", "physical", overrides=SHORT, controller=name).metrics
    assert m["status"] == "error" and m["iteration"] == 2 and m["iterations_completed"] == 2
    assert m["error"].startswith(f"controller {name}: ValueError: compute at t = ")
    assert "nan N for vehicle 1 rotor 0" in m["error"]


def test_a_controller_that_raises_at_once_is_refused(here):
    """Nothing completed to keep: the class cannot fly this scenario (exit 2)."""
    text = _refused(f"{MODULE}:RaisesAtOnce")
    assert text.endswith(
        f"controller {MODULE}:RaisesAtOnce: ZeroDivisionError: division by zero (at iteration 0)"
    )
