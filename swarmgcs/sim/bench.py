"""Monte Carlo bench (issue 2 §7): many seeds in parallel processes, aggregated metrics."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from swarmgcs.mission.schema import Mission
from swarmgcs.sim.simulator import Policy, simulate

#: Keys of a run's metrics that are labels, not figures to aggregate.
_NOT_AGGREGATED = {"reached_goal", "seed"}


def run_one(args: tuple[Mission, int, Policy | None]) -> dict[str, Any]:
    """Fly one seed; the metrics with the seed added (a process-pool worker). A seed whose world
    the mission cannot fit (issue 12's pre-flight check) is not flown: ``{"seed", "refused":
    [reasons]}``."""
    from swarmgcs.mission.preflight import preflight

    mission, seed, policy = args
    reasons = preflight(mission, mission.build_world(seed))
    if reasons:
        return {"seed": seed, "refused": reasons}
    metrics = simulate(mission, seed, policy).metrics
    metrics["seed"] = seed
    return metrics


def stats(values: Iterable[float | int | None]) -> dict[str, float | int | None]:
    """``{median, p90, min, max}`` over the defined values (None where there are none)."""
    vals = np.array([v for v in values if v is not None], dtype=float)
    if vals.size == 0:
        return {"median": None, "p90": None, "min": None, "max": None, "defined": 0}
    out: dict[str, float | int | None] = {
        "median": float(np.median(vals)),
        "p90": float(np.percentile(vals, 90)),
        "min": float(vals.min()),
        "max": float(vals.max()),
    }
    out["defined"] = int(vals.size)
    return out


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The bench contract: run counts, and stats of every numeric sim key (collisions nested)
    over the runs flown; ``runs`` counts every seed, ``runs_refused`` those the pre-flight check
    refused (not flown, in no other figure)."""
    refused = sum(1 for r in runs if "refused" in r)
    runs = [r for r in runs if "refused" not in r]
    out: dict[str, Any] = {
        "runs": len(runs) + refused,
        "runs_flown": len(runs),
        "runs_refused": refused,
        "runs_reached_goal": sum(1 for r in runs if r["reached_goal"]),
        "runs_with_collision": sum(1 for r in runs if r["collisions"]["total"] > 0),
    }
    if not runs:
        return out
    for key, value in runs[0].items():
        if key in _NOT_AGGREGATED:
            continue
        if isinstance(value, dict):
            out[key] = {sub: stats(r[key][sub] for r in runs) for sub in value}
        elif isinstance(value, (int, float)) or value is None:
            out[key] = stats(r.get(key) for r in runs)
    return out


def run_bench(
    mission: Mission,
    seeds: range,
    policy: Policy | None = None,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Fly every seed in ``seeds`` over ``jobs`` processes; returns ``(summary, runs by seed)``."""
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(seeds) or 1))
    tasks = [(mission, s, policy) for s in seeds]
    runs: list[dict[str, Any]] = []
    if jobs == 1:
        for task in tasks:
            runs.append(run_one(task))
            if progress:
                progress(len(runs), len(tasks))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for result in pool.map(run_one, tasks, chunksize=max(1, len(tasks) // (8 * jobs))):
                runs.append(result)
                if progress:
                    progress(len(runs), len(tasks))
    summary = aggregate(runs)
    summary["seeds"] = [seeds.start, seeds.stop]
    summary["policy"] = policy or mission.transmission.policy
    return summary, runs
