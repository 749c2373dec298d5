"""Frames reported over MAVLink, velocity/position targets, and command edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_bridge.mav import mavlink as M
from swarmgcs.world.frames import GeoOrigin, geodetic_to_mission

from .helpers import Driver, ap_cfg, px4_cfg

VEL_ONLY = 0x0DC7  # ignore position, acceleration, yaw
POS_VEL = 0x0DC0  # position + velocity
ORIGIN = GeoOrigin(lat_deg=-33.9, lon_deg=151.2, alt_m=30.0, x_bearing_deg=30.0)


def _px4_offboard(d: Driver, sysid: int = 1) -> None:
    d.heartbeat(sysid=sysid)
    assert d.command(176, 1, 6, 0, sysid=sysid).result == 0
    d.run(0.3, every=lambda: d.accel((0, 0, 0), sysid=sysid))
    assert d.command(400, 1, sysid=sysid).result == 0


def test_local_and_global_positions_follow_each_vehicles_home_and_the_bearing():
    homes = ((0.0, 0.0, 0.0), (10.0, 4.0, 0.0))
    d = Driver(px4_cfg(count=2, homes_m=homes, origin=ORIGIN), links=(0,))
    _px4_offboard(d, 2)
    d.run(3.0, every=lambda: d.setpoint(0x0DF8, pos=(3.0, 1.0, -4.0), sysid=2))
    d.run(6.0, every=lambda: d.setpoint(0x0DF8, pos=(3.0, 1.0, -4.0), sysid=2))
    ap = d.vehicle(2)
    true = np.array(ap.position_m)
    # LOCAL_NED of vehicle 2 is relative to *its* home; mission +x points 30° east of north.
    rel = true - np.array(homes[1])
    b = math.radians(30.0)
    north = rel[0] * math.cos(b) + rel[1] * math.sin(b)  # mission y is left of x
    east = rel[0] * math.sin(b) - rel[1] * math.cos(b)
    n, _ = ap.ned()
    assert n == pytest.approx((north, east, -rel[2]), abs=1e-6)
    assert n == pytest.approx((3.0, 1.0, -4.0), abs=0.05)
    msgs = d.send(M.MAVLink_command_long_message(2, 1, 512, 0, 33, 0, 0, 0, 0, 0, 0), sysid=2)
    gpi = d.last("GLOBAL_POSITION_INT", msgs)
    back = geodetic_to_mission(gpi.lat / 1e7, gpi.lon / 1e7, gpi.alt / 1000.0, ORIGIN)
    assert back == pytest.approx(true, abs=0.02)
    assert gpi.relative_alt == pytest.approx(4000, abs=60)
    homes_reported = []
    for sysid in (1, 2):
        msgs = d.send(M.MAVLink_command_long_message(sysid, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0), sysid=sysid)
        h = d.last("HOME_POSITION", msgs)
        homes_reported.append(geodetic_to_mission(h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1000.0, ORIGIN))
    assert homes_reported[0] == pytest.approx(homes[0], abs=0.02)
    assert homes_reported[1] == pytest.approx(homes[1], abs=0.02)


def test_px4_velocity_setpoint_flies_at_that_velocity():
    d = Driver(px4_cfg())
    _px4_offboard(d)
    d.run(5.0, every=lambda: d.setpoint(VEL_ONLY, vel=(2.0, -1.0, -0.5)))
    _, v = d.vehicle().ned()
    assert v == pytest.approx((2.0, -1.0, -0.5), abs=0.02)


def test_ardupilot_velocity_target_times_out_and_brakes():
    d = Driver(ap_cfg())
    d.heartbeat()
    d.command(176, 1, 4)
    d.command(400, 1)
    d.command(22, 0, 0, 0, 0, 0, 0, 5.0)
    d.run(9.0)
    d.run(3.0, every=lambda: d.setpoint(VEL_ONLY, vel=(3.0, 0.0, 0.0)))
    ap = d.vehicle()
    assert ap.velocity_m[0] == pytest.approx(3.0, abs=0.05)
    last = ap.last_setpoint_s
    d.run(3.0 + 4.0)
    assert [t for t, w in ap.events if w == "guid_timeout"] == [pytest.approx(last + 3.0 + 0.01, abs=0.011)]
    assert math.hypot(*ap.velocity_m) < 0.05 and ap.mode_name == "GUIDED"


def test_ardupilot_position_velocity_target():
    d = Driver(ap_cfg())
    d.heartbeat()
    d.command(176, 1, 4)
    d.command(400, 1)
    d.command(22, 0, 0, 0, 0, 0, 0, 5.0)
    d.run(9.0)
    d.run(10.0, every=lambda: d.setpoint(POS_VEL, pos=(6.0, 2.0, -5.0), vel=(0.0, 0.0, 0.0)))
    n, _ = d.vehicle().ned()
    assert n == pytest.approx((6.0, 2.0, -5.0), abs=0.1)


@pytest.mark.parametrize("cfg", [px4_cfg, ap_cfg], ids=["px4", "ardupilot"])
def test_disarm_in_air_needs_force_then_vehicle_falls(cfg):
    d = Driver(cfg())
    if cfg is px4_cfg:
        _px4_offboard(d)
        d.run(5.0, every=lambda: d.setpoint(0x0DF8, pos=(0, 0, -4.0)))
    else:
        d.heartbeat()
        d.command(176, 1, 4)
        d.command(400, 1)
        d.command(22, 0, 0, 0, 0, 0, 0, 4.0)
        d.run(8.0)
    ap = d.vehicle()
    assert ap.position_m[2] > 3.5
    assert d.command(400, 0).result == M.MAV_RESULT_DENIED and ap.armed
    assert d.command(400, 0, 21196).result == 0 and not ap.armed
    d.run(0.5)
    assert ap.velocity_m[2] == pytest.approx(-9.80665 * 0.5, abs=0.1)  # free fall
    d.run(1.0)
    assert ap.landed


def test_ardupilot_takeoff_command_int_frames():
    d = Driver(ap_cfg())
    d.command(176, 1, 4)
    d.command(400, 1)
    amsl = d.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL, 22, 0, 0, 0, 0, 0, 0, 0, 0, 500.0))
    assert d.last("COMMAND_ACK", amsl).result == M.MAV_RESULT_DENIED
    rel = d.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 22, 0, 0, 0, 0, 0, 0, 0, 0, 3.0))
    assert d.last("COMMAND_ACK", rel).result == 0
    d.run(6.0)
    assert d.vehicle().position_m[2] == pytest.approx(3.0, abs=0.1)


def test_unknown_params_get_no_reply_and_request_data_stream_stops():
    d = Driver(ap_cfg())
    assert d.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1)) == []
    assert d.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, M.MAV_PARAM_TYPE_REAL32)) == []
    d.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_ALL, 5, 1))
    assert any(m.get_type() == "ATTITUDE" for m in d.run(1.0))
    d.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0))
    assert {m.get_type() for m in d.run(2.0)} == {"HEARTBEAT"}


def test_px4_ignores_request_data_stream_and_set_mode_is_acked():
    d = Driver(px4_cfg())
    before = len(d.vehicle().links[0].streams)
    d.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0))
    assert len(d.vehicle().links[0].streams) == before
    msgs = d.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 6 << 24))
    assert d.last("COMMAND_ACK", msgs).result == 0 and d.vehicle().mode_name == "AUTO.LAND"


def test_px4_auto_disarms_if_armed_and_never_takes_off():
    d = Driver(px4_cfg(params=(("COM_DISARM_PRFLT", 3.0),)))
    assert d.command(400, 1).result == 0
    d.run(2.9)
    assert d.vehicle().armed
    d.run(0.2)
    assert not d.vehicle().armed


def test_px4_plant_delay_and_lag_shape_the_response():
    """The default plant is PX4 SIH's fit: 0.13 s delay, then a 0.06 s lag (gain 1.03)."""
    d = Driver(px4_cfg())
    _px4_offboard(d)
    d.run(2.0, every=lambda: d.accel((0, 0, -1.0)))  # climbing: now airborne
    d.run(1.0, every=lambda: d.accel((0, 0, 0.0)), every_s=0.01)
    f = d.sim.fleet
    t0 = d.sim.now_s
    d.run(0.12, every=lambda: d.accel((2.0, 0, 0.0)), every_s=0.01)
    assert abs(f.a[0, 0] + f.v[0, 0]) < 0.05  # not arrived yet (drag 1 /s on the residual v)
    d.run(0.07, every=lambda: d.accel((2.0, 0, 0.0)), every_s=0.01)
    assert d.sim.now_s - t0 == pytest.approx(0.19)
    assert f.a[0, 0] + f.v[0, 0] == pytest.approx(2.0 * 1.03 * (1 - math.exp(-1.0)), abs=0.1)
