"""The registries of models (swarm_mj/sim/models.py) and of planner methods
(swarm_mj/planning/methods.py): a bad name is one line, every entry runs."""

import numpy as np
import pytest

import swarm_mj
from swarm_mj.planning.interface import SwarmPlanner
from swarm_mj.planning.methods import METHODS, Method, method
from swarm_mj.planning.planner import speed_bound
from swarm_mj.scenario import ScenarioError, load_scenario
from swarm_mj.scenario.schema import METHODS as SCHEMA_METHODS
from swarm_mj.sim.models import MODELS, Model, model
from swarm_mj.sim.physical import lagged_step
from swarm_mj.sim.simulate import MODELS as SIMULATE_MODELS


def test_models_iterate_over_their_names():
    assert list(MODELS) == ["ideal", "physical"] and "physical" in MODELS
    assert SIMULATE_MODELS is MODELS  # `choices=MODELS` where it was imported from
    assert all(isinstance(e, Model) and e.name == name for name, e in MODELS.items())


@pytest.mark.parametrize("bad", ["x", "Ideal", "", None, 3])
def test_a_bad_model_is_one_line(bad):
    want = f"model: {bad!r} is not one of ideal, physical"
    with pytest.raises(ScenarioError) as info:
        model(bad)
    assert str(info.value) == want
    with pytest.raises(ScenarioError) as info:
        swarm_mj.simulate("formation-square", bad, overrides={"iterations": 2})
    assert str(info.value) == want and "\n" not in want


def test_a_sweep_with_a_bad_model_is_one_line():
    from swarm_mj.studies.sweeps import Sweep, SweepError

    with pytest.raises(SweepError, match=r"^model: 'x' is not one of ideal, physical$"):
        Sweep.create("formation-square", seeds=[0], model="x")


@pytest.mark.parametrize("name", list(MODELS))
def test_every_model_runs(name):
    r = swarm_mj.simulate("formation-square", name, overrides={"iterations": 3})
    assert r.model == name and r.metrics["model"] == name
    assert r.metrics["status"] == "ok" and r.metrics["iterations_completed"] == 3
    assert MODELS[name].weight > 0
    assert ("tracking_rmse" in r.metrics) == MODELS[name].controlled


def test_the_models_label_their_runs():
    assert model("ideal").label("lqr") == "ideal"
    assert model("physical").label("pid") == "physical-pid"
    assert model("physical").label("lqr", sep=" ") == "physical lqr"


def test_each_model_prepares_the_scenario_it_flies():
    s = load_scenario("formation-square")
    assert model("ideal").prepare(s) is s and speed_bound(s) is None
    flown = model("physical").prepare(s)
    assert speed_bound(flown) == 1.5 and flown.planner.step == min(0.7, lagged_step(s))
    # The ideal model says which faults it cannot represent; the physical none.
    windy = load_scenario("formation-square", {"faults.wind.force": [0.1, 0, 0]})
    assert "faults.wind: no effect in the ideal model" in model("ideal").warnings(windy)[0]
    assert model("physical").warnings(windy) == [] and model("ideal").warnings(s) == []


def test_methods_are_the_schemas_choices():
    assert list(METHODS) == list(SCHEMA_METHODS) == ["consensus", "paper"]
    for name, entry in METHODS.items():
        assert issubclass(entry, Method) and issubclass(entry, SwarmPlanner)
        assert entry.name == name and entry.wanted is not Method.wanted and entry.default_step > 0


@pytest.mark.parametrize("bad", ["newton", "", None, "a:b:c"])
def test_a_bad_method_is_one_line(bad):
    with pytest.raises(ValueError) as info:
        method(bad)
    assert str(info.value) == (
        f"planner.method: {bad!r} is not one of consensus, paper, nor a package.module:ClassName"
    )
    if isinstance(bad, str):
        with pytest.raises(ScenarioError, match="planner.method.*not one of consensus, paper"):
            load_scenario("formation-square", {"planner.method": bad})


@pytest.mark.parametrize("name", list(METHODS))
@pytest.mark.parametrize("scenario", ["formation-square", "corridor"])
def test_every_method_runs(name, scenario):
    r = swarm_mj.simulate(scenario, overrides={"planner.method": name, "iterations": 20})
    m = r.metrics
    assert m["method"] == name and m["status"] == "ok" and m["iterations_completed"] == 20
    assert np.isfinite(r.trajectory["positions"]).all()
    # The planner's step defaults to the method's own.
    from swarm_mj.planning.planner import Planner

    planner = Planner(r.scenario, r.trajectory["positions"][0], np.random.default_rng(0))
    assert planner.method.step_size == METHODS[name].default_step
    assert type(planner.method) is METHODS[name] and planner.method_name == name
