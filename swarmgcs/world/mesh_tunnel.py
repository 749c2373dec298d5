"""Tunnels from meshes (issue 15, part 4): a scanned or modelled bore → a :class:`ProfileTunnel`.

The mesh is the bore's wall in the mission frame (x along the tunnel, y left, z up, metres), as
STL, OBJ or PLY (read by trimesh). It must be one surface, watertight but for its two open ends:
those are the portals, the entrance the one with the smaller x. A capped end is a wall across
the passage, so a capped or half-capped pipe has no through-passage and is refused, as is a wall
with a hole in it (not watertight), an edge shared by three faces, a bore that closes or narrows
below the vehicles' radius, and a surface inside the bore (obstacles from the mesh are not
taken: they go in the mission's ``obstacles`` section).

The centreline is marched from the entrance to the exit: every ``STATION_M`` the mesh is cut by
the plane normal to the passage, the cross-section's loop that encloses the passage is found,
and its area centroid is the next station (the plane is re-cut normal to the chord to it from
``TANGENT_BASELINE_M`` back, once).
The radius at a station is its exact distance to the mesh's triangles: the largest ball about it
that the wall does not enter (in a round section, its inscribed radius; a bump's flank ahead can
come nearer than the section's own wall). So the fitted wall is never farther than the true one
from a point on the centreline, and off it by no more than the stations' spacing allows
(docs/decisions.md, "Issue 15 part 4", measures both).
"""

from __future__ import annotations

import functools
import math
import os
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from swarmgcs.world.profile import ProfileTunnel

if TYPE_CHECKING:
    import trimesh

Array = NDArray[np.float64]

#: Distance between stations along the passage, m. Reason: measured on the test meshes
#: (tools/mesh_profile_error.py: a 12 m pipe with 2.5 m bumps, a 30 × 20 m drift): the fitted
#: wall is nowhere farther than the true one at 0.5 m as at 0.25 m, and extraction takes half
#: as long (0.7-1.4 s for 60 m on the shared host).
STATION_M = 0.5


#: The passage's direction is the chord from the station this far back to the new centroid, m.
#: Reason: a bump shifts a section's centroid sideways; over one 0.5 m step that tilted the next
#: cut by up to 0.4 rad (an oblique cut misses the bump: fitted wall 0.47 m too far, measured);
#: a 2 m chord keeps the tilt under 0.1 rad and lags a bend of 10 m radius by 0.1 rad.
TANGENT_BASELINE_M = 2.0


class MeshTunnelError(ValueError):
    """The mesh cannot be flown: unreadable, not watertight, or with no through-passage."""


def load_mesh(path: str) -> trimesh.Trimesh:
    """Read one triangle mesh (STL, OBJ, PLY) with trimesh, duplicate vertices merged.

    Raises:
        MeshTunnelError: the file is missing or unreadable, or holds no triangles.
    """
    import trimesh

    if not os.path.isfile(path):
        raise MeshTunnelError(f"{path}: no such file")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds for a bad file; all mean "cannot read"
        raise MeshTunnelError(f"{path}: cannot read as a mesh: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshTunnelError(f"{path}: cannot read as a mesh: no triangles in it")
    return mesh


@functools.lru_cache(maxsize=8)
def _cached(path: str, mtime_ns: int, size: int, clear_radius_m: float) -> ProfileTunnel:
    del mtime_ns, size  # part of the key only: a changed file is extracted again
    try:
        return extract_profile(load_mesh(path), clear_radius_m)
    except MeshTunnelError as exc:
        msg = str(exc)
        raise MeshTunnelError(msg if msg.startswith(path) else f"{path}: {msg}") from None


def tunnel_from_mesh(path: str, clear_radius_m: float) -> ProfileTunnel:
    """The tunnel of the mesh file ``path`` for vehicles of radius ``clear_radius_m`` (cached
    per file version: building a world per seed extracts once).

    Raises:
        MeshTunnelError: one line naming the file and what is wrong.
    """
    try:
        st = os.stat(path)
    except OSError:
        raise MeshTunnelError(f"{path}: no such file") from None
    return _cached(path, st.st_mtime_ns, st.st_size, float(clear_radius_m))


class _Edges:
    """A mesh's unique edges, which faces use them, and its two portals (boundary loops)."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.vertices = np.asarray(mesh.vertices, dtype=float)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        pairs = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        self.edges, inverse, counts = np.unique(pairs, axis=0, return_inverse=True, return_counts=True)
        self.face_edges = inverse.reshape(-1, 3)
        if np.any(counts > 2):
            raise MeshTunnelError(f"not watertight: {int(np.sum(counts > 2))} edges shared by more than two faces")
        self.loops = _chain(self.edges[counts == 1])
        self.area_m2 = float(mesh.area)


def _chain(edges: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """The closed loops of vertex ids formed by ``edges`` ``(B, 2)`` (each vertex in two)."""
    nbr: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    if any(len(v) != 2 for v in nbr.values()):
        raise MeshTunnelError("not watertight: its open edges do not form simple loops")
    loops, seen = [], set()
    for start in nbr:
        if start in seen:
            continue
        loop, prev, cur = [start], -1, start
        seen.add(start)
        while True:
            a, b = nbr[cur]
            nxt = b if a == prev else a
            if nxt == start:
                break
            loop.append(nxt)
            seen.add(nxt)
            prev, cur = cur, nxt
        loops.append(np.array(loop, dtype=np.int64))
    return loops


class _Loop:
    """A closed planar-ish polygon ``(n, 3)``: its area centroid, normal and inscribed radius."""

    def __init__(self, pts: Array, normal: Array | None = None) -> None:
        self.points = pts
        if normal is None:  # a portal: the best-fit plane's normal
            normal = np.linalg.svd(pts - pts.mean(axis=0))[2][2]
        self.normal = normal / np.linalg.norm(normal)
        e1 = np.cross(self.normal, [1.0, 0.0, 0.0])
        if np.linalg.norm(e1) < 0.1:
            e1 = np.cross(self.normal, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        self.basis = np.stack([e1, np.cross(self.normal, e1)])
        self.origin = pts.mean(axis=0)
        xy = (pts - self.origin) @ self.basis.T
        x0, y0 = xy[:, 0], xy[:, 1]
        x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
        cross = x0 * y1 - x1 * y0
        self.area_m2 = abs(0.5 * float(cross.sum()))
        a2 = float(cross.sum()) if abs(float(cross.sum())) > 1e-12 else 1e-12  # a sliver: area ~0
        cx = float(((x0 + x1) * cross).sum()) / (3.0 * a2)
        cy = float(((y0 + y1) * cross).sum()) / (3.0 * a2)
        self.xy = xy
        self.centroid = self.origin + cx * self.basis[0] + cy * self.basis[1]
        self.radius_m = float(_segment_distance(self.centroid, pts, np.roll(pts, -1, axis=0)).min())

    def encloses(self, p: Array) -> bool:
        """Whether ``p`` projected on the loop's plane lies inside the polygon (ray casting)."""
        x, y = (p - self.origin) @ self.basis.T
        x0, y0 = self.xy[:, 0], self.xy[:, 1]
        x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
        crosses = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        return bool(np.count_nonzero(crosses & (xi > x)) % 2)


def _segment_distance(p: Array, a: Array, b: Array) -> Array:
    """Distance from point ``p`` ``(3,)`` to segments ``a→b`` ``(n, 3)``, ``(n,)`` m."""
    ab = b - a
    u = np.clip(np.einsum("ni,ni->n", p - a, ab) / np.maximum(np.einsum("ni,ni->n", ab, ab), 1e-300), 0.0, 1.0)
    off = p - (a + u[:, None] * ab)
    return np.sqrt(np.einsum("ni,ni->n", off, off))


def _section(geo: _Edges, origin: Array, normal: Array) -> tuple[list[_Loop], bool]:
    """The mesh cut by the plane through ``origin`` normal to ``normal``: its closed loops, and
    whether the cut also crossed a portal (an open chain)."""
    d = (geo.vertices - origin) @ normal
    d[d == 0.0] = 1e-12  # a vertex on the plane counts as ahead: every face is cut 0 or 2 times
    side = d > 0.0
    e0, e1 = geo.edges[:, 0], geo.edges[:, 1]
    crossing = side[e0] != side[e1]
    cut = crossing[geo.face_edges]
    faces = np.nonzero(cut.sum(axis=1) == 2)[0]
    if faces.size == 0:
        return [], False
    fe = geo.face_edges[faces]
    pair = fe[cut[faces]].reshape(-1, 2)  # the two cut edges of each cut face
    ids = np.nonzero(crossing)[0]
    w = d[e0[ids]] / (d[e0[ids]] - d[e1[ids]])
    pts = geo.vertices[e0[ids]] + w[:, None] * (geo.vertices[e1[ids]] - geo.vertices[e0[ids]])
    index = {int(e): k for k, e in enumerate(ids)}
    nbr: dict[int, list[int]] = {}
    for a, b in pair.tolist():
        nbr.setdefault(index[a], []).append(index[b])
        nbr.setdefault(index[b], []).append(index[a])
    loops, seen, open_chain = [], set(), False
    for start in nbr:
        if start in seen:
            continue
        loop, prev, cur, closed = [start], -1, start, True
        seen.add(start)
        while True:
            nxt = [n for n in nbr[cur] if n != prev]
            if not nxt or len(nbr[cur]) < 2:
                closed = False
                break
            if nxt[0] == start:
                break
            prev, cur = cur, nxt[0]
            if cur in seen:  # reached the other end of an open chain walked from its middle
                closed = False
                break
            loop.append(cur)
            seen.add(cur)
        if closed and len(loop) >= 3:
            section = _Loop(pts[loop], normal)
            if section.area_m2 > 1e-9:  # a cut grazing a vertex leaves a sliver, not a wall
                loops.append(section)
        else:
            open_chain = True
    return loops, open_chain


def _bore(geo: _Edges, origin: Array, normal: Array, s_m: float) -> _Loop | None:
    """The cross-section's loop enclosing ``origin`` (None where the cut meets a portal).

    Raises:
        MeshTunnelError: no loop encloses the passage, or a surface lies inside the bore.
    """
    loops, open_chain = _section(geo, origin, normal)
    around = [lp for lp in loops if lp.encloses(origin)]
    if not around:
        if open_chain:
            return None
        where = ", ".join(f"{c:.1f}" for c in origin)
        raise MeshTunnelError(f"no through-passage: the bore closes {s_m:.1f} m from the entrance (near {where})")
    bore = max(around, key=lambda lp: lp.area_m2)
    inner = [lp for lp in loops if lp is not bore and bore.encloses(lp.points[0])]
    if inner:
        raise MeshTunnelError(
            f"a surface inside the bore {s_m:.1f} m from the entrance: obstacles are not taken from the mesh "
            "(give them in the mission's obstacles section)"
        )
    return bore


def extract_profile(mesh: trimesh.Trimesh, clear_radius_m: float, station_m: float = STATION_M) -> ProfileTunnel:
    """Centreline and radius profile of the bore ``mesh`` (see the module docstring).

    Raises:
        MeshTunnelError: not watertight, capped, or no through-passage wider than
            ``clear_radius_m`` (the vehicles' radius, m).
    """
    geo = _Edges(mesh)
    n = len(geo.loops)
    if n == 0:
        raise MeshTunnelError("both ends capped: a tunnel mesh is the bore's wall, open at its entrance and exit")
    if n == 1:
        raise MeshTunnelError("one end capped: no through-passage (a tunnel mesh is open at both ends)")
    if n > 2:
        raise MeshTunnelError(f"not watertight: {n - 2} hole(s) in the wall besides the entrance and exit")
    portals = sorted((_Loop(geo.vertices[lp]) for lp in geo.loops), key=lambda lp: float(lp.centroid[0]))
    entry, exit_ = portals
    inward = _inward(geo, entry)
    outward = -_inward(geo, exit_)
    stations = [entry.centroid]
    c, tan = entry.centroid, inward
    baseline = max(1, int(round(TANGENT_BASELINE_M / station_m)))
    max_steps = int(geo.area_m2 / (2.0 * np.pi * clear_radius_m * station_m)) + 10
    for _ in range(max_steps):
        if float((exit_.centroid - c) @ outward) < 1.5 * station_m:
            break
        s_m = len(stations) * station_m
        first = _bore(geo, c + station_m * tan, tan, s_m)
        if first is None:  # the cut meets a portal: only the exit can be this close
            break
        back = stations[max(0, len(stations) - baseline)]
        chord = first.centroid - back
        chord /= np.linalg.norm(chord)
        second = _bore(geo, c + station_m * chord, chord, s_m) or first
        tan = second.centroid - back
        tan /= np.linalg.norm(tan)
        c = second.centroid
        stations.append(c)
    else:
        raise MeshTunnelError("no through-passage: the march from the entrance never reached the exit")
    stations.append(exit_.centroid)
    return _profile(np.array(stations), mesh, clear_radius_m)


def _inward(geo: _Edges, portal: _Loop) -> Array:
    """The portal's normal, pointing into the bore (toward the wall vertices beside it)."""
    near = geo.vertices[np.linalg.norm(geo.vertices - portal.centroid, axis=1) < 3.0 * portal.radius_m]
    n = portal.normal
    return n if float(((near - portal.centroid) @ n).sum()) >= 0.0 else -n


def _profile(stations: Array, mesh: trimesh.Trimesh, clear_radius_m: float) -> ProfileTunnel:
    """Each station's radius: its exact distance to the mesh (the largest ball about it the wall
    does not enter); then check the passage is wider than the vehicles."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(stations, axis=0), axis=1))])
    tri = np.asarray(mesh.triangles, dtype=float)
    edge = float(np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=-1)))
    radii = np.empty(len(stations))
    for i, c in enumerate(stations):
        # The nearest triangle has a vertex within (nearest vertex + longest edge): search those.
        dv = np.linalg.norm(tri - c, axis=-1).min(axis=1)
        near = tri[dv <= dv.min() + edge]
        radii[i] = math.sqrt(float(_triangle_d2(c[None, None, :], near[:, 0], near[:, 1], near[:, 2]).min()))
    worst = int(np.argmin(radii))
    if radii[worst] <= clear_radius_m:
        raise MeshTunnelError(
            f"no through-passage for a vehicle of radius {clear_radius_m:g} m: the bore narrows to "
            f"{radii[worst]:.2f} m {s[worst]:.1f} m from the entrance"
        )
    return ProfileTunnel(stations, radii)


def surface_distance(mesh: trimesh.Trimesh, points: Array, block: int = 64) -> Array:
    """Exact distance from each of ``points`` ``(P, 3)`` to the mesh's triangles, ``(P,)`` m.

    Brute force over every triangle (no spatial index: trimesh's needs rtree, which swarmgcs
    does not depend on); for measurements and tests, not the control loop.
    """
    tri = np.asarray(mesh.triangles, dtype=float)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    out = np.empty(len(points))
    for lo in range(0, len(points), block):
        p = np.asarray(points[lo : lo + block], float)[:, None, :]
        out[lo : lo + block] = np.sqrt(_triangle_d2(p, a, b, c).min(axis=1))
    return out


def _triangle_d2(p: Array, a: Array, b: Array, c: Array) -> Array:
    """Squared distance from ``p`` ``(P, 1, 3)`` to triangles ``a, b, c`` ``(F, 3)``: the
    minimum of the distance to the plane (where the foot is inside) and to the three edges."""
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    h = np.einsum("pfi,fi->pf", p - a, n)
    foot = p - h[..., None] * n
    inside = np.ones(h.shape, dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("pfi,fi->pf", np.cross(v - u, foot - u), n) >= 0.0
    best = np.where(inside, h * h, np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        uv = v - u
        t = np.clip(np.einsum("pfi,fi->pf", p - u, uv) / np.maximum(np.einsum("fi,fi->f", uv, uv), 1e-300), 0.0, 1.0)
        off = p - (u + t[..., None] * uv)
        best = np.minimum(best, np.einsum("pfi,pfi->pf", off, off))
    return best
