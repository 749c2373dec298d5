#!/usr/bin/env python3
"""How many emulated vehicles one process holds at speedup 1 with 50 Hz position telemetry.

For each vehicle count N the bridge (PX4 personality: real UDP sockets on loopback, LOCAL_
POSITION_NED and GLOBAL_POSITION_INT at 50 Hz on the offboard link, the GCS link's streams
too) runs for ``--seconds`` of wall time, pinned to one core; a sink process on another core
drains every port so sends are real. N "holds" if simulated time kept up: the wall time the
clock had to give up (``slip_wall_s``) plus its final lag stays under 1 % of the run. The
answer is the largest N that holds; ``--repeat`` runs the search several times and reports
the median. Because a shared host's other load also makes the clock slip, the tool also
reports the CPU the bridge used per wall second (``cpu_fraction``, 1.0 = one whole core) and
the vehicle count at which that would reach ``CPU_BUDGET`` of a core by a linear fit: the
capacity of one dedicated core, independent of what else the machine is doing.

    python3 tools/bench_bridge.py                 # search 25..400
    python3 tools/bench_bridge.py --counts 100 150 --seconds 10
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import select
import socket
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from sitl_bridge.bridge import Bridge  # noqa: E402
from sitl_bridge.config import BridgeConfig, PortPlan  # noqa: E402

#: Allowed fraction of the run the clock may fall behind and still "hold" (reason: 1 % is
#: below what a client at 50 Hz could notice as jitter, above timer noise on a shared host).
HOLD_FRACTION = 0.01
#: Core fraction counted as "full" for the CPU-based estimate (reason: keep 10 % headroom for
#: the kernel's UDP work and timer jitter).
CPU_BUDGET = 0.9


def sink(ports: list[int], seconds: float) -> None:
    """Bind every port and discard what arrives (run in a child process)."""
    socks = []
    for p in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", p))
        s.setblocking(False)
        socks.append(s)
    n = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        r, _, _ = select.select(socks, [], [], 0.1)
        for s in r:
            try:
                while True:
                    s.recv(65536)
                    n += 1
            except BlockingIOError:
                pass
    try:
        print(json.dumps({"datagrams": n}))
    except BrokenPipeError:
        pass


async def run_once(count: int, seconds: float, offset: int) -> dict:
    # PX4's own port scheme stops at 10 instances (14540+10 = 14550, the GCS port) and at 40
    # (14540+40 = 14580): move the GCS destination and the source ports out of the way.
    ports = PortPlan(
        offset=offset,
        px4_offboard_local=30000 - offset,
        px4_gcs_local=31000 - offset,
        px4_gcs_remote=13550,
    )
    cfg = BridgeConfig(
        count=count,
        personality="px4",
        speedup=1.0,
        ports=ports,
        telemetry_rate_hz=50.0,
        homes_m=tuple((0.0, 2.0 * i, 0.0) for i in range(count)),
    )
    remote = sorted({ports.px4(i)[0][1] for i in range(count)} | {ports.px4(0)[1][1]})
    child = subprocess.Popen(
        [sys.executable, __file__, "--sink", *map(str, remote), "--seconds", str(seconds + 3)],
        stdout=subprocess.PIPE,
        text=True,
    )
    if hasattr(os, "sched_setaffinity") and (os.cpu_count() or 1) > 1:
        os.sched_setaffinity(child.pid, {1})
    await asyncio.sleep(0.5)
    bridge = Bridge(cfg)
    await bridge.start()
    cpu0, wall0, sim0 = time.process_time(), time.monotonic(), bridge.now_s
    await asyncio.sleep(seconds)
    cpu, wall, sim = time.process_time() - cpu0, time.monotonic() - wall0, bridge.now_s - sim0
    lag = bridge.lag_s
    slip = bridge.slip_wall_s
    await bridge.stop()
    out, _ = child.communicate(timeout=seconds + 10)
    behind = slip + lag
    return {
        "count": count,
        "wall_s": round(wall, 3),
        "sim_s": round(sim, 3),
        "slip_wall_s": round(slip, 3),
        "lag_s": round(lag, 3),
        "cpu_fraction": round(cpu / wall, 3),
        "holds": behind <= HOLD_FRACTION * wall,
        "sink": json.loads(out or "{}"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--counts", type=int, nargs="*", default=None)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--port-offset", type=int, default=31000)
    ap.add_argument("--sink", type=int, nargs="*", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sink is not None:
        sink(args.sink, args.seconds)
        return 0
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})  # one core
    results: list[int] = []
    capacities: list[int] = []
    for _ in range(args.repeat):
        best = 0
        counts = args.counts or [25, 50, 100, 150, 200, 250, 300, 400]
        rows = []
        failed = False
        for n in counts:
            r = asyncio.run(run_once(n, args.seconds, args.port_offset))
            rows.append(r)
            print(json.dumps(r), flush=True)
            failed = failed or not r["holds"]
            if failed and not args.counts:
                break
            if not failed:
                best = n  # the largest count up to which every count held
        results.append(best)
        if len(rows) >= 2:
            xs, ys = [r["count"] for r in rows], [r["cpu_fraction"] for r in rows]
            k = statistics.linear_regression(xs, ys)
            if k.slope > 0:
                capacities.append(int((CPU_BUDGET - k.intercept) / k.slope))
    print(
        json.dumps(
            {
                "max_vehicles_holding_speedup_1": statistics.median(results),
                "runs": results,
                "one_core_capacity_by_cpu": statistics.median(capacities) if capacities else None,
                "capacity_runs": capacities,
                "machine": f"{platform.machine()} {os.cpu_count()} cpus, Python {platform.python_version()}",
                "pinned_to_one_core": hasattr(os, "sched_setaffinity"),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
