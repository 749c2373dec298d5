#!/usr/bin/env python3
"""Compare mission variants over a seed range: the tool behind every tuning choice.

Each variant is a list of ``section.key=value`` overrides (YAML values). Use training seeds
0–999 to choose; report held-out seeds 10000 and up.

    python tools/compare_variants.py missions/tunnel.yaml --seeds 0:50 \\
        --variant base --variant gains.damping=absolute \\
        --variant transmission.command_tolerance_mps2=0.3

Given a scenario family (or a folder of them) instead of a mission, every seed's drawn mission
gets the overrides, and each family gets its own row (issue 12).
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
from swarmgcs.mission.families import is_family_file, load_family  # noqa: E402
from swarmgcs.mission.schema import Mission  # noqa: E402
from swarmgcs.sim.bench import run_bench, run_family_bench  # noqa: E402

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


def _row(variant: str, family: str, summary: dict, wall_s: float) -> dict:
    row = {
        "variant": variant,
        "family": family,
        "runs": summary["runs"],
        "reached": summary["runs_reached_goal"],
        "refused": summary.get("runs_refused", 0),
        "with_collision": summary["runs_with_collision"],
        "collisions_median": (summary.get("collisions") or {}).get("total", {}).get("median"),
        "wall_s": wall_s,
    }
    for k in KEYS:
        row[k] = (summary.get(k) or {}).get("median")
    row["formation_error_p90_m_p90"] = (summary.get("formation_error_p90_m") or {}).get("p90")
    row["min_clearance_m"] = min(
        (summary.get(k) or {}).get("min") or float("inf") for k in ("min_obstacle_clearance_m", "min_wall_clearance_m")
    )
    return row


def _line(row: dict) -> str:
    def f(x: float | None, spec: str) -> str:
        return "-" if x is None else format(x, spec)

    label = f"{row['family']:8s} {row['variant']}" if row["family"] else row["variant"]
    return (
        f"{label:50s} reached {row['reached']}/{row['runs'] - row['refused']}  coll-runs {row['with_collision']:3d}  "
        f"p50 {f(row['formation_error_p50_m'], '.4f')}  p90 {f(row['formation_error_p90_m'], '.4f')}  "
        f"rate {f(row['setpoint_rate_hz'], '.2f')} Hz  clear {f(row['min_clearance_m'], '.2f')}  "
        f"time {f(row['mission_time_s'], '.1f')} s  ({row['wall_s']:.0f} s wall)"
    )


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
    if args.mission.is_dir():
        families = [load_family(f) for f in sorted(args.mission.glob("*.yaml"))]
    elif is_family_file(args.mission):
        families = [load_family(args.mission)]
    else:
        families = []
    base = None if families else load_mission(args.mission)
    rows = []
    for variant in args.variant or ["base"]:
        overrides = [] if variant == "base" else split_variant(variant)
        t0 = time.perf_counter()
        if families:

            def transform(m: Mission, o: list[str] = overrides) -> Mission:
                return apply(m, o)

            summary, _ = run_family_bench(families, range(a, b), args.policy, args.jobs, transform=transform)
            parts = list(summary["families"].items())
        else:
            assert base is not None
            summary, _ = run_bench(apply(base, overrides), range(a, b), args.policy, args.jobs)
            parts = [("", summary)]
        wall_s = time.perf_counter() - t0
        for name, part in parts:
            row = _row(variant, name, part, wall_s)
            rows.append(row)
            if not args.json:
                print(_line(row), flush=True)
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
