"""PNG plots of a flight a person looks at first (issue 2 §7).

- ``flight_3d.png``: the flight through the tunnel mesh, with the obstacles;
- ``formation_error.png``: each follower's error with its adaptive threshold (the article's Fig. 8);
- ``lyapunov.png``: V(t) on a log axis (the article's Fig. 4).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmgcs.record.trajectory import Trajectory
from swarmgcs.sim.metrics import lyapunov_function
from swarmgcs.world.world import World


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_flight_3d(tr: Trajectory, world: World, path: Path) -> None:
    plt = _pyplot()
    fig = plt.figure(figsize=(10, 7))
    ax = fig.add_subplot(projection="3d")
    verts = world.tunnel.mesh_vertices()
    ax.plot_wireframe(
        verts[..., 0], verts[..., 1], verts[..., 2], rstride=4, cstride=3, color="0.6", linewidth=0.4, alpha=0.5
    )
    u, v = np.mgrid[0 : 2 * np.pi : 12j, 0 : np.pi : 7j]
    for c, r in zip(world.obstacles.centres_m, world.obstacles.radii_m, strict=True):
        ax.plot_surface(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color="tab:red",
            alpha=0.8,
            linewidth=0,
        )
    for i, vid in enumerate(tr.ids):
        style = dict(linewidth=2.2) if i == tr.leader_index else dict(linewidth=1.2)
        ax.plot(
            tr.p[:, i, 0],
            tr.p[:, i, 1],
            tr.p[:, i, 2],
            label=f"UAV {vid}" + (" (leader)" if i == tr.leader_index else ""),
            **style,
        )
    ax.set_xlabel("x along tunnel (m)")
    ax.set_ylabel("y left (m)")
    ax.set_zlabel("z up (m)")
    ax.set_box_aspect((np.ptp(verts[..., 0]), np.ptp(verts[..., 1]), np.ptp(verts[..., 2])))
    ax.view_init(elev=35, azim=-120)
    ax.legend(loc="upper left")
    ax.set_title("Flight through the tunnel")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_formation_error(tr: Trajectory, path: Path) -> None:
    plt = _pyplot()
    followers = [i for i in range(len(tr.ids)) if i != tr.leader_index]
    fig, axes = plt.subplots(len(followers), 1, figsize=(9, 2.2 * len(followers)), sharex=True, squeeze=False)
    err = np.linalg.norm(tr.p_d - tr.p, axis=-1)
    for ax, i in zip(axes[:, 0], followers, strict=True):
        ax.plot(tr.t, err[:, i], label="‖e‖ (m)", color="tab:blue", linewidth=1)
        ax.plot(tr.t, tr.threshold[:, i], label="δ final (m)", color="tab:orange", linewidth=1)
        fired = tr.fired[:, i]
        ax.plot(tr.t[fired], err[fired, i], "v", color="tab:red", markersize=4, label="trigger")
        ax.set_ylabel(f"UAV {tr.ids[i]}")
        ax.set_yscale("symlog", linthresh=0.1)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title("Follower position error and adaptive threshold (cf. article Fig. 8)")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_lyapunov(tr: Trajectory, path: Path) -> None:
    plt = _pyplot()
    v = lyapunov_function(tr)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(tr.t, np.maximum(v, 1e-12), color="tab:purple")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("V(t)")
    ax.set_title("Lyapunov function V(t) (cf. article Fig. 4)")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_plots(tr: Trajectory, world: World, folder: Path) -> list[Path]:
    """Write every plot into ``folder``; returns their paths."""
    paths = [folder / "flight_3d.png", folder / "formation_error.png", folder / "lyapunov.png"]
    plot_flight_3d(tr, world, paths[0])
    plot_formation_error(tr, paths[1])
    plot_lyapunov(tr, paths[2])
    return paths
