"""One flight session (issue 14): everything a flight owns around its sans-IO runner.

``swarmgcs fly`` (the whole swarm from one ground station) and ``swarmgcs agent`` (one vehicle,
the others from the bus) are configurations of :class:`FlightSession`: they build the runner, its
clock and its recorder, and the session does the rest. It opens the MAVLink transports, feeds
their bytes to the runner and every message to the tlog, steps the runner and sends what it
wants sent, refreshes the live view, turns Ctrl+C / SIGTERM into the runner's safe stop, and
tears everything down in reverse order (an :class:`~contextlib.AsyncExitStack`).

There is one stop path. Whatever ends the flight (the runner's own outcome, a signal, an
exception, a cancellation) the runner's safe stop is stepped until it is done or
:data:`SHUTDOWN_WALL_S` has passed, and only then does :meth:`FlightSession.run` return or
re-raise: every vehicle is commanded to a safe state (braked, holding, landing) on every path.

How time advances between two steps is a :class:`Driver`: :class:`RealTimeDriver` steps on a
wall-clock timer and as soon as fresh telemetry is in; a lock-step driver can advance an emulator
and the clock together instead, with the same stop path.
"""

from __future__ import annotations

import asyncio
import functools
import gc
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AsyncExitStack, contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from swarmgcs.errors import SwarmgcsError, UsageError
from swarmgcs.flight.outcome import Outcome

if TYPE_CHECKING:
    from swarmgcs.flight.runner import FlightRunner
    from swarmgcs.mission.schema import Mission
    from swarmgcs.runtime.recorder import RunRecorder
    from swarmgcs.runtime.transport import Transport

#: After the runner has an outcome (or the flight was stopped) its safe stop gets this long
#: (wall s) before the session gives up on it.
SHUTDOWN_WALL_S = 20.0
#: Wall seconds the loop may stall (a loaded host, a collection) without a vehicle missing its
#: setpoint timeout: 75 ms covers the longest stall measured on the shared 2-core box with five
#: busy processes but one (67 ms). Runners get it as ``stall_budget_s`` (× speedup): it only
#: shortens the keep-alive at speedup > 4.
STALL_BUDGET_WALL_S = 0.075
#: The live view redraws at about 4 Hz; snapshots more often would be wasted.
VIEW_PERIOD_S = 0.25


class Clock(Protocol):
    """Mission seconds for the runner (:class:`~swarmgcs.runtime.app.MissionClock` and kin)."""

    def now_s(self) -> float: ...

    def observe(self, vehicle: int, time_boot_s: float) -> None:
        """Vehicle ``vehicle`` (link index) reported its own time (s since its boot)."""

    def wall_s(self, mission_s: float) -> float:
        """Mission seconds as wall seconds."""
        ...


class Driver(Protocol):
    """How time advances between the session's steps, and when the runner is stepped.

    The session calls :meth:`start` once its transports are open, :meth:`telemetry` from the byte
    callback whenever fresh messages were decoded, and :meth:`advance` after every step, both in
    the flight and in the safe stop. It steps the runner itself (:meth:`FlightSession.pump`)
    before each :meth:`advance`; a driver may pump it at other times too. An exception out of
    :meth:`start` or :meth:`advance` stops the flight (the safe stop runs); during the safe stop a
    :class:`asyncio.CancelledError` out of :meth:`advance` is swallowed and it is called again.

    A driver may also have ``receiver(session, index) -> on_bytes``: the byte callback of
    transport ``index`` (default ``functools.partial(session.feed, index)``), so it can hold bytes
    back and feed them later (:class:`~swarmgcs.runtime.lockstep.LockstepDriver`).
    """

    async def start(self, session: FlightSession) -> None: ...

    def telemetry(self, session: FlightSession) -> None: ...

    async def advance(self, session: FlightSession) -> None: ...


class RealTimeDriver:
    """Real time: step at least every ``period_s`` wall seconds (retries and deadlines run on this
    timer) and as soon as a burst of fresh telemetry is in (the control tick runs on it)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._scheduled = False

    async def start(self, session: FlightSession) -> None:
        pass

    def telemetry(self, session: FlightSession) -> None:
        if not self._scheduled:  # once per burst: the bytes of one event-loop turn
            self._scheduled = True
            asyncio.get_running_loop().call_soon(self._pump, session)

    def _pump(self, session: FlightSession) -> None:
        self._scheduled = False
        session.pump()

    async def advance(self, session: FlightSession) -> None:
        await asyncio.sleep(self.period_s)


@dataclass(frozen=True)
class Link:
    """One MAVLink transport of the session: its URL and the vehicle it serves alone (None: a link
    several vehicles share). The tlogs follow the runner's routing: each message goes to the tlog
    of the vehicle it came from or was sent to."""

    url: str
    vehicle_id: int | None = None


class LoopStats:
    """What the session's steps measured.

    Loop stalls: a gap over 20 ms between two steps (the loop steps at least every half period)
    is kept as (UNIX start s, ms, CPU ms this thread ran meanwhile), so a benchmark can tell the
    loop's own work from time the host did not run it.

    Telemetry-to-setpoint latency, per control tick that sent setpoints computed from telemetry no
    earlier tick had used: from when the loop read the newest sample the tick used (the bytes
    handed to the runner) to when its setpoints were handed to the transports. A tick that ran on
    its deadline with no new telemetry (the vehicles' stream was late) has no new sample to
    measure from: it is counted apart, with the age of its newest input.
    """

    def __init__(self) -> None:
        self.latencies_ms: list[float] = []
        self.stale_input_ms: list[float] = []
        self.stall_max_ms = 0.0
        self.stalls_over_50ms = 0
        self.stalls: list[tuple[float, float, float]] = []
        self._last: tuple[float, float] | None = None  # (loop time, thread CPU time) of the last step
        self._ticks = 0
        self._sent = 0
        self._newest = -float("inf")

    def step_began(self, wall_s: float) -> None:
        cpu = time.thread_time()  # what this thread itself ran: a stall without it was the host's
        if self._last is not None:
            gap_ms = (wall_s - self._last[0]) * 1e3
            self.stall_max_ms = max(self.stall_max_ms, gap_ms)
            self.stalls_over_50ms += gap_ms > 50.0
            if gap_ms > 20.0 and len(self.stalls) < 100_000:
                cpu_ms = (cpu - self._last[1]) * 1e3
                self.stalls.append((round(time.time() - gap_ms / 1e3, 4), round(gap_ms, 1), round(cpu_ms, 1)))
        self._last = (wall_s, cpu)

    def step_ended(self, runner: FlightRunner, sent_at_s: float | None, clock: Clock) -> None:
        sent = int(runner.setpoints_sent.sum())
        if runner.ticks != self._ticks and runner.tick_inputs_s:
            newest = max(runner.tick_inputs_s)
            if sent != self._sent and sent_at_s is not None:
                age_ms = clock.wall_s(sent_at_s - newest) * 1e3
                (self.latencies_ms if newest > self._newest else self.stale_input_ms).append(age_ms)
            self._newest = max(self._newest, newest)
        self._ticks, self._sent = runner.ticks, sent

    def loop_metrics(self) -> dict[str, Any]:
        return {
            "loop_stall_max_ms": self.stall_max_ms,
            "loop_stalls_over_50ms": self.stalls_over_50ms,
            "loop_stalls_over_20ms": self.stalls,  # [UNIX start s, ms, CPU ms], in order
        }


@contextmanager
def signal_handlers(
    loop: asyncio.AbstractEventLoop, on_signal: Callable[[Outcome], None]
) -> Iterator[list[signal.Signals]]:
    """While open, Ctrl+C calls ``on_signal(Outcome.INTERRUPTED)`` and SIGTERM
    ``on_signal(Outcome.TERMINATED)``; yields the signals installed (outside the main thread
    none can be)."""
    installed: list[signal.Signals] = []
    for sig, outcome in ((signal.SIGINT, Outcome.INTERRUPTED), (signal.SIGTERM, Outcome.TERMINATED)):
        try:
            loop.add_signal_handler(sig, on_signal, outcome)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):  # not the main thread: no signals
            pass
    try:
        yield installed
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


def check_urls(urls: Sequence[str]) -> None:
    """A bad MAVLink URL is a usage error (exit status 2) before anything starts."""
    from swarmgcs.runtime.transport import parse_url

    for url in urls:
        try:
            parse_url(url)
        except SwarmgcsError as exc:
            raise UsageError(str(exc)) from None


def zenoh_config_for(mission: Mission, listen: tuple[str, ...] | None, connect: tuple[str, ...] | None) -> Any:
    """The mission's ``bus`` endpoints with ``--zenoh-listen``/``--zenoh-connect`` applied; a bad
    endpoint is a usage error (exit 2) before anything starts."""
    from swarmgcs.bus.zenoh_bus import ZenohConfig

    try:
        return ZenohConfig.from_config(mission.bus).with_overrides(listen=listen or None, connect=connect or None)
    except SwarmgcsError as exc:
        raise UsageError(str(exc)) from None


def bus_endpoints(zcfg: Any) -> dict[str, list[str]]:
    """A Zenoh config's endpoints, for the ``bus`` event."""
    return {"listen": list(zcfg.listen_endpoints), "connect": list(zcfg.connect_endpoints)}


class FlightSession:
    """One flight of ``runner`` over ``links`` (one per runner link, in its order).

    ``clock``: mission seconds for the runner; ``recorder``: the run folder (events and tlogs),
    which the caller opens and closes. ``ready()``: False while the runner must not be stepped
    yet (the agent waits for its vehicle's clock). ``after_step()``: runs after each step's
    setpoints went out (the bus publishes there). ``check(session)``: runs before each step of
    the flight (not of the safe stop), and may interrupt the runner. ``end_fields()``: more fields
    for the ``end`` event. :meth:`run` flies; :attr:`stats` holds what the steps measured.
    """

    def __init__(
        self,
        runner: FlightRunner,
        clock: Clock,
        recorder: RunRecorder,
        links: Sequence[Link],
        *,
        quiet: bool = False,
        ready: Callable[[], bool] | None = None,
        after_step: Callable[[], None] | None = None,
        check: Callable[[FlightSession], None] | None = None,
        end_fields: Callable[[], dict[str, Any]] | None = None,
        shutdown_wall_s: float = SHUTDOWN_WALL_S,
        forwards: Sequence[str] = (),
        forward_commands: bool = False,
    ) -> None:
        from swarmgcs.mavlink.router import Forwarder
        from swarmgcs.runtime.transport import parse_url

        if len(links) != len(runner.router.plan.urls):
            raise ValueError(f"{len(links)} transports for {len(runner.router.plan.urls)} runner ports")
        self.runner = runner
        self.clock = clock
        self.recorder = recorder
        self.links = tuple(links)
        self.quiet = quiet
        self.ready = ready
        self.after_step = after_step
        self.check = check
        self.end_fields = end_fields
        self.shutdown_wall_s = shutdown_wall_s
        self.stats = LoopStats()
        self.transports: list[Transport | None] = [None] * len(links)
        self._datagram = [parse_url(link.url).kind in ("udpin", "udpout") for link in links]
        self._tlog_ids = [v.id for v in runner.mission.vehicles]
        #: ``--forward``: every vehicle's traffic to these URLs, theirs back only with ``forward_commands``.
        self.forward_urls = tuple(forwards)
        self.forwarder = Forwarder(runner.router, len(forwards), forward_commands)
        self.forward_transports: list[Transport | None] = [None] * len(forwards)
        self._forward_datagram = [parse_url(url).kind in ("udpin", "udpout") for url in forwards]
        self._driver: Driver | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    # --- the byte pump ------------------------------------------------------------------------
    def feed(self, index: int, data: bytes) -> None:
        """Bytes from transport ``index``: to the runner, each message to its vehicle's tlog and to
        the forward targets, the vehicles' time to the clock; fresh messages go to the driver (it
        decides when to step)."""
        now_unix = time.time()
        self.runner.set_wall_time(now_unix)  # signing timestamps (a reply may be signed)
        routed = self.runner.receive_routed(index, data, self.clock.now_s(), self._datagram[index])
        if not routed:
            return
        links, ids = self.runner.links, self._tlog_ids
        last = -1
        for v, msg in routed:
            if v is None:
                continue
            if v != last:  # one observe per run of one vehicle's messages
                boot = links[v].telemetry.time_boot_s
                if boot is not None:
                    self.clock.observe(v, boot)
                last = v
            self._record(ids[v], bytes(msg.get_msgbuf()), now_unix)
        if self.forward_urls:
            self._forward([msg for _, msg in routed])
        if self._driver is not None:
            self._driver.telemetry(self)

    def _forward(self, msgs: list[Any]) -> None:
        """Everything heard from the vehicles to every forward target (dropped, never queued,
        when a target is slow or down: the transports drop rather than wait)."""
        chunks = self.forwarder.outgoing(msgs)
        for tr in self.forward_transports:
            if tr is not None:
                for data in chunks:
                    tr.send(data)

    def feed_forward(self, index: int, data: bytes) -> None:
        """Bytes from forward target ``index``: to the vehicles only as the forwarder allows."""
        for port, out in self.forwarder.incoming(index, data, self._forward_datagram[index]):
            tr = self.transports[port]
            if tr is not None:
                tr.send(out)

    def flush(self) -> float:
        """Send what the runner wants sent, then log it; returns when (mission s) the last message
        was handed to its transport (the tlog writes come after: they are not on the
        telemetry-to-setpoint path)."""
        out = self.runner.take_outgoing_routed()
        for _, port, data in out:
            tr = self.transports[port]
            if tr is not None:
                tr.send(data)
        sent_at = self.clock.now_s()
        now_unix = time.time()
        last: bytes | None = None
        for v, _, data in out:
            if data is not last:  # a message sent on several ports is one message of its vehicle
                self._record(self._tlog_ids[v], data, now_unix)
            last = data
        return sent_at

    def _record(self, vehicle_id: int, frame: bytes, now_unix: float) -> None:
        """One packet to the tlog, as the signing spec asks of logs: no SETUP_SIGNING (the key),
        no signature blocks (:func:`~swarmgcs.mavlink.signing.for_log`)."""
        kept: bytes | None = frame
        if self.runner.signing is not None:
            from swarmgcs.mavlink.signing import for_log

            kept = for_log(frame)
        if kept is not None:
            self.recorder.record_mavlink(vehicle_id, kept, now_unix)

    def pump(self) -> None:
        """Step the runner now and send what it wants sent. A failure here (a bug, an I/O error)
        interrupts the runner, whose safe stop the next steps run."""
        self.stats.step_began(self._wall())
        runner = self.runner
        if runner.done or (self.ready is not None and not self.ready()):
            return
        sent_at = None
        try:
            runner.set_wall_time(time.time())  # signing timestamps: the wall clock, not mission time
            runner.step(self.clock.now_s())
            sent_at = self.flush()
            if self.after_step is not None:  # after the setpoints: not on their path
                self.after_step()
        except Exception as exc:
            self.recorder.event("fatal", self.clock.now_s(), error=repr(exc))
            runner.interrupt(Outcome.FAILED, f"internal error {exc!r}")
        self.stats.step_ended(runner, sent_at, self.clock)

    def _wall(self) -> float:
        return (self._loop or asyncio.get_running_loop()).time()

    # --- the flight and its one stop path ----------------------------------------------------
    async def run(self, driver: Driver) -> Outcome:
        """Fly to the end and tear down; returns the outcome. Whatever stops this coroutine
        (cancellation, KeyboardInterrupt, a bug) interrupts the runner and steps its safe stop
        for up to ``shutdown_wall_s`` before re-raising."""
        from swarmgcs.runtime.liveview import LiveView

        if self._driver is not None:
            raise RuntimeError("a FlightSession runs once")
        self._driver = driver
        self._loop = asyncio.get_running_loop()
        async with AsyncExitStack() as stack:  # unwound in reverse: view, signals, transports, end
            stack.callback(self._record_end)
            stack.push_async_callback(self._close_transports)
            stack.enter_context(signal_handlers(self._loop, self._on_signal))
            view = stack.enter_context(LiveView(enabled=not self.quiet))
            # Everything built so far lives for the whole flight: keep it out of the collector's
            # scans, so a full collection cannot stall the 50 Hz loop (measured: stalls up to
            # 0.2 s at 25 vehicles).
            gc.collect()
            gc.freeze()
            try:
                await self._open(driver)
                await self._fly(driver, view)
            except BaseException as exc:  # cancelled, KeyboardInterrupt, a bug: the safe stop still runs
                self._stopped_by(exc)
                await self._safe_stop(driver)
                raise
        return self.runner.outcome or Outcome.FAILED

    async def _open(self, driver: Driver) -> None:
        from swarmgcs.runtime.transport import open_transport

        receiver = getattr(driver, "receiver", None)  # a driver may hold bytes back (lock-step)
        for i, link in enumerate(self.links):
            on_bytes = functools.partial(self.feed, i) if receiver is None else receiver(self, i)
            self.transports[i] = await open_transport(link.url, on_bytes)
        for j, url in enumerate(self.forward_urls):
            self.forward_transports[j] = await open_transport(url, functools.partial(self.feed_forward, j))
        await driver.start(self)

    async def _fly(self, driver: Driver, view: Any) -> None:
        """Step until the runner is done; once it has an outcome its shutdown gets
        ``shutdown_wall_s``."""
        runner, wall = self.runner, self._wall
        ending_since: float | None = None
        next_view = 0.0
        while not runner.done:
            if self.check is not None:
                self.check(self)
            self.pump()
            if runner.outcome is not None and ending_since is None:
                ending_since = wall()
            if ending_since is not None and wall() - ending_since > self.shutdown_wall_s:
                self.recorder.event("shutdown_timeout", self.clock.now_s())
                break
            if wall() >= next_view:
                view.update(runner.status())
                next_view = wall() + VIEW_PERIOD_S
            await driver.advance(self)

    def _stopped_by(self, exc: BaseException) -> None:
        self.recorder.event("fatal", self.clock.now_s(), error=repr(exc))
        self.runner.interrupt(
            Outcome.INTERRUPTED if isinstance(exc, (asyncio.CancelledError, KeyboardInterrupt)) else Outcome.FAILED,
            f"stopped by {exc!r}",
        )

    async def _safe_stop(self, driver: Driver) -> None:
        deadline = self._wall() + self.shutdown_wall_s
        while not self.runner.done and self._wall() < deadline:
            self.pump()
            try:
                await driver.advance(self)
            except asyncio.CancelledError:
                continue

    def _on_signal(self, outcome: Outcome) -> None:
        self.recorder.event("signal", self.clock.now_s(), outcome=outcome.name)
        self.runner.interrupt(outcome)

    async def _close_transports(self) -> None:
        for tr in [*self.transports, *self.forward_transports]:
            if tr is not None:
                await tr.close()

    def _record_end(self) -> None:
        outcome = self.runner.outcome or Outcome.FAILED
        extra = self.end_fields() if self.end_fields is not None else {}
        router = self.runner.router
        if router.ignored or router.elsewhere:
            extra["ignored_systems"] = {str(k): n for k, n in sorted(router.ignored.items())}
        if self.forward_urls:
            extra["forward"] = {"passed": self.forwarder.passed, "dropped": self.forwarder.dropped}
        self.recorder.event("end", self.clock.now_s(), outcome=outcome.name, error=self.runner.error, **extra)
