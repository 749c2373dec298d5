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
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmgcs.mission.schema import Mission
from swarmgcs.runtime.app import zenoh_config_for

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


async def monitor(mission: Mission, options: MonitorOptions) -> int:
    """Watch the swarm on the bus; Ctrl+C (130) / SIGTERM (143) command the safe stop."""
    from swarmgcs.bus.codec import (
        COMMAND_SAFE_STOP,
        Command,
        DecodeError,
        command_key,
        decode_state,
        encode_command,
        state_key_all,
        swarm_id,
    )
    from swarmgcs.bus.zenoh_bus import open_session

    loop = asyncio.get_running_loop()
    zcfg = zenoh_config_for(mission, options.zenoh_listen, options.zenoh_connect)
    ids = [v.id for v in mission.vehicles]
    sid = swarm_id(mission.bus.swarm)
    folder = options.out or Path("runs") / time.strftime(f"%Y%m%d-%H%M%S-{mission.name}-monitor")
    folder.mkdir(parents=True, exist_ok=True)
    log = open(folder / "monitor.jsonl", "x", buffering=1)
    session = open_session(zcfg)
    latest: dict[int, tuple[Any, float, int]] = {}
    drops = {"malformed": 0, "unknown_version": 0, "foreign_swarm": 0}

    def on_state(data: bytes, arrival: float) -> None:  # in the event loop
        try:
            s = decode_state(data, sid)
        except DecodeError as exc:
            drops[exc.reason] = drops.get(exc.reason, 0) + 1
            return
        prev = latest.get(s.vehicle_id)
        if prev is None or s.seq > prev[0].seq or s.t_s > prev[0].t_s + 1.0:  # newer, or a restart
            latest[s.vehicle_id] = (s, arrival, (prev[2] if prev else 0) + 1)

    def on_sample(sample: Any) -> None:  # on a Zenoh thread: copy, hand over
        data = sample.payload.to_bytes()
        try:
            loop.call_soon_threadsafe(lambda: on_state(data, loop.time()))
        except RuntimeError:
            pass

    stop = asyncio.Event()
    why = {"status": 0}

    def on_signal(status: int) -> None:
        why["status"] = status
        stop.set()

    installed = []
    for sig, status in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        try:
            loop.add_signal_handler(sig, on_signal, status)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):
            pass

    def write(kind: str, **fields: Any) -> None:
        log.write(json.dumps({"kind": kind, "wall_s": round(time.time(), 3), **fields}) + "\n")

    def snapshot(kind: str = "status") -> None:
        now = loop.time()
        write(
            kind,
            vehicles={
                str(v): {
                    "p_m": list(s.p_m),
                    "v_mps": list(s.v_mps),
                    "leader": s.leader,
                    "t_s": s.t_s,
                    "age_wall_s": round(now - a, 3),
                    "samples": n,
                }
                for v, (s, a, n) in sorted(latest.items())
            },
            drops=drops,
        )
        if not options.quiet:
            print(status_line(mission.name, latest, now, ids), flush=True)

    sub = session.declare_subscriber(state_key_all(mission.bus.swarm), on_sample)
    pub = session.declare_publisher(command_key(mission.bus.swarm))
    write("start", swarm=mission.bus.swarm, listen=list(zcfg.listen_endpoints), connect=list(zcfg.connect_endpoints))
    try:
        while not stop.is_set():
            try:
                await asyncio.wait_for(stop.wait(), _STATUS_PERIOD_S)
            except TimeoutError:
                pass
            snapshot()
            now = loop.time()
            if latest and all(now - a >= _GONE_S for _, a, _ in latest.values()):
                write("end", reason="every vehicle silent")
                return 0
        # The safe stop: every agent brings its vehicle down over its own link.
        for seq in range(_STOP_REPEATS):
            pub.put(encode_command(sid, Command(seq, time.time(), COMMAND_SAFE_STOP, 0)))
            await asyncio.sleep(0.1)
        write("stop", target=0)
        if not options.quiet:
            print(f"{mission.name}: safe stop commanded on the bus to every vehicle", flush=True)
        deadline = loop.time() + _STOP_WATCH_S
        while loop.time() < deadline:
            await asyncio.sleep(_STATUS_PERIOD_S)
            snapshot()
            if all(loop.time() - a >= 2.0 for _, a, _ in latest.values()):
                break
        write("end", reason="stopped")
        return why["status"]
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)
        sub.undeclare()
        pub.undeclare()
        session.close()
        log.close()


def run_monitor(mission: Mission, options: MonitorOptions) -> int:
    try:
        return asyncio.run(monitor(mission, options))
    except KeyboardInterrupt:  # before the handlers were installed
        print("swarmgcs: interrupted", file=sys.stderr)
        return 130
