"""Formation/avoidance blending (article §2.5.2) with the §2.5.3 tuning rules that apply here.

Pure numpy over ``(..., N)`` distances and ``(..., N, 3)`` commands (m, m/s²).

- ``φ = 1 − exp(−(λ_obs/d_obs² + λ_wall/d_wall²))`` (the operator between the two terms is lost;
  the spec chooses the sum), ``ρ_avoid = clip(φ, ρ_min, 1)``, ``ρ_form = 1 − ρ_avoid``.
- §2.5.3 rule 1 (density): ``φ ← φ·(1 + c_density·min(ρ(x), 1))`` — "raise the avoidance weight
  25–35 % where obstacles are dense", with the §3.1.2 density ``ρ(x)``.
- §2.5.3 rule 3 (narrow sections): ``ρ_form ← ρ_form·γ_spatial``,
  ``γ_spatial = min(1, 0.5 + 0.25·D_tunnel/D_formation)`` and ``ρ_avoid = 1 − ρ_form``, so the
  weights still sum to one. Rule 2 (curvature/width > 0.15) never fires in this tunnel
  (curvature ≲ 0.01 /m over a 30 m width) and is left out.
- The spec's **Choice**: ``u = sat(ρ_form·u_track + ρ_avoid·F_OF, a_max)``, with ``u_track`` the
  composite tracking law (impulse included) without its optical term, so avoidance can override
  an impulse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import saturate

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BlendingParams:
    """Parameters of §2.5.2–2.5.3; the article gives none of them."""

    # ρ_min: a floor keeps the wall and look-ahead fields alive in open tunnel; 5 % of F_OF
    # (≤ 0.5 m/s² with the default fields) biases formation tracking by well under 0.1 m.
    rho_min: float = 0.05
    # λ_obs: φ = 0.5 at d_obs = 2.5 m, 0.79 at d_safe = 1.7 m (centre distances); chosen on
    # training seeds (docs/decisions.md, "Perception and avoidance").
    lambda_obs_m2: float = 4.5
    # λ_wall: φ(d_wall = 7 m, a follower 8 m off-centre in the 15 m neck) ≈ 0.08; 0.5 at 2.4 m.
    lambda_wall_m2: float = 4.0
    c_density: float = 0.3  # §2.5.3: +25–35 % avoidance weight in dense regions
    a_max_mps2: float = 10.0  # Table 1

    def __post_init__(self) -> None:
        if not 0.0 <= self.rho_min <= 1.0:
            raise ValueError("rho_min must be in [0, 1]")
        if self.lambda_obs_m2 < 0 or self.lambda_wall_m2 < 0:
            raise ValueError("lambda_obs_m2 and lambda_wall_m2 must be >= 0")


def spatial_factor(tunnel_diameter_m: Array, formation_diameter_m: Array | float) -> Array:
    """§2.5.3 ``γ_spatial = min(1, 0.5 + 0.25·D_tunnel/D_formation)``, same shape as the input."""
    return np.minimum(1.0, 0.5 + 0.25 * np.asarray(tunnel_diameter_m) / formation_diameter_m)


def avoidance_weight(
    d_obs_m: Array,
    d_wall_m: Array,
    params: BlendingParams,
    density: Array | float = 0.0,
    gamma_spatial: Array | float = 1.0,
) -> tuple[Array, Array]:
    """Weights ``(ρ_form, ρ_avoid)`` of §2.5.2, each ``(..., N)``, summing to one.

    ``d_obs_m``: nearest-obstacle distance, ``d_wall_m``: wall distance, both ``(..., N)`` m
    (``inf`` for none; ``≤ 0`` means contact and gives ``ρ_avoid = 1``). ``density``: §3.1.2
    ``ρ(x)``; ``gamma_spatial``: :func:`spatial_factor` (1 leaves the weights alone).
    """
    # d ≤ 0 (contact) → a huge exponent → φ = 1; d = inf → 0. (np.maximum makes float arrays.)
    d_o = np.maximum(d_obs_m, 1e-9)
    d_w = np.maximum(d_wall_m, 1e-9)
    expo = params.lambda_obs_m2 / (d_o * d_o) + params.lambda_wall_m2 / (d_w * d_w)
    phi = 1.0 - np.exp(-expo)
    phi = phi * (1.0 + params.c_density * np.minimum(density, 1.0))
    rho_avoid = np.minimum(np.maximum(phi, params.rho_min), 1.0)  # np.clip, without its overhead
    rho_form = (1.0 - rho_avoid) * gamma_spatial
    return rho_form, 1.0 - rho_form


def blend(u_track: Array, f_of: Array, rho_form: Array, rho_avoid: Array, a_max_mps2: float) -> Array:
    """``u = sat(ρ_form·u_track + ρ_avoid·F_OF, a_max)`` (§2.5.2, spec Choice), ``(..., N, 3)`` m/s².

    ``u_track, f_of``: ``(..., N, 3)``; ``rho_form, rho_avoid``: ``(..., N)``.
    """
    return saturate(rho_form[..., None] * u_track + rho_avoid[..., None] * f_of, a_max_mps2)
