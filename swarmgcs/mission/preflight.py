"""Pre-flight check (issue 12 part 3): can the mission fit its world at all?

:func:`preflight` gives, with the numbers, every reason a mission cannot be flown however the
formation shrinks or reshapes (swarmgcs.core.fit makes it a column down to one vehicle's width):
the bore narrower than one vehicle with its margin, an obstacle leaving no gap a vehicle can pass
in its cross-section (the leader's path, like everyone's, blocked), staging points outside the
bore or closer together than the minimum separation. ``sim``, ``bench`` and ``fly`` refuse such a
mission before flight. Pure: the mission and the world in, a list of one-line reasons out.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from swarmgcs.mission.schema import Mission
    from swarmgcs.world.tunnel import TunnelGeometry
    from swarmgcs.world.world import World

Array = NDArray[np.float64]

#: Stations at which the bore's radius is checked: 2001 along the tunnel (5 cm apart over 92 m).
_RADIUS_SAMPLES = 2001
#: Grid step of an obstacle's cross-section (m), at most 1/50 of the bore's radius: a gap is
#: refused only when even the best grid point lacks more than the step's half-diagonal, so a
#: gap the grid straddles is never refused.
_SECTION_STEP_M = 0.2


def preflight(mission: Mission, world: World) -> list[str]:
    """Why ``mission`` cannot fly in ``world`` (its obstacles placed by a seed): one line each,
    with the numbers; empty when it can."""
    return _bore(mission, world) + _obstacles(mission, world) + _staging(mission, world)


def _one_vehicle_m(m: Mission) -> float:
    """``r_uav + δ``: how far a vehicle's centre must stay from any surface (m)."""
    return m.limits.uav_radius_m + m.limits.safety_margin_m


def _bore(m: Mission, world: World) -> list[str]:
    tunnel = world.tunnel
    s = np.linspace(0.0, tunnel.length_m, _RADIUS_SAMPLES)
    radius = np.asarray(tunnel.radius(tunnel.param_at(s)), float)
    k = int(np.argmin(radius))
    need = _one_vehicle_m(m)
    if radius[k] >= need:
        return []
    return [
        f"the bore is too narrow for one vehicle: radius {radius[k]:.2f} m at {s[k]:.1f} m from the entrance, "
        f"below r_uav + safety margin = {need:.2f} m"
    ]


def _obstacles(m: Mission, world: World) -> list[str]:
    """An obstacle whose cross-section (the plane through its centre across the tunnel), with
    every obstacle that reaches into it, leaves no point a vehicle's centre may occupy."""
    tunnel, obs = world.tunnel, world.obstacles
    if not len(obs):
        return []
    need = _one_vehicle_m(m)
    out: list[str] = []
    t_all = np.asarray(tunnel.closest(obs.centres_m).t, float)
    for j in range(len(obs)):
        t = float(t_all[j])
        if not 0.0 < t < 1.0:
            continue  # beyond the portals: nothing to pass through
        best, gap_need = _best_clearance(tunnel, obs.centres_m, obs.radii_m, t, need)
        if best is None:
            continue
        if best < -gap_need:
            centre = tunnel.centreline(t)
            off = float(np.linalg.norm(obs.centres_m[j] - centre))
            s = float(tunnel.arc_length(t))
            radius = float(tunnel.radius(t))
            out.append(
                f"obstacle {j + 1} (radius {obs.radii_m[j]:.2f} m, {off:.2f} m off the centreline at {s:.1f} m "
                f"from the entrance, bore radius {radius:.2f} m) leaves no gap of 2 (r_uav + safety margin) = "
                f"{2 * need:.2f} m: the widest is {2 * (need + best):.2f} m, so the leader's path is blocked"
            )
    return out


def _best_clearance(
    tunnel: TunnelGeometry, centres: Array, radii: Array, t: float, need: float
) -> tuple[float | None, float]:
    """The largest clearance beyond ``need`` any point of the cross-section at ``t`` has from the
    wall and the obstacles (m; negative: no point is free), and the grid's half-diagonal; None
    when no obstacle reaches into that cross-section."""
    centre = tunnel.centreline(t)
    tan, lat, up = (np.asarray(a, float) for a in tunnel.frame(t))
    radius = float(tunnel.radius(t))
    near = np.abs((centres - centre) @ tan) < radii + need
    if not near.any():
        return None, 0.0
    step = min(_SECTION_STEP_M, radius / 50.0)
    x = np.arange(-radius, radius + step, step)
    gx, gy = np.meshgrid(x, x, indexing="ij")
    inside = gx**2 + gy**2 <= radius**2
    q = centre + gx[inside][:, None] * lat + gy[inside][:, None] * up  # (P, 3)
    wall = radius - np.sqrt(gx[inside] ** 2 + gy[inside] ** 2)
    diff = q[:, None, :] - centres[near][None, :, :]
    obstacle = (np.sqrt(np.einsum("pmi,pmi->pm", diff, diff)) - radii[near]).min(axis=1)
    return float((np.minimum(wall, obstacle) - need).max()), step / np.sqrt(2.0)


def _staging(m: Mission, world: World) -> list[str]:
    """Staging points in the bore (before the entrance: within the portal's radius of its axis)
    and at least ``formation.min_separation_m`` apart."""
    tunnel = world.tunnel
    need = _one_vehicle_m(m)
    staging = np.array([v.staging_m for v in m.vehicles], dtype=float)
    ids = [v.id for v in m.vehicles]
    out: list[str] = []
    c = tunnel.closest(staging)
    entry, exit_ = tunnel.centreline(0.0), tunnel.centreline(1.0)
    tan0 = np.asarray(tunnel.tangent(0.0), float)
    r0 = float(tunnel.radius(0.0))
    for i, p in enumerate(staging):
        t = float(c.t[i])
        if 0.0 < t < 1.0:
            if float(c.d_wall[i]) < need:
                out.append(
                    f"vehicle {ids[i]} stages outside the bore: {float(c.d_tunnel[i]):.2f} m off the centreline "
                    f"where the radius is {float(c.radius[i]):.2f} m (room: {float(c.radius[i]) - need:.2f} m)"
                )
        elif t >= 1.0:
            out.append(f"vehicle {ids[i]} stages beyond the exit, {float(np.linalg.norm(p - exit_)):.2f} m past it")
        else:
            rel = p - entry
            lateral = float(np.linalg.norm(rel - (rel @ tan0) * tan0))
            if lateral > r0 - need:
                out.append(
                    f"vehicle {ids[i]} stages outside the bore: {lateral:.2f} m off the tunnel's axis before the "
                    f"entrance, whose radius {r0:.2f} m leaves {r0 - need:.2f} m"
                )
    d_min = m.formation.min_separation_m
    diff = staging[:, None, :] - staging[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    for i, j in zip(*(a.tolist() for a in np.triu_indices(len(staging), 1)), strict=True):
        if dist[i, j] < d_min:
            out.append(
                f"vehicles {ids[i]} and {ids[j]} stage {dist[i, j]:.2f} m apart, closer than "
                f"formation.min_separation_m = {d_min:.2f} m"
            )
    return out
