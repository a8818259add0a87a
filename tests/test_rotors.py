"""The swarm's xfrc_applied rotor path reproduces the vehicle's own MuJoCo actuators."""

import mujoco
import numpy as np

from controllers.vehicle import vehicle_params
from swarm_mj.paths import vehicle_path
from swarm_mj.rotors import RotorForces, quat_to_mat
from swarm_mj.scene import build_swarm_scene


def test_quat_to_mat_matches_mujoco():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    want = np.empty((20, 9))
    for i in range(20):
        mujoco.mju_quat2Mat(want[i], q[i])
    np.testing.assert_allclose(quat_to_mat(q).reshape(20, 9), want, atol=1e-12)


def test_xfrc_rotor_path_matches_native_actuators():
    path = vehicle_path("crazyflie")
    native = mujoco.MjModel.from_xml_path(str(path))
    nd = mujoco.MjData(native)
    mujoco.mj_resetDataKeyframe(native, nd, native.key("hover").id)
    params = vehicle_params(native)

    start = nd.qpos[:3].copy()
    scene = build_swarm_scene(path, start[None])
    sd = mujoco.MjData(scene.model)
    rotors = RotorForces(
        params, scene.body_ids, scene.qpos_adr, scene.model.opt.timestep, thrust=nd.act[None].copy()
    )
    rng = np.random.default_rng(1)
    hover = params.hover_thrust / 4
    for step in range(250):  # 0.5 s of random, rapidly changing commands around hover
        if step % 5 == 0:
            cmd = hover + rng.normal(scale=0.003, size=4)
        nd.ctrl[:] = cmd
        mujoco.mj_step(native, nd)
        rotors.apply(sd, cmd[None])
        mujoco.mj_step(scene.model, sd)
    adr = scene.qpos_adr[0]
    assert np.linalg.norm(nd.qpos[:3] - start) > 0.01  # it really moved (and tilted)
    assert abs(nd.qpos[3]) < 0.999
    np.testing.assert_allclose(sd.qpos[adr : adr + 7], nd.qpos[:7], atol=1e-12)
    np.testing.assert_allclose(rotors.thrust[0], nd.act, atol=1e-12)
