"""The APF-A* baseline's path planner (article §3.1.3; issue 13 part 1): shortest paths on a 3-D
occupancy grid and the cubic spline that smooths them.

- :func:`astar` searches a boolean grid (True = free) with 26-connected moves, each costing its
  Euclidean length in cells, and the Euclidean distance to the goal as heuristic (the article's
  ``‖p_n − p_goal‖``). The heuristic is consistent, so the path is a shortest one on the grid.
- :func:`goal_fields` (one backward Dijkstra per goal, :class:`GridGraph`) and :func:`descend`
  give a path of A*'s length from any start: what the baseline flies (issue 13, session 10),
  since its grid and goals never change in a flight, so every replan reads the one search.
- :func:`smooth_path` fits a cubic B-spline through the waypoints (scipy's
  ``make_interp_spline``, parameterised by chord length) and samples it every ``spacing_m``:
  it passes through every waypoint, as the article's "smoothed by a cubic B-spline" path must to
  stay in the cells A* found free.

Pure functions (and an immutable graph): arrays in, arrays out, no state. The grid itself (2 m cells, obstacles inflated
by 1.5·r_o) is built by the caller from the world.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
Cell = tuple[int, int, int]

#: The 26 neighbour offsets of a cell and their lengths (cells).
_MOVES = [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)]
_COSTS = [math.sqrt(dx * dx + dy * dy + dz * dz) for dx, dy, dz in _MOVES]


class NoPath(ValueError):
    """A* found no free path between the two cells."""


def astar(free: NDArray[np.bool_], start: Cell, goal: Cell) -> list[Cell]:
    """The shortest 26-connected path of free cells from ``start`` to ``goal``, both included.

    Raises :class:`NoPath` if either end is blocked or no path exists. Ties are broken by the
    order in which cells were reached, so the same grid always gives the same path.
    """
    shape = free.shape
    for name, c in (("start", start), ("goal", goal)):
        if not all(0 <= c[k] < shape[k] for k in range(3)) or not free[c]:
            raise NoPath(f"the {name} cell {c} is outside the grid or blocked")
    # The search runs on flat indices of the grid padded by one blocked cell each side, so a
    # neighbour is one integer addition and needs no bounds test (issue 13: the baseline's
    # replanning was a fifth of its run's CPU; same expansions, same order, same path).
    sx, sy = padded_strides(shape)
    cells = np.pad(np.asarray(free, dtype=bool), 1).ravel().tobytes()
    moves = [(dx * sx + dy * sy + dz, cost) for (dx, dy, dz), cost in zip(_MOVES, _COSTS, strict=True)]
    gx, gy, gz = goal[0] + 1, goal[1] + 1, goal[2] + 1
    s = (start[0] + 1) * sx + (start[1] + 1) * sy + start[2] + 1
    g_flat = gx * sx + gy * sy + gz
    sqrt = math.sqrt

    def h(n: int) -> float:
        x, r = divmod(n, sx)
        y, z = divmod(r, sy)
        return sqrt((x - gx) ** 2 + (y - gy) ** 2 + (z - gz) ** 2)

    best = {s: 0.0}
    came: dict[int, int] = {}
    order = itertools.count()
    frontier = [(h(s), next(order), s)]
    closed: set[int] = set()
    push, pop = heapq.heappush, heapq.heappop
    while frontier:
        _, _, cell = pop(frontier)
        if cell == g_flat:
            path = [cell]
            while path[-1] in came:
                path.append(came[path[-1]])
            return [_unflat(c, sx, sy) for c in reversed(path)]
        if cell in closed:
            continue
        closed.add(cell)
        g = best[cell]
        for off, cost in moves:
            n = cell + off
            if not cells[n]:
                continue
            ng = g + cost
            if ng < best.get(n, math.inf) - 1e-12:
                best[n] = ng
                came[n] = cell
                push(frontier, (ng + h(n), next(order), n))
    raise NoPath(f"no free path from {start} to {goal}")


def _unflat(n: int, sx: int, sy: int) -> Cell:
    """The unpadded cell of a padded flat index."""
    x, r = divmod(n, sx)
    y, z = divmod(r, sy)
    return (x - 1, y - 1, z - 1)


def padded_strides(shape: tuple[int, ...]) -> tuple[int, int]:
    """The x and y strides of flat indices into a grid of ``shape`` padded by one cell each side."""
    sy = shape[2] + 2
    return (shape[1] + 2) * sy, sy


def flat_index(cell: Cell, shape: tuple[int, ...]) -> int:
    """The padded flat index of ``cell`` (see :func:`padded_strides`)."""
    sx, sy = padded_strides(shape)
    return (cell[0] + 1) * sx + (cell[1] + 1) * sy + cell[2] + 1


@dataclass(frozen=True, eq=False)
class GridGraph:
    """The 26-connected graph of a grid's free cells with A*'s move costs, over padded flat
    indices (:func:`flat_index`), in scipy's compressed rows: built once for a grid, then
    searched for any grid whose free cells are among its own (:meth:`fields`)."""

    shape: tuple[int, ...]
    indptr: NDArray[np.int64]
    indices: NDArray[np.int64]
    costs: Array
    origins: NDArray[np.int64]  #: each edge's first cell (the row of ``indices``' entry)

    @classmethod
    def of(cls, free: NDArray[np.bool_]) -> GridGraph:
        from scipy.sparse import csr_matrix

        shape = free.shape
        flat = np.pad(np.asarray(free, dtype=bool), 1).ravel()
        sx, sy = padded_strides(shape)
        cells = np.flatnonzero(flat)
        rows, cols, costs = [], [], []
        for (dx, dy, dz), cost in zip(_MOVES, _COSTS, strict=True):
            to = cells + (dx * sx + dy * sy + dz)
            ok = flat[to]  # the padding is blocked: no move leaves the grid
            rows.append(cells[ok])
            cols.append(to[ok])
            costs.append(np.full(int(ok.sum()), cost))
        g = csr_matrix((np.concatenate(costs), (np.concatenate(rows), np.concatenate(cols))), shape=(flat.size,) * 2)
        origins = np.repeat(np.arange(flat.size), np.diff(g.indptr))
        return cls(shape, g.indptr, g.indices, np.asarray(g.data, dtype=float), origins)

    def fields(self, free: NDArray[np.bool_], goals: list[Cell]) -> Array:
        """Each goal's field of shortest distances ``(G, P)`` (cells) on ``free`` (of this
        graph's shape, its free cells among the graph's): one backward Dijkstra per goal
        (scipy's ``csgraph``), the moves into or out of a cell ``free`` blocks cut (an infinite
        cost). Inf where blocked or cut off."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        shape = self.shape
        flat = np.pad(np.asarray(free, dtype=bool), 1).ravel()
        out = np.full((len(goals), flat.size), math.inf)
        reach = [k for k, g in enumerate(goals) if all(0 <= g[i] < shape[i] for i in range(3)) and free[g]]
        if reach:
            costs = self.costs.copy()
            costs[~(flat[self.origins] & flat[self.indices])] = math.inf
            graph = csr_matrix((costs, self.indices, self.indptr), shape=(flat.size,) * 2)
            out[reach] = dijkstra(graph, directed=True, indices=[flat_index(goals[k], shape) for k in reach])
        return out


def goal_fields(free: NDArray[np.bool_], goals: list[Cell]) -> Array:
    """Each goal's field of shortest 26-connected distances ``(G, P)`` (cells), over the padded
    flat grid (:func:`flat_index`; inf where blocked or cut off): one backward Dijkstra per goal
    on the grid's graph (:class:`GridGraph`), with A*'s move costs.

    On a grid that does not change, the shortest path from any cell to a goal is read off its
    field (:func:`descend`), so a vehicle that replans toward a fixed goal every few seconds needs
    the search once per flight, not once per replan (issue 13: the searches were a fifth of the
    baseline's CPU)."""
    return GridGraph.of(free).fields(free, goals)


def descend(free: NDArray[np.bool_], field: Array, start: Cell) -> list[Cell]:
    """A shortest 26-connected path of free cells from ``start`` to the goal of ``field`` (a row
    of :func:`goal_fields`), both included: from each cell, the neighbour with the least move
    cost plus distance to go (the first of :data:`_MOVES` among equals). Its length is A*'s
    (:func:`astar`); among paths of one length it may take another. Raises :class:`NoPath` if
    ``start`` is blocked or cut off from the goal."""
    shape = free.shape
    if not all(0 <= start[k] < shape[k] for k in range(3)) or not free[start]:
        raise NoPath(f"the start cell {start} is outside the grid or blocked")
    sx, sy = padded_strides(shape)
    cell = flat_index(start, shape)
    if not math.isfinite(field[cell]):
        raise NoPath(f"no free path from {start} to the goal")
    offsets = np.array([dx * sx + dy * sy + dz for dx, dy, dz in _MOVES])
    costs = np.array(_COSTS)
    path = [cell]
    while field[cell] > 0.0:
        cell = int(offsets[np.argmin(costs + field[cell + offsets])]) + cell
        path.append(cell)
    return [_unflat(c, sx, sy) for c in path]


def path_length(points: ArrayLike) -> float:
    """Total length of the polyline through ``points`` ``(K, D)``."""
    p = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=-1).sum())


def smooth_path(waypoints_m: ArrayLike, spacing_m: float) -> Array:
    """Samples ``(M, 3)`` every ~``spacing_m`` along the cubic B-spline through ``waypoints_m``
    ``(K, 3)`` (chord-length parameter; fewer than 4 waypoints: the spline of their degree)."""
    from scipy.interpolate import make_interp_spline  # only the baseline needs scipy

    w = np.asarray(waypoints_m, dtype=float)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=-1) > 1e-9])
    w = w[keep]  # repeated waypoints would give a zero-length chord
    if len(w) < 2:
        return w.copy()
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=-1))])
    spline = make_interp_spline(s, w, k=min(3, len(w) - 1))
    n = max(2, int(math.ceil(s[-1] / spacing_m)) + 1)
    return np.asarray(spline(np.linspace(0.0, s[-1], n)), dtype=float)
