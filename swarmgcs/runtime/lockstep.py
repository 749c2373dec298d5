"""Lock-step virtual time with the embedded emulator: the ground station's side (issue 14 part 4).

The ground station is the master of time (the protocol is :mod:`sitl_bridge.lockstep`). Each
control period it grants the emulator ``run_to(T + dt)`` with the bytes it sent on each MAVLink
link, waits for ``at`` (the emulator reached T + dt and says what it sent), waits until every
one of those bytes has arrived, hands them to the runner in link order stamped T + dt, steps the
runner at T + dt and sends its setpoints. Bytes that arrive early wait in a :class:`ByteTap`.
So what the runner sees, and when, does not depend on how the host schedules the two
processes: a flight gives the same result on an idle and on a saturated machine; a stall only
slows the run. Pacing to the wall (speedup K) only ever sleeps when ahead of ``T / K``;
``speedup`` infinite (``--speedup max``) does not pace at all.

:class:`LockstepDriver` is a :class:`~swarmgcs.runtime.session.Driver`: the session's one stop
path runs the runner's safe stop on every exit, time still granted meanwhile.

Wall-clock safety nets: an ``at`` that does not come within :data:`AT_WAIT_WALL_S` (a hung
emulator) closes the time link, which the emulator takes as the client gone: both sides then run
free on the wall clock, as without lock-step, and the flight goes on (or ends) in real time;
counted bytes that do not come within :data:`BYTES_WAIT_WALL_S` (a datagram the kernel dropped)
are written off with an event.
"""

from __future__ import annotations

import asyncio
import functools
import json
import math
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarmgcs.errors import SwarmgcsError

if TYPE_CHECKING:
    from swarmgcs.runtime.session import FlightSession

#: Wall s to wait for ``at`` after a grant. Reason: a grant is one control period (a few physics
#: steps, well under 10 ms of work); 10 s is far beyond any scheduler stall seen on the shared
#: 2-core box (0.75 s) and still ends a hung emulator's flight promptly.
AT_WAIT_WALL_S = 10.0
#: Wall s to wait for bytes the emulator counted (see :data:`sitl_bridge.lockstep.BYTES_WAIT_WALL_S`).
BYTES_WAIT_WALL_S = 2.0
#: Wall s for the emulator child to open its time server. Reason: at load 12 the child took
#: over 15 s to start; a minute covers that, and a child that exits fails at once anyway.
START_WALL_S = 60.0
#: The emulator's own pace when every client has gone, at ``--speedup max`` (simulated s per
#: wall s): fast, and finite so its wall clock (the vehicles' failsafes) still runs.
FREE_SPEEDUP_MAX = 10.0


class EmulatorStartError(SwarmgcsError):
    """The embedded emulator exited, or never opened its time server, before it was ready."""


def emulator_speedup(speedup: float) -> float:
    """The ``--speedup`` to give the emulator (its pace once lock-step clients have gone)."""
    return speedup if math.isfinite(speedup) else FREE_SPEEDUP_MAX


def log_tail(path: Path | None, lines: int = 8) -> str:
    if path is None:
        return "(its log is its own)"
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return "(no log)"
    return " | ".join(text[-lines:]) or "(empty log)"


async def connect_time_server(
    port: int,
    exited: Callable[[], int | None] = lambda: None,
    log_path: Path | None = None,
    timeout_s: float = START_WALL_S,
) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
    """Connect to the emulator child's time server as soon as it listens (it opens it after its
    MAVLink sockets, so then the emulator is ready). Raises :class:`EmulatorStartError` at once
    if the child exits first (with its log's last lines), or after ``timeout_s`` wall s."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    delay = 0.02
    while True:
        status = exited()
        if status is not None:
            raise EmulatorStartError(
                f"the emulator exited with status {status} before it was ready: {log_tail(log_path)}"
            )
        try:
            return await asyncio.open_connection("127.0.0.1", port)
        except OSError:
            pass
        if loop.time() > deadline:
            raise EmulatorStartError(
                f"the emulator did not open its time server within {timeout_s:g} s: {log_tail(log_path)}"
            )
        await asyncio.sleep(delay)
        delay = min(delay * 1.5, 0.25)


class GrantedClock:
    """Mission seconds = the time the emulator last reported reaching (``MissionClock``'s API).

    After the time link is lost (:meth:`run_free`), wall seconds × ``free_speedup`` from there.
    """

    aligned = True  #: (``VehicleClock``'s) the vehicles' time is this time from the start

    def __init__(self, loop: asyncio.AbstractEventLoop, speedup: float) -> None:
        self._loop = loop
        self._t0 = loop.time()
        self.speedup = speedup
        self.t_s = 0.0
        self._free: tuple[float, float, float] | None = None  # (t_s, wall, speedup)

    def now_s(self) -> float:
        if self._free is not None:
            t, wall, k = self._free
            self.t_s = max(self.t_s, t + (self._loop.time() - wall) * k)
        return self.t_s

    def run_free(self, speedup: float) -> None:
        self._free = (self.t_s, self._loop.time(), speedup)

    @property
    def free(self) -> bool:
        return self._free is not None

    def observe(self, vehicle: int, time_boot_s: float) -> None:
        """Vehicle time needs no following: it is the granted time."""

    def wall_s(self, mission_s: float) -> float:
        return mission_s / self.speedup

    def wall_elapsed_s(self) -> float:
        return self._loop.time() - self._t0


class ByteTap:
    """One MAVLink link's arrivals, held until the emulator's report covers them.

    ``__call__`` is the transport's ``on_bytes``; :meth:`release` hands ``deliver`` the bytes up
    to a cumulative count, in arrival order (whole datagrams; a stream chunk is split at the
    count). In pass-through mode (no lock-step) every arrival is delivered at once."""

    def __init__(self, deliver: Callable[[bytes], None], datagram: bool, on_arrival: Callable[[], None]) -> None:
        self.deliver = deliver
        self.datagram = datagram
        self._on_arrival = on_arrival
        self._chunks: deque[bytes] = deque()
        self.received = 0  #: bytes arrived since counting began
        self.released = 0  #: bytes handed on since counting began
        self.written_off = 0  #: counted bytes that never arrived
        self.counting = False
        self.passthrough = True

    def __call__(self, data: bytes) -> None:
        if self.passthrough:
            self.deliver(data)
            return
        self.received += len(data)
        self._chunks.append(data)
        self._on_arrival()

    def start_counting(self) -> None:
        """From now on hold arrivals and count them (the hello)."""
        self.passthrough, self.counting = False, True
        self.received = self.released = self.written_off = 0
        self._chunks.clear()

    def missing(self, count: int) -> int:
        """Bytes of ``count`` (the emulator's cumulative figure) not arrived yet."""
        return max(0, count - self.written_off - self.received)

    def write_off(self, count: int) -> int:
        n = self.missing(count)
        self.written_off += n
        return n

    def release(self, count: int) -> None:
        """Deliver what arrived up to ``count`` bytes (cumulative, as the emulator counted)."""
        upto = count - self.written_off
        while self._chunks and self.released < upto:
            chunk = self._chunks.popleft()
            room = upto - self.released
            if not self.datagram and len(chunk) > room:
                self._chunks.appendleft(chunk[room:])
                chunk = chunk[:room]
            self.released += len(chunk)
            self.deliver(chunk)

    def release_all(self) -> None:
        """Back to pass-through: deliver everything held."""
        self.passthrough = True
        while self._chunks:
            chunk = self._chunks.popleft()
            self.released += len(chunk)
            self.deliver(chunk)


class LockstepDriver:
    """The session driver of a flight in lock step with the emulator (``fly``, or one ``agent``).

    ``connection``: the open time link; ``links``: ``(vehicle index, link)`` of each of the
    session's MAVLink transports, in its order; ``dt_s``: the grant (the mission's control
    period); ``speedup``: wall pacing (``math.inf``: none). Its :attr:`clock` is the session's.
    """

    def __init__(
        self,
        connection: tuple[asyncio.StreamReader, asyncio.StreamWriter],
        links: Sequence[tuple[int, int]],
        dt_s: float,
        speedup: float,
    ) -> None:
        self.loop = asyncio.get_running_loop()
        self.reader, self.writer = connection
        self.links = [tuple(lk) for lk in links]
        self.dt_s = dt_s
        self.speedup = speedup
        self.clock = GrantedClock(self.loop, speedup)
        self.taps: list[ByteTap | None] = [None] * len(self.links)
        self._arrival: asyncio.Future[None] | None = None
        self._base_out: list[int] = []
        self._t0_s = 0.0
        self._ticks = 0
        self._wall0 = 0.0
        self._ready = False
        self.grants = 0  #: run_to sent
        self.wait_max_wall_s = 0.0  #: longest wall wait for one ``at``
        self._events: Callable[..., None] = lambda kind, t_s, **kw: None

    # -- the session's Driver -------------------------------------------------------------------
    def receiver(self, session: FlightSession, index: int) -> Callable[[bytes], None]:
        """The ``on_bytes`` of the session's transport ``index``: holds arrivals until a report
        covers them, then feeds them to the session."""
        datagram = session.links[index].url.startswith(("udpin:", "udpout:"))
        t = ByteTap(functools.partial(session.feed, index), datagram, self._arrived)
        self.taps[index] = t
        return t

    async def start(self, session: FlightSession) -> None:
        """Wait for the stream links to connect, then hello and ``ready``."""
        self._events = session.recorder.event
        await self._await_connected(session)
        await self.hello(session.transports)

    def telemetry(self, session: FlightSession) -> None:
        """Fresh messages are stepped on by the session's pump after each grant, never sooner."""

    async def advance(self, session: FlightSession) -> None:
        """One control period of granted time, its bytes delivered (the session then pumps)."""
        if not self._ready and not self.clock.free:  # stopped before time began: nothing to grant
            self._lose("stopped before the first grant")
        if self._ready or self.clock.free:
            await self.grant(session.transports)

    # -- bytes ---------------------------------------------------------------------------------
    def _arrived(self) -> None:
        if self._arrival is not None and not self._arrival.done():
            self._arrival.set_result(None)

    @staticmethod
    def _bytes_out(tr: Any) -> int:
        return 0 if tr is None else tr.stats.bytes_out

    # -- the time link -------------------------------------------------------------------------
    def _send(self, msg: dict[str, Any]) -> None:
        self.writer.write((json.dumps(msg, separators=(",", ":")) + "\n").encode())

    async def _read(self, op: str, timeout_s: float) -> dict[str, Any]:
        line = await asyncio.wait_for(self.reader.readline(), timeout_s)
        if not line:
            raise ConnectionError("the emulator closed the time link")
        msg = json.loads(line)
        if msg.get("op") == "error":
            raise ConnectionError(f"the emulator refused: {msg.get('reason')}")
        if msg.get("op") != op:
            raise ConnectionError(f"expected {op!r} from the emulator, got {msg!r}")
        return msg

    async def hello(self, transports: Sequence[Any]) -> None:
        """Say which links this process flies (its transports are open) and wait for ``ready``."""
        for t in self.taps:
            if t is not None:
                t.start_counting()
        self._base_out = [self._bytes_out(tr) for tr in transports]
        self._send({"op": "hello", "links": [list(lk) for lk in self.links]})
        ready = await self._read("ready", START_WALL_S)
        self._t0_s = float(ready["now_s"])
        self.clock.t_s = self._t0_s
        self._wall0 = self.loop.time()
        self._ready = True

    def _lose(self, why: str) -> None:
        """The time link is gone: run free on the wall clock (the emulator does too)."""
        if self.clock.free:
            return
        self._events("lockstep_lost", self.clock.now_s(), reason=why)
        self.clock.run_free(emulator_speedup(self.speedup))
        for t in self.taps:
            if t is not None:
                t.release_all()
        self.writer.close()

    async def grant(self, transports: Sequence[Any]) -> None:
        """One control period: pace, ``run_to``, ``at``, the counted bytes, delivered."""
        if self.clock.free:
            await asyncio.sleep(self.clock.wall_s(self.dt_s) if math.isfinite(self.speedup) else 0.005)
            return
        target = self._t0_s + (self._ticks + 1) * self.dt_s
        ahead = self._wall0 + (target - self._t0_s) / self.speedup - self.loop.time()
        if ahead > 0:
            await asyncio.sleep(ahead)
        sent = [self._bytes_out(tr) - b for tr, b in zip(transports, self._base_out, strict=True)]
        self._send({"op": "run_to", "t_s": target, "sent": sent})
        self.grants += 1
        asked = self.loop.time()
        try:
            at = await self._read("at", AT_WAIT_WALL_S)
        except (TimeoutError, ConnectionError, OSError, ValueError) as exc:
            self._lose(f"no report from the emulator: {exc!r}")
            return
        self.wait_max_wall_s = max(self.wait_max_wall_s, self.loop.time() - asked)
        counts = at["sent"]
        await self._await_bytes(counts)
        self._ticks += 1
        self.clock.t_s = float(at["t_s"])
        for t, n in zip(self.taps, counts, strict=True):
            if t is not None:
                t.release(n)

    async def _await_bytes(self, counts: list[int]) -> None:
        deadline = self.loop.time() + BYTES_WAIT_WALL_S
        while True:
            missing = [0 if t is None else t.missing(n) for t, n in zip(self.taps, counts, strict=True)]
            if not any(missing):
                return
            left = deadline - self.loop.time()
            if left <= 0:
                lost = {k: t.write_off(n) for k, (t, n) in enumerate(zip(self.taps, counts, strict=True)) if t}
                self._events("lockstep_bytes_lost", self.clock.now_s(), bytes={k: v for k, v in lost.items() if v})
                return
            self._arrival = self.loop.create_future()
            try:
                await asyncio.wait_for(self._arrival, left)
            except TimeoutError:
                pass
            finally:
                self._arrival = None

    async def _await_connected(self, session: FlightSession) -> None:
        """Stream links (TCP) connect in the background: hello only once all are up, so the first
        bytes go out at a time that does not depend on scheduling."""
        deadline = self.loop.time() + START_WALL_S
        while not all(tr is None or tr.connected or tr.endpoint.kind == "udpin" for tr in session.transports):
            if session.check is not None:
                session.check(session)
            if session.runner.outcome is not None:
                raise EmulatorStartError(session.runner.error or "stopped before the MAVLink links connected")
            if self.loop.time() > deadline:
                raise EmulatorStartError(f"the emulator's MAVLink ports did not accept within {START_WALL_S:g} s")
            await asyncio.sleep(0.01)
