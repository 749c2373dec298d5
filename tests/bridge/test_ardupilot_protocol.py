"""ArduPilot personality, driven sans-IO with pymavlink-encoded bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_bridge.config import BridgeConfig, DynamicsConfig, TimingConfig
from sitl_bridge.mav import mavlink as M
from sitl_bridge.mav import new_codec

from .helpers import ACCEL_ONLY, Driver, ap_cfg

GUIDED, LOITER, LAND = 4, 5, 9
TICK = 0.01


def guided_airborne(d: Driver, alt_m: float = 5.0) -> None:
    d.heartbeat()
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED).result == 0
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m).result == 0
    d.run(alt_m / 2.5 + 5.0)
    assert d.vehicle().position_m[2] == pytest.approx(alt_m, abs=0.1)


def test_only_heartbeat_until_streams_requested():
    d = Driver(ap_cfg(timing=TimingConfig(ekf_origin_delay_s=3.5, wait_for_client=False)))
    msgs = d.run(3.0)
    assert {m.get_type() for m in msgs} == {"HEARTBEAT"}
    # When the EKF gets its origin, the origin and home are announced once (MSG_ORIGIN, MSG_HOME).
    msgs = d.run(1.0)
    assert {m.get_type() for m in msgs} == {"HEARTBEAT", "GPS_GLOBAL_ORIGIN", "HOME_POSITION"}
    hb = d.last("HEARTBEAT", msgs)
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == 0 and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    d.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_POSITION, 10, 1))
    msgs = d.run(1.0)
    assert 9 <= sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs) <= 11
    assert d.command(511, M.MAVLINK_MSG_ID_ATTITUDE, 1e6 / 20).result == 0
    msgs = d.run(1.0)
    assert 19 <= sum(m.get_type() == "ATTITUDE" for m in msgs) <= 21


def test_waits_for_a_tcp_client_before_it_starts():
    cfg = BridgeConfig(count=1, personality="ardupilot", timing=TimingConfig(ekf_origin_delay_s=5.0))
    from sitl_bridge.sim import SwarmSim

    sim = SwarmSim(cfg)
    assert sim.run(2.0) == [] and not sim.vehicles[0].booted
    sim.vehicles[0].client_connected(0, sim.now_s)
    assert any(b for _, _, b in sim.run(1.1))
    assert sim.vehicles[0].boot_s == pytest.approx(2.0)


def test_no_position_and_no_arming_until_ekf_origin():
    d = Driver(ap_cfg(timing=TimingConfig(ekf_origin_delay_s=4.0, wait_for_client=False)))
    d.command(511, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5)
    msgs = d.run(2.0)
    assert not any(m.get_type() == "LOCAL_POSITION_NED" for m in msgs)
    ack = d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_FAILED == 4
    assert "Arm: Need Position Estimate" in d.texts()
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED).result == M.MAV_RESULT_FAILED
    msgs = d.run(2.5)
    first = next(m for m in msgs if m.get_type() == "LOCAL_POSITION_NED")
    assert first.time_boot_ms >= 4000
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED).result == 0
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0


def test_takeoff_refusals_and_ten_metres_in_about_seven_seconds():
    d = Driver(ap_cfg())
    take = lambda alt: d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt).result  # noqa: E731
    d.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    assert take(10.0) == M.MAV_RESULT_FAILED  # disarmed
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert take(0.0) == M.MAV_RESULT_FAILED  # not above the current altitude
    d.command(M.MAV_CMD_DO_SET_MODE, 1, LAND)
    assert take(10.0) == M.MAV_RESULT_FAILED  # LAND is not takeoff-capable
    d.command(M.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    assert take(10.0) == 0
    t0 = d.sim.now_s
    ap = d.vehicle()
    while ap.position_m[2] < 9.9 and d.sim.now_s - t0 < 20:
        d.run(0.1)
    assert 6.0 <= d.sim.now_s - t0 <= 8.0
    assert take(20.0) == M.MAV_RESULT_FAILED  # no longer landed
    d.run(3.0)
    assert ap.mode_name == "GUIDED" and ap.position_m[2] == pytest.approx(10.0, abs=0.1)


def test_guided_accel_is_a_point_mass_and_zero_keeps_velocity():
    # GUIDED's accel semantics on the ideal point mass (exact figures); the fitted plants'
    # response to the same setpoints is checked against real SITL in test_replay_real_sitl.
    d = Driver(ap_cfg(dynamics=DynamicsConfig(plant="ideal")))
    guided_airborne(d)
    ap = d.vehicle()
    p0 = ap.position_m
    d.run(2.0, every=lambda: d.accel((1.0, 0.0, 0.0)))  # north = mission +x (bearing 0)
    assert ap.velocity_m[0] == pytest.approx(2.0, abs=0.05)
    assert ap.position_m[0] - p0[0] == pytest.approx(2.0, abs=0.1)
    d.run(1.0, every=lambda: d.accel((0.0, 0.0, 0.0)))
    assert ap.velocity_m[0] == pytest.approx(2.0, abs=0.05)  # zero acceleration keeps velocity


def test_guid_timeout_last_accel_acts_then_brakes_and_stays_guided():
    # On the ideal point mass: "kept acting" is then exact (v + a·t).
    d = Driver(ap_cfg(dynamics=DynamicsConfig(plant="ideal")))
    guided_airborne(d)
    ap = d.vehicle()
    d.run(1.0, every=lambda: d.accel((1.0, 0.0, 0.0)))
    d.accel((1.0, 0.0, 0.0))
    last = d.sim.now_s
    v_last = ap.velocity_m[0]
    d.run(3.0 - TICK)
    # The last acceleration kept acting for the whole GUID_TIMEOUT.
    assert ap.velocity_m[0] == pytest.approx(v_last + 1.0 * (3.0 - TICK), abs=0.05)
    stopped_at = None
    peak = ap.velocity_m[0]
    for _ in range(600):
        d.run(TICK)
        if stopped_at is None and math.hypot(*ap.velocity_m[:2]) < 0.1:
            stopped_at = d.sim.now_s
    assert ap.velocity_m[0] < peak
    assert stopped_at is not None and 2.4 <= stopped_at - (last + 3.0) <= 3.2
    assert ap.mode_name == "GUIDED" and ap.armed


def test_guid_timeout_fires_at_configured_time():
    d = Driver(ap_cfg(params=(("GUID_TIMEOUT", 1.5),)))
    guided_airborne(d)
    ap = d.vehicle()
    d.accel((0.5, 0.0, 0.0))
    last = d.sim.now_s
    d.run(3.0)
    fired = [t for t, what in ap.events if what == "guid_timeout"]
    assert len(fired) == 1 and abs(fired[0] - (last + 1.5)) <= TICK + 1e-9


def test_type_mask_rules():
    d = Driver(ap_cfg())
    guided_airborne(d)
    ap = d.vehicle()
    d.run(1.0, every=lambda: d.accel((1.0, 0, 0)))
    # 0x0C38 keeps position: not acceleration-only: ArduPilot stops the vehicle.
    d.setpoint(0x0C38, pos=(50.0, 0, -5.0), acc=(1.0, 0, 0))
    d.run(4.0)
    assert math.hypot(*ap.velocity_m) < 0.1
    # FORCE with acceleration: hold position.
    d.run(0.5, every=lambda: d.accel((1.0, 0, 0)))
    n = ap.counters.rejected_setpoints
    d.setpoint(ACCEL_ONLY | 512, acc=(1.0, 0, 0))
    d.run(4.0)
    assert math.hypot(*ap.velocity_m) < 0.3 and ap.counters.rejected_setpoints == n + 1
    # NaN and > 1000 components rejected: the current target stays.
    d.run(1.0, every=lambda: d.accel((0.5, 0, 0)))
    d.setpoint(ACCEL_ONLY, acc=(math.nan, 0, 0))
    d.setpoint(ACCEL_ONLY, acc=(1001.0, 0, 0))
    assert ap.counters.rejected_setpoints == n + 3
    assert ap.setpoint.acc == pytest.approx((0.5, 0, 0))
    # Any bit of a group ignores the whole group: one position bit set -> acceleration only.
    d.setpoint(0x0C38 | 0x1, pos=(99.0, 99.0, -99.0), acc=(0.0, 0.3, 0.0))
    assert ap.setpoint.pos is None and ap.setpoint.acc is not None
    # Frames 1, 7, 8, 9 accepted; others rejected.
    for frame in (1, 7, 8, 9):
        d.setpoint(ACCEL_ONLY, frame=frame, acc=(0.1, 0, 0))
    assert ap.counters.rejected_setpoints == n + 3
    d.setpoint(ACCEL_ONLY, frame=M.MAV_FRAME_GLOBAL, acc=(0.1, 0, 0))
    assert ap.counters.rejected_setpoints == n + 4


def test_setpoints_ignored_outside_guided():
    d = Driver(ap_cfg())
    d.command(M.MAV_CMD_DO_SET_MODE, 1, LOITER)
    d.accel((1, 0, 0))
    assert d.vehicle().setpoint is None and d.vehicle().counters.rejected_setpoints == 1


@pytest.mark.parametrize("version,name", [((4, 7, 0), "MAV_SYSID"), ((4, 6, 2), "SYSID_THISMAV")])
def test_sysid_param_name_by_version_and_c_cast(version, name):
    d = Driver(ap_cfg(ardupilot_version=version))
    d.send(M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    pv = d.last("PARAM_VALUE")
    assert pv.param_id == name and pv.param_value == 1.0
    d.send(M.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 2.0, M.MAV_PARAM_TYPE_REAL32))
    assert d.vehicle().params["GUID_TIMEOUT"] == 2.0


def test_land_descends_and_disarms_after_touchdown_delay():
    d = Driver(ap_cfg(timing=TimingConfig(ekf_origin_delay_s=0.0, wait_for_client=False, land_disarm_delay_s=2.0)))
    guided_airborne(d, alt_m=3.0)
    ap = d.vehicle()
    assert d.command(M.MAV_CMD_NAV_LAND).result == 0
    d.run(1.5)
    assert ap.velocity_m[2] == pytest.approx(-0.5, abs=0.05)  # LAND_SPEED 50 cm/s below 10 m
    while not ap.landed:
        d.run(TICK)
    touchdown = d.sim.now_s
    while ap.armed and d.sim.now_s - touchdown < 5:
        d.run(TICK)
    assert abs(d.sim.now_s - touchdown - 2.0) <= TICK + 1e-9 and ap.mode_name == "LAND"


def test_gcs_failsafe_rtl_after_fs_gcs_timeout():
    d = Driver(ap_cfg(params=(("RTL_ALT", 600),)))
    guided_airborne(d, alt_m=5.0)
    d.send(M.MAVLink_param_set_message(1, 1, b"FS_GCS_ENABLE", 1, M.MAV_PARAM_TYPE_INT8))
    d.run(3.0, every=lambda: d.heartbeat(), every_s=1.0)
    d.run(6.0, every=lambda: d.setpoint(0x0DF8, pos=(8.0, 0, -5.0)) + d.heartbeat())
    assert d.vehicle().position_m[0] == pytest.approx(8.0, abs=0.2)
    last = d.vehicle().last_gcs_heartbeat_s
    d.run(5.5)
    fired = [t for t, _, text in d.vehicle().statustexts if text == "GCS Failsafe"]
    assert len(fired) == 1 and abs(fired[0] - (last + 5.0)) <= TICK + 1e-9
    ap = d.vehicle()
    assert ap.mode_name == "RTL"
    d.run(40.0)
    assert ap.landed and math.hypot(ap.position_m[0], ap.position_m[1]) < 0.5


def test_guided_options_bits_disable_xy_stabilisation():
    """GUID_OPTIONS 48 flies the open-loop fit (drag shows), 0 the closed-loop one (hidden);
    the plant follows the parameter when it changes in flight."""
    from swarmgcs.core.dynamics import plant_init, plant_step

    def north_speed(model, seconds):  # the model alone, from rest, 1 m/s² north
        s = plant_init(np.zeros((1, 3)), np.zeros((1, 3)), model, 0.01)
        for _ in range(int(round(seconds / 0.01))):
            s, _ = plant_step(s, model, np.array([[1.0, 0.0, 0.0]]), 0.01)
        return float(s.v[0, 0])

    d = Driver(ap_cfg())
    guided_airborne(d)
    ap = d.vehicle()
    assert d.sim.fleet.plant_model(0).name == "ardupilot_guided"
    d.send(M.MAVLink_param_set_message(1, 1, b"GUID_OPTIONS", 48, M.MAV_PARAM_TYPE_INT32))
    d.run(3.0)  # hold until at rest
    d.run(TICK)
    model = d.sim.fleet.plant_model(0)
    assert model.name == "ardupilot"
    v0 = ap.velocity_m[0]
    d.run(4.0, every=lambda: d.accel((1.0, 0, 0)))
    assert ap.velocity_m[0] - v0 == pytest.approx(north_speed(model, 4.0), abs=0.05)
    assert ap.velocity_m[0] < 3.2  # drag: 0.237·v + 0.033·v² = 1 m/s² near 3 m/s


def test_land_from_ten_metres_disarms_about_27_s_later_with_default_timing():
    d = Driver(ap_cfg(timing=TimingConfig(ekf_origin_delay_s=0.0, wait_for_client=False)))
    guided_airborne(d, alt_m=10.0)
    ap = d.vehicle()
    assert d.command(M.MAV_CMD_NAV_LAND).result == 0
    t0 = d.sim.now_s
    while ap.armed and d.sim.now_s - t0 < 40:
        d.run(0.1)
    assert 25.0 <= d.sim.now_s - t0 <= 29.0
    assert ap.landed and ap.mode_name == "LAND"


def test_gcs_failsafe_counts_only_heartbeats_from_its_own_gcs_sysid():
    d = Driver(ap_cfg())
    guided_airborne(d, alt_m=5.0)
    ap = d.vehicle()
    d.send(M.MAVLink_param_set_message(1, 1, b"FS_GCS_ENABLE", 5, M.MAV_PARAM_TYPE_INT8))
    other = new_codec(245, 190)  # MAVSDK's default ground-station sysid
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    d.heartbeat()
    last_own = d.sim.now_s
    d.run(6.0, every=lambda: d.send(hb, codec=other), every_s=0.5)
    fired = [t for t, w in ap.events if w == "gcs_failsafe"]
    assert len(fired) == 1 and abs(fired[0] - (last_own + 5.0)) <= 0.02
    assert ap.mode_name == "LAND"
