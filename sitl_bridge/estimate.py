"""What the swarm's autopilots report about themselves, computed once per step for all.

The position estimate (truth + seeded white noise, σ ``position_noise_m``) converted to each
vehicle's LOCAL_NED (origin = its own home) and to geodetic coordinates, plus velocity and
acceleration in NED. Conversions go through :mod:`swarmgcs.world.frames` (the only place frames
are converted), vectorised over the fleet: one call per step instead of one per message.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmgcs.world.frames import GeoOrigin, NedFrame, mission_to_geodetic

from .vehicle import Fleet

Array = NDArray[np.float64]


class SwarmEstimate:
    """Lazily recomputed when the fleet's step counter moves on."""

    def __init__(self, fleet: Fleet, homes_m: Array, origin: GeoOrigin) -> None:
        self.fleet = fleet
        self.homes = np.asarray(homes_m, dtype=float)
        self.origin = origin
        self._rot = NedFrame((0.0, 0.0, 0.0), origin.x_bearing_deg)  # rotation only
        self._stamp = -1
        self.pos_ned = np.zeros_like(self.homes)
        self.vel_ned = np.zeros_like(self.homes)
        self.acc_ned = np.zeros_like(self.homes)
        self.geo = np.zeros_like(self.homes)  # lat_deg, lon_deg, alt_m AMSL

    def refresh(self) -> None:
        f = self.fleet
        if self._stamp == f.steps:
            return
        self._stamp = f.steps
        measured = f.measured_positions()
        self.pos_ned = self._rot.vector_to_ned(measured - self.homes)
        self.vel_ned = self._rot.vector_to_ned(f.v)
        self.acc_ned = self._rot.vector_to_ned(f.a)
        lat, lon, alt = mission_to_geodetic(measured, self.origin)
        self.geo = np.stack([lat, lon, alt], axis=-1)
