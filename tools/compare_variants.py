#!/usr/bin/env python3
"""Compare mission variants over a seed range: the tool behind every tuning choice.

Each variant is a list of ``section.key=value`` overrides (YAML values). Use training seeds
0–999 to choose; report held-out seeds 10000 and up.

    python tools/compare_variants.py missions/tunnel.yaml --seeds 0:50 \\
        --variant base --variant gains.damping=absolute \\
        --variant transmission.command_tolerance_mps2=0.3
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarmgcs.mission import load_mission  # noqa: E402
from swarmgcs.mission.schema import Mission  # noqa: E402
from swarmgcs.sim.bench import run_bench  # noqa: E402

KEYS = [
    "formation_error_p50_m",
    "formation_error_p90_m",
    "setpoint_rate_hz",
    "min_obstacle_clearance_m",
    "mission_time_s",
    "triggers",
]


def apply(mission: Mission, overrides: list[str]) -> Mission:
    for item in overrides:
        path, _, raw = item.partition("=")
        section, _, key = path.partition(".")
        value = yaml.safe_load(raw)
        sub = getattr(mission, section)
        if isinstance(getattr(sub, key), float):
            value = float(value)
        elif isinstance(getattr(sub, key), tuple) and isinstance(value, list):
            value = tuple(float(x) for x in value)
        mission = dataclasses.replace(mission, **{section: dataclasses.replace(sub, **{key: value})})
    return mission


def split_variant(variant: str) -> list[str]:
    """``a.b=1,c.d=[0, 3, 0]`` → its overrides (commas inside brackets stay)."""
    return [s for s in re.split(r",(?![^\[]*\])", variant) if s]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path)
    ap.add_argument("--seeds", default="0:50")
    ap.add_argument("--variant", action="append", default=[], help="'base' or comma-separated overrides")
    ap.add_argument("--policy", choices=["event", "periodic"], default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    a, b = (int(x) for x in args.seeds.split(":"))
    base = load_mission(args.mission)
    rows = []
    for variant in args.variant or ["base"]:
        overrides = [] if variant == "base" else split_variant(variant)
        t0 = time.perf_counter()
        summary, _ = run_bench(apply(base, overrides), range(a, b), args.policy, args.jobs)
        row = {
            "variant": variant,
            "runs": summary["runs"],
            "reached": summary["runs_reached_goal"],
            "with_collision": summary["runs_with_collision"],
            "collisions_median": summary["collisions"]["total"]["median"],
            "wall_s": time.perf_counter() - t0,
        }
        for k in KEYS:
            row[k] = summary[k]["median"]
        row["formation_error_p90_m_p90"] = summary["formation_error_p90_m"]["p90"]
        rows.append(row)
        if not args.json:
            print(
                f"{variant:50s} reached {row['reached']}/{row['runs']}  coll-runs {row['with_collision']:3d}  "
                f"p50 {row['formation_error_p50_m']:.4f}  p90 {row['formation_error_p90_m']:.4f}  "
                f"rate {row['setpoint_rate_hz']:.2f} Hz  trig {row['triggers']:.0f}  "
                f"time {row['mission_time_s']:.1f} s  ({row['wall_s']:.0f} s wall)",
                flush=True,
            )
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
