"""MAVLink 2 encoding and decoding with pymavlink (``ardupilotmega`` dialect, a superset of common)."""

from __future__ import annotations

from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import swarmgcs.mavlink  # noqa: F401  (sets MAVLINK20 before pymavlink loads)


class MAVLinkMessage(Protocol):
    """What this code uses of a pymavlink message (``mavlink.MAVLink_message``, which ships no
    type information): the methods are checked; the fields (``msg.x``) differ per message type
    and are typed ``Any`` through ``__getattr__``."""

    def get_type(self) -> str: ...
    def get_srcSystem(self) -> int: ...
    def get_srcComponent(self) -> int: ...
    def get_seq(self) -> int: ...
    def get_msgbuf(self) -> bytearray: ...
    def get_signed(self) -> bool: ...
    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes: ...
    def __getattr__(self, name: str) -> Any: ...


#: MAV_TYPE_GCS and the component id QGroundControl and MAVProxy use (MAV_COMP_ID_MISSIONPLANNER).
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190
#: pymavlink's BAD_DATA reason for a packet its signing policy refused (``MAVLink.decode``).
SIGNATURE_REJECTED = "Invalid signature"


class Codec:
    """Parses a byte stream into messages and packs messages into bytes.

    One instance per link: it holds the parser's partial-frame buffer and the outgoing sequence
    number. Malformed input never raises; it is counted in ``bad_frames``.
    """

    def __init__(self, system_id: int = GCS_SYSTEM_ID, component_id: int = GCS_COMPONENT_ID) -> None:
        self._mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True
        self.bad_frames = 0

    @property
    def mav(self) -> mavlink.MAVLink:
        """The pymavlink object, for building messages (``codec.mav.heartbeat_encode(...)``)."""
        return self._mav

    def decode(self, data: bytes, datagram: bool = False) -> list[MAVLinkMessage]:
        """All whole messages in ``data``.

        On a stream (TCP, serial) a partial frame waits for the next call. A UDP datagram is
        self-contained (``datagram=True``): whatever is left of it is dropped, so one corrupt
        datagram cannot swallow the next good one.
        """
        out: list[MAVLinkMessage] = []
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some corrupt frames even when robust
            self.bad_frames += 1
            msgs = []
        if datagram and self._mav.buf_len():
            self.bad_frames += 1
            self._reset_parser()
        for msg in msgs:
            if msg.get_type() != "BAD_DATA":
                out.append(msg)
            elif getattr(msg, "reason", "") != SIGNATURE_REJECTED:  # those the link's signing counts
                self.bad_frames += 1
        return out

    def _reset_parser(self) -> None:
        m = self._mav
        m.buf = bytearray()
        m.buf_index = 0
        m.expected_length = mavlink.HEADER_LEN_V1 + 2
        m.have_prefix_error = False

    def encode(self, msg: MAVLinkMessage) -> bytes:
        """Pack ``msg`` as MAVLink 2 with this link's system/component ids and next sequence number."""
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return bytes(buf)
