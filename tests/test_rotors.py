"""The swarm's xfrc_applied rotor path reproduces the vehicle's own MuJoCo actuators."""

import mujoco
import numpy as np
import pytest

from controllers.vehicle import vehicle_params
from swarm_mj.common.paths import vehicle_path
from swarm_mj.sim.rotors import RotorForces, quat_to_mat
from swarm_mj.sim.scene import build_swarm_scene


def test_quat_to_mat_matches_mujoco():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    want = np.empty((20, 9))
    for i in range(20):
        mujoco.mju_quat2Mat(want[i], q[i])
    np.testing.assert_allclose(quat_to_mat(q).reshape(20, 9), want, atol=1e-12)


@pytest.mark.parametrize("vehicle", ["crazyflie", "research_quad"])
def test_xfrc_rotor_path_matches_native_actuators(vehicle):
    # Three vehicles in one scene, each with its own random commands, against
    # three separate native models: the same states to 1e-12.
    path = vehicle_path(vehicle)
    native = mujoco.MjModel.from_xml_path(str(path))
    params = vehicle_params(native)
    n = 3
    natives = [mujoco.MjData(native) for _ in range(n)]
    for i, nd in enumerate(natives):
        mujoco.mj_resetDataKeyframe(native, nd, native.key("hover").id)
        nd.qpos[0] += 2.0 * i
    start = np.array([nd.qpos[:3] for nd in natives])
    scene = build_swarm_scene(path, start)
    sd = mujoco.MjData(scene.model)
    rotors = RotorForces(
        params,
        scene.body_ids,
        scene.qpos_adr,
        scene.model.opt.timestep,
        thrust=np.array([nd.act for nd in natives]),
    )
    rng = np.random.default_rng(1)
    hover = params.hover_rotor_thrusts
    for step in range(250):  # 0.5 s of random, rapidly changing commands around hover
        if step % 5 == 0:
            cmd = hover * (1 + rng.normal(scale=0.1, size=(n, 4)))
        for i, nd in enumerate(natives):
            nd.ctrl[:] = cmd[i]
            mujoco.mj_step(native, nd)
        rotors.apply(sd, cmd)
        mujoco.mj_step(scene.model, sd)
    for i, nd in enumerate(natives):
        adr = scene.qpos_adr[i]
        assert np.linalg.norm(nd.qpos[:3] - start[i]) > 0.01  # it really moved (and tilted)
        assert abs(nd.qpos[3]) < 0.999
        np.testing.assert_allclose(sd.qpos[adr : adr + 7], nd.qpos[:7], atol=1e-12)
        np.testing.assert_allclose(rotors.thrust[i], nd.act, atol=1e-12)
