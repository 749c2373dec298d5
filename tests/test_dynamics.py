"""Point mass (§2.1): hand-worked steps and the saturation limits."""

import numpy as np
from numpy.testing import assert_allclose

from swarmgcs.core.dynamics import PlantModel, plant_init, plant_thrust, point_mass_step, saturate


def test_step_integrates_position_with_old_velocity_then_velocity():
    p = np.array([[1.0, 2.0, 3.0]])
    v = np.array([[1.0, 0.0, -1.0]])
    a = np.array([[0.0, 2.0, 0.0]])
    p1, v1 = point_mass_step(p, v, a, 0.1, v_max_mps=12.0, a_max_mps2=10.0)
    assert_allclose(p1, [[1.1, 2.0, 2.9]])  # p + v·Δt, with v(k)
    assert_allclose(v1, [[1.0, 0.2, -1.0]])  # v + a·Δt


def test_acceleration_saturates_to_a_max_keeping_direction():
    a = np.array([[30.0, 40.0, 0.0]])  # ‖a‖ = 50
    _, v1 = point_mass_step(np.zeros((1, 3)), np.zeros((1, 3)), a, 1.0, v_max_mps=100.0, a_max_mps2=10.0)
    assert_allclose(v1, [[6.0, 8.0, 0.0]])


def test_speed_limit_by_scalar_projection():
    v = np.array([[10.0, 0.0, 0.0], [0.0, 3.0, 4.0]])
    a = np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    _, v1 = point_mass_step(np.zeros((2, 3)), v, a, 1.0, v_max_mps=12.0, a_max_mps2=10.0)
    assert_allclose(v1[0], [12.0, 0.0, 0.0])  # 20 m/s projected back to 12 along the same line
    assert_allclose(v1[1], [0.0, 3.0, 4.0])  # under the limit: unchanged


def test_saturate_leaves_short_vectors_and_handles_zero_and_batches():
    u = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [[0.0, 20.0, 0.0], [3.0, 4.0, 0.0]]])
    out = saturate(u, 5.0)
    assert_allclose(out, [[[0, 0, 0], [1, 0, 0]], [[0, 5, 0], [3, 4, 0]]])


def test_lag_is_exact_first_order_and_zero_tau_passes_through():
    # the plant's first-order lag (lag_step's successor, issue 11): exact over a held step
    def thrust(tau_s):
        model = PlantModel("lag", tau_s=(tau_s, tau_s, tau_s))
        return plant_thrust(plant_init(np.zeros((1, 3)), np.zeros((1, 3)), model, 0.1), model, np.ones((1, 3)), 0.1)[1]

    assert_allclose(thrust(0.1), np.full((1, 3), 1 - np.exp(-1)))
    assert_allclose(thrust(0.0), np.ones((1, 3)))


def _brute(p, v, t0, t1, times, accels, delay, dt=1e-4):
    p, v = np.array(p, float), np.array(v, float)
    arrive = np.asarray(times) + delay
    t = t0
    while t < t1 - 1e-12:
        k = np.searchsorted(arrive, t + 1e-12, side="right") - 1
        a = accels[k] if k >= 0 else np.zeros(3)
        h = min(dt, t1 - t)
        p = p + v * h + 0.5 * a * h * h
        v = v + a * h
        t += h
    return p, v


def test_predict_held_integrates_the_setpoints_the_vehicle_holds_meanwhile():
    from swarmgcs.core.dynamics import predict_held

    times = np.array([0.0, 0.3, 0.55, 0.9])
    accels = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, -1.0], [3.0, 3.0, 3.0]])
    p0, v0 = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, -0.2])
    for t0, t1, delay in ((0.1, 0.8, 0.0), (0.2, 1.1, 0.15), (0.95, 1.3, 0.05), (-0.5, 0.2, 0.0)):
        got = predict_held(p0, v0, t0, t1, times, accels, delay, v_max_mps=100.0)
        ref = _brute(p0, v0, t0, t1, times, accels, delay)
        assert_allclose(got[0], ref[0], atol=1e-6)
        assert_allclose(got[1], ref[1], atol=1e-6)
    # nothing held yet: constant velocity; zero interval: unchanged
    got = predict_held(p0, v0, 0.0, 1.0, np.zeros(0), np.zeros((0, 3)), 0.0, 100.0)
    assert_allclose(got[0], p0 + v0)
    assert_allclose(predict_held(p0, v0, 2.0, 2.0, times, accels, 0.0, 100.0)[0], p0)
