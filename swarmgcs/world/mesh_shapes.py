"""Generated tunnel meshes (issue 15, part 4): a bent pipe with bumps, a rectangular drift.

Each is a ring of wall points at every station along a parabolic centreline in the horizontal
plane (the article's shape, shorter), joined into an open tube: watertight but for its two
portals, as :mod:`swarmgcs.world.mesh_tunnel` asks. The tests fly them; `tools/make_mesh_tunnel.py`
writes the example mission's.
"""

from __future__ import annotations

import numpy as np

from swarmgcs.world.tunnel import ring_mesh

#: Default rings of the generated meshes: 0.25 m apart, 48 points round each (a 60 m tunnel:
#: 23,040 triangles, 1.1 MB as binary STL).
_RING_STEP_M = 0.25
_RING_POINTS = 48


def _axis(start_m, length_m: float, bend_m: float, n: int):
    """Centreline points, unit lateral (left, horizontal) and their arc lengths at n stations."""
    u = np.linspace(0.0, 1.0, n)
    c = np.asarray(start_m, float) + np.stack([length_m * u, bend_m * 4.0 * u * (1.0 - u), 0.0 * u], axis=1)
    d = np.stack([np.full(n, length_m), bend_m * 4.0 * (1.0 - 2.0 * u), 0.0 * u], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    lat = np.cross([0.0, 0.0, 1.0], d)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    return c, lat, s


def bent_pipe(
    start_m=(10.0, 0.0, 20.0),
    length_m=60.0,
    bend_m=6.0,
    radius_m=12.0,
    bumps=((20.0, 0.5, 2.5), (38.0, 3.5, 2.0)),
    ring_step_m=_RING_STEP_M,
    ring_points=_RING_POINTS,
):
    """A pipe of ``radius_m`` bent by ``bend_m`` in y; ``bumps``: ``(s_m, theta_rad, height_m)``
    inward Gaussian bumps (2 m long, 0.6 rad wide)."""
    n = int(round(length_m / ring_step_m)) + 1
    c, lat, s = _axis(start_m, length_m, bend_m, n)
    up = np.array([0.0, 0.0, 1.0])
    theta = np.linspace(0.0, 2.0 * np.pi, ring_points, endpoint=False)
    r = np.full((n, ring_points), radius_m)
    for s_b, th_b, h in bumps:
        dth = np.angle(np.exp(1j * (theta[None, :] - th_b)))
        r -= h * np.exp(-(((s[:, None] - s_b) / 1.0) ** 2) - (dth / 0.3) ** 2)
    ring = np.cos(theta)[None, :, None] * lat[:, None, :] + np.sin(theta)[None, :, None] * up
    return ring_mesh(c[:, None, :] + r[..., None] * ring)


def drift(
    start_m=(10.0, 0.0, 20.0),
    length_m=60.0,
    bend_m=4.0,
    width_m=30.0,
    height_m=20.0,
    ring_step_m=_RING_STEP_M,
    ring_points=_RING_POINTS,
):
    """A mine drift: a rectangular ``width_m`` × ``height_m`` profile, its floor flat (horizontal)
    ``height_m/2`` below the centreline, bent by ``bend_m`` in y."""
    n = int(round(length_m / ring_step_m)) + 1
    c, lat, _ = _axis(start_m, length_m, bend_m, n)
    # Points round the rectangle, evenly by perimeter, counter-clockwise from the floor's middle.
    w, h = width_m / 2.0, height_m / 2.0
    corners = np.array([[0.0, -h], [w, -h], [w, h], [-w, h], [-w, -h], [0.0, -h]])
    seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    at = np.linspace(0.0, seg.sum(), ring_points, endpoint=False)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    yz = np.stack([np.interp(at, cum, corners[:, 0]), np.interp(at, cum, corners[:, 1])], axis=1)
    up = np.array([0.0, 0.0, 1.0])
    pts = c[:, None, :] + yz[None, :, 0, None] * lat[:, None, :] + yz[None, :, 1, None] * up
    return ring_mesh(pts)
