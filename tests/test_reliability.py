"""Reproducibility, interruption and internal errors."""

import json
import signal
import time

import numpy as np
import pytest
from cli_helper import start_cli

import swarm_mj
from swarm_mj.cli.main import main
from swarm_mj.sim.simulate import Interrupted, Result

TIMES = ("wall_time_s", "setup_time_s")


def _same(a, b):
    assert {k: v for k, v in a.metrics.items() if k not in TIMES} == {
        k: v for k, v in b.metrics.items() if k not in TIMES
    }
    assert a.trajectory.keys() == b.trajectory.keys()
    for key in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[key], b.trajectory[key], err_msg=key)


@pytest.mark.parametrize("name", swarm_mj.builtin_scenarios())
def test_every_builtin_gives_identical_runs_ideal(name):
    _same(swarm_mj.simulate(name), swarm_mj.simulate(name))


@pytest.mark.parametrize(
    ("name", "controller"),
    [(name, "lqr") for name in swarm_mj.builtin_scenarios()] + [("tracking-sinusoidal", "pid")],
)
def test_every_builtin_gives_identical_runs_physical(name, controller):
    # 40 iterations (4 s of flight, 2000 physics steps); the full runs in the slow set.
    overrides = {"iterations": 40}
    _same(
        *(
            swarm_mj.simulate(name, model="physical", controller=controller, overrides=overrides)
            for _ in range(2)
        )
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", swarm_mj.builtin_scenarios())
def test_every_builtin_gives_identical_full_runs_physical(name):
    _same(*(swarm_mj.simulate(name, model="physical") for _ in range(2)))


def test_the_order_of_runs_does_not_matter():
    first = [
        swarm_mj.simulate(n, overrides={"iterations": 60}) for n in ("corridor", "aggregation")
    ]
    second = [
        swarm_mj.simulate(n, overrides={"iterations": 60}) for n in ("aggregation", "corridor")
    ]
    _same(first[0], second[1])
    _same(first[1], second[0])


def test_metrics_record_the_versions_and_the_resolved_scenario():
    import mujoco

    m = swarm_mj.simulate("formation-square", overrides={"iterations": 3}).metrics
    assert m["versions"]["mujoco"] == mujoco.__version__
    assert m["versions"]["numpy"] == np.__version__
    assert m["versions"]["swarm_mj"] == swarm_mj.__version__
    assert m["resolved_scenario"]["faults"]["link_drop_probability"] == 0.0
    assert m["iterations_completed"] == 3


def _interrupt_at(monkeypatch, iteration):
    """Make the planner raise KeyboardInterrupt (Ctrl-C) at `iteration`, as it
    observes (the first thing a run does in an iteration)."""
    from swarm_mj.planning.planner import Planner

    real = Planner.observe

    def observe(self, positions, velocities=None):
        if self.iteration == iteration:
            raise KeyboardInterrupt
        return real(self, positions, velocities)

    monkeypatch.setattr(Planner, "observe", observe)


@pytest.mark.parametrize("model", ["ideal", "physical"])
def test_an_interrupted_run_keeps_its_partial_trajectory(monkeypatch, model):
    _interrupt_at(monkeypatch, 25)
    with pytest.raises(Interrupted) as info:
        swarm_mj.simulate("tracking-sinusoidal", model=model)
    r = info.value.result
    m, t = r.metrics, r.trajectory
    assert m["status"] == "interrupted" and m["iterations_completed"] == 25
    assert m["iterations"] == 300 and m["sim_time_s"] == pytest.approx(2.5)
    assert t["positions"].shape[0] == 26 and t["waypoints"].shape[0] == 25
    assert len(m["formation_error"]) == 26 and np.isfinite(t["positions"]).all()
    if model == "physical":
        assert t["state_time_s"][-1] <= 2.5 + 1e-9 and len(t["states"]) == 125


@pytest.mark.parametrize("path", ["compiled", "python"])
def test_an_interrupt_between_physics_steps_keeps_the_completed_iterations(monkeypatch, path):
    import mujoco

    from swarm_mj.sim import kernels

    at = 25 * 50 + 20  # 20 physics steps into iteration 25
    if path == "python":  # MuJoCo stepped from Python
        monkeypatch.setattr(kernels, "mj_step_address", lambda: None)
        real, calls = mujoco.mj_step, [0]

        def step(model, data, *args):
            calls[0] += 1
            if calls[0] == at:
                raise KeyboardInterrupt
            real(model, data, *args)

        monkeypatch.setattr(mujoco, "mj_step", step)
    else:  # whole periods compiled: the signal lands when the period hands back
        real_fly = kernels.FlightLoop.fly

        def fly(self, first, steps, step0, *args, **kwargs):
            out = real_fly(self, first, steps, step0, *args, **kwargs)
            if step0 + out[0] + 1 >= at:
                raise KeyboardInterrupt
            return out

        monkeypatch.setattr(kernels.FlightLoop, "fly", fly)
    with pytest.raises(Interrupted) as info:
        swarm_mj.simulate("tracking-sinusoidal", model="physical")
    m, t = info.value.result.metrics, info.value.result.trajectory
    assert m["iterations_completed"] == 25 and t["positions"].shape[0] == 26
    assert t["state_time_s"][-1] == pytest.approx(2.5) and len(t["states"]) == 125
    monkeypatch.undo()
    whole = swarm_mj.simulate("tracking-sinusoidal", model="physical", overrides={"iterations": 25})
    # Scored on the 25 iterations alone: as a run of 25 iterations is.
    for key in ("tracking_rmse", "far_from_reference_share", "collisions", "formation_error"):
        assert m[key] == whole.metrics[key], key


def test_an_interrupt_while_a_sample_is_recorded_keeps_every_sample_whole(monkeypatch):
    # Ctrl-C is raised between any two bytecodes: here after the sample's
    # position and time are read, while its tracking error is (CI met it so).
    # Samples are taken in Python on the per-step path (MuJoCo stepped from
    # Python, as here); the compiled loop takes its own inside one call.
    from swarm_mj.sim import kernels

    monkeypatch.setattr(kernels, "mj_step_address", lambda: None)
    calls = {"n": 0}
    error = kernels.FlightLoop.error

    def interrupting(self):
        calls["n"] += 1
        if calls["n"] == 128:  # t = 2.56 s at 50 samples a second: in iteration 25
            raise KeyboardInterrupt
        return error.fget(self)

    monkeypatch.setattr(kernels.FlightLoop, "error", property(interrupting))
    with pytest.raises(Interrupted) as info:
        swarm_mj.simulate("tracking-sinusoidal", model="physical")
    m, t = info.value.result.metrics, info.value.result.trajectory
    assert m["status"] == "interrupted" and m["iterations_completed"] == 25
    assert len(t["state_time_s"]) == len(t["states"]) == len(t["tracking_error"]) == 125
    assert t["state_time_s"][-1] <= 2.5 + 1e-9


def test_an_interrupt_before_the_first_iteration_keeps_nothing(monkeypatch):
    _interrupt_at(monkeypatch, 0)
    with pytest.raises(Interrupted) as info:
        swarm_mj.simulate("formation-square")
    assert info.value.result is None


def test_ctrl_c_in_run_writes_the_partial_run_and_exits_130(monkeypatch, tmp_path, capsys):
    _interrupt_at(monkeypatch, 40)
    out = tmp_path / "run"
    assert main(["run", "formation-square", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted after 40 of 80 iterations" in err and str(out) in err
    loaded = Result.load(out)
    assert loaded.metrics["status"] == "interrupted"
    assert loaded.trajectory["positions"].shape[0] == 41
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no temporary folder left


# Run in the signalled CLI's process before the command: once iteration 5 is
# recorded, a file says so. A fixed sleep raced the set-up (about 8 s on a
# loaded machine), and a Ctrl-C before the first iteration leaves no run to save.
_MARK_ITERATION_5 = """
import pathlib, sys
import swarm_mj.sim.record as record
_reached = record.IterationRecord.reached
def _marked(self, k, positions, active):
    _reached(self, k, positions, active)
    if k == 5:
        pathlib.Path({mark!r}).write_text("5")
record.IterationRecord.reached = _marked
"""


def test_sigint_stops_a_physical_run_from_the_command_line(tmp_path):
    out, mark = tmp_path / "run", tmp_path / "flying"
    args = ["tracking-sinusoidal", "--model", "physical", "--out", str(out)]
    before = _MARK_ITERATION_5.format(mark=str(mark))
    proc = start_cli("run", *args, "--set", "iterations=20000", before=before)
    start = time.monotonic()
    while not mark.exists() and proc.poll() is None:  # 20000 iterations: 2000 s of flight
        assert time.monotonic() < start + 300, "the run did not reach iteration 5"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and 5 <= m["iterations_completed"] < 20000
    assert "Traceback" not in err


def test_an_internal_error_exits_1_and_logs_the_traceback_in_out(monkeypatch, tmp_path, capsys):
    import swarm_mj.cli.main as cli

    def broken(*args, **kwargs):
        raise RuntimeError("something nobody expected")

    monkeypatch.setattr(cli, "simulate", broken)
    out = tmp_path / "run"
    assert main(["run", "formation-square", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "internal error: RuntimeError" in err
    log = out / "error.log"
    assert str(log) in err and "Traceback" in log.read_text()
    assert [p.name for p in out.iterdir()] == ["error.log"]
