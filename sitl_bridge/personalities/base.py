"""What every personality provides, and the behaviour both autopilots share.

A personality is a per-vehicle strategy object: mode table, parameters, HEARTBEAT encoding,
arming/takeoff/landing rules, SET_POSITION_TARGET_LOCAL_NED acceptance and failsafes. The
autopilot (``sitl_bridge.autopilot``) calls only the methods below and never asks which
autopilot it is (design rule 2).
"""

from __future__ import annotations

import math
import struct
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..guidance import Limits, Vec, brake, descend, to_point, track
from ..mav import mavlink

if TYPE_CHECKING:
    from ..autopilot import Autopilot

# MAV_RESULT values (common.xml).
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED

#: MAV_CMD_COMPONENT_ARM_DISARM param2 magic that forces arming/disarming (both autopilots).
FORCE_MAGIC = 21196.0

#: SET_POSITION_TARGET_LOCAL_NED type_mask bits (MAVLink common.xml POSITION_TARGET_TYPEMASK),
#: shared by both personalities: each tells which groups its autopilot honours.
IGNORE_POS = 0b111
IGNORE_VEL = 0b111 << 3
IGNORE_ACC = 0b111 << 6
FORCE_BIT = 1 << 9
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11

# Behaviours: what the vehicle physically does, independent of the mode's name.
IDLE = "idle"  # on the ground, or free (motors off)
HOLD = "hold"  # hold a position
TRACK = "track"  # follow an offboard / guided setpoint
TAKEOFF = "takeoff"  # climb to an altitude above a fixed xy
LAND = "land"  # descend and land at a fixed xy
DESCEND = "descend"  # PX4 no-RC failsafe descend (lands too)
BRAKE = "brake"  # velocity to zero, then hold
RTL = "rtl"  # climb, fly home, land


@dataclass(frozen=True)
class Mode:
    """A flight mode: its name as the autopilot's GCS shows it, its ``custom_mode`` and the
    behaviour it starts with."""

    name: str
    custom_mode: int
    behaviour: str
    needs_position: bool = True


@dataclass(frozen=True)
class Param:
    """A parameter's default and MAV_PARAM_TYPE."""

    value: float
    type: int


REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT8 = mavlink.MAV_PARAM_TYPE_INT8


def encode_bytewise(value: float, ptype: int) -> float:
    """PX4's PARAM_VALUE encoding: an integer's bytes reinterpreted as a float32."""
    if ptype == REAL32:
        return float(value)
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def decode_bytewise(raw: float, ptype: int) -> float:
    if ptype == REAL32:
        return float(raw)
    return float(struct.unpack("<i", struct.pack("<f", raw))[0])


@dataclass
class Setpoint:
    """An accepted position-target, converted to the mission frame (None = ignored group)."""

    pos: Vec | None
    vel: Vec | None
    acc: Vec | None
    yaw_rad: float | None
    yaw_rate_rps: float | None
    type_mask: int
    frame: int
    received_s: float


class Personality(ABC):
    """Base strategy. Subclasses set the class attributes and implement the abstract methods."""

    name: str
    autopilot_type: int
    capabilities: int
    flight_sw_version: int
    sysid_param: str
    modes: tuple[Mode, ...]
    #: Default ``{msgid: rate_hz}`` streamed on each link from boot (``link`` 0 or 1).
    default_ekf_origin_delay_s: float
    default_land_disarm_delay_s: float
    default_wait_for_client: bool
    honours_request_data_stream: bool = False
    #: How the simulator serves its links: ``"udp"`` (PX4 SITL's mavlink UDP instances, one
    #: datagram = whole packets) or ``"tcp"`` (ArduPilot SITL's TCP serial ports, a byte stream).
    transport: str = "udp"
    #: STATUSTEXT on arming / disarming by command.
    armed_text: str = "Armed"
    disarmed_text: str = "Disarmed"
    #: Message ids this autopilot never sends (requests for them are denied).
    unsupported_messages: frozenset[int] = frozenset()

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap

    # -- tables -----------------------------------------------------------------------------
    @abstractmethod
    def default_params(self) -> dict[str, Param]: ...

    @abstractmethod
    def boot_streams(self, link: int, position_rate_hz: float) -> dict[int, float]: ...

    @abstractmethod
    def default_rate_hz(self, msgid: int, position_rate_hz: float) -> float:
        """Rate SET_MESSAGE_INTERVAL with interval 0 ("default") restores."""

    @abstractmethod
    def encode_param(self, value: float, ptype: int) -> float: ...

    @abstractmethod
    def decode_param(self, raw: float, ptype: int) -> float: ...

    @abstractmethod
    def boot_mode(self) -> Mode: ...

    @abstractmethod
    def base_mode(self, mode: Mode, armed: bool) -> int: ...

    @abstractmethod
    def mode_from_command(self, p1: float, p2: float, p3: float) -> Mode | None: ...

    @abstractmethod
    def statustext_allowed(self, link: int) -> bool: ...

    @abstractmethod
    def land_mode(self) -> Mode: ...

    @abstractmethod
    def rtl_mode(self) -> Mode: ...

    @abstractmethod
    def preflight_disarm_s(self) -> float:
        """Armed on the ground without taking off for this long disarms (0 = never)."""

    def gcs_heartbeat_counts(self, msg: object) -> bool:
        """Whether this HEARTBEAT keeps the GCS-loss failsafe from firing (default: any GCS)."""
        return int(msg.type) == mavlink.MAV_TYPE_GCS  # type: ignore[attr-defined]

    def mode_from_custom(self, custom_mode: int) -> Mode | None:
        for m in self.modes:
            if m.custom_mode == custom_mode:
                return m
        return None

    # -- decisions --------------------------------------------------------------------------
    @abstractmethod
    def request_mode(self, mode: Mode, now_s: float) -> tuple[int, str | None]:
        """A client asks for ``mode``: result and optional STATUSTEXT; switches on ACCEPTED."""

    @abstractmethod
    def arm_check(self, now_s: float) -> tuple[int, str | None]: ...

    @abstractmethod
    def takeoff(self, alt_param: float, amsl: bool, now_s: float) -> tuple[int, str | None]: ...

    @abstractmethod
    def setpoint(self, msg: object, now_s: float) -> Setpoint | None:
        """SET_POSITION_TARGET_LOCAL_NED: the accepted setpoint, or None (rejected, counted)."""

    @abstractmethod
    def tick(self, now_s: float) -> None:
        """Per physics step: failsafes and automatic mode transitions."""

    # -- shared behaviour -------------------------------------------------------------------
    def plant_name(self) -> str:
        """The identified plant of this autopilot as configured now (issue 11)."""
        from ..vehicle import personality_plant

        return personality_plant(self.name)

    def open_loop(self) -> bool:
        """Whether the acceleration asked now goes straight to the plant (an acceleration-only
        setpoint: drag shows, as recorded on real SITL) rather than through the autopilot's
        own position/velocity loops, whose integrators cancel the drag (fed forward)."""
        ap = self.ap
        sp = ap.setpoint
        return ap.behaviour == TRACK and sp is not None and sp.pos is None and sp.vel is None

    @abstractmethod
    def limits(self) -> Limits: ...

    def takeoff_limits(self) -> Limits:
        return self.limits()

    def land_speed_mps(self, alt_m: float) -> float:
        return 0.7

    def brake_gain_per_s(self) -> float:
        return 1.5

    def acceleration(self, now_s: float) -> Vec:
        """The acceleration (mission frame, m/s²) the current behaviour asks for."""
        ap = self.ap
        p, v = ap.fleet.lead_state(ap.index)
        b = ap.behaviour
        lim = self.limits()
        if b == TRACK and ap.setpoint is not None:
            sp = ap.setpoint
            return track(p, v, sp.pos, sp.vel, sp.acc, *self.track_gains())
        if b == TRACK:
            return to_point(p, v, ap.hold_m, lim)
        if b == HOLD:
            return to_point(p, v, ap.hold_m, lim)
        if b == TAKEOFF:
            return to_point(
                p,
                v,
                (ap.hold_m[0], ap.hold_m[1], ap.home_m[2] + ap.takeoff_alt_m),
                self.takeoff_limits(),
            )
        if b in (LAND, DESCEND):
            return descend(p, v, (ap.hold_m[0], ap.hold_m[1]), self.land_speed_mps(ap.alt_rel_m), lim)
        if b == BRAKE:
            return brake(v, self.brake_gain_per_s(), lim.a_xy_mps2)
        if b == RTL:
            return self._rtl(p, v, lim)
        return (0.0, 0.0, 0.0)

    def track_gains(self) -> tuple[float, float]:
        from ..guidance import KP_POS_PER_S, KV_VEL_PER_S

        return KP_POS_PER_S, KV_VEL_PER_S

    def rtl_alt_m(self) -> float:
        return 10.0

    def _rtl(self, p: Vec, v: Vec, lim: Limits) -> Vec:
        ap = self.ap
        home = ap.home_m
        climb_z = home[2] + max(self.rtl_alt_m(), ap.rtl_start_alt_m)
        dxy = math.hypot(p[0] - home[0], p[1] - home[1])
        if dxy > 1.0 and p[2] < climb_z - 0.5:
            return to_point(p, v, (ap.hold_m[0], ap.hold_m[1], climb_z), lim)
        if dxy > 0.3:
            ap.hold_m = (home[0], home[1], climb_z)
            return to_point(p, v, ap.hold_m, lim)
        return descend(p, v, (home[0], home[1]), self.land_speed_mps(ap.alt_rel_m), lim)
