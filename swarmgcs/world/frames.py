"""Frame conversions: the mission frame, geodetic coordinates and each vehicle's LOCAL_NED.

This module is the only place the project converts between frames (design rule 3).

- **Mission frame** (the article's): x along the tunnel, y left, z up, metres, anchored at a
  geodetic origin; its x axis points along ``x_bearing_deg`` (clockwise from true north).
- **LOCAL_NED** of a vehicle: north, east, down from that vehicle's own EKF origin (its home,
  where it booted), as PX4 and ArduPilot report it. Each vehicle has its own.
- **Geodetic**: WGS-84 latitude/longitude in degrees and altitude AMSL in metres, projected
  onto the local tangent plane with the azimuthal equidistant projection PX4 uses
  (``MapProjection::project``); over a few hundred metres it agrees with ArduPilot's flat-earth
  ``get_distance_NE`` to well under a millimetre.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Earth radius PX4's projection uses (``CONSTANTS_RADIUS_OF_EARTH``), m.
EARTH_RADIUS_M = 6371000.0


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic anchor of the mission frame: where mission (0, 0, 0) is and where x points."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    x_bearing_deg: float = 0.0


def _project(lat_deg: Array, lon_deg: Array, ref_lat_deg: float, ref_lon_deg: float) -> Array:
    """Azimuthal equidistant projection (PX4 ``MapProjection::project``): returns ``(..., 2)`` N, E in m."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    rlat = np.radians(ref_lat_deg)
    rlon = np.radians(ref_lon_deg)
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    cos_dlon = np.cos(lon - rlon)
    arg = np.clip(np.sin(rlat) * sin_lat + np.cos(rlat) * cos_lat * cos_dlon, -1.0, 1.0)
    c = np.arccos(arg)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(np.abs(c) > 1e-12, c / np.sin(c), 1.0)
    north = k * (np.cos(rlat) * sin_lat - np.sin(rlat) * cos_lat * cos_dlon) * EARTH_RADIUS_M
    east = k * cos_lat * np.sin(lon - rlon) * EARTH_RADIUS_M
    return np.stack([north, east], axis=-1)


def _reproject(north_m: Array, east_m: Array, ref_lat_deg: float, ref_lon_deg: float) -> tuple[Array, Array]:
    """Inverse of :func:`_project` (PX4 ``MapProjection::reproject``): degrees lat, lon."""
    rlat = np.radians(ref_lat_deg)
    rlon = np.radians(ref_lon_deg)
    x = np.asarray(north_m, dtype=float) / EARTH_RADIUS_M
    y = np.asarray(east_m, dtype=float) / EARTH_RADIUS_M
    c = np.hypot(x, y)
    sin_c, cos_c = np.sin(c), np.cos(c)
    with np.errstate(invalid="ignore", divide="ignore"):
        lat = np.where(
            c > 1e-15,
            np.arcsin(np.clip(cos_c * np.sin(rlat) + (x * sin_c * np.cos(rlat)) / np.where(c > 1e-15, c, 1.0), -1, 1)),
            rlat,
        )
        lon = np.where(
            c > 1e-15,
            rlon + np.arctan2(y * sin_c, c * np.cos(rlat) * cos_c - x * np.sin(rlat) * sin_c),
            rlon,
        )
    return np.degrees(lat), np.degrees(lon)


@functools.lru_cache(maxsize=256)
def _enu_to_mission_matrix(x_bearing_deg: float) -> Array:
    """3×3 rotation taking ENU vectors to mission-frame vectors (cached: conversions run at
    telemetry rate for every vehicle; read-only, so a cached matrix cannot be altered)."""
    b = np.radians(x_bearing_deg)
    x_axis = np.array([np.sin(b), np.cos(b), 0.0])  # mission x in ENU
    y_axis = np.array([-np.cos(b), np.sin(b), 0.0])  # mission y (left of x) in ENU
    z_axis = np.array([0.0, 0.0, 1.0])
    m = np.stack([x_axis, y_axis, z_axis])
    m.setflags(write=False)
    return m


@functools.lru_cache(maxsize=256)
def _ned_to_mission_matrix(x_bearing_deg: float) -> Array:
    m = _enu_to_mission_matrix(x_bearing_deg) @ _NED_TO_ENU
    m.setflags(write=False)
    return m


_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def geodetic_to_mission(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, origin: GeoOrigin) -> Array:
    """Geodetic position(s) to the mission frame, ``(..., 3)`` m."""
    ne = _project(np.asarray(lat_deg, float), np.asarray(lon_deg, float), origin.lat_deg, origin.lon_deg)
    up = np.asarray(alt_m, float) - origin.alt_m
    enu = np.stack([ne[..., 1], ne[..., 0], up], axis=-1)
    return enu @ _enu_to_mission_matrix(origin.x_bearing_deg).T


def mission_to_geodetic(p_m: ArrayLike, origin: GeoOrigin) -> tuple[Array, Array, Array]:
    """Mission-frame position(s) ``(..., 3)`` to ``(lat_deg, lon_deg, alt_m)``."""
    enu = np.asarray(p_m, float) @ _enu_to_mission_matrix(origin.x_bearing_deg)
    lat, lon = _reproject(enu[..., 1], enu[..., 0], origin.lat_deg, origin.lon_deg)
    return lat, lon, enu[..., 2] + origin.alt_m


@dataclass(frozen=True)
class NedFrame:
    """One vehicle's LOCAL_NED frame, expressed in the mission frame.

    ``home_m`` is the vehicle's NED origin (its EKF origin / home) in mission coordinates.
    The link layer builds one per vehicle from GPS_GLOBAL_ORIGIN / HOME_POSITION and uses it for
    every position, velocity and acceleration crossing the MAVLink boundary.
    """

    home_m: tuple[float, float, float]
    x_bearing_deg: float

    @classmethod
    def from_geodetic_home(cls, lat_deg: float, lon_deg: float, alt_m: float, origin: GeoOrigin) -> NedFrame:
        home = geodetic_to_mission(lat_deg, lon_deg, alt_m, origin)
        return cls(tuple(float(c) for c in home), origin.x_bearing_deg)  # type: ignore[arg-type]

    @classmethod
    def from_reference(
        cls, lat_deg: float, lon_deg: float, alt_m: float, ref_ned: ArrayLike, origin: GeoOrigin
    ) -> NedFrame:
        """The frame in which the geodetic point (lat, lon, alt) has LOCAL_NED coordinates ``ref_ned``.

        With ``ref_ned = 0`` that point is the EKF origin (GPS_GLOBAL_ORIGIN); HOME_POSITION gives
        home's geodetic position and its local x, y, z, from which the origin follows.
        """
        ref_m = geodetic_to_mission(lat_deg, lon_deg, alt_m, origin)
        rot = _enu_to_mission_matrix(origin.x_bearing_deg) @ _NED_TO_ENU
        home = ref_m - np.asarray(ref_ned, float) @ rot.T
        return cls(tuple(float(c) for c in home), origin.x_bearing_deg)  # type: ignore[arg-type]

    def _ned_to_mission(self) -> Array:
        return _ned_to_mission_matrix(self.x_bearing_deg)

    def vector_to_mission(self, ned: ArrayLike) -> Array:
        """NED vector(s) (velocity, acceleration) to mission-frame vector(s)."""
        return np.asarray(ned, float) @ self._ned_to_mission().T

    def vector_to_ned(self, vec_m: ArrayLike) -> Array:
        """Mission-frame vector(s) to NED vector(s)."""
        return np.asarray(vec_m, float) @ self._ned_to_mission()

    def position_to_mission(self, ned: ArrayLike) -> Array:
        """LOCAL_NED position(s) of this vehicle to the mission frame."""
        return self.vector_to_mission(ned) + np.asarray(self.home_m)

    def position_to_ned(self, p_m: ArrayLike) -> Array:
        """Mission-frame position(s) to this vehicle's LOCAL_NED."""
        return self.vector_to_ned(np.asarray(p_m, float) - np.asarray(self.home_m))
