"""PX4 (v1.16): OFFBOARD acceleration setpoints, AUTO.LOITER hold, bytewise integer parameters."""

from __future__ import annotations

import math

from swarmgcs.autopilots.base import AutopilotStrategy, CommandSpec, Mode, ParamSpec, TiltParam
from swarmgcs.mavlink.codec import mavlink

#: px4_custom_mode.h: custom_mode = main_mode << 16 | sub_mode << 24.
_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
_AUTO_SUB = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
}
_MODES: dict[str, tuple[int, int]] = {"offboard": (6, 0), "hold": (4, 3), "land": (4, 6), "brake": (4, 3)}
#: COM_OBL_RC_ACT values (PX4 parameter reference): 4 Land, 5 Hold. The default 0 (Position)
#: with no RC reports POSCTL yet sinks at ~0.7 m/s and lands: never leave it at that.
_LOSS_ACTION = {"hold": 5, "land": 4}


class PX4Strategy(AutopilotStrategy):
    name = "px4"
    param_encoding = "bytewise"  # PX4 sends integer parameters bit-cast into param_value
    launch = ("arm", "takeoff", "offboard")
    stream_before_offboard = True
    safe_stop = "hold"

    def keepalive_for(self, loss: float) -> float:
        # Offboard needs a stream of more than 2 Hz: 0.4 s keeps a 20 % margin under 0.5 s.
        return min(0.4, super().keepalive_for(loss))

    @property
    def loss_mode(self) -> Mode | None:
        # COM_OBL_RC_ACT (set below) is what PX4 does when setpoints stop; its failsafe framework
        # goes back to OFFBOARD, the intended mode, when they resume (recorded on 1.16 SITL).
        return self.cfg.on_setpoint_loss

    tilt_param = TiltParam("MPC_TILTMAX_AIR", 1.0)  # degrees

    def loss_params(self) -> tuple[ParamSpec, ...]:
        return (
            ParamSpec("COM_OF_LOSS_T", self.cfg.setpoint_timeout_s, mavlink.MAV_PARAM_TYPE_REAL32),
            ParamSpec("COM_OBL_RC_ACT", float(_LOSS_ACTION[self.cfg.on_setpoint_loss]), mavlink.MAV_PARAM_TYPE_INT32),
        )

    def mode_name(self, custom_mode: int) -> str:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = _MAIN.get(main, f"MODE{main}")
        return f"AUTO.{_AUTO_SUB.get(sub, sub)}" if main == 4 else name

    def in_mode(self, custom_mode: int, mode: Mode) -> bool:
        main, sub = _MODES[mode]
        return (custom_mode >> 16) & 0xFF == main and (main != 4 or (custom_mode >> 24) & 0xFF == sub)

    def set_mode(self, mode: Mode) -> CommandSpec:
        main, sub = _MODES[mode]
        return CommandSpec(
            mavlink.MAV_CMD_DO_SET_MODE,
            (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)),
            f"DO_SET_MODE {mode.upper()}",
        )

    def takeoff(self, rel_alt_m: float, home_amsl_m: float) -> CommandSpec:
        # PX4 NAV_TAKEOFF param7 is AMSL (NaN would mean MIS_TAKEOFF_ALT); lat/lon/yaw NaN = here.
        nan = math.nan
        return CommandSpec(
            mavlink.MAV_CMD_NAV_TAKEOFF,
            (nan, 0.0, 0.0, nan, nan, nan, home_amsl_m + rel_alt_m),
            f"NAV_TAKEOFF to {rel_alt_m:.1f} m",
        )
