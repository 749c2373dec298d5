"""The ground station's sans-IO MAVLink link, driven by hand-built vehicle messages (no sockets)."""

import struct

import numpy as np
import pytest
from numpy.testing import assert_allclose

from swarmgcs.mavlink.codec import Codec, mavlink
from swarmgcs.mavlink.link import ACCEL_ONLY_TYPE_MASK, VehicleLink
from swarmgcs.world.frames import GeoOrigin, NedFrame, mission_to_geodetic

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0, 0.0)


class FakeVehicle:
    """The vehicle side: encodes what an autopilot would send, decodes what the link sent."""

    def __init__(self, sysid=1, compid=1, autopilot=mavlink.MAV_AUTOPILOT_PX4):
        self.codec = Codec(sysid, compid)
        self.autopilot = autopilot

    def heartbeat(self, custom_mode=0, armed=False):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return self.codec.encode(
            self.codec.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR, self.autopilot, base, custom_mode, mavlink.MAV_STATE_STANDBY
            )
        )

    def ack(self, command, result, target=255):
        return self.codec.encode(self.codec.mav.command_ack_encode(command, result, 0, 0, target, 190))

    def text(self, s):
        return self.codec.encode(self.codec.mav.statustext_encode(mavlink.MAV_SEVERITY_CRITICAL, s.encode()))

    def decode(self, chunks):
        return [m for c in chunks for m in self.codec.decode(c)]


@pytest.fixture()
def pair():
    link = VehicleLink("udpin:127.0.0.1:14540", ORIGIN)
    vehicle = FakeVehicle()
    link.receive(vehicle.heartbeat(), 0.0)
    return link, vehicle


def test_binds_to_the_first_autopilot_and_ignores_others():
    link = VehicleLink("x", ORIGIN)
    gcs = Codec(250, 190)
    link.receive(gcs.encode(gcs.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0)), 0.0)
    assert link.target is None  # another ground station is not a vehicle
    link.receive(FakeVehicle(sysid=7).heartbeat(custom_mode=6 << 16), 1.0)
    assert link.target == (7, 1) and link.telemetry.custom_mode == 6 << 16
    link.receive(FakeVehicle(sysid=8).heartbeat(custom_mode=1 << 16, armed=True), 2.0)
    assert link.telemetry.custom_mode == 6 << 16 and not link.telemetry.armed  # sysid 8 ignored
    assert link.ignored_foreign == 1


def test_gcs_heartbeat_at_1_hz(pair):
    link, vehicle = pair
    sent = []
    for k in range(0, 300):
        link.poll(k * 0.01)
        sent += vehicle.decode(link.take_outgoing())
    hb = [m for m in sent if m.get_type() == "HEARTBEAT"]
    assert len(hb) == 3 and all(m.type == mavlink.MAV_TYPE_GCS for m in hb)


def test_command_accepted(pair):
    link, vehicle = pair
    req = link.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), 0.0)
    (cmd,) = vehicle.decode(link.take_outgoing())
    assert cmd.get_type() == "COMMAND_LONG" and cmd.target_system == 1 and cmd.param1 == 1.0
    link.receive(vehicle.ack(400, mavlink.MAV_RESULT_ACCEPTED), 0.1)
    assert req.state == "done"


def test_command_refused_carries_the_autopilots_reason(pair):
    link, vehicle = pair
    req = link.command_long(400, (1.0,), 0.0, label="ARM")
    link.receive(vehicle.text("Arm: Need Position Estimate"), 0.05)
    link.receive(vehicle.ack(400, mavlink.MAV_RESULT_FAILED), 0.1)
    assert req.state == "failed"
    assert req.error == "udpin:127.0.0.1:14540: ARM refused: MAV_RESULT_FAILED (Arm: Need Position Estimate)"


def test_command_retried_then_fails_with_timeout(pair):
    link, vehicle = pair
    req = link.command_long(400, (1.0,), 0.0, label="ARM", timeout_s=0.5, retries=3)
    confirmations = [m.confirmation for m in vehicle.decode(link.take_outgoing()) if m.get_type() == "COMMAND_LONG"]
    t = 0.0
    while not req.done and t < 10:
        t = round(t + 0.01, 2)
        link.poll(t)
        confirmations += [
            m.confirmation for m in vehicle.decode(link.take_outgoing()) if m.get_type() == "COMMAND_LONG"
        ]
    assert confirmations == [0, 1, 2, 3]  # first try + 3 retries, confirmation counting up
    assert req.state == "failed" and "no answer after 4 tries" in req.error
    assert t == pytest.approx(2.0)  # 4 × 0.5 s


def test_ack_from_another_system_or_for_another_command_is_ignored(pair):
    link, vehicle = pair
    req = link.command_long(400, (1.0,), 0.0)
    link.take_outgoing()
    link.receive(FakeVehicle(sysid=2).ack(400, 0), 0.1)
    link.receive(vehicle.ack(176, 0), 0.1)
    link.receive(vehicle.ack(400, 0, target=42), 0.1)  # addressed to another GCS
    assert not req.done
    link.receive(vehicle.ack(400, mavlink.MAV_RESULT_IN_PROGRESS), 0.2)
    link.poll(1.0)  # IN_PROGRESS extended the deadline: no retry yet
    assert "COMMAND_LONG" not in [m.get_type() for m in vehicle.decode(link.take_outgoing())]


def _param_value(vehicle, name, wire, ptype):
    return vehicle.codec.encode(vehicle.codec.mav.param_value_encode(name.encode(), wire, ptype, 100, 3))


def test_param_set_bytewise_for_px4(pair):
    link, vehicle = pair
    link.param_encoding = "bytewise"
    req = link.param_set("COM_OBL_RC_ACT", 5, mavlink.MAV_PARAM_TYPE_INT32, 0.0)
    (msg,) = vehicle.decode(link.take_outgoing())
    assert struct.unpack("<i", struct.pack("<f", msg.param_value))[0] == 5  # the int's bits, not 5.0
    link.receive(_param_value(vehicle, "COM_OBL_RC_ACT", msg.param_value, mavlink.MAV_PARAM_TYPE_INT32), 0.1)
    assert req.state == "done" and link.telemetry.params["COM_OBL_RC_ACT"] == 5.0


def test_param_set_cast_and_refused_value(pair):
    link, vehicle = pair
    req = link.param_set("GUID_TIMEOUT", 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 0.0)
    (msg,) = vehicle.decode(link.take_outgoing())
    assert msg.param_value == 1.0
    link.receive(_param_value(vehicle, "GUID_TIMEOUT", 3.0, mavlink.MAV_PARAM_TYPE_REAL32), 0.1)
    assert req.state == "failed" and "kept 3" in req.error


def test_accel_setpoint_is_acceleration_only_in_ned(pair):
    link, vehicle = pair
    link.accel_setpoint(np.array([1.0, 2.0, 3.0]), 1.5)  # mission: forward 1, left 2, up 3
    (m,) = vehicle.decode(link.take_outgoing())
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert m.type_mask == ACCEL_ONLY_TYPE_MASK == 3135 and m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert (m.target_system, m.target_component) == (1, 1)
    assert_allclose([m.afx, m.afy, m.afz], [1.0, -2.0, -3.0], atol=1e-6)  # N = x, E = −y, D = −z (bearing 0)


def test_origin_from_gps_global_origin_and_home_position():
    origin_m = np.array([5.0, -3.0, 0.0])
    lat, lon, alt = (float(x) for x in mission_to_geodetic(origin_m, ORIGIN))
    vehicle = FakeVehicle()
    # 1) from HOME_POSITION: home at local NED (1, 2, −0.5) of the EKF origin
    link = VehicleLink("x", ORIGIN)
    link.receive(vehicle.heartbeat(), 0.0)
    home_m = origin_m + NedFrame((0, 0, 0), 0.0).vector_to_mission([1.0, 2.0, -0.5])
    hlat, hlon, halt = (float(x) for x in mission_to_geodetic(home_m, ORIGIN))
    link.receive(
        vehicle.codec.encode(
            vehicle.codec.mav.home_position_encode(
                int(hlat * 1e7), int(hlon * 1e7), int(halt * 1000), 1.0, 2.0, -0.5, [1, 0, 0, 0], 0, 0, 0
            )
        ),
        0.1,
    )
    assert_allclose(link.frame.home_m, origin_m, atol=0.02)  # degE7 and mm quantisation
    # 2) GPS_GLOBAL_ORIGIN takes precedence
    link.receive(
        vehicle.codec.encode(
            vehicle.codec.mav.gps_global_origin_encode(int(lat * 1e7), int(lon * 1e7), int(alt * 1000))
        ),
        0.2,
    )
    assert_allclose(link.frame.home_m, origin_m, atol=0.02)
    # telemetry into the mission frame through that origin
    link.receive(
        vehicle.codec.encode(vehicle.codec.mav.local_position_ned_encode(100, 10.0, 0.0, -20.0, 1.0, 0.0, 0.0)), 0.3
    )
    p, v = link.state_m()
    assert_allclose(p, origin_m + [10.0, 0.0, 20.0], atol=0.02)
    assert_allclose(v, [1.0, 0.0, 0.0], atol=1e-6)
    assert link.telemetry_age_s(0.8) == pytest.approx(0.5)


@pytest.mark.parametrize("datagram", [True, False])
def test_garbage_never_raises_and_the_link_recovers(pair, datagram):
    link, vehicle = pair
    rng = np.random.default_rng(0)
    good = vehicle.heartbeat(custom_mode=6 << 16)
    for k in range(2000):
        junk = bytes(rng.integers(0, 256, rng.integers(1, 300), dtype=np.uint8))
        if k % 3 == 0:  # also corrupt real frames: a flipped byte, a truncation
            junk = bytearray(good)
            junk[rng.integers(0, len(junk))] ^= 0xFF
            junk = bytes(junk[: rng.integers(1, len(junk) + 1)])
        link.receive(junk, 1.0, datagram=datagram)
    # a datagram link is whole again at once; a stream resynchronises within a frame or two
    for k in range(1 if datagram else 3):
        link.receive(good, 2.0 + k, datagram=datagram)
    assert link.telemetry.heartbeat_s is not None and link.telemetry.heartbeat_s >= 2.0
    assert link.telemetry.custom_mode == 6 << 16
    assert link.codec.bad_frames > 0


def test_timesync_measures_round_trip_and_clock_offset(pair):
    link, vehicle = pair
    vehicle_boot = 100.0  # the vehicle's clock reads 100 s when ours reads 0
    for k in range(3):
        t = 10.0 * k
        link.poll(t)
        sync = [m for m in vehicle.decode(link.take_outgoing()) if m.get_type() == "TIMESYNC"]
        assert len(sync) == 1 and sync[0].tc1 == 0
        rtt = 0.2 if k != 1 else 0.05  # the shortest round trip gives the offset
        reply_at_vehicle = t + rtt / 2 + vehicle_boot
        reply = vehicle.codec.encode(vehicle.codec.mav.timesync_encode(int(reply_at_vehicle * 1e9), sync[0].ts1))
        link.receive(reply, t + rtt)
    assert link.telemetry.rtt_s == pytest.approx(0.05)
    assert link.telemetry.clock_offset_s == pytest.approx(-vehicle_boot, abs=1e-6)
    # a vehicle's own TIMESYNC request is answered with our time
    link.receive(vehicle.codec.encode(vehicle.codec.mav.timesync_encode(0, 123)), 40.0)
    (ans,) = [m for m in vehicle.decode(link.take_outgoing()) if m.get_type() == "TIMESYNC"]
    assert ans.ts1 == 123 and ans.tc1 == int(40.0 * 1e9)
