"""The comparison's figures, both methods on each (issue 13 part 2; the style of
:mod:`swarmgcs.sim.avoidance_plots`):

- ``lyapunov.png``: V(t) over seeds, median and 10–90 % band, log axis (the article's Fig. 4);
- ``formation_error_cdf.png``: CDF over runs of each run's E_form (Fig. 12), the article's
  medians marked;
- ``collision_risk.png``: per 2 m cell from above, the fraction of runs with a close pass there
  (obstacle clearance < 2 m), AETIPC above and APF-A* below as in Fig. 11;
- ``local_minimum_rate.png``: histogram over runs of local-minimum events per minute.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarmgcs.mission.schema import Mission
from swarmgcs.sim.avoidance_plots import draw_tunnel_topdown
from swarmgcs.sim.avoidance_record import RISK_CELL_M, RISK_X_M, RISK_Y_M
from swarmgcs.sim.compare import ARTICLE, LABELS, METHODS, local_minimum_rate

Runs = Mapping[str, Sequence[dict[str, Any]]]
COLOURS = {"aetipc": "tab:blue", "apf_astar": "tab:orange"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def risk_probability(runs: Sequence[dict[str, Any]]) -> np.ndarray:
    """``(nx, ny)`` on the ``RISK_*`` grid: the fraction of ``runs`` with a close pass in each cell."""
    nx = int(round((RISK_X_M[1] - RISK_X_M[0]) / RISK_CELL_M))
    ny = int(round((RISK_Y_M[1] - RISK_Y_M[0]) / RISK_CELL_M))
    grid = np.zeros((nx, ny))
    for r in runs:
        for ix, iy, _count in r.get("near_miss_cells", ()):
            grid[ix, iy] += 1.0
    return grid / max(len(runs), 1)


def plot_lyapunov_band(comparison: dict[str, Any], path: Path) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 5))
    for m in METHODS:
        band = comparison["methods"][m]["lyapunov_band"]
        if not band["t_s"]:
            continue
        lam = comparison["methods"][m]["table"]["lyapunov_exponent_median"]
        label = f"{LABELS[m]} median" + (f" (λ median {lam:.4f} 1/s)" if lam is not None else "")
        ax.semilogy(band["t_s"], band["median"], color=COLOURS[m], label=label)
        ax.fill_between(
            band["t_s"], band["p10"], band["p90"], color=COLOURS[m], alpha=0.2, label=f"{LABELS[m]} 10–90 %"
        )
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("V(t) (m² + m²/s²)")
    ax.set_title("Lyapunov function over seeds (runs still flying at each second; article Fig. 4)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_eform_cdf(runs: Runs, path: Path) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    for k, m in enumerate(METHODS):
        vals = np.sort([r["formation_error_mean_m"] for r in runs[m] if r.get("formation_error_mean_m") is not None])
        if vals.size:
            ax.step(vals, np.arange(1, vals.size + 1) / vals.size, where="post", color=COLOURS[m], label=LABELS[m])
        ax.axvline(ARTICLE["e_form_median_m"][k], color=COLOURS[m], linestyle=":", linewidth=1)
        ax.text(ARTICLE["e_form_median_m"][k], 0.03, f"article {LABELS[m]} median", rotation=90, fontsize=8, ha="right")
    ax.set_xlabel("E_form: a run's mean formation error over vehicles and time (m)")
    ax.set_ylabel("fraction of runs")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"Formation error CDF over {max(len(v) for v in runs.values())} seeds (article Fig. 12)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_risk_maps(runs: Runs, mission: Mission, path: Path) -> None:
    plt = _pyplot()
    world = mission.build_world()
    fig, axes = plt.subplots(2, 1, figsize=(12, 10), sharex=True)
    im = None
    for ax, m in zip(axes, METHODS, strict=True):
        grid = risk_probability(runs[m])
        im = ax.imshow(
            np.ma.masked_equal(grid.T, 0.0),
            origin="lower",
            cmap="inferno_r",
            vmin=0.0,
            vmax=1.0,
            aspect="equal",
            extent=(RISK_X_M[0], RISK_X_M[1], RISK_Y_M[0], RISK_Y_M[1]),
        )
        draw_tunnel_topdown(ax, world)
        ax.set_ylabel("y left (m)")
        ax.set_title(f"{LABELS[m]}: fraction of {len(runs[m])} runs with a close pass (clearance < 2 m)")
    axes[-1].set_xlabel("x along tunnel (m)")
    if im is not None:
        fig.colorbar(im, ax=list(axes), label="collision-risk probability (article Fig. 11)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_local_minimum_rate(runs: Runs, path: Path) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    rates = {m: np.array([x for x in map(local_minimum_rate, runs[m]) if x is not None]) for m in METHODS}
    top = max([float(v.max()) for v in rates.values() if v.size] + [1.0])
    bins = np.linspace(0.0, top * 1.05, 30)
    for k, m in enumerate(METHODS):
        if rates[m].size:
            ax.hist(rates[m], bins=bins, color=COLOURS[m], alpha=0.6, label=f"{LABELS[m]} (mean {rates[m].mean():.2f})")
        ax.axvline(ARTICLE["local_minimum_per_min_mean"][k], color=COLOURS[m], linestyle=":", linewidth=1.5)
    ax.set_xlabel("local-minimum events per minute (stays ≥ 1 s off target in the bore); dotted: the article")
    ax.set_ylabel("runs")
    ax.set_title("Local-minimum events per minute over runs")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_compare_plots(comparison: dict[str, Any], runs: Runs, mission: Mission, out: Path) -> list[str]:
    """All four figures into ``out``; returns their file names."""
    plot_lyapunov_band(comparison, out / "lyapunov.png")
    plot_eform_cdf(runs, out / "formation_error_cdf.png")
    plot_risk_maps(runs, mission, out / "collision_risk.png")
    plot_local_minimum_rate(runs, out / "local_minimum_rate.png")
    return ["lyapunov.png", "formation_error_cdf.png", "collision_risk.png", "local_minimum_rate.png"]
