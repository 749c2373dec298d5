"""The world a mission flies in: tunnel, obstacles, vehicle size, and contact tests (§2.2.2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmgcs.world.obstacles import Obstacles
from swarmgcs.world.tunnel import Closest, TunnelGeometry

Array = NDArray[np.float64]


class Contacts(NamedTuple):
    """What each of N vehicles touches; every field ``(N,)``."""

    obstacle: NDArray[np.int64]  #: index of the nearest obstacle touched (‖p − c_j‖ < r_j + r_uav), or −1
    wall: NDArray[np.bool_]  #: d_wall ≤ r_uav while between the entrance and exit planes
    uav: NDArray[np.int64]  #: index of the nearest other vehicle touched (‖p_i − p_k‖ < 2 r_uav), or −1


class Clearances(NamedTuple):
    """Distances behind the contact tests, for metrics; fields ``(N,)``."""

    obstacle_centre_m: Array  #: min_j ‖p_i − c_j‖ (inf without obstacles)
    obstacle_m: Array  #: min_j (‖p_i − c_j‖ − r_j − r_uav): negative means contact
    wall_m: Array  #: d_wall − r_uav where in section, +inf outside the tunnel's length
    uav_separation_m: Array  #: min_k ‖p_i − p_k‖, centre to centre (inf for one vehicle)


@dataclass(frozen=True)
class World:
    """Tunnel + obstacles + vehicle radius (§2.2, §3.1.2: r_uav = 0.5 m)."""

    tunnel: TunnelGeometry  #: the analytic tunnel or one fitted to a mesh
    obstacles: Obstacles
    uav_radius_m: float

    def clearances(self, p: ArrayLike, closest: Closest | None = None) -> Clearances:
        """Clearances of vehicles ``p`` ``(N, 3)``; pass ``closest`` if already computed this tick."""
        p = np.asarray(p, float)
        n = p.shape[0]
        if len(self.obstacles):
            dc = self.obstacles.centre_distances(p)
            centre = dc.min(axis=-1)
            obst = (dc - self.obstacles.radii_m - self.uav_radius_m).min(axis=-1)
        else:
            centre = obst = np.full(n, np.inf)
        c = closest if closest is not None else self.tunnel.closest(p)
        wall = np.where(c.in_section, c.d_wall - self.uav_radius_m, np.inf)
        if n > 1:
            diff = p[:, None, :] - p[None, :, :]
            dv = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            np.fill_diagonal(dv, np.inf)
            sep = dv.min(axis=1)
        else:
            sep = np.full(n, np.inf)
        return Clearances(centre, obst, wall, sep)

    def contacts(self, p: ArrayLike, closest: Closest | None = None) -> Contacts:
        """Collision tests of §2.2.2 for vehicles ``p`` ``(N, 3)``."""
        p = np.asarray(p, float)
        n = p.shape[0]
        obstacle = np.full(n, -1, dtype=np.int64)
        if len(self.obstacles):
            gap = self.obstacles.centre_distances(p) - self.obstacles.radii_m - self.uav_radius_m
            nearest = np.argmin(gap, axis=-1)
            hit = gap[np.arange(n), nearest] < 0.0
            obstacle[hit] = nearest[hit]
        c = closest if closest is not None else self.tunnel.closest(p)
        wall = c.in_section & (c.d_wall <= self.uav_radius_m)
        uav = np.full(n, -1, dtype=np.int64)
        if n > 1:
            diff = p[:, None, :] - p[None, :, :]
            dv = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            np.fill_diagonal(dv, np.inf)
            nearest_v = np.argmin(dv, axis=1)
            hit_v = dv[np.arange(n), nearest_v] < 2.0 * self.uav_radius_m
            uav[hit_v] = nearest_v[hit_v]
        return Contacts(obstacle, wall, uav)
