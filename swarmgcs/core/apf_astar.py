"""The APF-A* baseline flown (article §3.1.3, spec ``AETIPC.md`` §3.1.3; issue 13 part 1).

Each vehicle plans an A* path on a 2 m occupancy grid of the world (:func:`occupancy_grid`) from
where it is to its goal slot at the tunnel's end, smoothed by a cubic spline
(:mod:`swarmgcs.core.grid_path`), replanned every ``replan_s`` (Table 1: 5 s); every tick it flies
the composite force of :mod:`swarmgcs.core.apf` toward the next waypoint, saturated at ``a_max``
and sent every tick (the baseline has no event trigger). Formation error, the goal and the
leader's reference are measured exactly as for AETIPC (:func:`~swarmgcs.core.swarm.formation_targets`,
:func:`~swarmgcs.core.swarm.formation_progress`), so the two methods' metrics compare like for like.

Pure: :func:`apf_step` takes a state and returns a new one with a
:class:`~swarmgcs.core.swarm.SwarmTick`, the same tick the simulator records for AETIPC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.apf import ApfParams, apf_acceleration, apf_forces
from swarmgcs.core.avoidance import AvoidanceParams, local_minimum
from swarmgcs.core.dynamics import saturate
from swarmgcs.core.grid_path import NoPath, astar, smooth_path
from swarmgcs.core.swarm import (
    SwarmPlan,
    SwarmState,
    SwarmTick,
    formation_progress,
    formation_targets,
    swarm_init,
)
from swarmgcs.world.world import World

Array = NDArray[np.float64]

#: Grid cell (m). Source: Table 1, APF-A* grid 2 m.
CELL_M = 2.0
#: Obstacles are inflated to this many times their radius (Source: §3.1.3 "inflated by 1.5·r_o",
#: read as the radius scaled by 1.5), plus the vehicle's own radius (the grid plans a point).
INFLATE = 1.5
#: Replanning period (s). Source: Table 1 (the text says 0.5 s; Table 1's 5.0 s is used).
REPLAN_S = 5.0
#: Spacing of the smoothed path's samples (m). Reason: half a cell, so the spline's curvature
#: between cell centres is followed.
PATH_SPACING_M = 1.0
#: How far along its path a vehicle's next waypoint is (m). Reason: one cell ahead.
LOOKAHEAD_M = 2.0


@dataclass(frozen=True, eq=False)
class ApfPlan:
    """Per-flight constants of the baseline: its parameters, the grid, the swarm's plan."""

    swarm: SwarmPlan
    params: ApfParams
    free: NDArray[np.bool_]  #: (nx, ny, nz) True where a vehicle's centre may be
    origin_m: Array  #: (3,) the centre of cell (0, 0, 0)
    cell_m: float
    replan_s: float
    #: The §2.4.3 local-minimum indicator's λ_th and ε (the mission's ``avoidance.lambda_th``), so
    #: the baseline's local minima are detected as AETIPC's are (measured only, never flown).
    indicator: AvoidanceParams

    @classmethod
    def build(cls, swarm: SwarmPlan, staging_m: Array) -> ApfPlan:
        m = swarm.mission
        free, origin = occupancy_grid(
            swarm.world, np.vstack([staging_m, swarm.goal_m]), CELL_M, m.limits.uav_radius_m, m.limits.safety_margin_m
        )
        indicator = AvoidanceParams(lambda_th=m.avoidance.lambda_th)
        return cls(swarm, ApfParams(), free, origin, CELL_M, REPLAN_S, indicator)


def occupancy_grid(
    world: World, points_m: Array, cell_m: float, r_uav_m: float, margin_m: float
) -> tuple[NDArray[np.bool_], Array]:
    """A grid over the tunnel and ``points_m`` (staging, goals) with two cells to spare: a cell is
    blocked where its centre is in the tunnel's section and within ``r_uav + margin`` of the wall
    or beyond it (the rock around the bore), or within ``INFLATE·r_o + r_uav`` of an obstacle's
    centre. Before the entrance and past the exit the air is free. Returns ``(free, origin)``."""
    verts = world.tunnel.mesh_vertices().reshape(-1, 3)
    lo = np.minimum(verts.min(axis=0), points_m.min(axis=0)) - 2.0 * cell_m
    hi = np.maximum(verts.max(axis=0), points_m.max(axis=0)) + 2.0 * cell_m
    shape = tuple(int(math.ceil((hi[k] - lo[k]) / cell_m)) + 1 for k in range(3))
    axes = [lo[k] + cell_m * np.arange(shape[k]) for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    flat = centres.reshape(-1, 3)
    c = world.tunnel.closest(flat)
    blocked = c.in_section & (c.d_wall < r_uav_m + margin_m)
    obstacles = world.obstacles
    if len(obstacles):
        reach = INFLATE * obstacles.radii_m + r_uav_m
        for centre, r in zip(obstacles.centres_m, reach, strict=True):
            d2 = ((flat - centre) ** 2).sum(axis=-1)
            blocked |= d2 < r * r
    return (~blocked).reshape(shape), lo


def _cell(plan: ApfPlan, point: Array) -> tuple[int, int, int]:
    """The free cell nearest ``point`` (the vehicle may sit in a blocked cell by a wall)."""
    idx = np.rint((point - plan.origin_m) / plan.cell_m).astype(int)
    idx = np.clip(idx, 0, np.array(plan.free.shape) - 1)
    if plan.free[tuple(idx)]:
        return (int(idx[0]), int(idx[1]), int(idx[2]))
    free = np.argwhere(plan.free)
    k = int(np.argmin(((free - idx) ** 2).sum(axis=-1)))
    return (int(free[k, 0]), int(free[k, 1]), int(free[k, 2]))


def plan_path(plan: ApfPlan, start_m: Array, goal_m: Array) -> Array:
    """The smoothed A* path ``(K, 3)`` from ``start_m`` to ``goal_m``; a straight line when A*
    finds none (the baseline then flies its forces alone)."""
    try:
        cells = astar(plan.free, _cell(plan, start_m), _cell(plan, goal_m))
    except NoPath:
        return np.vstack([start_m, goal_m])
    pts = plan.origin_m + plan.cell_m * np.asarray(cells, dtype=float)
    pts = np.vstack([start_m, pts[1:-1], goal_m]) if len(pts) > 2 else np.vstack([start_m, goal_m])
    return smooth_path(pts, PATH_SPACING_M)


class ApfState(NamedTuple):
    swarm: SwarmState  #: the formation's bookkeeping (reference, form-up, goal), as for AETIPC
    paths: tuple[Array, ...]  #: each vehicle's smoothed path
    next_plan_s: float  #: when the paths are planned again
    #: ``(N,)`` this tick's local-minimum flag (issue 13 part 2, a measurement: nothing reads it):
    #: the §2.4.3 indicator ``λ_i > λ_th`` on the baseline's own repulsion, obstacles and vehicles
    #: for ``R_i``, the tunnel term for ``W_i`` (:func:`apf_trapped`).
    trapped: NDArray[np.bool_]


def apf_init(n: int, plan: ApfPlan) -> ApfState:
    """Nothing planned yet: the first tick plans every path."""
    return ApfState(swarm_init(n, plan.swarm), (), -math.inf, np.zeros(n, dtype=bool))


def apf_trapped(forces: dict[str, Array], v: Array, indicator: AvoidanceParams) -> NDArray[np.bool_]:
    """The §2.4.3 local-minimum test ``λ_i > λ_th`` for the baseline, ``(..., N)``: AETIPC's
    indicator ``λ_i = −(R_i + W_i)·v_i/(‖R_i + W_i‖‖v_i‖ + ε)`` with the APF's repulsion from
    obstacles and vehicles (``F_rep,obs + F_rep,uav``, what ``R_i`` repels from) for ``R_i`` and
    its tunnel term for ``W_i``: true where the repulsion points against the motion."""
    _lam, trapped = local_minimum(forces["rep_obs"] + forces["rep_uav"], forces["tunnel"], v, indicator)
    return np.asarray(trapped, dtype=bool)


def _waypoints(paths: tuple[Array, ...], p: Array) -> Array:
    """Each vehicle's next waypoint: ``LOOKAHEAD_M`` past the path sample nearest it."""
    out = np.empty_like(p)
    ahead = int(round(LOOKAHEAD_M / PATH_SPACING_M))
    for i, path in enumerate(paths):
        k = int(np.argmin(((path - p[i]) ** 2).sum(axis=-1)))
        out[i] = path[min(k + ahead, len(path) - 1)]
    return out


def apf_step(state: ApfState, plan: ApfPlan, p: Array, v: Array, t_s: float) -> tuple[ApfState, SwarmTick]:
    """One tick of the baseline for every vehicle (see the module's docstring)."""
    sp = plan.swarm
    m = sp.mission
    sw = state.swarm
    closest, p_d, v_d, offsets, _ = formation_targets(sp, sw, p, v)
    paths, next_plan = state.paths, state.next_plan_s
    if t_s >= next_plan:
        paths = tuple(plan_path(plan, p[i], sp.goal_m[i]) for i in range(len(p)))
        next_plan = t_s + plan.replan_s
    obstacles = sp.world.obstacles
    forces = apf_forces(
        p,
        sp.goal_m,
        obstacles.centres_m,
        obstacles.radii_m,
        closest.point,
        closest.d_tunnel,
        closest.radius,
        sp.leader,
        plan.params,
    )
    rho = np.minimum(obstacles.density(p, m.obstacles.density_sigma_m), 1.0) if len(obstacles) else np.zeros(len(p))
    command = saturate(apf_acceleration(forces, p, v, _waypoints(paths, p), rho, plan.params), m.limits.a_max_mps2)
    error = np.sqrt(((p_d - p) ** 2).sum(axis=-1))
    t0 = t_s if sw.t0_s is None else sw.t0_s
    go, formup_time, goal_since, reached, ref = formation_progress(sp, sw, error, p[sp.leader], t_s, t_s - t0)
    tx = sw.transmission._replace(held_mps2=command, t_sent_s=np.full(len(p), t_s), t_step_s=t_s)
    new_swarm = sw._replace(
        transmission=tx,
        reference=ref,
        t_guess=closest.t,
        offsets_prev=offsets,
        go=go,
        formup_time_s=formup_time,
        goal_since_s=goal_since,
        t0_s=t0,
    )
    n = len(p)
    tick = SwarmTick(
        command,
        command,
        np.ones(n, dtype=bool),
        np.zeros(n, dtype=bool),
        np.zeros(n),
        error,
        p_d,
        v_d,
        closest,
        reached,
    )
    return ApfState(new_swarm, paths, next_plan, apf_trapped(forces, v, plan.indicator)), tick
