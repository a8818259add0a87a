"""The compiled closed-loop step (swarm_mj/sim/kernels.py) against the numpy modules it
transcribes: reference generator, LQR and PID laws, mixer, rotor wrench and lag,
and the per-step scoring, over random states that drive every saturation."""

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from controllers.lqr import design_lqr
from controllers.pid import design_pid
from controllers.reference import ReferenceGenerator, acceleration_limit
from controllers.vehicle import vehicle_params
from swarm_mj.common.paths import vehicle_path
from swarm_mj.sim import kernels
from swarm_mj.sim.physical import make_controller
from swarm_mj.sim.rotors import RotorForces, quat_to_mat

N = 6
PERIOD, STEPS = 0.1, 50


def _random_states(rng, n, count, start):
    """`count` (qpos, qvel) of n free bodies (7 + 6 per body), near `start`,
    tilted up to about 70 degrees, some far off the reference."""
    for _ in range(count):
        qpos = np.zeros(7 * n)
        qvel = np.zeros(6 * n)
        for i in range(n):
            far = rng.random() < 0.3
            qpos[7 * i : 7 * i + 3] = start[i] + rng.normal(0, 1.0 if far else 0.05, 3)
            axis = rng.normal(size=3)
            angle = rng.uniform(0, 1.2)
            quat = np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis / np.linalg.norm(axis)]
            qpos[7 * i + 3 : 7 * i + 7] = quat * (1 if rng.random() < 0.5 else -1)
            qvel[6 * i : 6 * i + 3] = rng.normal(0, 2.0 if far else 0.05, 3)
            qvel[6 * i + 3 : 6 * i + 6] = rng.normal(0, 3.0, 3)
        yield qpos, qvel


@pytest.mark.parametrize("vehicle", ["crazyflie", "research_quad"])
@pytest.mark.parametrize("controller", ["lqr", "pid"])
def test_compiled_step_matches_the_numpy_modules(vehicle, controller):
    model = mujoco.MjModel.from_xml_path(str(vehicle_path(vehicle)))
    params = vehicle_params(model)
    dt = model.opt.timestep
    rng = np.random.default_rng(7)
    start = rng.uniform(-3, 3, (N, 3)) + [0, 0, 4]
    adr = np.column_stack([7 * np.arange(N), 6 * np.arange(N), np.arange(N) + 1])
    amax = acceleration_limit(params)

    control = make_controller(controller, model, N, dt)
    ref = ReferenceGenerator(start, PERIOD, dt, 1.5, amax)
    rotors = RotorForces(params, adr[:, 2], adr[:, 0], dt)
    rotors.efficiency = np.ones((N, 4))
    rotors.efficiency[2, 1] = 0.6
    design = design_lqr(model) if controller == "lqr" else design_pid(params)
    loop = kernels.FlightLoop(
        controller,
        design,
        params,
        start,
        adr,
        dt,
        PERIOD,
        1.5,
        amax,
        far=0.15,
        runaway_speed=50.0,
        runaway_distance=10.0,
    )
    loop.efficiency[:] = rotors.efficiency
    live = np.ones(N, dtype=bool)
    live[4] = False  # a lost vehicle: its motors stop
    rotors.lost = ~live
    loop.set_live(live)

    xfrc = np.zeros((N + 1, 6))
    warnings = np.zeros(8, dtype=np.int32)
    sq_err, samples, far = 0.0, 0, 0
    states = _random_states(rng, N, 3 * (STEPS + 1), start)
    for _ in range(3):
        waypoint = start + rng.normal(0, 0.4, (N, 3))
        ref.new_waypoint(waypoint)
        loop.new_waypoint(waypoint)
        qpos, qvel = next(states)
        for s in range(STEPS):
            data = SimpleNamespace(qpos=qpos, qvel=qvel, xfrc_applied=np.zeros((N + 1, 6)))
            pos = qpos.reshape(N, 7)[:, :3]
            quat = qpos.reshape(N, 7)[:, 3:]
            vel, rate = qvel.reshape(N, 6)[:, :3], qvel.reshape(N, 6)[:, 3:]
            cmd = control(
                pos,
                quat,
                quat_to_mat(quat),
                vel,
                rate,
                rotors.thrust,
                ref.position,
                ref.velocity,
                ref.acceleration,
            )
            rotors.apply(data, cmd)
            if s == 0:  # later steps' commands come with the last step's score
                loop.bind(qpos, qvel, xfrc, warnings)
                loop.step(score=False, control=True, measured=False, check=False)
            np.testing.assert_allclose(xfrc, data.xfrc_applied, rtol=1e-10, atol=1e-13)
            np.testing.assert_allclose(loop.thrust, rotors.thrust, rtol=1e-10, atol=1e-13)
            # The next state, then the reference's step and the score.
            qpos, qvel = next(states)
            err = qpos.reshape(N, 7)[:, :3] - ref.step()[0]
            e2 = np.einsum("ni,ni->n", err[live], err[live])
            sq_err += e2.sum()
            far += int(np.count_nonzero(e2 > 0.15**2))
            samples += int(live.sum())
            last = s == STEPS - 1
            loop.bind(qpos, qvel, xfrc, warnings)
            code, _ = loop.step(score=True, control=not last, measured=False, check=False)
            assert code == kernels.OK
            np.testing.assert_allclose(loop.reference, ref.position, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(loop.error, err, rtol=1e-10, atol=1e-12)
    got = loop.accumulators()
    assert got[0] == pytest.approx(sq_err, rel=1e-12)
    assert got[1:] == (samples, far)
