"""Many worlds per process (swarm_mj/sim/worlds.py): each world of a block is
its single run, bit for bit, whatever the others in its scene do."""

import numpy as np
import pytest

import swarm_mj
from swarm_mj.scenario import load_scenario
from swarm_mj.sim import worlds
from swarm_mj.sim.worlds import batchable, fly_worlds

# Not the run's outcome: how long it took, and where.
TIMINGS = {"wall_time_s", "setup_time_s", "versions"}


def _same(batch, scenarios, controller="lqr", *, exact=True):
    """Each world of `batch` against its single run: bit for bit (`exact`),
    or, where a world's vehicles touch something, to rounding (MuJoCo's
    contact solver works over the whole scene's degrees of freedom, in
    another order than over one world's)."""
    for b, s in zip(batch, scenarios, strict=True):
        alone = swarm_mj.simulate(s, "physical", controller=controller)
        for key in ("positions", "waypoints", "states", "tracking_error", "active"):
            a, e = b.trajectory[key], alone.trajectory[key]
            if exact:
                np.testing.assert_array_equal(a, e, err_msg=key)
            else:
                np.testing.assert_allclose(a, e, rtol=0, atol=1e-9, err_msg=key)
        for key in alone.metrics.keys() - TIMINGS:
            a, e = b.metrics[key], alone.metrics[key]
            if not exact and isinstance(e, float):
                assert a == pytest.approx(e, rel=1e-9, abs=1e-12), key
            elif not exact and key in ("collisions", "formation_error", "position"):
                assert str(a) == str(e) or np.allclose(_numbers(a), _numbers(e), atol=1e-9), key
            else:
                assert a == e, key


def _numbers(value) -> list:
    """The numbers in a metric (nested lists and dicts), in order."""
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return [float(value)] if isinstance(value, int | float) else []


@pytest.mark.parametrize(
    "name,controller,overrides",
    [
        ("formation-square", "lqr", {"iterations": 60}),
        ("tracking-sinusoidal", "pid", {"iterations": 60}),
        ("corridor", "lqr", {"iterations": 120}),  # each world its own obstacles, single file
        (
            "formation-square",
            "se3",
            {
                "iterations": 60,
                "faults.link_drop_probability": 0.2,
                "faults.wind": {"force": [0.01, 0, 0], "gust_std": 0.005, "gust_time": 0.5},
                "faults.motor_degradation": {"agent": 1, "motor": 0, "factor": 0.8},
            },
        ),
    ],
)
def test_each_world_is_its_single_run(name, controller, overrides):
    base = load_scenario(name, overrides)
    scenarios = [base.replace(seed=s) for s in range(4)]
    _same(fly_worlds(scenarios, controller), scenarios, controller)


def test_worlds_in_the_same_place_do_not_touch():
    """The same scenario four times: four swarms on the same starts, in one
    scene. Had they collided, no world would be its single run."""
    s = load_scenario("formation-square", {"iterations": 40})
    batch = fly_worlds([s] * 4)
    _same(batch, [s] * 4)
    assert all(b.metrics["collisions"]["agent_agent"] == 0 for b in batch)


def test_a_world_that_crashes_leaves_the_others_as_they_were(tmp_path):
    """A world flying into an unknown wall beside three that do not: its
    contacts are its own, and ends as its single run ends."""
    wall = tmp_path / "wall.toml"
    wall.write_text(
        'name = "w"\niterations = 120\n[swarm]\nagents = 4\ncomm_range = 8.0\n'
        "start = [[0.0, 0.0, 2.0], [-2.0, 0.0, 2.0], [0.0, 2.0, 2.0], [-2.0, 2.0, 2.0]]\n"
        '[mission]\nkind = "tracking"\ntrajectory = "linear"\nend = [12.0, 0.0, 2.0]\n'
        '[[obstacles]]\nkind = "box"\ncenter = [5.0, 0.0, 2.5]\nsize = [0.2, 20.0, 5.0]\n'
        "known = false\n"
    )
    crash = load_scenario(str(wall))
    calm = load_scenario("formation-square", {"iterations": 120})
    scenarios = [calm.replace(seed=1), crash, calm.replace(seed=2), calm.replace(seed=3)]
    batch = fly_worlds(scenarios)
    assert batch[1].metrics["status"] == "collision"
    calm_ones = [0, 2, 3]
    assert [batch[i].metrics["status"] for i in calm_ones] == ["ok"] * 3
    _same([batch[i] for i in calm_ones], [scenarios[i] for i in calm_ones])  # bit for bit
    _same(batch[1:2], scenarios[1:2], exact=False)


def test_many_worlds_go_into_even_blocks_of_scenes(monkeypatch):
    monkeypatch.setattr(worlds, "MAX_WORLDS", 3)
    built = []
    block = worlds._Block

    class Counted(block):
        def __init__(self, prepared, controller):
            built.append(len(prepared))
            super().__init__(prepared, controller)

    monkeypatch.setattr(worlds, "_Block", Counted)
    base = load_scenario("formation-square", {"iterations": 20})
    scenarios = [base.replace(seed=s) for s in range(7)]
    _same(fly_worlds(scenarios, threads=2), scenarios)
    assert sorted(built) == [2, 2, 3]


def test_what_a_world_cannot_fly_is_flown_alone():
    noisy = load_scenario("formation-square", {"iterations": 20, "faults.position_noise": 0.01})
    assert "sensing" in batchable(noisy, "lqr")
    assert "user" in batchable(noisy, "examples.pd_attitude:PDAttitude")
    plain = load_scenario("formation-square", {"iterations": 20})
    assert batchable(plain, "lqr") is None
    _same(fly_worlds([noisy, plain]), [noisy, plain])


def test_a_users_planner_that_raises_ends_its_world_as_it_ends_its_run(tmp_path, monkeypatch):
    (tmp_path / "failing.py").write_text(
        "import numpy as np\n"
        "class Failing:\n"
        "    def __init__(self, scenario, x0, rng, **params):\n"
        "        self.k = 0\n"
        "    def step(self, obs):\n"
        "        self.k += 1\n"
        "        if self.k > 12:\n"
        "            raise RuntimeError('out of ideas')\n"
        "        return obs.positions\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    failing = load_scenario(
        "formation-square", {"iterations": 30, "planner.method": "failing:Failing"}
    )
    calm = load_scenario("formation-square", {"iterations": 30})
    batch = fly_worlds([calm, failing])
    m = batch[1].metrics
    assert m["status"] == "error" and m["iterations_completed"] == 12
    assert "out of ideas" in m["error"] and batch[0].metrics["status"] == "ok"
    _same(batch, [calm, failing])


def test_the_worlds_cost_script_reports_each_part(capsys):
    """scripts/worlds_cost.py, the command docs/performance.md cites, small."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    try:
        import worlds_cost
    finally:
        sys.path.pop(0)
    assert worlds_cost.main(["--worlds", "2", "--agents", "2", "--compose", "3"]) == 0
    out = capsys.readouterr().out
    assert "| 3 |" in out and "block of 2 worlds x 2" in out and "in two threads" in out
