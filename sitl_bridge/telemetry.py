"""Builders of the telemetry messages a vehicle streams or sends on request.

Each builder reads the autopilot's public state and returns a pymavlink message object (or
None when the autopilot would not send it yet, e.g. positions before the EKF has an origin).
Field encodings follow common.xml (lat/lon degE7, alt mm, speeds cm/s, angles rad or cdeg).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from .mav import Message, mavlink

if TYPE_CHECKING:
    from .autopilot import Autopilot

M = mavlink

#: Sensors both autopilots report present/enabled/healthy in SITL (gyro, accel, mag, baro,
#: GPS, AHRS, battery, pre-arm checks); MAVSDK's health_all_ok reads these bits.
SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
#: Healthy only once the position estimate exists (GPS fix, EKF origin, pre-arm passing).
NEEDS_POSITION = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK

#: A 4S pack: full-charge voltage (V) and capacity-time model (s of armed flight to empty).
#: Reason: the emulator has no power model; a slow linear drain keeps the fields plausible.
BATTERY_FULL_V = 16.8
BATTERY_EMPTY_V = 14.0
BATTERY_ENDURANCE_S = 1200.0


def _deg_e7(x: float) -> int:
    return int(round(x * 1e7))


def heartbeat(ap: Autopilot) -> Message:
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR,
        ap.personality.autopilot_type,
        ap.base_mode,
        ap.custom_mode,
        ap.system_status,
        3,
    )


def sys_status(ap: Autopilot) -> Message:
    health = SENSORS if ap.has_position else SENSORS & ~NEEDS_POSITION
    v, remaining = battery(ap)
    return M.MAVLink_sys_status_message(
        SENSORS,
        SENSORS,
        health,
        200,
        int(v * 1000),
        500 if ap.armed else 50,
        remaining,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def battery(ap: Autopilot) -> tuple[float, int]:
    frac = max(0.0, 1.0 - ap.armed_time_s / BATTERY_ENDURANCE_S)
    return BATTERY_EMPTY_V + (BATTERY_FULL_V - BATTERY_EMPTY_V) * frac, int(round(100 * frac))


def battery_status(ap: Autopilot) -> Message:
    v, remaining = battery(ap)
    cell = int(v * 1000 / 4)
    volts = [cell] * 4 + [65535] * 6
    return M.MAVLink_battery_status_message(
        0,
        M.MAV_BATTERY_FUNCTION_ALL,
        M.MAV_BATTERY_TYPE_LIPO,
        2500,
        volts,
        500 if ap.armed else 50,
        int(ap.armed_time_s * 5000 / 3600),
        -1,
        remaining,
    )


def attitude(ap: Autopilot) -> Message:
    roll, pitch = ap.tilt_rad()
    return M.MAVLink_attitude_message(ap.time_boot_ms, roll, pitch, _wrap(ap.yaw_rad), 0.0, 0.0, ap.yaw_rate_rps)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def local_position_ned(ap: Autopilot) -> Message | None:
    if not ap.has_position:
        return None
    n, vn = ap.ned()
    return M.MAVLink_local_position_ned_message(ap.time_boot_ms, n[0], n[1], n[2], vn[0], vn[1], vn[2])


def global_position_int(ap: Autopilot) -> Message | None:
    if not ap.has_position:
        return None
    lat, lon, alt = ap.geodetic()
    _, vn = ap.ned()
    hdg = int(math.degrees(ap.yaw_rad) % 360 * 100)
    rel = alt - ap.home_geodetic[2]
    return M.MAVLink_global_position_int_message(
        ap.time_boot_ms,
        _deg_e7(lat),
        _deg_e7(lon),
        int(alt * 1000),
        int(rel * 1000),
        int(vn[0] * 100),
        int(vn[1] * 100),
        int(vn[2] * 100),
        hdg,
    )


def gps_raw_int(ap: Autopilot) -> Message:
    lat, lon, alt = ap.geodetic()
    fix = 3 if ap.has_position else 1
    _, vn = ap.ned()
    speed = int(math.hypot(vn[0], vn[1]) * 100)
    return M.MAVLink_gps_raw_int_message(
        ap.time_usec,
        fix,
        _deg_e7(lat),
        _deg_e7(lon),
        int(alt * 1000),
        70,
        100,
        speed,
        65535,
        12,
    )


def home_position(ap: Autopilot) -> Message | None:
    if not ap.has_position:
        return None
    lat, lon, alt = ap.home_geodetic
    return M.MAVLink_home_position_message(
        _deg_e7(lat),
        _deg_e7(lon),
        int(alt * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        ap.time_usec,
    )


def gps_global_origin(ap: Autopilot) -> Message | None:
    if not ap.has_position:
        return None
    lat, lon, alt = ap.home_geodetic
    return M.MAVLink_gps_global_origin_message(_deg_e7(lat), _deg_e7(lon), int(alt * 1000), ap.time_usec)


def extended_sys_state(ap: Autopilot) -> Message:
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, ap.landed_state)


def position_target_local_ned(ap: Autopilot) -> Message | None:
    sp = ap.setpoint
    if sp is None:
        return None
    frame = ap.ned_frame
    z3 = (0.0, 0.0, 0.0)
    pos = frame.position_to_ned(sp.pos) if sp.pos is not None else z3
    vel = frame.vector_to_ned(sp.vel) if sp.vel is not None else z3
    acc = frame.vector_to_ned(sp.acc) if sp.acc is not None else z3
    return M.MAVLink_position_target_local_ned_message(
        ap.time_boot_ms,
        M.MAV_FRAME_LOCAL_NED,
        sp.type_mask,
        *map(float, pos),
        *map(float, vel),
        *map(float, acc),
        sp.yaw_rad or 0.0,
        sp.yaw_rate_rps or 0.0,
    )


def autopilot_version(ap: Autopilot) -> Message:
    p = ap.personality
    return M.MAVLink_autopilot_version_message(
        p.capabilities,
        p.flight_sw_version,
        0,
        0,
        0,
        [0] * 8,
        [0] * 8,
        [0] * 8,
        0,
        0,
        ap.sysid,
        [ap.sysid] + [0] * 17,
    )


#: EKF_STATUS_REPORT flags once the EKF has an origin (ArduPilot; MAVSDK's health reads them).
EKF_OK_FLAGS = (
    M.EKF_ATTITUDE
    | M.EKF_VELOCITY_HORIZ
    | M.EKF_VELOCITY_VERT
    | M.EKF_POS_HORIZ_REL
    | M.EKF_POS_HORIZ_ABS
    | M.EKF_POS_VERT_ABS
    | M.EKF_PRED_POS_HORIZ_REL
    | M.EKF_PRED_POS_HORIZ_ABS
)


def ekf_status_report(ap: Autopilot) -> Message:
    flags = EKF_OK_FLAGS if ap.has_position else M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT
    return M.MAVLink_ekf_status_report_message(flags, 0.02, 0.02, 0.02, 0.02, 0.0)


def system_time(ap: Autopilot) -> Message:
    return M.MAVLink_system_time_message(0, ap.time_boot_ms)


#: Builders by message id: what SET_MESSAGE_INTERVAL / REQUEST_MESSAGE can ask for.
BUILDERS: dict[int, Callable[[Autopilot], Message | None]] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ekf_status_report,
}

#: ArduPilot's REQUEST_DATA_STREAM groups (GCS_Common.cpp ``ap_message`` stream lists, trimmed
#: to what the emulator builds).
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    ),
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_SYSTEM_TIME),
}
