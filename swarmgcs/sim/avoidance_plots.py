"""Plots of perception and avoidance a person looks at (issue 3, item 5).

- ``avoidance_topdown.png`` (``sim --out``): the tunnel from above with its walls, the obstacles
  (drawn at d_safe too), every vehicle's path, coloured where the avoidance weight ρ_avoid rose.
- ``collision_risk.png`` (``bench --out``): close-pass time per 2 m cell over all runs, from above
  (the article's Figure 11 is a "collision risk" map; ours counts vehicle-seconds with an obstacle
  clearance below 2 m, i.e. within ~2·d_safe of a centre, so it shows where the layout bands
  force close passes).
- ``formation_error_cdf.png`` (``bench --out``): CDFs over runs of each run's follower formation
  error p50, p90 and mean (the article's Figure 12), with the issue's 1.0 m / 2.5 m targets.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarmgcs.record.trajectory import Trajectory
from swarmgcs.sim.avoidance_record import RISK_CELL_M, RISK_X_M, RISK_Y_M, AvoidanceRecord
from swarmgcs.world.world import World


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_tunnel_topdown(ax: Any, world: World) -> None:
    """The tunnel's walls and centreline from above on ``ax`` (also the comparison's maps)."""
    tun = world.tunnel
    t = np.linspace(0.0, 1.0, 200)
    c = tun.centreline(t)
    _, lat, _ = tun.frame(t)
    r = tun.radius(t)[:, None]
    for side in (+1, -1):
        w = c + side * r * lat
        ax.plot(w[:, 0], w[:, 1], color="0.3", linewidth=1.5)
    ax.plot(c[:, 0], c[:, 1], color="0.6", linestyle="--", linewidth=0.8, label="centreline")


def plot_avoidance_topdown(tr: Trajectory, world: World, layer: AvoidanceRecord, d_safe_m: float, path: Path) -> None:
    """Top-down view: walls, obstacles (and their d_safe circles), paths coloured by ρ_avoid."""
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(12, 7))
    draw_tunnel_topdown(ax, world)
    for cen, rad in zip(world.obstacles.centres_m, world.obstacles.radii_m, strict=True):
        ax.add_patch(plt.Circle((cen[0], cen[1]), rad, color="tab:red", alpha=0.8))
        ax.add_patch(plt.Circle((cen[0], cen[1]), d_safe_m, color="tab:red", fill=False, linestyle=":", linewidth=0.8))
    rho = layer.rho[: tr.length]
    norm = plt.Normalize(0.0, 1.0)
    lc = None
    for i, vid in enumerate(tr.ids):
        xy = tr.p[:, i, :2]
        segs = np.stack([xy[:-1], xy[1:]], axis=1)
        lc = LineCollection(list(segs), cmap="viridis", norm=norm, linewidth=2.4 if i == tr.leader_index else 1.4)
        lc.set_array(rho[1:, i])
        ax.add_collection(lc)
        ax.annotate(f"UAV {vid}", xy[-1], fontsize=8, xytext=(4, 2), textcoords="offset points")
    if lc is not None:
        fig.colorbar(lc, ax=ax, label="avoidance weight ρ_avoid (§2.5.2)")
    ax.set_aspect("equal")
    ax.set_xlabel("x along tunnel (m)")
    ax.set_ylabel("y left (m)")
    ax.set_title("From above: paths coloured by the avoidance weight; obstacles with d_safe circles")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def risk_grid(runs: Sequence[dict[str, Any]], dt_s: float) -> tuple[np.ndarray, int]:
    """Mean close-pass seconds per run on the ``RISK_*`` grid ``(nx, ny)``, and the runs used."""
    nx = int(round((RISK_X_M[1] - RISK_X_M[0]) / RISK_CELL_M))
    ny = int(round((RISK_Y_M[1] - RISK_Y_M[0]) / RISK_CELL_M))
    grid = np.zeros((nx, ny))
    used = [r for r in runs if "near_miss_cells" in r]
    for r in used:
        for ix, iy, count in r["near_miss_cells"]:
            grid[ix, iy] += count * dt_s
    return grid / max(len(used), 1), len(used)


def plot_collision_risk(runs: Sequence[dict[str, Any]], world: World | None, dt_s: float, path: Path) -> None:
    """Near-miss seconds per cell per run, summed over ``runs`` (their ``near_miss_cells``)."""
    plt = _pyplot()
    grid, used = risk_grid(runs, dt_s)
    fig, ax = plt.subplots(figsize=(12, 6))
    im = ax.imshow(
        np.ma.masked_equal(grid.T, 0.0),
        origin="lower",
        cmap="inferno_r",
        aspect="equal",
        extent=(RISK_X_M[0], RISK_X_M[1], RISK_Y_M[0], RISK_Y_M[1]),
    )
    fig.colorbar(im, ax=ax, label="close-pass time per run (vehicle·s with obstacle clearance < 2 m)")
    if world is not None:
        draw_tunnel_topdown(ax, world)
    ax.set_xlabel("x along tunnel (m)")
    ax.set_ylabel("y left (m)")
    ax.set_title(f"Collision risk over {used} runs (obstacles re-drawn per seed)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_formation_error_cdf(runs: Sequence[dict[str, Any]], path: Path) -> None:
    """Empirical CDFs over runs of the per-run follower error p50, p90 and mean."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    for key, label in (
        ("formation_error_p50_m", "per-run p50"),
        ("formation_error_p90_m", "per-run p90"),
        ("formation_error_mean_m", "per-run mean (E_form)"),
    ):
        vals = np.sort([r[key] for r in runs if r.get(key) is not None])
        if vals.size:
            ax.step(vals, np.arange(1, vals.size + 1) / vals.size, where="post", label=label)
    for x, lab in ((1.0, "p50 target 1.0 m"), (2.5, "p90 target 2.5 m")):
        ax.axvline(x, color="0.5", linestyle=":", linewidth=1)
        ax.text(x, 0.03, lab, rotation=90, fontsize=8, color="0.4", ha="right")
    ax.set_xlabel("follower formation error (m)")
    ax.set_ylabel("fraction of runs")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"Formation error over {len(runs)} runs")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_avoidance_plots(result: Any, mission: Any, out: Path) -> list[str]:
    """``sim --out``: the top-down avoidance plot (nothing when avoidance is off)."""
    if getattr(result, "avoidance", None) is None or result.avoidance.length == 0:  # off, or the baseline
        return []
    lim = mission.limits
    d_safe = mission.obstacles.radius_m + lim.uav_radius_m + lim.safety_margin_m
    plot_avoidance_topdown(result.trajectory, result.world, result.avoidance, d_safe, out / "avoidance_topdown.png")
    return ["avoidance_topdown.png"]


def write_bench_plots(runs: Sequence[dict[str, Any]], mission: Any, out: Path) -> list[str]:
    """``bench --out``: collision-risk heat map and formation-error CDF."""
    world = mission.build_world()
    plot_collision_risk(runs, world, mission.dt_s, out / "collision_risk.png")
    plot_formation_error_cdf(runs, out / "formation_error_cdf.png")
    return ["collision_risk.png", "formation_error_cdf.png"]
