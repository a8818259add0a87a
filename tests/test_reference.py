"""The reference generator between planner waypoints."""

import numpy as np

from controllers.reference import ReferenceGenerator


def test_segments_hit_waypoints_and_stay_continuous():
    rng = np.random.default_rng(0)
    ref = ReferenceGenerator(np.zeros((3, 3)), period=0.1)
    last_p, last_v = ref.sample(0.0)[:2]
    for _ in range(20):
        w = ref.p1 + rng.normal(scale=0.05, size=(3, 3))
        ref.new_waypoint(w)
        p, v, _ = ref.sample(0.0)
        np.testing.assert_allclose(p, last_p, atol=1e-12)  # C0 across periods
        np.testing.assert_allclose(v, last_v, atol=1e-12)  # C1 across periods
        last_p, last_v, _ = ref.sample(0.1)
        np.testing.assert_allclose(last_p, w, atol=1e-12)


def test_velocity_is_the_derivative_of_position():
    ref = ReferenceGenerator(np.zeros((1, 3)), period=0.1)
    ref.new_waypoint(np.array([[0.1, 0.0, 0.0]]))
    ref.new_waypoint(np.array([[0.15, 0.05, 0.0]]))
    h = 1e-6
    for t in (0.02, 0.05, 0.08):
        p_plus, p_minus = ref.sample(t + h)[0], ref.sample(t - h)[0]
        v, a = ref.sample(t)[1:]
        np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v, atol=1e-6)
        v_plus, v_minus = ref.sample(t + h)[1], ref.sample(t - h)[1]
        np.testing.assert_allclose((v_plus - v_minus) / (2 * h), a, atol=1e-4)


def test_arrival_speed_is_bounded():
    ref = ReferenceGenerator(np.zeros((2, 3)), period=0.1, max_speed=1.0)
    ref.new_waypoint(np.array([[1.0, 0, 0], [0.05, 0, 0]]))
    assert np.linalg.norm(ref.v1, axis=1).max() <= 1.0 + 1e-12
    np.testing.assert_allclose(ref.v1[1], [0.5, 0, 0])
