"""Sector optical-flow perception (article §2.4.1), vectorised over vehicles × targets.

Every function is pure numpy over ``(..., N, 3)`` vehicle arrays and ``(..., N, M, 3)``
per-vehicle target arrays (mission frame: x along the tunnel, y left, z up; m, m/s). A leading
batch axis ``...`` is allowed everywhere. No I/O, no clock, no globals.

Targets of vehicle ``i`` are the other vehicles, the obstacles (static) and the nearest wall point
(static, the spec's **Choice** for ``OF_env``); :func:`gather_targets` lays them out as one
``M = N + K + 1`` axis with a validity mask that removes ``i`` itself.

Readings taken where the article is silent (``docs/decisions.md``, *Perception and avoidance*):

- **Heading.** Sectors and the field of view are measured about the velocity. Below
  ``v_heading_min_mps`` the heading falls back to +x (along the tunnel), so a hovering vehicle
  still perceives deterministically; the horizontal sector yaw falls back to 0 when the horizontal
  speed is below the same threshold.
- **Sectors.** ``θ_rel = atan2(Δy, Δx) − ψ + π`` wrapped to ``[0, 2π)``, sector ``k`` (1-based)
  holds ``θ_k ≤ θ_rel < θ_{k+1}``, ``θ_k = 2π(k−1)/n_s``: sectors ``n_s/2`` and ``n_s/2 + 1``
  straddle straight ahead, 1 and ``n_s`` straddle straight behind (spec **Choice**).
- **Target weight.** ``w_ij = 1/(1 + (d/d_w)²)`` with ``d_w = 3.5`` m: the article calls it
  "inverse quadratic" and says it makes "a detection priority sphere of about 3.5 m".
- **Occlusion** applies once (``w ← w·(1 − γ_occ)``) however many closer targets hide ``j``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

#: Kinds on the target axis of :func:`gather_targets`.
KIND_VEHICLE, KIND_OBSTACLE, KIND_WALL = 0, 1, 2

# §2.4.1 prints the 8-sector weights by angular distance of the sector centre from straight ahead:
# forward (4,5) 0.18, side (3,6) 0.15, rear (1,8) 0.12; (2,7) unstated, 0.135 = midway (spec Choice).
_PROFILE_DEG = np.array([22.5, 67.5, 112.5, 157.5])
_PROFILE_W = np.array([0.18, 0.15, 0.135, 0.12])


@dataclass(frozen=True)
class PerceptionParams:
    """Parameters of §2.4.1. Lengths in m, angles in degrees."""

    r_blind_m: float = 3.0  # Table 1 (perception, blind zone)
    r_sense_m: float = 25.0  # Table 1 (perception, range)
    fov_deg: float = 270.0  # Table 1 (perception, FOV)
    n_sectors: int = 8  # Table 1, §2.4.1 (n_s = 8)
    # None → the §2.4.1 profile interpolated at the sector centres (exactly the article's at n_s = 8).
    sector_weights: tuple[float, ...] | None = None
    alpha_d_per_m: float = 0.35  # §2.4.1 (α_d = 0.35)
    w_ref_m: float = 3.5  # §2.4.1: "detection priority sphere extending approximately 3.5 m"
    # Unstated. cos 18°: a 1 m sphere at 3–6 m subtends 10–20°, so a closer target within ~18° of the
    # same bearing hides it; the weight of a hidden target drops to 5 %.
    gamma_occ: float = 0.95
    # Unstated. Below 0.1 m/s the velocity direction is noise (hover); fall back to +x.
    v_heading_min_mps: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 <= self.r_blind_m < self.r_sense_m:
            raise ValueError("need 0 <= r_blind_m < r_sense_m")
        if self.n_sectors < 1:
            raise ValueError("n_sectors must be >= 1")
        if self.sector_weights is not None and len(self.sector_weights) != self.n_sectors:
            raise ValueError("sector_weights needs one weight per sector")
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError("fov_deg must be in (0, 360]")

    @cached_property
    def cos_half_fov(self) -> float:
        """``cos(FOV/2)``, less a hair so a target exactly on the edge counts as inside."""
        return float(np.cos(np.radians(self.fov_deg) / 2.0) - 1e-12)


def sector_weights(n_sectors: int) -> Array:
    """β_k of §2.4.1 for ``n_sectors`` heading-relative sectors, shape ``(n_s,)``.

    At ``n_s = 8`` this is the article's ``[0.12, 0.135, 0.15, 0.18, 0.18, 0.15, 0.135, 0.12]``;
    other counts interpolate the same profile at each sector centre's angle from straight ahead.
    """
    width = 2.0 * np.pi / n_sectors
    centre = (np.arange(n_sectors) + 0.5) * width  # θ_rel of each centre; π is straight ahead
    off_deg = np.degrees(np.abs(centre - np.pi))
    return np.interp(off_deg, _PROFILE_DEG, _PROFILE_W)


@lru_cache(maxsize=64)
def _beta_cached(n_sectors: int, weights: tuple[float, ...] | None) -> Array:
    b = sector_weights(n_sectors) if weights is None else np.asarray(weights, dtype=float)
    b.flags.writeable = False
    return b


def _beta(params: PerceptionParams) -> Array:
    return _beta_cached(params.n_sectors, params.sector_weights)


def heading(v: Array, v_min_mps: float, speed: Array | None = None) -> tuple[Array, Array]:
    """Field-of-view axis and sector yaw of each vehicle (§2.4.1 with the zero-velocity Choice).

    ``v``: ``(..., N, 3)`` m/s. Returns ``(axis (..., N, 3) unit, yaw (..., N) rad)``: ``axis`` is
    ``v̂`` or +x below ``v_min_mps``; ``yaw`` is ``atan2(v_y, v_x)`` or 0 when the horizontal speed
    is below ``v_min_mps``. ``speed``: ``‖v‖`` if the caller has it.
    """
    if speed is None:
        speed = np.sqrt(np.einsum("...i,...i->...", v, v))
    slow = speed < v_min_mps
    if np.count_nonzero(slow):  # a cheaper any() on small masks
        axis = v / np.where(slow, 1.0, speed)[..., None]
        axis[slow] = (1.0, 0.0, 0.0)
    else:
        axis = v / speed[..., None]
    vx, vy = v[..., 0], v[..., 1]
    yaw = np.arctan2(vy, vx)
    hslow = vx * vx + vy * vy < v_min_mps * v_min_mps
    if np.count_nonzero(hslow):
        yaw = np.where(hslow, 0.0, yaw)
    return axis, yaw


def gather_targets(
    p: Array, v: Array, obstacle_centres: Array, wall_points: Array | None = None
) -> tuple[Array, Array, Mask, NDArray[np.int64]]:
    """Lay out every vehicle's targets on one axis (§2.4.1: other vehicles, obstacles, wall).

    ``p, v``: ``(..., N, 3)``; ``obstacle_centres``: ``(K, 3)`` or ``(..., K, 3)`` (static);
    ``wall_points``: ``(..., N, 3)`` nearest wall point of each vehicle, or None.
    Returns ``(tgt_p (..., N, M, 3), tgt_v (..., N, M, 3), valid (..., N, M) bool, kind (M,))``
    with ``M = N + K (+ 1)``; ``valid`` is False only for a vehicle's own entry.
    """
    n = p.shape[-2]
    batch = p.shape[:-2]
    k = obstacle_centres.shape[-2]
    m = n + k + (0 if wall_points is None else 1)
    tgt_p = np.empty(batch + (n, m, 3))
    tgt_p[..., :n, :] = p[..., None, :, :]
    tgt_p[..., n : n + k, :] = obstacle_centres[..., None, :, :]
    tgt_v = np.zeros(batch + (n, m, 3))
    tgt_v[..., :n, :] = v[..., None, :, :]
    kinds = np.full(m, KIND_OBSTACLE)
    kinds[:n] = KIND_VEHICLE
    if wall_points is not None:
        tgt_p[..., -1, :] = wall_points
        kinds[-1] = KIND_WALL
    valid = np.broadcast_to(valid_mask(n, m), batch + (n, m))
    return tgt_p, tgt_v, valid, kinds


@lru_cache(maxsize=64)
def valid_mask(n: int, m: int) -> NDArray[np.bool_]:
    """``(n, m)`` True except each vehicle's own entry (column ``i`` of row ``i``); read-only."""
    valid = np.ones((n, m), dtype=bool)
    valid[np.arange(n), np.arange(n)] = False
    valid.flags.writeable = False
    return valid


class Perception(NamedTuple):
    """What :func:`perceive` sees; every array keeps the leading ``(..., N)`` axes.

    ``rel`` ``(..., N, M, 3)`` m: ``p_j − p_i``; ``dist`` ``(..., N, M)`` m; ``visible``
    ``(..., N, M)`` bool: valid, inside the shell and the FOV; ``sector`` ``(..., N, M)`` int,
    0-based (the article's ``k − 1``); ``occluded`` ``(..., N, M)`` bool; ``weight``
    ``(..., N, M)``: ``w_ij`` after occlusion, 0 where not visible; ``flow`` ``(..., N, M, 3)``
    (1/(m·s)): ``w_ij·(v_j − v_i)·D_ij/d²`` per target (a property, from ``gain`` and ``dv``);
    ``of`` ``(..., N, 3)`` 1/(m·s): ``OF_i``.
    """

    rel: Array
    dist: Array
    visible: Mask
    sector: NDArray[np.intp]
    occluded: Mask
    weight: Array
    gain: Array  #: ``(..., N, M)`` 1/m²: ``w_ij·D_ij/d²``
    dv: Array  #: ``(..., N, M, 3)`` m/s: ``v_j − v_i``
    of: Array

    @property
    def flow(self) -> Array:
        """Per-target flow ``w_ij·(v_j − v_i)·D_ij/d²``, ``(..., N, M, 3)`` (computed on demand: the
        control loop needs only ``of``)."""
        return self.gain[..., None] * self.dv

    def sector_flow(self, n_sectors: int) -> Array:
        """``OF_i^k`` of §2.4.1 per sector, ``(..., N, n_s, 3)`` (unweighted by β_k)."""
        onehot = self.sector[..., None] == np.arange(n_sectors)
        return np.einsum("...mk,...mc->...kc", onehot.astype(float), self.flow)


def perceive(p: Array, v: Array, tgt_p: Array, tgt_v: Array, valid: Mask, params: PerceptionParams) -> Perception:
    """Sector optical flow of §2.4.1 for every vehicle against its targets.

    ``p, v``: ``(..., N, 3)`` m, m/s; ``tgt_p, tgt_v``: ``(..., N, M, 3)``; ``valid``:
    ``(..., N, M)`` bool (see :func:`gather_targets`). A target is perceived when
    ``r_blind < d ≤ r_sense`` and ``angle(p_j − p_i, axis_i) ≤ FOV/2``. Its sector comes from its
    horizontal bearing relative to the heading yaw; its flow is ``w_ij·(v_j − v_i)·D_ij/d²``,
    ``D_ij = exp(−α_d d)``, with ``w_ij`` cut by ``(1 − γ_occ)`` when a closer perceived target in
    the same sector lies within ``acos γ_occ`` of its bearing. ``OF_i = Σ_j β_{k(j)}·flow_ij``
    (the wall, when present among the targets, is the ``OF_env`` term).
    """
    rel = tgt_p - p[..., None, :]
    dist = np.sqrt(np.einsum("...i,...i->...", rel, rel))
    return perceive_from_geometry(rel, dist, v, tgt_v - v[..., None, :], valid, params)


def perceive_from_geometry(
    rel: Array,
    dist: Array,
    v: Array,
    dv: Array,
    valid: Mask,
    params: PerceptionParams,
    speed: Array | None = None,
) -> Perception:
    """:func:`perceive` from precomputed ``rel = p_j − p_i``, ``dist = ‖rel‖``, ``dv = v_j − v_i``
    (and ``speed = ‖v‖``)."""
    inv_d = 1.0 / np.maximum(dist, 1e-9)
    axis, yaw = heading(v, params.v_heading_min_mps, speed)
    cos_fov = params.cos_half_fov
    cos_axis = np.einsum("...mi,...i->...m", rel, axis)
    visible = valid & (dist > params.r_blind_m) & (dist <= params.r_sense_m)
    visible &= cos_axis >= cos_fov * dist

    sector = _sectors(np.arctan2(rel[..., 1], rel[..., 0]), yaw, params.n_sectors)

    # Occlusion: j is hidden when a closer target l, visible and in j's sector, lies within
    # acos γ_occ of its bearing. Zeroing the unit vectors of invisible targets makes their cosines
    # 0 < γ_occ, so they neither hide nor are hidden.
    if rel.ndim > 3:  # a batch of swarms: only the pairs in one sector (the same booleans)
        occluded = _occluded_pairs(rel, inv_d, visible, sector, dist, params)
    else:
        unit = rel * (inv_d * visible)[..., None]
        occluded = _occluded((unit @ np.swapaxes(unit, -1, -2)) > params.gamma_occ, sector, dist)

    w = visible / (1.0 + (dist * (1.0 / params.w_ref_m)) ** 2)
    w *= 1.0 - params.gamma_occ * occluded
    gain = w * np.exp(-params.alpha_d_per_m * dist) * inv_d * inv_d
    of = np.einsum("...m,...mi->...i", _beta(params)[sector] * gain, dv)
    return Perception(rel, dist, visible, sector, occluded, w, gain, dv, of)


# A quotient within this many sectors of a sector edge takes the exact wrap and floor division
# (float ``%`` and ``//``); elsewhere the product's rounding (a few ulp of at most ~12 sectors,
# ~1e-15) cannot move it across an edge.
_EDGE_SECTORS = 1e-9


def _sectors(theta: Array, yaw: Array, n_s: int) -> NDArray[np.int64]:
    """Sector of each target, ``min((θ − ψ + π) mod 2π // (2π/n_s), n_s − 1)`` to the bit.

    ``θ − ψ + π`` lies in ``[−π, 3π]`` (two ``atan2``'s); away from an edge the sector is the
    floor of its product with ``n_s/2π``, wrapped by integer ``mod n_s``; within
    :data:`_EDGE_SECTORS` of one it is the float ``%`` and ``//`` the formula names (the slow
    ufuncs, so only there)."""
    th = theta - yaw[..., None]
    th += np.pi
    q = th * (n_s / (2.0 * np.pi))
    floor = np.floor(q)
    frac = q - floor
    edge = (frac < _EDGE_SECTORS) | (frac > 1.0 - _EDGE_SECTORS)
    sector = floor.astype(np.int64)
    sector %= n_s
    if np.count_nonzero(edge):
        exact = th[edge]
        exact %= 2.0 * np.pi
        sector[edge] = np.minimum(exact // (2.0 * np.pi / n_s), n_s - 1)
    return sector


def _occluded(close: Mask, sector: NDArray[np.int64], dist: Array) -> Mask:
    """``(..., N, M)``: whether some target ``l`` with ``close[..., j, l]`` (within acos γ_occ of
    ``j``'s bearing, both visible) is in ``j``'s sector and nearer. ``close`` is sparse (a
    target's own entry and a few neighbours), so the two tests run on its True entries only."""
    m = close.shape[-1]
    flat = np.flatnonzero(close)
    row = flat // m  # the entry j, flat over (..., N, M)
    other = row - row % m + flat % m  # the entry l of the same vehicle
    s, d = sector.reshape(-1), dist.reshape(-1)
    hides = (s[row] == s[other]) & (d[other] < d[row])
    occluded = np.zeros(dist.shape, dtype=bool)
    occluded.reshape(-1)[row[hides]] = True
    return occluded


# A pair whose cosine, summed in another order than BLAS's (a few ulp of 1 apart, ~1e-15), lies
# this near γ_occ takes BLAS's own (the single swarm's product); elsewhere the order cannot
# move it across γ_occ.
_EDGE_COS = 1e-12


def _occluded_pairs(
    rel: Array, inv_d: Array, visible: Mask, sector: NDArray[np.int64], dist: Array, params: PerceptionParams
) -> Mask:
    """:func:`_occluded` of the unit-vector product, for a batch ``(..., N, M, ·)``, from the pairs
    that can hide at all: both visible, in one vehicle's one sector, the hider nearer. Each
    cosine is ``u_j·u_l`` written out; within :data:`_EDGE_COS` of ``γ_occ`` it is taken from
    ``unit @ unitᵀ`` of that swarm, the matmul (BLAS) the swarm computes alone."""
    m, n_s = dist.shape[-1], params.n_sectors
    flat = np.flatnonzero(visible)
    key = (flat // m) * n_s + sector.reshape(-1)[flat]
    order = np.argsort(key, kind="stable")
    entry, key = flat[order], key[order]  # visible targets, grouped by vehicle and sector
    first = np.empty(len(key), dtype=bool)
    first[:1] = True
    np.not_equal(key[1:], key[:-1], out=first[1:])
    start = np.flatnonzero(first)
    group = np.cumsum(first) - 1
    size = np.diff(np.append(start, len(key)))[group]  # each entry's group size
    hid = np.repeat(np.arange(len(entry)), size)  # every ordered pair of a group
    by = np.arange(len(hid)) - np.repeat(np.cumsum(size) - size - start[group], size)
    d = dist.reshape(-1)[entry]
    nearer = d[by] < d[hid]
    hid, by = hid[nearer], by[nearer]
    unit = rel.reshape(-1, 3)[entry] * inv_d.reshape(-1)[entry][:, None]
    a, b = unit[hid], unit[by]
    cos = a[:, 0] * b[:, 0]
    cos += a[:, 1] * b[:, 1]
    cos += a[:, 2] * b[:, 2]
    hides = cos > params.gamma_occ
    for x in np.flatnonzero(np.abs(cos - params.gamma_occ) < _EDGE_COS).tolist():
        hides[x] = _blas_cos(rel, inv_d, visible, int(entry[hid[x]]), int(entry[by[x]])) > params.gamma_occ
    occluded = np.zeros(dist.shape, dtype=bool)
    occluded.reshape(-1)[entry[hid[hides]]] = True
    return occluded


def _blas_cos(rel: Array, inv_d: Array, visible: Mask, hidden: int, hider: int) -> float:
    """The cosine of two targets (flat entries of ``(..., N, M)``, one vehicle's) as the swarm's
    own ``unit @ unitᵀ`` gives it: the product of its ``(N, M, 3)`` unit vectors."""
    n, m = rel.shape[-3], rel.shape[-2]
    swarm, rest = divmod(hidden, n * m)
    i, col = divmod(rest, m)
    rel_s, inv_s = rel.reshape((-1, n, m, 3))[swarm], inv_d.reshape((-1, n, m))[swarm]
    unit = rel_s * (inv_s * visible.reshape((-1, n, m))[swarm])[..., None]
    return float((unit @ np.swapaxes(unit, -1, -2))[i, col, hider % m])


def optical_flow(p: Array, v: Array, tgt_p: Array, tgt_v: Array, valid: Mask, params: PerceptionParams) -> Array:
    """``OF_i`` of §2.4.1, ``(..., N, 3)`` in 1/(m·s) (see :func:`perceive`)."""
    return perceive(p, v, tgt_p, tgt_v, valid, params).of
