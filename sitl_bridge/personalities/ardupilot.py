"""ArduPilot Copter (4.7-dev SITL) personality.

Reproduces: custom_mode = mode number (GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17); only
HEARTBEAT until a client asks for streams; no position (and no arming: result 4, "Arm: Need
Position Estimate") until the EKF has an origin; NAV_TAKEOFF param7 metres above home, refused
unless armed, landed, in a takeoff-capable mode and above the current altitude;
SET_POSITION_TARGET_LOCAL_NED per ``GCS_MAVLINK_Copter::handle_message_set_position_target_
local_ned`` (frames 1/7/8/9, a group ignored when any of its bits is set, FORCE with
acceleration and unsupported combinations stop the vehicle, NaN or > 1000 rejected);
GUIDED acceleration integrated into velocity/position targets; GUID_TIMEOUT braking; the
GCS failsafe per FS_GCS_ENABLE. Parameters are C-cast (value as float).
"""

from __future__ import annotations

import math

from ..guidance import KP_POS_PER_S, KV_VEL_PER_S, Limits, Vec, to_point, vec3
from ..mav import mavlink
from .base import (
    ACCEPTED,
    BRAKE,
    DENIED,
    FAILED,
    FORCE_BIT,
    HOLD,
    IDLE,
    IGNORE_ACC,
    IGNORE_POS,
    IGNORE_VEL,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    INT8,
    INT16,
    INT32,
    LAND,
    REAL32,
    RTL,
    TAKEOFF,
    TRACK,
    Mode,
    Param,
    Personality,
    Setpoint,
)
from .px4 import body_to_ned

M = mavlink

STABILIZE = Mode("STABILIZE", 0, HOLD, needs_position=False)
ALT_HOLD = Mode("ALT_HOLD", 2, HOLD, needs_position=False)
AUTO = Mode("AUTO", 3, HOLD)
GUIDED = Mode("GUIDED", 4, HOLD)
LOITER = Mode("LOITER", 5, HOLD)
RTL_MODE = Mode("RTL", 6, RTL)
LAND_MODE = Mode("LAND", 9, LAND, needs_position=False)
POSHOLD = Mode("POSHOLD", 16, HOLD)
BRAKE_MODE = Mode("BRAKE", 17, BRAKE)
MODES = (STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL_MODE, LAND_MODE, POSHOLD, BRAKE_MODE)
_GUIDED_LIKE = (AUTO, GUIDED, LOITER, RTL_MODE, POSHOLD, BRAKE_MODE)
_ARMABLE = (STABILIZE, ALT_HOLD, GUIDED, LOITER, POSHOLD)
_TAKEOFF_MODES = (GUIDED, LOITER, POSHOLD, ALT_HOLD)

#: EKF origin after a fresh start of Copter 4.7-dev SITL: about 40 s (observed).
EKF_ORIGIN_DELAY_S = 40.0
#: Touchdown → disarm in LAND. Observed: "LAND disarms about 27 s after touchdown begins" from
#: 10 m; the descent at LAND_SPEED 0.5 m/s takes ~20 s, the rest is ArduPilot's land detector
#: and spool-down, modelled as this one delay after ground contact.
LAND_DISARM_AFTER_TOUCHDOWN_S = 6.0
#: Velocity gain of the stop after GUID_TIMEOUT (1/s). Reason: observed, the copter brakes to
#: a stop in 2.5–3 s; with a P law v(t)=v0·e^{−kt}, 1.5/s takes 5 m/s to < 0.1 m/s in 2.6 s.
BRAKE_GAIN_PER_S = 1.5
#: Component magnitude ArduPilot rejects in a position target (> 1000 m or m/s or m/s²).
MAX_COMPONENT = 1000.0


_CAPS = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)


class ArduPilotPersonality(Personality):
    name = "ardupilot"
    autopilot_type = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    capabilities = _CAPS
    modes = MODES
    default_ekf_origin_delay_s = EKF_ORIGIN_DELAY_S
    default_land_disarm_delay_s = LAND_DISARM_AFTER_TOUCHDOWN_S
    default_wait_for_client = True  # SITL waits for a TCP client on SERIAL0 before it starts
    honours_request_data_stream = True
    transport = "tcp"
    armed_text = "Arming motors"  # AP_Arming
    disarmed_text = "Disarming motors"

    def __init__(self, ap) -> None:  # noqa: ANN001
        super().__init__(ap)
        major, minor, patch = ap.cfg.ardupilot_version
        # The sysid parameter is MAV_SYSID on 4.7, SYSID_THISMAV on 4.6 and earlier.
        self.sysid_param = "MAV_SYSID" if (major, minor) >= (4, 7) else "SYSID_THISMAV"
        self.mygcs_param = "MAV_GCS_SYSID" if (major, minor) >= (4, 7) else "SYSID_MYGCS"
        self.flight_sw_version = (major << 24) | (minor << 16) | (patch << 8) | 0  # DEV
        self.submode = "hold"  # guided: hold | pos | velaccel | accel
        self.vel_target: Vec = (0.0, 0.0, 0.0)
        self.vel_cmd: Vec = (0.0, 0.0, 0.0)  # velocity asked for; vel_target is shaped toward it
        self.acc_target: Vec = (0.0, 0.0, 0.0)
        self.gcs_failsafe = False

    def default_params(self) -> dict[str, Param]:
        return {
            self.sysid_param: Param(self.ap.sysid, INT16),
            self.mygcs_param: Param(255, INT16),
            "GUID_TIMEOUT": Param(3.0, REAL32),  # Copter default 3 s
            "GUID_OPTIONS": Param(0, INT32),
            "ANGLE_MAX": Param(3000, INT16),  # cdeg; copter.parm default (real-sitl meta.json)
            "FS_GCS_ENABLE": Param(0, INT8),  # Copter default 0 (disabled)
            "FS_GCS_TIMEOUT": Param(5.0, REAL32),  # Copter default 5 s
            "FS_OPTIONS": Param(0, INT32),
            "DISARM_DELAY": Param(10, INT8),  # auto-disarm on the ground, s
            "LAND_SPEED": Param(50, INT16),  # cm/s below LAND_ALT_LOW
            "LAND_SPEED_HIGH": Param(0, INT16),  # 0: use WPNAV_SPEED_DN
            "LAND_ALT_LOW": Param(1000, INT16),  # cm
            "WPNAV_SPEED": Param(1000, REAL32),  # cm/s
            "WPNAV_SPEED_UP": Param(250, REAL32),  # cm/s
            "WPNAV_SPEED_DN": Param(150, REAL32),  # cm/s
            "WPNAV_ACCEL": Param(250, REAL32),  # cm/s²
            "WPNAV_ACCEL_Z": Param(100, REAL32),  # cm/s²
            "RTL_ALT": Param(1500, INT32),  # cm
            "PILOT_TKOFF_ALT": Param(0, REAL32),
            "ARMING_CHECK": Param(1, INT32),
        }

    def boot_streams(self, link: int, position_rate_hz: float) -> dict[int, float]:
        # Observed: only HEARTBEAT until a client asks for streams.
        return {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0}

    def default_rate_hz(self, msgid: int, position_rate_hz: float) -> float:
        if msgid in (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
            return position_rate_hz
        return 4.0  # MAVProxy / SRn_ default rate for the other groups

    def encode_param(self, value: float, ptype: int) -> float:
        return float(value)

    def decode_param(self, raw: float, ptype: int) -> float:
        return float(raw)

    def boot_mode(self) -> Mode:
        return STABILIZE

    def land_mode(self) -> Mode:
        return LAND_MODE

    def rtl_mode(self) -> Mode:
        return RTL_MODE

    def preflight_disarm_s(self) -> float:
        return float(self.ap.params["DISARM_DELAY"])

    def base_mode(self, mode: Mode, armed: bool) -> int:
        # GCS_MAVLINK_Copter::base_mode(): stabilize always, guided for navigating modes,
        # manual input always, custom mode always.
        f = M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if mode in _GUIDED_LIKE:
            f |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if armed:
            f |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return f | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

    def mode_from_command(self, p1: float, p2: float, p3: float) -> Mode | None:
        if not int(p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return self.mode_from_custom(int(p2))

    def statustext_allowed(self, link: int) -> bool:
        return True

    def gcs_heartbeat_counts(self, msg: object) -> bool:
        """Copter counts only heartbeats from its own GCS (sysid = SYSID_MYGCS / MAV_GCS_SYSID,
        default 255) for the GCS failsafe; MAVSDK's default sysid 245 does not reset it."""
        return msg.get_srcSystem() == int(self.ap.params[self.mygcs_param])  # type: ignore[attr-defined]

    # -- decisions --------------------------------------------------------------------------
    def request_mode(self, mode: Mode, now_s: float) -> tuple[int, str | None]:
        ap = self.ap
        if mode.needs_position and not ap.has_position:
            return FAILED, f"Mode change to {mode.name} failed: requires position"
        if mode == AUTO:
            return FAILED, "Mode change to AUTO failed: no mission"
        if mode in (STABILIZE, ALT_HOLD) and ap.airborne:
            # No RC in the emulator: throttle would be zero.
            return FAILED, f"Mode change to {mode.name} failed: no RC"
        self.submode = "hold"
        self.vel_target = self.acc_target = (0.0, 0.0, 0.0)
        ap.failsafe = None
        ap.set_mode(mode)
        return ACCEPTED, None

    def arm_check(self, now_s: float) -> tuple[int, str | None]:
        ap = self.ap
        if not ap.has_position:
            return FAILED, "Arm: Need Position Estimate"
        if ap.mode not in _ARMABLE:
            return FAILED, "Arm: Mode not armable"
        return ACCEPTED, None

    def takeoff(self, alt_param: float, amsl: bool, now_s: float) -> tuple[int, str | None]:
        """param7 metres above home (COMMAND_INT must use a relative-altitude frame)."""
        ap = self.ap
        if amsl:
            return DENIED, None
        if not ap.armed or not ap.landed or ap.mode not in _TAKEOFF_MODES:
            return FAILED, None
        if not math.isfinite(alt_param) or alt_param <= ap.alt_rel_m:
            return FAILED, None
        ap.takeoff_alt_m = float(alt_param)
        p = ap.position_true
        ap.hold_m = (p[0], p[1], p[2])
        ap.behaviour = TAKEOFF
        self.submode = "hold"
        return ACCEPTED, None

    def setpoint(self, msg: object, now_s: float) -> Setpoint | None:
        ap = self.ap
        if ap.mode != GUIDED:
            return None
        frame = int(msg.coordinate_frame)  # type: ignore[attr-defined]
        if frame not in (
            M.MAV_FRAME_LOCAL_NED,
            M.MAV_FRAME_LOCAL_OFFSET_NED,
            M.MAV_FRAME_BODY_NED,
            M.MAV_FRAME_BODY_OFFSET_NED,
        ):
            return None
        mask = int(msg.type_mask)  # type: ignore[attr-defined]
        pos_ignore, vel_ignore, acc_ignore = (
            bool(mask & IGNORE_POS),
            bool(mask & IGNORE_VEL),
            bool(mask & IGNORE_ACC),
        )
        if mask & FORCE_BIT and not acc_ignore:
            self._stop()  # copter.mode_guided.init(true): hold where it is
            return None
        pos_n = vec3((msg.x, msg.y, msg.z))  # type: ignore[attr-defined]
        vel_n = vec3((msg.vx, msg.vy, msg.vz))  # type: ignore[attr-defined]
        acc_n = vec3((msg.afx, msg.afy, msg.afz))  # type: ignore[attr-defined]
        for used, comps in (
            (not pos_ignore, pos_n),
            (not vel_ignore, vel_n),
            (not acc_ignore, acc_n),
        ):
            if used and not all(math.isfinite(c) and abs(c) <= MAX_COMPONENT for c in comps):
                return None
        body = frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
        if body:
            pos_n, vel_n, acc_n = (
                body_to_ned(pos_n, ap.yaw_rad),
                body_to_ned(vel_n, ap.yaw_rad),
                body_to_ned(acc_n, ap.yaw_rad),
            )
        if frame != M.MAV_FRAME_LOCAL_NED and not pos_ignore:
            cur, _ = ap.ned()
            pos_n = (cur[0] + pos_n[0], cur[1] + pos_n[1], cur[2] + pos_n[2])
        f = ap.ned_frame
        pos = None if pos_ignore else vec3(f.position_to_mission(pos_n))
        vel = None if vel_ignore else vec3(f.vector_to_mission(vel_n))
        acc = None if acc_ignore else vec3(f.vector_to_mission(acc_n))
        if pos is not None and vel is not None:
            sub = "pos"
        elif pos is None and vel is not None:
            sub = "velaccel"
        elif pos is None and vel is None and acc is not None:
            sub = "accel"
        elif pos is not None and vel is None and acc is None:
            sub = "pos"
        else:
            self._stop()  # "input is not valid so stop": 0x0C38 (pos + acc) lands here
            return None
        cur_p, cur_v = ap.position_true, ap.velocity
        if sub in ("accel", "velaccel") and self.submode not in ("accel", "velaccel"):
            # accel_control_start(): targets start at the current position and velocity.
            ap.hold_m, self.vel_target = cur_p, cur_v
        zero = (0.0, 0.0, 0.0)
        if sub == "accel":
            self.acc_target = acc if acc is not None else zero
        elif sub == "velaccel":
            self.vel_cmd = vel if vel is not None else zero
            self.acc_target = acc if acc is not None else zero
        else:
            ap.hold_m = pos if pos is not None else ap.position_true
            self.vel_target = vel if vel is not None else (0.0, 0.0, 0.0)
            self.acc_target = acc if acc is not None else (0.0, 0.0, 0.0)
        self.submode = sub
        yaw = None if mask & IGNORE_YAW else float(msg.yaw)  # type: ignore[attr-defined]
        yaw_rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)  # type: ignore[attr-defined]
        if yaw is not None and math.isfinite(yaw):
            ap.yaw_rad = yaw
        ap.yaw_rate_rps = yaw_rate if yaw_rate is not None and math.isfinite(yaw_rate) else 0.0
        sp = Setpoint(pos, vel, acc, yaw, yaw_rate, mask, frame, now_s)
        ap.setpoint = sp
        ap.last_setpoint_s = now_s
        if ap.armed:
            ap.behaviour = TRACK  # a new target replaces the guided takeoff (ModeGuided::set_*)
        return sp

    def _stop(self) -> None:
        ap = self.ap
        self.submode = "hold"
        self.vel_target = self.vel_cmd = self.acc_target = (0.0, 0.0, 0.0)
        ap.hold_m = ap.position_true
        if ap.armed and ap.behaviour != TAKEOFF:
            ap.behaviour = HOLD

    def tick(self, now_s: float) -> None:
        ap = self.ap
        if ap.behaviour == TAKEOFF and ap.alt_rel_m >= ap.takeoff_alt_m - 0.1:
            ap.hold_m = (ap.hold_m[0], ap.hold_m[1], ap.home_m[2] + ap.takeoff_alt_m)
            ap.behaviour = HOLD
        if ap.behaviour == TRACK and self.submode in ("accel", "velaccel"):
            if now_s - ap.last_setpoint_s > float(ap.params["GUID_TIMEOUT"]) + 1e-9:
                # GUID_TIMEOUT: targets zeroed, the copter brakes to a stop, stays GUIDED.
                self.submode = "hold"
                self.vel_target = self.vel_cmd = self.acc_target = (0.0, 0.0, 0.0)
                ap.behaviour = BRAKE
                ap.event("guid_timeout")
        if ap.behaviour == BRAKE:
            v = ap.velocity
            if math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) < 0.05:
                ap.hold_m = ap.position_true
                ap.behaviour = HOLD
        self._gcs_check(now_s)

    def _gcs_check(self, now_s: float) -> None:
        ap = self.ap
        enable = int(ap.params["FS_GCS_ENABLE"])
        if ap.last_gcs_heartbeat_s is None or enable == 0 or not ap.armed:
            return
        lost = now_s - ap.last_gcs_heartbeat_s > float(ap.params["FS_GCS_TIMEOUT"]) + 1e-9
        if lost and not self.gcs_failsafe:
            self.gcs_failsafe = True
            ap.event("gcs_failsafe")
            ap.statustext("GCS Failsafe", M.MAV_SEVERITY_CRITICAL)
            if ap.landed:
                ap.disarm("GCS failsafe")
                ap.behaviour = IDLE
                return
            ap.failsafe = "gcs"
            # FS_GCS_ENABLE: 1 RTL, 2 continue in AUTO else RTL, 3 SmartRTL or RTL,
            # 4 SmartRTL or Land, 5 Land.
            if enable in (4, 5):
                ap.set_mode(LAND_MODE)
            else:
                ap.set_mode(RTL_MODE)
        elif not lost and self.gcs_failsafe:
            self.gcs_failsafe = False
            ap.statustext("GCS Failsafe Cleared", M.MAV_SEVERITY_CRITICAL)
            if ap.failsafe == "gcs":
                ap.failsafe = None

    # -- guidance -----------------------------------------------------------------------------
    def plant_name(self) -> str:
        from ..vehicle import personality_plant

        return personality_plant(self.name, int(self.ap.params["GUID_OPTIONS"]))

    def open_loop(self) -> bool:
        """GUIDED's accel submode: the fitted plant is the response to exactly this (open loop
        with GUID_OPTIONS 48; with GUID_OPTIONS 0 the fit ``ardupilot_guided`` already holds the
        PIDs tracking the jerk-limited kinematic target, hence its zero horizontal drag)."""
        ap = self.ap
        return ap.behaviour == TRACK and ap.mode == GUIDED and self.submode == "accel"

    def limits(self) -> Limits:
        p = self.ap.params
        dyn = self.ap.fleet.dyn
        return Limits(
            v_xy_mps=min(p["WPNAV_SPEED"] / 100.0, dyn.v_max_mps),
            v_up_mps=p["WPNAV_SPEED_UP"] / 100.0,
            v_down_mps=p["WPNAV_SPEED_DN"] / 100.0,
            a_xy_mps2=min(p["WPNAV_ACCEL"] / 100.0, dyn.a_max_mps2),
            a_z_mps2=min(p["WPNAV_ACCEL_Z"] / 100.0, dyn.a_max_mps2),
        )

    def land_speed_mps(self, alt_m: float) -> float:
        p = self.ap.params
        if alt_m * 100.0 > p["LAND_ALT_LOW"]:
            high = p["LAND_SPEED_HIGH"] or p["WPNAV_SPEED_DN"]
            return float(high) / 100.0
        return float(p["LAND_SPEED"]) / 100.0

    def brake_gain_per_s(self) -> float:
        return BRAKE_GAIN_PER_S

    def rtl_alt_m(self) -> float:
        return float(self.ap.params["RTL_ALT"]) / 100.0

    def acceleration(self, now_s: float) -> Vec:
        ap = self.ap
        if ap.landed and not ap.took_off and ap.behaviour != TAKEOFF:
            return (0.0, 0.0, 0.0)  # is_disarmed_or_landed(): ground handling until NAV_TAKEOFF
        if ap.behaviour == TRACK and ap.mode == GUIDED:
            return self._guided(ap)
        return super().acceleration(now_s)

    def _guided(self, ap) -> Vec:  # noqa: ANN001
        """GUIDED sub-modes: targets integrated forward and stabilised around (ModeGuided)."""
        dt = ap.fleet.dyn.step_s
        p, v = ap.fleet.lead_state(ap.index)
        if self.submode == "hold":
            return to_point(p, v, ap.hold_m, self.limits())
        a, vt, pt = self.acc_target, self.vel_target, ap.hold_m
        if self.submode == "pos" and vt == (0.0, 0.0, 0.0) and a == (0.0, 0.0, 0.0):
            return to_point(p, v, pt, self.limits())  # set_destination: shaped flight to a point
        if self.submode == "velaccel":
            # input_vel_accel(): the velocity target moves toward the command within the
            # acceleration limit, and that change is fed forward.
            lim = self.limits()
            dv = vec3([c - t for c, t in zip(self.vel_cmd, vt, strict=True)])
            n = math.sqrt(sum(x * x for x in dv))
            step = min(1.0, lim.a_xy_mps2 * dt / n) if n > 0 else 0.0
            new_vt = vec3([t + x * step for t, x in zip(vt, dv, strict=True)])
            a = vec3([ai + (nv - t) / dt for ai, nv, t in zip(a, new_vt, vt, strict=True)])
            vt = new_vt
        elif self.submode == "accel":
            # The acceleration goes to the plant as it is: the fitted plant of each GUID_OPTIONS
            # is the measured response to an acceleration target (see open_loop). The targets
            # follow the vehicle (as stop_vel_NE_stabilisation() resets them to the estimate),
            # so a later velocity/position target starts from where the vehicle is.
            self.vel_target, ap.hold_m = v, p
            return a
        pt = (pt[0] + vt[0] * dt, pt[1] + vt[1] * dt, pt[2] + vt[2] * dt)
        self.vel_target, ap.hold_m = vt, pt
        opts = int(ap.params["GUID_OPTIONS"])
        kp_xy = 0.0 if opts & (1 << 4) else KP_POS_PER_S  # bit 4: don't stabilise position XY
        kv_xy = 0.0 if opts & (1 << 5) else KV_VEL_PER_S  # bit 5: don't stabilise velocity XY
        return (
            a[0] + kp_xy * (pt[0] - p[0]) + kv_xy * (vt[0] - v[0]),
            a[1] + kp_xy * (pt[1] - p[1]) + kv_xy * (vt[1] - v[1]),
            a[2] + KP_POS_PER_S * (pt[2] - p[2]) + KV_VEL_PER_S * (vt[2] - v[2]),
        )


__all__ = [
    "ArduPilotPersonality",
    "MODES",
    "GUIDED",
    "LOITER",
    "LAND_MODE",
    "BRAKE_MODE",
    "STABILIZE",
]
