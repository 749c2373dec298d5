"""A tunnel given by samples: a centreline polyline and a radius at each of its stations.

What :mod:`swarmgcs.world.mesh_tunnel` extracts from a scanned or modelled mesh (issue 15,
part 4). It answers every query the analytic :class:`~swarmgcs.world.tunnel.Tunnel` answers,
with the same shapes and meanings, so the control core, the metrics, the flight runner and the
emulator fly it unchanged. The parameter ``t ∈ [0, 1]`` is the normalised arc length
``s / L`` along the polyline; the radius is linear in ``s`` between stations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmgcs.world.tunnel import Closest, ring_mesh

if TYPE_CHECKING:
    import trimesh

Array = NDArray[np.float64]

#: Points per block of the closest-point search: a block's (points × segments) distance table
#: stays near 4 MB for a 200-station profile (a whole trajectory's metrics query is blocked).
_BLOCK_POINTS = 2048
#: With a guess, segments this far (m of arc) beyond the guesses' span are searched. Reason: a
#: control tick moves a vehicle ≤ 0.24 m (12 m/s at 50 Hz); 2 m leaves room for a stale guess
#: (the followers sit up to a spacing off the centreline, where t* moves no faster).
_WINDOW_M = 2.0


@dataclass(frozen=True, eq=False)
class ProfileTunnel:
    """``stations_m`` ``(K, 3)`` centreline points (mission frame, entrance first), ``radii_m``
    ``(K,)`` the wall's distance from each. Immutable; queries are vectorised.

    Raises:
        ValueError: fewer than two stations, mismatched shapes, repeated stations or a radius ≤ 0.
    """

    stations_m: Array
    radii_m: Array
    mesh_segments: int = 30  #: ring samples of :meth:`mesh_vertices` (the plots' drawing)
    _s: Array = field(init=False, repr=False)
    _seg: Array = field(init=False, repr=False)
    _seg_len2: Array = field(init=False, repr=False)
    _tangents: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        st = np.array(self.stations_m, dtype=float)
        r = np.array(self.radii_m, dtype=float)
        if st.ndim != 2 or st.shape[1] != 3 or st.shape[0] < 2 or r.shape != st.shape[:1]:
            raise ValueError("a profile needs (K, 3) stations and K radii, K >= 2")
        if not np.all(r > 0.0):
            raise ValueError("every radius must be > 0")
        seg = np.diff(st, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        if not np.all(seg_len > 0.0):
            raise ValueError("stations must be distinct")
        # Tangent at a station: the mean of its two segments' directions (one at each end).
        unit = seg / seg_len[:, None]
        tan = np.concatenate([unit[:1], unit[:-1] + unit[1:], unit[-1:]])
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        for name, arr in (("stations_m", st), ("radii_m", r), ("_seg", seg), ("_tangents", tan)):
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "_s", np.concatenate([[0.0], np.cumsum(seg_len)]))
        object.__setattr__(self, "_seg_len2", seg_len * seg_len)

    # --- along the centreline ------------------------------------------------------------------
    @property
    def length_m(self) -> float:
        """Arc length of the centreline polyline, m."""
        return float(self._s[-1])

    def arc_length(self, t: ArrayLike) -> Array:
        """Arc length from the entrance to ``C(t)``, m."""
        return np.clip(np.asarray(t, float), 0.0, 1.0) * self.length_m

    def param_at(self, s_m: ArrayLike) -> Array:
        """Parameter ``t`` at arc length ``s_m`` from the entrance (clamped to [0, 1])."""
        return np.clip(np.asarray(s_m, float) / self.length_m, 0.0, 1.0)

    def _segment(self, t: ArrayLike) -> tuple[NDArray[np.intp], Array]:
        """Segment index ``k`` and fraction ``w ∈ [0, 1]`` along it of ``C(t)``, shapes ``(...)``."""
        s = self.arc_length(t)
        k = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._seg) - 1)
        w = (s - self._s[k]) / np.sqrt(self._seg_len2[k])
        return k, w

    def _interp(self, t: ArrayLike, values: Array) -> Array:
        k, w = self._segment(t)
        return values[k] + w[..., None] * (values[k + 1] - values[k])

    def centreline(self, t: ArrayLike) -> Array:
        """``C(t)``, ``(..., 3)`` m for ``t`` of shape ``(...)``."""
        k, w = self._segment(t)
        return self.stations_m[k] + w[..., None] * self._seg[k]

    def tangent(self, t: ArrayLike) -> Array:
        """Unit tangent, ``(..., 3)``: the stations' tangents interpolated (continuous in t)."""
        d = self._interp(t, self._tangents)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def frame(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """Local frame ``(T, L, U)`` as the analytic tunnel's: lateral ``(U0 × T)^``, up ``T × L``."""
        tan = self.tangent(t)
        lat = np.cross(np.array([0.0, 0.0, 1.0]), tan)
        lat /= np.linalg.norm(lat, axis=-1, keepdims=True)
        return tan, lat, np.cross(tan, lat)

    def radius(self, t: ArrayLike) -> Array:
        """Radius of the passage at ``t``, m (linear between stations)."""
        k, w = self._segment(t)
        return self.radii_m[k] + w * (self.radii_m[k + 1] - self.radii_m[k])

    def heading(self, t: float) -> float:
        """Heading (rad, about z from x toward y) of the tangent at scalar ``t``."""
        d = self.tangent(t)
        return math.atan2(float(d[1]), float(d[0]))

    # --- queries -------------------------------------------------------------------------------
    def closest(self, p: ArrayLike, t_guess: ArrayLike | None = None) -> Closest:
        """Closest centreline point for points ``(..., 3)`` (§2.2.2: t*, d_tunnel, d_wall).

        Exact on the polyline: every segment is tried, or with ``t_guess`` (e.g. last tick's t*)
        those within ``_WINDOW_M`` of the guesses' span, as the analytic tunnel's warm start
        searches near its guess.
        """
        p = np.asarray(p, dtype=float)
        flat = p.reshape(-1, 3)
        lo_k, hi_k = 0, len(self._seg)
        if t_guess is not None:
            s_g = np.asarray(t_guess, float) * self.length_m
            lo_k = max(int(np.searchsorted(self._s, float(np.min(s_g)) - _WINDOW_M)) - 1, 0)
            hi_k = min(int(np.searchsorted(self._s, float(np.max(s_g)) + _WINDOW_M)) + 1, hi_k)
        t_flat = np.empty(flat.shape[0])
        for lo in range(0, flat.shape[0], _BLOCK_POINTS):
            t_flat[lo : lo + _BLOCK_POINTS] = self._closest_t(flat[lo : lo + _BLOCK_POINTS], lo_k, hi_k)
        t: Array = t_flat.reshape(p.shape[:-1])
        point = self.centreline(t)
        diff = p - point
        d_tunnel = np.sqrt(np.einsum("...i,...i->...", diff, diff))
        radius = self.radius(t)
        return Closest(t, point, d_tunnel, radius - d_tunnel, radius, (t > 0.0) & (t < 1.0))

    def _closest_t(self, p: Array, lo_k: int, hi_k: int) -> Array:
        """``t*`` of points ``(P, 3)``: the nearest point over segments ``lo_k..hi_k − 1``."""
        a = self.stations_m[lo_k:hi_k]
        seg = self._seg[lo_k:hi_k]
        rel = p[:, None, :] - a  # (P, K', 3)
        u = np.einsum("pki,ki->pk", rel, seg) / self._seg_len2[lo_k:hi_k]
        np.clip(u, 0.0, 1.0, out=u)
        off = rel - u[..., None] * seg
        d2 = np.einsum("pki,pki->pk", off, off)
        k = np.argmin(d2, axis=1)
        s = self._s[lo_k + k] + u[np.arange(p.shape[0]), k] * np.sqrt(self._seg_len2[lo_k + k])
        return np.clip(s / self.length_m, 0.0, 1.0)

    # --- drawing -------------------------------------------------------------------------------
    def mesh_vertices(self) -> Array:
        """Rings of the fitted profile, ``(K, N_seg, 3)``: one circle of radius R at each station."""
        t = self._s / self.length_m
        theta = np.linspace(0.0, 2.0 * np.pi, self.mesh_segments, endpoint=False)
        _, lat, up = self.frame(t)
        ring = np.cos(theta)[None, :, None] * lat[:, None, :] + np.sin(theta)[None, :, None] * up[:, None, :]
        return self.stations_m[:, None, :] + self.radii_m[:, None, None] * ring

    def mesh(self) -> trimesh.Trimesh:
        """The fitted profile's surface (open at both ends) as a ``trimesh.Trimesh``."""
        return ring_mesh(self.mesh_vertices())
