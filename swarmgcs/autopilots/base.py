"""The interface every autopilot strategy implements."""

from __future__ import annotations

import math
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


#: What risk of a setpoint timeout a lossy link may carry, per run of sends (issue 15 part 5):
#: at 30 % loss each way that is 10 losses in a row survived, 11.5 sends per second per vehicle
#: with the 1 s timeout. Reason: over a 150 s flight of 5 vehicles (~9,000 sends) a timeout
#: then happens in about 1 flight of 20; one that does is survived (the vehicle holds or
#: brakes, then takes the stream back), at a cost in formation error.
LOSS_RISK = 1e-5


def survivable_losses(loss: float) -> int:
    """How many datagrams in a row may be lost so that losing more happens with probability
    under :data:`LOSS_RISK` (at least 1: one lost datagram never trips a timeout)."""
    if loss <= 0.0:
        return 1
    if loss >= 0.9:  # a link this bad cannot be outrun by sending more (cap: 0.9 → 110 in a row)
        loss = 0.9
    return max(1, math.ceil(math.log(LOSS_RISK) / math.log(loss)))


def recovers_from_setpoint_loss(strategy: AutopilotStrategy, custom_mode: int) -> bool:
    """Whether ``custom_mode`` is the strategy's own loss-of-setpoint failsafe, which the vehicle
    leaves by itself once setpoints arrive again (:meth:`AutopilotStrategy.loss_mode`)."""
    mode = strategy.loss_mode
    return mode is not None and strategy.in_mode(custom_mode, mode)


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
        return self.keepalive_for(0.0)

    def keepalive_for(self, loss: float) -> float:
        """Longest gap between setpoints on a link losing the fraction ``loss`` of its datagrams:
        enough sends per loss timeout that the vehicle misses every one of them with probability
        under :data:`LOSS_RISK` each time (``survivable_losses`` in a row, plus 1.5 sends of
        margin: 2.5 sends per timeout on a clean link, as before issue 15)."""
        return self.cfg.setpoint_timeout_s / (survivable_losses(loss) + 1.5)

    #: The mode the vehicle reports in its loss-of-setpoint failsafe, which it leaves for
    #: offboard/guided by itself when setpoints arrive again; None: it never changes mode.
    @property
    def loss_mode(self) -> Mode | None:
        return None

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
