"""PX4 (v1.16 SITL) personality.

Reproduces what a ground station sees from PX4: custom_mode = main << 16 | sub << 24
(``px4_custom_mode.h``), base_mode 29 at boot (AUTO.LOITER), 1 disarmed in OFFBOARD, 145 armed
in OFFBOARD; parameters encoded bytewise; STATUSTEXT only on links that have seen a GCS
heartbeat; OFFBOARD accepted while disarmed without setpoints but arming refused until they
stream; offboard loss after COM_OF_LOSS_T handled per COM_OBL_RC_ACT, and OFFBOARD again as soon as
setpoints resume; GCS loss per NAV_DLL_ACT.
"""

from __future__ import annotations

import math

from ..guidance import Limits, Vec, vec3
from ..mav import mavlink
from .base import (
    ACCEPTED,
    BRAKE,
    DENIED,
    DESCEND,
    FORCE_BIT,
    HOLD,
    IDLE,
    IGNORE_ACC,
    IGNORE_POS,
    IGNORE_VEL,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    INT32,
    LAND,
    REAL32,
    RTL,
    TAKEOFF,
    TEMPORARILY_REJECTED,
    TRACK,
    Mode,
    Param,
    Personality,
    Setpoint,
    decode_bytewise,
    encode_bytewise,
)

M = mavlink


def _cm(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


MANUAL = Mode("MANUAL", _cm(1), DESCEND, needs_position=False)
ALTCTL = Mode("ALTCTL", _cm(2), DESCEND, needs_position=False)
POSCTL = Mode("POSCTL", _cm(3), DESCEND)
AUTO_TAKEOFF = Mode("AUTO.TAKEOFF", _cm(4, 2), TAKEOFF)
AUTO_LOITER = Mode("AUTO.LOITER", _cm(4, 3), HOLD)
AUTO_MISSION = Mode("AUTO.MISSION", _cm(4, 4), HOLD)
AUTO_RTL = Mode("AUTO.RTL", _cm(4, 5), RTL)
AUTO_LAND = Mode("AUTO.LAND", _cm(4, 6), LAND)
ACRO = Mode("ACRO", _cm(5), DESCEND, needs_position=False)
OFFBOARD = Mode("OFFBOARD", _cm(6), TRACK)
STABILIZED = Mode("STABILIZED", _cm(7), DESCEND, needs_position=False)
MODES = (
    MANUAL,
    ALTCTL,
    POSCTL,
    AUTO_TAKEOFF,
    AUTO_LOITER,
    AUTO_MISSION,
    AUTO_RTL,
    AUTO_LAND,
    ACRO,
    OFFBOARD,
    STABILIZED,
)
_MANUAL_MODES = (MANUAL, ALTCTL, POSCTL, ACRO, STABILIZED)

#: PX4 needs setpoints "at more than 2 Hz" for OFFBOARD (PX4 docs, Offboard mode): a gap over
#: 0.5 s means no stream for arming / entering OFFBOARD.
PROOF_OF_LIFE_S = 0.5
#: Resuming setpoints ends the offboard-loss failsafe at once: PX4's failsafe framework treats
#: offboard loss as a mode fallback cleared when its condition clears (``Failsafe::
#: checkModeFallback``), so the user's OFFBOARD comes back, whatever COM_OBL_RC_ACT chose.
#: Recorded on PX4 1.16 SIH (real-sitl/px4-sih-1.16, hold 1.2 s single / streamed, COM_OBL_RC_ACT 0):
#: POSITION_TARGET_LOCAL_NED echoed our setpoints again 22–53 ms after the first new one, in both.
OFFBOARD_RESUME_S = 0.04


# MAV_PROTOCOL_CAPABILITY bits PX4 1.16 reports.
_CAPS = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)


def body_to_ned(v: tuple[float, float, float], yaw: float) -> tuple[float, float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


class PX4Personality(Personality):
    name = "px4"
    autopilot_type = M.MAV_AUTOPILOT_PX4
    capabilities = _CAPS
    flight_sw_version = (1 << 24) | (16 << 16) | (0 << 8) | 255  # v1.16.0 OFFICIAL
    sysid_param = "MAV_SYS_ID"
    modes = MODES
    #: PX4 SITL: the simulated GPS fixes within its first seconds; nothing observed to
    #: reproduce, so 0 (home at boot). Tests of slow-EKF handling use the ArduPilot personality.
    default_ekf_origin_delay_s = 0.0
    #: COM_DISARM_LAND default 2.0 s (land detector → disarm).
    default_land_disarm_delay_s = 2.0
    default_wait_for_client = False
    honours_request_data_stream = False
    armed_text = "Armed by external command"  # commander's message
    disarmed_text = "Disarmed by external command"
    unsupported_messages = frozenset({M.MAVLINK_MSG_ID_EKF_STATUS_REPORT})  # ArduPilot-only

    def __init__(self, ap) -> None:  # noqa: ANN001
        super().__init__(ap)
        self.offboard_intended = False
        self.gcs_failsafe = False
        #: when the first setpoint after an offboard-loss failsafe arrived (None: not yet)
        self._resume_from_s: float | None = None

    def default_params(self) -> dict[str, Param]:
        return {
            "MAV_SYS_ID": Param(self.ap.sysid, INT32),
            "MAV_COMP_ID": Param(1, INT32),
            "SYS_AUTOSTART": Param(4001, INT32),  # gz_x500 / generic quad
            "COM_OF_LOSS_T": Param(1.0, REAL32),  # PX4 default 1.0 s
            "COM_OBL_RC_ACT": Param(0, INT32),  # PX4 default 0 (position mode)
            "COM_RC_IN_MODE": Param(1, INT32),
            "COM_DISARM_LAND": Param(2.0, REAL32),
            "COM_DISARM_PRFLT": Param(10.0, REAL32),
            "COM_DL_LOSS_T": Param(10, INT32),  # PX4 default 10 s
            "NAV_DLL_ACT": Param(0, INT32),  # PX4 default 0 (disabled)
            "MIS_TAKEOFF_ALT": Param(2.5, REAL32),  # PX4 default 2.5 m
            "MPC_TKO_SPEED": Param(1.5, REAL32),
            "MPC_LAND_SPEED": Param(0.7, REAL32),
            "MPC_XY_VEL_MAX": Param(12.0, REAL32),
            "MPC_Z_VEL_MAX_UP": Param(3.0, REAL32),
            "MPC_Z_VEL_MAX_DN": Param(1.5, REAL32),
            "MPC_ACC_HOR": Param(3.0, REAL32),
            "MPC_ACC_UP_MAX": Param(4.0, REAL32),
            "MPC_TILTMAX_AIR": Param(45.0, REAL32),  # deg; PX4 default (real-sitl meta.json)
            "RTL_RETURN_ALT": Param(60.0, REAL32),
        }

    def boot_streams(self, link: int, position_rate_hz: float) -> dict[int, float]:
        # Link 0 is PX4's "onboard" mavlink instance, link 1 the "normal" GCS one
        # (mavlink_main.cpp stream tables, rates rounded; ATTITUDE reduced to keep CPU down).
        if link == 0:
            return {
                M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
                M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
                M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
                M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
                M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: position_rate_hz,
                M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: position_rate_hz,
                M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
                M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
                M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
                M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
            }
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
            M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
            M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
            M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        }

    def default_rate_hz(self, msgid: int, position_rate_hz: float) -> float:
        return self.boot_streams(0, position_rate_hz).get(msgid, 1.0)

    def encode_param(self, value: float, ptype: int) -> float:
        return encode_bytewise(value, ptype)

    def decode_param(self, raw: float, ptype: int) -> float:
        return decode_bytewise(raw, ptype)

    def boot_mode(self) -> Mode:
        return AUTO_LOITER

    def land_mode(self) -> Mode:
        return AUTO_LAND

    def rtl_mode(self) -> Mode:
        return AUTO_RTL

    def preflight_disarm_s(self) -> float:
        return float(self.ap.params["COM_DISARM_PRFLT"])

    def base_mode(self, mode: Mode, armed: bool) -> int:
        f = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if mode.custom_mode >> 16 & 0xFF == 4:
            f |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        elif mode in _MANUAL_MODES:
            f |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if armed:
            f |= M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        return f

    def mode_from_command(self, p1: float, p2: float, p3: float) -> Mode | None:
        if not int(p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        main, sub = int(p2), int(p3)
        if main == 4 and sub == 0:
            sub = 3  # AUTO without sub mode: LOITER
        return self.mode_from_custom(_cm(main, sub if main == 4 else 0))

    def statustext_allowed(self, link: int) -> bool:
        return self.ap.links[link].gcs_seen

    # -- decisions --------------------------------------------------------------------------
    def _stream_alive(self, now_s: float) -> bool:
        return now_s - self.ap.last_setpoint_s <= PROOF_OF_LIFE_S

    def request_mode(self, mode: Mode, now_s: float) -> tuple[int, str | None]:
        ap = self.ap
        if mode.needs_position and not ap.has_position:
            return TEMPORARILY_REJECTED, "Switching to mode is currently not possible: no position"
        if mode == OFFBOARD and ap.armed and not self._stream_alive(now_s):
            return TEMPORARILY_REJECTED, "Switching to Offboard is currently not possible"
        if mode in _MANUAL_MODES and ap.armed:
            return (
                TEMPORARILY_REJECTED,
                f"Switching to {mode.name} is currently not possible: no RC",
            )
        if mode in (AUTO_MISSION, AUTO_TAKEOFF):
            return TEMPORARILY_REJECTED, "Switching to mode is currently not possible: no mission"
        self.offboard_intended = mode == OFFBOARD
        ap.failsafe = None
        ap.set_mode(mode)
        return ACCEPTED, None

    def arm_check(self, now_s: float) -> tuple[int, str | None]:
        ap = self.ap
        if not ap.has_position:
            return TEMPORARILY_REJECTED, "Arming denied: no position estimate"
        if ap.mode == OFFBOARD and not self._stream_alive(now_s):
            return TEMPORARILY_REJECTED, "Arming denied: offboard setpoints not streaming"
        if ap.mode in (AUTO_LAND, AUTO_RTL):
            return TEMPORARILY_REJECTED, "Arming denied: not in an armable mode"
        return ACCEPTED, None

    def takeoff(self, alt_param: float, amsl: bool, now_s: float) -> tuple[int, str | None]:
        """NAV_TAKEOFF: param7 is AMSL; NaN means MIS_TAKEOFF_ALT above home."""
        ap = self.ap
        if not ap.has_position:
            return TEMPORARILY_REJECTED, "Takeoff denied: no position"
        if math.isfinite(alt_param):
            rel = alt_param - ap.home_geodetic[2]
        else:
            rel = float(ap.params["MIS_TAKEOFF_ALT"])
        if rel <= 0.0:
            return DENIED, "Takeoff denied: altitude below home"
        ap.takeoff_alt_m = rel
        self.offboard_intended = False
        ap.failsafe = None
        ap.set_mode(AUTO_TAKEOFF, TAKEOFF)
        ap.behaviour = TAKEOFF
        p = ap.position_true
        ap.hold_m = (p[0], p[1], p[2])
        return ACCEPTED, None

    def setpoint(self, msg: object, now_s: float) -> Setpoint | None:
        """PX4 ``MavlinkReceiver::handle_message_set_position_target_local_ned``: frames 1 and
        8; FORCE with acceleration rejected; a group counts unless all its bits are set."""
        ap = self.ap
        mask = int(msg.type_mask)  # type: ignore[attr-defined]
        frame = int(msg.coordinate_frame)  # type: ignore[attr-defined]
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
            return None
        use_pos = (mask & IGNORE_POS) != IGNORE_POS
        use_vel = (mask & IGNORE_VEL) != IGNORE_VEL
        use_acc = (mask & IGNORE_ACC) != IGNORE_ACC
        if mask & FORCE_BIT and use_acc:
            return None
        if not (use_pos or use_vel or use_acc):
            return None
        pos_n = vec3((msg.x, msg.y, msg.z))  # type: ignore[attr-defined]
        vel_n = vec3((msg.vx, msg.vy, msg.vz))  # type: ignore[attr-defined]
        acc_n = vec3((msg.afx, msg.afy, msg.afz))  # type: ignore[attr-defined]
        if not all(math.isfinite(c) for c in pos_n + vel_n + acc_n if use_pos or use_vel or use_acc):
            # PX4 treats NaN as "axis not controlled"; the emulator holds that axis at zero.
            pos_n = vec3([c if math.isfinite(c) else 0.0 for c in pos_n])
            vel_n = vec3([c if math.isfinite(c) else 0.0 for c in vel_n])
            acc_n = vec3([c if math.isfinite(c) else 0.0 for c in acc_n])
        f = ap.ned_frame
        pos = vel = acc = None
        if frame == M.MAV_FRAME_BODY_NED:
            cur, _ = ap.ned()
            if use_pos:
                d = body_to_ned(pos_n, ap.yaw_rad)
                pos_n = (cur[0] + d[0], cur[1] + d[1], cur[2] + d[2])
            vel_n, acc_n = body_to_ned(vel_n, ap.yaw_rad), body_to_ned(acc_n, ap.yaw_rad)
        if use_pos:
            pos = vec3(f.position_to_mission(pos_n))
        if use_vel:
            vel = vec3(f.vector_to_mission(vel_n))
        if use_acc:
            acc = vec3(f.vector_to_mission(acc_n))
        yaw = None if mask & IGNORE_YAW else float(msg.yaw)  # type: ignore[attr-defined]
        yaw_rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)  # type: ignore[attr-defined]
        sp = Setpoint(pos, vel, acc, yaw, yaw_rate, mask, frame, now_s)
        if now_s - ap.last_setpoint_s > PROOF_OF_LIFE_S:
            ap.setpoint_stream_start_s = now_s
        ap.last_setpoint_s = now_s
        if ap.failsafe == "offboard" and self._resume_from_s is None:
            self._resume_from_s = now_s
        ap.setpoint = sp
        if yaw is not None and math.isfinite(yaw):
            ap.yaw_rad = yaw
        ap.yaw_rate_rps = yaw_rate if yaw_rate is not None and math.isfinite(yaw_rate) else 0.0
        return sp

    def tick(self, now_s: float) -> None:
        ap = self.ap
        if ap.behaviour == TAKEOFF and ap.armed and ap.alt_rel_m >= ap.takeoff_alt_m - 0.1:
            ap.hold_m = (ap.hold_m[0], ap.hold_m[1], ap.home_m[2] + ap.takeoff_alt_m)
            ap.set_mode(AUTO_LOITER, HOLD)
            ap.hold_m = (ap.hold_m[0], ap.hold_m[1], ap.home_m[2] + ap.takeoff_alt_m)
        if not ap.armed:
            return
        loss_t = float(ap.params["COM_OF_LOSS_T"])
        if self.offboard_intended and ap.failsafe is None and now_s - ap.last_setpoint_s > loss_t + 1e-9:
            self._offboard_lost()
        elif (
            ap.failsafe == "offboard"
            and self.offboard_intended
            and self._resume_from_s is not None
            and now_s - self._resume_from_s >= OFFBOARD_RESUME_S - 1e-9
        ):
            ap.failsafe = None
            ap.event("offboard_resumed")
            ap.set_mode(OFFBOARD, TRACK)
        self._gcs_check(now_s)

    def _offboard_lost(self) -> None:
        ap = self.ap
        act = int(ap.params["COM_OBL_RC_ACT"])
        ap.event("offboard_loss")
        ap.statustext("Failsafe activated", M.MAV_SEVERITY_CRITICAL)
        ap.failsafe = "offboard"
        self._resume_from_s = None
        # COM_OBL_RC_ACT: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold. With no
        # RC the manual ones report their mode but descend (observed on 1.16 SITL): recorded
        # (px4-sih-1.16, act 0) as a velocity setpoint, type_mask 31: vz 0.7 m/s down
        # (MPC_LAND_SPEED), horizontal acceleration 0 (see acceleration()).
        if act == 3:
            ap.set_mode(AUTO_RTL, RTL, text=False)
        elif act == 4:
            ap.set_mode(AUTO_LAND, LAND, text=False)
        elif act == 5:
            ap.set_mode(AUTO_LOITER, HOLD, text=False)
        else:
            ap.set_mode({1: ALTCTL, 2: MANUAL}.get(act, POSCTL), DESCEND, text=False)

    def _gcs_check(self, now_s: float) -> None:
        ap = self.ap
        act = int(ap.params["NAV_DLL_ACT"])
        if ap.last_gcs_heartbeat_s is None or act == 0:
            return
        lost = now_s - ap.last_gcs_heartbeat_s > float(ap.params["COM_DL_LOSS_T"]) + 1e-9
        if lost and not self.gcs_failsafe:
            self.gcs_failsafe = True
            ap.event("gcs_failsafe")
            ap.statustext("Failsafe activated: no connection to ground station", M.MAV_SEVERITY_CRITICAL)
            self.offboard_intended = False
            ap.failsafe = "gcs"
            # NAV_DLL_ACT: 1 hold, 2 return, 3 land, 5 terminate, 6 disarm.
            if act == 1:
                ap.set_mode(AUTO_LOITER, HOLD, text=False)
            elif act == 2:
                ap.set_mode(AUTO_RTL, RTL, text=False)
            elif act == 3:
                ap.set_mode(AUTO_LAND, LAND, text=False)
            elif act in (5, 6):
                ap.disarm("data link lost")
        elif not lost and self.gcs_failsafe:
            self.gcs_failsafe = False
            if ap.failsafe == "gcs":
                ap.failsafe = None

    def limits(self) -> Limits:
        p = self.ap.params
        dyn = self.ap.fleet.dyn
        return Limits(
            v_xy_mps=min(float(p["MPC_XY_VEL_MAX"]), dyn.v_max_mps),
            v_up_mps=float(p["MPC_Z_VEL_MAX_UP"]),
            v_down_mps=float(p["MPC_Z_VEL_MAX_DN"]),
            a_xy_mps2=min(float(p["MPC_ACC_HOR"]), dyn.a_max_mps2),
            a_z_mps2=min(float(p["MPC_ACC_UP_MAX"]), dyn.a_max_mps2),
        )

    def takeoff_limits(self) -> Limits:
        lim = self.limits()
        return Limits(
            lim.v_xy_mps,
            float(self.ap.params["MPC_TKO_SPEED"]),
            lim.v_down_mps,
            lim.a_xy_mps2,
            lim.a_z_mps2,
        )

    def land_speed_mps(self, alt_m: float) -> float:
        return float(self.ap.params["MPC_LAND_SPEED"])

    def rtl_alt_m(self) -> float:
        return float(self.ap.params["RTL_RETURN_ALT"])

    def open_loop(self) -> bool:
        # The no-RC descend levels the vehicle horizontally (acceleration 0, drag slows it), so
        # nothing is fed forward there; its vertical feed-forward is added in acceleration().
        return self.ap.behaviour == DESCEND or super().open_loop()

    def acceleration(self, now_s: float) -> Vec:
        ap = self.ap
        if ap.behaviour == TRACK and ap.mode != OFFBOARD:
            ap.behaviour = HOLD
        if ap.behaviour == DESCEND:
            # PX4's failsafe descend (recorded: POSITION_TARGET_LOCAL_NED type_mask 31, afx = afy
            # = 0, vz = MPC_LAND_SPEED): a vertical velocity loop only; horizontally the vehicle
            # coasts and its drag slows it, as SIH's did.
            a = super().acceleration(now_s)
            ff = ap.fleet.feed_forward(ap.index)
            return (0.0, 0.0, a[2] + ff[2])
        return super().acceleration(now_s)


__all__ = [
    "PX4Personality",
    "MODES",
    "OFFBOARD",
    "AUTO_LOITER",
    "AUTO_LAND",
    "POSCTL",
    "BRAKE",
    "IDLE",
]
