#!/usr/bin/env python3
"""How many times faster than real time the simulator flies the 5-vehicle mission on one core.

Runs the mission ``--repeat`` times in this one process (one core) and reports the median of
simulated seconds per second, by the wall clock and by this process's CPU time (the honest
one-core figure on a shared box, where the wall clock also counts time spent descheduled).
Speed targets are measured here, never by timed assertions in tests.

    python tools/bench_sim_speed.py missions/tunnel.yaml --repeat 5
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarmgcs.mission import load_mission  # noqa: E402
from swarmgcs.sim.simulator import simulate  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path, nargs="?", default=Path("missions/tunnel.yaml"))
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--policy", choices=["event", "periodic"], default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    mission = load_mission(args.mission)
    simulate(mission, args.seed, args.policy)  # warm-up: imports, caches
    ratios, cpu_ratios, tick_us = [], [], []
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        r = simulate(mission, args.seed, args.policy)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        ratios.append(r.metrics["mission_time_s"] / wall)
        cpu_ratios.append(r.metrics["mission_time_s"] / cpu)
        tick_us.append(cpu / r.trajectory.length * 1e6)
    out = {
        "vehicles": len(mission.vehicles),
        "mission_time_s": r.metrics["mission_time_s"],
        "ticks": r.trajectory.length,
        "realtime_factor_median": statistics.median(ratios),
        "realtime_factor_all": [round(x, 1) for x in ratios],
        "realtime_factor_cpu_median": statistics.median(cpu_ratios),
        "tick_cpu_us_median": statistics.median(tick_us),
        "machine": f"{platform.machine()} {platform.processor() or ''} python {platform.python_version()}".strip(),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{out['vehicles']} vehicles, {out['mission_time_s']:.1f} s mission, {out['ticks']} ticks: "
            f"{out['realtime_factor_cpu_median']:.0f}x real time by CPU time, "
            f"{out['realtime_factor_median']:.0f}x by the wall clock (median of {args.repeat}: "
            f"{out['realtime_factor_all']}), {out['tick_cpu_us_median']:.0f} us CPU per tick"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
