"""The APF-A* baseline's path planner (article §3.1.3; issue 13 part 1): A* on a 3-D occupancy
grid and the cubic spline that smooths its path. Not yet flown by ``sim`` (issue 13 is open).

- :func:`astar` searches a boolean grid (True = free) with 26-connected moves, each costing its
  Euclidean length in cells, and the Euclidean distance to the goal as heuristic (the article's
  ``‖p_n − p_goal‖``). The heuristic is consistent, so the path is a shortest one on the grid.
- :func:`smooth_path` fits a cubic B-spline through the waypoints (scipy's
  ``make_interp_spline``, parameterised by chord length) and samples it every ``spacing_m``:
  it passes through every waypoint, as the article's "smoothed by a cubic B-spline" path must to
  stay in the cells A* found free.

Pure functions: arrays in, arrays out, no state. The grid itself (2 m cells, obstacles inflated
by 1.5·r_o) is built by the caller from the world.
"""

from __future__ import annotations

import heapq
import itertools
import math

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
    gx, gy, gz = goal

    def h(c: Cell) -> float:
        return math.sqrt((c[0] - gx) ** 2 + (c[1] - gy) ** 2 + (c[2] - gz) ** 2)

    best = {start: 0.0}
    came: dict[Cell, Cell] = {}
    order = itertools.count()
    frontier = [(h(start), next(order), start)]
    closed: set[Cell] = set()
    while frontier:
        _, _, cell = heapq.heappop(frontier)
        if cell == goal:
            path = [cell]
            while path[-1] in came:
                path.append(came[path[-1]])
            return path[::-1]
        if cell in closed:
            continue
        closed.add(cell)
        g = best[cell]
        x, y, z = cell
        for (dx, dy, dz), cost in zip(_MOVES, _COSTS, strict=True):
            n = (x + dx, y + dy, z + dz)
            if not (0 <= n[0] < shape[0] and 0 <= n[1] < shape[1] and 0 <= n[2] < shape[2]) or not free[n]:
                continue
            ng = g + cost
            if ng < best.get(n, math.inf) - 1e-12:
                best[n] = ng
                came[n] = cell
                heapq.heappush(frontier, (ng + h(n), next(order), n))
    raise NoPath(f"no free path from {start} to {goal}")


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
