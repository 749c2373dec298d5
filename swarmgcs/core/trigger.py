"""Adaptive event trigger (article §2.3.6, non-Zeno bound §2.3.10).

Per vehicle the trigger keeps a threshold ``δ_i``, the last ``W`` error norms and the time of its
last firing. All arrays have a leading ``(..., N)`` shape; time in seconds, distances in metres.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.mission.schema import TriggerConfig

Array = NDArray[np.float64]


class TriggerState(NamedTuple):
    """Trigger memory for ``(..., N)`` vehicles."""

    delta_m: Array  #: adaptive threshold δ_i, ``(..., N)``
    history_m: Array  #: last W error norms, oldest first, ``(..., N, W)``
    t_last_s: Array  #: time of the last firing (−inf before the first), ``(..., N)``


def trigger_init(shape: tuple[int, ...], cfg: TriggerConfig, first_error_m: Array | None = None) -> TriggerState:
    """Initial state: ``δ_i = δ_base``, the window filled with the first error (zero trend)."""
    fill = np.zeros(shape) if first_error_m is None else np.asarray(first_error_m, float)
    return TriggerState(
        np.full(shape, cfg.delta_base_m),
        np.repeat(fill[..., None], cfg.window, axis=-1),
        np.full(shape, -np.inf),
    )


def progress_factor(t_s: float | Array, t_total_s: float, cfg: TriggerConfig) -> Array | float:
    """Mission-progress factor ``ξ(t) = min(1, c_g·t/T_total)`` (§2.3.6)."""
    if isinstance(t_s, float):  # one clock: float arithmetic (NaN propagates as in numpy)
        return min(cfg.c_g * t_s / t_total_s, 1.0)
    return np.minimum(1.0, cfg.c_g * np.asarray(t_s, float) / t_total_s)


def threshold_update(delta_m: Array, err_m: Array, trend_m: Array, cfg: TriggerConfig) -> Array:
    """One step of the threshold law (§2.3.6, Eq. 32).

    ``δ ← min(δ_max, δ(1 + α_inc))`` when the trend ``η > 0``, else
    ``δ ← max(δ_min, δ(1 − α_dec·exp(−β‖e‖)))`` (the spec's Choice for the lost exponent sign).
    """
    grow = np.minimum(cfg.delta_max_m, delta_m * (1.0 + cfg.alpha_inc))
    shrink = np.maximum(cfg.delta_min_m, delta_m * (1.0 - cfg.alpha_dec * np.exp(-cfg.beta_per_m * err_m)))
    return np.where(trend_m > 0.0, grow, shrink)


def final_threshold(delta_m: Array, xi: Array | float, cfg: TriggerConfig) -> Array:
    """Progress blend ``δ^final = (1 − ξ)·δ + ξ·δ_base·(1 − c_t·ξ)`` (§2.3.6, Eq. 34)."""
    return (1.0 - xi) * delta_m + xi * cfg.delta_base_m * (1.0 - cfg.c_t * xi)


def trigger_step(
    state: TriggerState, err_m: Array, t_s: float, xi: Array | float, cfg: TriggerConfig
) -> tuple[TriggerState, NDArray[np.bool_], Array]:
    """Advance the trigger one control step (§2.3.6).

    ``err_m``: error norms ``‖e_i‖`` ``(..., N)``. The trend is ``η = ‖e‖ − ē`` with ``ē`` the mean
    of the last ``W`` norms including this one. The trigger fires when ``‖e_i‖ > δ_i^final`` and
    ``t − t_last > T_cool``; the cooldown alone bounds inter-event times from below (§2.3.10).
    Returns ``(new_state, fired (..., N) bool, δ^final (..., N))``; the comparison uses the
    threshold in force at this step, then the threshold is updated for the next.
    """
    history = np.concatenate([state.history_m[..., 1:], err_m[..., None]], axis=-1)
    trend = err_m - history.sum(axis=-1) * (1.0 / cfg.window)
    xi = float(xi) if isinstance(xi, float) else np.asarray(xi, float)  # np.float64 too: scalars
    delta_final = final_threshold(state.delta_m, xi, cfg)
    fired = (err_m > delta_final) & ((t_s - state.t_last_s) > cfg.cooldown_s)
    t_last = np.where(fired, t_s, state.t_last_s) if np.count_nonzero(fired) else state.t_last_s
    delta = threshold_update(state.delta_m, err_m, trend, cfg)
    return TriggerState(delta, history, t_last), fired, delta_final
