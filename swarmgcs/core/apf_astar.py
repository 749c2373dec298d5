"""The APF-A* baseline flown (article §3.1.3, spec ``AETIPC.md`` §3.1.3; issue 13 part 1).

Each vehicle plans a shortest path on a 2 m occupancy grid of the world (:func:`occupancy_grid`)
from where it is to its goal slot at the tunnel's end (A*'s length, read off one backward search
per goal made when the flight is planned: the grid and the goals never change), smoothed by a
cubic spline (:mod:`swarmgcs.core.grid_path`), replanned every ``replan_s`` (Table 1: 5 s); every tick it flies
the composite force of :mod:`swarmgcs.core.apf` toward the next waypoint, saturated at ``a_max``
and sent every tick (the baseline has no event trigger). Formation error, the goal and the
leader's reference are measured exactly as for AETIPC (:func:`~swarmgcs.core.swarm.formation_targets`,
:func:`~swarmgcs.core.swarm.formation_progress`), so the two methods' metrics compare like for like.

Pure: :func:`apf_step` takes a state and returns a new one with a
:class:`~swarmgcs.core.swarm.SwarmTick`, the same tick the simulator records for AETIPC; its
command (:func:`apf_command`) takes one swarm or a batch of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.apf import ApfParams, apf_acceleration, apf_forces
from swarmgcs.core.avoidance import AvoidanceParams, local_minimum, obstacle_density
from swarmgcs.core.dynamics import saturate
from swarmgcs.core.grid_path import Cell, GridGraph, NoPath, descend, smooth_path
from swarmgcs.core.swarm import (
    SwarmPlan,
    SwarmState,
    SwarmTick,
    formation_progress,
    formation_targets,
    swarm_init,
)
from swarmgcs.world.tunnel import Closest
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
    #: ``(N, P)`` each vehicle's goal field over the padded grid (:func:`~swarmgcs.core.grid_path.goal_fields`):
    #: the world does not move, so every replan's shortest path is read off it.
    fields: Array

    @classmethod
    def build(cls, swarm: SwarmPlan, staging_m: Array) -> ApfPlan:
        m = swarm.mission
        free, origin, graph = occupancy_grid(
            swarm.world, np.vstack([staging_m, swarm.goal_m]), CELL_M, m.limits.uav_radius_m, m.limits.safety_margin_m
        )
        indicator = AvoidanceParams(lambda_th=m.avoidance.lambda_th)
        fields = graph.fields(free, [_cell(free, origin, CELL_M, g) for g in swarm.goal_m])
        return cls(swarm, ApfParams(), free, origin, CELL_M, REPLAN_S, indicator, fields)


#: The tunnel's part of :func:`occupancy_grid` by its inputs (a few tunnels' worth): the cells its
#: wall blocks and the graph of the rest (:class:`~swarmgcs.core.grid_path.GridGraph`). Every
#: seed of a mission flies one tunnel, and the wall test and the graph are most of a flight's
#: planning cost (0.5 s and 0.1 s of CPU for the article's tunnel; each seed's obstacles then
#: only cut moves). A memo of a pure function; what it holds is never written.
_WALLS: dict[Any, tuple[NDArray[np.bool_], GridGraph]] = {}


def _walls(
    world: World, flat: Array, shape: tuple[int, ...], reach_m: float, key: Any
) -> tuple[NDArray[np.bool_], GridGraph]:
    """Where the grid's cell centres ``flat`` are in the tunnel's section and within ``reach_m``
    of its wall or beyond it (as a grid of ``shape``), and the graph of the cells it leaves free."""

    def build() -> tuple[NDArray[np.bool_], GridGraph]:
        c = world.tunnel.closest(flat)
        walls = np.asarray(c.in_section & (c.d_wall < reach_m), dtype=bool).reshape(shape)
        walls.flags.writeable = False
        return walls, GridGraph.of(~walls)

    try:
        built = _WALLS.get(key)
    except TypeError:  # a tunnel without a hash (fitted to a mesh): built every time
        return build()
    if built is None:
        built = build()
        if len(_WALLS) >= 16:
            _WALLS.pop(next(iter(_WALLS)))
        _WALLS[key] = built
    return built


def occupancy_grid(
    world: World, points_m: Array, cell_m: float, r_uav_m: float, margin_m: float
) -> tuple[NDArray[np.bool_], Array, GridGraph]:
    """A grid over the tunnel and ``points_m`` (staging, goals) with two cells to spare: a cell is
    blocked where its centre is in the tunnel's section and within ``r_uav + margin`` of the wall
    or beyond it (the rock around the bore), or within ``INFLATE·r_o + r_uav`` of an obstacle's
    centre. Before the entrance and past the exit the air is free. Returns ``(free, origin,
    graph)``, ``graph`` that of the tunnel's free cells, the obstacles not cut."""
    verts = world.tunnel.mesh_vertices().reshape(-1, 3)
    lo = np.minimum(verts.min(axis=0), points_m.min(axis=0)) - 2.0 * cell_m
    hi = np.maximum(verts.max(axis=0), points_m.max(axis=0)) + 2.0 * cell_m
    shape = tuple(int(math.ceil((hi[k] - lo[k]) / cell_m)) + 1 for k in range(3))
    axes = [lo[k] + cell_m * np.arange(shape[k]) for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    reach_wall = r_uav_m + margin_m
    walls, graph = _walls(
        world, centres.reshape(-1, 3), shape, reach_wall, (world.tunnel, lo.tobytes(), shape, cell_m, reach_wall)
    )
    blocked = walls.copy()
    obstacles = world.obstacles
    if len(obstacles):
        reach = INFLATE * obstacles.radii_m + r_uav_m
        for centre, r in zip(obstacles.centres_m, reach, strict=True):
            # only the cells within a box one cell wider than the sphere can be in it
            a = np.clip(np.floor((centre - r - lo) / cell_m).astype(int) - 1, 0, shape)
            b = np.clip(np.ceil((centre + r - lo) / cell_m).astype(int) + 2, 0, shape)
            box = (slice(a[0], b[0]), slice(a[1], b[1]), slice(a[2], b[2]))
            d2 = ((centres[box] - centre) ** 2).sum(axis=-1)
            blocked[box] |= d2 < r * r
    return ~blocked, lo, graph


def _cell(free: NDArray[np.bool_], origin_m: Array, cell_m: float, point: Array) -> Cell:
    """The free cell nearest ``point`` (the vehicle may sit in a blocked cell by a wall)."""
    idx = np.rint((point - origin_m) / cell_m).astype(int)
    idx = np.clip(idx, 0, np.array(free.shape) - 1)
    if free[tuple(idx)]:
        return (int(idx[0]), int(idx[1]), int(idx[2]))
    cells = np.argwhere(free)
    k = int(np.argmin(((cells - idx) ** 2).sum(axis=-1)))
    return (int(cells[k, 0]), int(cells[k, 1]), int(cells[k, 2]))


def plan_path(plan: ApfPlan, i: int, start_m: Array) -> Array:
    """Vehicle ``i``'s smoothed shortest grid path ``(K, 3)`` from ``start_m`` to its goal slot; a
    straight line when there is none (the baseline then flies its forces alone)."""
    goal_m = plan.swarm.goal_m[i]
    try:
        cells = descend(plan.free, plan.fields[i], _cell(plan.free, plan.origin_m, plan.cell_m, start_m))
    except NoPath:
        return np.vstack([start_m, goal_m])
    pts = plan.origin_m + plan.cell_m * np.asarray(cells, dtype=float)
    pts = np.vstack([start_m, pts[1:-1], goal_m]) if len(pts) > 2 else np.vstack([start_m, goal_m])
    return smooth_path(pts, PATH_SPACING_M)


def pack_paths(paths: list[Array], length: int | None = None) -> tuple[Array, NDArray[np.int64]]:
    """Paths of different lengths as one ``(len(paths), K, 3)`` array, each padded with its last
    point to ``K`` (``length``, or the longest), and their lengths: the padding is never nearer a
    vehicle than the point it repeats, so :func:`waypoints` reads the path as if unpadded."""
    k = max(len(x) for x in paths) if length is None else length
    out = np.empty((len(paths), k, 3))
    for j, x in enumerate(paths):
        out[j, : len(x)] = x
        out[j, len(x) :] = x[-1]
    return out, np.array([len(x) for x in paths], dtype=np.int64)


class ApfState(NamedTuple):
    swarm: SwarmState  #: the formation's bookkeeping (reference, form-up, goal), as for AETIPC
    paths: Array  #: ``(N, K, 3)`` each vehicle's smoothed path (:func:`pack_paths`)
    path_len: NDArray[np.int64]  #: ``(N,)`` each path's own length
    next_plan_s: float  #: when the paths are planned again
    #: ``(N,)`` this tick's local-minimum flag (issue 13 part 2, a measurement: nothing reads it):
    #: the §2.4.3 indicator ``λ_i > λ_th`` on the baseline's own repulsion, obstacles and vehicles
    #: for ``R_i``, the tunnel term for ``W_i`` (:func:`apf_trapped`).
    trapped: NDArray[np.bool_]


def apf_init(n: int, plan: ApfPlan) -> ApfState:
    """Nothing planned yet: the first tick plans every path."""
    none = np.zeros((n, 1, 3))
    return ApfState(swarm_init(n, plan.swarm), none, np.ones(n, np.int64), -math.inf, np.zeros(n, dtype=bool))


def apf_trapped(forces: dict[str, Array], v: Array, indicator: AvoidanceParams) -> NDArray[np.bool_]:
    """The §2.4.3 local-minimum test ``λ_i > λ_th`` for the baseline, ``(..., N)``: AETIPC's
    indicator ``λ_i = −(R_i + W_i)·v_i/(‖R_i + W_i‖‖v_i‖ + ε)`` with the APF's repulsion from
    obstacles and vehicles (``F_rep,obs + F_rep,uav``, what ``R_i`` repels from) for ``R_i`` and
    its tunnel term for ``W_i``: true where the repulsion points against the motion."""
    _lam, trapped = local_minimum(forces["rep_obs"] + forces["rep_uav"], forces["tunnel"], v, indicator)
    return np.asarray(trapped, dtype=bool)


def waypoints(paths: Array, path_len: NDArray[np.int64], p: Array) -> Array:
    """Each vehicle's next waypoint ``(..., N, 3)``: ``LOOKAHEAD_M`` past the sample of its path
    nearest it (``paths`` ``(..., N, K, 3)`` as :func:`pack_paths` packs them)."""
    ahead = int(round(LOOKAHEAD_M / PATH_SPACING_M))
    d = paths - p[..., None, :]
    k = np.argmin(np.einsum("...i,...i->...", d, d), axis=-1)
    k = np.minimum(k + ahead, path_len - 1)
    return np.take_along_axis(paths, k[..., None, None], axis=-2)[..., 0, :]


def apf_command(
    plan: ApfPlan,
    p: Array,
    v: Array,
    closest: Closest,
    centres_m: Array,
    radii_m: Array,
    goal_m: Array,
    paths: Array,
    path_len: NDArray[np.int64],
) -> tuple[Array, NDArray[np.bool_]]:
    """The baseline's command for vehicles at ``p, v`` ``(..., N, 3)`` and its local-minimum flag
    ``(..., N)``: the composite force toward each one's next waypoint, balanced by the obstacle
    density and saturated at ``a_max``. Obstacles ``(..., M, 3)``, ``(..., M)``; one swarm or a
    batch of them (the batched simulator, issue 13 part 4) alike."""
    sp = plan.swarm
    m = sp.mission
    forces = apf_forces(
        p, goal_m, centres_m, radii_m, closest.point, closest.d_tunnel, closest.radius, sp.leader, plan.params
    )
    if centres_m.shape[-2]:
        rho = np.minimum(obstacle_density(p, centres_m, m.obstacles.density_sigma_m), 1.0)
    else:
        rho = np.zeros(p.shape[:-1])
    command = apf_acceleration(forces, p, v, waypoints(paths, path_len, p), rho, plan.params)
    return saturate(command, m.limits.a_max_mps2), apf_trapped(forces, v, plan.indicator)


def apf_step(state: ApfState, plan: ApfPlan, p: Array, v: Array, t_s: float) -> tuple[ApfState, SwarmTick]:
    """One tick of the baseline for every vehicle (see the module's docstring)."""
    sp = plan.swarm
    sw = state.swarm
    closest, p_d, v_d, offsets, _ = formation_targets(sp, sw, p, v)
    paths, path_len, next_plan = state.paths, state.path_len, state.next_plan_s
    if t_s >= next_plan:
        paths, path_len = pack_paths([plan_path(plan, i, p[i]) for i in range(len(p))])
        next_plan = t_s + plan.replan_s
    obstacles = sp.world.obstacles
    command, trapped = apf_command(
        plan, p, v, closest, obstacles.centres_m, obstacles.radii_m, sp.goal_m, paths, path_len
    )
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
    return ApfState(new_swarm, paths, path_len, next_plan, trapped), tick
