"""Monte Carlo bench (issue 2 §7): many seeds in parallel processes, aggregated metrics."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any, cast

import numpy as np

from swarmgcs.mission.families import scenario
from swarmgcs.mission.family_schema import Family
from swarmgcs.mission.schema import Mission
from swarmgcs.sim.simulator import Policy, simulate

#: Keys of a run's metrics that are labels, not figures to aggregate (a family's run carries its
#: family's name and the parameters drawn for it, issue 12).
_NOT_AGGREGATED = {"reached_goal", "seed", "family", "params"}
#: Drawn parameters a family's summary breaks its runs down by (each value: its own counts).
BREAKDOWN_KEYS = ("shape", "fits")

Task = tuple[Mission, int, "Policy | None"] | tuple[Mission, int, "Policy | None", dict[str, Any]]


def run_one(args: Task) -> dict[str, Any]:
    """Fly one seed; the metrics with the seed added, and the labels of a 4-tuple (a family's
    ``family`` and ``params``) merged in (a process-pool worker). A seed whose world the mission
    cannot fit (issue 12's pre-flight check) is not flown: ``{"seed", "refused": [reasons]}``
    (with the labels)."""
    from swarmgcs.mission.preflight import preflight

    mission, seed, policy = args[:3]
    reasons = preflight(mission, mission.build_world(seed))
    if reasons:
        refused: dict[str, Any] = {"seed": seed, "refused": reasons}
        if len(args) == 4:
            refused.update(args[3])
        return refused
    metrics = simulate(mission, seed, policy).metrics
    metrics["seed"] = seed
    if len(args) == 4:
        metrics.update(args[3])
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


def run_batch(args: tuple[Mission, Sequence[int], Policy | None]) -> list[dict[str, Any]]:
    """Fly seeds together through the batched simulator (issue 13 part 4); each seed's metrics
    as :func:`run_one` gives them (refused seeds too), but ``wall_time_s``: the batch's wall
    time shared evenly among the seeds it flew (a batch has no per-seed clock)."""
    from swarmgcs.mission.preflight import preflight
    from swarmgcs.sim.batch import simulate_batch

    mission, seeds, policy = args
    runs: dict[int, dict[str, Any]] = {}
    for seed in seeds:
        reasons = preflight(mission, mission.build_world(seed))
        if reasons:
            runs[seed] = {"seed": seed, "refused": reasons}
    flown = [s for s in seeds if s not in runs]
    start = time.perf_counter()
    results = simulate_batch(mission, flown, policy)
    share = (time.perf_counter() - start) / max(1, len(flown))
    for seed, r in zip(flown, results, strict=True):
        r.metrics["wall_time_s"] = share
        r.metrics["seed"] = seed
        runs[seed] = r.metrics
    return [runs[s] for s in seeds]


def run_bench(
    mission: Mission,
    seeds: range,
    policy: Policy | None = None,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    batch: int | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Fly every seed in ``seeds`` over ``jobs`` processes; returns ``(summary, runs by seed)``.
    ``batch``: fly the seeds ``batch`` at a time through the batched simulator (the same
    figures; :func:`run_batch`), each batch one process's task."""
    if batch is not None and batch > 1:
        chunks = [(mission, list(seeds[i : i + batch]), policy) for i in range(0, len(seeds), batch)]
        runs = _run_batches(chunks, jobs, progress, len(seeds))
    else:
        runs = _run_tasks([(mission, s, policy) for s in seeds], jobs, progress)
    summary = aggregate(runs)
    summary["seeds"] = [seeds.start, seeds.stop]
    summary["policy"] = policy or mission.transmission.policy
    return summary, runs


def run_family_bench(
    families: Sequence[Family],
    seeds: range,
    policy: Policy | None = None,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    plant: str | None = None,
    transform: Callable[[Mission], Mission] | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Fly every family's mission of every seed in ``seeds`` (issue 12): the missions are drawn
    here, flown over ``jobs`` processes. Returns ``(summary, runs)``; each run carries
    ``family`` and ``params`` (what was drawn), the summary all runs together and, under
    ``families``, each family's own (with ``params`` stats and a breakdown by shape and fit).
    ``plant``: the plant flown instead of the missions' ``plant.model`` (``bench --plant``);
    ``transform``: applied to every drawn mission (``tools/compare_variants.py``'s overrides)."""
    tasks: list[Task] = []
    for family in families:
        for s in seeds:
            sc = scenario(family, s)
            m = (
                sc.mission
                if plant is None
                else replace(sc.mission, plant=replace(sc.mission.plant, model=cast(Any, plant)))
            )
            if transform is not None:
                m = transform(m)
            tasks.append((m, s, policy, {"family": family.family, "params": sc.params}))
    runs = _run_tasks(tasks, jobs, progress)
    summary = aggregate(runs)
    summary["seeds"] = [seeds.start, seeds.stop]
    summary["policy"] = policy or (tasks[0][0].transmission.policy if tasks else "event")
    summary["families"] = {f.family: family_summary([r for r in runs if r["family"] == f.family]) for f in families}
    return summary, runs


def family_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One family's runs: :func:`aggregate`, stats of every numeric drawn parameter, and the run
    counts for each value of :data:`BREAKDOWN_KEYS`."""
    out = aggregate(runs)
    if not runs:
        return out
    params = runs[0]["params"]
    numeric = [k for k, v in params.items() if isinstance(v, (int, float)) and not isinstance(v, bool) and k != "seed"]
    out["params"] = {k: stats(r["params"][k] for r in runs) for k in numeric}
    for key in BREAKDOWN_KEYS:
        groups: dict[str, list[dict[str, Any]]] = {}
        for r in runs:
            groups.setdefault(str(r["params"][key]), []).append(r)
        out[f"by_{key}"] = {
            value: {
                "runs": len(g),
                "runs_reached_goal": sum(1 for r in g if r["reached_goal"]),
                "runs_with_collision": sum(1 for r in g if r["collisions"]["total"] > 0),
            }
            for value, g in sorted(groups.items())
        }
    return out


def _run_tasks(
    tasks: Sequence[Task], jobs: int | None, progress: Callable[[int, int], None] | None
) -> list[dict[str, Any]]:
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(tasks) or 1))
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
    return runs


def _run_batches(
    chunks: Sequence[tuple[Mission, Sequence[int], Policy | None]],
    jobs: int | None,
    progress: Callable[[int, int], None] | None,
    total: int,
) -> list[dict[str, Any]]:
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(chunks) or 1))
    runs: list[dict[str, Any]] = []
    if jobs == 1:
        for chunk in chunks:
            runs += run_batch(chunk)
            if progress:
                progress(len(runs), total)
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for result in pool.map(run_batch, chunks):
                runs += result
                if progress:
                    progress(len(runs), total)
    return runs
