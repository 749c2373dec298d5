"""Formations that fit the bore (issue 12 part 3): the largest scale, and the spread along the axis.

The article's elastic factor ``σ = σ_base·min(1, R/r_ref)`` (§2.5.1) scales the formation with
the radius ratio only: a 5 × 5 grid at 5 m spacing does not fit a 9 m bore by that rule. Here:

* **Scale.** The slots' cross-section extent ``ρ_max = max_j ‖(left_j, up_j)‖·spacing`` must fit
  the free radius ``r_free = R − r_uav − δ − clearance``, so ``σ ≤ σ_fit = r_free/ρ_max``. The
  free radius is taken over the stretch the formation occupies and the one it is about to enter
  (from the longest possible tail behind the leader to a look-ahead in front of it), and tapered:
  it changes by at most ``taper`` m per metre the leader flies, so slots move smoothly.
* **Spread.** Where ``σ`` leaves two vehicles closer than the minimum separation ``d_min``, slots
  move along the tunnel axis: each slot has a rank (its place in a column, the leader's its own),
  and slot ``j`` moves ``−(rank_j − rank_leader)·h`` forward, with ``h`` the least that keeps
  every pair apart, ``h ≥ √(d_min² − σ²‖Δb_jk‖²)/|Δrank_jk|`` (``Δb`` the pair's standard offset
  in metres). As the bore narrows the formation shears into a staircase, then a column ``d_min``
  apart at σ → 0; as it widens it recovers, by the same function. Ranks are ordered by the
  standard forward offset, so the axial spread only adds to the forward gap and the bound holds
  with it. ``h`` is tapered too (the column's tail moves at most ``taper`` m per metre).

Both are tabulated once per flight along the tunnel (:meth:`FitPlan.build`); a tick looks up the
leader's station (:func:`fit_at`). Pure: no clock, no I/O, no memory across ticks (the shape is a
function of the leader's station, so the blend between shapes needs none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmgcs.mission.schema import FormationConfig, LimitsConfig
from swarmgcs.world.tunnel import TunnelGeometry

Array = NDArray[np.float64]

#: Stations of the fit table along the tunnel: 801 (0.12 m apart over the article's 92 m, 0.4 m
#: over 300 m). The envelopes are (K, K) once per flight: 0.6 M entries.
_TABLE_SAMPLES = 801


def cross_section_extent_m(slots: Array, spacing_m: float) -> float:
    """``ρ_max``: the farthest slot from the leader in the cross-section (left, up), m."""
    if not len(slots):
        return 0.0
    return float(np.sqrt((slots[:, 1] ** 2 + slots[:, 2] ** 2).max()) * spacing_m)


def fit_scale(slots: Array, spacing_m: float, free_radius_m: Array | float) -> Array:
    """``σ_fit = max(r_free, 0)/ρ_max`` for free radii ``(...)`` m (inf when every slot is on the axis)."""
    extent = cross_section_extent_m(slots, spacing_m)
    free = np.maximum(np.asarray(free_radius_m, float), 0.0)
    if extent <= 0.0:
        return np.full(free.shape, np.inf)
    return free / extent


def free_radius_m(radius_m: Array | float, limits: LimitsConfig, cfg: FormationConfig) -> Array:
    """``r_free = R − r_uav − δ − clearance`` (m): how far from the axis a slot may lie."""
    return np.asarray(radius_m, float) - limits.uav_radius_m - limits.safety_margin_m - cfg.fit_clearance_m


def spread_ranks(slots: Array, leader: int) -> Array:
    """Each slot's place in the column the formation becomes ``(N,)`` (0 first).

    By standard forward offset, front first; among equal ones each next slot is the farthest from
    the one before (lowest index on ties), starting at the leader where it is one of them, so
    neighbours in the column are far apart in the cross-section and the spread needed is small.
    """
    n = len(slots)
    fwd = np.round(slots[:, 0], 9)
    order: list[int] = []
    for key in sorted(set(fwd.tolist()), reverse=True):
        group = [i for i in range(n) if fwd[i] == key]
        seq = [leader if leader in group else group[0]]
        group.remove(seq[0])
        while group:
            last = slots[seq[-1]]
            nxt = max(group, key=lambda i: (float(np.linalg.norm(slots[i] - last)), -i))
            seq.append(nxt)
            group.remove(nxt)
        order += seq
    ranks = np.empty(n)
    ranks[order] = np.arange(n, dtype=float)
    return ranks


def spread_needed_m(sigma: Array | float, slots: Array, spacing_m: float, ranks: Array, d_min_m: float) -> Array:
    """The least axial spacing ``h`` between consecutive ranks that keeps every pair ``d_min_m``
    apart at scale ``sigma`` ``(...)``: ``max_jk √(max(0, d² − σ²‖Δb_jk‖²))/|Δrank_jk|``, m."""
    sigma = np.asarray(sigma, float)
    n = len(slots)
    if n < 2:
        return np.zeros(sigma.shape)
    j, k = np.triu_indices(n, 1)
    base = slots * spacing_m
    db2 = np.einsum("pi,pi->p", base[j] - base[k], base[j] - base[k])  # (P,)
    dr = np.abs(ranks[j] - ranks[k])  # (P,) >= 1: ranks are distinct
    need2 = d_min_m**2 - sigma[..., None] ** 2 * db2
    return (np.sqrt(np.maximum(need2, 0.0)) / dr).max(axis=-1)


def taper_envelope(s_m: Array, values: Array, behind_m: float, ahead_m: float, taper: float, lower: bool) -> Array:
    """The tapered envelope of ``values`` ``(K,)`` at stations ``s_m`` ``(K,)`` over a window.

    ``lower``: ``min_j (values_j + taper·dist(s_j, [s_k − behind, s_k + ahead]))``, the largest
    function with slope ≤ ``taper`` below every value in each station's window; else the
    symmetric ``max_j (values_j − taper·|s_j − s_k|)``, the smallest one above (no window).
    """
    ds = s_m[None, :] - s_m[:, None]  # (K, K): station j seen from station k
    if lower:
        dist = np.maximum(ds - ahead_m, 0.0) + np.maximum(-behind_m - ds, 0.0)
        return (values[None, :] + taper * dist).min(axis=1)
    return (values[None, :] - taper * np.abs(ds)).max(axis=1)


#: FitPlan.build's plans by their inputs (a few missions' worth).
_BUILT: dict[Any, FitPlan] = {}


@dataclass(frozen=True)
class FitPlan:
    """The fit along the tunnel for one flight: per leader station ``t`` (the tunnel parameter),
    the largest scale and the axial spread; and each vehicle's rank in the column."""

    t_tab: Array  #: (K,) tunnel parameter of each station, increasing
    sigma_fit: Array  #: (K,) σ_fit at each leader station (inf: the slots are all on the axis)
    spread_m: Array  #: (K,) h: axial spacing between consecutive ranks (0: no spread)
    ranks: Array  #: (N,) each vehicle's slot's rank

    @classmethod
    def build(
        cls,
        tunnel: TunnelGeometry,
        slots: Array,
        leader: int,
        cfg: FormationConfig,
        limits: LimitsConfig,
    ) -> FitPlan:
        """Tabulate the fit for ``slots`` ``(N, 3)`` (spacings) with vehicle ``leader`` leading.

        Built once per tunnel, slots and configuration and kept (read-only arrays): the seeds of
        a mission draw only their obstacles, and a batch of them (issue 13 part 4) would
        otherwise build the same 801 × 801 envelopes once a seed."""
        slots = np.asarray(slots, float)
        try:
            key = (tunnel, slots.shape, slots.tobytes(), leader, cfg, limits)
            built = _BUILT.get(key)
        except TypeError:  # a tunnel without a hash (fitted to a mesh): build it every time
            return cls._build(tunnel, slots, leader, cfg, limits)
        if built is None:
            built = cls._build(tunnel, slots, leader, cfg, limits)
            for a in (built.t_tab, built.sigma_fit, built.spread_m, built.ranks):
                a.flags.writeable = False
            if len(_BUILT) >= 64:
                _BUILT.pop(next(iter(_BUILT)))
            _BUILT[key] = built
        return built

    @classmethod
    def _build(
        cls,
        tunnel: TunnelGeometry,
        slots: Array,
        leader: int,
        cfg: FormationConfig,
        limits: LimitsConfig,
    ) -> FitPlan:
        ranks = spread_ranks(slots, leader)
        s = np.linspace(0.0, tunnel.length_m, _TABLE_SAMPLES)
        t = np.asarray(tunnel.param_at(s), float)
        radius = np.asarray(tunnel.radius(t), float)
        spacing = cfg.spacing_m
        gap = np.abs(ranks - ranks[leader]).max() if len(ranks) else 0.0
        # The longest the formation can reach behind and ahead of the leader: its standard
        # extent at full scale plus the column's (every rank d_min apart).
        reach = cfg.sigma_base * (1.0 + cfg.stretch_max) * spacing
        behind = reach * max(0.0, -float(slots[:, 0].min())) + gap * cfg.min_separation_m
        ahead = reach * max(0.0, float(slots[:, 0].max())) + cfg.fit_lookahead_m
        free = taper_envelope(s, free_radius_m(radius, limits, cfg), behind, ahead, cfg.fit_taper, lower=True)
        sigma_fit = fit_scale(slots, spacing, free)
        # The scale a tick can fly at a station is no smaller than this (γ_v at its least, speed 0).
        gamma_min = 1.0 - 0.5 * cfg.beta_v
        sigma_el = cfg.sigma_base * np.minimum(1.0, radius / cfg.ref_radius_m) * gamma_min
        sigma = np.minimum(sigma_el, sigma_fit)
        # A tick interpolates between stations: take the smaller scale of each station's neighbours.
        sigma = np.minimum(sigma, np.minimum(np.roll(sigma, 1), np.roll(sigma, -1)))
        need = spread_needed_m(sigma, slots, spacing, ranks, cfg.min_separation_m)
        # Exactly 0 where no station within reach needs a spread (the j = k term is need_k = 0).
        spread = taper_envelope(s, need, 0.0, 0.0, cfg.fit_taper / max(gap, 1.0), lower=False)
        return cls(t, sigma_fit, spread, ranks)

    def permuted(self, order: NDArray[np.int64]) -> FitPlan:
        """The plan once vehicle ``i`` flies slot ``order[i]`` (:func:`~swarmgcs.core.assignment.assign_slots`)."""
        return replace(self, ranks=self.ranks[order])

    def axial_m(self, spread_m: float, leader: int) -> Array:
        """Each vehicle's forward shift ``−(rank − rank_leader)·h`` ``(N,)`` m."""
        return -(self.ranks - self.ranks[leader]) * spread_m


def fit_at(fit: FitPlan | None, t_leader: float, sigma: float, leader: int) -> tuple[float, float, Array | None]:
    """The fitted formation at the leader's station ``t_leader``: ``(σ, σ_standard, axial)``.

    ``σ = min(sigma, σ_fit)`` scales the elastic (dynamic) slots, ``σ_standard = min(1, σ_fit)``
    the standard ones the §3.1.4 recovery blends toward, ``axial`` ``(N,)`` m the forward shift
    of each slot (None: none). Where the formation fits, ``(sigma, 1.0, None)`` exactly: the
    article's targets unchanged.
    """
    if fit is None:
        return sigma, 1.0, None
    t = min(max(float(t_leader), 0.0), 1.0)
    sigma_fit = float(np.interp(t, fit.t_tab, fit.sigma_fit))
    spread = float(np.interp(t, fit.t_tab, fit.spread_m))
    axial = fit.axial_m(spread, leader) if spread > 0.0 else None
    if math.isinf(sigma_fit) or (sigma_fit >= sigma and sigma_fit >= 1.0):
        return sigma, 1.0, axial
    return min(sigma, sigma_fit), min(1.0, sigma_fit), axial
