"""The APF-A* baseline's composite force (article §3.1.3, spec `AETIPC.md` §3.1.3; issue 13
part 1), vectorised over ``(..., N, 3)``, a batch of swarms alike.

    a = w_path·F_path + w_apf·F_apf + w_damp·F_damp
    F_apf = F_att + F_rep,obs + F_rep,uav + β_i·F_follow + F_tunnel

with ``F_path`` the unit vector to the next waypoint of the smoothed A* path, ``F_att`` the
unit vector to the goal, ``F_rep,obs = Σ k·(1/d − 1/d0)²·(p − c_j)^`` over obstacles whose
surface is within ``d0``, ``F_rep,uav`` the same between vehicles, ``F_follow`` the unit vector
to the leader (followers only: β = 1, the leader's β = 0), ``F_tunnel = k·(d_tunnel/R)²·(C(t*) −
p)^`` and ``F_damp = −v``. The weights balance with the local obstacle density ρ ∈ [0, 1]:
``w_path = 1.5·(1 − 0.5ρ)``, ``w_apf = 2.5·(1 + 0.5ρ)``.

**Choice** (the spec asks to say which): ``F_tunnel`` uses ``d_tunnel/R``, the distance from the
centreline over the radius, not the printed ``d_wall/R``: as printed the pull to the centreline
would be strongest on the centreline and vanish at the wall, the opposite of a wall force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ApfParams:
    """Table 1's APF-A* column (spec §3.1.3)."""

    k_att: float = 1.0  # Source: Table 1
    k_rep_obs: float = 15.0  # Source: Table 1
    d0_obs_m: float = 10.0  # Source: Table 1, d0 obstacle
    k_rep_uav: float = 10.0  # Source: Table 1
    d0_uav_m: float = 15.0  # Source: Table 1, d0 vehicle (the text says 5 m)
    k_follow: float = 2.0  # Source: Table 1
    k_tunnel: float = 12.0  # Source: Table 1
    w_path: float = 1.5  # Source: §3.1.3 / Table 1
    w_apf: float = 2.5  # Source: §3.1.3 / Table 1
    w_damp: float = 0.6  # Source: §3.1.3


def _unit(x: Array) -> Array:
    """``x/‖x‖`` over the last axis, 0 where ``‖x‖ ≤ 1e-12``."""
    n = np.sqrt(np.einsum("...i,...i->...", x, x))[..., None]
    return np.where(n > 1e-12, x / np.where(n > 1e-12, n, 1.0), 0.0)


def _repulsion(d: Array, away: Array, length: Array, k: float, d0: float) -> Array:
    """``Σ_j k·(1/d − 1/d0)²·away_j^`` over the last-but-one axis, for ``0 < d < d0``;
    ``length`` is ``‖away_j‖`` (0 where ``away_j`` is: no direction, no force)."""
    near = (d > 1e-9) & (d < d0) & (length > 1e-12)
    mag = np.where(near, k * (1.0 / np.where(near, d, 1.0) - 1.0 / d0) ** 2 / np.where(near, length, 1.0), 0.0)
    return np.einsum("...j,...ji->...i", mag, away)


def apf_forces(
    p_m: ArrayLike,
    goal_m: ArrayLike,
    obstacle_centres_m: ArrayLike,
    obstacle_radii_m: ArrayLike,
    centreline_m: ArrayLike,
    d_tunnel_m: ArrayLike,
    radius_m: ArrayLike,
    leader_index: int,
    params: ApfParams,
) -> dict[str, Array]:
    """Each term of ``F_apf`` for positions ``p_m`` ``(..., N, 3)``: ``att``, ``rep_obs``,
    ``rep_uav``, ``follow`` (zero for the leader) and ``tunnel``, each ``(..., N, 3)``.

    ``goal_m`` ``(..., N, 3)`` or ``(3,)``; obstacles ``(M, 3)`` and ``(M,)``, or each swarm's of a
    batch ``(..., M, 3)`` and ``(..., M)``; ``centreline_m`` the
    closest centreline point ``C(t*)`` ``(..., N, 3)``, ``d_tunnel_m`` and ``radius_m`` ``(..., N)``.
    """
    p = np.asarray(p_m, dtype=float)
    n = p.shape[-2]
    att = params.k_att * _unit(np.asarray(goal_m, dtype=float) - p)
    c = np.asarray(obstacle_centres_m, dtype=float)
    c = c.reshape(-1, 3) if c.ndim < 2 else c
    diff_obs = p[..., :, None, :] - c[..., None, :, :]  # (..., N, M, 3)
    centre_obs = np.sqrt(np.einsum("...i,...i->...", diff_obs, diff_obs))
    d_obs = centre_obs - np.asarray(obstacle_radii_m, dtype=float)[..., None, :]
    rep_obs = _repulsion(d_obs, diff_obs, centre_obs, params.k_rep_obs, params.d0_obs_m)
    diff_uav = p[..., :, None, :] - p[..., None, :, :]  # (..., N, N, 3): i from j
    length_uav = np.sqrt(np.einsum("...i,...i->...", diff_uav, diff_uav))
    d_uav = np.where(np.eye(n, dtype=bool), np.inf, length_uav)
    rep_uav = _repulsion(d_uav, diff_uav, length_uav, params.k_rep_uav, params.d0_uav_m)
    beta = np.ones(n)
    beta[leader_index] = 0.0
    follow = beta[:, None] * params.k_follow * _unit(p[..., leader_index : leader_index + 1, :] - p)
    ratio = np.asarray(d_tunnel_m, dtype=float) / np.asarray(radius_m, dtype=float)
    tunnel = params.k_tunnel * (ratio**2)[..., None] * _unit(np.asarray(centreline_m, dtype=float) - p)
    return {"att": att, "rep_obs": rep_obs, "rep_uav": rep_uav, "follow": follow, "tunnel": tunnel}


def apf_acceleration(
    forces: dict[str, Array], p_m: ArrayLike, v_mps: ArrayLike, waypoint_m: ArrayLike, rho: ArrayLike, params: ApfParams
) -> Array:
    """The composite command ``w_path·F_path + w_apf·F_apf + w_damp·F_damp`` (m/s², before any
    limit), with ``F_path`` toward ``waypoint_m`` and the weights balanced by ``rho`` ``(..., N)``."""
    p = np.asarray(p_m, dtype=float)
    r = np.clip(np.asarray(rho, dtype=float), 0.0, 1.0)[..., None]
    f_path = _unit(np.asarray(waypoint_m, dtype=float) - p)
    f_apf = sum(forces.values())
    w_path = params.w_path * (1.0 - 0.5 * r)
    w_apf = params.w_apf * (1.0 + 0.5 * r)
    return np.asarray(w_path * f_path + w_apf * f_apf - params.w_damp * np.asarray(v_mps, dtype=float), dtype=float)
