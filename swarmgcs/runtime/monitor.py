"""``swarmgcs fly --monitor``: supervise a swarm of agents without controlling it (issue 6 part 4).

The monitor joins the bus (its own Zenoh session), shows every vehicle from its state samples
(one status line a second, and ``monitor.jsonl`` in the run folder), and on Ctrl+C / SIGTERM
publishes the safe-stop command on ``swarmgcs/<swarm>/command``: every agent then runs its own
shutdown (the autopilot's stop, then land) over its own MAVLink link. It then watches until the
vehicles' samples stop (each agent ends after its shutdown) before it exits.

It needs no MAVLink link: in distributed mode the agents hold them (next to the autopilots).
Zenoh callbacks only copy the payload and hand it to the event loop thread-safely.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from swarmgcs.flight.outcome import Outcome
from swarmgcs.mission.schema import Mission
from swarmgcs.runtime.session import bus_endpoints, signal_handlers, zenoh_config_for

#: Wall seconds between status lines.
_STATUS_PERIOD_S = 1.0
#: After the stop, wall seconds to wait for the agents' samples to stop (their shutdown: hold,
#: land acknowledged, the landing confirmed, at most ~10 s of mission time).
_STOP_WATCH_S = 30.0
#: A vehicle silent this long (wall s) is shown as gone; with every vehicle gone this long after
#: it was heard, the mission is over and the monitor exits by itself.
_GONE_S = 5.0
#: The stop is published this many times, 0.1 s apart (agents act on the first; repeats cover a
#: session that was still connecting).
_STOP_REPEATS = 5


@dataclass(frozen=True)
class MonitorOptions:
    zenoh_listen: tuple[str, ...] | None = None
    zenoh_connect: tuple[str, ...] | None = None
    out: Path | None = None
    quiet: bool = False


def status_line(mission_name: str, latest: dict[int, tuple[Any, float, int]], now_wall: float, ids: list[int]) -> str:
    """One line: per vehicle leader flag, position, speed, sample age (wall ms), or ``--``."""
    parts = [
        f"{mission_name}: {sum(1 for i in ids if i in latest and now_wall - latest[i][1] < _GONE_S)}/{len(ids)} heard"
    ]
    for vid in ids:
        if vid not in latest:
            parts.append(f"uav{vid} --")
            continue
        s, arrival, _n = latest[vid]
        speed = sum(x * x for x in s.v_mps) ** 0.5
        age_ms = (now_wall - arrival) * 1e3
        gone = " GONE" if now_wall - arrival >= _GONE_S else ""
        parts.append(
            f"uav{vid}{' L' if s.leader else ''} ({s.p_m[0]:.1f},{s.p_m[1]:.1f},{s.p_m[2]:.1f}) "
            f"{speed:.1f} m/s {age_ms:.0f} ms{gone}"
        )
    return " | ".join(parts)


class SwarmView:
    """What the monitor knows: the newest state sample per vehicle (with its arrival, wall s, and
    how many were heard) and the samples dropped; it writes ``monitor.jsonl`` and the status lines."""

    def __init__(self, mission: Mission, log: TextIO, quiet: bool, loop: asyncio.AbstractEventLoop) -> None:
        from swarmgcs.bus.codec import swarm_id

        self.mission = mission
        self.ids = [v.id for v in mission.vehicles]
        self.sid = swarm_id(mission.bus.swarm)
        self.log = log
        self.quiet = quiet
        self.loop = loop
        self.latest: dict[int, tuple[Any, float, int]] = {}
        self.drops = {"malformed": 0, "unknown_version": 0, "foreign_swarm": 0}

    def on_state(self, data: bytes, arrival: float) -> None:  # in the event loop
        from swarmgcs.bus.codec import DecodeError, decode_state

        try:
            s = decode_state(data, self.sid)
        except DecodeError as exc:
            self.drops[exc.reason] = self.drops.get(exc.reason, 0) + 1
            return
        prev = self.latest.get(s.vehicle_id)
        if prev is None or s.seq > prev[0].seq or s.t_s > prev[0].t_s + 1.0:  # newer, or a restart
            self.latest[s.vehicle_id] = (s, arrival, (prev[2] if prev else 0) + 1)

    def on_sample(self, sample: Any) -> None:  # on a Zenoh thread: copy, hand over
        data = sample.payload.to_bytes()
        try:
            self.loop.call_soon_threadsafe(lambda: self.on_state(data, self.loop.time()))
        except RuntimeError:
            pass

    def silent_for(self, wall_s: float) -> bool:
        """Every vehicle heard is silent for ``wall_s`` (True when none was heard)."""
        now = self.loop.time()
        return all(now - a >= wall_s for _, a, _ in self.latest.values())

    def write(self, kind: str, **fields: Any) -> None:
        self.log.write(json.dumps({"kind": kind, "wall_s": round(time.time(), 3), **fields}) + "\n")

    def snapshot(self, kind: str = "status") -> None:
        now = self.loop.time()
        vehicles = {
            str(v): {
                "p_m": list(s.p_m),
                "v_mps": list(s.v_mps),
                "leader": s.leader,
                "t_s": s.t_s,
                "age_wall_s": round(now - a, 3),
                "samples": n,
            }
            for v, (s, a, n) in sorted(self.latest.items())
        }
        self.write(kind, vehicles=vehicles, drops=self.drops)
        if not self.quiet:
            print(status_line(self.mission.name, self.latest, now, self.ids), flush=True)


async def monitor(mission: Mission, options: MonitorOptions) -> int:
    """Watch the swarm on the bus; Ctrl+C (130) / SIGTERM (143) command the safe stop."""
    from swarmgcs.bus.codec import command_key, state_key_all
    from swarmgcs.bus.zenoh_bus import open_session

    loop = asyncio.get_running_loop()
    zcfg = zenoh_config_for(mission, options.zenoh_listen, options.zenoh_connect)
    folder = options.out or Path("runs") / time.strftime(f"%Y%m%d-%H%M%S-{mission.name}-monitor")
    folder.mkdir(parents=True, exist_ok=True)
    stop = asyncio.Event()
    why = {"status": 0}

    def on_signal(outcome: Outcome) -> None:
        why["status"] = outcome.value
        stop.set()

    with ExitStack() as stack:  # unwound in reverse: publisher, subscriber, signals, Zenoh, log
        log = stack.enter_context(open(folder / "monitor.jsonl", "x", buffering=1))
        zsession = open_session(zcfg)
        stack.callback(zsession.close)
        view = SwarmView(mission, log, options.quiet, loop)
        stack.enter_context(signal_handlers(loop, on_signal))
        stack.callback(zsession.declare_subscriber(state_key_all(mission.bus.swarm), view.on_sample).undeclare)
        pub = zsession.declare_publisher(command_key(mission.bus.swarm))
        stack.callback(pub.undeclare)
        view.write("start", swarm=mission.bus.swarm, **bus_endpoints(zcfg))
        if not await _watch(view, stop):
            view.write("end", reason="every vehicle silent")
            return 0
        await _command_safe_stop(view, pub)
        view.write("end", reason="stopped")
        return why["status"]


async def _watch(view: SwarmView, stop: asyncio.Event) -> bool:
    """Status every second until ``stop`` (True) or every vehicle heard went silent (False)."""
    while not stop.is_set():
        try:
            await asyncio.wait_for(stop.wait(), _STATUS_PERIOD_S)
        except TimeoutError:
            pass
        view.snapshot()
        if view.latest and view.silent_for(_GONE_S):
            return False
    return True


async def _command_safe_stop(view: SwarmView, pub: Any) -> None:
    """The safe stop: every agent brings its vehicle down over its own link; then watch until
    their samples stop (each agent ends after its shutdown)."""
    from swarmgcs.bus.codec import COMMAND_SAFE_STOP, Command, encode_command

    for seq in range(_STOP_REPEATS):
        pub.put(encode_command(view.sid, Command(seq, time.time(), COMMAND_SAFE_STOP, 0)))
        await asyncio.sleep(0.1)
    view.write("stop", target=0)
    if not view.quiet:
        print(f"{view.mission.name}: safe stop commanded on the bus to every vehicle", flush=True)
    deadline = view.loop.time() + _STOP_WATCH_S
    while view.loop.time() < deadline:
        await asyncio.sleep(_STATUS_PERIOD_S)
        view.snapshot()
        if view.silent_for(2.0):
            break


def run_monitor(mission: Mission, options: MonitorOptions) -> int:
    try:
        return asyncio.run(monitor(mission, options))
    except KeyboardInterrupt:  # before the handlers were installed
        print("swarmgcs: interrupted", file=sys.stderr)
        return 130
