#!/usr/bin/env python3
"""Fit the plant (delay, rate limit, lag, gain, drag, bias) to a flight (issue 11).

SOURCE is a recording folder in the shared real-SITL layout (raw/setpoints.csv.gz,
raw/local_position_ned.csv.gz, runs.json) or one or more .tlog files (fitted jointly). Only the
stretches where acceleration setpoints were streamed are used; see swarmgcs/sim/plant_fit.py.

A folder with runs.json is fitted on its open-loop excitation runs by default (step and
saturation, amplitude ≤ 2 m/s², each on the axis it excites: sysid's amp_le_2 selection);
--runs all takes every run but take-off and landing. A tlog has no such labels: the output says
how much of it was open-loop excitation (piecewise-constant setpoints) and warns when the fit is
weak.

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

from swarmgcs.sim.plant_fit import AxisFit, PlantFit, fit_plant, load_recording, load_tlog  # noqa: E402

WEAK_R2 = 0.8  #: below this on any axis the fit is reported as weak


def table(fit: PlantFit) -> str:
    def j(x: float) -> str:
        return "none" if math.isinf(x) else f"{x:g}"

    h, z = fit.horizontal, fit.vertical
    cols: list[tuple[str, AxisFit]] = [("horizontal (N+E)", h)]
    cols += [(f"{k} alone", f) for k, f in h.per_axis.items()]
    cols.append(("vertical (D)", z))

    def r2(f: AxisFit) -> str:
        return " / ".join(f"{k} {v:.3f}" for k, v in f.r2.items())

    def rmse(f: AxisFit) -> str:
        return " / ".join(f"{k} {v:.3f}" for k, v in f.rmse_mps2.items())

    rows = [
        ("", *[c for c, _ in cols]),
        ("delay s", *[f"{f.delay_s:.2f}" for _, f in cols]),
        ("jerk m/s³", *[j(f.jerk_mps3) for _, f in cols]),
        ("tau s", *[f"{f.tau_s:.3f}" for _, f in cols]),
        ("gain", *[f"{f.gain:.3f}" for _, f in cols]),
        ("drag 1/s", *[f"{f.drag_per_s:.3f}" for _, f in cols]),
        ("quad drag 1/m", *[f"{f.drag_quad_per_m:.4f}" for _, f in cols]),
        ("mean intercept m/s²", *[f"{f.intercept_mps2:+.3f}" for _, f in cols]),
        ("R²", *[r2(f) for _, f in cols]),
        ("RMSE m/s²", *[rmse(f) for _, f in cols]),
    ]
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(f"{c:<{w}}" for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    if h.weights:
        lines.append(
            "joint N+E weights (1 / residual variance alone): "
            + ", ".join(f"{k} {v:.2f}" for k, v in h.weights.items())
        )
    lines.append(
        "vertical bias (NED, + sinks) = the vertical mean intercept; the model: "
        f"bias_mps2 z {fit.model.bias_mps2[2]:+.3f} (z up)"
    )
    lines.append(f"{fit.n_windows} windows, {fit.fitted_s:.0f} s fitted ({', '.join(fit.series)})")
    return "\n".join(lines)


def notes(fit: PlantFit) -> list[str]:
    """What was fitted and whether to trust it, in words."""
    out = [f"selected: {s}" for s in fit.selection]
    share = fit.open_loop_s / fit.fitted_s if fit.fitted_s > 0 else 0.0
    out.append(
        f"open-loop excitation (setpoints held ≥ 0.5 s, steps): {fit.open_loop_s:.0f} s of "
        f"{fit.fitted_s:.0f} s fitted ({100 * share:.0f} %)"
    )
    if share < 0.5:
        out.append(
            "warning: most of the data is closed loop (the setpoints follow the state: position "
            "holds, cruise, formation); feedback and estimator noise bias gain and drag. Fly "
            "scripted steps (sysid.py's) to identify the airframe."
        )
    weak = {k: v for f in (fit.horizontal, fit.vertical) for k, v in f.r2.items() if not v >= WEAK_R2}
    if weak:
        out.append(
            "warning: weak fit, R² "
            + ", ".join(f"{k} {v:.2f}" for k, v in weak.items())
            + f" < {WEAK_R2}: the model explains little of the measured acceleration there"
        )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", nargs="+", type=Path, help="a recording folder, or .tlog files")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--name", default="fitted", help="the PlantModel's name")
    ap.add_argument(
        "--runs",
        help="recording folder: fit only these runs (comma-separated names, e.g. "
        "step,saturation; 'all': every run but take-off and landing; default: "
        "the open-loop excitation runs)",
    )
    ap.add_argument(
        "--max-amplitude",
        type=float,
        default=2.0,
        help="recording folder: leave out runs of a larger amplitude (m/s²; inf: none)",
    )
    ap.add_argument("--max-gap", type=float, default=0.5, help="longest setpoint gap inside a window (s)")
    ap.add_argument(
        "--max-accel",
        type=float,
        default=float("inf"),
        help="leave out windows commanding more than this on an axis they are fitted on (m/s²)",
    )
    ap.add_argument("--linear-drag", action="store_true", help="no quadratic drag (sysid's model)")
    ap.add_argument("--sysid", type=int, help="tlog: the vehicle's system id (default: the most telemetry)")
    a = ap.parse_args()
    series = []
    for src in a.source:
        if src.is_dir():
            series.append(
                load_recording(
                    str(src),
                    a.runs.split(",") if a.runs else None,
                    None if math.isinf(a.max_amplitude) else a.max_amplitude,
                )
            )
        elif src.suffix == ".tlog":
            series.append(load_tlog(str(src), a.sysid))
        else:
            ap.error(f"{src}: neither a recording folder nor a .tlog")
    try:
        fit = fit_plant(
            series,
            name=a.name,
            max_gap_s=a.max_gap,
            max_accel_mps2=a.max_accel,
            **({"allow_quad": False} if a.linear_drag else {}),
        )
    except ValueError as exc:
        print(f"fit_plant: {exc}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps({**fit.as_dict(), "notes": notes(fit)}))
    else:
        print(table(fit))
        print("\n".join(notes(fit)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
