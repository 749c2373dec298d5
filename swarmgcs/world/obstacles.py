"""Spherical obstacles (§2.2.2) and the seeded generator of the article's layout (§3.1.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmgcs.world.tunnel import TunnelGeometry

Array = NDArray[np.float64]

#: Rejection-sampling attempts per obstacle before the generator gives up. With Table 1's layout
#: the densest band (5 in 40–60 m) rejects well under 10 % of draws, so 1000 is never reached
#: unless a mission asks for an impossible layout, which then fails with a clear error.
_MAX_ATTEMPTS = 1000


@dataclass(frozen=True)
class ObstacleBand:
    """``count`` obstacles placed uniformly in arc length ``[from_m, to_m]`` from the entrance."""

    count: int
    from_m: float
    to_m: float


@dataclass(frozen=True)
class Obstacles:
    """Spheres ``‖x − c_j‖ ≤ r_j`` (§2.2.2). ``centres_m`` ``(M, 3)``, ``radii_m`` ``(M,)``."""

    centres_m: Array
    radii_m: Array

    def __len__(self) -> int:
        return int(self.radii_m.shape[0])

    def centre_distances(self, p: ArrayLike) -> Array:
        """Centre distances ``‖p_i − c_j‖``, ``(..., N, M)`` for ``p`` ``(..., N, 3)``."""
        p = np.asarray(p, float)
        c = self.centres_m
        # p − c written a coordinate at a time: the broadcast's subtractions, C-contiguous as
        # the broadcast's, without its slow inner loop over the 3-vector (a flight's metrics).
        diff = np.empty(np.broadcast_shapes(p.shape[:-1] + (1,), c.shape[:-1]) + (3,))
        for i in range(3):
            np.subtract(p[..., :, None, i], c[..., i], out=diff[..., i])
        return np.sqrt(np.einsum("...i,...i->...", diff, diff))

    def density(self, x: ArrayLike, sigma_m: float) -> Array:
        """Obstacle density ``ρ(x) = Σ_j exp(−‖x − c_j‖²/(2σ²))`` (§3.1.2), shape ``(...)``."""
        d = self.centre_distances(np.asarray(x, float)[..., None, :])[..., 0, :]
        return np.exp(-(d**2) / (2.0 * sigma_m**2)).sum(axis=-1)


class ObstacleLayoutError(ValueError):
    """The requested layout cannot be placed (bands too dense for the minimum spacing)."""


def generate_obstacles(
    tunnel: TunnelGeometry,
    bands: tuple[ObstacleBand, ...],
    radius_m: float,
    radial_fraction_max: float,
    min_spacing_m: float,
    seed: int,
) -> Obstacles:
    """Place the article's obstacle groups by seed (§3.1.2).

    Each obstacle's arc length from the entrance is uniform in its band (the spec's Choice: arc
    length along the centreline); its position in the cross-section is uniform over the disc of
    radius ``radial_fraction_max·R(t)`` about the centreline; draws closer than ``min_spacing_m``
    (centre to centre) to an earlier obstacle are rejected and redrawn. Deterministic in ``seed``
    (PCG64), independent of everything else the seed drives.
    """
    rng = np.random.Generator(np.random.PCG64([seed, 0x0B57AC1E]))
    centres: list[Array] = []
    for band in bands:
        for _ in range(band.count):
            for _attempt in range(_MAX_ATTEMPTS):
                s = rng.uniform(band.from_m, band.to_m)
                theta = rng.uniform(0.0, 2.0 * np.pi)
                u = rng.uniform()
                t = float(tunnel.param_at(s))
                rho = radial_fraction_max * float(tunnel.radius(t)) * np.sqrt(u)
                _, lat, up = tunnel.frame(t)
                c = tunnel.centreline(t) + rho * (np.cos(theta) * lat + np.sin(theta) * up)
                if all(np.linalg.norm(c - other) >= min_spacing_m for other in centres):
                    centres.append(c)
                    break
            else:
                raise ObstacleLayoutError(
                    f"cannot place {band.count} obstacles in {band.from_m}-{band.to_m} m "
                    f"at least {min_spacing_m} m apart"
                )
    arr = np.array(centres, dtype=float).reshape(-1, 3)
    return Obstacles(arr, np.full(arr.shape[0], float(radius_m)))
