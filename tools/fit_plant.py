#!/usr/bin/env python3
"""Fit the plant (delay, rate limit, lag, gain, drag, bias) to a flight (issue 11).

SOURCE is a recording folder in the shared real-SITL layout (raw/setpoints.csv.gz,
raw/local_position_ned.csv.gz, runs.json) or one or more .tlog files (fitted jointly). Only the
stretches where acceleration setpoints were streamed are used; see swarmgcs/sim/plant_fit.py.

    python tools/fit_plant.py ../shared/reference/real-sitl/px4-sih-1.16
    python tools/fit_plant.py run/vehicle*.tlog --json --name px4_refit
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarmgcs.sim.plant_fit import PlantFit, fit_plant, load_recording, load_tlog  # noqa: E402


def table(fit: PlantFit) -> str:
    def j(x: float) -> str:
        return "none" if math.isinf(x) else f"{x:g}"

    h, z = fit.horizontal, fit.vertical
    rows = [("", "horizontal (N+E)", "vertical (D)"),
            ("delay s", f"{h.delay_s:.2f}", f"{z.delay_s:.2f}"),
            ("jerk m/s³", j(h.jerk_mps3), j(z.jerk_mps3)),
            ("tau s", f"{h.tau_s:.3f}", f"{z.tau_s:.3f}"),
            ("gain", f"{h.gain:.3f}", f"{z.gain:.3f}"),
            ("drag 1/s", f"{h.drag_per_s:.3f}", f"{z.drag_per_s:.3f}"),
            ("quad drag 1/m", f"{h.drag_quad_per_m:.4f}", f"{z.drag_quad_per_m:.4f}"),
            ("bias m/s² (NED, + sinks)", "-", f"{z.intercept_mps2:+.3f}"),
            ("R²", " / ".join(f"{k} {v:.3f}" for k, v in h.r2.items()), f"D {z.r2['D']:.3f}"),
            ("RMSE m/s²", " / ".join(f"{k} {v:.3f}" for k, v in h.rmse_mps2.items()), f"D {z.rmse_mps2['D']:.3f}")]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    lines = [f"{a:<{w0}}  {b:<{w1}}  {c}" for a, b, c in rows]
    lines.append(f"{fit.n_windows} windows, {fit.fitted_s:.0f} s fitted ({', '.join(fit.series)})")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", nargs="+", type=Path, help="a recording folder, or .tlog files")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--name", default="fitted", help="the PlantModel's name")
    ap.add_argument("--runs", help="recording folder: fit only these runs (comma-separated names, e.g. step)")
    ap.add_argument("--max-gap", type=float, default=0.5, help="longest setpoint gap inside a window (s)")
    ap.add_argument("--max-accel", type=float, default=float("inf"),
                    help="leave out windows commanding more than this on an axis group (m/s²)")
    ap.add_argument("--sysid", type=int, help="tlog: the vehicle's system id (default: the most telemetry)")
    a = ap.parse_args()
    series = []
    for src in a.source:
        if src.is_dir():
            series.append(load_recording(str(src), a.runs.split(",") if a.runs else None))
        elif src.suffix == ".tlog":
            series.append(load_tlog(str(src), a.sysid))
        else:
            ap.error(f"{src}: neither a recording folder nor a .tlog")
    try:
        fit = fit_plant(series, name=a.name, max_gap_s=a.max_gap, max_accel_mps2=a.max_accel)
    except ValueError as exc:
        print(f"fit_plant: {exc}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(fit.as_dict()))
    else:
        print(table(fit))
    return 0


if __name__ == "__main__":
    sys.exit(main())
