"""§2.5.2 blending weights and the saturated blended command."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmgcs.core.blending import BlendingParams, avoidance_weight, blend, spatial_factor

B = BlendingParams()


def test_weights_sum_to_one_and_stay_in_bounds():
    rng = np.random.default_rng(0)
    d_o = np.concatenate([rng.uniform(-1, 40, 500), [0.0, np.inf]])
    d_w = np.concatenate([rng.uniform(-1, 20, 500), [np.inf, 0.0]])
    dens = rng.uniform(0, 3, d_o.size)
    gam = rng.uniform(0.5, 1.0, d_o.size)
    rf, ra = avoidance_weight(d_o, d_w, B, density=dens, gamma_spatial=gam)
    np.testing.assert_allclose(rf + ra, 1.0)
    assert np.all(ra >= B.rho_min) and np.all(ra <= 1.0)
    assert np.all(rf >= 0.0) and np.all(rf <= 1.0 - B.rho_min + 1e-15)


def test_weight_formula_and_monotone_in_proximity():
    d_o, d_w = np.array([4.0]), np.array([7.0])
    _, ra = avoidance_weight(d_o, d_w, B)
    phi = 1 - math.exp(-(B.lambda_obs_m2 / 16 + B.lambda_wall_m2 / 49))
    np.testing.assert_allclose(ra, [phi])
    _, ra_d = avoidance_weight(np.array([8.0, 5, 3, 2, 1.7]), np.full(5, np.inf), B)
    assert np.all(np.diff(ra_d) > 0)
    _, ra_w = avoidance_weight(np.full(5, np.inf), np.array([12.0, 8, 4, 2, 1]), B)
    assert np.all(np.diff(ra_w) > 0)


def test_open_space_floor_and_contact_ceiling():
    rf, ra = avoidance_weight(np.array([np.inf, 0.0, 1.0]), np.array([np.inf, 5.0, -0.1]), B)
    np.testing.assert_allclose(ra, [B.rho_min, 1.0, 1.0])
    np.testing.assert_allclose(rf, [1 - B.rho_min, 0.0, 0.0])


def test_density_rule_raises_avoidance_weight():
    _, plain = avoidance_weight(np.array([6.0]), np.array([np.inf]), B)
    _, dense = avoidance_weight(np.array([6.0]), np.array([np.inf]), B, density=2.0)
    np.testing.assert_allclose(dense, plain * (1 + B.c_density))


def test_spatial_factor_rule():
    np.testing.assert_allclose(spatial_factor(np.array([16.0, 24.0, 40.0]), 16.0), [0.75, 0.875, 1.0])
    rf, ra = avoidance_weight(np.array([np.inf]), np.array([np.inf]), B, gamma_spatial=0.75)
    np.testing.assert_allclose(rf, (1 - B.rho_min) * 0.75)
    np.testing.assert_allclose(ra, 1 - rf)


def test_blend_lets_avoidance_override_an_impulse_and_saturates():
    u_imp = np.array([[10.0, 0, 0]])  # an impulse toward a target behind an obstacle
    f_of = np.array([[-10.0, 3, 0]])
    rf, ra = avoidance_weight(np.array([1.7]), np.array([np.inf]), B)
    u = blend(u_imp, f_of, rf, ra, B.a_max_mps2)
    assert u[0, 0] < 0  # avoidance wins near d_safe
    far = blend(u_imp, f_of, *avoidance_weight(np.array([np.inf]), np.array([np.inf]), B), 10.0)
    assert far[0, 0] > 8.0
    big = blend(np.array([[30.0, 40, 0]]), np.zeros((1, 3)), np.array([1.0]), np.array([0.0]), 10.0)
    np.testing.assert_allclose(big, [[6.0, 8.0, 0.0]])


def test_blend_matches_loop():
    rng = np.random.default_rng(1)
    ut, fo = rng.normal(0, 8, (2, 5, 3))
    rf, ra = avoidance_weight(rng.uniform(1, 10, 5), rng.uniform(1, 10, 5), B)
    u = blend(ut, fo, rf, ra, 10.0)
    for i in range(5):
        x = rf[i] * ut[i] + ra[i] * fo[i]
        n = np.linalg.norm(x)
        np.testing.assert_allclose(u[i], x if n <= 10 else x * 10 / n, rtol=1e-12)


def test_params_validate():
    with pytest.raises(ValueError):
        BlendingParams(rho_min=1.5)
