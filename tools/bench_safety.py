"""The safety filter's cost per vehicle-tick (issue 12 part 2: "state the cost per vehicle-tick").

Times :func:`swarmgcs.core.safety.safety_filter` on scenes of N vehicles in a tunnel of radius
R with obstacles, in three regimes:

- ``open``: the vehicles far from everything (the class checks skip every barrier: most ticks);
- ``near``: every vehicle 1.2 m off an obstacle and closing (every barrier built, none binding);
- ``acting``: as ``near`` with commands straight at the obstacles (the projection runs for all).

Side by side in the same run, the article mission's whole control tick (``swarm_step`` with
avoidance, seed 42, five vehicles) is timed, so the figures are also ratios to a tick; this box's
speed varies from one session to the next, the ratios much less. Best of ``--repeat``.

    PYTHONPATH=. python3 tools/bench_safety.py [--ticks 2000] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from swarmgcs.core.safety import SafetyParams, SafetyPlan, safety_filter, safety_init
from swarmgcs.world.tunnel import Tunnel

ROOT = Path(__file__).resolve().parents[1]


def params() -> SafetyParams:
    return SafetyParams(0.5, 0.5, 4.4, 2.0, 0.21, 0.02, 8.8, 4, 12, 0.05, 5.0)


def scene(n: int, regime: str) -> tuple[SafetyPlan, np.ndarray, np.ndarray, np.ndarray]:
    """A grid of ``n`` vehicles 4 m apart in the cross-section of a 20 m bore, 15 obstacles."""
    tunnel = Tunnel((0.0, 0.0, 20.0), (200.0, 0.0, 20.0), 0.0, 20.0, 0.0, 20.0)
    side = int(np.ceil(np.sqrt(n)))
    yz = np.array([(4.0 * (i % side - (side - 1) / 2), 4.0 * (i // side - (side - 1) / 2)) for i in range(n)])
    p = np.column_stack([np.full(n, 50.0), yz[:, 0], 20.0 + yz[:, 1]])
    v = np.tile([1.5, 0.0, 0.0], (n, 1))
    rng = np.random.default_rng(0)
    far = np.column_stack([rng.uniform(120, 190, 15), rng.uniform(-8, 8, 15), 20 + rng.uniform(-8, 8, 15)])
    if regime == "open":
        centres = far
        u = np.tile([0.2, 0.0, 0.0], (n, 1))
    else:  # an obstacle 1.2 m (surface) ahead of each of the first vehicles
        ahead = p[: min(n, 15)] + [1.0 + 0.5 + 1.2, 0.0, 0.0]
        centres = np.vstack([ahead, far[: max(0, 15 - len(ahead))]])
        u = np.tile([0.2 if regime == "near" else 4.0, 0.0, 0.0], (n, 1))
    plan = SafetyPlan.build(params(), tunnel, centres, np.full(len(centres), 1.0))
    if regime == "near":  # moving away from the obstacle: every barrier is built, none binds
        v = np.tile([-0.5, 0.0, 0.0], (n, 1))
    return plan, p, v, u


def time_filter(n: int, regime: str, ticks: int, repeat: int) -> tuple[float, float]:
    plan, p, v, u = scene(n, regime)
    state = safety_init(p, u)
    assert plan.tunnel is not None
    closest = plan.tunnel.closest(p)  # the swarm step has it already
    acted = 0.0
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(ticks):
            _, out = safety_filter(plan, state, p, v, u, u, None, closest)
        best = min(best, time.process_time() - t0)
        acted = float(out.acted.mean())
    return best / ticks * 1e6, acted


def time_swarm_tick(ticks: int, repeat: int) -> float:
    """µs per ``swarm_step`` of the article's mission (seed 42), the vehicles at staging."""
    from swarmgcs.core.swarm import SwarmPlan, swarm_init, swarm_step
    from swarmgcs.mission import load_mission

    m = load_mission(ROOT / "missions" / "tunnel.yaml")
    world = m.build_world(42)
    p = np.array([v.staging_m for v in m.vehicles], dtype=float)
    v = np.zeros_like(p)
    plan = SwarmPlan.build(m, world, p[m.leader_index])
    best = float("inf")
    for _ in range(repeat):
        state = swarm_init(len(p), plan)
        t0 = time.process_time()
        for k in range(ticks):
            state, _ = swarm_step(state, plan, p, v, k * m.dt_s)
        best = min(best, time.process_time() - t0)
    return best / ticks * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tick_us = time_swarm_tick(args.ticks, args.repeat)
    rows = []
    for n in (5, 25):
        for regime in ("open", "near", "acting"):
            us, acted = time_filter(n, regime, args.ticks, args.repeat)
            rows.append(
                {
                    "vehicles": n,
                    "regime": regime,
                    "us_per_tick": round(us, 1),
                    "us_per_vehicle_tick": round(us / n, 2),
                    "share_of_a_5_vehicle_swarm_tick": round(us / tick_us, 3),
                    "vehicles_acted_on": acted,
                }
            )
    out = {"machine": platform.machine(), "python": platform.python_version(), "swarm_tick_us": round(tick_us, 1)}
    out["rows"] = rows
    if args.json:
        print(json.dumps(out))
        return
    print(f"swarm_step, the article's mission (5 vehicles): {tick_us:.0f} µs a tick ({out['machine']})")
    print(f"{'N':>3} {'regime':>7} {'µs/tick':>9} {'µs/veh-tick':>12} {'× a tick':>9} {'acted':>6}")
    for r in rows:
        print(
            f"{r['vehicles']:>3} {r['regime']:>7} {r['us_per_tick']:>9} {r['us_per_vehicle_tick']:>12} "
            f"{r['share_of_a_5_vehicle_swarm_tick']:>9} {r['vehicles_acted_on']:>6.2f}"
        )


if __name__ == "__main__":
    main()
