"""Issue 15's vehicle family: generated MJCF vehicles (models/generate.py, seeds
0..29, not chosen) flown by the built-in controllers with gains derived from
each file; the refusals of vehicles the controllers cannot fly; the physics
step as the scenario's, its warning and its refusal; the issue's third-party
file as published (refused) and corrected (flies).

The default run rotates the controllers over the seeds (each seed one
controller for hover and steps, another for the two swarm scenarios); the slow
set flies the full cross, 100 seeds, with the swarm scenarios."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest
from cli_helper import cli as run_cli

from controllers import CONTROLLERS
from controllers.vehicle import VehicleError, VehicleParams, check_layout, vehicle_params
from models.generate import (
    ARM_RANGE,
    MASS_RANGE,
    THIRD_PARTY,
    THIRD_PARTY_AS_PUBLISHED,
    random_spec,
    write_vehicle,
)
from swarm_mj.studies.vehicles import failures, settling_bound, single_vehicle, swarm

NAMES = list(CONTROLLERS)
SEEDS = range(30)


def rotated(seeds, shift=0):
    """Each seed with one controller, the controllers taken in turn."""
    return [(s, NAMES[(s + shift) % len(NAMES)]) for s in seeds]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("vehicles")


def test_the_generator_spans_the_family_and_its_files_read_back(folder):
    specs = [random_spec(s) for s in range(100)]
    mass = np.array([s.mass for s in specs])
    arm = np.array([s.arm for s in specs])
    assert mass.min() < 0.04 and mass.max() > 1.5
    assert MASS_RANGE[0] <= mass.min() and mass.max() <= MASS_RANGE[1]
    assert arm.min() < 0.05 and arm.max() > 0.3
    assert ARM_RANGE[0] <= arm.min() and arm.max() <= ARM_RANGE[1]
    assert {s.layout for s in specs} == {"x", "+"}
    assert any(s.motor_lag == 0 for s in specs) and max(s.motor_lag for s in specs) > 0.07
    assert any(s.rotor_height > 0 for s in specs) and any(s.rotor_height < 0 for s in specs)
    for spec in specs[:10]:
        model = mujoco.MjModel.from_xml_path(str(write_vehicle(spec, folder)))
        p = vehicle_params(model)
        assert p.mass == pytest.approx(spec.mass)
        tw = p.thrust_max.sum() / p.hover_thrust
        assert tw == pytest.approx(spec.thrust_to_weight, rel=1e-6)
        assert (p.motor_tau > 0).all() == (spec.motor_lag > 0) and model.na == 4 * (
            spec.motor_lag > 0
        )
        # The hover keyframe holds the vehicle: no net force or torque at the CoM.
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        mujoco.mj_forward(model, data)
        residual = p.allocation @ data.ctrl - [p.hover_thrust, 0, 0, 0]
        assert np.abs(residual).max() < 1e-7 * p.hover_thrust  # 9 digits in the file
        # Asymmetric arms move the CoM off the geometric centre.
        offset = np.linalg.norm(data.xipos[1, :2] - data.xpos[1, :2])
        assert (offset > 1e-4 * spec.arm) == (len(set(spec.arm_scale)) > 1)


def test_the_settling_bound_is_the_issue_s_where_authority_allows_and_grows_with_lag(folder):
    spec = random_spec(0, motor_lag=0.0, thrust_to_weight=5.0, name="bound")
    fast = vehicle_params(mujoco.MjModel.from_xml_path(str(write_vehicle(spec, folder))))
    assert settling_bound(fast, 0) == 2.5
    slow = VehicleParams(**{**fast.__dict__, "motor_tau": np.full(4, 0.2)})
    assert settling_bound(slow, 0) > settling_bound(slow, 2) > 2.5


@pytest.mark.parametrize("seed,controller", rotated(SEEDS))
def test_every_generated_vehicle_hovers_and_steps(seed, controller, folder):
    path = write_vehicle(random_spec(seed), folder)
    # 1 kHz against 500 Hz on every third seed, every controller in turn
    # (seeds 0, 4, 8, 9, 13, 17, ...).
    row = single_vehicle(path, controller, paths=seed % 3 == (seed // 3) % 3)
    assert not failures(row), (random_spec(seed), row)


@pytest.mark.slow
@pytest.mark.parametrize("seed,controller", [(s, c) for s in range(100) for c in NAMES])
def test_every_generated_vehicle_under_every_controller(seed, controller, folder):
    path = write_vehicle(random_spec(seed), folder)
    row = single_vehicle(path, controller)
    row.update(swarm(path, controller))
    assert not failures(row), (random_spec(seed), row)


# Every seed in the swarm, with a controller other than its single-vehicle one.
@pytest.mark.parametrize("seed,controller", rotated(SEEDS, shift=1))
def test_generated_vehicles_fly_the_swarm_scenarios(seed, controller, folder):
    row = swarm(write_vehicle(random_spec(seed), folder), controller)
    assert not failures(row), (random_spec(seed), row)


# ----------------------------------------------------------------- refusals


def _run(path, *extra, scenario="formation-square"):
    return run_cli(
        "run", scenario, "--model", "physical", "--set", f"swarm.vehicle={path}", *extra
    )  # fmt: skip


def _one_line_refusal(result, *words):
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def test_the_third_party_file_as_published_is_refused_naming_the_rotors(folder):
    line = _one_line_refusal(
        _run(write_vehicle(THIRD_PARTY_AS_PUBLISHED, folder)), "swarm.vehicle", "rotor1", "rotor4"
    )
    assert "same side" in line and "diagonal" in line


@pytest.mark.parametrize(
    "spec,words",
    [
        (dict(yaw_signs=(1, 1, 1, 1)), ("same sign",)),
        (dict(layout="+", yaw_signs=(1, 1, -1, -1)), ("rotor1", "rotor2", "same side")),
        (dict(thrust_to_weight=1.2), ("thrust-to-weight 1.20", "71%")),
        (dict(actuator="joint"), ("joint transmission",)),
        (dict(actuator="position", motor_lag=0.03), ("position servo",)),
        (dict(actuator="velocity"), ("velocity servo",)),
        (dict(actuator="gain"), ("gain",)),
        (dict(actuator="bias"), ("bias",)),
        (dict(actuator="integrator"), ("dyntype integrator",)),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_a_vehicle_the_controllers_cannot_fly_is_refused_in_one_line(spec, words, folder):
    """In process: the ScenarioError the CLI prints as its one line with exit 2
    (the CLI itself: the third-party and coarse-step refusals above and below)."""
    from swarm_mj import simulate
    from swarm_mj.common.errors import ScenarioError

    name = "broken_" + "_".join(str(v) for v in spec.values()).replace(",", "").replace(" ", "")
    name = "".join(c if c.isalnum() or c == "_" else "m" for c in name)
    path = write_vehicle(replace(THIRD_PARTY, name=name, **spec), folder)
    overrides = [f"swarm.vehicle={path}", "iterations=1"]
    with pytest.raises(ScenarioError) as refused:
        simulate("formation-square", model="physical", overrides=overrides)
    line = str(refused.value)
    assert "\n" not in line
    for w in ("swarm.vehicle", *words):
        assert w in line, line


def test_collinear_rotors_are_refused_naming_them(folder):
    p = vehicle_params(mujoco.MjModel.from_xml_path(str(write_vehicle(THIRD_PARTY, folder))))
    line = p.rotor_pos.copy()
    line[:, 1] = 0.0  # every rotor on the x axis
    with pytest.raises(VehicleError, match="rotor1, rotor2, rotor3, rotor4 lie on one line"):
        check_layout(VehicleParams(**{**p.__dict__, "rotor_pos": line}))


# ---------------------------------------------------------- the physics step


def test_the_physics_step_is_the_scenario_s_and_a_different_file_step_is_a_warning(folder):
    from swarm_mj import simulate

    path = write_vehicle(THIRD_PARTY, folder)  # declares 0.01 s
    m = simulate(
        "formation-square", model="physical", controller="lqr",
        overrides=[f"swarm.vehicle={path}", "iterations=3"],
    ).metrics  # fmt: skip
    assert m["physics_dt_s"] == 0.002
    assert any("physics.timestep" in w and "0.01" in w for w in m["warnings"]), m["warnings"]
    m = simulate("formation-square", model="physical", overrides=["iterations=3"]).metrics
    assert not any("physics.timestep" in w for w in m["warnings"])


@pytest.mark.parametrize("controller", NAMES)
def test_a_step_too_coarse_for_the_fastest_pole_is_refused(controller, folder):
    from swarm_mj.sim.physical import POLE_STEP

    module = CONTROLLERS[controller].load()
    if not hasattr(module, "fastest_pole"):
        pytest.skip(f"{controller} declares no fastest_pole")
    path = write_vehicle(random_spec(19, name="fast_rotors", motor_lag=0.011), folder)
    model = mujoco.MjModel.from_xml_path(str(path))
    model.opt.timestep = 0.002
    pole = module.fastest_pole(module.design(model))
    assert pole * 0.002 <= POLE_STEP  # the default step flies it
    coarse = 0.05  # the schema's coarsest
    model.opt.timestep = coarse
    try:
        coarse_pole = module.fastest_pole(module.design(model))
    except Exception:  # a design that cannot even be made at this step
        coarse_pole = np.inf
    if coarse_pole * coarse <= POLE_STEP:
        pytest.skip(f"{controller} stays within the bound at {coarse} s")
    line = _one_line_refusal(_run(path, "--controller", controller, "--set",
                                  f"physics.timestep={coarse}"), "physics.timestep")  # fmt: skip
    assert "fastest closed-loop pole" in line


# ------------------------------------------------------- the third-party file


@pytest.mark.parametrize("controller", NAMES)
def test_the_corrected_third_party_file_flies_formation_square(controller, folder):
    row = swarm(write_vehicle(THIRD_PARTY, folder), controller, scenarios=("formation-square",))
    assert row["formation-square_status"] == "ok"  # no flip
    assert row["formation-square_contacts"] == 0
    assert row["formation-square_far"] <= 0.05
