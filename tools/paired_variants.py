"""Bench mission variants over the same seeds and print their figures side by side, paired by seed.

The tool behind issue 13 part 3's consensus figures (docs/decisions.md). Each variant is
``NAME=OVERRIDES`` (comma-separated ``section.key=value``, as in tools/compare_variants.py;
``NAME=`` for the mission as it is); every run is kept in ``--out DIR/NAME.json``.

    python tools/paired_variants.py missions/tunnel.yaml --seeds 10000:10100 --out /tmp/c \\
        --variant without= --variant with=gains.k_c=1.0
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_variants import apply, split_variant  # noqa: E402

from swarmgcs.mission import load_mission  # noqa: E402
from swarmgcs.sim.bench import run_bench  # noqa: E402

Runs = dict[int, dict[str, Any]]


def _col(runs: Runs, key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else r[key] for r in runs.values()], float)


def table(variants: dict[str, Runs]) -> list[str]:
    """The side-by-side lines, then each variant against the first, paired by seed."""
    names = list(variants)
    rows: list[tuple[str, Any]] = [
        ("runs", lambda r: str(len(r))),
        ("reached goal", lambda r: str(sum(x["reached_goal"] for x in r.values()))),
        ("runs with a contact", lambda r: str(sum(x["collisions"]["total"] > 0 for x in r.values()))),
        ("formation p50 (median) m", lambda r: f"{np.nanmedian(_col(r, 'formation_error_p50_m')):.4f}"),
        ("formation p90 (median) m", lambda r: f"{np.nanmedian(_col(r, 'formation_error_p90_m')):.4f}"),
        ("formation p90 (p90 of runs) m", lambda r: f"{np.nanpercentile(_col(r, 'formation_error_p90_m'), 90):.4f}"),
        ("formation mean (median) m", lambda r: f"{np.nanmedian(_col(r, 'formation_error_mean_m')):.4f}"),
        ("setpoint rate (median) Hz", lambda r: f"{np.nanmedian(_col(r, 'setpoint_rate_hz')):.3f}"),
        ("obstacle clearance min m", lambda r: f"{np.nanmin(_col(r, 'min_obstacle_clearance_m')):.3f}"),
        ("obstacle clearance median m", lambda r: f"{np.nanmedian(_col(r, 'min_obstacle_clearance_m')):.3f}"),
        ("wall clearance min m", lambda r: f"{np.nanmin(_col(r, 'min_wall_clearance_m')):.3f}"),
        ("mission time (median) s", lambda r: f"{np.nanmedian(_col(r, 'mission_time_s')):.2f}"),
    ]
    out = [f"{'':32s}" + "".join(f"{n:>16s}" for n in names)]
    out += [f"{label:32s}" + "".join(f"{fn(variants[n]):>16s}" for n in names) for label, fn in rows]
    base = variants[names[0]]
    for n in names[1:]:
        common = [s for s in base if s in variants[n]]
        for key in ("formation_error_p50_m", "formation_error_p90_m", "setpoint_rate_hz"):
            a = np.array([base[s][key] for s in common])
            b = np.array([variants[n][s][key] for s in common])
            lower = int((b < a).sum())
            out.append(f"{n} vs {names[0]} {key}: lower on {lower}/{len(common)}, median diff {np.median(b - a):+.4f}")
        radio = [r["consensus_comm"] for r in variants[n].values() if r.get("consensus_comm")]
        if radio:
            loss = np.mean([c["loss_rate"] for c in radio])
            out.append(f"{n} radio: loss {loss:.4f}, out of range {max(c['out_of_range_fraction'] for c in radio)}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path)
    ap.add_argument("--seeds", default="0:20")
    ap.add_argument("--variant", action="append", default=[], help="NAME=overrides (NAME= for the mission as is)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    a, b = (int(x) for x in args.seeds.split(":"))
    base = load_mission(args.mission)
    args.out.mkdir(parents=True, exist_ok=True)
    variants: dict[str, Runs] = {}
    for spec in args.variant or ["base="]:
        name, _, overrides = spec.partition("=")
        t0 = time.process_time()
        summary, runs = run_bench(apply(base, split_variant(overrides)), range(a, b), None, 1)
        cpu_s = time.process_time() - t0
        (args.out / f"{name}.json").write_text(json.dumps({"summary": summary, "runs": runs, "cpu_s": cpu_s}))
        print(f"{name}: {b - a} runs, {cpu_s:.0f} s CPU", file=sys.stderr, flush=True)
        variants[name] = dict(zip(range(a, b), runs, strict=True))
    print("\n".join(table(variants)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
