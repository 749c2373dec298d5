#!/usr/bin/env python3
"""Ground-station scale benchmark (issue 5): 25 emulated vehicles at speedup 1.

Starts ``sitl-bridge`` with the mission's vehicles in a process of its own (as SITL would be),
then ``swarmgcs fly`` against it with one ``--connect`` URL per vehicle, and reports what the
ground station measured: control-tick deadline misses (a tick that ran a whole period or more
late; target under 1 %) and telemetry-to-setpoint latency (the newest telemetry a tick used to
the setpoints it sent; target p99 under 5 ms), plus the flight's own metrics.

    python tools/bench_fly.py missions/grid25.yaml --personality px4
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarmgcs.mission import load_mission  # noqa: E402
from swarmgcs.runtime.app import emulator_urls  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path, nargs="?", default=ROOT / "missions" / "grid25.yaml")
    # ArduPilot by default: PX4's SITL port scheme sends instance 10's offboard link to 14550,
    # the port every instance's GCS link uses, so more than 10 PX4 vehicles share a port.
    ap.add_argument("--personality", choices=["px4", "ardupilot"], default="ardupilot")
    ap.add_argument("--ekf-origin-delay-s", type=float, default=13.0,
                    help="ArduPilot EKF start (13 s: SITL with saved state)")
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--port-offset", type=int, default=4000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    mission = load_mission(args.mission)
    n = len(mission.vehicles)
    out = Path(tempfile.mkdtemp(prefix="bench_fly_"))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    emu_log = open(out / "emulator.log", "wb")
    emu = subprocess.Popen([sys.executable, "-m", "sitl_bridge", "--mission", str(args.mission), "--personality",
                            args.personality, "--speedup", str(args.speedup), "--port-offset", str(args.port_offset),
                            "--ekf-origin-delay-s", str(args.ekf_origin_delay_s)],
                           stdout=emu_log, stderr=subprocess.STDOUT, env=env)
    try:
        cmd = [sys.executable, "-m", "swarmgcs", "fly", str(args.mission), "--speedup", str(args.speedup),
               "--json", "--quiet", "--out", str(out / "run")]
        for url in emulator_urls(args.personality, n, args.port_offset):
            cmd += ["--connect", url]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
    finally:
        emu.terminate()
        emu.wait(10)
        emu_log.close()
    if not proc.stdout.strip():
        print(f"fly produced no metrics (exit {proc.returncode}): {proc.stderr.strip()}", file=sys.stderr)
        return 1
    m = json.loads(proc.stdout)
    ticks, misses = m["control_ticks"], m["control_tick_misses"]
    lat = m.get("telemetry_to_setpoint_ms", {})
    report = {
        "vehicles": n, "personality": args.personality, "speedup": args.speedup, "exit": proc.returncode,
        "reached_goal": m["reached_goal"], "control_ticks": ticks, "control_tick_misses": misses,
        "miss_rate": misses / max(ticks, 1), "latency_p50_ms": lat.get("p50"), "latency_p99_ms": lat.get("p99"),
        "loop_stall_max_ms": m.get("loop_stall_max_ms"), "setpoint_rate_hz": m["setpoint_rate_hz"],
        "formation_error_p50_m": m["formation_error_p50_m"], "wall_s": wall, "run_folder": str(out / "run"),
        "error": proc.stderr.strip().splitlines()[-1] if proc.returncode else None,
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{n} x {args.personality} at speedup {args.speedup:g}: exit {proc.returncode}, "
              f"goal {'reached' if m['reached_goal'] else 'NOT reached'}; control ticks {ticks}, "
              f"deadline misses {misses} ({100 * report['miss_rate']:.2f} %); telemetry-to-setpoint "
              f"p50 {lat.get('p50', float('nan')):.2f} ms, p99 {lat.get('p99', float('nan')):.2f} ms; "
              f"longest loop stall {report['loop_stall_max_ms']:.0f} ms; {wall:.0f} s wall")
        if report["error"]:
            print("  " + report["error"])
    return 0 if proc.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
