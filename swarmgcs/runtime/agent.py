"""``swarmgcs agent``: one vehicle's controller alone, as on a companion computer (issue 6 part 4).

The asyncio layer around :class:`~swarmgcs.flight.agent.AgentRunner`: one MAVLink transport (its
own vehicle), one Zenoh session (everyone else), a timer; Ctrl+C / SIGTERM / a fatal error turn
into the runner's safe shutdown for its vehicle. Like :func:`swarmgcs.runtime.app.fly` it is a
configuration of :class:`~swarmgcs.runtime.session.FlightSession`, which moves the bytes, runs
the timers and owns the stop path.

The mission clock is the vehicle's own clock (LOCAL_POSITION_NED.time_boot_ms), carried forward
at the speedup: every agent of a swarm flown by one emulator then shares it, which the bus needs
(a sample's age is mission time now minus the sample's mission time).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import time
from contextlib import AsyncExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmgcs.errors import UsageError
from swarmgcs.flight.outcome import Outcome
from swarmgcs.mavlink.signing import SigningConfig
from swarmgcs.mission.schema import Mission
from swarmgcs.runtime.app import FlyResult, MissionClock
from swarmgcs.runtime.lockstep import GrantedClock
from swarmgcs.runtime.session import (
    STALL_BUDGET_WALL_S,
    Driver,
    FlightSession,
    Link,
    RealTimeDriver,
    bus_endpoints,
    check_urls,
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
    signing: SigningConfig | None = None  #: MAVLink 2 signing (``--signing-key``; issue 15)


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
    from sitl_bridge import emulator_urls  # the emulator's ports, as for real SITL

    personality = options.personality or mission.autopilot.personality
    return emulator_urls(personality, len(mission.vehicles), options.port_offset)[k]


async def agent_clock_and_driver(
    loop: asyncio.AbstractEventLoop, mission: Mission, options: AgentOptions, k: int
) -> tuple[VehicleClock | GrantedClock, Driver]:
    """The vehicle's clock on a real-time timer, or with ``lockstep`` the emulator's virtual time,
    granted for vehicle index ``k`` over its time server (issue 14)."""
    if options.lockstep:
        from sitl_bridge import lockstep_port
        from swarmgcs.runtime.lockstep import LockstepDriver, connect_time_server

        link = await connect_time_server(lockstep_port(options.port_offset))
        lockstep = LockstepDriver(link, [(k, 0)], mission.dt_s, options.speedup)
        return lockstep.clock, lockstep
    clock = VehicleClock(loop, options.speedup)
    return clock, RealTimeDriver(clock.wall_s(mission.dt_s) / 2.0)


async def agent(mission: Mission, options: AgentOptions) -> FlyResult:
    """Fly vehicle ``options.vehicle_id`` of ``mission``; the others come from the bus."""
    from swarmgcs.bus.zenoh_bus import ZenohBus, open_session
    from swarmgcs.flight.agent import AgentRunner
    from swarmgcs.runtime.recorder import RunRecorder

    loop = asyncio.get_running_loop()
    ids = [v.id for v in mission.vehicles]
    vid = options.vehicle_id
    if vid not in ids:
        raise UsageError(f"--id: vehicle {vid} is not in the mission (ids {', '.join(map(str, ids))})")
    url = agent_url(mission, options, ids.index(vid))
    check_urls([url])
    zcfg = zenoh_config_for(mission, options.zenoh_listen, options.zenoh_connect)
    world = mission.build_world(options.seed)
    folder = options.out or Path("runs") / time.strftime(f"%Y%m%d-%H%M%S-{mission.name}-uav{vid}")
    async with AsyncExitStack() as stack:  # unwound in reverse: commands, bus, Zenoh, recorder
        recorder = stack.enter_context(RunRecorder(folder, [vid]))
        zsession = open_session(zcfg)
        stack.callback(zsession.close)
        clock, driver = await agent_clock_and_driver(loop, mission, options, ids.index(vid))
        bus = ZenohBus(zsession, mission.bus.swarm, vid, ids, clock.now_s, mission.bus.stale_s)
        stack.callback(bus.close)
        stall_budget_s = 0.0 if options.lockstep else STALL_BUDGET_WALL_S * options.speedup  # virtual: no stalls
        runner = AgentRunner(
            mission, world, url, vid, bus, recorder.event, stall_budget_s=stall_budget_s, signing=options.signing
        )
        seed = mission.seed if options.seed is None else options.seed
        recorder.event("start", 0.0, url=url, vehicle=vid, speedup=options.speedup, agent=True, seed=seed)
        recorder.event("bus", 0.0, swarm=mission.bus.swarm, **bus_endpoints(zcfg))
        stack.callback(listen_for_commands(loop, zsession, mission, runner, recorder, clock).undeclare)
        t_start = loop.time()
        session = FlightSession(
            runner,
            clock,
            recorder,
            [Link(url, vid)],
            quiet=options.quiet,
            ready=lambda: clock.aligned or loop.time() - t_start >= _CLOCK_WAIT_WALL_S,
            end_fields=lambda: {"elections": runner.elections, "bus_drops": dataclasses.asdict(bus.drops)},
        )
        outcome = await session.run(driver)
    metrics = _report(runner, world, folder, clock.wall_elapsed_s())
    return FlyResult(outcome, runner.error, metrics, folder)


def listen_for_commands(
    loop: asyncio.AbstractEventLoop, zsession: Any, mission: Mission, runner: Any, recorder: Any, clock: Any
) -> Any:
    """Subscribe to the swarm's command topic: a safe stop addressed to this vehicle (the
    monitor's Ctrl+C) interrupts the runner, as SIGTERM would. Returns the subscriber."""
    from swarmgcs.bus.codec import DecodeError, command_key, decode_command, swarm_id

    sid = swarm_id(mission.bus.swarm)
    vid = runner.vehicle_id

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

    return zsession.declare_subscriber(command_key(mission.bus.swarm), on_command_sample)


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
    if runner.full.safety.enabled:
        metrics["safety"] = runner.safety.metrics()
    metrics["own_formation_error_p50_m"] = float(np.percentile(own, 50)) if own.size else None
    metrics["own_formation_error_p90_m"] = float(np.percentile(own, 90)) if own.size else None
    metrics["elections"] = [[t, v] for t, v in runner.elections]
    metrics["control_ticks"] = runner.ticks
    metrics["control_tick_misses"] = runner.tick_misses
    if runner.signing is not None:
        metrics["signing"] = runner.signing_counts()
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    view.save(folder)
    return metrics


def run_agent(mission: Mission, options: AgentOptions) -> FlyResult:
    return asyncio.run(agent(mission, options))
