#!/usr/bin/env python3
"""The batched simulator's throughput against the single-run simulator's, side by side (issue 13).

Flies the same seeds twice in this one process (one core): one after another with
``simulate`` (the single-run ``sim``), then together with ``simulate_batch`` in batches of
``--batch``; reports runs per CPU second of each, their ratio, the minutes the measurement took,
and whether every seed's metrics (all but ``wall_time_s``) came out identical. CPU time, not the
wall clock: the box is shared, and a ratio measured in one run is what counts (rule 7).
``--single K`` flies only K of the seeds (evenly spaced) single-run, for a big batch whose
single-run half would take too long: the ratio is then of the two rates, runs per CPU second,
and the identity is checked on those K seeds.

    python tools/bench_batch_speed.py missions/tunnel.yaml --seeds 10000:10016 --batch 16
    python tools/bench_batch_speed.py missions/tunnel.yaml --seeds 10000:10064 --batch 64 --single 16
    python tools/bench_batch_speed.py missions/tunnel.yaml --seeds 10000:10032 --batch 32 --single 4 --method apf-astar
    python tools/bench_batch_speed.py --kernels   # the batched pieces alone, B = 1 ... 256
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarmgcs.mission import load_mission  # noqa: E402
from swarmgcs.sim.batch import simulate_batch  # noqa: E402
from swarmgcs.sim.simulator import simulate  # noqa: E402


def _strip(m: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in m.items() if k != "wall_time_s"}


def kernels(mission: Any, sizes: list[int], n: int = 2000) -> list[dict[str, float]]:
    """CPU µs a call of the two batched pieces, ``plant_step`` and ``aetipc_step``, on batches
    of ``sizes`` seeds (random inputs, the mission's plant and law): what a tick over ``(B, N, ·)``
    arrays costs against one seed's, where Python overhead dominates."""
    import numpy as np

    from swarmgcs.core.aetipc import aetipc_step
    from swarmgcs.core.dynamics import plant_step
    from swarmgcs.sim.batch import stack_tree
    from swarmgcs.sim.simulator import start_flight

    flight, body = start_flight(mission, 0)
    rng = np.random.default_rng(0)
    out = []
    for b in sizes:
        plants = stack_tree([body] * b)
        n_v = body.p.shape[-2]
        u = rng.normal(size=(b, n_v, 3))
        c0 = time.process_time()
        for _ in range(n):
            plant_step(plants, flight.model, u, flight.step_s, flight.wind_mps)
        plant_us = (time.process_time() - c0) / n * 1e6
        ctrl = stack_tree([flight.state.controller] * b)
        v = rng.normal(size=(b, n_v, 3))
        d_obs = np.ones((b, n_v))
        c0 = time.process_time()
        for k in range(n):
            aetipc_step(ctrl, u, u, v, d_obs, k * mission.dt_s, 0.5, flight.plan.params)
        law_us = (time.process_time() - c0) / n * 1e6
        out.append({"batch": b, "plant_step_us": plant_us, "aetipc_step_us": law_us})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path, nargs="?", default=Path("missions/tunnel.yaml"))
    ap.add_argument("--seeds", default="10000:10008", help="half-open range A:B")
    ap.add_argument("--batch", type=int, default=None, help="seeds a batch (default: all of them)")
    ap.add_argument("--time-limit-s", type=float, default=None, help="cut every flight short (s)")
    ap.add_argument(
        "--method", choices=["aetipc", "apf-astar"], default=None, help="the method flown (default: the mission's)"
    )
    ap.add_argument(
        "--single",
        type=int,
        default=None,
        help="fly only this many of the seeds (evenly spaced) single-run: the single-run rate from "
        "them, and the identity checked on them (default: all seeds)",
    )
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--kernels",
        action="store_true",
        help="instead: µs a call of plant_step and aetipc_step on batches of 1, 8, 64, 256 seeds",
    )
    args = ap.parse_args()
    a, b = (int(x) for x in args.seeds.split(":"))
    seeds = list(range(a, b))
    mission = load_mission(args.mission)
    from dataclasses import replace

    if args.time_limit_s is not None:
        mission = replace(mission, control=replace(mission.control, time_limit_s=args.time_limit_s))
    if args.method is not None:
        mission = replace(mission, control=replace(mission.control, method=args.method.replace("-", "_")))
    if args.kernels:
        rows = kernels(mission, [1, 8, 64, 256])
        for r in rows:
            size = int(r["batch"])
            print(
                json.dumps(r)
                if args.json
                else f"B={size:4d}: plant_step {r['plant_step_us']:6.0f} us ({r['plant_step_us'] / size:5.1f} a seed), "
                f"aetipc_step {r['aetipc_step_us']:6.0f} us ({r['aetipc_step_us'] / size:5.1f} a seed)"
            )
        return 0
    size = args.batch or len(seeds)
    simulate(mission, seeds[0])  # warm-up: imports, caches
    wall0 = time.perf_counter()
    c0 = time.process_time()
    count = len(seeds) if args.single is None else max(1, min(args.single, len(seeds)))
    sampled = [seeds[round(i * (len(seeds) - 1) / max(count - 1, 1))] for i in range(count)] if count > 1 else seeds[:1]
    sampled = sorted(set(sampled))
    single = {s: _strip(simulate(mission, s).metrics) for s in sampled}
    c1 = time.process_time()
    batched: dict[int, dict[str, Any]] = {}
    for i in range(0, len(seeds), size):
        part = seeds[i : i + size]
        batched.update({s: _strip(r.metrics) for s, r in zip(part, simulate_batch(mission, part), strict=True)})
    c2 = time.process_time()
    differ = [s for s in sampled if single[s] != batched[s]]
    single_cpu, batch_cpu = c1 - c0, c2 - c1
    single_rate, batch_rate = len(sampled) / single_cpu, len(seeds) / batch_cpu
    out = {
        "mission": str(args.mission),
        "method": mission.control.method,
        "seeds": [a, b],
        "batch": size,
        "single_seeds": len(sampled),
        "single_cpu_s": single_cpu,
        "batch_cpu_s": batch_cpu,
        "single_runs_per_cpu_s": single_rate,
        "batch_runs_per_cpu_s": batch_rate,
        "ratio": batch_rate / single_rate,
        "identical": not differ,
        "compared": len(sampled),
        "differ": differ,
        "minutes": (time.perf_counter() - wall0) / 60.0,
        "machine": f"{platform.machine()} {platform.processor() or ''} python {platform.python_version()}".strip(),
    }
    verdict = f"identical for all {len(sampled)} seeds flown both ways" if not differ else f"DIFFER for seeds {differ}"
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{len(seeds)} seeds {a}:{b}, batches of {size}: single-run {len(sampled)} seeds {single_cpu:.1f} s CPU "
            f"({single_rate:.3f} runs/s), batched {len(seeds)} seeds {batch_cpu:.1f} s CPU "
            f"({batch_rate:.3f} runs/s): {out['ratio']:.2f}x; metrics "
            f"{verdict}; "
            f"{out['minutes']:.1f} min"
        )
    return 0 if not differ else 1


if __name__ == "__main__":
    sys.exit(main())
