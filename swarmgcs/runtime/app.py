"""``swarmgcs fly``: the asyncio ground station around the sans-IO flight runner (issue 5).

This layer only moves bytes and runs timers: transports deliver bytes to the runner, a timer
steps it at the mission rate and sends what it wants sent, every message goes to the tlog, and
Ctrl+C / SIGTERM / a fatal error turn into the runner's safe shutdown before the process exits.
"""

from __future__ import annotations

import asyncio
import gc
import json
import math
import signal
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarmgcs.errors import SwarmgcsError, UsageError
from swarmgcs.flight.outcome import Outcome
from swarmgcs.flight.runner import FlightRunner
from swarmgcs.mission.schema import Mission
from swarmgcs.world.world import World

if TYPE_CHECKING:  # imported where used: `swarmgcs sim` need not load the runtime
    from swarmgcs.runtime.liveview import LiveView
    from swarmgcs.runtime.recorder import RunRecorder

#: After an interrupt the shutdown gets this long (wall s) before the process gives up.
_SHUTDOWN_WALL_S = 20.0
#: Wall seconds the loop may stall (a loaded host, a collection) without a vehicle missing its
#: setpoint timeout: 75 ms covers the longest stall measured on the shared 2-core box with five
#: busy processes but one (67 ms). It only shortens the keep-alive at speedup > 4.
_STALL_BUDGET_WALL_S = 0.075
#: The live view redraws at about 4 Hz; snapshots more often would be wasted.
_VIEW_PERIOD_S = 0.25


def install_signals(loop: asyncio.AbstractEventLoop, runner: Any, recorder: RunRecorder, clock: Any) -> list[int]:
    """Ctrl+C and SIGTERM interrupt the runner (which then runs its safe stop); returns the
    signals installed, for :func:`remove_signals`. Outside the main thread none can be."""

    def on_signal(outcome: Outcome) -> None:
        recorder.event("signal", clock.now_s(), outcome=outcome.name)
        runner.interrupt(outcome)

    installed = []
    for sig, outcome in ((signal.SIGINT, Outcome.INTERRUPTED), (signal.SIGTERM, Outcome.TERMINATED)):
        try:
            loop.add_signal_handler(sig, on_signal, outcome)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):  # not the main thread: no signals
            pass
    return installed


def remove_signals(loop: asyncio.AbstractEventLoop, installed: list[int]) -> None:
    for sig in installed:
        loop.remove_signal_handler(sig)


async def drive(
    runner: Any,
    pump: Callable[[], None],
    view: LiveView,
    recorder: RunRecorder,
    clock: Any,
    period_s: float,
    start: Callable[[], Awaitable[None]] | None = None,
    check: Callable[[], None] | None = None,
) -> None:
    """Run a flight to its end (``fly`` and ``agent`` alike): ``start()`` (open the transports),
    then step the runner at least every ``period_s`` (retries and deadlines run on this timer;
    telemetry steps it too) and refresh the live view, calling ``check()`` first each time. Once
    the runner has an outcome its shutdown gets ``_SHUTDOWN_WALL_S``. Whatever stops this
    coroutine (cancellation, KeyboardInterrupt, a bug) interrupts the runner and keeps stepping
    its safe stop as long before re-raising: the vehicles are commanded to a safe state on
    every path."""
    loop = asyncio.get_running_loop()
    ending_since: float | None = None
    try:
        if start is not None:
            await start()
        next_view = 0.0
        while not runner.done:
            if check is not None:
                check()
            pump()
            if runner.outcome is not None and ending_since is None:
                ending_since = loop.time()
            if ending_since is not None and loop.time() - ending_since > _SHUTDOWN_WALL_S:
                recorder.event("shutdown_timeout", clock.now_s())
                break
            if loop.time() >= next_view:
                view.update(runner.status())
                next_view = loop.time() + _VIEW_PERIOD_S
            await asyncio.sleep(period_s)
    except BaseException as exc:  # cancelled, KeyboardInterrupt, a bug: the safe stop still runs
        recorder.event("fatal", clock.now_s(), error=repr(exc))
        runner.interrupt(
            Outcome.INTERRUPTED if isinstance(exc, (asyncio.CancelledError, KeyboardInterrupt)) else Outcome.FAILED,
            f"stopped by {exc!r}",
        )
        deadline = loop.time() + _SHUTDOWN_WALL_S
        while not runner.done and loop.time() < deadline:
            pump()
            try:
                await asyncio.sleep(period_s)
            except asyncio.CancelledError:
                continue
        raise


@dataclass(frozen=True)
class FlyOptions:
    urls: tuple[str, ...] | None = None  #: one per vehicle, mission order; None: the mission's or the emulator
    speedup: float = 1.0
    personality: str | None = None  #: the emulated autopilot (default: the mission's)
    seed: int | None = None
    out: Path | None = None
    quiet: bool = False
    port_offset: int = 0  #: shifts the emulator's ports (tests run beside a real SITL)
    mission_path: Path | None = None  #: the mission file: the emulator runs in its own process from it
    emulator_args: tuple[str, ...] = ()  #: extra ``sitl-bridge`` arguments (tests shorten the EKF start)
    zenoh_listen: tuple[str, ...] | None = None  #: ``--zenoh-listen``: overrides the mission's bus section
    zenoh_connect: tuple[str, ...] | None = None  #: ``--zenoh-connect``
    bus: bool = True  #: publish every vehicle's state and the topology on Zenoh (issue 6)


@dataclass
class FlyResult:
    outcome: Outcome
    error: str | None
    metrics: dict[str, Any] | None
    folder: Path


class MissionClock:
    """Mission seconds: wall seconds since start × speedup.

    With ``follow_vehicles`` (speedup > 1: only the lock-stepped emulator runs faster than real
    time) the clock never runs more than ``LEAD_S`` ahead of the newest vehicle time seen in
    telemetry: when a loaded host slows the emulator's simulated time, the ground station slows
    with it instead of seeing every link go stale. If no vehicle's time has advanced for
    ``FREE_AFTER_WALL_S`` of wall time, the clock runs free again, so a total loss of telemetry is
    still detected. Real autopilots run in real time (speedup 1): there the clock is the wall clock.
    """

    LEAD_S = 0.1  # mission s; well under the 0.5 s staleness limit
    #: Wall s. The emulator was seen frozen for up to 0.75 s on a shared 2-core box with five
    #: busy processes; 2 s rides that out and still flags a dead swarm within 2.5 s.
    FREE_AFTER_WALL_S = 2.0

    def __init__(self, loop: asyncio.AbstractEventLoop, speedup: float, follow_vehicles: bool | None = None) -> None:
        self._loop = loop
        self._t0 = loop.time()
        self.speedup = speedup
        self.follow = speedup > 1.0 if follow_vehicles is None else follow_vehicles
        self._offsets: dict[int, float] = {}
        self._newest: float | None = None
        self._newest_wall = 0.0
        self._last = 0.0

    def _free_s(self) -> float:
        return self.wall_elapsed_s() * self.speedup

    def observe(self, vehicle: int, time_boot_s: float) -> None:
        """A vehicle reported its own time (LOCAL_POSITION_NED.time_boot_ms)."""
        if vehicle not in self._offsets:
            self._offsets[vehicle] = self.now_s() - time_boot_s
        t = time_boot_s + self._offsets[vehicle]
        if self._newest is None or t > self._newest:
            self._newest = t
            self._newest_wall = self._loop.time()

    def now_s(self) -> float:
        free = self._free_s()
        if not self.follow or self._newest is None or self._loop.time() - self._newest_wall > self.FREE_AFTER_WALL_S:
            now = free
        else:
            now = min(free, self._newest + self.LEAD_S)
        self._last = max(self._last, now)  # never backwards
        return self._last

    def wall_s(self, mission_s: float) -> float:
        return mission_s / self.speedup

    def wall_elapsed_s(self) -> float:
        """Wall seconds since the clock started."""
        return self._loop.time() - self._t0


def resolve_urls(mission: Mission, options: FlyOptions) -> tuple[str, ...] | None:
    """URLs from the command line, else from the mission, else None (fly the emulator)."""
    if options.urls:
        if len(options.urls) != len(mission.vehicles):
            raise UsageError(
                f"--connect: {len(options.urls)} URLs for {len(mission.vehicles)} vehicles "
                "(give one per vehicle, in mission order)"
            )
        return tuple(options.urls)
    urls = [v.url for v in mission.vehicles]
    if all(urls):
        return tuple(u for u in urls if u)
    if any(urls):
        raise UsageError("vehicles[].url: give a URL for every vehicle or for none (none flies the emulator)")
    return None


class EmulatorProcess:
    """The embedded emulator as a child process, on the real simulators' loopback ports.

    A process of its own, as PX4 or ArduPilot SITL would be: the emulator's physics and the
    ground station's control loop then run on separate cores and cannot starve each other.
    """

    def __init__(
        self,
        mission_path: Path,
        personality: str,
        speedup: float,
        seed: int | None,
        port_offset: int,
        extra: tuple[str, ...],
        log_path: Path,
        lockstep: bool = False,
    ) -> None:
        import sys

        from sitl_bridge.config import PortPlan
        from swarmgcs.runtime.lockstep import emulator_speedup

        self.lockstep_port = PortPlan(offset=port_offset).lockstep_port() if lockstep else None
        self.time_link: Any = None  #: the open lock-step connection once started (with ``lockstep``)
        self.args = [
            sys.executable,
            "-m",
            "sitl_bridge",
            "--mission",
            str(mission_path),
            "--personality",
            personality,
            "--speedup",
            repr(emulator_speedup(speedup)),
            "--port-offset",
            str(port_offset),
            *(["--lockstep"] if lockstep else []),
            *extra,
        ]
        if seed is not None:
            self.args += ["--seed", str(seed)]
        self.log_path = log_path
        self.proc: asyncio.subprocess.Process | None = None

    async def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "wb", buffering=0)
        self.proc = await asyncio.create_subprocess_exec(
            *self.args, stdin=asyncio.subprocess.DEVNULL, stdout=self._log, stderr=self._log
        )
        if self.lockstep_port is not None:  # ready once its time server answers (issue 14)
            from swarmgcs.runtime.lockstep import connect_time_server

            try:
                self.time_link = await connect_time_server(self.lockstep_port, lambda: self.exited, self.log_path)
            except BaseException:
                await self.stop()
                raise

    @property
    def exited(self) -> int | None:
        return None if self.proc is None else self.proc.returncode

    async def stop(self) -> None:
        if self.proc is not None and self.proc.returncode is None:
            self.proc.terminate()
            try:
                await asyncio.wait_for(self.proc.wait(), 5.0)
            except TimeoutError:
                self.proc.kill()
                await self.proc.wait()
        self._log.close()


def emulator_urls(personality: str, count: int, port_offset: int) -> tuple[str, ...]:
    """Where the ground station listens or connects for each emulated vehicle (as for real SITL)."""
    from sitl_bridge.config import PortPlan

    ports = PortPlan(offset=port_offset)
    if personality == "px4":
        return tuple(f"udpin:127.0.0.1:{ports.px4(i)[0][1]}" for i in range(count))
    return tuple(f"tcp:127.0.0.1:{ports.ardupilot(i)[0]}" for i in range(count))


def emulator_in_process(
    mission: Mission, world: World, personality: str, speedup: float, port_offset: int = 0, seed: int | None = None
):
    """The emulator inside this process (API use without a mission file)."""
    from sitl_bridge.bridge import Bridge
    from sitl_bridge.config import BridgeConfig, PortPlan
    from sitl_bridge.mission_config import config_from_mission

    base = BridgeConfig(speedup=speedup, ports=PortPlan(offset=port_offset))
    return Bridge(config_from_mission(mission, base, seed=seed, personality=personality))


async def fly(mission: Mission, options: FlyOptions) -> FlyResult:
    """Fly ``mission`` over MAVLink; returns how it ended. Every exit path runs the runner's
    safe shutdown first, so no vehicle is left airborne and uncommanded."""
    from swarmgcs.runtime.liveview import LiveView
    from swarmgcs.runtime.recorder import RunRecorder
    from swarmgcs.runtime.transport import open_transport, parse_url

    loop = asyncio.get_running_loop()
    world = mission.build_world(options.seed)
    urls = resolve_urls(mission, options)
    if urls is not None and not math.isfinite(options.speedup):
        raise UsageError("--speedup max: only with the embedded emulator (real autopilots fly in real time)")
    for u in urls or ():
        try:
            parse_url(u)  # a bad URL fails before anything starts
        except SwarmgcsError as exc:  # a usage error: exit status 2, like a bad mission
            raise UsageError(str(exc)) from None
    zcfg = zenoh_config_for(mission, options.zenoh_listen, options.zenoh_connect) if options.bus else None
    folder = options.out or Path("runs") / time.strftime(f"%Y%m%d-%H%M%S-{mission.name}")
    ids = [v.id for v in mission.vehicles]
    recorder = RunRecorder(folder, ids)  # first: a bad folder fails before anything starts
    try:
        bus = open_state_publisher(mission, zcfg) if zcfg is not None else None
    except BaseException:
        recorder.close()
        raise
    bridge: Any = None
    if urls is None:
        personality = options.personality or mission.autopilot.personality
        if options.mission_path is not None:
            bridge = EmulatorProcess(
                options.mission_path,
                personality,
                options.speedup,
                options.seed,
                options.port_offset,
                options.emulator_args,
                folder / "emulator.log",
                lockstep=True,
            )
        else:
            bridge = emulator_in_process(
                mission, world, personality, options.speedup, options.port_offset, options.seed
            )
        try:
            await bridge.start()
        except BaseException:
            if bus is not None:
                bus.close()
            recorder.close()
            raise
        urls = emulator_urls(personality, len(mission.vehicles), options.port_offset)
    lockstep = None  # issue 14: virtual time with the emulator child (real autopilots: real time)
    if isinstance(bridge, EmulatorProcess) and bridge.time_link is not None:
        from swarmgcs.runtime.lockstep import Lockstep

        lockstep = Lockstep(bridge.time_link, [(i, 0) for i in range(len(urls))], mission.dt_s, options.speedup)
    clock: Any = lockstep.clock if lockstep is not None else MissionClock(loop, options.speedup)
    stall_budget_s = 0.0 if lockstep is not None else _STALL_BUDGET_WALL_S * options.speedup  # time cannot stall
    runner = FlightRunner(mission, world, list(urls), recorder.event, stall_budget_s=stall_budget_s)
    recorder.event(
        "start",
        0.0,
        urls=list(urls),
        speedup=options.speedup,
        emulator=bridge is not None,
        seed=mission.seed if options.seed is None else options.seed,
    )
    if bus is not None:
        recorder.event(
            "bus",
            0.0,
            swarm=mission.bus.swarm,
            listen=list(zcfg.listen_endpoints),
            connect=list(zcfg.connect_endpoints),
        )
        runner.tick_observer = bus.observer(runner)
    datagram = [parse_url(u).kind in ("udpin", "udpout") for u in urls]
    transports: list[Any] = [None] * len(urls)

    def flush() -> float:
        """Send what the runner wants sent, then log it; returns when (mission s) the last
        message was handed to its transport (the tlog writes come after: they are not on the
        telemetry-to-setpoint path)."""
        out = runner.take_outgoing()
        for i, data in out:
            tr = transports[i]
            if tr is not None:
                tr.send(data)
        sent_at = clock.now_s()
        now_unix = time.time()
        for i, data in out:
            recorder.record_mavlink(ids[i], data, now_unix)
        return sent_at

    # Telemetry-to-setpoint latency, per control tick that sent setpoints computed from telemetry
    # no earlier tick had used: from when the loop read the newest sample the tick used (the
    # bytes handed to the runner) to when its setpoints were handed to the transports. A tick
    # that ran on its deadline with no new telemetry (the vehicles' stream was late) has no new
    # sample to measure from: it is counted apart, with the age of its newest input.
    latencies_ms: list[float] = []
    stale_input_ms: list[float] = []
    counters = {"ticks": 0, "sent": 0, "newest": -float("inf")}
    pending = {"scheduled": False}

    #: Gaps between two steps (the loop steps at least every half period): a gap over 20 ms is
    #: a stall, kept as (UNIX start s, ms, CPU ms this thread ran meanwhile), so a benchmark can
    #: tell the loop's own work from time the host did not run it.
    stalls: dict[str, Any] = {"last": None, "max_ms": 0.0, "over_50ms": 0, "list": []}

    def pump() -> None:
        """Step the runner now and send what it wants sent; measure telemetry-to-setpoint latency."""
        pending["scheduled"] = False
        wall = loop.time()
        cpu = time.thread_time()  # what this thread itself ran: a stall without it was the host's
        if stalls["last"] is not None:
            gap_ms = (wall - stalls["last"]) * 1e3
            stalls["max_ms"] = max(stalls["max_ms"], gap_ms)
            stalls["over_50ms"] += gap_ms > 50.0
            if gap_ms > 20.0 and len(stalls["list"]) < 100_000:
                stalls["list"].append(
                    (round(time.time() - gap_ms / 1e3, 4), round(gap_ms, 1), round((cpu - stalls["last_cpu"]) * 1e3, 1))
                )
        stalls["last"], stalls["last_cpu"] = wall, cpu
        if runner.done:
            return
        sent_at = None
        try:
            runner.step(clock.now_s())
            sent_at = flush()
            if bus is not None:  # after the setpoints: the bus is not on their path
                bus.publish_pending()
        except Exception as exc:  # a bug or an I/O failure here: still bring the swarm down
            recorder.event("fatal", clock.now_s(), error=repr(exc))
            runner.interrupt(Outcome.FAILED, f"internal error {exc!r}")
        sent = int(runner.setpoints_sent.sum())
        if runner.ticks != counters["ticks"] and runner.tick_inputs_s:
            newest = max(runner.tick_inputs_s)
            if sent != counters["sent"] and sent_at is not None:
                age_ms = (sent_at - newest) / options.speedup * 1e3
                (latencies_ms if newest > counters["newest"] else stale_input_ms).append(age_ms)
            counters["newest"] = max(counters["newest"], newest)
        counters["ticks"], counters["sent"] = runner.ticks, sent

    def on_bytes(i: int):
        def handler(data: bytes) -> None:
            msgs = runner.receive(i, data, clock.now_s(), datagram[i])
            boot = runner.links[i].telemetry.time_boot_s
            if boot is not None:
                clock.observe(i, boot)
            now_unix = time.time()
            for msg in msgs:
                recorder.record_mavlink(ids[i], bytes(msg.get_msgbuf()), now_unix)
            if msgs and not pending["scheduled"] and lockstep is None:  # fresh telemetry: step once the burst is in
                pending["scheduled"] = True
                loop.call_soon(pump)

        return handler

    installed = install_signals(loop, runner, recorder, clock)

    view = LiveView(enabled=not options.quiet)
    view.start()
    # Everything built so far lives for the whole flight: keep it out of the collector's scans,
    # so a full collection cannot stall the 50 Hz loop (measured: stalls up to 0.2 s at 25 vehicles).
    gc.collect()
    gc.freeze()
    period_s = clock.wall_s(mission.dt_s) / 2.0  # also step on a timer: retries, deadlines

    async def start() -> None:
        for i, url in enumerate(urls):
            handler = on_bytes(i)
            transports[i] = await open_transport(
                url, handler if lockstep is None else lockstep.tap(i, handler, datagram[i])
            )

    def check() -> None:
        if isinstance(bridge, EmulatorProcess) and bridge.exited is not None and runner.outcome is None:
            recorder.event("emulator_exited", clock.now_s(), returncode=bridge.exited)
            runner.interrupt(Outcome.FAILED, f"the emulator exited (status {bridge.exited}; see emulator.log)")

    try:
        if lockstep is not None:
            await lockstep.drive(runner, pump, view, recorder, transports, start, check)
        else:
            await drive(runner, pump, view, recorder, clock, period_s, start, check)
    finally:
        view.stop()
        remove_signals(loop, installed)
        for tr in transports:
            if tr is not None:
                await tr.close()
        if bridge is not None:
            await bridge.stop()
        if bus is not None:
            bus.close()
        outcome = runner.outcome or Outcome.FAILED
        recorder.event("end", clock.now_s(), outcome=outcome.name, error=runner.error)
        recorder.close()

    loop_stats = {
        "loop_stall_max_ms": stalls["max_ms"],
        "loop_stalls_over_50ms": stalls["over_50ms"],
        "loop_stalls_over_20ms": stalls["list"],
    }  # [UNIX start s, ms, CPU ms], in order
    metrics = _report(runner, world, folder, clock.wall_elapsed_s(), latencies_ms, stale_input_ms, loop_stats)
    return FlyResult(outcome, runner.error, metrics, folder)


def _report(
    runner: FlightRunner,
    world: World,
    folder: Path,
    wall_s: float,
    latencies_ms: list[float],
    stale_input_ms: list[float],
    loop_stats: dict[str, Any],
) -> dict[str, Any] | None:
    """The sim contract's metrics computed from telemetry, with the trajectory and the plots."""
    tr = runner.trajectory
    if tr is None or tr.length < 2:
        return None
    from swarmgcs.sim.metrics import flight_metrics
    from swarmgcs.sim.plots import write_plots

    view = tr.view()
    metrics = flight_metrics(view, world, runner.reached_goal, runner.formation_time_s + runner.mission.dt_s, wall_s)
    metrics["control_ticks"] = runner.ticks
    metrics["control_tick_misses"] = runner.tick_misses
    metrics["control_ticks_skipped"] = runner.ticks_skipped
    import numpy as np

    for key, values in (("telemetry_to_setpoint_ms", latencies_ms), ("stale_input_age_ms", stale_input_ms)):
        if values:
            p50, p99 = np.percentile(values, [50, 99])
            metrics[key] = {"p50": float(p50), "p99": float(p99), "max": float(max(values)), "count": len(values)}
    metrics.update(loop_stats)
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    view.save(folder)
    write_plots(view, world, folder)
    return metrics


def zenoh_config_for(mission: Mission, listen: tuple[str, ...] | None, connect: tuple[str, ...] | None):
    """The mission's ``bus`` endpoints with ``--zenoh-listen``/``--zenoh-connect`` applied; a bad
    endpoint is a usage error (exit 2) before anything starts."""
    from swarmgcs.bus.zenoh_bus import ZenohConfig

    try:
        return ZenohConfig.from_config(mission.bus).with_overrides(listen=listen or None, connect=connect or None)
    except SwarmgcsError as exc:
        raise UsageError(str(exc)) from None


class StatePublisher:
    """The ground station's Zenoh session and its :class:`~swarmgcs.bus.publisher.SwarmPublisher`."""

    def __init__(self, session: Any, publisher: Any) -> None:
        self.session = session
        self.publisher = publisher
        self._pending: tuple[float, Any, Any] | None = None

    def observer(self, runner: FlightRunner):
        """The runner's ``tick_observer``: every vehicle's state each control tick (the avoidance
        vectors R, T of the last tick once the formation phase runs)."""
        leader = runner.mission.leader_index

        def observe(t_s: float, p: Any, v: Any) -> None:  # during the tick: only remember
            self._pending = (t_s, p, v)

        self._leader = leader
        self._runner = runner
        return observe

    def publish_pending(self) -> None:
        """Publish the last tick's states, after its setpoints went out (adds no latency to them)."""
        if self._pending is None:
            return
        t_s, p, v = self._pending
        self._pending = None
        av = self._runner.avoidance
        self.publisher.step(t_s, p, v, self._leader, None if av is None else av.r_nb, None if av is None else av.t_nb)

    def close(self) -> None:
        self.publisher.close()
        self.session.close()


def open_state_publisher(mission: Mission, cfg: Any) -> StatePublisher:
    from swarmgcs.bus.publisher import SwarmPublisher
    from swarmgcs.bus.zenoh_bus import open_session

    session = open_session(cfg)
    try:
        return StatePublisher(session, SwarmPublisher.for_mission(session, mission))
    except BaseException:
        session.close()
        raise


def run_fly(mission: Mission, options: FlyOptions) -> FlyResult:
    return asyncio.run(fly(mission, options))
