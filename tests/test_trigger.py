"""Adaptive trigger (§2.3.6): threshold law, progress blend, cooldown, non-Zeno bound (§2.3.10)."""

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from swarmgcs.core.trigger import (
    final_threshold,
    progress_factor,
    threshold_update,
    trigger_init,
    trigger_step,
)


@pytest.fixture()
def cfg(mission):
    return mission.trigger


def test_threshold_grows_by_alpha_inc_on_a_rising_trend(cfg):
    out = threshold_update(np.array([1.0, 2.9]), np.array([1.0, 1.0]), np.array([0.1, 0.1]), cfg)
    assert_allclose(out, [1.04, 3.0])  # ×(1 + 0.04), capped at δ_max = 3


def test_threshold_shrinks_with_error_weighted_rate(cfg):
    # δ(1 − α_dec·exp(−β‖e‖)) = 1·(1 − 0.25·e^{−1·0.4}) with β = 1 /m
    out = threshold_update(np.array([1.0, 0.16]), np.array([0.4, 0.0]), np.array([-0.1, 0.0]), cfg)
    assert_allclose(out, [1 - 0.25 * np.exp(-0.4), 0.15])  # second: floored at δ_min


def test_progress_blend(cfg):
    assert_allclose(progress_factor([0.0, 50.0, 200.0], 100.0, cfg), [0.0, 0.5, 1.0])
    # ξ = ½: (1 − ½)·δ + ½·δ_base·(1 − c_t·½) = 0.5·2 + 0.5·0.5·0.75
    assert_allclose(final_threshold(np.array(2.0), np.array(0.5), cfg), 1.0 + 0.1875)
    assert_allclose(final_threshold(np.array(2.0), np.array(0.0), cfg), 2.0)


def test_trigger_needs_error_above_threshold_and_cooldown(cfg):
    state = trigger_init((2,), cfg)
    # vehicle 0 above δ_base = 0.5, vehicle 1 below
    state, fired, thr = trigger_step(state, np.array([0.8, 0.3]), 0.0, 0.0, cfg)
    assert fired.tolist() == [True, False]
    assert_allclose(thr, [0.5, 0.5])
    # within T_cool = 0.6 s it cannot fire again, however large the error
    state, fired, _ = trigger_step(state, np.array([5.0, 5.0]), 0.5, 0.0, cfg)
    assert fired.tolist() == [False, True]
    state, fired, _ = trigger_step(state, np.array([9.0, 9.0]), 0.61, 0.0, cfg)
    assert fired.tolist() == [True, False]


def test_trend_uses_the_window_mean_including_now(cfg):
    c = replace(cfg, window=3, alpha_inc=0.1)
    state = trigger_init((1,), c, first_error_m=np.array([1.0]))
    # window [1, 1, 1.3]: mean 1.1 < 1.3 → rising → δ grows 10 %
    state, _, _ = trigger_step(state, np.array([1.3]), 0.0, 0.0, c)
    assert_allclose(state.delta_m, [0.55])
    assert_allclose(state.history_m, [[1.0, 1.0, 1.3]])


def test_non_zeno_inter_event_time_bounded_by_cooldown(cfg):
    """A persistent, growing error at 50 Hz: events are never closer than max(T_cool, δ_min/M_v)."""
    rng = np.random.default_rng(0)
    n, dt = 20, 0.02
    state = trigger_init((n,), cfg)
    last = np.full(n, -np.inf)
    gaps = []
    for k in range(3000):
        t = k * dt
        err = np.abs(rng.normal(2.0, 1.5, n)) + 0.01 * k
        state, fired, _ = trigger_step(state, err, t, 0.0, cfg)
        gaps.extend((t - last[fired])[np.isfinite(last[fired])])
        last[fired] = t
    assert len(gaps) > 1000  # it does fire, a lot
    assert min(gaps) > cfg.cooldown_s
    assert min(gaps) <= cfg.cooldown_s + dt + 1e-9  # and the bound is tight: one tick after the cooldown


def test_trigger_batches_like_a_loop(cfg):
    rng = np.random.default_rng(5)
    errs = rng.uniform(0, 2, (40, 3, 4))
    batch = trigger_init((3, 4), cfg)
    singles = [trigger_init((4,), cfg) for _ in range(3)]
    for k, e in enumerate(errs):
        batch, fb, tb = trigger_step(batch, e, k * 0.1, 0.2, cfg)
        for b in range(3):
            singles[b], fs, ts = trigger_step(singles[b], e[b], k * 0.1, 0.2, cfg)
            assert fb[b].tolist() == fs.tolist()
            assert_allclose(tb[b], ts)
