"""One vehicle's MAVLink link, sans-IO: bytes and time in, telemetry, results and bytes out.

The runtime feeds received bytes with :meth:`VehicleLink.receive`, calls :meth:`VehicleLink.poll`
on a timer (GCS heartbeat, retries, timeouts) and sends whatever :meth:`take_outgoing` returns.
Requests (commands, parameters) state their timeout and retries and end ``done`` or ``failed``
with a reason a user can act on. Telemetry stays in the vehicle's NED; the one conversion into
the mission frame is :meth:`VehicleLink.state_m`, through the vehicle's own origin.
"""

from __future__ import annotations

import enum
import math
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from swarmgcs.errors import IllegalTransition
from swarmgcs.mavlink.codec import Codec, MAVLinkMessage, mavlink
from swarmgcs.mavlink.signing import LinkSigning, SigningConfig
from swarmgcs.world.frames import GeoOrigin, NedFrame

Array = NDArray[np.float64]
ParamEncoding = Literal["bytewise", "cast"]

#: SET_POSITION_TARGET_LOCAL_NED type_mask for acceleration only: ignore position (1|2|4),
#: velocity (8|16|32), yaw (1024) and yaw rate (2048) = 0x0C3F = 3135 (MAVLink common.xml).
ACCEL_ONLY_TYPE_MASK = 0x0C3F
#: 0.5 s per attempt: MAVSDK's command default (MavlinkCommandSender). 15 retries, not MAVSDK's 3
#: (issue 15 part 5): on a radio losing 30 % each way an attempt's round trip gets through with
#: p = 0.7² = 0.49, so 4 attempts fail 1 time in 15 (a flight makes ~75 requests: it would not
#: get off the ground); 16 attempts fail 1 time in 48,000 (0.51¹⁶). A vehicle that is not there
#: at all is reported after 8 s instead of 2 s.
COMMAND_TIMEOUT_S = 0.5
COMMAND_RETRIES = 15
#: Parameter reads and writes: the same budget (PARAM_VALUE answers as fast as an ACK).
PARAM_TIMEOUT_S = COMMAND_TIMEOUT_S
PARAM_RETRIES = COMMAND_RETRIES
#: A COMMAND_ACK of IN_PROGRESS (e.g. a long calibration) extends the wait by this much each time.
IN_PROGRESS_EXTENSION_S = 3.0
#: TIMESYNC every second; the offset comes from the smallest round trip of the last 10.
TIMESYNC_PERIOD_S = 1.0
TIMESYNC_WINDOW = 10
#: A vehicle clock this far behind its usual place on ours has restarted (a reboot).
_REBOOT_JUMP_S = 5.0
#: How far back a STATUSTEXT still explains a refusal ("Arm: Need Position Estimate").
REASON_WINDOW_S = 2.0
#: Autopilots often send the reason for a refusal just *after* the COMMAND_ACK (PX4 queues its
#: STATUSTEXT separately): a refusal waits this long for it before it is reported.
REASON_GRACE_S = 0.3
#: The downlink's loss is estimated from the vehicle's sequence numbers over this many of its
#: last messages (at 50 Hz position telemetry and the other streams: about the last 4 s).
LOSS_WINDOW = 256
#: Fewer messages than this say nothing yet (one lost of the first ten is not a 10 % link).
LOSS_MIN_MESSAGES = 64


class RequestState(enum.StrEnum):
    """Where a :class:`Request` is: awaiting its answer, or finished one way or the other."""

    PENDING = "pending"  #: sent (perhaps retried), no answer yet; a refusal may be awaiting its reason
    DONE = "done"  #: answered as asked (ACCEPTED, the parameter echoed)
    FAILED = "failed"  #: refused, answered otherwise or unanswered after every retry (``error`` says which)


#: The states each request state may go to: a request finishes once, and stays finished.
REQUEST_TRANSITIONS: dict[RequestState, tuple[RequestState, ...]] = {
    RequestState.PENDING: (RequestState.DONE, RequestState.FAILED),
    RequestState.DONE: (),
    RequestState.FAILED: (),
}


class Request:
    """A command or parameter transaction awaiting its answer.

    ``state`` moves by :data:`REQUEST_TRANSITIONS` only (:meth:`finish`); finishing a finished
    request raises :class:`~swarmgcs.errors.IllegalTransition`.
    """

    def __init__(
        self, kind: str, label: str, key: Any, build: Callable[[int], MAVLinkMessage], timeout_s: float, retries: int
    ) -> None:
        self.kind = kind
        self.label = label
        self.key = key
        self.build = build
        self.timeout_s = timeout_s
        self.retries = retries
        self.attempts = 0
        self.deadline_s = -math.inf
        self.state = RequestState.PENDING
        self.result: Any = None
        self.error: str | None = None
        self.refusal: str | None = None  #: set on a refusing ACK while the reason may still come
        self._callbacks: list[Callable[[Request], None]] = []

    @property
    def done(self) -> bool:
        return self.state is not RequestState.PENDING

    def add_done_callback(self, fn: Callable[[Request], None]) -> None:
        if self.done:
            fn(self)
        else:
            self._callbacks.append(fn)

    def finish(self, state: RequestState, result: Any = None, error: str | None = None) -> None:
        """End the request ``state`` (DONE or FAILED) with its ``result`` and ``error``, then call
        its callbacks; raises :class:`~swarmgcs.errors.IllegalTransition` if it has ended already."""
        self.state = IllegalTransition.check(REQUEST_TRANSITIONS, f"request {self.label!r}", self.state, state)
        self.result, self.error = result, error
        for fn in self._callbacks:
            fn(self)
        self._callbacks.clear()


@dataclass
class Telemetry:
    """What the ground station knows of one vehicle, as the vehicle reported it (NED, SI units)."""

    heartbeat_s: float | None = None
    autopilot: int | None = None
    mav_type: int | None = None
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    position_ned: Array | None = None
    velocity_ned: Array | None = None
    position_s: float | None = None  #: receive time of the last LOCAL_POSITION_NED
    time_boot_s: float | None = None  #: the vehicle's own clock in that message (time_boot_ms)
    #: min over samples of (receive time − time_boot): maps the vehicle's clock onto ours with
    #: the link's smallest latency, so a sample's own extra delay shows in :meth:`sample_time_s`.
    boot_offset_s: float | None = None

    #: Receive time of the last HEARTBEAT signed with our key (None: none yet, or no signing).
    signed_heartbeat_s: float | None = None

    #: TIMESYNC: our clock minus the vehicle's, from the round trip with the smallest delay,
    #: and that round-trip time.
    clock_offset_s: float | None = None
    rtt_s: float | None = None

    @property
    def sample_time_s(self) -> float | None:
        """When (our clock) the last LOCAL_POSITION_NED was measured, as best known: through
        TIMESYNC once it has answered, else assuming the link's smallest delay is zero."""
        if self.time_boot_s is None:
            return self.position_s
        if self.clock_offset_s is not None:
            return self.time_boot_s + self.clock_offset_s
        return self.time_boot_s + self.boot_offset_s if self.boot_offset_s is not None else self.position_s

    global_position: tuple[float, float, float] | None = None  #: lat, lon (deg), alt AMSL (m)
    relative_alt_m: float | None = None
    home: tuple[float, float, float, tuple[float, float, float]] | None = None  #: lat, lon, alt, local NED
    origin: tuple[float, float, float] | None = None  #: GPS_GLOBAL_ORIGIN lat, lon, alt
    landed_state: int = 0
    sensors_health: int = 0
    sensors_present: int = 0
    statustexts: deque[tuple[float, int, str]] = field(default_factory=lambda: deque(maxlen=50))
    params: dict[str, float] = field(default_factory=dict)

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def _plausible_geodetic(lat_e7: int, lon_e7: int, alt_mm: int) -> bool:
    """A latitude and longitude on Earth (degE7, MAVLink's units); any altitude an int holds."""
    return abs(lat_e7) <= 900_000_000 and abs(lon_e7) <= 1_800_000_000


def _float_bits_of_int(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def _int_of_float_bits(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


_INT_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8,
    mavlink.MAV_PARAM_TYPE_INT8,
    mavlink.MAV_PARAM_TYPE_UINT16,
    mavlink.MAV_PARAM_TYPE_INT16,
    mavlink.MAV_PARAM_TYPE_UINT32,
    mavlink.MAV_PARAM_TYPE_INT32,
}


class VehicleLink:
    """The ground station's end of one vehicle's MAVLink link (sans-IO).

    ``name`` (the URL) appears in every error. The link binds to the first autopilot that sends
    a HEARTBEAT from component 1 (with ``sysid``: from that system only) and ignores every other
    system afterwards. With ``signing`` every packet it sends is signed with ``link_id`` in its
    signature (one id per link), and incoming packets are checked
    (:class:`~swarmgcs.mavlink.signing.LinkSigning`).
    """

    def __init__(
        self,
        name: str,
        mission_origin: GeoOrigin,
        codec: Codec | None = None,
        heartbeat_period_s: float = 1.0,
        signing: SigningConfig | None = None,
        link_id: int = 0,
        sysid: int | None = None,
    ) -> None:
        self.name = name
        #: Bind only to this system (a link shared by several vehicles); None: the first heard.
        self.sysid = sysid
        self.codec = codec or Codec()
        self.signing = LinkSigning(self.codec.mav, signing, link_id) if signing is not None else None
        self.mission_origin = mission_origin
        self.telemetry = Telemetry()
        self.target: tuple[int, int] | None = None
        self.param_encoding: ParamEncoding = "cast"
        self.heartbeat_period_s = heartbeat_period_s
        self._next_heartbeat_s = -math.inf
        self._next_timesync_s = -math.inf
        self._timesync_sent: dict[int, float] = {}
        self._timesync_samples: deque[tuple[float, float]] = deque(maxlen=TIMESYNC_WINDOW)
        self._outbox: list[bytes] = []
        self._sent: list[bytes] = []
        self._requests: list[Request] = []
        #: Commands waiting for an earlier one of the same id to finish: a COMMAND_ACK names only
        #: the command, so two in flight at once (SET_MESSAGE_INTERVAL for two messages) cannot
        #: be told apart, and on a lossy link one's ACK would finish the other (issue 15 part 5).
        self._queued: list[Request] = []
        self._frame: NedFrame | None = None
        #: Vectors need only the mission's bearing, so setpoints can go out before the origin is known.
        self._vectors = NedFrame((0.0, 0.0, 0.0), mission_origin.x_bearing_deg)
        self.ignored_foreign = 0
        #: Other autopilots heard on this link: a port shared by several vehicles (a
        #: misconfiguration: a ``udpin:`` socket answers whoever spoke last).
        self.foreign_systems: set[int] = set()
        #: Per message of the vehicle's autopilot: how many of its messages were missed before it
        #: (MAVLink's 8-bit sequence number; one counter per link on both autopilots).
        #: Messages whose values cannot be true (non-finite positions, a second EKF origin)
        #: dropped by the handlers: garbage that got past the CRC, or a spoofer.
        self.implausible = 0
        self._seq_gaps: deque[int] = deque(maxlen=LOSS_WINDOW)
        self._seq_missed = 0
        self._last_seq: int | None = None
        self._handlers: dict[str, Callable[[MAVLinkMessage, float], None] | None] = {
            "HEARTBEAT": self._on_heartbeat,
            "LOCAL_POSITION_NED": self._on_local_position,
            "GLOBAL_POSITION_INT": self._on_global_position,
            "HOME_POSITION": self._on_home,
            "GPS_GLOBAL_ORIGIN": self._on_origin,
            "EXTENDED_SYS_STATE": self._on_extended_state,
            "SYS_STATUS": self._on_sys_status,
            "STATUSTEXT": self._on_statustext,
            "TIMESYNC": self._on_timesync,
            "COMMAND_ACK": self._on_command_ack,
            "PARAM_VALUE": self._on_param_value,
            # Seen and deliberately ignored: nothing in the ground station uses them.
            "ATTITUDE": None,
            "GPS_RAW_INT": None,
            "BATTERY_STATUS": None,
            "POSITION_TARGET_LOCAL_NED": None,
            "AUTOPILOT_VERSION": None,
            "EKF_STATUS_REPORT": None,
            "VFR_HUD": None,
            "SYSTEM_TIME": None,
            "RADIO_STATUS": None,
        }

    # --- bytes in ---------------------------------------------------------------------------
    def receive(self, data: bytes, now_s: float, datagram: bool = False) -> list[MAVLinkMessage]:
        """Feed received bytes (``datagram=True`` for one whole UDP datagram); returns the decoded
        messages (for the tlog), telemetry updated."""
        msgs = self.codec.decode(data, datagram)
        for msg in msgs:
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            mtype = msg.get_type()
            if self.target is None:
                if (
                    mtype == "HEARTBEAT"
                    and src[1] == mavlink.MAV_COMP_ID_AUTOPILOT1
                    and msg.type != mavlink.MAV_TYPE_GCS
                    and (self.sysid is None or src[0] == self.sysid)
                ):
                    self.target = src
                else:
                    continue
            if src[0] != self.target[0]:
                self.ignored_foreign += 1
                if (
                    mtype == "HEARTBEAT"
                    and src[1] == mavlink.MAV_COMP_ID_AUTOPILOT1
                    and msg.type != mavlink.MAV_TYPE_GCS
                ):
                    self.foreign_systems.add(src[0])
                continue
            if src[1] == self.target[1]:
                self._count_sequence(msg.get_seq())
            handler = self._handlers.get(mtype)
            if handler is not None:
                handler(msg, now_s)
        return msgs

    def _count_sequence(self, seq: int) -> None:
        if self._last_seq is not None:
            gap = (seq - self._last_seq - 1) % 256
            if gap >= 128:
                # More than half the counter: a repeated or reordered packet (or the counter
                # lapped in an outage). Not a message more, not a loss: resynchronise only.
                self._last_seq = seq
                return
            if len(self._seq_gaps) == self._seq_gaps.maxlen:
                self._seq_missed -= self._seq_gaps[0]
            self._seq_gaps.append(gap)
            self._seq_missed += gap
        self._last_seq = seq

    @property
    def downlink_loss(self) -> float:
        """Fraction of the vehicle's messages lost on the way here over its last
        :data:`LOSS_WINDOW` (from sequence gaps; 0 before :data:`LOSS_MIN_MESSAGES`)."""
        n = len(self._seq_gaps)
        return self._seq_missed / (self._seq_missed + n) if n >= LOSS_MIN_MESSAGES else 0.0

    # --- timers -----------------------------------------------------------------------------
    def poll(self, now_s: float) -> None:
        """Queue the 1 Hz GCS heartbeat and any retries due; fail requests out of retries."""
        if now_s >= self._next_heartbeat_s:
            self.send(
                self.codec.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
                )
            )
            self._next_heartbeat_s = now_s + self.heartbeat_period_s
        if self.target is not None and now_s >= self._next_timesync_s:
            ts1 = int(now_s * 1e9)
            self._timesync_sent[ts1] = now_s
            if len(self._timesync_sent) > TIMESYNC_WINDOW:
                self._timesync_sent.pop(next(iter(self._timesync_sent)))
            self.send(self.codec.mav.timesync_encode(0, ts1))
            self._next_timesync_s = now_s + TIMESYNC_PERIOD_S
        self._start_queued(now_s)
        for req in list(self._requests):
            if req.done:
                self._requests.remove(req)
            elif now_s >= req.deadline_s:
                if req.refusal is not None:
                    self._refuse(req, now_s)
                    self._requests.remove(req)
                elif req.attempts > req.retries:
                    req.finish(
                        RequestState.FAILED,
                        error=f"{self.name}: {req.label}: no answer after {req.attempts} tries "
                        f"({req.timeout_s:g} s each)",
                    )
                    self._requests.remove(req)
                else:
                    self._attempt(req, now_s)

    def take_outgoing(self) -> list[bytes]:
        """Bytes to send, in order; the caller owns them now."""
        out, self._outbox = self._outbox, []
        return out

    def send(self, msg: MAVLinkMessage) -> bytes:
        data = self.codec.encode(msg)
        self._outbox.append(data)
        return data

    def set_wall_time(self, unix_s: float) -> None:
        """The wall clock now (UTC s since 1970): only the signing timestamps read it."""
        if self.signing is not None:
            self.signing.set_wall_time(unix_s)

    def send_setup_signing(self) -> bytes:
        """SETUP_SIGNING to the vehicle: our key and timestamp (MAV_CMD-less: no answer comes; the
        vehicle's next signed HEARTBEAT, :attr:`Telemetry.signed_heartbeat_s`, shows it took)."""
        if self.signing is None:
            raise RuntimeError(f"{self.name}: no signing key to provision")
        sysid, compid = self._target_ids()
        return self.send(self.signing.setup_signing(sysid, compid))

    # --- requests ---------------------------------------------------------------------------
    def _attempt(self, req: Request, now_s: float) -> None:
        self.send(req.build(req.attempts))
        req.attempts += 1
        req.deadline_s = now_s + req.timeout_s

    def _start(self, req: Request, now_s: float) -> Request:
        if self._busy(req):
            self._queued.append(req)
            return req
        self._requests.append(req)
        self._attempt(req, now_s)
        return req

    def _busy(self, req: Request) -> bool:
        """Whether a command of the same id is in flight (its answer would be ambiguous)."""
        return req.kind == "command" and any(
            r.kind == "command" and r.key == req.key and not r.done for r in self._requests
        )

    def _start_queued(self, now_s: float) -> None:
        for req in list(self._queued):
            if not self._busy(req):
                self._queued.remove(req)
                self._requests.append(req)
                self._attempt(req, now_s)

    def _target_ids(self) -> tuple[int, int]:
        if self.target is None:
            raise RuntimeError(f"{self.name}: no vehicle heard yet")
        return self.target

    def command_long(
        self,
        command: int,
        params: tuple[float, ...],
        now_s: float,
        label: str | None = None,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> Request:
        """COMMAND_LONG with acknowledgement: done on ACCEPTED, failed with the reason otherwise."""
        sysid, compid = self._target_ids()
        p = tuple(params) + (0.0,) * (7 - len(params))
        known = mavlink.enums["MAV_CMD"]
        name = label or (known[command].name if command in known else f"MAV_CMD {command}")

        def build(attempt: int) -> MAVLinkMessage:
            return self.codec.mav.command_long_encode(sysid, compid, command, min(attempt, 255), *p)

        return self._start(Request("command", name, command, build, timeout_s, retries), now_s)

    def param_set(
        self,
        name: str,
        value: float,
        param_type: int,
        now_s: float,
        timeout_s: float = PARAM_TIMEOUT_S,
        retries: int = PARAM_RETRIES,
    ) -> Request:
        """PARAM_SET, done when the vehicle echoes the new value in PARAM_VALUE (its read-back)."""
        sysid, compid = self._target_ids()
        wire = self._encode_param(value, param_type)

        def build(attempt: int) -> MAVLinkMessage:
            return self.codec.mav.param_set_encode(sysid, compid, name.encode(), wire, param_type)

        req = Request("param_set", f"PARAM_SET {name}={value:g}", name, build, timeout_s, retries)
        req.result = value
        return self._start(req, now_s)

    def param_read(
        self, name: str, now_s: float, timeout_s: float = PARAM_TIMEOUT_S, retries: int = PARAM_RETRIES
    ) -> Request:
        sysid, compid = self._target_ids()

        def build(attempt: int) -> MAVLinkMessage:
            return self.codec.mav.param_request_read_encode(sysid, compid, name.encode(), -1)

        return self._start(Request("param_read", f"PARAM_REQUEST_READ {name}", name, build, timeout_s, retries), now_s)

    def set_message_interval(self, message_id: int, rate_hz: float, now_s: float) -> Request:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511): stream ``message_id`` at ``rate_hz``."""
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return self.command_long(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            (float(message_id), interval_us),
            now_s,
            label=f"SET_MESSAGE_INTERVAL {message_id}",
        )

    def accel_setpoint(self, accel_m: Array, now_s: float) -> bytes:
        """Queue SET_POSITION_TARGET_LOCAL_NED with a mission-frame acceleration (type_mask 0x0C3F).

        The acceleration is converted into this vehicle's NED here, at the link boundary.
        """
        sysid, compid = self._target_ids()
        a = self._vectors.vector_to_ned(accel_m)
        msg = self.codec.mav.set_position_target_local_ned_encode(
            int(now_s * 1000) & 0xFFFFFFFF,
            sysid,
            compid,
            mavlink.MAV_FRAME_LOCAL_NED,
            ACCEL_ONLY_TYPE_MASK,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            float(a[0]),
            float(a[1]),
            float(a[2]),
            0.0,
            0.0,
        )
        return self.send(msg)

    # --- parameter encoding -------------------------------------------------------------------
    def _encode_param(self, value: float, param_type: int) -> float:
        if param_type in _INT_TYPES and self.param_encoding == "bytewise":
            return _float_bits_of_int(int(value))
        return float(value)

    def _decode_param(self, value: float, param_type: int) -> float:
        if param_type in _INT_TYPES and self.param_encoding == "bytewise":
            return float(_int_of_float_bits(value))
        return float(value)

    # --- handlers ---------------------------------------------------------------------------
    def _on_heartbeat(self, msg: MAVLinkMessage, now_s: float) -> None:
        if msg.get_srcComponent() != self.target[1]:  # type: ignore[index]
            return
        t = self.telemetry
        t.heartbeat_s, t.autopilot, t.mav_type = now_s, msg.autopilot, msg.type
        if msg.get_signed():
            t.signed_heartbeat_s = now_s
        t.base_mode, t.custom_mode, t.system_status = msg.base_mode, msg.custom_mode, msg.system_status

    def _on_local_position(self, msg: MAVLinkMessage, now_s: float) -> None:
        t = self.telemetry
        if not all(math.isfinite(x) for x in (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)):
            self.implausible += 1  # a NaN would reach the control core and every setpoint
            return
        t.position_ned = np.array([msg.x, msg.y, msg.z], dtype=float)
        t.velocity_ned = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        t.position_s = now_s
        t.time_boot_s = msg.time_boot_ms * 1e-3
        offset = now_s - t.time_boot_s
        if t.boot_offset_s is None or offset < t.boot_offset_s or offset > t.boot_offset_s + _REBOOT_JUMP_S:
            t.boot_offset_s = offset  # a big jump means the vehicle rebooted: start again

    def _on_global_position(self, msg: MAVLinkMessage, now_s: float) -> None:
        self.telemetry.global_position = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
        self.telemetry.relative_alt_m = msg.relative_alt * 1e-3

    def _on_home(self, msg: MAVLinkMessage, now_s: float) -> None:
        if not all(math.isfinite(x) for x in (msg.x, msg.y, msg.z)) or not _plausible_geodetic(
            msg.latitude, msg.longitude, msg.altitude
        ):
            self.implausible += 1
            return
        self.telemetry.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3, (msg.x, msg.y, msg.z))
        if self.telemetry.origin is None:  # EKF origin = home minus home's local position
            lat, lon, alt, ned = self.telemetry.home
            self._frame = NedFrame.from_reference(lat, lon, alt, ned, self.mission_origin)

    def _on_origin(self, msg: MAVLinkMessage, now_s: float) -> None:
        origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        if not _plausible_geodetic(msg.latitude, msg.longitude, msg.altitude) or (
            self.telemetry.origin is not None and origin != self.telemetry.origin
        ):
            # A vehicle's EKF origin does not move in flight (both autopilots set it once): a
            # different one would shift every position under the swarm.
            self.implausible += 1
            return
        self.telemetry.origin = origin
        self._frame = NedFrame.from_reference(*self.telemetry.origin, (0.0, 0.0, 0.0), self.mission_origin)

    def _on_extended_state(self, msg: MAVLinkMessage, now_s: float) -> None:
        self.telemetry.landed_state = msg.landed_state

    def _on_sys_status(self, msg: MAVLinkMessage, now_s: float) -> None:
        self.telemetry.sensors_health = msg.onboard_control_sensors_health
        self.telemetry.sensors_present = msg.onboard_control_sensors_present

    def _on_statustext(self, msg: MAVLinkMessage, now_s: float) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        self.telemetry.statustexts.append((now_s, msg.severity, text.rstrip("\x00")))
        for req in self._requests:  # the reason for a refusal that is waiting for one
            if req.refusal is not None and not req.done:
                self._refuse(req, now_s)

    def _on_timesync(self, msg: MAVLinkMessage, now_s: float) -> None:
        if msg.tc1 == 0:  # the vehicle asks for our time (PX4 does): answer it
            self.send(self.codec.mav.timesync_encode(int(now_s * 1e9), msg.ts1))
            return
        sent = self._timesync_sent.pop(msg.ts1, None)
        if sent is None:
            return
        rtt = now_s - sent
        self._timesync_samples.append((rtt, sent + rtt / 2.0 - msg.tc1 * 1e-9))
        best_rtt, offset = min(self._timesync_samples)
        self.telemetry.rtt_s, self.telemetry.clock_offset_s = best_rtt, offset

    def _on_command_ack(self, msg: MAVLinkMessage, now_s: float) -> None:
        if getattr(msg, "target_system", 0) not in (0, self.codec.mav.srcSystem):
            return
        for req in self._requests:
            if req.kind == "command" and req.key == msg.command and not req.done:
                if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                    req.finish(RequestState.DONE, result=msg.result)
                elif msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    req.deadline_s = now_s + IN_PROGRESS_EXTENSION_S
                else:
                    known = mavlink.enums["MAV_RESULT"]
                    req.result = msg.result
                    req.refusal = known[msg.result].name if msg.result in known else str(msg.result)
                    req.deadline_s = now_s + REASON_GRACE_S  # the reason may follow the ACK
                    if self.recent_text(now_s):
                        self._refuse(req, now_s)
                break

    def _refuse(self, req: Request, now_s: float) -> None:
        reason = self.recent_text(now_s)
        req.finish(
            RequestState.FAILED,
            result=req.result,
            error=f"{self.name}: {req.label} refused: {req.refusal}" + (f" ({reason})" if reason else ""),
        )

    def _on_param_value(self, msg: MAVLinkMessage, now_s: float) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        value = self._decode_param(msg.param_value, msg.param_type)
        self.telemetry.params[name] = value
        for req in self._requests:
            if req.key == name and not req.done:
                if req.kind == "param_read":
                    req.finish(RequestState.DONE, result=value)
                elif req.kind == "param_set":
                    if math.isclose(value, req.result, rel_tol=1e-6, abs_tol=1e-6):
                        req.finish(RequestState.DONE, result=value)
                    else:  # the vehicle answered with another value: it clamped or refused it
                        req.finish(
                            RequestState.FAILED,
                            result=value,
                            error=f"{self.name}: {req.label}: the vehicle kept {value:g}",
                        )

    # --- derived state ----------------------------------------------------------------------
    def recent_text(self, now_s: float) -> str:
        """The newest STATUSTEXT of the last few seconds (the autopilot's reason for a refusal)."""
        for t, _sev, text in reversed(self.telemetry.statustexts):
            if now_s - t <= REASON_WINDOW_S:
                return text
            break
        return ""

    @property
    def frame(self) -> NedFrame:
        if self._frame is None:
            raise RuntimeError(f"{self.name}: the vehicle has not reported its origin yet")
        return self._frame

    @property
    def has_origin(self) -> bool:
        return self._frame is not None

    def telemetry_age_s(self, now_s: float) -> float:
        t = self.telemetry.position_s
        return math.inf if t is None else now_s - t

    def heartbeat_age_s(self, now_s: float) -> float:
        t = self.telemetry.heartbeat_s
        return math.inf if t is None else now_s - t

    def state_m(self) -> tuple[Array, Array]:
        """Position and velocity in the mission frame (the one conversion, through this vehicle's origin)."""
        t = self.telemetry
        if t.position_ned is None or t.velocity_ned is None:
            raise RuntimeError(f"{self.name}: no LOCAL_POSITION_NED yet")
        return self.frame.position_to_mission(t.position_ned), self.frame.vector_to_mission(t.velocity_ned)
