#!/usr/bin/env python3
"""Ground-station scale benchmark (issue 5): 25 emulated vehicles at speedup 1.

Starts ``sitl-bridge`` with the mission's vehicles in a process of its own (as SITL would be),
then ``swarmgcs fly`` against it with one ``--connect`` URL per vehicle, and reports what the
ground station measured: control-tick deadline misses (a tick that ran a whole period or more
late; target under 1 %) and telemetry-to-setpoint latency (from when the ground station's loop
read the newest telemetry sample a tick used, one no earlier tick had used, to when that tick's
setpoints were handed to the transports; target p99 under 5 ms), the ticks that ran on their
deadline on old telemetry (counted apart, with its age), the longest event-loop stall, and the
load average before and after each run (the box is shared: quote medians with it), and the
host's own floor measured beside each flight (``tools/host_floor.py``: a 1 ms sleeper's lateness
p50/p99/max and its stalls over 20 ms), under ``host_floor`` in the JSON.

    python tools/bench_fly.py missions/grid25.yaml --repeat 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitl_bridge import emulator_urls  # noqa: E402
from swarmgcs.mission import load_mission  # noqa: E402

sys.path.insert(0, str(ROOT / "tools"))
from host_floor import HostFloor  # noqa: E402


def _overlapping(ours: list, host: list, over_ms: float) -> tuple[int, int]:
    """How many of ``ours`` stalls longer than ``over_ms`` overlap one of ``host``'s: (count, of)."""
    long = [(t, ms) for t, ms, *_ in ours if ms > over_ms]
    hit = sum(any(ht < t + ms / 1e3 and t < ht + hms / 1e3 for ht, hms in host) for t, ms in long)
    return hit, len(long)


def fly_once(args: argparse.Namespace, n: int) -> dict:
    """One benchmark flight: the emulator in its own process, then ``swarmgcs fly`` against it."""
    out = Path(tempfile.mkdtemp(prefix="bench_fly_"))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    emu_log = open(out / "emulator.log", "wb")
    load_before = os.getloadavg()
    emu = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_bridge",
            "--mission",
            str(args.mission),
            "--personality",
            args.personality,
            "--speedup",
            str(args.speedup),
            "--port-offset",
            str(args.port_offset),
            "--ekf-origin-delay-s",
            str(args.ekf_origin_delay_s),
        ],
        stdout=emu_log,
        stderr=subprocess.STDOUT,
        env=env,
    )
    try:
        cmd = [
            sys.executable,
            "-m",
            "swarmgcs",
            "fly",
            str(args.mission),
            "--speedup",
            str(args.speedup),
            "--json",
            "--quiet",
            "--out",
            str(out / "run"),
        ]
        for url in emulator_urls(args.personality, n, args.port_offset):
            cmd += ["--connect", url]
        t0 = time.perf_counter()
        # The host's floor beside the flight: a 1 ms sleeper on a thread of this process, which
        # only waits for the flight (no ground-station code runs here).
        with HostFloor("thread") as probe:
            proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
    finally:
        emu.terminate()
        emu.wait(10)
        emu_log.close()
    load_after = os.getloadavg()
    if not proc.stdout.strip():
        return {"exit": proc.returncode, "error": f"fly produced no metrics: {proc.stderr.strip()}"}
    m = json.loads(proc.stdout)
    ticks, misses = m["control_ticks"], m["control_tick_misses"]
    lat = m.get("telemetry_to_setpoint_ms", {})
    stale = m.get("stale_input_age_ms", {})
    ours = m.get("loop_stalls_over_20ms", [])
    shared, _ = _overlapping(ours, probe.stalls, 50.0)
    shared20, over20 = _overlapping(ours, probe.stalls, 20.0)
    return {
        "vehicles": n,
        "personality": args.personality,
        "speedup": args.speedup,
        "exit": proc.returncode,
        "reached_goal": m["reached_goal"],
        "control_ticks": ticks,
        "control_tick_misses": misses,
        "miss_rate": misses / max(ticks, 1),
        "control_ticks_skipped": m.get("control_ticks_skipped"),
        "latency_p50_ms": lat.get("p50"),
        "latency_p99_ms": lat.get("p99"),
        "latency_count": lat.get("count"),
        "stale_input_ticks": stale.get("count", 0),
        "stale_input_age_p99_ms": stale.get("p99"),
        "loop_stall_max_ms": m.get("loop_stall_max_ms"),
        "loop_stalls_over_50ms": m.get("loop_stalls_over_50ms"),
        "loop_stalls_over_50ms_shared_with_host": shared,
        "loop_stalls_over_20ms": over20,
        "loop_stalls_over_20ms_own": over20 - shared20,
        # the loop's own CPU time during its stalls: a stall it spent computing is ours, one
        # without CPU is time the host did not run the process
        "loop_stall_ms_total": sum(ms for _, ms, *_ in ours),
        "loop_stall_cpu_ms_total": sum(x[2] for x in ours if len(x) > 2),
        "loop_stalls_busy_over_20ms": sum(1 for x in ours if len(x) > 2 and x[2] > 20.0),
        "host_floor": probe.summary(),
        "host_stalls_over_20ms": len(probe.stalls),
        "host_stalls_over_50ms": sum(ms > 50 for _, ms in probe.stalls),
        "host_stall_max_ms": max((ms for _, ms in probe.stalls), default=0.0),
        "host_fixed_work_over_20ms": len(probe.slow_work_ms),
        "host_fixed_work_max_ms": max(probe.slow_work_ms, default=0.0),
        "setpoint_rate_hz": m["setpoint_rate_hz"],
        "formation_error_p50_m": m["formation_error_p50_m"],
        "wall_s": wall,
        "load_before": load_before,
        "load_after": load_after,
        "run_folder": str(out / "run"),
        "error": proc.stderr.strip().splitlines()[-1] if proc.returncode else None,
    }


def _line(r: dict) -> str:
    if "control_ticks" not in r:
        return f"exit {r['exit']}: {r['error']}"
    nan = float("nan")
    return (
        f"exit {r['exit']}, goal {'reached' if r['reached_goal'] else 'NOT reached'}; control ticks "
        f"{r['control_ticks']}, deadline misses {r['control_tick_misses']} ({100 * r['miss_rate']:.2f} %, "
        f"{r['control_ticks_skipped']} periods skipped); telemetry-to-setpoint p50 "
        f"{r['latency_p50_ms'] or nan:.2f} ms, p99 {r['latency_p99_ms'] or nan:.2f} ms "
        f"({r['latency_count']} ticks); {r['stale_input_ticks']} ticks on old telemetry "
        f"(age p99 {r['stale_input_age_p99_ms'] or nan:.0f} ms); longest loop stall "
        f"{r['loop_stall_max_ms']:.0f} ms, {r['loop_stalls_over_50ms']} over 50 ms "
        f"({r['loop_stalls_over_50ms_shared_with_host']} of them while the idle sleeper stalled too; "
        f"the sleeper: {r['host_stalls_over_50ms']} stalls over 50 ms, longest {r['host_stall_max_ms']:.0f} ms, "
        f"its fixed 0.1 ms work took over 20 ms {r['host_fixed_work_over_20ms']} times, at most "
        f"{r['host_fixed_work_max_ms']:.0f} ms; "
        f"{r['loop_stalls_over_20ms_own']} of the loop's {r['loop_stalls_over_20ms']} stalls over 20 ms "
        f"not shared with it; during its stalls the loop ran {r['loop_stall_cpu_ms_total']:.0f} ms of "
        f"{r['loop_stall_ms_total']:.0f} ms as the guest counts CPU, {r['loop_stalls_busy_over_20ms']} of them "
        f"with over 20 ms); "
        f"{r['wall_s']:.0f} s wall; "
        f"host floor beside it: a 1 ms sleep late by p50 {r['host_floor']['late_p50_ms']:.3f} ms, "
        f"p99 {r['host_floor']['late_p99_ms']:.2f} ms, max {r['host_floor']['late_max_ms']:.1f} ms, "
        f"{r['host_floor']['stalls_over_20ms']} stalls over 20 ms; "
        f"load average {' '.join(f'{x:.2f}' for x in r['load_before'])} before, "
        f"{' '.join(f'{x:.2f}' for x in r['load_after'])} after"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path, nargs="?", default=ROOT / "missions" / "grid25.yaml")
    # ArduPilot by default: PX4's SITL port scheme sends instance 10's offboard link to 14550,
    # the port every instance's GCS link uses, so more than 10 PX4 vehicles share a port.
    ap.add_argument("--personality", choices=["px4", "ardupilot"], default="ardupilot")
    ap.add_argument(
        "--ekf-origin-delay-s", type=float, default=13.0, help="ArduPilot EKF start (13 s: SITL with saved state)"
    )
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--port-offset", type=int, default=4000)
    ap.add_argument("--repeat", type=int, default=1, help="flights in a row; the medians are reported")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    n = len(load_mission(args.mission).vehicles)
    runs = []
    for k in range(args.repeat):
        r = fly_once(args, n)
        runs.append(r)
        if not args.json:
            print(f"run {k + 1}/{args.repeat}: {_line(r)}", flush=True)
    ok = [r for r in runs if "control_ticks" in r]
    keys = (
        "miss_rate",
        "latency_p50_ms",
        "latency_p99_ms",
        "stale_input_age_p99_ms",
        "loop_stall_max_ms",
        "loop_stalls_over_20ms",
        "loop_stalls_over_20ms_own",
        "host_stalls_over_50ms",
        "loop_stalls_busy_over_20ms",
        "host_floor_late_p50_ms",
        "host_floor_late_p99_ms",
        "host_floor_late_max_ms",
        "host_floor_stalls_over_20ms",
    )

    def get(r: dict, k: str) -> Any:
        return r["host_floor"][k.removeprefix("host_floor_")] if k.startswith("host_floor_") else r[k]

    medians: dict[str, Any] = (
        {
            k: statistics.median(get(r, k) for r in ok if get(r, k) is not None)
            if any(get(r, k) is not None for r in ok)
            else None
            for k in keys
        }
        if ok
        else {}
    )
    if args.json:
        print(json.dumps(runs[0] if args.repeat == 1 else {"runs": runs, "medians": medians}))
    elif args.repeat > 1 and ok:
        print(
            f"{n} x {args.personality} at speedup {args.speedup:g}, medians of {len(ok)} runs: deadline misses "
            f"{100 * medians['miss_rate']:.2f} % (target < 1 %), telemetry-to-setpoint p50 "
            f"{medians['latency_p50_ms']:.2f} ms, p99 {medians['latency_p99_ms']:.2f} ms (target < 5 ms), "
            f"longest loop stall {medians['loop_stall_max_ms']:.0f} ms; loop stalls over 20 ms "
            f"{medians['loop_stalls_over_20ms']:g}, {medians['loop_stalls_over_20ms_own']:g} of them not shared with "
            f"the idle sleeper, which stalled over 50 ms {medians['host_stalls_over_50ms']:g} times; "
            f"{medians['loop_stalls_busy_over_20ms']:g} stalls with over 20 ms of the loop's CPU as the guest "
            f"counts it; "
            f"host floor: a 1 ms sleep late by p50 {medians['host_floor_late_p50_ms']:.3f} ms, "
            f"p99 {medians['host_floor_late_p99_ms']:.2f} ms, max {medians['host_floor_late_max_ms']:.1f} ms, "
            f"{medians['host_floor_stalls_over_20ms']:g} stalls over 20 ms"
        )
    for r in runs:
        if r.get("error"):
            print("  " + r["error"], file=sys.stderr)
    return 0 if all(r["exit"] == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
