"""``swarmgcs fly``: the whole swarm from one ground station (issue 5), a configuration of
:class:`~swarmgcs.runtime.session.FlightSession`.

``fly`` resolves where the vehicles are (the mission's or the command line's URLs, else the
embedded emulator, which it starts), opens the bus publisher and the run folder, builds the
:class:`~swarmgcs.flight.runner.FlightRunner` and its clock, and hands them to the session, which
moves the bytes, runs the timers and turns Ctrl+C / SIGTERM / a fatal error into the runner's
safe shutdown before the process exits.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import time
from contextlib import AsyncExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmgcs.errors import UsageError
from swarmgcs.flight.outcome import Outcome
from swarmgcs.flight.runner import FlightRunner
from swarmgcs.mavlink.router import LinkPlan
from swarmgcs.mavlink.signing import SigningConfig
from swarmgcs.mission.schema import Mission
from swarmgcs.runtime.lockstep import GrantedClock
from swarmgcs.runtime.session import (
    STALL_BUDGET_WALL_S,
    Driver,
    FlightSession,
    Link,
    LoopStats,
    RealTimeDriver,
    bus_endpoints,
    check_urls,
    zenoh_config_for,
)
from swarmgcs.world.world import World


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
    #: ``--connect`` URLs of a ``sitl-bridge --lockstep`` started apart: grant its time over its
    #: time server (127.0.0.1, its ``--port-offset``) instead of flying in real time (issue 14)
    lockstep: bool = False
    #: MAVLink 2 signing on every link (``--signing-key``; issue 15), None: unsigned
    signing: SigningConfig | None = None
    #: ``--forward``: every vehicle's traffic to these URLs too (another GCS, MAVProxy's ``--out``)
    forwards: tuple[str, ...] = ()
    #: ``--forward-commands``: what the forward targets send back reaches the vehicles (by target_system)
    forward_commands: bool = False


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


def resolve_links(mission: Mission, options: FlyOptions) -> LinkPlan | None:
    """Where the vehicles are: ``--connect`` URLs, else the mission's ``vehicles[].url``, else None
    (fly the emulator). As many distinct URLs as vehicles: one each, in mission order, as before
    issue 15 (a vehicle there is matched by ``vehicles[].sysid`` only if the mission gives one).
    Fewer ``--connect`` URLs, or a URL the mission names for several vehicles: those links are
    shared, and each vehicle is matched by its system id (``sysid``, default its ``id``)."""
    vehicles = mission.vehicles
    explicit = [v.sysid for v in vehicles]
    if options.urls:
        urls = tuple(dict.fromkeys(options.urls))
        if len(options.urls) > len(vehicles):
            raise UsageError(
                f"--connect: {len(options.urls)} URLs for {len(vehicles)} vehicles "
                "(one per vehicle in mission order, or fewer shared by several vehicles' system ids)"
            )
        if len(urls) == len(vehicles):
            return _plan(LinkPlan.one_per_vehicle, urls, explicit)
        return _plan(LinkPlan.shared, urls, [v.system_id for v in vehicles])
    given = [v.url for v in vehicles]
    if not any(given):
        return None
    if not all(given):
        raise UsageError("vehicles[].url: give a URL for every vehicle or for none (none flies the emulator)")
    urls = tuple(dict.fromkeys(u for u in given if u))
    ports = tuple(urls.index(u) for u in given if u)
    sysids = [v.system_id if ports.count(p) > 1 else v.sysid for v, p in zip(vehicles, ports, strict=True)]
    return _plan(LinkPlan, urls, ports, sysids)


def _plan(make: Any, *args: Any) -> LinkPlan:
    """A :class:`LinkPlan`; one that would mix vehicles up is a usage error (exit 2)."""
    try:
        plan: LinkPlan = make(*args)
    except ValueError as exc:
        raise UsageError(f"vehicles[].sysid: {exc} (a shared link tells vehicles apart by system id)") from None
    return plan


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

        from sitl_bridge import PortPlan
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
            "--parent-pid",  # killed outright, fly leaves no emulator behind once its vehicles are down
            str(os.getpid()),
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
        if self.time_link is not None:
            self.time_link[1].close()
        if self.proc is not None and self.proc.returncode is None:
            self.proc.terminate()
            try:
                await asyncio.wait_for(self.proc.wait(), 5.0)
            except TimeoutError:
                self.proc.kill()
                await self.proc.wait()
        self._log.close()


@dataclass(frozen=True)
class Emulator:
    """The embedded emulator, started: the process (or in-process bridge) and its vehicles' URLs."""

    process: Any
    urls: tuple[str, ...]

    def watch(self, session: FlightSession) -> None:
        """A session ``check``: an emulator process that exited fails the flight (its safe stop
        then gets no answer, and ends on its deadline)."""
        status = self.process.exited if isinstance(self.process, EmulatorProcess) else None
        if status is not None and session.runner.outcome is None:
            session.recorder.event("emulator_exited", session.clock.now_s(), returncode=status)
            session.runner.interrupt(Outcome.FAILED, f"the emulator exited (status {status}; see emulator.log)")


async def start_emulator(stack: AsyncExitStack, mission: Mission, options: FlyOptions, folder: Path) -> Emulator:
    """The embedded emulator, started (``stack`` stops it), with the URLs to reach its vehicles:
    in its own process when the mission came from a file, else in this one."""
    import sitl_bridge

    personality = options.personality or mission.autopilot.personality
    process: Any
    if options.mission_path is not None:
        plan = sitl_bridge.PortPlan(offset=options.port_offset)
        moved = plan.for_count(len(mission.vehicles), personality)  # past 10 PX4 vehicles
        gcs = () if moved == plan else ("--px4-gcs-port", str(moved.px4_gcs_remote + options.port_offset))
        process = EmulatorProcess(
            options.mission_path,
            personality,
            options.speedup,
            options.seed,
            options.port_offset,
            (*gcs, *options.emulator_args),
            folder / "emulator.log",
            lockstep=True,
        )
    else:
        process = sitl_bridge.bridge_for_mission(
            mission, personality, options.speedup, options.port_offset, options.seed
        )
    await process.start()
    stack.push_async_callback(process.stop)
    return Emulator(process, sitl_bridge.emulator_urls(personality, len(mission.vehicles), options.port_offset))


async def clock_and_driver(
    loop: asyncio.AbstractEventLoop, mission: Mission, options: FlyOptions, emulator: Emulator | None, count: int
) -> tuple[MissionClock | GrantedClock, Driver]:
    """How mission time runs and when the runner is stepped: in lock step with an emulator child
    or, with ``options.lockstep``, with a ``sitl-bridge --lockstep`` started apart (issue 14:
    virtual time, granted a control period at a time), else real time, stepping at least every
    half control period. ``count``: the vehicles flown (emulator indices 0..count-1)."""
    time_link = getattr(emulator.process, "time_link", None) if emulator is not None else None
    if time_link is None and emulator is None and options.lockstep:
        from sitl_bridge import lockstep_port
        from swarmgcs.runtime.lockstep import connect_time_server

        time_link = await connect_time_server(lockstep_port(options.port_offset))
    if time_link is not None:
        from swarmgcs.runtime.lockstep import LockstepDriver

        lockstep = LockstepDriver(time_link, [(i, 0) for i in range(count)], mission.dt_s, options.speedup)
        return lockstep.clock, lockstep
    clock = MissionClock(loop, options.speedup)
    return clock, RealTimeDriver(clock.wall_s(mission.dt_s) / 2.0)


async def fly(mission: Mission, options: FlyOptions) -> FlyResult:
    """Fly ``mission`` over MAVLink; returns how it ended. Every exit path runs the runner's
    safe shutdown first (:class:`~swarmgcs.runtime.session.FlightSession`), so no vehicle is
    left airborne and uncommanded."""
    from swarmgcs.runtime.recorder import RunRecorder

    world = mission.build_world(options.seed)
    plan = resolve_links(mission, options)
    urls = None if plan is None else plan.urls
    if urls is not None and not math.isfinite(options.speedup) and not options.lockstep:
        raise UsageError("--speedup max: only in lock step with an emulator (real autopilots fly in real time)")
    if options.lockstep and urls is None:
        raise UsageError("--lockstep: for --connect URLs of a sitl-bridge --lockstep (the embedded one always is)")
    if options.lockstep and plan is not None and len(plan.urls) < len(plan.ports):
        raise UsageError("--lockstep: one --connect URL per vehicle (a shared link is not lock-stepped)")
    check_urls((urls or ()) + options.forwards)
    zcfg = zenoh_config_for(mission, options.zenoh_listen, options.zenoh_connect) if options.bus else None
    folder = options.out or Path("runs") / time.strftime(f"%Y%m%d-%H%M%S-{mission.name}")
    ids = [v.id for v in mission.vehicles]
    async with AsyncExitStack() as stack:  # unwound in reverse: emulator, bus, recorder
        recorder = stack.enter_context(RunRecorder(folder, ids))  # first: a bad folder fails before anything starts
        bus = open_state_publisher(mission, zcfg) if zcfg is not None else None
        if bus is not None:
            stack.callback(bus.close)
        emulator = await start_emulator(stack, mission, options, folder) if urls is None else None
        urls = emulator.urls if emulator is not None else urls or ()
        clock, driver = await clock_and_driver(asyncio.get_running_loop(), mission, options, emulator, len(urls))
        stall_budget_s = 0.0 if isinstance(clock, GrantedClock) else STALL_BUDGET_WALL_S * options.speedup
        plan = plan or LinkPlan.one_per_vehicle(urls)
        runner = FlightRunner(
            mission, world, plan, recorder.event, stall_budget_s=stall_budget_s, signing=options.signing
        )
        seed = mission.seed if options.seed is None else options.seed
        recorder.event(
            "start",
            0.0,
            urls=list(urls),
            sysids=list(plan.sysids),
            forwards=list(options.forwards),
            speedup=options.speedup,
            emulator=emulator is not None,
            seed=seed,
        )
        if bus is not None:
            recorder.event("bus", 0.0, swarm=mission.bus.swarm, **bus_endpoints(zcfg))
            runner.tick_observer = bus.observer(runner)
        session = FlightSession(
            runner,
            clock,
            recorder,
            [Link(url, _tlog_of(plan, p, ids)) for p, url in enumerate(urls)],
            quiet=options.quiet,
            after_step=None if bus is None else bus.publish_pending,
            check=None if emulator is None else emulator.watch,
            forwards=options.forwards,
            forward_commands=options.forward_commands,
        )
        outcome = await session.run(driver)
    metrics = _report(runner, world, folder, clock.wall_elapsed_s(), session.stats)
    return FlyResult(outcome, runner.error, metrics, folder)


def _tlog_of(plan: LinkPlan, port: int, ids: list[int]) -> int | None:
    """The vehicle id of a port one vehicle has to itself, None for a shared one."""
    here = plan.candidates(port)
    return ids[here[0]] if len(here) == 1 else None


def _report(runner: FlightRunner, world: World, folder: Path, wall_s: float, stats: LoopStats) -> dict[str, Any] | None:
    """The sim contract's metrics computed from telemetry, with the trajectory and the plots."""
    tr = runner.trajectory
    if tr is None or tr.length < 2:
        return None
    import numpy as np

    from swarmgcs.sim.metrics import flight_metrics
    from swarmgcs.sim.plots import write_plots

    view = tr.view()
    metrics = flight_metrics(view, world, runner.reached_goal, runner.formation_time_s + runner.mission.dt_s, wall_s)
    metrics["control_ticks"] = runner.ticks
    if runner.mission.safety.enabled:
        metrics["safety"] = runner.safety.metrics()
    metrics["control_tick_misses"] = runner.tick_misses
    metrics["control_ticks_skipped"] = runner.ticks_skipped
    for key, values in (("telemetry_to_setpoint_ms", stats.latencies_ms), ("stale_input_age_ms", stats.stale_input_ms)):
        if values:
            p50, p99 = np.percentile(values, [50, 99])
            metrics[key] = {"p50": float(p50), "p99": float(p99), "max": float(max(values)), "count": len(values)}
    metrics.update(stats.loop_metrics())
    if runner.signing is not None:
        metrics["signing"] = runner.signing_counts()
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    view.save(folder)
    write_plots(view, world, folder)
    return metrics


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
