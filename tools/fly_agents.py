#!/usr/bin/env python3
"""Distributed mode on one machine (issue 6): one emulator process + one ``swarmgcs agent`` per
vehicle on loopback, the tunnel mission; optionally SIGKILL the leader's agent mid-tunnel.

Reports per run: goal, collisions (each agent's view), the followers' pooled formation error p50
against ``swarmgcs sim`` on the same seed, tick misses, and with ``--kill-leader-at F`` the
election latency measured from the bus by an independent Zenoh session (mission s from the
leader's last sample to the first sample another vehicle sends with the leader flag).

    PYTHONPATH=. python3 tools/fly_agents.py --runs 3 --speedup 2 [--kill-leader-at 0.35] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarmgcs.mission import load_mission  # noqa: E402
from swarmgcs.runtime.local_swarm import (  # noqa: E402
    BusListener,
    LocalSwarm,
    election_latency_s,
    pooled_follower_errors,
)
from swarmgcs.sim.simulator import simulate  # noqa: E402


def one_run(mission_path: Path, speedup: float, seed: int, kill_at: float | None, out: Path) -> dict:
    mission = load_mission(mission_path)
    world = mission.build_world(seed)
    ids = [v.id for v in mission.vehicles]
    leader = mission.formation.leader_id
    offset = random.randrange(50, 90) * 100 + random.randrange(50, 99)
    load_before = os.getloadavg()[0]
    t0 = time.monotonic()
    swarm = LocalSwarm(mission_path, ids, speedup, offset, out, seed)
    listener = BusListener(swarm.endpoints(), mission.bus.swarm)
    try:
        if kill_at is not None:
            while time.monotonic() - t0 < 400:
                lead = [s for s in listener.snapshot()[-60:] if s.vehicle_id == leader]
                if lead and float(world.tunnel.closest(np.array(lead[-1].p_m)).t) > kill_at:
                    break
                time.sleep(0.05)
            os.kill(swarm.agents[leader].pid, signal.SIGKILL)
            swarm.agents.pop(leader).wait(10)
        res = swarm.wait(600)
        samples = listener.snapshot()
    finally:
        listener.close()
        swarm.close()
    # A vehicle whose agent left no trajectory (it failed early) is reported, not pooled.
    missing = tuple(v for v in ids if not (out / f"uav{v}" / "trajectory.npz").exists())
    skip = ((leader,) if kill_at is not None else ()) + missing
    ok = {vid: (rc == 0 and m is not None and m["reached_goal"]) for vid, (rc, m, _e) in res.items()}
    out_run = {
        "all_reached_goal": all(ok.values()),
        "collisions": sum(m["collisions"]["total"] for _, m, _ in res.values() if m),
        "follower_p50_m": float(np.percentile(pooled_follower_errors(mission, world, out, skip), 50)),
        "tick_misses": sum(m["control_tick_misses"] for _, m, _ in res.values() if m),
        "elections": {vid: m["elections"] for vid, (_, m, _) in res.items() if m},
        "wall_s": time.monotonic() - t0,
        "load_avg_1min_before": load_before,
        "load_avg_1min_after": os.getloadavg()[0],
        "errors": {vid: e.strip().splitlines()[-1] for vid, (rc, _m, e) in res.items() if rc != 0 and e.strip()},
        "no_trajectory": list(missing),
    }
    if kill_at is not None:
        el = election_latency_s(samples, leader)
        out_run["new_leader"], out_run["election_latency_s"] = el if el else (None, None)
    return out_run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "tunnel.yaml")
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--speedup", type=float, default=2.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument(
        "--kill-leader-at",
        type=float,
        default=None,
        metavar="F",
        help="SIGKILL the leader's agent once it is past this fraction of the centreline",
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    sim = simulate(load_mission(args.mission), args.seed).metrics["formation_error_p50_m"]
    runs = []
    for i in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="fly_agents_") as tmp:
            r = one_run(args.mission, args.speedup, args.seed, args.kill_leader_at, Path(tmp))
            if not r["all_reached_goal"]:  # keep the logs of a failed run
                r["kept_logs"] = shutil.copytree(tmp, tempfile.mkdtemp(prefix="fly_agents_failed_"), dirs_exist_ok=True)
        runs.append(r)
        if not args.json:
            print(
                f"run {i + 1}: goal {r['all_reached_goal']}, collisions {r['collisions']}, follower p50 "
                f"{r['follower_p50_m']:.3f} m (sim {sim:.3f}), tick misses {r['tick_misses']}"
                + (
                    f", new leader {r['new_leader']} after {r['election_latency_s']:.3f} s"
                    if args.kill_leader_at is not None and r.get("new_leader")
                    else ""
                )
                + f", {r['wall_s']:.0f} s wall, load {r['load_avg_1min_before']:.1f}→{r['load_avg_1min_after']:.1f}"
                + (f", errors {r['errors']}" if r["errors"] else "")
                + (f", logs kept in {r['kept_logs']}" if r.get("kept_logs") else ""),
                flush=True,
            )
    summary = {
        "speedup": args.speedup,
        "seed": args.seed,
        "runs": args.runs,
        "sim_follower_p50_m": sim,
        "median_follower_p50_m": statistics.median(r["follower_p50_m"] for r in runs),
        "runs_all_reached_goal": sum(r["all_reached_goal"] for r in runs),
        "runs_with_collision": sum(r["collisions"] > 0 for r in runs),
        "all_runs": runs,
    }
    if args.kill_leader_at is not None:
        lat = [r["election_latency_s"] for r in runs if r.get("election_latency_s") is not None]
        summary["median_election_latency_s"] = statistics.median(lat) if lat else None
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"median follower p50 {summary['median_follower_p50_m']:.3f} m vs sim {sim:.3f} m; "
            f"{summary['runs_all_reached_goal']}/{args.runs} runs reached the goal, "
            f"{summary['runs_with_collision']} with a collision"
            + (
                f"; median election latency {summary['median_election_latency_s']:.3f} s"
                if summary.get("median_election_latency_s") is not None
                else ""
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
