"""MAVLink 2 signing for one vehicle, on all its links at once.

SETUP_SIGNING installs a 32-byte key (an all-zero key removes it), as ArduPilot's
``GCS_MAVLINK::handle_setup_signing`` does for every channel. With a key: outgoing packets are
signed; incoming unsigned, badly signed or replayed (timestamp not newer than the last one of
the same stream) packets are dropped and counted, except RADIO_STATUS, which both autopilots
accept unsigned (a radio cannot sign). pymavlink's ``MAVLink.signing`` does the checking.
"""

from __future__ import annotations

import hashlib
import struct
import types
from typing import TYPE_CHECKING, Any

from .mav import mavlink

if TYPE_CHECKING:
    from .autopilot import Link

#: Messages accepted unsigned while a key is installed (ArduPilot ``accept_unsigned_callback``).
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


def _allow_unsigned(_codec: Any, msgid: int) -> bool:
    return msgid in UNSIGNED_ALLOWED


#: A new stream's first timestamp may lag ours by at most one minute (MAVLink 2 signing spec;
#: 6,000,000 units of 10 µs), as in pymavlink and the C library.
NEW_STREAM_WINDOW = 6_000_000


def _check_signature(codec: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """Verify the signature *before* touching the replay state, as the C library does.

    pymavlink's own ``check_signature`` records a stream's timestamp before comparing the
    signature, so one forged packet with a high timestamp would lock out the genuine sender.
    """
    sig = codec.signing
    link_id = msgbuf[-13]
    tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
    timestamp = tlow + (thigh << 32)
    h = hashlib.new("sha256")
    h.update(sig.secret_key)
    h.update(bytes(msgbuf[:-6]))
    if h.digest()[:6] != bytes(msgbuf[-6:]):
        return False
    key = (link_id, src_system, src_component)
    last = sig.stream_timestamps.get(key)
    if last is not None:
        if timestamp <= last:
            return False
    elif timestamp + NEW_STREAM_WINDOW < sig.timestamp:
        return False
    sig.stream_timestamps[key] = timestamp
    sig.timestamp = max(sig.timestamp, timestamp)
    return True


class Signing:
    """The vehicle's signing key, applied to every link's codec."""

    def __init__(self, links: list[Link]) -> None:
        self._links = links
        self.key: bytes | None = None

    @property
    def active(self) -> bool:
        return self.key is not None

    def setup(self, key: bytes, initial_timestamp: int) -> None:
        """Install ``key`` (32 bytes) with the given timestamp (10 µs units since 2015-01-01)."""
        key = bytes(key)[:32].ljust(32, b"\0")
        if key == bytes(32):
            self.key = None
            for link in self._links:
                s = link.codec.signing
                s.secret_key = None
                s.sign_outgoing = False
                s.allow_unsigned_callback = None
            return
        self.key = key
        for i, link in enumerate(self._links):
            s = link.codec.signing
            s.secret_key = key
            s.link_id = i
            s.timestamp = max(int(initial_timestamp), s.timestamp)
            s.sign_outgoing = True
            s.allow_unsigned_callback = _allow_unsigned
            s.stream_timestamps = {}
            link.codec.check_signature = types.MethodType(_check_signature, link.codec)
