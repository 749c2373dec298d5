"""The curved tunnel of the article (§2.2.1, §3.1.1): centreline, radius profile, frames, queries.

Mission frame: x along the tunnel, y left, z up, metres. The centreline is the article's parabola
``C(t) = P_s + (P_e − P_s)·t + [0, h·4t(1−t), 0]``, ``t ∈ [0, 1]``; the radius is
``R(t) = max(r_min, R_b·(1 − α_r·sin²(πt)))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # trimesh is imported lazily: only the mesh and the plots need it
    import trimesh

Array = NDArray[np.float64]

#: Samples of the coarse grid the closest-point search starts from. The distance along the
#: parabola has a single minimum for every point within the tunnel; 129 samples (0.7 m apart)
#: also pick the right basin for points tens of metres outside, which the brute-force test checks.
_COARSE_SAMPLES = 129
#: Newton iterations after the coarse grid: quadratic convergence from < 0.4 m away gives
#: sub-micrometre error after 4 (tested against a 10⁶-point brute force to 1 mm).
_NEWTON_ITERATIONS = 4
#: Newton iterations from a warm start (last tick's t*; a tick moves a vehicle ≤ 0.24 m at
#: 12 m/s): one gives < 1 µm (measured: 3e-7 m after a 0.2 m move, 1e-10 m after 3 cm).
_NEWTON_ITERATIONS_WARM = 1
#: Samples of the arc-length table; the parabola is smooth, so linear interpolation between
#: 4001 samples is exact to well under a millimetre.
_ARC_SAMPLES = 4001


class Closest(NamedTuple):
    """Closest-point query result for points ``(..., 3)``; every field has shape ``(...)`` or ``(..., 3)``."""

    t: Array  #: parameter t* ∈ [0, 1] of the closest centreline point
    point: Array  #: C(t*), ``(..., 3)``
    d_tunnel: Array  #: ‖p − C(t*)‖, m (§2.2.2)
    d_wall: Array  #: R(t*) − d_tunnel, m (§2.2.2); negative outside the wall
    radius: Array  #: R(t*), m
    in_section: NDArray[np.bool_]  #: 0 < t* < 1: the point is between the entrance and exit planes


class TunnelGeometry(Protocol):
    """What the rest of swarmgcs asks of a tunnel: the analytic :class:`Tunnel` and the
    :class:`~swarmgcs.world.profile.ProfileTunnel` fitted to a mesh both answer it."""

    @property
    def length_m(self) -> float: ...
    def centreline(self, t: ArrayLike) -> Array: ...
    def tangent(self, t: ArrayLike) -> Array: ...
    def frame(self, t: ArrayLike) -> tuple[Array, Array, Array]: ...
    def radius(self, t: ArrayLike) -> Array: ...
    def arc_length(self, t: ArrayLike) -> Array: ...
    def param_at(self, s_m: ArrayLike) -> Array: ...
    def closest(self, p: ArrayLike, t_guess: ArrayLike | None = None) -> Closest: ...
    def heading(self, t: float) -> float: ...
    def mesh_vertices(self) -> Array: ...
    def mesh(self) -> trimesh.Trimesh: ...


@dataclass(frozen=True)
class Tunnel:
    """Tunnel geometry (§2.2.1, Table 1). Immutable; all queries are vectorised."""

    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    bend_m: float
    base_radius_m: float
    radius_variation: float
    min_radius_m: float
    mesh_path_points: int = 80
    mesh_segments: int = 30
    _arc: Array = field(init=False, repr=False, compare=False)
    _coarse_t: Array = field(init=False, repr=False, compare=False)
    _coarse_c: Array = field(init=False, repr=False, compare=False)
    #: ``P_s``, ``P_e − P_s`` as arrays and ``P_e − P_s`` as floats, built once (queries use them).
    _p0: Array = field(init=False, repr=False, compare=False)
    _d: Array = field(init=False, repr=False, compare=False)
    _d_floats: tuple[float, float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p0 = np.asarray(self.start_m, dtype=float)
        p0.flags.writeable = False
        d = np.asarray(self.end_m, dtype=float) - p0
        d.flags.writeable = False
        object.__setattr__(self, "_p0", p0)
        object.__setattr__(self, "_d", d)
        d_floats = tuple(float(e) - float(s) for s, e in zip(self.start_m, self.end_m, strict=True))
        object.__setattr__(self, "_d_floats", d_floats)
        ts = np.linspace(0.0, 1.0, _ARC_SAMPLES)
        pts = self.centreline(ts)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        object.__setattr__(self, "_arc", np.concatenate([[0.0], np.cumsum(seg)]))
        coarse = np.linspace(0.0, 1.0, _COARSE_SAMPLES)
        object.__setattr__(self, "_coarse_t", coarse)
        object.__setattr__(self, "_coarse_c", self.centreline(coarse))

    # --- centreline and its derivatives -------------------------------------------------------
    def centreline(self, t: ArrayLike) -> Array:
        """``C(t)`` (§2.2.1), ``(..., 3)`` m for ``t`` of shape ``(...)``."""
        t = np.asarray(t, dtype=float)
        c = self._p0 + self._d * t[..., None]
        c[..., 1] += self.bend_m * 4.0 * t * (1.0 - t)
        return c

    def tangent_raw(self, t: ArrayLike) -> Array:
        """``dC/dt``, ``(..., 3)`` m per unit t."""
        t = np.asarray(t, dtype=float)
        d = np.broadcast_to(self._d, t.shape + (3,)).copy()
        d[..., 1] += self.bend_m * 4.0 * (1.0 - 2.0 * t)
        return d

    def tangent(self, t: ArrayLike) -> Array:
        """Unit tangent ``T(t) = C'/‖C'‖`` (§2.2.1)."""
        d = self.tangent_raw(t)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def frame(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """Local frame ``(T, L, U)`` (§2.2.1): tangent, lateral ``(U0 × T)^`` (to the left), up ``T × L``."""
        tan = self.tangent(t)
        up0 = np.array([0.0, 0.0, 1.0])
        lat = np.cross(up0, tan)
        lat /= np.linalg.norm(lat, axis=-1, keepdims=True)
        up = np.cross(tan, lat)
        return tan, lat, up

    def radius_floor(self, p: ArrayLike, d_m: ArrayLike) -> Array:
        """A floor under ``R(t*)``, ``t*`` the closest centreline parameter of points ``p``
        ``(..., 3)`` that have a centreline point within ``d_m`` ``(...)``: ``C(t*)`` is within
        ``d_m`` too, and ``C_x`` is linear in ``t``, so ``t*`` lies within ``(d_m + 1 m)/|Δ_x|`` of
        the parameter of ``p``'s own ``x`` (the metre for a search's convergence); over that
        interval ``R`` is least at the point nearest ``t = 1/2`` (it falls as ``sin²(πt)`` grows)."""
        p = np.asarray(p, dtype=float)
        d_m = np.asarray(d_m, dtype=float)
        dx = self._d_floats[0]
        if self.radius_variation < 0.0 or dx == 0.0:
            return np.full(np.broadcast_shapes(p.shape[:-1], d_m.shape), self.min_radius_m)
        t_x = (p[..., 0] - self.start_m[0]) / dx
        half = (d_m + 1.0) / abs(dx)
        worst = np.minimum(np.maximum(0.5, t_x - half), t_x + half)
        return self.radius(np.minimum(np.maximum(worst, 0.0), 1.0))

    def radius(self, t: ArrayLike) -> Array:
        """``R(t) = max(r_min, R_b·(1 − α_r·sin²(πt)))`` (§2.2.1, Table 1), m."""
        t = np.asarray(t, dtype=float)
        r = self.base_radius_m * (1.0 - self.radius_variation * np.sin(np.pi * t) ** 2)
        return np.maximum(self.min_radius_m, r)

    # --- arc length ----------------------------------------------------------------------------
    @property
    def length_m(self) -> float:
        """Arc length of the centreline, m (≈ 92 m for Table 1)."""
        return float(self._arc[-1])

    def arc_length(self, t: ArrayLike) -> Array:
        """Arc length from the entrance to ``C(t)``, m."""
        return np.interp(np.asarray(t, float), np.linspace(0.0, 1.0, _ARC_SAMPLES), self._arc)

    def param_at(self, s_m: ArrayLike) -> Array:
        """Parameter ``t`` at arc length ``s_m`` from the entrance (clamped to [0, 1])."""
        return np.interp(np.asarray(s_m, float), self._arc, np.linspace(0.0, 1.0, _ARC_SAMPLES))

    # --- queries ------------------------------------------------------------------------------
    def closest(self, p: ArrayLike, t_guess: ArrayLike | None = None) -> Closest:
        """Closest centreline point for points ``(..., 3)`` (§2.2.2: t*, d_tunnel, d_wall).

        Starts from the coarse grid (or from ``t_guess``, e.g. last tick's t*, which skips the
        grid), then Newton on ``f(t) = (C(t) − p)·C'(t)`` clamped to [0, 1]. Inside the tunnel
        the minimum is unique, so a warm start converges to the same point as the grid.
        """
        p = np.asarray(p, dtype=float)
        if t_guess is None:
            diff = p[..., None, :] - self._coarse_c
            d2 = np.einsum("...ki,...ki->...k", diff, diff)
            t = self._coarse_t[np.argmin(d2, axis=-1)]
            iterations = _NEWTON_ITERATIONS
        else:
            t = np.asarray(t_guess, dtype=float)
            iterations = _NEWTON_ITERATIONS_WARM
        # Component form of the parabola: C = p0 + d·t + [0, 4h·t(1−t), 0] (faster than vectors).
        (p0x, p0y, p0z), d, h4 = self.start_m, self._d_floats, 4.0 * self.bend_m
        rx0, ry0, rz0 = p0x - p[..., 0], p0y - p[..., 1], p0z - p[..., 2]
        dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        for _ in range(iterations):
            bend = h4 * t * (1.0 - t)
            rx, ry, rz = rx0 + d[0] * t, ry0 + d[1] * t + bend, rz0 + d[2] * t
            c1y = d[1] + h4 * (1.0 - 2.0 * t)
            f = rx * d[0] + ry * c1y + rz * d[2]
            fp = dd - d[1] ** 2 + c1y * c1y - 2.0 * h4 * ry
            t = np.minimum(np.maximum(t - f / fp, 0.0), 1.0)  # np.clip, without its overhead
        # C(t*) − p by components, then the point: cheaper than rebuilding vectors.
        bend = h4 * t * (1.0 - t)
        rx, ry, rz = rx0 + d[0] * t, ry0 + d[1] * t + bend, rz0 + d[2] * t
        d_tunnel = np.sqrt(rx * rx + ry * ry + rz * rz)
        point = np.empty(p.shape)  # np.stack, without its overhead
        point[..., 0] = rx
        point[..., 1] = ry
        point[..., 2] = rz
        point += p
        sin = np.sin(np.pi * t)
        radius = np.maximum(self.min_radius_m, self.base_radius_m * (1.0 - self.radius_variation * sin * sin))
        return Closest(t, point, d_tunnel, radius - d_tunnel, radius, (t > 0.0) & (t < 1.0))

    def heading(self, t: float) -> float:
        """Heading (rad, about z from x toward y) of the centreline's tangent at scalar ``t``."""
        d = self._d_floats
        return math.atan2(d[1] + 4.0 * self.bend_m * (1.0 - 2.0 * t), d[0])

    def surface(self, t: ArrayLike, theta: ArrayLike) -> Array:
        """Surface point ``S(t, θ) = C(t) + R(t)·(cos θ·L + sin θ·U)`` (§2.2.1), broadcast over t, θ."""
        t = np.asarray(t, float)
        theta = np.asarray(theta, float)
        _, lat, up = self.frame(t)
        r = self.radius(t)[..., None]
        return self.centreline(t) + r * (np.cos(theta)[..., None] * lat + np.sin(theta)[..., None] * up)

    def mesh_vertices(self) -> Array:
        """Mesh vertices ``(N_path, N_seg, 3)`` sampled at regular t and θ (§3.1.1: 80 × 30)."""
        t = np.linspace(0.0, 1.0, self.mesh_path_points)[:, None]
        theta = np.linspace(0.0, 2.0 * np.pi, self.mesh_segments, endpoint=False)[None, :]
        return self.surface(t, theta)

    def mesh(self) -> trimesh.Trimesh:
        """Triangulated tunnel surface (open at both ends) as a ``trimesh.Trimesh``."""
        return ring_mesh(self.mesh_vertices())


def ring_mesh(rings: ArrayLike) -> trimesh.Trimesh:
    """An open tube through ``rings`` ``(P, S, 3)`` (P rings of S points each, in order round
    the ring), triangulated ring to ring, as a ``trimesh.Trimesh``; its two end rings are left
    open (the portals)."""
    import trimesh

    rings = np.asarray(rings, dtype=float)
    n_p, n_s = rings.shape[:2]
    i = np.arange(n_p - 1)[:, None]
    j = np.arange(n_s)[None, :]
    a = i * n_s + j
    b = i * n_s + (j + 1) % n_s
    c = (i + 1) * n_s + j
    d = (i + 1) * n_s + (j + 1) % n_s
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    return trimesh.Trimesh(vertices=rings.reshape(-1, 3), faces=faces, process=False)
