#!/usr/bin/env python3
"""The batched simulator's throughput against the single-run simulator's, side by side (issue 13).

Flies the same seeds twice in this one process (one core): one after another with
``simulate`` (the single-run ``sim``), then together with ``simulate_batch`` in batches of
``--batch``; reports runs per CPU second of each, their ratio, the minutes the measurement took,
and whether every seed's metrics (all but ``wall_time_s``) came out identical. CPU time, not the
wall clock: the box is shared, and a ratio measured in one run is what counts (rule 7).

    python tools/bench_batch_speed.py missions/tunnel.yaml --seeds 10000:10016 --batch 16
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
    if args.time_limit_s is not None:
        from dataclasses import replace

        mission = replace(mission, control=replace(mission.control, time_limit_s=args.time_limit_s))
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
    single = [_strip(simulate(mission, s).metrics) for s in seeds]
    c1 = time.process_time()
    batched: list[dict[str, Any]] = []
    for i in range(0, len(seeds), size):
        batched += [_strip(r.metrics) for r in simulate_batch(mission, seeds[i : i + size])]
    c2 = time.process_time()
    differ = [s for s, x, y in zip(seeds, single, batched, strict=True) if x != y]
    single_cpu, batch_cpu = c1 - c0, c2 - c1
    out = {
        "mission": str(args.mission),
        "seeds": [a, b],
        "batch": size,
        "single_cpu_s": single_cpu,
        "batch_cpu_s": batch_cpu,
        "single_runs_per_cpu_s": len(seeds) / single_cpu,
        "batch_runs_per_cpu_s": len(seeds) / batch_cpu,
        "ratio": single_cpu / batch_cpu,
        "identical": not differ,
        "differ": differ,
        "minutes": (time.perf_counter() - wall0) / 60.0,
        "machine": f"{platform.machine()} {platform.processor() or ''} python {platform.python_version()}".strip(),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{len(seeds)} seeds {a}:{b}, batches of {size}: single-run {single_cpu:.1f} s CPU "
            f"({out['single_runs_per_cpu_s']:.3f} runs/s), batched {batch_cpu:.1f} s CPU "
            f"({out['batch_runs_per_cpu_s']:.3f} runs/s): {out['ratio']:.2f}x; metrics "
            f"{'identical for every seed' if not differ else f'DIFFER for seeds {differ}'}; "
            f"{out['minutes']:.1f} min"
        )
    return 0 if not differ else 1


if __name__ == "__main__":
    sys.exit(main())
