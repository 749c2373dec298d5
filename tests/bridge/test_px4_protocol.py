"""PX4 personality, driven sans-IO with pymavlink-encoded bytes."""

from __future__ import annotations

import math
import struct

import pytest

from sitl_bridge.config import DynamicsConfig
from sitl_bridge.mav import mavlink as M

from .helpers import ACCEL_ONLY, Driver, px4_cfg, px4_cm

OFFBOARD = px4_cm(6)
CMD_SET_MODE = M.MAV_CMD_DO_SET_MODE
TICK = 0.01


def offboard_armed(d: Driver, climb_to_m: float = 0.0) -> None:
    """DO_SET_MODE OFFBOARD, stream, arm; optionally climb to a height and hover."""
    d.heartbeat()
    assert d.command(CMD_SET_MODE, 1, 6, 0).result == M.MAV_RESULT_ACCEPTED
    d.run(0.3, every=lambda: d.accel((0, 0, 0)))
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    if climb_to_m > 0:
        d.run(8.0, every=lambda: d.setpoint(0x0DF8, pos=(0.0, 0.0, -climb_to_m)))
        assert abs(d.vehicle().position_m[2] - climb_to_m) < 0.05
        d.run(0.1, every=lambda: d.accel((0, 0, 0)))


def test_heartbeat_at_boot_is_px4_auto_loiter_standby():
    d = Driver(px4_cfg())
    msgs = d.run(1.05)
    hb = d.last("HEARTBEAT", msgs)
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode == 29 and hb.custom_mode == px4_cm(4, 3)
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    # PX4 streams from boot, LOCAL_POSITION_NED at the configured rate
    assert sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs) in (10, 11)
    assert d.last("HOME_POSITION", msgs) is not None


def test_offboard_while_disarmed_accepted_but_arming_needs_stream():
    d = Driver(px4_cfg())
    assert d.command(CMD_SET_MODE, 1, 6, 0).result == M.MAV_RESULT_ACCEPTED
    msgs = d.run(1.0)
    assert d.last("HEARTBEAT", msgs).base_mode == 1
    assert d.last("HEARTBEAT", msgs).custom_mode == OFFBOARD
    ack = d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert not d.vehicle().armed
    d.run(0.5, every=lambda: d.accel((0, 0, 0)))
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    msgs = d.run(1.0, every=lambda: d.accel((0, 0, 0)))
    hb = d.last("HEARTBEAT", msgs)
    assert hb.base_mode == 145 and hb.custom_mode == OFFBOARD


def test_zero_acceleration_hovers_negative_z_climbs():
    # The semantics on the ideal point mass (½·a·t² exactly); PX4 SIH's delay and drag are
    # checked against the real recording in test_replay_real_sitl.
    d = Driver(px4_cfg(dynamics=DynamicsConfig(plant="ideal")))
    offboard_armed(d)
    d.run(1.0, every=lambda: d.accel((0, 0, 0)))
    assert d.vehicle().landed and d.vehicle().position_m[2] == 0.0  # zero accel: no lift-off
    d.run(2.0, every=lambda: d.accel((0, 0, -1.0)))
    z = d.vehicle().position_m[2]
    assert z == pytest.approx(0.5 * 1.0 * 2.0**2, abs=0.05)
    v = d.vehicle().velocity_m[2]
    d.run(1.0, every=lambda: d.accel((0, 0, 0)))
    assert d.vehicle().velocity_m[2] == pytest.approx(v, abs=1e-9)  # hovers: keeps its velocity
    # LOCAL_POSITION_NED agrees (NED: z down)
    lpn = d.last("LOCAL_POSITION_NED")
    assert lpn.z == pytest.approx(-d.vehicle().position_m[2], abs=0.2)


def test_statustext_only_on_links_with_a_gcs_heartbeat():
    d = Driver(px4_cfg())
    d.command(CMD_SET_MODE, 1, 4, 6)  # AUTO.LAND: emits a mode STATUSTEXT
    assert d.texts() == []
    d.heartbeat(link=0)
    out = d.sim.receive(0, M.MAVLink_command_long_message(1, 1, CMD_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0).pack(d.gcs), 0)
    links_with_text = {link for _, link, data in out if b"Mode" in data}
    assert links_with_text == {0}


def test_integer_params_are_bytewise_and_settable():
    d = Driver(px4_cfg())
    d.send(M.MAVLink_param_request_read_message(1, 1, b"MAV_SYS_ID", -1))
    pv = d.last("PARAM_VALUE")
    assert pv.param_id == "MAV_SYS_ID" and pv.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 1
    d.send(M.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 2.5, M.MAV_PARAM_TYPE_REAL32))
    assert d.last("PARAM_VALUE").param_value == pytest.approx(2.5)
    raw5 = struct.unpack("<f", struct.pack("<i", 5))[0]
    d.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", raw5, M.MAV_PARAM_TYPE_INT32))
    assert d.vehicle().params["COM_OBL_RC_ACT"] == 5
    msgs = d.send(M.MAVLink_param_request_list_message(1, 1))
    assert len([m for m in msgs if m.get_type() == "PARAM_VALUE"]) == len(d.vehicle().params)


def test_takeoff_nan_uses_mis_takeoff_alt_then_loiters():
    d = Driver(px4_cfg())
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == 0
    d.run(6.0)
    ap = d.vehicle()
    assert ap.position_m[2] == pytest.approx(2.5, abs=0.15)
    assert ap.mode_name == "AUTO.LOITER" and ap.armed


def test_takeoff_param7_is_amsl():
    d = Driver(px4_cfg())
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    home_amsl = d.vehicle().home_geodetic[2]
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, home_amsl + 5.0)
    d.run(8.0)
    assert d.vehicle().position_m[2] == pytest.approx(5.0, abs=0.15)


@pytest.mark.parametrize("loss_t", [1.0, 0.5])
def test_offboard_loss_fires_after_com_of_loss_t(loss_t):
    d = Driver(px4_cfg(params=(("COM_OF_LOSS_T", loss_t),)))
    offboard_armed(d, climb_to_m=3.0)
    d.accel((0, 0, 0))
    last = d.sim.now_s
    d.run(loss_t + 0.5)
    fired = [t for t, _, text in d.vehicle().statustexts if text == "Failsafe activated"]
    assert len(fired) == 1
    assert abs(fired[0] - (last + loss_t)) <= TICK + 1e-9


def test_offboard_loss_default_reports_posctl_descends_and_lands():
    d = Driver(px4_cfg())
    offboard_armed(d, climb_to_m=3.0)
    d.accel((0, 0, 0))
    # 1 s to the failsafe, then the descent's speed loop (1/3 s time constant) behind the
    # plant's 0.08 s vertical delay + lag: settled within 5 % 1.5 s after the failsafe.
    msgs = d.run(2.5)
    ap = d.vehicle()
    assert ap.mode_name == "POSCTL"
    assert d.last("HEARTBEAT", msgs).system_status == M.MAV_STATE_CRITICAL
    assert ap.velocity_m[2] == pytest.approx(-0.7, abs=0.05)
    d.run(10.0)
    assert ap.landed and not ap.armed  # landed and auto-disarmed (COM_DISARM_LAND)


@pytest.mark.parametrize("act,mode", [(5, "AUTO.LOITER"), (4, "AUTO.LAND")])
def test_offboard_loss_action_per_com_obl_rc_act(act, mode):
    d = Driver(px4_cfg(params=(("COM_OBL_RC_ACT", act),)))
    offboard_armed(d, climb_to_m=3.0)
    d.accel((0, 0, 0))
    d.run(3.0)
    ap = d.vehicle()
    assert ap.mode_name == mode
    if act == 5:
        assert abs(ap.velocity_m[2]) < 0.05 and ap.position_m[2] > 2.5
    else:
        assert ap.velocity_m[2] < -0.5


@pytest.mark.parametrize("act", [0, 5])
def test_setpoints_resuming_return_to_offboard_at_once(act):
    # px4-sih-1.16 hold 1.2 s (COM_OBL_RC_ACT 0): "Failsafe activated", then OFFBOARD echoed again
    # 22–53 ms after the first new setpoint; PX4's failsafe framework clears every offboard-loss
    # action (a mode fallback) the same way.
    d = Driver(px4_cfg(params=(("COM_OBL_RC_ACT", act),)))
    offboard_armed(d, climb_to_m=3.0)
    d.accel((0, 0, 0))
    d.run(2.0)
    assert d.vehicle().mode_name == ("AUTO.LOITER" if act == 5 else "POSCTL")
    assert d.vehicle().failsafe == "offboard"
    start = d.sim.now_s
    back = None
    for _ in range(100):
        d.run(0.02, every=lambda: d.accel((0, 0, 0)))
        if d.vehicle().mode_name == "OFFBOARD":
            back = d.sim.now_s - start
            break
    assert back is not None and back <= 0.08
    assert d.vehicle().failsafe is None


def test_offboard_loss_descend_levels_the_vehicle_horizontally():
    # Recorded (px4-sih-1.16 hold 1.2 s): the failsafe's setpoint is type_mask 31, afx = afy = 0,
    # vz 0.7 m/s down: the vehicle coasts horizontally, slowed by SIH's drag only.
    d = Driver(px4_cfg())
    offboard_armed(d, climb_to_m=10.0)
    for _ in range(50):
        d.run(0.02, every=lambda: d.accel((2.0, 0, 0)))
    ap = d.vehicle()
    speed = lambda: math.hypot(ap.velocity_m[0], ap.velocity_m[1])  # noqa: E731
    d.run(1.0 + 2 * TICK)  # silence: COM_OF_LOSS_T, then the failsafe
    assert ap.failsafe == "offboard" and ap.mode_name == "POSCTL"
    d.run(0.3)  # the last acceleration leaves the plant's 0.13 s delay + 0.06 s lag
    v1 = speed()
    d.run(0.5)
    # drag 1 /s: e^-0.5 of the speed left, no braking toward a held point
    assert v1 > 1.0 and speed() == pytest.approx(v1 * math.exp(-0.5), rel=0.05)


def test_type_mask_acceptance():
    d = Driver(px4_cfg())
    ap = d.vehicle()
    d.setpoint(0x0C38, pos=(1.0, 0.0, -2.0), acc=(0.1, 0, 0))  # position + acceleration: flown
    assert ap.setpoint.pos is not None and ap.setpoint.acc is not None
    n = ap.counters.rejected_setpoints
    d.setpoint(0x0C3F | 512, acc=(0, 0, -1))  # FORCE with acceleration: rejected
    d.setpoint(ACCEL_ONLY, frame=M.MAV_FRAME_LOCAL_OFFSET_NED)  # frame 7: PX4 rejects
    d.setpoint(ACCEL_ONLY, frame=M.MAV_FRAME_GLOBAL)
    d.setpoint(0x0FFF)  # nothing to control
    assert ap.counters.rejected_setpoints == n + 4
    d.setpoint(ACCEL_ONLY, frame=M.MAV_FRAME_BODY_NED, acc=(1.0, 0, 0))  # frame 8 accepted
    assert ap.counters.rejected_setpoints == n + 4


def test_position_target_flies_to_point_and_is_echoed():
    d = Driver(px4_cfg())
    offboard_armed(d)
    target = (4.0, -3.0, -5.0)  # NED
    d.run(15.0, every=lambda: d.setpoint(0x0DF8, pos=target))  # position only (+ yaw ignore)
    n, _ = d.vehicle().ned()
    assert n == pytest.approx(target, abs=0.2)
    echo = d.last("POSITION_TARGET_LOCAL_NED")
    assert (echo.x, echo.y, echo.z) == pytest.approx(target, abs=1e-3)


def test_request_message_and_capabilities():
    d = Driver(px4_cfg())
    msgs = d.send(M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
    av = d.last("AUTOPILOT_VERSION", msgs)
    assert av is not None and av.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert av.flight_sw_version >> 24 == 1 and (av.flight_sw_version >> 16) & 0xFF == 16
    msgs = d.send(M.MAVLink_command_long_message(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0))
    assert d.last("AUTOPILOT_VERSION", msgs) is not None
    assert d.last("COMMAND_ACK", msgs).result == 0
    msgs = d.send(M.MAVLink_command_long_message(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0))
    home = d.last("HOME_POSITION", msgs)
    assert home.latitude == round(d.vehicle().home_geodetic[0] * 1e7)


def test_set_message_interval_changes_rate():
    d = Driver(px4_cfg())
    ack = d.command(511, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / 25.0)
    assert ack.result == 0
    msgs = d.run(2.0)
    assert 49 <= sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs) <= 51
    d.command(511, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1)
    msgs = d.run(1.0)
    assert sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs) == 0


def test_timesync_answered():
    d = Driver(px4_cfg())
    d.run(0.5)
    msgs = d.send(M.MAVLink_timesync_message(0, 123456789))
    ts = d.last("TIMESYNC", msgs)
    assert ts.ts1 == 123456789 and ts.tc1 == pytest.approx(0.5e9, rel=0.05)


def test_command_for_other_system_ignored_and_command_int_works():
    d = Driver(px4_cfg(count=2, homes_m=((0, 0, 0), (0, 3, 0))))
    msgs = d.send(M.MAVLink_command_long_message(2, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0), sysid=1)
    assert d.last("COMMAND_ACK", msgs) is None and not d.vehicle(1).armed
    msgs = d.send(M.MAVLink_command_int_message(2, 1, 0, 400, 0, 0, 1, 21196, 0, 0, 0, 0, 0), sysid=2)
    assert d.last("COMMAND_ACK", msgs).result == 0 and d.vehicle(2).armed


def test_gcs_heartbeat_loss_triggers_nav_dll_act():
    d = Driver(px4_cfg(params=(("COM_DL_LOSS_T", 5),)))
    offboard_armed(d, climb_to_m=3.0)
    raw3 = struct.unpack("<f", struct.pack("<i", 3))[0]
    d.send(M.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", raw3, M.MAV_PARAM_TYPE_INT32))
    d.heartbeat()
    last_hb = d.sim.now_s
    d.run(6.0, every=lambda: d.accel((0, 0, 0)))
    fired = [t for t, _, text in d.vehicle().statustexts if "ground station" in text]
    assert len(fired) == 1 and abs(fired[0] - (last_hb + 5.0)) <= TICK + 1e-9
    assert d.vehicle().mode_name == "AUTO.LAND"


def test_land_command_lands_and_disarms():
    d = Driver(px4_cfg())
    offboard_armed(d, climb_to_m=2.0)
    assert d.command(M.MAV_CMD_NAV_LAND).result == 0
    d.run(8.0)
    ap = d.vehicle()
    assert ap.landed and not ap.armed and ap.mode_name == "AUTO.LAND"
