"""The sans-IO MAVLink responder of one emulated vehicle (design rule 1).

``Autopilot.receive_bytes(data, now_s, link)`` and ``Autopilot.tick(now_s)`` take bytes and
sim time in and return ``[(link, bytes), ...]`` out; nothing here opens a socket or reads a
clock. The shared protocol (HEARTBEAT, streams, commands, params, signing) lives here; what
differs between PX4 and ArduPilot is asked of ``self.personality``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmgcs.world.frames import GeoOrigin, NedFrame, mission_to_geodetic

from . import telemetry
from .config import BridgeConfig
from .estimate import SwarmEstimate
from .guidance import Vec
from .mav import Message, mavlink, new_codec
from .personalities.base import (
    ACCEPTED,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    HOLD,
    IDLE,
    LAND,
    TAKEOFF,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Mode,
    Personality,
    Setpoint,
)
from .signing import Signing
from .vehicle import GRAVITY_MPS2, Fleet

M = mavlink
Out = list[tuple[int, bytes]]

#: How far above its ground a vehicle must be to count as airborne (m). Reason: anything
#: smaller than a landing gear's compression is still "on the ground".
AIRBORNE_ALT_M = 0.05
#: Vertical speed at touchdown above which the vehicle crashes (m/s). Reason: landings are
#: flown at 0.5–0.7 m/s (LAND_SPEED, MPC_LAND_SPEED); a multicopter's gear takes ~2 m/s; 3 m/s
#: into the ground breaks props, as a real vehicle or a Gazebo/SIM model would flip.
CRASH_IMPACT_MPS = 3.0


@dataclass
class Link:
    """Per-link protocol state: codec (sequence numbers, signing), streams, GCS presence."""

    codec: mavlink.MAVLink
    streams: dict[int, list[float]] = field(default_factory=dict)  # msgid -> [interval_s, next_s]
    gcs_seen: bool = False
    connected: bool = True


@dataclass
class Counters:
    """What the vehicle dropped instead of raising (design rule 7)."""

    bad_data: int = 0
    unsigned_rejected: int = 0
    bad_signature: int = 0
    rejected_setpoints: int = 0
    unhandled: int = 0
    internal_errors: int = 0
    packets: int = 0
    chunks: int = 0  # datagrams / TCP reads handed to receive_bytes


class Autopilot:
    """One vehicle's autopilot: state machine, MAVLink endpoints on ``n_links`` links."""

    def __init__(
        self,
        cfg: BridgeConfig,
        index: int,
        fleet: Fleet,
        personality_cls: type[Personality],
        origin: GeoOrigin,
        n_links: int = 2,
        estimate: SwarmEstimate | None = None,
    ) -> None:
        self.cfg = cfg
        self.index = index
        self.sysid = index + 1 if cfg.sysids is None else cfg.sysids[index]
        self.fleet = fleet
        self.origin = origin
        h = fleet.p[index]
        self.home_m: Vec = (float(h[0]), float(h[1]), float(h[2]))
        self.ned_frame = NedFrame(self.home_m, origin.x_bearing_deg)
        lat, lon, alt = mission_to_geodetic(np.array(self.home_m), origin)
        self.home_geodetic = (float(lat), float(lon), float(alt))
        self.estimate = estimate or SwarmEstimate(fleet, fleet.p.copy(), origin)
        self.links = [Link(new_codec(self.sysid)) for _ in range(n_links)]
        self.counters = Counters()
        self.personality = personality_cls(self)
        p = self.personality
        self.params: dict[str, float] = {k: v.value for k, v in p.default_params().items()}
        self.param_types = {k: v.type for k, v in p.default_params().items()}
        self.param_names = sorted(self.params)
        for name, value in cfg.params:
            if name in self.params:
                self.params[name] = float(value)
        t = cfg.timing
        self.ekf_origin_delay_s = p.default_ekf_origin_delay_s if t.ekf_origin_delay_s is None else t.ekf_origin_delay_s
        self.land_disarm_delay_s = (
            p.default_land_disarm_delay_s if t.land_disarm_delay_s is None else t.land_disarm_delay_s
        )
        wait = p.default_wait_for_client if t.wait_for_client is None else t.wait_for_client
        self.signing = Signing(self.links)
        # Flight state.
        self.booted = not wait
        self.boot_s = 0.0
        self.now_s = 0.0
        self.armed = False
        self.arm_s = 0.0
        self.took_off = False
        self.armed_time_s = 0.0
        self.crashed = False
        self.crash_reason = ""
        self.powered = True
        self.mode: Mode = p.boot_mode()
        self.behaviour = IDLE
        self.hold_m: Vec = self.home_m
        self.rtl_start_alt_m = 0.0
        self.takeoff_alt_m = 0.0
        self.setpoint: Setpoint | None = None
        self.last_setpoint_s = -math.inf
        self.setpoint_stream_start_s = -math.inf
        self.failsafe: str | None = None
        self.touchdown_s: float | None = None
        self.last_gcs_heartbeat_s: float | None = None
        self.gcs_lost = False
        self.yaw_rad = 0.0
        self.yaw_rate_rps = 0.0
        self.statustexts: list[tuple[float, int, str]] = []
        #: (sim time, what) of every failsafe and automatic transition, for tests and the GCS.
        self.events: list[tuple[float, str]] = []
        self._out: Out = []
        self._origin_announced = False
        for i in range(n_links):
            self._reset_streams(i)

    # ------------------------------------------------------------------ state views
    @property
    def position_true(self) -> tuple[float, float, float]:
        p = self.fleet.p[self.index]
        return (float(p[0]), float(p[1]), float(p[2]))

    @property
    def velocity(self) -> tuple[float, float, float]:
        v = self.fleet.v[self.index]
        return (float(v[0]), float(v[1]), float(v[2]))

    position_m = position_true
    velocity_m = velocity

    @property
    def landed(self) -> bool:
        return bool(self.fleet.landed[self.index])

    @property
    def alt_rel_m(self) -> float:
        return float(self.fleet.p[self.index, 2]) - self.home_m[2]

    @property
    def airborne(self) -> bool:
        return not self.landed and self.alt_rel_m > AIRBORNE_ALT_M

    @property
    def mode_name(self) -> str:
        return self.mode.name

    @property
    def has_position(self) -> bool:
        return self.booted and (self.now_s - self.boot_s) >= self.ekf_origin_delay_s

    @property
    def time_boot_ms(self) -> int:
        return int((self.now_s - self.boot_s) * 1000) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return int((self.now_s - self.boot_s) * 1e6)

    @property
    def base_mode(self) -> int:
        return self.personality.base_mode(self.mode, self.armed)

    @property
    def custom_mode(self) -> int:
        return self.mode.custom_mode

    @property
    def system_status(self) -> int:
        if self.crashed:
            return M.MAV_STATE_EMERGENCY
        if self.failsafe:
            return M.MAV_STATE_CRITICAL
        return M.MAV_STATE_ACTIVE if self.armed and not self.landed else M.MAV_STATE_STANDBY

    @property
    def landed_state(self) -> int:
        if self.landed:
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.behaviour == TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.behaviour in (LAND, "descend"):
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def ned(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Reported LOCAL_NED position (the noisy estimate) and velocity, m and m/s."""
        e = self.estimate
        e.refresh()
        n, v = e.pos_ned[self.index], e.vel_ned[self.index]
        return (float(n[0]), float(n[1]), float(n[2])), (float(v[0]), float(v[1]), float(v[2]))

    def geodetic(self) -> tuple[float, float, float]:
        """Reported position: latitude, longitude (deg), altitude AMSL (m)."""
        e = self.estimate
        e.refresh()
        g = e.geo[self.index]
        return float(g[0]), float(g[1]), float(g[2])

    def tilt_rad(self) -> tuple[float, float]:
        """Roll and pitch a multicopter needs for its horizontal acceleration (rad)."""
        self.estimate.refresh()
        a = self.estimate.acc_ned[self.index]
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        fwd = c * a[0] + s * a[1]
        right = -s * a[0] + c * a[1]
        return math.atan2(right, GRAVITY_MPS2), -math.atan2(fwd, GRAVITY_MPS2)

    # ------------------------------------------------------------------ outputs
    def emit(self, link: int, msg: Message) -> None:
        if not self.powered or not self.links[link].connected:
            return
        codec = self.links[link].codec
        self._out.append((link, msg.pack(codec)))
        # One sequence number per link, counting up, as both autopilots send (MAVLink's packet
        # loss detection; pymavlink's ``pack`` alone leaves it at 0).
        codec.seq = (codec.seq + 1) % 256

    def emit_all(self, msg: Message) -> None:
        for i in range(len(self.links)):
            self.emit(i, msg)

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT on every link the personality allows (PX4: links with a GCS heartbeat)."""
        self.statustexts.append((self.now_s, severity, text))
        msg = M.MAVLink_statustext_message(severity, text.encode()[:50])
        for i in range(len(self.links)):
            if self.personality.statustext_allowed(i):
                self.emit(i, msg)

    def _take(self) -> Out:
        out, self._out = self._out, []
        return out

    # ------------------------------------------------------------------ state changes
    def set_mode(self, mode: Mode, behaviour: str | None = None, text: bool = True) -> None:
        changed = mode != self.mode
        self.mode = mode
        b = behaviour or mode.behaviour
        if b != self.behaviour:
            self.hold_m = self.position_true if self.airborne or self.armed else self.hold_m
            if b == "rtl":
                self.rtl_start_alt_m = self.alt_rel_m
        self.behaviour = b
        if changed and text:
            self.statustext(f"Mode {mode.name}")

    def event(self, what: str) -> None:
        self.events.append((self.now_s, what))

    def arm(self) -> None:
        self.armed = True
        self.arm_s = self.now_s
        self.took_off = False
        self.touchdown_s = None
        if self.behaviour != TAKEOFF:
            self.hold_m = self.position_true
        self.fleet.thrust[self.index] = True
        self.behaviour = self.mode.behaviour if self.behaviour == IDLE else self.behaviour
        self.statustext(self.personality.armed_text, M.MAV_SEVERITY_INFO)

    def disarm(self, reason: str = "") -> None:
        if not self.armed:
            return
        self.armed = False
        self.fleet.thrust[self.index] = False
        self.fleet.a_cmd[self.index] = 0.0
        self.failsafe = None
        text = self.personality.disarmed_text
        self.statustext(text + (f" ({reason})" if reason else ""), M.MAV_SEVERITY_INFO)

    def crash(self, what: str, text: str | None = None) -> None:
        """Collision (or failure): disarmed, falls; STATUSTEXT says what it hit."""
        if self.crashed:
            return
        self.crashed = True
        self.crash_reason = what
        self.armed = False
        self.fleet.thrust[self.index] = False
        self.behaviour = IDLE
        self.event("crash")
        self.statustext(text or f"Crash: hit {what}, disarming", M.MAV_SEVERITY_EMERGENCY)

    def fail(self, kind: str) -> None:
        """Injected vehicle failure: ``motor`` (falls, keeps talking) or ``power`` (silent)."""
        self.crash(f"{kind} failure", f"Failure injected: {kind}, disarming")
        if kind == "power":
            self.powered = False

    def client_connected(self, link: int, now_s: float) -> None:
        """Transport: a TCP client connected on ``link``; ArduPilot SITL boots on the first."""
        self.links[link].connected = True
        if not self.booted and link == 0:
            self.booted = True
            self.boot_s = now_s
            self.now_s = now_s
            for i in range(len(self.links)):
                self._reset_streams(i)

    # ------------------------------------------------------------------ per step
    def control(self, now_s: float) -> None:
        """Before the physics step: failsafes, then write this vehicle's a_cmd into the fleet."""
        self.now_s = now_s
        if not self.booted or self.crashed or not self.powered:
            return
        try:
            pers = self.personality
            pers.tick(now_s)
            self.fleet.use_plant(self.index, pers.plant_name())
            if self.armed:
                a = pers.acceleration(now_s)
                if not pers.open_loop():
                    # The autopilot's own position/velocity loop: its integrators cancel the
                    # drag and bias (real PX4 / ArduPilot); the emulator feeds them forward.
                    d = self.fleet.feed_forward(self.index)
                    a = (a[0] + d[0], a[1] + d[1], a[2] + d[2])
                self.fleet.a_cmd[self.index] = a
                self.yaw_rad += self.yaw_rate_rps * self.fleet.dyn.step_s
        except Exception:  # noqa: BLE001 - the vehicle must keep flying (design rule 7)
            self.counters.internal_errors += 1

    def after_step(self, now_s: float, impact_mps: float) -> None:
        """After the physics step: hard-impact crash, landing detection, auto-disarm."""
        self.now_s = now_s
        if impact_mps > CRASH_IMPACT_MPS and not self.crashed and self.powered:
            self.crash(f"the ground at {impact_mps:.1f} m/s")
            return
        if self.armed:
            self.armed_time_s += self.fleet.dyn.step_s
            if self.airborne:
                self.took_off = True
                self.touchdown_s = None
            elif self.landed and self.took_off:
                if self.touchdown_s is None:
                    self.touchdown_s = now_s
                if (
                    self.behaviour in (LAND, "descend", "rtl")
                    and now_s - self.touchdown_s >= self.land_disarm_delay_s - 1e-9
                ):
                    self.disarm("landed")
                    self.behaviour = IDLE
            elif self.landed and not self.took_off:
                limit = self.personality.preflight_disarm_s()
                if limit > 0 and now_s - self.arm_s >= limit and self.behaviour != TAKEOFF:
                    self.disarm("auto disarm (not taken off)")
                    self.behaviour = IDLE

    def tick(self, now_s: float) -> Out:
        """Streams due at ``now_s`` on every link; returns everything queued since last call."""
        self.now_s = now_s
        if not self.booted or not self.powered:
            return self._take()
        try:
            if not self._origin_announced and self.has_position:
                # Both autopilots send these once when the EKF origin / home gets set.
                self._origin_announced = True
                self.emit_all(telemetry.gps_global_origin(self))
                self.emit_all(telemetry.home_position(self))
            for i, link in enumerate(self.links):
                if not link.connected:
                    continue
                for msgid, slot in link.streams.items():
                    if now_s + 1e-9 >= slot[1]:
                        slot[1] = max(slot[1] + slot[0], now_s - slot[0] * 0.5)
                        msg = telemetry.BUILDERS[msgid](self)
                        if msg is not None:
                            self.emit(i, msg)
        except Exception:  # noqa: BLE001
            self.counters.internal_errors += 1
        return self._take()

    def _reset_streams(self, link: int) -> None:
        rates = self.personality.boot_streams(link, self.cfg.telemetry_rate_hz)
        self.links[link].streams = {m: [1.0 / r, self.now_s] for m, r in rates.items() if r > 0}

    def set_stream(self, link: int, msgid: int, rate_hz: float) -> None:
        if rate_hz <= 0:
            self.links[link].streams.pop(msgid, None)
        else:
            self.links[link].streams[msgid] = [1.0 / rate_hz, self.now_s]

    # ------------------------------------------------------------------ input
    def receive_bytes(self, data: bytes, now_s: float, link: int = 0) -> Out:
        """Parse ``data`` that arrived on ``link`` at sim time ``now_s``; returns replies."""
        from .handlers import dispatch

        self.now_s = now_s
        if not self.powered or not self.booted:
            return []
        self.counters.chunks += 1
        codec = self.links[link].codec
        try:
            before = (codec.signing.reject_count, codec.signing.badsig_count)
            msgs = codec.parse_buffer(bytes(data)) or []
        except Exception:  # noqa: BLE001
            self.counters.bad_data += 1
            msgs = []
        sig = codec.signing
        bad_sig = sig.badsig_count - before[1]
        # pymavlink counts a bad signature in both counters; keep them apart.
        self.counters.unsigned_rejected += max(0, sig.reject_count - before[0] - bad_sig)
        self.counters.bad_signature += bad_sig
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                if getattr(msg, "reason", "") != "Invalid signature":
                    self.counters.bad_data += 1
                continue
            self.counters.packets += 1
            try:
                dispatch(self, msg, link)
            except Exception:  # noqa: BLE001 - malformed input never raises out (rule 7)
                self.counters.internal_errors += 1
        return self._take()

    def drop_partial(self, link: int) -> None:
        """UDP: a datagram is self-contained; forget any partial packet left in the parser."""
        codec = self.links[link].codec
        codec.buf = bytearray()
        codec.buf_index = 0
        codec.expected_length = 8

    # ------------------------------------------------------------------ helpers for handlers
    def ack(self, link: int, msg: Message, command: int, result: int) -> None:
        self.emit(
            link,
            M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()),
        )

    def request_arm(self, arm: bool, force: bool, now_s: float) -> tuple[int, str | None]:
        if arm:
            if self.armed:
                return ACCEPTED, None
            if self.crashed:
                return FAILED, "Arming denied: vehicle crashed"
            if not force:
                result, text = self.personality.arm_check(now_s)
                if result != ACCEPTED:
                    return result, text
            self.arm()
            return ACCEPTED, None
        if not self.armed:
            return ACCEPTED, None
        if self.airborne and not force:
            return DENIED, "Disarming denied: not landed"
        self.disarm()
        self.behaviour = IDLE
        return ACCEPTED, None


__all__ = [
    "Autopilot",
    "Counters",
    "ACCEPTED",
    "DENIED",
    "FAILED",
    "TEMPORARILY_REJECTED",
    "UNSUPPORTED",
    "FORCE_MAGIC",
    "HOLD",
]
