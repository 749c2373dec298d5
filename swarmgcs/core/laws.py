"""AETIPC control laws: impulse (§2.3.7), between-trigger with anti-windup (§2.3.8), terminal
precision (§2.3.9) and the composite law (§2.3.9, Eq. 50).

Arrays are ``(..., N, 3)`` vectors or ``(..., N)`` scalars, mission frame, SI units. ``e`` is the
position error ``p^d − p`` (m), ``ev`` the velocity error ``v^d − v`` (m/s).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import saturate
from swarmgcs.mission.schema import GainsConfig, ImpulseConfig, TerminalConfig

Array = NDArray[np.float64]

_TINY = 1e-12


def norm(x: Array) -> Array:
    """Euclidean norm over the last axis."""
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def impulse_law(e: Array, e_norm: Array, d_obs_m: Array, cfg: ImpulseConfig, a_max_mps2: float) -> Array:
    """Nonlinear impulse ``u = sat(k_base·γ·μ·ê, a_max)`` (§2.3.7, Eqs. 35–39).

    ``γ = clip(c_e‖e‖, 0.5, 1)``; ``μ = 1/(1 + c_o·exp(−d_obs/d_ref))`` (the spec's Choice of the
    lost sign: the impulse softens near obstacles). ``d_obs_m``: distance to the nearest
    obstacle surface, ``(..., N)`` (inf without obstacles).
    """
    gamma = np.minimum(np.maximum(cfg.c_e_per_m * e_norm, 0.5), 1.0)
    mu = 1.0 / (1.0 + cfg.c_o * np.exp(-np.maximum(d_obs_m, 0.0) / cfg.d_ref_m))
    direction = e / np.maximum(e_norm, _TINY)[..., None]
    return saturate((cfg.k_base * gamma * mu)[..., None] * direction, a_max_mps2)


def integral_update(integral: Array, e: Array, dt_s: float, i_max_ms: float) -> Array:
    """Anti-windup integral ``I ← sat(I + e·Δt, I_max)`` (§2.3.8, Eq. 41)."""
    return saturate(integral + e * dt_s, i_max_ms)


def integral_decay(v: Array, c_v: float) -> Array:
    """Velocity-dependent decay ``λ = 1/(1 + c_v‖v‖²)`` (§2.3.8, Eq. 42), ``(..., N)``."""
    return 1.0 / (1.0 + c_v * np.einsum("...i,...i->...", v, v))


def between_trigger_law(
    e: Array,
    ev: Array,
    integral_eff: Array,
    f_optical: Array | float,
    f_consensus: Array | float,
    g: GainsConfig,
) -> Array:
    """``u_nt = k_p·e + k_i·λI + k_d·(v^d − v) + k_f·F_optical + k_c·F_consensus`` (§2.3.8, Eq. 40).

    The article prints ``k_d(−v)``; damping the velocity *error* is the spec's Choice (pure
    damping makes a follower lag a moving leader by ``k_d‖v‖/k_p``). ``integral_eff`` is ``λ·I``.
    """
    return g.k_p * e + g.k_i * integral_eff + g.k_d * ev + g.k_f * f_optical + g.k_c * f_consensus


def terminal_law(e: Array, e_norm: Array, ev: Array, cfg: TerminalConfig) -> Array:
    """Terminal precision control (§2.3.9, Eqs. 46–49), as the spec restores it.

    ``u = k_t·e + k_b·(v^d − v)`` with ``k_t = k_t0 + k_t1/(‖e‖ + ε)`` and
    ``k_b = k_b0 + k_b1·exp(−‖e‖²/(2σ²))``. The terminal speed cap ``v_max,term = c_d‖e‖``
    (relative to the target) is enforced by extra damping on the excess relative speed:
    ``u += k_b·(v_cap − ‖v_rel‖)·v̂_rel`` when ``‖v_rel‖ > v_cap`` (v_rel = v − v^d = −ev).
    """
    k_t = cfg.k_t0 + cfg.k_t1 / (e_norm + cfg.epsilon_m)
    k_b = cfg.k_b0 + cfg.k_b1 * np.exp(-(e_norm**2) / (2.0 * cfg.sigma_m**2))
    u = k_t[..., None] * e + k_b[..., None] * ev
    rel_speed = norm(ev)
    cap = cfg.c_d_per_s * e_norm
    excess = np.maximum(rel_speed - cap, 0.0)
    # ev points against the relative velocity, so adding along ev brakes it.
    return u + (k_b * excess / np.maximum(rel_speed, _TINY))[..., None] * ev


def composite_law(
    fired: NDArray[np.bool_], e_norm: Array, u_impulse: Array, u_terminal: Array, u_between: Array, d_term_m: float
) -> Array:
    """Composite law (§2.3.9, Eq. 50): impulse if triggered, else terminal if ``‖e‖ < d_term``, else between-trigger."""
    u = np.where((e_norm < d_term_m)[..., None], u_terminal, u_between)
    return np.where(fired[..., None], u_impulse, u) if np.count_nonzero(fired) else u
