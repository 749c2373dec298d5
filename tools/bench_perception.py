"""Perception and avoidance cost per vehicle per tick (issue 3, item 6; the article's Figure 15).

Flies a 5-vehicle cross (8 m arms) at 1.5 m/s down a straight 92 m stand-in for the tunnel
(radius 15 m) past 15 obstacles placed as in §3.1.2, and times, per control tick,

- ``perceive``: the §2.4.1 sector optical flow alone (targets gathered, relative geometry built),
- ``step``: the whole per-tick :func:`avoidance_command` (perception + field + blending),

for n_s = 4, 8, 12, 16. Prints µs per tick and per vehicle per tick (best of ``--repeat``
sweeps, to strip scheduler noise on a shared machine). Then the step with a leading batch axis
of B runs (B scenes with their own obstacles, one call a tick): the numpy call overhead, which
dominates at (5, 21) arrays, is shared by the B runs. The article reports 12.4 ms per
perception cycle at n_s = 8 (MATLAB, i7-10700K); the issue's target is ≤ 20 µs per vehicle.

    PYTHONPATH=. python3 tools/bench_perception.py [--ticks 2000] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from swarmgcs.core.avoidance import AvoidanceParams
from swarmgcs.core.avoidance_command import avoidance_command, wall_points
from swarmgcs.core.blending import BlendingParams
from swarmgcs.core.perception import PerceptionParams, gather_targets, perceive

CROSS = np.array([[0, 0, 8], [0, -8, 0], [0, 0, 0], [0, 0, -8], [0, 8, 0]], dtype=float)
BANDS = [(3, 15, 25), (2, 30, 36), (5, 40, 60), (2, 62, 66), (3, 72, 83)]


def scene(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = []
    for count, lo, hi in BANDS:
        for _ in range(count):
            r, th = 9.0 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
            out.append([10 + rng.uniform(lo, hi), r * np.cos(th), 20 + r * np.sin(th)])
    return np.array(out)


def sweep(n_s: int, ticks: int, obs: np.ndarray, what: str) -> float:
    prm = PerceptionParams(n_sectors=n_s)
    avoid, blend = AvoidanceParams(), BlendingParams()
    rng = np.random.default_rng(1)
    xs = np.linspace(10.0, 95.0, ticks)
    jitter = rng.normal(0, 0.5, (ticks, 5, 3))
    z = np.zeros((5, 3))
    adj = np.ones((5, 5))
    radius = np.full(5, 15.0)
    elapsed = 0.0
    for k in range(ticks):
        p = CROSS + [xs[k], 0.0, 20.0] + jitter[k]
        v = np.array([1.5, 0.0, 0.0]) + 0.3 * jitter[k]
        closest = p.copy()
        closest[:, 1:] = [0.0, 20.0]
        look = closest + [10.0, 0.0, 0.0]
        t0 = time.perf_counter()
        if what == "perceive":
            tp, tv, valid, _ = gather_targets(p, v, obs, wall_points(p, closest, radius))
            perceive(p, v, tp, tv, valid, prm)
        else:
            avoidance_command(p, v, z, obs, closest, radius, look, z, z, adj, k / ticks, 16.0, prm, avoid, blend)
        elapsed += time.perf_counter() - t0
    return elapsed / ticks * 1e6


def batched(batch: int, ticks: int) -> float:
    """µs per run-tick of :func:`avoidance_command` over ``batch`` scenes at once (n_s = 8)."""
    prm, avoid, blend = PerceptionParams(), AvoidanceParams(), BlendingParams()
    obs = np.stack([scene(s) for s in range(batch)])
    rng = np.random.default_rng(2)
    xs = np.linspace(10.0, 95.0, ticks)
    z = np.zeros((batch, 5, 3))
    adj = np.ones((batch, 5, 5))
    radius = np.full((batch, 5), 15.0)
    elapsed = 0.0
    for k in range(ticks):
        jit = rng.normal(0, 0.5, (batch, 5, 3))
        p = CROSS + [xs[k], 0.0, 20.0] + jit
        v = np.array([1.5, 0.0, 0.0]) + 0.3 * jit
        closest = p.copy()
        closest[..., 1:] = [0.0, 20.0]
        t0 = time.perf_counter()
        avoidance_command(
            p, v, z, obs, closest, radius, closest + [10.0, 0.0, 0.0], z, z, adj, k / ticks, 16.0, prm, avoid, blend
        )
        elapsed += time.perf_counter() - t0
    return elapsed / ticks / batch * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    obs = scene(0)
    rows = []
    for n_s in (4, 8, 12, 16):
        row: dict[str, float] = {"n_sectors": n_s}
        for what in ("perceive", "step"):
            best = min(sweep(n_s, args.ticks, obs, what) for _ in range(args.repeat))
            row[f"{what}_us_per_tick"] = round(best, 1)
            row[f"{what}_us_per_vehicle"] = round(best / 5, 1)
        rows.append(row)
    batch_rows = []
    for b in (1, 8, 32):
        best = min(batched(b, max(args.ticks // 4, 50)) for _ in range(args.repeat))
        batch_rows.append(
            {"batch": b, "step_us_per_run_tick": round(best, 1), "step_us_per_vehicle": round(best / 5, 1)}
        )
    meta = {
        "vehicles": 5,
        "obstacles": len(obs),
        "ticks": args.ticks,
        "repeat": args.repeat,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.processor() or platform.machine(),
    }
    if args.json:
        print(json.dumps({"meta": meta, "rows": rows, "batched_step": batch_rows}, indent=2))
        return
    print(f"{meta}")
    print(f"{'n_s':>4} {'perceive µs/tick':>17} {'µs/vehicle':>11} {'step µs/tick':>13} {'µs/vehicle':>11}")
    for r in rows:
        print(
            f"{r['n_sectors']:>4} {r['perceive_us_per_tick']:>17} {r['perceive_us_per_vehicle']:>11}"
            f" {r['step_us_per_tick']:>13} {r['step_us_per_vehicle']:>11}"
        )
    print("whole step with a batch axis of B runs (n_s = 8):")
    for r in batch_rows:
        print(
            f"  B = {r['batch']:>2}: {r['step_us_per_run_tick']:>7} µs per run-tick, "
            f"{r['step_us_per_vehicle']:>6} µs per vehicle-tick"
        )


if __name__ == "__main__":
    main()
