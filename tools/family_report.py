"""Issue 12's Done-when over a family bench: one row per family, then each criterion checked.

Reads the ``runs.jsonl`` that ``swarmgcs bench FAMILIES --seeds A:B --out DIR`` writes and
prints, per family, runs flown and refused (with the pre-flight reasons), runs that reached the
goal, runs with a contact, the closest approach of each kind, the medians of formation p90 and
setpoint rate, and how often the safety filter acted; then whether every criterion holds:
0 contacts, every run flown reached the goal, rate median <= 10 /s per family, p90 median <= 2.5 m
in families whose bore fits the formation, >= 50 runs per family and >= 1000 in all.

    python3 tools/family_report.py DIR
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path


def load(folder: Path) -> list[dict]:
    with open(folder / "runs.jsonl", encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def family_rows(runs: list[dict]) -> list[dict]:
    by: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        by[r.get("family", "")].append(r)
    rows = []
    for name, rs in sorted(by.items()):
        flown = [r for r in rs if "refused" not in r]
        refused = [r for r in rs if "refused" in r]
        fits = [r for r in flown if r.get("params", {}).get("fits", True)]

        def least(key: str, among: list[dict]) -> float | None:
            vals = [r[key] for r in among if r.get(key) is not None]
            return min(vals) if vals else None

        def median(key: str, among: list[dict]) -> float | None:
            vals = [r[key] for r in among if r.get(key) is not None]
            return statistics.median(vals) if vals else None

        rows.append(
            {
                "family": name,
                "runs": len(rs),
                "flown": len(flown),
                "refused": len(refused),
                "refusals": sorted({reason for r in refused for reason in r["refused"]})[:3],
                "reached": sum(1 for r in flown if r["reached_goal"]),
                "with_contact": sum(1 for r in flown if r["collisions"]["total"] > 0),
                "contacts": sum(r["collisions"]["total"] for r in flown),
                "min_obstacle_clearance_m": least("min_obstacle_clearance_m", flown),
                "min_wall_clearance_m": least("min_wall_clearance_m", flown),
                "min_uav_separation_m": least("min_uav_separation_m", flown),
                "p90_median_m": median("formation_error_p90_m", flown),
                "p90_median_fitting_m": median("formation_error_p90_m", fits),
                "fitting_runs": len(fits),
                "rate_median_hz": median("setpoint_rate_hz", flown),
                "filter_acted_runs": sum(1 for r in flown if (r.get("safety") or {}).get("acted_ticks", 0) > 0),
                "filter_forced_sends": sum((r.get("safety") or {}).get("forced_sends", 0) for r in flown),
            }
        )
    return rows


def checks(rows: list[dict]) -> list[tuple[str, bool]]:
    total = sum(r["runs"] for r in rows)
    return [
        (f">= 1000 runs in all ({total})", total >= 1000),
        (">= 50 runs per family", all(r["runs"] >= 50 for r in rows)),
        ("0 contacts of any kind", all(r["contacts"] == 0 for r in rows)),
        ("every run flown reached the goal", all(r["reached"] == r["flown"] for r in rows)),
        ("setpoint rate median <= 10 /s per family", all((r["rate_median_hz"] or 0.0) <= 10.0 for r in rows)),
        (
            "formation p90 median <= 2.5 m where the bore fits",
            all(r["p90_median_fitting_m"] is None or r["p90_median_fitting_m"] <= 2.5 for r in rows),
        ),
    ]


def _f(x: float | None, spec: str = ".2f") -> str:
    return "–" if x is None else format(x, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    args = ap.parse_args()
    rows = family_rows(load(args.folder))
    head = (
        "| family | runs | refused | reached | runs with a contact | closest obstacle / wall / pair (m) "
        "| p90 median (m) | rate median (/s) | runs the filter acted in |"
    )
    print(head)
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['family']} | {r['runs']} | {r['refused']} | {r['reached']}/{r['flown']} | {r['with_contact']} | "
            f"{_f(r['min_obstacle_clearance_m'])} / {_f(r['min_wall_clearance_m'])} / "
            f"{_f(r['min_uav_separation_m'])} | {_f(r['p90_median_m'], '.3f')} | {_f(r['rate_median_hz'])} | "
            f"{r['filter_acted_runs']} |"
        )
    for r in rows:
        for reason in r["refusals"]:
            print(f"refused ({r['family']}): {reason}")
    ok = True
    for label, passed in checks(rows):
        ok &= passed
        print(f"{'PASS' if passed else 'FAIL'}: {label}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
