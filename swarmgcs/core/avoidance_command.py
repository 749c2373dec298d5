"""One tick of perception → avoidance field → blending (article §2.4.1–2.4.4, §2.5.2–2.5.3).

The composition the simulator (and later the ground station) calls once per control tick. It is
pure: arrays and parameters in, an :class:`AvoidanceCommand` out. The relative geometry of every
vehicle to every target is computed once and shared by perception and the field, which is what
keeps the whole step near 100 µs for 5 vehicles × (4 others + 15 obstacles + wall).

Shapes: ``N`` vehicles, ``K`` obstacles, optional leading batch axes ``...``; mission frame, m,
m/s, m/s². The tunnel geometry comes in as arrays (``C(t*)``, ``R(t*)``, the look-ahead point).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.avoidance import AvoidanceField, AvoidanceParams, field_from_geometry
from swarmgcs.core.blending import BlendingParams, avoidance_weight, blend, spatial_factor
from swarmgcs.core.perception import (
    PerceptionParams,
    perceive_from_geometry,
    valid_mask,
)

Array = NDArray[np.float64]


def wall_points(p: Array, closest: Array, radius_m: Array) -> Array:
    """Nearest wall point ``C(t*) + R(t*)·(p − C(t*))^`` of each vehicle, ``(..., N, 3)`` m.

    The static target that stands for ``OF_env`` (§2.4.1, spec Choice). On the centreline the
    direction is undefined; +y (left) is used.
    """
    out = p - closest
    d = np.sqrt(np.einsum("...i,...i->...", out, out))
    on_axis = d < 1e-9
    if np.any(on_axis):
        out = np.where(on_axis[..., None], np.array([0.0, 1.0, 0.0]), out)
        d = np.where(on_axis, 1.0, d)
    return closest + out * (radius_m / d)[..., None]


@lru_cache(maxsize=64)
def _repel_mask(n: int, k: int) -> NDArray[np.bool_]:
    """``(n, n + k + 1)``: the targets that repel (R, T): the other vehicles and the obstacles, not
    a vehicle itself and not the wall (the last column); read-only."""
    mask = valid_mask(n, n + k + 1).copy()
    mask[:, -1] = False
    mask.flags.writeable = False
    return mask


def _fill_relative(rel: Array, dv: Array, p: Array, v: Array, obstacle_centres: Array) -> None:
    """Write ``p_j − p_i`` and ``c_j − p_i`` into ``rel`` (all but its wall column) and
    ``v_j − v_i``, ``−v_i`` into ``dv`` (the layout of :func:`gather_targets`). A batch of swarms
    writes them a coordinate at a time: the same subtractions, without a broadcast whose inner
    loop is the 3-vector (the slow one on ``(B, N, M, 3)``)."""
    n, k = p.shape[-2], obstacle_centres.shape[-2]
    if p.ndim == 2:
        rel[..., :n, :] = p[..., None, :, :] - p[..., :, None, :]
        rel[..., n : n + k, :] = obstacle_centres[..., None, :, :] - p[..., :, None, :]
        dv[..., :n, :] = v[..., None, :, :] - v[..., :, None, :]
        dv[..., n:, :] = -v[..., :, None, :]
        return
    for i in range(3):
        p_i, v_i = p[..., i], v[..., i]
        np.subtract(p_i[..., None, :], p_i[..., :, None], out=rel[..., :n, i])
        np.subtract(obstacle_centres[..., None, :, i], p_i[..., :, None], out=rel[..., n : n + k, i])
        np.subtract(v_i[..., None, :], v_i[..., :, None], out=dv[..., :n, i])
        np.negative(v_i[..., :, None], out=dv[..., n:, i])


class AvoidanceCommand(NamedTuple):
    """Result of :func:`avoidance_command`.

    ``u`` ``(..., N, 3)`` m/s²: the command to send, ``sat(ρ_form·u_track + ρ_avoid·F_OF, a_max)``;
    ``rho_form, rho_avoid`` ``(..., N)``; ``f_of`` ``(..., N, 3)`` m/s²; ``of`` ``(..., N, 3)``;
    ``field``: the §2.4.2–2.4.4 parts (broadcast ``field.r`` and ``field.t`` to the neighbours);
    ``d_obs_m`` ``(..., N)`` nearest-obstacle centre distance; ``density`` ``(..., N)`` §3.1.2 ρ(x).
    """

    u: Array
    rho_form: Array
    rho_avoid: Array
    f_of: Array
    of: Array
    field: AvoidanceField
    d_obs_m: Array
    density: Array


def avoidance_command(
    p: Array,
    v: Array,
    u_track: Array,
    obstacle_centres: Array,
    closest: Array,
    radius_m: Array,
    look_point: Array,
    r_nb: Array,
    t_nb: Array,
    adjacency: Array | float,
    progress: Array | float,
    formation_diameter_m: Array | float,
    perception: PerceptionParams,
    avoidance: AvoidanceParams,
    blending: BlendingParams,
    density_sigma_m: float = 5.0,
    wall_stretch: Array | None = None,
) -> AvoidanceCommand:
    """Perceive, build ``F_OF`` and blend it with the tracking command (§2.4.1–2.5.2).

    ``p, v, u_track``: ``(..., N, 3)`` (``u_track`` the composite tracking law without its optical
    term); ``obstacle_centres``: ``(K, 3)`` or ``(..., K, 3)``; ``closest``: ``C(t*)`` and
    ``look_point``: ``(..., N, 3)``; ``radius_m``: ``R(t*)`` ``(..., N)``; ``r_nb, t_nb``: the
    fields each vehicle last broadcast, ``(..., N, 3)``; ``adjacency``: ``(..., N, N)``, or a
    communication range in m (vehicles within it hear each other; from the distances computed
    here anyway);
    ``progress``: ``t/T_total``; ``formation_diameter_m``: for the §2.5.3 narrow-section factor
    ``γ_spatial`` with ``D_tunnel = 2R(t*)``; ``density_sigma_m``: σ of the §3.1.2 density (5 m);
    ``wall_stretch``: ``(..., N)`` ≥ 1, the factor the wall terms (``W``, its weight ``α_w``, the
    blend's ``λ_wall`` term) stretch each vehicle's wall distance by (None: 1, the article's).

    Targets that repel (``R``, ``T``) are the other vehicles and the obstacles; perception sees
    those and the nearest wall point. ``d_obs`` for ``f_env`` and ``ρ_avoid`` is the nearest
    obstacle (centre distance), not the nearest vehicle: the cross's own 6–8 m spacing would
    otherwise hold ``ρ_avoid`` near 0.3 all the way.
    """
    # Relative geometry to every target, built in place (the layout of gather_targets).
    n = p.shape[-2]
    k = obstacle_centres.shape[-2]
    batch = p.shape[:-2]
    from_axis = p - closest
    d_tunnel = np.sqrt(np.einsum("...i,...i->...", from_axis, from_axis))
    rel = np.empty(batch + (n, n + k + 1, 3))
    dv = np.empty(rel.shape)
    _fill_relative(rel, dv, p, v, obstacle_centres)
    # Nearest wall point minus p: (p − C)·(R/d_tunnel − 1); +y on the centreline (wall_points).
    on_axis = d_tunnel < 1e-9
    if np.count_nonzero(on_axis):
        wall = wall_points(p, closest, radius_m) - p
        if on_axis.ndim > 1:  # a batch of swarms: each takes the formula it takes alone
            off_axis = from_axis * (radius_m / np.where(on_axis, 1.0, d_tunnel) - 1.0)[..., None]
            wall = np.where(on_axis.any(axis=-1)[..., None, None], wall, off_axis)
        rel[..., -1, :] = wall
    else:
        rel[..., -1, :] = from_axis * (radius_m / d_tunnel - 1.0)[..., None]
    valid = valid_mask(n, n + k + 1)
    if batch:
        valid = np.broadcast_to(valid, batch + valid.shape)
    dist = np.sqrt(np.einsum("...i,...i->...", rel, rel))
    speed2 = np.einsum("...i,...i->...", v, v)
    speed = np.sqrt(speed2)
    perc = perceive_from_geometry(rel, dist, v, dv, valid, perception, speed)

    d_obs_all = dist[..., n : n + k]  # the obstacle columns (gather_targets layout)
    if k:
        d_obs = d_obs_all.min(axis=-1)
        density = np.exp(d_obs_all * d_obs_all * (-0.5 / density_sigma_m**2)).sum(axis=-1)
    else:
        d_obs = np.full(dist.shape[:-1], np.inf)
        density = np.zeros(dist.shape[:-1])

    if not isinstance(adjacency, np.ndarray):  # a range: who hears whom, from the distances
        adjacency = (dist[..., :n] <= adjacency).astype(float)
    mask = _repel_mask(n, k)  # R and T: vehicles and obstacles
    radius_m = np.asarray(radius_m)
    d_wall = radius_m - d_tunnel
    wall_ratio = None
    if wall_stretch is not None:  # issue 12: the wall felt from the slot (avoidance_loop.slot_wall_stretch)
        stretched = wall_stretch > 1.0
        d_wall = np.where(stretched, d_wall * wall_stretch, d_wall)
        ratio = np.minimum(d_tunnel / radius_m, 1.0)
        wall_ratio = np.where(stretched, np.clip(1.0 - d_wall / radius_m, 0.0, 1.0), ratio)
    fld = field_from_geometry(
        -rel,
        dist,
        p,
        v,
        mask,
        closest,
        radius_m,
        look_point,
        r_nb,
        t_nb,
        adjacency,
        d_obs,
        progress,
        avoidance,
        d_tunnel,
        speed2,
        speed,
        d_wall,
        wall_ratio,
        -dv,  # v_i − v_j: T turns the relative velocity (AvoidanceParams.rotation_velocity)
    )
    f_of = avoidance.k_of * perc.of + fld.f_avoid
    gamma = spatial_factor(2.0 * radius_m, formation_diameter_m)
    rho_form, rho_avoid = avoidance_weight(d_obs, d_wall, blending, density=density, gamma_spatial=gamma)
    u = blend(u_track, f_of, rho_form, rho_avoid, blending.a_max_mps2)
    return AvoidanceCommand(u, rho_form, rho_avoid, f_of, perc.of, fld, d_obs, density)
