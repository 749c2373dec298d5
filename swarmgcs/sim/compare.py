"""The article's comparison (§3.3, issue 13 part 2): every seed flown with AETIPC and with the
APF-A* baseline, the article's table for both side by side, and the figures of both.

The runs are the bench's (:func:`swarmgcs.sim.bench.run_bench`, once per method, same seeds, same
worlds); this module only reduces them. Each table figure is defined in :data:`ROWS` and in
docs/decisions.md ("Issue 13 part 2"); :data:`ARTICLE` holds the article's own values of each.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from swarmgcs.mission.schema import Mission
from swarmgcs.sim.bench import run_bench

#: The two methods, in the table's order: the mission's ``control.method`` values.
METHODS = ("aetipc", "apf_astar")
LABELS = {"aetipc": "AETIPC", "apf_astar": "APF-A*"}

#: The article's own figures, (AETIPC, APF-A*). Source: §3.3.1 (λ, τ_c: "−0.1341", "−0.0029",
#: "7.46 s", "339.42 s"), §3.3.3 (local minima "0.15" vs "3.2 instances/min"; success "≈98 %" vs
#: "75 %", collisions per run "median of 3.2" vs "≈0.2", minimum obstacle distance "averaged ≈1.2
#: m" vs "0.7 m"), Fig. 12's text (E_form median 4.46 vs 12.74 m, p90 5.85 vs 17.01 m).
ARTICLE: dict[str, tuple[float, float]] = {
    "success_pct": (98.0, 75.0),
    "collisions_median": (0.2, 3.2),
    "min_obstacle_clearance_mean_m": (1.2, 0.7),
    "e_form_median_m": (4.46, 12.74),
    "e_form_p90_m": (5.85, 17.01),
    "lyapunov_exponent_median": (-0.1341, -0.0029),
    "tau_c_s": (7.46, 339.42),
    "local_minimum_per_min_mean": (0.15, 3.2),
}

#: The table's rows: (key, label, format). The article's rows first, then context.
ROWS: tuple[tuple[str, str, str], ...] = (
    ("success_pct", "collision-avoidance success: runs with no contact (%)", "{:.1f}"),
    ("collisions_median", "contacts per run, median", "{:.1f}"),
    ("collisions_mean", "contacts per run, mean", "{:.2f}"),
    ("min_obstacle_clearance_mean_m", "minimum obstacle clearance, mean over runs (m)", "{:.2f}"),
    ("e_form_median_m", "E_form (per-run mean error), median over runs (m)", "{:.2f}"),
    ("e_form_p90_m", "E_form, 90th percentile over runs (m)", "{:.2f}"),
    ("lyapunov_exponent_median", "Lyapunov exponent λ, first 20 s, median over runs (1/s)", "{:.4f}"),
    ("tau_c_s", "τ_c = −1/λ of that median (s)", "{:.2f}"),
    ("lyapunov_exponent_flight_median", "λ fitted over the whole flight, median over runs (1/s)", "{:.4f}"),
    ("local_minimum_per_min_mean", "local-minimum events (stays ≥ 1 s) per minute, mean over runs", "{:.2f}"),
    ("local_minimum_entries_per_min_mean", "entries into the local-minimum state per minute, mean", "{:.2f}"),
    ("follower_p50_median_m", "follower error p50, median over runs (m)", "{:.2f}"),
    ("follower_p90_median_m", "follower error p90, median over runs (m)", "{:.2f}"),
    ("reached_goal_pct", "runs that reached the goal (%)", "{:.1f}"),
    ("mission_time_median_s", "mission time, median (s)", "{:.1f}"),
    ("setpoint_rate_median_hz", "setpoints per vehicle per second, median", "{:.1f}"),
)

#: What :func:`compare` keeps of each run in ``compare.json`` (the whole run goes to ``runs.jsonl``).
PER_RUN_KEYS = (
    "seed",
    "reached_goal",
    "mission_time_s",
    "min_obstacle_clearance_m",
    "formation_error_mean_m",
    "formation_error_p50_m",
    "formation_error_p90_m",
    "lyapunov_exponent",
    "lyapunov_exponent_initial",
    "local_minimum_events",
    "local_minimum_entries",
    "setpoint_rate_hz",
)

Progress = Callable[[str, int, int], None]


def _defined(runs: Sequence[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([r[key] for r in runs if r.get(key) is not None], dtype=float)


def _median(x: np.ndarray) -> float | None:
    return float(np.median(x)) if x.size else None


def local_minimum_rate(run: dict[str, Any], key: str = "local_minimum_events") -> float | None:
    """A run's local-minimum events (or ``key``: ``local_minimum_entries``) per minute of its
    mission time (None if it flew none)."""
    t = run.get("mission_time_s") or 0.0
    return 60.0 * run[key] / t if t > 0 and key in run else None


def table_figures(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One method's table figures (:data:`ROWS`) over its flown ``runs``; None where undefined."""
    runs = [r for r in runs if "refused" not in r]
    n = len(runs)
    contacts = np.array([r["collisions"]["total"] for r in runs], dtype=float)
    e_form = _defined(runs, "formation_error_mean_m")
    clearance = _defined(runs, "min_obstacle_clearance_m")
    lam = _median(_defined(runs, "lyapunov_exponent_initial"))
    rates = np.array([x for x in map(local_minimum_rate, runs) if x is not None], dtype=float)
    entries = [local_minimum_rate(r, "local_minimum_entries") for r in runs]
    entry_rates = np.array([x for x in entries if x is not None], dtype=float)
    pct = (lambda k: 100.0 * k / n) if n else (lambda k: None)
    return {
        "runs_flown": n,
        "success_pct": pct(int((contacts == 0).sum())),
        "collisions_median": _median(contacts),
        "collisions_mean": float(contacts.mean()) if n else None,
        "min_obstacle_clearance_mean_m": float(clearance.mean()) if clearance.size else None,
        "e_form_median_m": _median(e_form),
        "e_form_p90_m": float(np.percentile(e_form, 90)) if e_form.size else None,
        "lyapunov_exponent_median": lam,
        "tau_c_s": -1.0 / lam if lam is not None and lam < 0 else None,
        "lyapunov_exponent_flight_median": _median(_defined(runs, "lyapunov_exponent")),
        "local_minimum_per_min_mean": float(rates.mean()) if rates.size else None,
        "local_minimum_entries_per_min_mean": float(entry_rates.mean()) if entry_rates.size else None,
        "follower_p50_median_m": _median(_defined(runs, "formation_error_p50_m")),
        "follower_p90_median_m": _median(_defined(runs, "formation_error_p90_m")),
        "reached_goal_pct": pct(sum(1 for r in runs if r["reached_goal"])),
        "mission_time_median_s": _median(_defined(runs, "mission_time_s")),
        "setpoint_rate_median_hz": _median(_defined(runs, "setpoint_rate_hz")),
    }


def lyapunov_band(runs: Sequence[dict[str, Any]]) -> dict[str, list[float | int]]:
    """Over the runs still flying at each second: ``t_s``, the median, p10 and p90 of their
    ``lyapunov_v_1hz`` and how many there are (``runs``); Fig. 4's curve and band."""
    series = [r["lyapunov_v_1hz"] for r in runs if r.get("lyapunov_v_1hz")]
    length = max((len(s) for s in series), default=0)
    out: dict[str, list[float | int]] = {"t_s": [], "median": [], "p10": [], "p90": [], "runs": []}
    for k in range(length):
        vals = np.array([s[k] for s in series if len(s) > k], dtype=float)
        p10, p50, p90 = np.percentile(vals, [10, 50, 90])
        for key, x in (("t_s", float(k)), ("median", p50), ("p10", p10), ("p90", p90), ("runs", len(vals))):
            out[key].append(float(x) if key != "runs" else int(x))
    return out


def _per_run(run: dict[str, Any]) -> dict[str, Any]:
    out = {k: run.get(k) for k in PER_RUN_KEYS}
    out["collisions"] = run["collisions"]["total"]
    out["local_minimum_per_min"] = local_minimum_rate(run)
    return out


def compare(
    mission: Mission,
    seeds: range,
    jobs: int | None = None,
    progress: Progress | None = None,
    plant: str | None = None,
    batch: int | None = None,
) -> tuple[dict[str, Any], dict[str, list[dict[str, Any]]]]:
    """Fly every seed with each of :data:`METHODS` (the bench's runs and pool); returns
    ``(comparison, runs by method)``. ``plant``: flown instead of the mission's ``plant.model``;
    ``batch``: seeds flown at a time by the batched simulator (the same runs, issue 13 part 4).
    ``progress(method, done, total)`` as each method's runs finish."""
    if plant is not None:
        mission = replace(mission, plant=replace(mission.plant, model=cast(Any, plant)))
    start = time.perf_counter()
    out: dict[str, Any] = {"mission": mission.name, "seeds": [seeds.start, seeds.stop], "plant": mission.plant_name()}
    out["methods"], runs = {}, {}
    for method in METHODS:
        m = replace(mission, control=replace(mission.control, method=cast(Any, method)))
        report = (lambda d, t, name=method: progress(name, d, t)) if progress else None
        summary, runs[method] = run_bench(m, seeds, None, jobs, report, batch)
        flown = [r for r in runs[method] if "refused" not in r]
        out["methods"][method] = {
            "table": table_figures(flown),
            "runs_refused": summary["runs_refused"],
            "lyapunov_band": lyapunov_band(flown),
            "runs": [_per_run(r) for r in flown],
            "summary": summary,
        }
    out["article"] = {k: dict(zip(METHODS, v, strict=True)) for k, v in ARTICLE.items()}
    out["wall_time_s"] = time.perf_counter() - start
    return out, runs


def _cell(key: str, value: float | None, fmt: str) -> str:
    return "—" if value is None else fmt.format(value)


def markdown_table(comparison: dict[str, Any]) -> str:
    """The article's table for both methods side by side, the article's own values last."""
    tables = [comparison["methods"][m]["table"] for m in METHODS]
    head = " | ".join(LABELS[m] for m in METHODS)
    lines = [
        f"| metric | {head} | article {LABELS[METHODS[0]]} | article {LABELS[METHODS[1]]} |",
        "|---|---:|---:|---:|---:|",
    ]
    for key, label, fmt in ROWS:
        ours = [_cell(key, t.get(key), fmt) for t in tables]
        art = [_cell(key, v, fmt) for v in ARTICLE.get(key, (None, None))]
        lines.append(f"| {label} | {' | '.join(ours)} | {' | '.join(art)} |")
    return "\n".join(lines) + "\n"


def markdown_report(comparison: dict[str, Any]) -> str:
    """``compare.md``: what was flown, the table, the figures' files."""
    c = comparison
    flown = ", ".join(f"{LABELS[m]} {c['methods'][m]['table']['runs_flown']} flown" for m in METHODS)
    return (
        f"# {c['mission']}: AETIPC vs APF-A*\n\n"
        f"Seeds {c['seeds'][0]}:{c['seeds'][1]} ({flown}), plant {c['plant']}, "
        f"{c['wall_time_s']:.0f} s wall time.\n\n"
        + markdown_table(c)
        + "\nFigures: `lyapunov.png` (Fig. 4), `formation_error_cdf.png` (Fig. 12), "
        "`collision_risk.png` (Fig. 11), `local_minimum_rate.png`. Definitions: docs/decisions.md, "
        '"Issue 13 part 2".\n'
    )


def write_comparison(
    comparison: dict[str, Any], runs: dict[str, list[dict[str, Any]]], mission: Mission, out: Path
) -> list[str]:
    """Write ``compare.json``, ``compare.md``, ``runs.jsonl`` (every run, with its ``method``) and
    the figures into ``out``; returns the files written."""
    from swarmgcs.sim.compare_plots import write_compare_plots

    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.json").write_text(json.dumps(comparison, indent=1) + "\n")
    (out / "compare.md").write_text(markdown_report(comparison))
    with open(out / "runs.jsonl", "w") as fh:
        for method in METHODS:
            for r in runs[method]:
                fh.write(json.dumps({"method": method, **r}) + "\n")
    flown = {m: [r for r in runs[m] if "refused" not in r] for m in METHODS}
    figures = write_compare_plots(comparison, flown, mission, out)
    return ["compare.json", "compare.md", "runs.jsonl", *figures]
