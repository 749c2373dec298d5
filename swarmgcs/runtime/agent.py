"""``swarmgcs agent``: one vehicle's controller alone, as on a companion computer (issue 6 part 4).

The asyncio layer around :class:`~swarmgcs.flight.agent.AgentRunner`: one MAVLink transport (its
own vehicle), one Zenoh session (everyone else), a timer; Ctrl+C / SIGTERM / a fatal error turn
into the runner's safe shutdown for its vehicle. It moves bytes and runs timers only, like
:func:`swarmgcs.runtime.app.fly`, whose loop it follows (kept separate so the two can evolve
without merge conflicts; to be folded together).

The mission clock is the vehicle's own clock (LOCAL_POSITION_NED.time_boot_ms), carried forward
at the speedup: every agent of a swarm flown by one emulator then shares it, which the bus needs
(a sample's age is mission time now minus the sample's mission time).
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmgcs.errors import SwarmgcsError, UsageError
from swarmgcs.flight.outcome import Outcome
from swarmgcs.mission.schema import Mission
from swarmgcs.runtime.app import (
    _STALL_BUDGET_WALL_S,
    FlyResult,
    MissionClock,
    drive,
    emulator_urls,
    install_signals,
    remove_signals,
    zenoh_config_for,
)

#: Wall seconds to wait for the vehicle's clock before the mission starts anyway on this
#: process's clock (a vehicle that streams no LOCAL_POSITION_NED before it is asked).
_CLOCK_WAIT_WALL_S = 5.0


@dataclass(frozen=True)
class AgentOptions:
    vehicle_id: int
    url: str | None = None  #: this vehicle's MAVLink URL; None: the mission's, else the emulator's port
    speedup: float = 1.0
    personality: str | None = None  #: which emulator ports to use when no URL is given
    seed: int | None = None
    out: Path | None = None
    quiet: bool = False
    port_offset: int = 0
    zenoh_listen: tuple[str, ...] | None = None
    zenoh_connect: tuple[str, ...] | None = None
    lockstep: bool = False  #: grant the emulator's time for this vehicle (its --lockstep; issue 14)


class VehicleClock(MissionClock):
    """Mission seconds on the vehicle's clock: at the first LOCAL_POSITION_NED the clock is set to
    the vehicle's time_boot, then runs at wall × speedup (and, above speedup 1, never more than
    ``LEAD_S`` ahead of the vehicle, as :class:`MissionClock`)."""

    def __init__(self, loop: asyncio.AbstractEventLoop, speedup: float) -> None:
        super().__init__(loop, speedup)
        self.aligned = False

    def observe(self, vehicle: int, time_boot_s: float) -> None:
        if not self.aligned:
            self.aligned = True
            self._t0 = self._loop.time() - time_boot_s / self.speedup
            self._offsets[vehicle] = 0.0
            self._last = min(self._last, time_boot_s)
        super().observe(vehicle, time_boot_s)


def agent_url(mission: Mission, options: AgentOptions, k: int) -> str:
    if options.url:
        return options.url
    mine = mission.vehicles[k].url
    if mine:
        return mine
    personality = options.personality or mission.autopilot.personality
    return emulator_urls(personality, len(mission.vehicles), options.port_offset)[k]


async def agent(mission: Mission, options: AgentOptions) -> FlyResult:
    """Fly vehicle ``options.vehicle_id`` of ``mission``; the others come from the bus."""
    from swarmgcs.bus.zenoh_bus import ZenohBus, open_session
    from swarmgcs.flight.agent import AgentRunner
    from swarmgcs.runtime.liveview import LiveView
    from swarmgcs.runtime.recorder import RunRecorder
    from swarmgcs.runtime.transport import open_transport, parse_url

    loop = asyncio.get_running_loop()
    ids = [v.id for v in mission.vehicles]
    vid = options.vehicle_id
    if vid not in ids:
        raise UsageError(f"--id: vehicle {vid} is not in the mission (ids {', '.join(map(str, ids))})")
    k = ids.index(vid)
    url = agent_url(mission, options, k)
    try:
        parse_url(url)
    except SwarmgcsError as exc:
        raise UsageError(str(exc)) from None
    zcfg = zenoh_config_for(mission, options.zenoh_listen, options.zenoh_connect)
    world = mission.build_world(options.seed)
    folder = options.out or Path("runs") / time.strftime(f"%Y%m%d-%H%M%S-{mission.name}-uav{vid}")
    recorder = RunRecorder(folder, [vid])
    try:
        session = open_session(zcfg)
    except BaseException:
        recorder.close()
        raise
    lockstep = None  # issue 14: virtual time, granted for this vehicle to the emulator with --lockstep
    if options.lockstep:
        from sitl_bridge.config import PortPlan
        from swarmgcs.runtime.lockstep import Lockstep, connect_time_server

        try:
            link = await connect_time_server(PortPlan(offset=options.port_offset).lockstep_port())
        except BaseException:
            session.close()
            recorder.close()
            raise
        lockstep = Lockstep(link, [(k, 0)], mission.dt_s, options.speedup)
    clock: Any = lockstep.clock if lockstep is not None else VehicleClock(loop, options.speedup)
    bus = ZenohBus(session, mission.bus.swarm, vid, ids, clock.now_s, mission.bus.stale_s)
    stall_budget_s = 0.0 if lockstep is not None else _STALL_BUDGET_WALL_S * options.speedup
    runner = AgentRunner(mission, world, url, vid, bus, recorder.event, stall_budget_s=stall_budget_s)
    recorder.event(
        "start",
        0.0,
        url=url,
        vehicle=vid,
        speedup=options.speedup,
        agent=True,
        seed=mission.seed if options.seed is None else options.seed,
    )
    recorder.event(
        "bus", 0.0, swarm=mission.bus.swarm, listen=list(zcfg.listen_endpoints), connect=list(zcfg.connect_endpoints)
    )
    from swarmgcs.bus.codec import DecodeError, command_key, decode_command, swarm_id

    sid = swarm_id(mission.bus.swarm)

    def on_command(data: bytes) -> None:  # in the event loop (handed over from Zenoh's thread)
        try:
            c = decode_command(data, sid)
        except DecodeError as exc:
            recorder.event("command_dropped", clock.now_s(), reason=exc.reason)
            return
        if c.addresses(vid):
            recorder.event("command", clock.now_s(), command=c.command, seq=c.seq)
            runner.interrupt(Outcome.TERMINATED, "safe stop commanded on the bus")

    def on_command_sample(sample: Any) -> None:  # on a Zenoh thread: copy and hand over, nothing else
        try:
            loop.call_soon_threadsafe(on_command, sample.payload.to_bytes())
        except RuntimeError:  # the loop has closed
            pass

    command_sub = session.declare_subscriber(command_key(mission.bus.swarm), on_command_sample)
    datagram = parse_url(url).kind in ("udpin", "udpout")
    transport: Any = None
    t_start = loop.time()

    def flush() -> None:
        now_unix = time.time()
        for _, data in runner.take_outgoing():
            if transport is not None:
                transport.send(data)
            recorder.record_mavlink(vid, data, now_unix)

    pending = {"scheduled": False}

    def pump() -> None:
        pending["scheduled"] = False
        if runner.done or (not clock.aligned and loop.time() - t_start < _CLOCK_WAIT_WALL_S):
            return
        try:
            runner.step(clock.now_s())
            flush()
        except Exception as exc:  # a bug or an I/O failure: still bring the vehicle down
            recorder.event("fatal", clock.now_s(), error=repr(exc))
            runner.interrupt(Outcome.FAILED, f"internal error {exc!r}")

    def on_bytes(data: bytes) -> None:
        msgs = runner.receive(0, data, clock.now_s(), datagram)
        boot = runner.links[0].telemetry.time_boot_s
        if boot is not None:
            clock.observe(0, boot)
        now_unix = time.time()
        for msg in msgs:
            recorder.record_mavlink(vid, bytes(msg.get_msgbuf()), now_unix)
        if msgs and not pending["scheduled"] and lockstep is None:
            pending["scheduled"] = True
            loop.call_soon(pump)

    installed = install_signals(loop, runner, recorder, clock)

    view = LiveView(enabled=not options.quiet)
    view.start()
    gc.collect()
    gc.freeze()
    period_s = clock.wall_s(mission.dt_s) / 2.0

    async def start() -> None:
        nonlocal transport
        transport = await open_transport(url, on_bytes if lockstep is None else lockstep.tap(0, on_bytes, datagram))
        transports[0] = transport

    transports: list[Any] = [None]
    try:
        if lockstep is not None:
            await lockstep.drive(runner, pump, view, recorder, transports, start)
        else:
            await drive(runner, pump, view, recorder, clock, period_s, start)
    finally:
        view.stop()
        remove_signals(loop, installed)
        if transport is not None:
            await transport.close()
        command_sub.undeclare()
        bus.close()
        session.close()
        outcome = runner.outcome or Outcome.FAILED
        recorder.event(
            "end",
            clock.now_s(),
            outcome=outcome.name,
            error=runner.error,
            elections=runner.elections,
            bus_drops=dataclasses.asdict(bus.drops),
        )
        recorder.close()
    metrics = _report(runner, world, folder, clock.wall_elapsed_s())
    return FlyResult(outcome, runner.error, metrics, folder)


def _report(runner: Any, world: Any, folder: Path, wall_s: float) -> dict[str, Any] | None:
    """The flight metrics of this agent's view of the swarm, with its own formation error."""
    tr = runner.trajectory
    if tr is None or tr.length < 2:
        return None
    from swarmgcs.flight.agent import own_formation_errors
    from swarmgcs.sim.metrics import flight_metrics

    view = tr.view()
    metrics = flight_metrics(view, world, runner.reached_goal, runner.formation_time_s + runner.full.dt_s, wall_s)
    own = own_formation_errors(view, runner.k, world)
    metrics["vehicle_id"] = runner.vehicle_id
    metrics["own_formation_error_p50_m"] = float(np.percentile(own, 50)) if own.size else None
    metrics["own_formation_error_p90_m"] = float(np.percentile(own, 90)) if own.size else None
    metrics["elections"] = [[t, v] for t, v in runner.elections]
    metrics["control_ticks"] = runner.ticks
    metrics["control_tick_misses"] = runner.tick_misses
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    view.save(folder)
    return metrics


def run_agent(mission: Mission, options: AgentOptions) -> FlyResult:
    return asyncio.run(agent(mission, options))
