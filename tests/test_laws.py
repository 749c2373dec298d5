"""Impulse (§2.3.7), between-trigger and anti-windup (§2.3.8), terminal and composite (§2.3.9)."""

from dataclasses import replace

import numpy as np
from numpy.testing import assert_allclose

from swarmgcs.core.aetipc import AetipcParams, aetipc_step, controller_init
from swarmgcs.core.laws import (
    between_trigger_law,
    composite_law,
    impulse_law,
    integral_decay,
    integral_update,
    norm,
    terminal_law,
)


def test_impulse_gain_factors(mission):
    cfg = mission.impulse  # k_base 6.5, c_e 0.5, c_o 1, d_ref 3
    e = np.array([[3.0, 0.0, 0.0], [0.0, 0.4, 0.0]])
    d_obs = np.array([np.inf, 0.0])
    u = impulse_law(e, norm(e), d_obs, cfg, a_max_mps2=10.0)
    # 1) ‖e‖ = 3: γ = clip(1.5, .5, 1) = 1; far from obstacles μ = 1 → 6.5 along ê
    assert_allclose(u[0], [6.5, 0, 0])
    # 2) ‖e‖ = 0.4: γ = 0.5 (floor); at contact μ = 1/(1 + 1·e⁰) = ½ → 6.5·0.25
    assert_allclose(u[1], [0, 6.5 * 0.25, 0])


def test_impulse_saturates_at_a_max(mission):
    cfg = replace(mission.impulse, k_base=50.0)
    e = np.array([[0.0, 0.0, 5.0]])
    assert_allclose(impulse_law(e, norm(e), np.array([np.inf]), cfg, 10.0), [[0, 0, 10.0]])


def test_impulse_softens_near_obstacles(mission):
    e = np.array([[2.0, 0, 0]] * 3)
    u = impulse_law(e, norm(e), np.array([0.0, 3.0, 30.0]), mission.impulse, 10.0)
    assert u[0, 0] < u[1, 0] < u[2, 0]
    assert_allclose(u[1, 0], 6.5 / (1 + np.exp(-1)))


def test_anti_windup_integral_is_bounded_and_decays_with_speed():
    i = integral_update(np.array([[1.9, 0, 0]]), np.array([[10.0, 0, 0]]), 0.02, i_max_ms=2.0)
    assert_allclose(i, [[2.0, 0, 0]])  # 1.9 + 0.2 = 2.1 → saturated to I_max
    i = integral_update(np.array([[0.5, 0, 0]]), np.array([[1.0, 0, 0]]), 0.02, i_max_ms=2.0)
    assert_allclose(i, [[0.52, 0, 0]])
    assert_allclose(integral_decay(np.array([[0, 0, 0], [2.0, 0, 0]]), 0.5), [1.0, 1 / 3])


def test_between_trigger_law_sums_its_terms(mission):
    g = replace(mission.gains, k_p=2.0, k_d=1.5, k_c=0.3)  # Table 1's k_p, k_d; k_i .15, k_f .6
    e, ev, i = np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]), np.array([[0, 0, 2.0]])
    f_of, f_c = np.array([[1.0, 1.0, 0]]), np.array([[0, 0, 1.0]])
    u = between_trigger_law(e, ev, i, f_of, f_c, g)
    assert_allclose(u, [[2.0 + 0.6, 1.5 + 0.6, 0.15 * 2 + 0.3]])


def test_terminal_gains_rise_as_the_target_nears(mission):
    cfg = mission.terminal  # k_t0 2, k_t1 .1, k_b0 1.5, k_b1 .5, σ .3, c_d 2, ε .05
    e = np.array([[0.2, 0, 0]])
    u = terminal_law(e, norm(e), np.zeros((1, 3)), cfg)
    k_t = 2.0 + 0.1 / (0.2 + 0.05)
    assert_allclose(u, [[k_t * 0.2, 0, 0]])
    # damping k_b = 1.5 + 0.5·exp(−0.04/0.18), relative speed 0.3 ≤ cap 2·0.2 = 0.4: no extra brake
    ev = np.array([[-0.3, 0, 0]])
    u2 = terminal_law(e, norm(e), ev, cfg)
    k_b = 1.5 + 0.5 * np.exp(-0.04 / (2 * 0.09))
    assert_allclose(u2, [[k_t * 0.2 - k_b * 0.3, 0, 0]])


def test_terminal_speed_cap_adds_braking_beyond_c_d_e(mission):
    cfg = mission.terminal
    e = np.array([[0.1, 0, 0]])
    ev = np.array([[-1.0, 0, 0]])  # closing at 1 m/s with the cap at 2·0.1 = 0.2 m/s
    u = terminal_law(e, norm(e), ev, cfg)
    k_t = 2.0 + 0.1 / 0.15
    k_b = 1.5 + 0.5 * np.exp(-0.01 / 0.18)
    assert_allclose(u, [[k_t * 0.1 - k_b * 1.0 - k_b * 0.8, 0, 0]])


def test_composite_law_selects_by_trigger_then_distance():
    fired = np.array([True, False, False])
    e_norm = np.array([0.1, 0.1, 2.0])
    imp, term, nt = (np.full((3, 3), x) for x in (1.0, 2.0, 3.0))
    u = composite_law(fired, e_norm, imp, term, nt, d_term_m=0.3)
    assert_allclose(u[:, 0], [1.0, 2.0, 3.0])


def test_aetipc_step_matches_hand_composition_and_batches(mission):
    params = AetipcParams.from_mission(mission)
    rng = np.random.default_rng(9)
    e = rng.normal(0, 1, (2, 5, 3))
    ev = rng.normal(0, 1, (2, 5, 3))
    v = rng.normal(0, 2, (2, 5, 3))
    d_obs = rng.uniform(0, 10, (2, 5))
    state, out = aetipc_step(controller_init((2, 5), params), e, ev, v, d_obs, 1.0, 0.1, params)
    for b in range(2):
        s1, o1 = aetipc_step(controller_init((5,), params), e[b], ev[b], v[b], d_obs[b], 1.0, 0.1, params)
        assert_allclose(out.command_mps2[b], o1.command_mps2)
        assert out.fired[b].tolist() == o1.fired.tolist()
        assert_allclose(state.integral_ms[b], s1.integral_ms)
    assert (norm(out.command_mps2) <= mission.limits.a_max_mps2 + 1e-12).all()
    # first step: nothing fired before, so every vehicle above δ_base fires with the impulse
    big = norm(e) > out.threshold_m
    assert (out.fired == big).all()
