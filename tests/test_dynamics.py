"""Point mass (§2.1): hand-worked steps and the saturation limits."""

import numpy as np
from numpy.testing import assert_allclose

from swarmgcs.core.dynamics import lag_step, point_mass_step, saturate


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
    a = lag_step(np.zeros(3), np.ones(3), dt_s=0.1, tau_s=0.1)
    assert_allclose(a, np.full(3, 1 - np.exp(-1)))
    assert_allclose(lag_step(np.zeros(3), np.ones(3), 0.1, 0.0), np.ones(3))
