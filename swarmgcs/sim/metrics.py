"""Metrics of a flight (article §3.2), computed from its recorded trajectory.

The simulator and the ground station (from telemetry) both call :func:`flight_metrics`, so a
figure means the same thing wherever it comes from. Collisions are counted as contact *events*
(a vehicle starting to touch something), not ticks spent in contact.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmgcs.record.trajectory import Trajectory
from swarmgcs.world.world import World

Array = NDArray[np.float64]


def _rising_edges(contact: NDArray[np.bool_]) -> int:
    """Number of False→True transitions along axis 0 (contact at the first tick counts)."""
    if contact.shape[0] == 0:
        return 0
    start = contact[0].sum()
    return int(start + (contact[1:] & ~contact[:-1]).sum())


def lyapunov_function(tr: Trajectory) -> Array:
    """``V(t) = Σ_i ½‖p_i^d − p_i‖² + ½‖v_i^d − v_i‖²`` (§3.3.1), ``(T,)``."""
    e = tr.p_d - tr.p
    ev = tr.v_d - tr.v
    return 0.5 * (np.einsum("tni,tni->t", e, e) + np.einsum("tni,tni->t", ev, ev))


#: The window of the convergence exponent, from the first tick (s). Source: §3.3.1, Fig. 6's text,
#: "an initial stage (0–20 s) exhibiting exponential decay"; the article fits λ "by taking the
#: logarithm of the Lyapunov function and performing linear fitting" over a window it does not
#: give, and τ_c = 7.46 s is a decay's time constant (docs/decisions.md, "λ's window").
LYAPUNOV_INITIAL_S = 20.0


def lyapunov_exponent(t_s: Array, v: Array, window_s: float | None = None) -> float | None:
    """Slope λ of a least-squares line through ``ln V(t)`` (§3.3.1), over the whole flight or its
    first ``window_s`` seconds; None if undefined."""
    ok = v > 0
    if window_s is not None and t_s.size:
        ok &= t_s <= t_s[0] + window_s + 1e-9
    if ok.sum() < 2:
        return None
    slope = np.polyfit(t_s[ok], np.log(v[ok]), 1)[0]
    return float(slope)


#: Sampling period of the per-run V(t) series kept in the metrics (s). Reason: Fig. 4's curves
#: over a ~100–240 s flight need no finer step, and 1 Hz keeps a run's series to ≤ 240 numbers.
V_SERIES_PERIOD_S = 1.0


def lyapunov_series(t_s: Array, v: Array, period_s: float = V_SERIES_PERIOD_S) -> list[float]:
    """``V`` at the first tick at or after each multiple of ``period_s`` from the first tick, to 4
    significant digits (what a plot over seeds needs; the run's own figures use every tick)."""
    if t_s.size == 0:
        return []
    marks = t_s[0] + period_s * np.arange(int(np.floor((t_s[-1] - t_s[0]) / period_s + 1e-9)) + 1)
    idx = np.minimum(np.searchsorted(t_s, marks - 1e-9), t_s.size - 1)
    return [float(f"{x:.4g}") for x in v[idx]]


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def flight_metrics(
    tr: Trajectory, world: World, reached_goal: bool, mission_time_s: float, wall_time_s: float
) -> dict[str, Any]:
    """The metrics object of the sim contract (issue 2) for one flight."""
    tr = tr.view() if tr.length != tr.capacity else tr
    n = len(tr.ids)
    r_uav = world.uav_radius_m
    p = tr.p

    # Obstacles: centre distances (T, N, M).
    if len(world.obstacles):
        dc = world.obstacles.centre_distances(p)
        gap = dc - world.obstacles.radii_m - r_uav
        obstacle_events = _rising_edges(gap < 0.0)
        min_obst = float(gap.min()) if gap.size else np.inf
        d_obs_centre = dc.min(axis=-1)
    else:
        obstacle_events, min_obst, d_obs_centre = 0, np.inf, np.full(p.shape[:2], np.inf)

    # Walls: closest points for all ticks at once (T, N); from the recorded t* where there is one
    # (one Newton step from it is exact), else by a full search.
    known = np.isfinite(tr.t_star)
    c = world.tunnel.closest(p, t_guess=np.where(known, tr.t_star, 0.5)) if known.all() else world.tunnel.closest(p)
    wall_contact = c.in_section & (c.d_wall <= r_uav)
    wall_events = _rising_edges(wall_contact)
    wall_gap = np.where(c.in_section, c.d_wall - r_uav, np.inf)
    min_wall = float(wall_gap.min()) if wall_gap.size else np.inf

    # Vehicle pairs (T, P).
    if n > 1:
        iu, ju = np.triu_indices(n, k=1)
        dv = np.linalg.norm(p[:, iu, :] - p[:, ju, :], axis=-1)
        uav_events = _rising_edges(dv < 2.0 * r_uav)
        min_sep = float(dv.min()) if dv.size else np.inf
    else:
        uav_events, min_sep = 0, np.inf

    # Formation error, per vehicle, over the ticks each vehicle spends inside the tunnel.
    err = np.linalg.norm(tr.p_d - p, axis=-1)
    in_tunnel = c.in_section & (c.d_wall > 0.0)
    per_vehicle = [err[in_tunnel[:, i], i].mean() for i in range(n) if in_tunnel[:, i].any()]
    followers = np.ones(n, dtype=bool)
    followers[tr.leader_index] = False
    follower_err = err[:, followers][in_tunnel[:, followers]]
    if follower_err.size:
        p50, p90 = (float(x) for x in np.percentile(follower_err, [50, 90]))
    else:
        p50 = p90 = np.nan

    v_lyap = lyapunov_function(tr)
    lam = lyapunov_exponent(tr.t, v_lyap)
    tau_c = -1.0 / lam if lam is not None and lam < 0 else None
    lam_initial = lyapunov_exponent(tr.t, v_lyap, LYAPUNOV_INITIAL_S)

    sent = int(tr.sent.sum())
    total = obstacle_events + wall_events + uav_events
    return {
        "reached_goal": bool(reached_goal),
        "mission_time_s": float(mission_time_s),
        "collisions": {"obstacle": obstacle_events, "wall": wall_events, "uav": uav_events, "total": total},
        "min_obstacle_clearance_m": _finite(min_obst),
        "min_obstacle_centre_distance_m": _finite(float(d_obs_centre.min())) if d_obs_centre.size else None,
        "min_wall_clearance_m": _finite(min_wall),
        "min_uav_separation_m": _finite(min_sep),
        "formation_error_mean_m": _finite(float(np.mean(per_vehicle))) if per_vehicle else None,
        "formation_error_p50_m": _finite(p50),
        "formation_error_p90_m": _finite(p90),
        "lyapunov_exponent": lam,
        "convergence_time_s": tau_c,
        # the decay from the start (issue 13: the comparison's λ row; see LYAPUNOV_INITIAL_S)
        "lyapunov_exponent_initial": lam_initial,
        "triggers": int(tr.fired.sum()),
        "setpoints_sent": sent,
        "setpoint_rate_hz": sent / n / mission_time_s if mission_time_s > 0 else 0.0,
        "wall_time_s": float(wall_time_s),
        "lyapunov_v_1hz": lyapunov_series(tr.t, v_lyap),  # Fig. 4 over seeds (issue 13 part 2)
    }
