"""The interface every autopilot strategy implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, Literal

from swarmgcs.errors import SwarmgcsError
from swarmgcs.mavlink.codec import mavlink
from swarmgcs.mavlink.link import ParamEncoding, Telemetry
from swarmgcs.mission.schema import AutopilotConfig

Mode = Literal["offboard", "hold", "brake", "land"]
LaunchStep = Literal["arm", "takeoff", "offboard"]

#: The "magic" param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces arming/disarming (both autopilots).
FORCE_MAGIC = 21196.0
#: SYS_STATUS bits MAVSDK's health check wants: gyro, accel, mag, GPS.
_HEALTH_BITS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
)


class UnsupportedAutopilot(SwarmgcsError):
    exit_status = 3


@dataclass(frozen=True)
class CommandSpec:
    """A COMMAND_LONG to send: command id, up to 7 params, a label for messages."""

    command: int
    params: tuple[float, ...]
    label: str


@dataclass(frozen=True)
class ParamSpec:
    """A parameter the strategy sets before flight and reads back."""

    name: str
    value: float
    param_type: int


@dataclass(frozen=True)
class TiltParam:
    """The parameter holding an autopilot's maximum tilt, and its scale to degrees."""

    name: str
    deg_per_unit: float


class AutopilotStrategy(ABC):
    """What differs between autopilots: modes, arming, take-off, setpoint keep-alive, failsafes."""

    name: ClassVar[str]
    param_encoding: ClassVar[ParamEncoding]
    #: Order of the launch: PX4 arms and takes off in AUTO, then streams and enters OFFBOARD;
    #: ArduPilot enters GUIDED first, then arms and takes off in it.
    launch: ClassVar[tuple[LaunchStep, ...]]
    #: Mode for a safe stop before landing (PX4 hold = AUTO.LOITER, ArduPilot BRAKE).
    safe_stop: ClassVar[Mode]
    #: PX4 enters OFFBOARD only while setpoints already stream; ArduPilot takes GUIDED without,
    #: and a guided target sent during its take-off would replace the take-off.
    stream_before_offboard: ClassVar[bool]

    def __init__(self, cfg: AutopilotConfig) -> None:
        self.cfg = cfg

    @property
    def keepalive_s(self) -> float:
        """Longest gap between setpoints: 2.5 sends per loss timeout, so one lost datagram never
        trips it; for PX4 also under 0.5 s (offboard needs more than 2 Hz)."""
        return self.cfg.setpoint_timeout_s / 2.5

    #: Where the vehicle keeps its maximum tilt (the command cap, issue 11); None: not read.
    tilt_param: ClassVar[TiltParam | None] = None

    @abstractmethod
    def loss_params(self) -> tuple[ParamSpec, ...]:
        """Parameters that fix what the vehicle does when setpoints stop (set and read back)."""

    @abstractmethod
    def mode_name(self, custom_mode: int) -> str: ...

    @abstractmethod
    def in_mode(self, custom_mode: int, mode: Mode) -> bool: ...

    @abstractmethod
    def set_mode(self, mode: Mode) -> CommandSpec: ...

    @abstractmethod
    def takeoff(self, rel_alt_m: float, home_amsl_m: float) -> CommandSpec:
        """NAV_TAKEOFF to ``rel_alt_m`` above home (each autopilot's altitude semantics)."""

    def arm(self, arm: bool = True, force: bool = False) -> CommandSpec:
        return CommandSpec(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0 if arm else 0.0, FORCE_MAGIC if force else 0.0),
            "ARM" if arm else "DISARM",
        )

    def preflight_problem(self, t: Telemetry, has_origin: bool) -> str | None:
        """Why the vehicle is not ready to arm yet, or None."""
        if t.position_ned is None:
            return "no position estimate (LOCAL_POSITION_NED) yet"
        if not has_origin:
            return "no EKF origin / home (GPS_GLOBAL_ORIGIN, HOME_POSITION) yet"
        if t.sensors_present and (t.sensors_health & _HEALTH_BITS) != (t.sensors_present & _HEALTH_BITS):
            return "sensors unhealthy (SYS_STATUS)"
        return None

    def streams(self) -> tuple[tuple[int, float], ...]:
        """Messages and rates (Hz) to request: what the ground station reads."""
        return (
            (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
            (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
            (mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0.5),
            (mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0.5),
            (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0),
            (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
        )
