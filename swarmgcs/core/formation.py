"""Leader–follower formation (article §2.5.1, §3.1.4) and the leader's reference.

Follower targets ``p_i^d = p_l + R_z(θ_l)·σ(t)·δ_il^0`` with the elastic factor, the speed stretch,
recovery near the goal and the leader slowdown. Arrays ``(..., N, 3)`` / ``(..., N)``; SI units.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, NamedTuple, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmgcs.mission.schema import FormationConfig
from swarmgcs.world.tunnel import TunnelGeometry

Array = NDArray[np.float64]

#: Samples of the approach segment of a reference path; it is straight, so 2 would do, but a
#: few more keep the arc-length table uniform for interpolation.
_APPROACH_SAMPLES = 32
#: Samples of the tunnel part of a reference path: 0.023 m apart over 92 m; chord error < 1 µm.
_TUNNEL_SAMPLES = 4001


@dataclass(frozen=True)
class ReferencePath:
    """A path sampled by arc length: the leader's way from its start through the tunnel.

    ``s_m`` ``(K,)`` increasing arc lengths, ``points_m`` ``(K, 3)``, ``tangents`` ``(K, 3)`` unit.
    """

    s_m: Array
    points_m: Array
    tangents: Array

    @classmethod
    def through_tunnel(cls, start_m: ArrayLike, tunnel: TunnelGeometry, beyond_m: float = 0.0) -> ReferencePath:
        """Straight from ``start_m`` to the entrance ``C(0)``, then along the centreline to ``C(1)``,
        then ``beyond_m`` further straight on along the exit tangent.

        The spec leaves the leader's reference undefined (§2.5); this is its Choice: the centreline.
        ``beyond_m`` (issue 12): a formation deep behind its leader (a column, a V) ends with its
        last slot at the exit plane, not inside the tunnel beside an obstacle.
        """
        start = np.asarray(start_m, float)
        entry = tunnel.centreline(0.0)
        approach = start + np.linspace(0.0, 1.0, _APPROACH_SAMPLES)[:, None] * (entry - start)
        ts = np.linspace(0.0, 1.0, _TUNNEL_SAMPLES)
        inside = tunnel.centreline(ts)
        pts = np.concatenate([approach, inside[1:]])
        if beyond_m > 0.0:
            exit_tangent = np.asarray(tunnel.tangent(1.0), float)
            steps = np.linspace(0.0, beyond_m, max(2, int(np.ceil(beyond_m / 0.5)) + 1))[1:]
            pts = np.concatenate([pts, inside[-1] + steps[:, None] * exit_tangent])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])  # a start on the entrance adds no length
        pts = pts[keep]
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        tan = np.gradient(pts, s, axis=0)
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        return cls(s, pts, tan)

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def at(self, s_m: float) -> tuple[Array, Array]:
        """Point ``(3,)`` and unit tangent ``(3,)`` at arc length ``s_m`` (clamped to the path)."""
        s_list = self._s_list
        s = min(max(float(s_m), 0.0), s_list[-1])
        k = bisect.bisect_right(s_list, s) - 1  # a scalar lookup: bisect beats searchsorted
        k = min(max(k, 0), len(s_list) - 2)
        w = (s - s_list[k]) / (s_list[k + 1] - s_list[k])
        u = 1.0 - w
        # Two 3-vectors: float arithmetic (the same IEEE operations as the array form).
        (pa, pb), (ta, tb) = self.points_m[k : k + 2].tolist(), self.tangents[k : k + 2].tolist()
        point = [pa[0] * u + pb[0] * w, pa[1] * u + pb[1] * w, pa[2] * u + pb[2] * w]
        tangent = [ta[0] * u + tb[0] * w, ta[1] * u + tb[1] * w, ta[2] * u + tb[2] * w]
        return np.array(point), np.array(tangent)

    def points_at(self, s_m: Array) -> tuple[Array, Array]:
        """Points ``(K, 3)`` and unit tangents at arc lengths ``s_m`` ``(K,)``; beyond either end
        the path goes on straight along its end tangent (a column's tail behind the start)."""
        s = np.asarray(s_m, float)
        sc = np.minimum(np.maximum(s, 0.0), self.length_m)
        pts = np.column_stack([np.interp(sc, self.s_m, self.points_m[:, i]) for i in range(3)])
        tan = np.column_stack([np.interp(sc, self.s_m, self.tangents[:, i]) for i in range(3)])
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        pts += (s - sc)[:, None] * tan
        return pts, tan

    @property
    def _s_list(self) -> list[float]:
        cached = self.__dict__.get("_s_cache")
        if cached is None:
            cached = self.s_m.tolist()
            object.__setattr__(self, "_s_cache", cached)
        return cached


class ReferenceState(NamedTuple):
    """The leader's reference: arc length along the path (m) and its speed (m/s)."""

    s_m: float
    speed_mps: float


def leader_reference_step(
    ref: ReferenceState, go: bool, eta: float, cruise_mps: float, accel_mps2: float, length_m: float, dt_s: float
) -> ReferenceState:
    """Advance the leader's reference point (spec §2.5 Choice; slowdown η of §3.1.4).

    The speed ramps at ``accel_mps2`` toward ``η·cruise`` (0 before ``go``), never faster than
    it can still stop at the path's end, and the point advances by it. The article scales the
    leader's *acceleration* by η; scaling the reference speed instead keeps the leader's full
    braking and avoidance authority (docs/decisions.md).
    """
    target = eta * cruise_mps if go else 0.0
    remaining = max(length_m - ref.s_m, 0.0)
    # Largest speed that still stops by the end when it falls by a·Δt per step:
    # v²/(2a) + v·Δt/2 = remaining (the discrete stopping distance).
    half_step = 0.5 * accel_mps2 * dt_s
    target = min(target, math.sqrt(2.0 * accel_mps2 * remaining + half_step**2) - half_step)
    dv = min(max(target - ref.speed_mps, -accel_mps2 * dt_s), accel_mps2 * dt_s)
    speed = max(ref.speed_mps + float(dv), 0.0)
    s = min(ref.s_m + speed * dt_s, length_m)
    if s >= length_m:  # arrived: finish braking within the ramp (a few mm/s left at most)
        speed = max(ref.speed_mps - accel_mps2 * dt_s, 0.0)
    return ReferenceState(s, speed)


def heading_from_tangent(tangent: Array) -> Array:
    """Leader heading ``θ_l`` (rad, about z, from x toward y) of a direction ``(..., 3)`` (§2.5.1)."""
    return np.arctan2(tangent[..., 1], tangent[..., 0])


def rotate_z(vectors: Array, heading_rad: Array | float) -> Array:
    """``R_z(θ)·δ`` for vectors ``(..., N, 3)`` and headings ``(...)`` (§2.5.1, Eq. 76)."""
    x, y = vectors[..., 0], vectors[..., 1]
    c: Any
    s: Any
    if isinstance(heading_rad, float) or np.ndim(heading_rad) == 0:  # one heading: scalar trig
        h = float(heading_rad)
        c, s = math.cos(h), math.sin(h)
        out = np.empty(vectors.shape)
    else:
        c = np.cos(heading_rad)[..., None]
        s = np.sin(heading_rad)[..., None]
        out = np.empty(np.broadcast_shapes(vectors.shape, c.shape + (1,)))
    out[..., 0] = c * x - s * y
    out[..., 1] = s * x + c * y
    out[..., 2] = vectors[..., 2]
    return out


@overload
def elastic_factor(
    radius_at_leader_m: float, leader_speed_mps: float, cfg: FormationConfig, v_max_mps: float
) -> float: ...
@overload
def elastic_factor(
    radius_at_leader_m: Array,
    leader_speed_mps: Array | float,
    cfg: FormationConfig,
    v_max_mps: float,
) -> Array: ...
def elastic_factor(
    radius_at_leader_m: Array | float,
    leader_speed_mps: Array | float,
    cfg: FormationConfig,
    v_max_mps: float,
) -> Array | float:
    """``σ = σ_base·min(1, R(t_l*)/r_ref)·γ_v``, ``γ_v = 1 + β_v(‖v_l‖/v_max − 0.5)`` (§2.5.1, Eqs. 77–78)."""
    if isinstance(radius_at_leader_m, float) and isinstance(leader_speed_mps, float):  # scalars
        gamma = 1.0 + cfg.beta_v * (leader_speed_mps / v_max_mps - 0.5)
        return cfg.sigma_base * min(radius_at_leader_m / cfg.ref_radius_m, 1.0) * gamma
    gamma_v = 1.0 + cfg.beta_v * (np.asarray(leader_speed_mps, float) / v_max_mps - 0.5)
    return cfg.sigma_base * np.minimum(1.0, np.asarray(radius_at_leader_m, float) / cfg.ref_radius_m) * gamma_v


def stretch_factor(leader_speed_mps: Array | float, cfg: FormationConfig) -> Array | float:
    """Speed stretch ``μ(v_l)`` (§3.1.4): 1 below ``v_thresh``, else ``1 + κ(‖v_l‖ − v_thresh)``, ≤ 1 + max."""
    if isinstance(leader_speed_mps, float):  # one swarm: float arithmetic
        over_mps = max(leader_speed_mps - cfg.stretch_speed_mps, 0.0)
        return 1.0 + min(cfg.stretch_spm * over_mps, cfg.stretch_max)
    over = np.maximum(np.asarray(leader_speed_mps, float) - cfg.stretch_speed_mps, 0.0)
    return 1.0 + np.minimum(cfg.stretch_spm * over, cfg.stretch_max)


def slot_offsets(
    slots: Array, spacing_m: float, heading_rad: Array | float, sigma: Array | float = 1.0, stretch: Array | float = 1.0
) -> Array:
    """Offsets from the leader ``R_z(θ_l)·σ·δ^0`` (§2.5.1), with the stretch on the forward part (§3.1.4).

    ``slots``: ``(N, 3)`` standard offsets in spacings (forward, left, up) in the leader's
    heading frame. Returns ``(..., N, 3)`` mission-frame offsets in metres.
    """
    sigma = np.asarray(sigma, float)
    stretch = np.asarray(stretch, float)
    base = slots * spacing_m
    scaled = base * sigma[..., None, None]
    scaled = scaled.copy() if scaled.base is not None else scaled
    scaled[..., 0] = scaled[..., 0] * stretch[..., None]
    return rotate_z(scaled, np.asarray(heading_rad, float))


def recovery_weight(p: Array, p_goal: Array, recovery_distance_m: float) -> Array:
    """Recovery factor ``λ = clip(1 − ‖p_i − p_goal,i‖/d_recovery, 0, 1)`` (§3.1.4), ``(..., N)``."""
    diff = p - p_goal
    d = np.sqrt(np.einsum("...i,...i->...", diff, diff))
    return np.minimum(np.maximum(1.0 - d / recovery_distance_m, 0.0), 1.0)


def along_path(offsets: Array, local: Array, path: ReferencePath, s_m: float) -> Array:
    """Slots with a forward part follow the leader's path instead of its heading (issue 12).

    ``offsets`` ``(N, 3)``: the slots rotated by the leader's heading; ``local`` ``(N, 3)``: the
    same in the leader's frame (forward, left, up); ``s_m``: the leader's arc length on ``path``.
    A slot ``f`` metres ahead (behind, when negative) is put at the path's point ``s + f`` and its
    left and up parts in the path's frame there: a column, a V's arms or a reshaped layer bend
    with the tunnel rather than sticking out of it straight. Slots in the cross-section (the
    article's cross) keep their rotated offsets to the bit.
    """
    fwd = local[:, 0]
    move = np.abs(fwd) > 1e-9
    if not np.count_nonzero(move):
        return offsets
    pts, tan = path.points_at(np.concatenate([[s_m], s_m + fwd[move]]))
    left = np.cross(np.array([0.0, 0.0, 1.0]), tan[1:])
    left /= np.maximum(np.linalg.norm(left, axis=1, keepdims=True), 1e-12)
    up = np.cross(tan[1:], left)
    out = offsets.copy()
    out[move] = pts[1:] - pts[0] + local[move, 1:2] * left + local[move, 2:3] * up
    return out


def follower_offsets(
    slots: Array,
    cfg: FormationConfig,
    heading_rad: Array | float,
    sigma: Array | float,
    stretch: Array | float,
    p: Array,
    p_goal: Array,
    sigma_standard: float = 1.0,
    axial_m: Array | None = None,
    local: bool = False,
) -> Array:
    """Offsets of every vehicle from the leader with recovery: ``(1 − λ)·dynamic + λ·standard`` (§3.1.4).

    ``dynamic`` is the elastic, stretched slot of §2.5.1; ``standard`` the plain slot, scaled by
    ``sigma_standard`` where the bore is too narrow for it, and ``axial_m`` ``(N,)`` m is added to
    the forward part of both (the fit of issue 12, swarmgcs.core.fit; the defaults leave the
    article's law). Both are rotated by the leader heading; the rotation is linear, so it is
    applied once to the blend. ``local``: the blend before that rotation (forward, left, up).
    """
    # One σ, μ and θ for the swarm (floats, np.float64 included) stay scalars; batched ones get
    # an axis to broadcast over the vehicles.
    if not isinstance(sigma, float):
        sigma = np.asarray(sigma, float)[..., None]
    if not isinstance(stretch, float):
        stretch = np.asarray(stretch, float)[..., None]
    if not isinstance(heading_rad, float):
        heading_rad = np.asarray(heading_rad, float)
    base = slots * cfg.spacing_m
    lam = recovery_weight(p, p_goal, cfg.recovery_distance_m)  # (..., N)
    dynamic = (1.0 - lam) * sigma  # the elastic share of the blend
    standard = lam if sigma_standard == 1.0 else lam * sigma_standard
    blended = base * (dynamic + standard)[..., None]  # elastic factor blended toward the standard
    # The stretch acts on the forward part of the dynamic slot only (§3.1.4).
    blended[..., 0] = base[..., 0] * (dynamic * stretch + standard)
    if axial_m is not None:
        blended[..., 0] += axial_m
    return blended if local else rotate_z(blended, heading_rad)


def leader_slowdown(follower_error_m: Array, cfg: FormationConfig) -> Array | float:
    """``η = clip(d_spacing·α_slow / max_{i≠l}‖e_i‖, η_min, 1)`` (§3.1.4); input ``(..., N−1)``."""
    worst = np.asarray(follower_error_m).max(axis=-1)
    if isinstance(worst, float):  # one swarm (np.float64 is a float): float arithmetic
        eta = cfg.spacing_m * cfg.slowdown_alpha / max(float(worst), 1e-9)
        return min(max(eta, cfg.slowdown_min), 1.0)
    return np.minimum(np.maximum(cfg.spacing_m * cfg.slowdown_alpha / np.maximum(worst, 1e-9), cfg.slowdown_min), 1.0)
