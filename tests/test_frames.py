"""Frame conversions: mission ↔ geodetic ↔ each vehicle's LOCAL_NED (the one place they happen)."""

import numpy as np
from numpy.testing import assert_allclose

from swarmgcs.world.frames import GeoOrigin, NedFrame, geodetic_to_mission, mission_to_geodetic

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0, 0.0)


def test_geodetic_round_trip_is_exact():
    p = np.array([[0.0, 0.0, 0.0], [100.0, -50.0, 20.0], [-300.0, 250.0, -5.0]])
    for bearing in (0.0, 37.0, -90.0):
        o = GeoOrigin(ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m, bearing)
        assert_allclose(geodetic_to_mission(*mission_to_geodetic(p, o), o), p, atol=1e-6)


def test_one_metre_north_is_one_metre_of_mission_x_at_bearing_zero():
    lat, lon, alt = mission_to_geodetic(np.array([1.0, 0.0, 0.0]), ORIGIN)
    # 1 m of latitude = 1/(R·π/180) degrees (PX4's spherical projection)
    assert_allclose(lat - ORIGIN.lat_deg, np.degrees(1.0 / 6371000.0), rtol=1e-6)
    assert_allclose(lon, ORIGIN.lon_deg, atol=1e-12)
    assert_allclose(alt, ORIGIN.alt_m)


def test_mission_y_is_left_of_x():
    # bearing 0: x north, y left of north = west, so +y has a smaller longitude
    _, lon, _ = mission_to_geodetic(np.array([0.0, 10.0, 0.0]), ORIGIN)
    assert lon < ORIGIN.lon_deg
    # bearing 90: x east, y left of east = north
    o = GeoOrigin(ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m, 90.0)
    lat, lon, _ = mission_to_geodetic(np.array([0.0, 10.0, 0.0]), o)
    assert lat > ORIGIN.lat_deg and abs(lon - ORIGIN.lon_deg) < 1e-9


def test_ned_vectors_map_to_mission_axes():
    f = NedFrame((0.0, 0.0, 0.0), x_bearing_deg=0.0)
    assert_allclose(f.vector_to_mission([1, 0, 0]), [1, 0, 0], atol=1e-12)  # north = +x
    assert_allclose(f.vector_to_mission([0, 1, 0]), [0, -1, 0], atol=1e-12)  # east = right = −y
    assert_allclose(f.vector_to_mission([0, 0, 1]), [0, 0, -1], atol=1e-12)  # down = −z
    g = NedFrame((0.0, 0.0, 0.0), x_bearing_deg=90.0)
    assert_allclose(g.vector_to_mission([0, 1, 0]), [1, 0, 0], atol=1e-12)  # east = +x


def test_each_vehicle_has_its_own_origin():
    home_a = mission_to_geodetic(np.array([0.0, 0.0, 0.0]), ORIGIN)
    home_b = mission_to_geodetic(np.array([30.0, -12.0, 2.0]), ORIGIN)
    fa = NedFrame.from_geodetic_home(*[float(x) for x in home_a], ORIGIN)
    fb = NedFrame.from_geodetic_home(*[float(x) for x in home_b], ORIGIN)
    target = np.array([40.0, 5.0, 20.0])
    # Both vehicles see the same mission point at different NED coordinates ...
    ned_a, ned_b = fa.position_to_ned(target), fb.position_to_ned(target)
    # the difference is home_b − home_a in NED: mission (30, −12, 2) is 30 m north, 12 m east, 2 m up
    assert_allclose(ned_a - ned_b, [30.0, 12.0, -2.0], atol=1e-6)
    # ... and each maps back to it.
    assert_allclose(fa.position_to_mission(ned_a), target, atol=1e-9)
    assert_allclose(fb.position_to_mission(ned_b), target, atol=1e-9)
