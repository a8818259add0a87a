"""Model lint for the vehicles in models/ (in the manner of MuJoCo Menagerie's tests)."""

import mujoco
import numpy as np
import pytest

from swarm_mj.common.paths import models_dir

VEHICLES = [
    models_dir() / "crazyflie" / "cf2.xml",
    models_dir() / "research_quad" / "research_quad.xml",
]
SCENES = [path.parent / "scene.xml" for path in VEHICLES]


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.parent.name)
def test_scene_steps_with_noisy_controls_without_warnings(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(1000):
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert np.all(data.warning.number == 0)
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.parametrize("path", VEHICLES, ids=lambda p: p.parent.name)
def test_hover_keyframe_thrust_is_m_g_and_holds(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    weight = model.body_subtreemass[1] * np.linalg.norm(model.opt.gravity)
    assert data.act.sum() == pytest.approx(weight, rel=1e-6)
    assert data.ctrl.sum() == pytest.approx(weight, rel=1e-6)
    start = data.qpos[:3].copy()
    for _ in range(int(2.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos[:3], start, atol=1e-6)


@pytest.mark.parametrize("path", VEHICLES, ids=lambda p: p.parent.name)
def test_rotor_conventions(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    rotors = [model.actuator(f"rotor{i}") for i in range(1, 5)]
    gear = np.array([r.gear for r in rotors])
    np.testing.assert_allclose(gear[:, :5], [[0, 0, 1, 0, 0]] * 4)  # thrust along body z
    spin = np.sign(gear[:, 5])
    assert spin.sum() == 0 and spin[0] == spin[2] and spin[1] == spin[3]  # diagonal pairs
    weight = model.body_subtreemass[1] * np.linalg.norm(model.opt.gravity)
    ratio = sum(r.ctrlrange[1] for r in rotors) / weight
    assert 1.8 < ratio < 2.5  # thrust-to-weight about 2
    assert all(r.dyntype[0] == mujoco.mjtDyn.mjDYN_FILTEREXACT for r in rotors)  # motor lag
