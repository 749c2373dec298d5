#!/usr/bin/env python3
"""Per-seed event/periodic formation-error ratio: issue 2's "within 10 % of periodic" criterion.

Flies every seed under both policies (the same functions, the same mission; only the
transmission policy differs) and reports the per-seed ratio of follower p50 error, event over
periodic, with the event policy's setpoint rate. Use training seeds 0–999 to choose; report
held-out seeds 10000 and up.

    python tools/policy_ratio.py missions/tunnel.yaml --seeds 10000:10100 --jobs 2
    python tools/policy_ratio.py missions/tunnel.yaml --seeds 0:48 transmission.lead_s=0.0
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_variants import apply  # noqa: E402

from swarmgcs.mission import load_mission  # noqa: E402
from swarmgcs.sim.bench import run_bench  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path)
    ap.add_argument("overrides", nargs="*", help="section.key=value (YAML values), as compare_variants.py")
    ap.add_argument("--seeds", default="0:48")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    a, b = (int(x) for x in args.seeds.split(":"))
    mission = apply(load_mission(args.mission), args.overrides)
    seeds = range(a, b)
    _, ev = run_bench(mission, seeds, "event", args.jobs)
    _, per = run_bench(mission, seeds, "periodic", args.jobs)
    ratio = [e["formation_error_p50_m"] / p["formation_error_p50_m"] for e, p in zip(ev, per, strict=True)]
    rate = [e["setpoint_rate_hz"] for e in ev]
    out = {
        "seeds": [a, b],
        "overrides": args.overrides,
        "ratio_median": statistics.median(ratio),
        "ratio_p90": float(np.percentile(ratio, 90)),
        "ratio_max": max(ratio),
        "seeds_within_1_1": sum(r <= 1.1 for r in ratio),
        "event_rate_hz_median": statistics.median(rate),
        "event_rate_hz_max": max(rate),
        "reached_goal": {"event": sum(e["reached_goal"] for e in ev), "periodic": sum(p["reached_goal"] for p in per)},
        "collisions": {
            "event": sum(e["collisions"]["total"] for e in ev),
            "periodic": sum(p["collisions"]["total"] for p in per),
        },
        "event_min_obstacle_clearance_m": min(e["min_obstacle_clearance_m"] for e in ev),
        "event_p50_m_median": statistics.median(e["formation_error_p50_m"] for e in ev),
        "event_p90_m_median": statistics.median(e["formation_error_p90_m"] for e in ev),
        "periodic_p50_m_median": statistics.median(p["formation_error_p50_m"] for p in per),
        "per_seed": {str(s): [round(r, 4), round(h, 3)] for s, r, h in zip(seeds, ratio, rate, strict=True)},
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"seeds {a}:{b} {' '.join(args.overrides)}: ratio median {out['ratio_median']:.3f}, p90 "
            f"{out['ratio_p90']:.3f}, max {out['ratio_max']:.3f}, {out['seeds_within_1_1']}/{len(ratio)} within "
            f"1.1x; event rate median {out['event_rate_hz_median']:.2f} Hz (max {out['event_rate_hz_max']:.2f}); "
            f"goal {out['reached_goal']}, collisions {out['collisions']}, clearance min "
            f"{out['event_min_obstacle_clearance_m']:.3f} m; p50 median event {out['event_p50_m_median']:.3f} m, "
            f"periodic {out['periodic_p50_m_median']:.3f} m"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
