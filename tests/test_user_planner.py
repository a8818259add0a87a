"""A user's planner, written in the test's own folder and named by its
`module:Class` in a TOML file, flown in both models: the runner's guard
(speed bound, safety filter, altitude floor) and every metric apply to it as
to the built-ins; params reach its constructor; a class that cannot be used is
refused in one line (exit 2); one that raises mid-run ends the run with status
error and keeps what it completed."""

import itertools
import json
import sys
import uuid

import numpy as np
import pytest
from cli_helper import cli

import swarm_mj
from swarm_mj.common.errors import UserClassError
from swarm_mj.planning.methods import METHODS
from swarm_mj.sim.simulate import Result

PLANNERS = '''
import numpy as np

from swarm_mj.planning.methods import Consensus


class Base:
    def __init__(self, scenario, initial_positions, rng, **params):
        self.n = len(initial_positions)
        self.params = params
        type(self).seen = dict(params, rng=rng, start=np.array(initial_positions))


class Jumper(Base):
    """Asks every agent to jump `jump` m along x each iteration."""

    def step(self, obs):
        return obs.positions + np.array([self.params.get("jump", 100.0), 0.0, 0.0])


class Collapse(Base):
    """Sends every agent to the leader's target: the same point."""

    def step(self, obs):
        return np.tile(obs.leader_target, (obs.agents, 1))


class Dive(Base):
    """Sends every agent 5 m under the floor."""

    def step(self, obs):
        out = obs.positions.copy()
        out[:, 2] = -5.0
        return out


class Hold(Base):
    """Holds every agent where it is, as an object with `.positions`."""

    class Out:
        def __init__(self, positions):
            self.positions = positions

    def step(self, obs):
        return self.Out(obs.positions)


class Wrong(Base):
    def step(self, obs):
        return obs.positions[:, :2]


class NaNs(Base):
    def step(self, obs):
        return np.full((obs.agents, 3), np.nan)


class Words(Base):
    def step(self, obs):
        return "up"


class RaiseAt(Base):
    def step(self, obs):
        if obs.iteration == self.params["at"]:
            raise RuntimeError("the user's law gave up")
        return obs.positions


class BadInit(Base):
    def __init__(self, scenario, initial_positions, rng, **params):
        raise ValueError(f"gain must be < 1, got {params.get('gain')}")

    def step(self, obs):
        return obs.positions


class Mine(Consensus):
    """The built-in consensus law, named as a user's class."""


not_a_class = 3
'''

TOML = """
name = "user-test"
iterations = {iterations}
seed = 3

[swarm]
agents = 4
formation = "square"
spacing = 2.0
safety_distance = 0.5
start_box = [[-3.0, -3.0, 1.0], [3.0, 3.0, 3.0]]

[mission]
kind = "formation"

[planner]
method = "{method}"
max_speed = 1.0
{extra}
"""

NOT_COMPARED = ("wall_time_s", "setup_time_s", "versions")


@pytest.fixture
def user(tmp_path, monkeypatch):
    """(module name, write(method, **kw) -> TOML path) in a folder of its own, the
    working folder; the module's name is unique (sys.modules keeps modules)."""
    module = f"user_planners_{uuid.uuid4().hex[:8]}"
    (tmp_path / f"{module}.py").write_text(PLANNERS)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))  # the importer adds the folder
    counter = itertools.count()

    def write(cls: str, iterations: int = 30, params: dict | None = None, extra: str = "") -> str:
        method = cls if cls in METHODS else f"{module}:{cls}"
        if params:
            extra += "\n[planner.params]\n" + "\n".join(f"{k} = {v!r}" for k, v in params.items())
        path = tmp_path / f"scenario{next(counter)}.toml"
        path.write_text(TOML.format(iterations=iterations, method=method, extra=extra))
        return str(path)

    return module, write


def stable(metrics: dict) -> dict:
    return json.loads(json.dumps({k: v for k, v in metrics.items() if k not in NOT_COMPARED}))


def row_norms(v):
    return np.linalg.norm(v, axis=-1)


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_the_speed_bound_clips_a_planner_that_jumps(user, model):
    _, write = user
    r = swarm_mj.simulate(write("Jumper", iterations=20), model)
    t, bound = r.trajectory, 1.0 * 0.1  # max_speed * dt
    steps = row_norms(t["waypoints"] - t["positions"][:-1])
    assert steps.max() <= bound * (1 + 1e-9)
    assert steps.min() >= 0.99 * bound  # every agent asked for 100 m and got the bound
    m = r.metrics
    assert m["status"] == "ok" and m["method"].endswith(":Jumper")
    assert m["formation_error_final"] is not None and m["leader_tracking_rmse"] >= 0
    assert set(m["collisions"]) >= {"agent_agent", "agent_obstacle", "ground"}


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_the_safety_filter_keeps_agents_apart_that_are_sent_to_one_point(user, model):
    _, write = user
    r = swarm_mj.simulate(write("Collapse", iterations=60), model)
    w = r.trajectory["waypoints"]
    gaps = row_norms(w[:, :, None] - w[:, None, :])[:, ~np.eye(4, dtype=bool)]
    # They do converge on the point (so the filter is at work) and stay apart:
    # settled, by the safety distance; on the way, the speed bound applied after
    # the filter can take back at most a step (the guard's documented squeeze).
    spread = row_norms(w[-1] - w[-1].mean(axis=0)).max()
    assert spread < 1.0 and gaps[-10:].min() >= 0.5 * (1 - 1e-3)
    assert gaps.min() >= 0.5 - 0.1
    if model == "ideal":
        assert r.metrics["min_interagent_distance"] >= 0.5 * (1 - 1e-3)
    assert r.metrics["collisions"]["agent_agent"] == 0


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_the_altitude_floor_holds_a_planner_that_dives(user, model):
    _, write = user
    r = swarm_mj.simulate(write("Dive", iterations=40), model)
    z = r.trajectory["waypoints"][:, :, 2]
    below = r.trajectory["positions"][:-1, :, 2]  # where each agent was, x(k)
    # planner.min_altitude defaults to safety_distance; a vehicle that sagged
    # under it is sent back up, within the speed bound.
    assert np.all((z >= 0.5 - 1e-12) | (z > below))
    assert np.isclose(z[-1], 0.5).all()  # pressed onto the floor, not above it
    assert r.metrics["collisions"]["ground"] == 0


def test_params_and_a_seeded_generator_reach_the_constructor(user):
    module, write = user
    path = write("Jumper", iterations=5, params={"jump": 0.02, "label": "x"})
    r = swarm_mj.simulate(path)
    cls = __import__(module).Jumper
    assert cls.seen["jump"] == 0.02 and cls.seen["label"] == "x"
    assert isinstance(cls.seen["rng"], np.random.Generator)
    assert np.array_equal(cls.seen["start"], r.trajectory["positions"][0])
    # 0.02 m a step is within the bound: the waypoints are the planner's own.
    t = r.trajectory
    assert np.allclose(t["waypoints"] - t["positions"][:-1], [0.02, 0, 0])
    assert r.metrics["resolved_scenario"]["planner"]["params"] == {"jump": 0.02, "label": "x"}
    assert r.scenario.planner.params == {"jump": 0.02, "label": "x"}


def test_an_object_with_positions_is_waypoints(user):
    _, write = user
    r = swarm_mj.simulate(write("Hold", iterations=5))
    assert np.array_equal(r.trajectory["positions"][-1], r.trajectory["positions"][0])


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_simulate_with_a_class_or_an_instance_equals_the_toml_route(user, model):
    module, write = user
    path = write("Jumper", iterations=15, params={"jump": 0.05})
    by_name = swarm_mj.simulate(path, model)
    cls = __import__(module).Jumper
    plain = write("consensus", iterations=15, extra="")  # the class replaces the method
    scenario = swarm_mj.load_scenario(path)
    by_class = swarm_mj.simulate(scenario, model, planner=cls)
    x0 = by_name.trajectory["positions"][0]
    by_instance = swarm_mj.simulate(
        scenario, model, planner=cls(scenario, x0, np.random.default_rng(0), jump=0.05)
    )
    assert stable(by_class.metrics) == stable(by_name.metrics)
    assert stable(by_instance.metrics) == stable(by_name.metrics)
    other = swarm_mj.simulate(plain, model, planner=cls)
    assert other.metrics["method"] == f"{module}:Jumper"


def test_the_built_in_classes_handed_to_simulate_reproduce_the_built_in_runs():
    for scenario in ("corridor", "tracking-sinusoidal", "aggregation"):
        for cls in METHODS.values():
            by_name = swarm_mj.simulate(scenario, overrides={"planner.method": cls.name})
            by_class = swarm_mj.simulate(swarm_mj.load_scenario(scenario), planner=cls)
            assert stable(by_class.metrics) == stable(by_name.metrics)


def test_a_user_class_that_is_the_built_in_flies_as_the_built_in(user):
    module, _ = user
    for scenario in ("corridor", "tracking-sinusoidal", "formation-square"):
        builtin = stable(swarm_mj.simulate(scenario).metrics)
        mine = swarm_mj.simulate(scenario, overrides={"planner.method": f"{module}:Mine"})
        got = stable(mine.metrics)
        assert got.pop("method") == f"{module}:Mine" and builtin.pop("method") == "consensus"
        got["resolved_scenario"]["planner"]["method"] = "consensus"
        assert got == builtin


def test_a_user_class_that_is_the_built_in_flies_physical_as_the_built_in(user):
    module, _ = user
    # A user's class gets no flown step or feed-forward (planner.step and
    # planner.feedforward are the built-ins'): set them.
    sets = {"iterations": 30, "planner.step": 0.7, "planner.feedforward": 0.5}
    builtin = stable(swarm_mj.simulate("tracking-sinusoidal", "physical", overrides=sets).metrics)
    sets["planner.method"] = f"{module}:Mine"
    got = stable(swarm_mj.simulate("tracking-sinusoidal", "physical", overrides=sets).metrics)
    got.pop("method"), builtin.pop("method")
    got["resolved_scenario"]["planner"]["method"] = "consensus"
    assert got == builtin


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_a_planner_that_raises_mid_run_ends_with_status_error(user, model, tmp_path):
    _, write = user
    r = swarm_mj.simulate(write("RaiseAt", iterations=30, params={"at": 12}), model)
    m = r.metrics
    assert m["status"] == "error" and m["iteration"] == 12 and m["iterations_completed"] == 12
    assert "RaiseAt" in m["error"] and "RuntimeError: the user's law gave up" in m["error"]
    assert r.trajectory["positions"].shape[0] == 13 and r.trajectory["waypoints"].shape[0] == 12
    r.save(tmp_path / "saved")
    again = Result.load(tmp_path / "saved")
    assert again.metrics["status"] == "error"


@pytest.mark.parametrize(
    ("cls", "words"),
    [
        ("Wrong", "shape (4, 2), expected (4, 3)"),
        ("NaNs", "NaN or inf waypoints (agents 0, 1, 2, 3)"),
        ("Words", "step returned str, not numbers"),
        ("BadInit", "its constructor raised ValueError: gain must be < 1, got 2"),
        ("RaiseAt", "RuntimeError: the user's law gave up"),
    ],
)
def test_a_class_that_fails_at_once_is_refused_in_one_line(user, cls, words):
    _, write = user
    path = write(cls, params={"gain": 2, "at": 0})
    with pytest.raises(UserClassError) as info:
        swarm_mj.simulate(path)
    text = str(info.value)
    assert "\n" not in text and words in text and cls in text


@pytest.mark.parametrize(
    ("method", "words"),
    [
        ("no_such_module_here:Planner", "no module named 'no_such_module_here'"),
        ("{module}:Missing", "has no attribute 'Missing'"),
        ("{module}:not_a_class", "not a class (int)"),
        ("{module}:Base", "has no step(obs) method"),
        ("newton", "'newton' is not one of consensus, paper, nor a package.module:ClassName"),
    ],
)
def test_a_class_that_cannot_be_imported_is_refused_at_load(user, method, words):
    module, write = user
    with pytest.raises(ValueError) as info:
        swarm_mj.load_scenario(write("consensus"), {"planner.method": method.format(module=module)})
    assert "planner.method" in str(info.value) and words in str(info.value)


def test_a_built_in_with_params_is_refused(user):
    _, write = user
    with pytest.raises(swarm_mj.ScenarioError, match="planner.params: the built-in method"):
        swarm_mj.load_scenario(write("consensus", params={"gain": 2}))


def test_the_cli_refuses_in_one_line_and_keeps_a_failed_run(user, tmp_path):
    module, write = user
    for cls, words in (("Wrong", "expected (4, 3)"), ("Nope", "has no attribute 'Nope'")):
        p = cli("run", write(cls), cwd=tmp_path)
        assert p.returncode == 2 and words in p.stderr, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    p = cli("show", write("Jumper", params={"jump": 0.5}), cwd=tmp_path)
    shown = json.loads(p.stdout)["planner"]
    assert shown["method"] == f"{module}:Jumper" and shown["params"] == {"jump": 0.5}
    out = tmp_path / "run"
    p = cli("run", write("RaiseAt", params={"at": 7}), "--out", str(out), cwd=tmp_path)
    assert p.returncode == 0 and "Traceback" not in p.stderr
    assert "status                    error" in p.stdout and "iteration 7" in p.stdout
    assert json.loads((out / "metrics.json").read_text())["iterations_completed"] == 7
    overridden = cli("show", write("consensus"), "--set", "planner.params.x=1", cwd=tmp_path)
    assert overridden.returncode == 2 and "planner.params" in overridden.stderr


def test_observations_are_read_only_and_carry_the_runners_view(user):
    from swarm_mj.planning.interface import Observation

    seen = []

    class Probe:
        def __init__(self, scenario, initial_positions, rng, **params):
            pass

        def step(self, obs: Observation):
            seen.append(obs)
            with pytest.raises(ValueError):
                obs.positions[0, 0] = 1.0  # the runner's x(k) is not the planner's to change
            return obs.positions

    _, write = user
    r = swarm_mj.simulate(write("consensus", iterations=5), planner=Probe)
    assert [o.iteration for o in seen] == list(range(5))
    o = seen[2]
    assert o.positions.shape == o.velocities.shape == o.slots.shape == o.repulsion.shape == (4, 3)
    assert np.allclose(o.velocities, 0.0)  # held: (x(k) - x(k-1)) / dt
    assert o.dt == 0.1 and np.isclose(o.max_step, 0.1) and o.active.all()
    assert (o.links[:, 0] < o.links[:, 1]).all() and o.leader == 0
    assert np.array_equal(o.leader_target, r.trajectory["leader_target"][2])
    assert r.metrics["method"].endswith("Probe")
