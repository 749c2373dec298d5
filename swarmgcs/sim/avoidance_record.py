"""What a simulated run records of its avoidance (issue 3): ``ρ_avoid`` per tick, close passes,
local minima (time in them and, issue 13 part 2, the events: entries into one).

The avoidance step itself is pure and lives in the core
(:func:`swarmgcs.core.avoidance_loop.avoidance_step`, its memory part of the swarm state); the
simulator hands each tick's :class:`~swarmgcs.core.avoidance_loop.AvoidanceTick` to an
:class:`AvoidanceRecord`, which keeps the history the metrics and plots read. The APF-A* baseline
has no avoidance step; the simulator hands its frames to :meth:`AvoidanceRecord.record_frame`
(the same near-miss map and local-minimum counts, on the same perception-frame ticks).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.avoidance_loop import AvoidanceTick
from swarmgcs.world.world import World

Array = NDArray[np.float64]

#: Top-down grid of the near-miss map (mission frame, m): covers the Table 1 tunnel
#: (x 10–90 m, centreline y 0–20 m, radius ≤ 20 m) with a margin; 2 m cells.
RISK_X_M = (0.0, 100.0)
RISK_Y_M = (-24.0, 46.0)
RISK_CELL_M = 2.0
#: A vehicle-tick counts as a close pass when its obstacle clearance (surface to surface) is
#: below this: a centre distance under 3.5 m, about twice d_safe = 1.7 m.
NEAR_MISS_M = 2.0


class AvoidanceRecord:
    """One run's avoidance history for ``n`` vehicles, room for ``capacity`` ticks; call
    :meth:`record` once per control tick. ``frame_ticks``: control ticks per perception frame."""

    def __init__(self, world: World, n: int, capacity: int, frame_ticks: int) -> None:
        self.gap_m = float(world.obstacles.radii_m.max()) + world.uav_radius_m if len(world.obstacles) else 0.0
        self.frame_ticks = frame_ticks
        #: ρ_avoid per tick ``(T, N)`` and the near-miss count per top-down cell.
        self.rho = np.zeros((capacity, n))
        self.length = 0
        nx = int(round((RISK_X_M[1] - RISK_X_M[0]) / RISK_CELL_M))
        ny = int(round((RISK_Y_M[1] - RISK_Y_M[0]) / RISK_CELL_M))
        self.near_miss = np.zeros((nx, ny), dtype=np.int64)
        self.trapped_ticks = 0
        #: Local-minimum events: a vehicle's entries into the local-minimum state (its flag going
        #: from clear on one frame to set on the next; set on the first frame counts).
        self.trapped_events = 0
        self._trapped = np.zeros(n, dtype=bool)

    def record(self, p: Array, tick: AvoidanceTick) -> None:
        """Record one control tick of vehicles at ``p`` ``(N, 3)``: its ρ_avoid and, on a
        perception frame, the close passes and the vehicles in a local minimum."""
        frame = tick.perceived
        if frame is not None:
            self.record_frame(p, frame.d_obs_m, frame.field.trapped)
        if self.length < self.rho.shape[0]:
            self.rho[self.length] = tick.rho_avoid
            self.length += 1

    def set_frames(self, trapped_ticks: int, trapped_events: int, trapped: NDArray[np.bool_]) -> None:
        """The frame counts as recorded elsewhere (the batched simulator records every seed's
        frames in arrays, its near-miss map a view of them): the local-minimum time in control
        ticks, its events and who was in one on the last frame ``(N,)``."""
        self.trapped_ticks = trapped_ticks
        self.trapped_events = trapped_events
        self._trapped = np.array(trapped, dtype=bool)

    def record_frame(self, p: Array, d_obs_m: Array, trapped: NDArray[Any]) -> None:
        """One perception frame of vehicles at ``p`` ``(N, 3)``: ``d_obs_m`` ``(N,)`` each one's
        nearest obstacle centre distance, ``trapped`` ``(N,)`` its local-minimum flag. Call it on
        frame ticks only (every ``frame_ticks`` control ticks)."""
        # The near-miss map and the local-minimum time count control ticks: a frame stands
        # for the frame_ticks ticks it is held.
        near = d_obs_m - self.gap_m < NEAR_MISS_M
        if np.count_nonzero(near):
            ix = ((p[near, 0] - RISK_X_M[0]) / RISK_CELL_M).astype(int)
            iy = ((p[near, 1] - RISK_Y_M[0]) / RISK_CELL_M).astype(int)
            ok = (ix >= 0) & (ix < self.near_miss.shape[0]) & (iy >= 0) & (iy < self.near_miss.shape[1])
            np.add.at(self.near_miss, (ix[ok], iy[ok]), self.frame_ticks)
        self.trapped_ticks += int(np.count_nonzero(trapped)) * self.frame_ticks
        self.trapped_events += int(np.count_nonzero(trapped & ~self._trapped))
        self._trapped = np.array(trapped, dtype=bool)

    def metrics(self, dt_s: float, weights: bool = True) -> dict[str, Any]:
        """Figures for the run's metrics: mean/p90 of ρ_avoid (``weights``: not for the baseline,
        which has none), local-minimum time and events, near misses.

        ``near_miss_cells`` is the sparse near-miss map ``[[ix, iy, vehicle-ticks], ...]`` on the
        ``RISK_*`` grid (a list, so the bench leaves it out of its statistics and the heat map
        reads it from ``runs.jsonl``).
        """
        rho = self.rho[: self.length]
        ix, iy = np.nonzero(self.near_miss)
        out: dict[str, Any] = {}
        if weights:
            out["avoidance_weight_mean"] = float(rho.mean()) if rho.size else 0.0
            out["avoidance_weight_p90"] = float(np.percentile(rho, 90)) if rho.size else 0.0
        out["local_minimum_time_s"] = self.trapped_ticks * dt_s
        out["local_minimum_events"] = self.trapped_events
        out["near_miss_time_s"] = float(self.near_miss.sum() * dt_s)
        out["near_miss_cells"] = [[int(a), int(b), int(self.near_miss[a, b])] for a, b in zip(ix, iy, strict=True)]
        return out
