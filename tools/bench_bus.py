#!/usr/bin/env python3
"""Consensus-bus benchmark (issue 6): state-exchange latency and throughput on loopback Zenoh.

``--agents`` processes (default 5), each with its own Zenoh session (peer, multicast scouting
and gossip off, listening on 127.0.0.1 only, dialling the earlier agents: a full mesh), each
publishing its state through :class:`swarmgcs.bus.zenoh_bus.ZenohBus` at ``--rate-hz`` (50) and
subscribing to all the others, as the agents of distributed mode will.

- **Latency**: the state's mission time is ``CLOCK_MONOTONIC`` at publish (one clock for every
  process on a Linux machine); the arrival is stamped in the Zenoh subscriber callback, on
  Zenoh's thread, before the hand-off to the consumer. Target p99 under 2 ms.
- **Throughput**: each agent then publishes as fast as it can for ``--burst-s``; reported are the
  samples and bytes per second that reached the subscribers (all links together), and how many
  were sent. Zenoh's congestion control drops what it cannot send; a publisher never blocks.
- **Receive cost**: decode + receiver bookkeeping per sample, in this process, no network.

Beside each run, the host's own floor: a 1 ms sleeper in a process of its own records how late
each sleep ends (``host_floor_late_p50_ms``/``_p99_ms``/``_max_ms``, and
``host_floor_stalls_over_20ms``; ``tools/host_floor.py``), the floor under the latency figures.

Each figure is the median over ``--runs`` runs (default 5). Numbers depend on the machine; say
which (the project's CI box is a shared 2-core machine).

    PYTHONPATH=. python3 tools/bench_bus.py --runs 5 --json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import queue
import socket
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarmgcs.bus.codec import STATE_SIZE, VehicleState, encode_state, swarm_id  # noqa: E402
from swarmgcs.bus.receiver import StateReceiver  # noqa: E402

sys.path.insert(0, str(ROOT / "tools"))
from host_floor import HostFloor  # noqa: E402

SWARM = "bench"
_AVOID = [(14540, 14600), (5760, 6100), (18570, 18600), (7447, 7447)]


def free_ports(n: int) -> list[int]:
    ports: list[int] = []
    while len(ports) < n:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            p = s.getsockname()[1]
        if p not in ports and not any(lo <= p <= hi for lo, hi in _AVOID):
            ports.append(p)
    return ports


def agent(
    k: int,
    ports: list[int],
    rate_hz: float,
    start: Any,
    duration_s: float,
    burst_s: float,
    ready: Any,
    out: Any,
) -> None:
    """One agent process: publish at the rate until it hears every other agent (then it reports
    ready) and the parent sets the common ``start`` time; measure for ``duration_s``; burst."""
    from swarmgcs.bus.zenoh_bus import ZenohBus, ZenohConfig, open_session

    ids = tuple(range(1, len(ports) + 1))
    cfg = ZenohConfig("peer", (f"tcp/127.0.0.1:{ports[k]}",), tuple(f"tcp/127.0.0.1:{ports[j]}" for j in range(k)))
    session = open_session(cfg)
    bus = ZenohBus(session, SWARM, ids[k], ids, time.monotonic, stale_s=10.0, record_arrivals=True)
    period = 1.0 / rate_hz
    p = np.array([10.0 * k, 0.0, 20.0])
    v = np.array([3.0, 0.0, 0.0])
    # Warm-up and measurement at the rate, on a fixed grid so ticks do not drift; agents are
    # spread over the period (independent vehicles are not in phase, and in phase they would
    # all wake on the same instant of a 2-core machine).
    t_next = time.monotonic()
    t_next += (k / len(ports)) * period - (t_next % period)
    sent = 0
    said_ready = False
    start_s = end_s = float("inf")
    while (now := time.monotonic()) < end_s:
        bus.publish_now(now, p + v * now, v, leader=k == 0)
        if now >= start_s:
            sent += 1
        table = bus.neighbours(now)  # the consumer's drain, as a control tick would do
        if not said_ready and table.valid.sum() == len(ids) - 1:
            ready.put(k)
            said_ready = True
        if start.value > 0.0 and start_s == float("inf"):
            start_s = start.value
            end_s = start_s + duration_s
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
    time.sleep(0.1)
    bus.neighbours(time.monotonic())
    lat = [a - t for _, t, a in (bus.inbox.arrivals or []) if start_s <= t < end_s]
    # Burst: as fast as possible; count what the subscribers got.
    assert bus.inbox.arrivals is not None
    bus.inbox.arrivals.clear()
    burst_start = end_s + 0.3
    time.sleep(max(0.0, burst_start - time.monotonic()))
    burst_sent = 0
    while (now := time.monotonic()) < burst_start + burst_s:
        bus.publish_now(now, p, v)
        burst_sent += 1
        if burst_sent % 64 == 0:
            bus.neighbours(now)
    time.sleep(0.3)
    bus.neighbours(time.monotonic())
    got = sum(1 for _, t, _ in bus.inbox.arrivals if burst_start <= t < burst_start + burst_s)
    bus.close()
    session.close()
    out.put({"k": k, "latency_s": lat, "sent": sent, "burst_sent": burst_sent, "burst_received": got})


class _Start:
    value = 0.0


def one_run(n: int, rate_hz: float, duration_s: float, burst_s: float, warmup_s: float, mode: str) -> dict:
    ports = free_ports(n)
    procs: list[Any]
    if mode == "process":  # one process per agent, as in distributed mode
        ctx = mp.get_context("spawn")
        q: Any = ctx.Queue()
        ready: Any = ctx.Queue()
        start: Any = ctx.Value("d", 0.0)
        procs = [
            ctx.Process(target=agent, args=(k, ports, rate_hz, start, duration_s, burst_s, ready, q)) for k in range(n)
        ]
    else:  # every agent's session in this one process (all vehicles in one ground station)
        q, ready, start = queue.Queue(), queue.Queue(), _Start()
        procs = [
            threading.Thread(target=agent, args=(k, ports, rate_hz, start, duration_s, burst_s, ready, q))
            for k in range(n)
        ]
    for pr in procs:
        pr.start()
    for _ in procs:
        ready.get(timeout=60.0)  # every agent hears every other
    # The host's floor beside the run (warm-up, measurement, burst): a 1 ms sleeper in a process
    # of its own (in thread mode this process runs the agents: it must not measure our GIL).
    with HostFloor("process") as floor:
        start.value = time.monotonic() + warmup_s
        results = [q.get(timeout=warmup_s + duration_s + burst_s + 60.0) for _ in procs]
    for pr in procs:
        pr.join(10.0)
    f = floor.summary()
    load = os.getloadavg()[0]
    lat = np.concatenate([np.asarray(r["latency_s"]) for r in results]) * 1e3
    expected = sum(r["sent"] for r in results) * (n - 1)
    received = sum(r["burst_received"] for r in results)
    return {
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "latency_max_ms": float(lat.max()),
        "samples_measured": int(len(lat)),
        "delivered_at_rate": float(len(lat) / expected) if expected else 0.0,
        "rate_samples_per_s": float(len(lat) / duration_s),
        "burst_received_samples_per_s": received / burst_s,
        "burst_received_bytes_per_s": received * STATE_SIZE / burst_s,
        "burst_sent_samples_per_s": sum(r["burst_sent"] for r in results) / burst_s,
        "load_avg_1min": load,
        "host_floor_late_p50_ms": f["late_p50_ms"],
        "host_floor_late_p99_ms": f["late_p99_ms"],
        "host_floor_late_max_ms": f["late_max_ms"],
        "host_floor_stalls_over_20ms": f["stalls_over_20ms"],
        "host_floor_sleeps": f["sleeps"],
    }


def wake_up_floor_ms(seconds: float = 2.0) -> dict[str, float]:
    """How late this machine wakes a sleeping thread (a 2 ms sleep), p50/p99/max in ms: the floor
    under any latency figure here, since one sample crosses at least two wake-ups."""
    late = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t = time.monotonic()
        time.sleep(0.002)
        late.append(time.monotonic() - t - 0.002)
    a = np.asarray(late) * 1e3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def receive_cost_us(samples: int = 20000) -> float:
    """Decode + receiver bookkeeping per sample (µs), no network."""
    sw = swarm_id(SWARM)
    data = [
        encode_state(sw, VehicleState(2 + (i % 4), i, i * 0.02, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)))
        for i in range(samples)
    ]
    r = StateReceiver(sw, 1, 1e9)
    t0 = time.perf_counter()
    for i, d in enumerate(data):
        r.ingest(d, i * 0.02)
    return (time.perf_counter() - t0) / samples * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--rate-hz", type=float, default=50.0)
    ap.add_argument("--duration-s", type=float, default=5.0, help="measured part of each run at the rate")
    ap.add_argument("--burst-s", type=float, default=1.0, help="throughput burst per run")
    ap.add_argument("--warmup-s", type=float, default=1.0, help="at the rate, after all agents hear all")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument(
        "--mode",
        choices=["process", "thread"],
        default="process",
        help="one process per agent (distributed mode) or all sessions in one process",
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    floor_before = wake_up_floor_ms()
    runs = []
    for i in range(args.runs):
        r = one_run(args.agents, args.rate_hz, args.duration_s, args.burst_s, args.warmup_s, args.mode)
        runs.append(r)
        if not args.json:
            print(
                f"run {i + 1}: p50 {r['latency_p50_ms']:.3f} ms  p99 {r['latency_p99_ms']:.3f} ms  "
                f"max {r['latency_max_ms']:.2f} ms  delivered {100 * r['delivered_at_rate']:.2f} %  "
                f"burst {r['burst_received_samples_per_s']:.0f} samples/s  load {r['load_avg_1min']:.1f}  "
                f"host floor (1 ms sleep late) p50 {r['host_floor_late_p50_ms']:.3f} ms "
                f"p99 {r['host_floor_late_p99_ms']:.2f} ms max {r['host_floor_late_max_ms']:.1f} ms "
                f"stalls>20ms {r['host_floor_stalls_over_20ms']}",
                flush=True,
            )
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    summary = {
        "machine": f"{os.cpu_count()} CPUs ({'shared' if (os.cpu_count() or 0) <= 2 else 'unknown load'})",
        "mode": args.mode,
        "agents": args.agents,
        "rate_hz": args.rate_hz,
        "runs": args.runs,
        "duration_s": args.duration_s,
        "median": med,
        "receive_cost_us": receive_cost_us(),
        "p99_target_ms": 2.0,
        "p99_met": med["latency_p99_ms"] < 2.0,
        "wake_up_late_ms_before": floor_before,
        "wake_up_late_ms_after": wake_up_floor_ms(),
        "all_runs": runs,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"median of {args.runs} runs, {args.agents} agents ({args.mode})"
            f" at {args.rate_hz:g} Hz on {summary['machine']}:"
        )
        print(
            f"  latency p50 {med['latency_p50_ms']:.3f} ms, p99 {med['latency_p99_ms']:.3f} ms "
            f"(target < 2 ms: {'met' if summary['p99_met'] else 'NOT met'})"
        )
        print(
            f"  at rate: {med['rate_samples_per_s']:.0f} samples/s "
            f"({med['rate_samples_per_s'] * STATE_SIZE / 1e3:.1f} kB/s), "
            f"{100 * med['delivered_at_rate']:.2f} % delivered"
        )
        print(
            f"  burst: {med['burst_received_samples_per_s']:.0f} samples/s received "
            f"({med['burst_received_bytes_per_s'] / 1e6:.2f} MB/s) of "
            f"{med['burst_sent_samples_per_s']:.0f} sent per s × {args.agents - 1} links"
        )
        print(f"  receive cost (decode + bookkeeping): {summary['receive_cost_us']:.1f} µs/sample")
        print(
            f"  host floor beside the runs (a 1 ms sleeper in its own process): late by p50 "
            f"{med['host_floor_late_p50_ms']:.3f} ms, p99 {med['host_floor_late_p99_ms']:.2f} ms, "
            f"max {med['host_floor_late_max_ms']:.1f} ms, {med['host_floor_stalls_over_20ms']:g} stalls over 20 ms "
            f"(medians of the runs)"
        )
        for when in ("before", "after"):
            w = summary[f"wake_up_late_ms_{when}"]
            print(
                f"  machine floor {when}: a 2 ms sleep wakes late by p50 {w['p50']:.3f} ms, "
                f"p99 {w['p99']:.2f} ms, max {w['max']:.1f} ms; load {os.getloadavg()[0]:.1f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
