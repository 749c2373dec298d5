"""MAVLink 2 signing for the ground station's links, sans-IO (issue 15 part 1).

A :class:`SigningConfig` holds the 32-byte key and the policy; :class:`LinkSigning` applies it to
one link's pymavlink parser and packer (``MAVLink.signing`` does the mechanics: the signature
block, the per-packet timestamp increment). What this module adds, as the MAVLink signing spec
asks (mavlink-devguide ``guide/message_signing.md``):

- timestamps in 10 µs units since 2015-01-01 00:00 UTC, never behind the wall clock the runtime
  reports (:meth:`LinkSigning.set_wall_time`), never backwards, one more on every packet;
- one link id per link (the caller numbers its links), so a vehicle that hears several of our
  links sees one monotonic stream per ``(link id, system, component)``;
- incoming signatures checked *before* the replay state changes (pymavlink's own check records
  the timestamp first, so one forged packet with a high timestamp would lock the genuine sender
  out: the emulator's ``sitl_bridge/signing.py`` fixes the same thing on its side);
- unsigned, badly signed, replayed and stale packets counted (:class:`SigningCounters`) and, with
  ``require_signed``, dropped; RADIO and RADIO_STATUS always pass unsigned, as in ArduPilot,
  MAVProxy and QGroundControl (a telemetry radio cannot sign).

The key comes from the edge (:func:`key_from_passphrase` on a file the CLI reads): nothing here
opens files or reads a clock.
"""

from __future__ import annotations

import hashlib
import struct
import types
from dataclasses import dataclass, field
from typing import Any

from swarmgcs.mavlink.codec import MAVLinkMessage, mavlink

#: Unix time of 2015-01-01 00:00:00 UTC, the signing timestamps' epoch (MAVLink signing spec).
EPOCH_UNIX_S = 1420070400
#: Signing timestamp units per second: 10 µs (MAVLink signing spec).
UNITS_PER_S = 100_000
#: A new stream's first timestamp may be at most one minute behind ours (MAVLink signing spec:
#: 6,000,000 units), as pymavlink and the C library check.
NEW_STREAM_WINDOW = 6_000_000
#: Accepted unsigned even when signatures are required: a telemetry radio's own reports
#: (ArduPilot ``accept_unsigned_callback``, MAVProxy ``allow_unsigned``, QGC
#: ``insecureConnectionAccceptUnsignedCallback``).
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
#: Passphrase length in bytes. At most 64: "a user-entered string of up to 64 bytes length that
#: is then run through SHA-256" (MAVLink signing spec, secret key management). At least 8: the
#: project's floor, as every signed packet lets an eavesdropper test guesses offline.
PASSPHRASE_MIN_BYTES = 8
PASSPHRASE_MAX_BYTES = 64


def timestamp_units(unix_s: float) -> int:
    """``unix_s`` (UTC seconds since 1970) as a signing timestamp: 10 µs units since 2015."""
    return max(0, int((unix_s - EPOCH_UNIX_S) * UNITS_PER_S))


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of ``passphrase``: its SHA-256, as MAVProxy's ``signing setup``, QGroundControl
    and Mission Planner derive it, so one passphrase gives one key in all of them. Raises
    ``ValueError`` with what is wrong (empty, too short or long, not printable ASCII)."""
    if not passphrase:
        raise ValueError("the passphrase is empty")
    if not (passphrase.isascii() and passphrase.isprintable()):
        raise ValueError("the passphrase must be printable ASCII on one line (MAVProxy encodes it as ASCII)")
    n = len(passphrase)
    if n < PASSPHRASE_MIN_BYTES or n > PASSPHRASE_MAX_BYTES:
        raise ValueError(
            f"the passphrase has {n} characters; use {PASSPHRASE_MIN_BYTES} to {PASSPHRASE_MAX_BYTES} "
            "(e.g. python3 -c 'import secrets; print(secrets.token_urlsafe(32))')"
        )
    return hashlib.sha256(passphrase.encode("ascii")).digest()


@dataclass(frozen=True)
class SigningConfig:
    """What the ground station signs with and what it accepts.

    ``key``: 32 bytes (never shown by ``repr``). ``require_signed``: drop incoming packets that
    are unsigned (except :data:`UNSIGNED_ALLOWED`), badly signed, replayed or stale; otherwise
    they are accepted and counted. ``provision``: send SETUP_SIGNING to every vehicle after its
    first heartbeat and wait until it signs. ``start_unix_s``: the wall clock when the ground
    station started (UTC s), the timestamps' floor until the runtime reports the time.
    """

    key: bytes = field(repr=False)
    start_unix_s: float
    require_signed: bool = False
    provision: bool = False

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise ValueError(f"a signing key has 32 bytes, got {len(self.key)}")
        if self.key == bytes(32):
            raise ValueError("the all-zero key disables signing (SETUP_SIGNING); it cannot sign")


@dataclass
class SigningCounters:
    """What one link received, by signature (every count is of packets)."""

    signed: int = 0  #: correctly signed, accepted
    unsigned: int = 0  #: carrying no signature
    bad_signature: int = 0  #: signed, but not with our key (or altered)
    replayed: int = 0  #: correctly signed, timestamp not newer than its stream's last
    stale: int = 0  #: correctly signed, a new stream more than a minute behind our timestamp
    dropped: int = 0  #: of all the above, how many were dropped (``require_signed``)

    def as_dict(self) -> dict[str, int]:
        return dict(vars(self))


class LinkSigning:
    """One link's signing state, installed on its pymavlink object ``mav``.

    ``link_id`` (0-255) goes in every outgoing signature. ``enforcing`` starts as
    ``config.require_signed`` unless the link provisions its vehicle first (the vehicle cannot
    sign before it has the key): :meth:`enforce` switches it on once the vehicle signs.
    """

    def __init__(self, mav: Any, config: SigningConfig, link_id: int) -> None:
        if not 0 <= link_id <= 255:
            raise ValueError(f"a signing link id is 0-255, got {link_id}")
        self.config = config
        self.link_id = link_id
        self.counters = SigningCounters()
        self.enforcing = config.require_signed and not config.provision
        self._failure: str | None = None  #: why the packet being decoded failed its check
        s = mav.signing
        s.secret_key = config.key
        s.link_id = link_id
        s.timestamp = timestamp_units(config.start_unix_s)
        s.sign_outgoing = True
        s.allow_unsigned_callback = self._allow_unsigned
        s.stream_timestamps = {}
        self._mav = mav
        # pymavlink's decode calls ``self.check_signature``: the spec's order, counted.
        mav.check_signature = types.MethodType(self._check_signature_method(), mav)

    @property
    def timestamp(self) -> int:
        """The timestamp the next packet will carry (10 µs units since 2015)."""
        return int(self._mav.signing.timestamp)

    def set_wall_time(self, unix_s: float) -> None:
        """The wall clock now (UTC s): the next timestamps are at least this (never backwards)."""
        s = self._mav.signing
        s.timestamp = max(s.timestamp, timestamp_units(unix_s))

    def enforce(self) -> None:
        """From now on drop what :attr:`config` rejects (once a provisioned vehicle signs)."""
        self.enforcing = self.config.require_signed

    def setup_signing(self, target_system: int, target_component: int) -> MAVLinkMessage:
        """SETUP_SIGNING for a vehicle: our key and our current timestamp, as MAVProxy's
        ``signing setup`` sends it. Never log it (the key is in it)."""
        return self._mav.setup_signing_encode(target_system, target_component, list(self.config.key), self.timestamp)

    # --- pymavlink callbacks ------------------------------------------------------------------
    def _check_signature_method(self) -> Any:
        me = self

        def check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
            return me._check(mav.signing, msgbuf, src_system, src_component)

        return check_signature

    def _check(self, sig: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        h = hashlib.sha256(sig.secret_key)
        h.update(bytes(msgbuf[:-6]))
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return self._fail("bad_signature")
        stream = (link_id, src_system, src_component)
        last = sig.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                return self._fail("replayed")
        elif timestamp + NEW_STREAM_WINDOW < sig.timestamp:
            return self._fail("stale")
        sig.stream_timestamps[stream] = timestamp
        sig.timestamp = max(sig.timestamp, timestamp)  # the spec: follow a newer correct sender
        self.counters.signed += 1
        return True

    def _fail(self, reason: str) -> bool:
        self._failure = reason
        return False

    def _allow_unsigned(self, _mav: Any, msgid: int) -> bool:
        """Called by pymavlink for an unsigned packet and for one that failed :meth:`_check`."""
        reason, self._failure = self._failure, None
        c = self.counters
        if reason is None:
            c.unsigned += 1
            if msgid in UNSIGNED_ALLOWED:
                return True
        else:
            setattr(c, reason, getattr(c, reason) + 1)
        if self.enforcing:
            c.dropped += 1
            return False
        return True


def for_log(frame: bytes) -> bytes | None:
    """``frame`` (one whole MAVLink packet) as a telemetry log should keep it: SETUP_SIGNING not at
    all (it carries the key), a signed MAVLink 2 packet without its signature block and flag (its
    CRC recomputed), anything else as it is. As the MAVLink signing spec asks of logs: a tlog
    given away for analysis then holds neither the key nor signatures to attack it with."""
    if len(frame) < 12 or frame[0] != mavlink.PROTOCOL_MARKER_V2:
        return frame
    msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    if msgid == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING:
        return None
    end = 10 + frame[1]
    kind = mavlink.mavlink_map.get(msgid)
    if not frame[2] & mavlink.MAVLINK_IFLAG_SIGNED or kind is None or len(frame) != end + 2 + 13:
        return frame
    head = bytearray(frame[:end])
    head[2] &= ~mavlink.MAVLINK_IFLAG_SIGNED & 0xFF
    crc = mavlink.x25crc(head[1:])
    crc.accumulate(bytes([kind.crc_extra]))
    return bytes(head) + struct.pack("<H", crc.crc)
