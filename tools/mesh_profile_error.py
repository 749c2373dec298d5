"""How far the fitted profile's wall distance is from the mesh's true one (issue 15, part 4).

For each generated mesh (swarmgcs.world.mesh_shapes), random points inside the fitted bore:
``d_wall`` of the profile (R(t*) − d_tunnel) against the exact distance to the mesh's triangles.
Positive ``fit − true`` would be unsafe (the wall nearer than the controller thinks). Also the
cost of one 5-vehicle query each way.

    python3 tools/mesh_profile_error.py [--points 2000] [--station-m 0.5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarmgcs.world import mesh_tunnel
from swarmgcs.world.mesh_shapes import bent_pipe, drift


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--station-m", type=float, default=mesh_tunnel.STATION_M)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    for name, mesh in (("bent pipe", bent_pipe()), ("drift", drift())):
        t0 = time.perf_counter()
        prof = mesh_tunnel.extract_profile(mesh, 0.5, args.station_m)
        extract_s = time.perf_counter() - t0
        t = rng.uniform(0.02, 0.98, args.points)
        _, lat, up = prof.frame(t)
        th = rng.uniform(0, 2 * np.pi, args.points)
        rho = prof.radius(t) * np.sqrt(rng.uniform(0, 1, args.points))
        p = prof.centreline(t) + rho[:, None] * (np.cos(th)[:, None] * lat + np.sin(th)[:, None] * up)
        fit = prof.closest(p).d_wall
        true = mesh_tunnel.surface_distance(mesh, p)
        err = fit - true
        n = 200
        t0 = time.perf_counter()
        for _ in range(n):
            prof.closest(p[:5])
        fit_us = (time.perf_counter() - t0) / n * 1e6
        t0 = time.perf_counter()
        for _ in range(5):
            mesh_tunnel.surface_distance(mesh, p[:5])
        mesh_ms = (time.perf_counter() - t0) / 5 * 1e3
        print(
            f"{name}: {len(mesh.faces)} faces, {len(prof.radii_m)} stations, extraction {extract_s:.2f} s; "
            f"fit - true wall distance over {args.points} points: max {err.max():+.3f} m, "
            f"mean {err.mean():+.3f} m, p5 {np.percentile(err, 5):+.3f} m; "
            f"5-vehicle query: profile {fit_us:.0f} us, mesh (brute force) {mesh_ms:.1f} ms"
        )


if __name__ == "__main__":
    main()
