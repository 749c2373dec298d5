"""ArduPilot Copter: GUIDED acceleration targets, BRAKE then LAND, float-cast parameters."""

from __future__ import annotations

from swarmgcs.autopilots.base import AutopilotStrategy, CommandSpec, Mode, ParamSpec, TiltParam
from swarmgcs.mavlink.codec import mavlink

#: Copter flight mode numbers (ArduCopter mode.h).
_NAMES = {
    0: "STABILIZE",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    20: "GUIDED_NOGPS",
}
_MODES: dict[str, int] = {"offboard": 4, "hold": 5, "brake": 17, "land": 9}
#: GUID_OPTIONS bits 4 and 5 (16 | 32): do not stabilise position / velocity XY, so an
#: acceleration target is flown as given instead of being integrated and held.
_RAW_ACCEL_BITS = 16 | 32


class ArduPilotStrategy(AutopilotStrategy):
    name = "ardupilot"
    param_encoding = "cast"  # ArduPilot sends every parameter value as a float
    launch = ("offboard", "arm", "takeoff")
    stream_before_offboard = False
    safe_stop = "brake"

    tilt_param = TiltParam("ANGLE_MAX", 0.01)  # centidegrees

    def loss_params(self) -> tuple[ParamSpec, ...]:
        # ArduPilot keeps flying the last acceleration for the whole GUID_TIMEOUT (3 s default),
        # then brakes: the mission's timeout bounds how far a stale command can carry a vehicle.
        params = [ParamSpec("GUID_TIMEOUT", self.cfg.setpoint_timeout_s, mavlink.MAV_PARAM_TYPE_REAL32)]
        if self.cfg.ardupilot_raw_accel:
            params.append(ParamSpec("GUID_OPTIONS", float(_RAW_ACCEL_BITS), mavlink.MAV_PARAM_TYPE_INT32))
        return tuple(params)

    def mode_name(self, custom_mode: int) -> str:
        return _NAMES.get(custom_mode, f"MODE{custom_mode}")

    def in_mode(self, custom_mode: int, mode: Mode) -> bool:
        return custom_mode == _MODES[mode]

    def set_mode(self, mode: Mode) -> CommandSpec:
        return CommandSpec(
            mavlink.MAV_CMD_DO_SET_MODE,
            (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(_MODES[mode])),
            f"DO_SET_MODE {self.mode_name(_MODES[mode])}",
        )

    def takeoff(self, rel_alt_m: float, home_amsl_m: float) -> CommandSpec:
        # ArduPilot NAV_TAKEOFF over COMMAND_LONG: param7 is metres above home.
        return CommandSpec(
            mavlink.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, rel_alt_m), f"NAV_TAKEOFF to {rel_alt_m:.1f} m"
        )
