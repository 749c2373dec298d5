"""Lock-step virtual time between the emulator and its clients, sans-IO (issue 14 part 4).

As PX4 SITL's lockstep with its simulator, but the other way round: the client (the ground
station) is the master of time and the emulator advances only as far as every client granted.
Byte counting makes it deterministic whatever the sockets' scheduling: every byte a side sent
before a grant or a report is consumed before the other side moves on.

The wire is JSON lines over one loopback TCP connection per client (:func:`encode`)::

    client -> server  {"op": "hello", "links": [[index, link], ...]}   after its MAVLink links are open
    server -> client  {"op": "ready", "step_s": 0.01, "count": 5, "now_s": 0.0}  once all are in
    client -> server  {"op": "run_to", "t_s": 0.02, "sent": [bytes, ...]}
    server -> client  {"op": "at", "t_s": 0.02, "sent": [bytes, ...]}
    server -> client  {"op": "error", "reason": "..."}                  then the server closes

``index`` is the vehicle's 0-based index, ``link`` 0 (offboard / SERIAL0) or 1; ``sent`` holds,
per link of the hello in its order, the cumulative bytes that side handed to that MAVLink
socket since the hello (the emulator counts after its fault pipe: what really went out).

:class:`LockstepServer` is the emulator's side: the bridge tells it what arrived and what went
out (:meth:`~LockstepServer.bytes_in`, :meth:`~LockstepServer.bytes_out`), asks
:meth:`~LockstepServer.may_step` before each physics step and calls
:meth:`~LockstepServer.stepped` after it. Physics steps only while every client granted beyond
the next step and every byte each client counted has arrived. Time holds at 0 until
``expected_clients`` said hello; once every client has gone (a ground station killed), the
emulator runs free on the wall clock, so the vehicles' own failsafes still happen.
"""

from __future__ import annotations

import enum
import json
import math
from dataclasses import dataclass, field
from typing import Any

#: Wall seconds the server waits for bytes a client counted before it writes them off (a UDP
#: datagram the kernel dropped would otherwise hold time forever). Reason: loopback delivers in
#: microseconds; a stall of the reading process itself does not count (it cannot time out while
#: descheduled and reads what arrived first), so only a truly lost datagram gets here.
BYTES_WAIT_WALL_S = 2.0
#: Longest line accepted (bytes); a hello for 1,000 vehicles fits easily.
MAX_LINE_BYTES = 1 << 16
_EPS_S = 1e-9

Link = tuple[int, int]  # (vehicle index, link)


class ProtocolError(ValueError):
    """A message that is not valid JSON or breaks the protocol (the peer is told and dropped)."""


class Mode(enum.Enum):
    HOLD = "hold"  #: waiting for ``expected_clients`` hellos: time stands at its value
    LOCKSTEP = "lockstep"  #: time advances only as granted
    FREE = "free"  #: every client has gone: the bridge paces by the wall clock


def encode(msg: dict[str, Any]) -> bytes:
    """One protocol message as a JSON line."""
    return (json.dumps(msg, separators=(",", ":")) + "\n").encode()


def decode(line: bytes) -> dict[str, Any]:
    """One JSON line as a message dict; raises :class:`ProtocolError`."""
    try:
        msg = json.loads(line)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"not a JSON line: {line[:80]!r}") from exc
    if not isinstance(msg, dict) or not isinstance(msg.get("op"), str):
        raise ProtocolError(f"not a protocol message: {line[:80]!r}")
    return msg


def counts(msg: dict[str, Any], n: int) -> list[int]:
    """The ``sent`` list of a ``run_to``/``at``, checked: ``n`` non-negative integers."""
    sent = msg.get("sent")
    if not isinstance(sent, list) or len(sent) != n or not all(isinstance(c, int) and c >= 0 for c in sent):
        raise ProtocolError(f"{msg.get('op')}: 'sent' must list {n} byte counts, got {sent!r}")
    return sent


def time_of(msg: dict[str, Any]) -> float:
    t = msg.get("t_s")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise ProtocolError(f"{msg.get('op')}: 't_s' must be a finite number, got {t!r}")
    return float(t)


class LineBuffer:
    """Splits a byte stream into lines."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        lines = []
        while (end := self._buf.find(b"\n")) >= 0:
            lines.append(bytes(self._buf[:end]))
            del self._buf[: end + 1]
        if len(self._buf) > MAX_LINE_BYTES:
            raise ProtocolError(f"line longer than {MAX_LINE_BYTES} bytes")
        return lines


@dataclass
class _Client:
    links: tuple[Link, ...] = ()
    hello: bool = False
    ready_sent: bool = False
    granted_s: float | None = None  #: the latest run_to, None before the first
    reported: bool = True  #: the latest grant has had its ``at``
    expected_in: list[int] = field(default_factory=list)  #: bytes the client says it sent, per link
    received_in: list[int] = field(default_factory=list)  #: bytes that arrived, per link
    written_off: list[int] = field(default_factory=list)  #: counted bytes that never came (lost)
    sent_out: list[int] = field(default_factory=list)  #: bytes the emulator sent it, per link
    lines: LineBuffer = field(default_factory=LineBuffer)


class LockstepServer:
    """The emulator's time server, sans-IO: lines and byte counts in, lines out, and whether the
    next physics step may run. Times are simulated seconds; ``wall_s`` arguments are the caller's
    monotonic wall clock (only the safety net that writes off lost bytes reads it)."""

    def __init__(self, step_s: float, count: int, expected_clients: int = 1) -> None:
        if expected_clients < 1:
            raise ValueError("expected_clients must be >= 1")
        self.step_s = step_s
        self.count = count
        self.expected_clients = expected_clients
        self.mode = Mode.HOLD
        self._clients: dict[int, _Client] = {}
        self._next_id = 0
        self._hellos = 0
        self._connected: set[Link] = set()  #: stream links with a client (TCP); UDP: always
        self._stream_links: set[Link] = set()
        self._waiting_since: float | None = None
        #: Bytes written off because they never arrived (see :data:`BYTES_WAIT_WALL_S`).
        self.bytes_written_off = 0

    # -- connections -------------------------------------------------------------------------
    def connect(self) -> int:
        """A client connected; returns its id for the other calls."""
        self._next_id += 1
        self._clients[self._next_id] = _Client()
        return self._next_id

    def disconnect(self, cid: int) -> None:
        """The client's connection closed; with no client left (after any hello) time runs free."""
        self._clients.pop(cid, None)
        if not self._clients and self._hellos:
            self.mode = Mode.FREE

    def stream_links(self, links: set[Link]) -> None:
        """Declare the links that are TCP servers: a hello'd one must have its client connected
        before the client is ready (its bytes would otherwise go nowhere, at a time that depends
        on scheduling)."""
        self._stream_links = set(links)

    def link_connected(self, index: int, link: int, now_s: float, up: bool = True) -> list[tuple[int, bytes]]:
        """A stream link's client connected at sim time ``now_s`` (or went, ``up=False``);
        returns replies to send."""
        if up:
            self._connected.add((index, link))
        else:
            self._connected.discard((index, link))
        return self._readies(now_s)

    # -- bytes ----------------------------------------------------------------------------------
    def bytes_in(self, index: int, link: int, n: int) -> None:
        """``n`` MAVLink bytes arrived from a socket on (index, link), before any fault pipe."""
        for c in self._clients.values():
            if c.hello:
                for k, lk in enumerate(c.links):
                    if lk == (index, link):
                        c.received_in[k] += n

    def bytes_out(self, index: int, link: int, n: int) -> None:
        """``n`` MAVLink bytes were handed to the socket of (index, link), after the fault pipe."""
        for c in self._clients.values():
            if c.hello:
                for k, lk in enumerate(c.links):
                    if lk == (index, link):
                        c.sent_out[k] += n

    # -- lines ------------------------------------------------------------------------------------
    def receive(self, cid: int, data: bytes, now_s: float) -> list[tuple[int, bytes]]:
        """Bytes from client ``cid``'s time connection at sim time ``now_s``; returns
        ``[(cid, line), ...]`` to send. Raises :class:`ProtocolError` (send it, then drop)."""
        c = self._clients[cid]
        out: list[tuple[int, bytes]] = []
        for line in c.lines.feed(data):
            if line.strip():
                out += self._message(cid, c, decode(line), now_s)
        return out

    def _message(self, cid: int, c: _Client, msg: dict[str, Any], now_s: float) -> list[tuple[int, bytes]]:
        op = msg["op"]
        if op == "hello":
            if c.hello:
                raise ProtocolError("hello: said twice")
            c.links = self._links_of(msg)
            n = len(c.links)
            c.expected_in, c.received_in, c.written_off, c.sent_out = [0] * n, [0] * n, [0] * n, [0] * n
            c.hello = True
            self._hellos += 1
            if self.mode is Mode.FREE or len([x for x in self._clients.values() if x.hello]) >= self.expected_clients:
                self.mode = Mode.LOCKSTEP
            return self._readies(now_s)
        if op == "run_to":
            if not c.ready_sent:
                raise ProtocolError("run_to: before ready")
            t = time_of(msg)
            if c.granted_s is not None and t < c.granted_s - _EPS_S:
                raise ProtocolError(f"run_to: {t:g} s is before the previous grant {c.granted_s:g} s")
            c.expected_in = counts(msg, len(c.links))
            c.granted_s, c.reported = t, False
            return self._reports(now_s)
        raise ProtocolError(f"unknown op {op!r}")

    def _links_of(self, msg: dict[str, Any]) -> tuple[Link, ...]:
        raw = msg.get("links")
        if not isinstance(raw, list) or not raw:
            raise ProtocolError("hello: 'links' must list [index, link] pairs")
        links = []
        for item in raw:
            if (
                not isinstance(item, list)
                or len(item) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in item)
                or not (0 <= item[0] < self.count and item[1] in (0, 1))
            ):
                raise ProtocolError(f"hello: bad link {item!r} (vehicles 0..{self.count - 1}, links 0 or 1)")
            links.append((item[0], item[1]))
        if len(set(links)) != len(links):
            raise ProtocolError("hello: a link listed twice")
        return tuple(links)

    def _readies(self, now_s: float) -> list[tuple[int, bytes]]:
        out: list[tuple[int, bytes]] = []
        if self.mode is Mode.HOLD:  # ready only once time can move: a client's first grant then
            return out  # waits for physics, never for other clients still starting
        for cid, c in self._clients.items():
            linked = all(lk in self._connected for lk in c.links if lk in self._stream_links)
            if c.hello and not c.ready_sent and linked:
                c.ready_sent = True
                c.granted_s = now_s  # holds time where it is until the first run_to
                msg = {"op": "ready", "step_s": self.step_s, "count": self.count, "now_s": now_s}
                out.append((cid, encode(msg)))
        return out

    def _reports(self, now_s: float) -> list[tuple[int, bytes]]:
        out = []
        for cid, c in self._clients.items():
            if not c.reported and c.granted_s is not None and now_s >= c.granted_s - 0.5 * self.step_s:
                c.reported = True
                out.append((cid, encode({"op": "at", "t_s": c.granted_s, "sent": list(c.sent_out)})))
        return out

    # -- stepping ------------------------------------------------------------------------------
    def may_step(self, now_s: float, wall_s: float) -> bool:
        """Whether the physics step from ``now_s`` may run now (always True in free run)."""
        if self.mode is Mode.FREE:
            return True
        if self.mode is Mode.HOLD:
            return False
        nxt = now_s + self.step_s
        waiting_bytes = False
        for c in self._clients.values():
            if not c.ready_sent:
                if c.hello:
                    return False  # its stream links are still connecting: hold for it
                continue
            if c.granted_s is None or c.granted_s < nxt - 0.5 * self.step_s:
                return False
            if any(r + w < e for r, w, e in zip(c.received_in, c.written_off, c.expected_in, strict=True)):
                waiting_bytes = True
        if not waiting_bytes:
            self._waiting_since = None
            return True
        if self._waiting_since is None:
            self._waiting_since = wall_s
        if wall_s - self._waiting_since < BYTES_WAIT_WALL_S:
            return False
        self._write_off()
        self._waiting_since = None
        return True

    def wall_deadline(self) -> float | None:
        """When (caller's wall s) a wait for bytes will be given up, if one is on."""
        return None if self._waiting_since is None else self._waiting_since + BYTES_WAIT_WALL_S

    def _write_off(self) -> None:
        for c in self._clients.values():
            for k, (r, w, e) in enumerate(zip(c.received_in, c.written_off, c.expected_in, strict=True)):
                if r + w < e:
                    c.written_off[k] += e - r - w
                    self.bytes_written_off += e - r - w

    def stepped(self, now_s: float) -> list[tuple[int, bytes]]:
        """After a physics step that reached ``now_s``: the ``at`` reports now due."""
        return self._reports(now_s)

    @property
    def clients(self) -> int:
        """Clients that said hello and are still connected."""
        return sum(1 for c in self._clients.values() if c.hello)
