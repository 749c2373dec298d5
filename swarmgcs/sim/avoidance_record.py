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
#: A local-minimum *event* (issue 13, the article's "local minimum events ... resulting in periodic
#: oscillations during error convergence") is a vehicle's stay in the §2.4.3 state (``λ_i >
#: λ_th``: the repulsion points against its motion) that lasts at least this long (s), inside the
#: bore, while the vehicle is off its target by more than the mission's goal tolerance: held
#: against its motion away from where the formation wants it, the potential-field trap. Reason
#: for each part, measured on training seeds 0–7 (docs/decisions.md, "Local-minimum events"): the
#: bare indicator is set for a frame or a few in any dodge, so entries count flicker (13 and 83 a
#: minute); of AETIPC's stays of 1 s, 32 of 54 were form-up before the entrance, where the
#: section's wall term is no wall, and the 22 in the bore were vehicles cruising past an obstacle
#: on their slots (error ≤ 0.44 m, speed ≥ 0.86 m/s); the baseline's 67 in the bore were 2–75 m off
#: their slots, some stalled (speed 0.03 m/s). The same rule for both methods; the bare entries
#: are kept beside it.
LOCAL_MINIMUM_DWELL_S = 1.0
#: A vehicle-tick counts as a close pass when its obstacle clearance (surface to surface) is
#: below this: a centre distance under 3.5 m, about twice d_safe = 1.7 m.
NEAR_MISS_M = 2.0


class AvoidanceRecord:
    """One run's avoidance history for ``n`` vehicles, room for ``capacity`` ticks; call
    :meth:`record` once per control tick. ``frame_ticks``: control ticks per perception frame;
    ``dwell_frames``: frames a stay in a local minimum must last to be an event
    (:func:`dwell_frames`)."""

    def __init__(self, world: World, n: int, capacity: int, frame_ticks: int, dwell_frames: int = 1) -> None:
        self.gap_m = float(world.obstacles.radii_m.max()) + world.uav_radius_m if len(world.obstacles) else 0.0
        self.frame_ticks = frame_ticks
        #: ρ_avoid per tick ``(T, N)`` and the near-miss count per top-down cell.
        self.rho = np.zeros((capacity, n))
        self.length = 0
        nx = int(round((RISK_X_M[1] - RISK_X_M[0]) / RISK_CELL_M))
        ny = int(round((RISK_Y_M[1] - RISK_Y_M[0]) / RISK_CELL_M))
        self.near_miss = np.zeros((nx, ny), dtype=np.int64)
        self.trapped_ticks = 0
        #: Local-minimum entries: a vehicle's flag going from clear on one frame to set on the next
        #: (set on the first frame counts); and events: stays of ``dwell_frames`` frames or more
        #: (counted on the frame a stay reaches that length).
        self.trapped_entries = 0
        self.trapped_events = 0
        self.dwell_frames = dwell_frames
        self._trapped = np.zeros(n, dtype=bool)
        self._run = np.zeros(n, dtype=np.int64)  #: each vehicle's frames in its current stay
        self._counted = np.zeros(n, dtype=bool)  #: its current stay is counted as an event

    def record(self, p: Array, tick: AvoidanceTick, off: NDArray[Any] | bool = True) -> None:
        """Record one control tick of vehicles at ``p`` ``(N, 3)``: its ρ_avoid and, on a
        perception frame, the close passes and the vehicles in a local minimum (``off``: as
        :meth:`record_frame`'s)."""
        frame = tick.perceived
        if frame is not None:
            self.record_frame(p, frame.d_obs_m, frame.field.trapped, off)
        if self.length < self.rho.shape[0]:
            self.rho[self.length] = tick.rho_avoid
            self.length += 1

    def set_frames(
        self, trapped_ticks: int, entries: int, events: int, run: NDArray[np.int64], counted: NDArray[np.bool_]
    ) -> None:
        """The frame counts as recorded elsewhere (the batched simulator records every seed's
        frames in arrays, its near-miss map a view of them): the local-minimum time in control
        ticks, its entries and events, each vehicle's frames in its stay and whether that stay
        was counted ``(N,)``."""
        self.trapped_ticks = trapped_ticks
        self.trapped_entries = entries
        self.trapped_events = events
        self._run = np.array(run, dtype=np.int64)
        self._counted = np.array(counted, dtype=bool)
        self._trapped = self._run > 0

    def record_frame(self, p: Array, d_obs_m: Array, trapped: NDArray[Any], off: NDArray[Any] | bool = True) -> None:
        """One perception frame of vehicles at ``p`` ``(N, 3)``: ``d_obs_m`` ``(N,)`` each one's
        nearest obstacle centre distance, ``trapped`` ``(N,)`` its local-minimum flag, ``off``
        ``(N,)`` whether it is in the bore and off its target (:func:`off_target`). Call it on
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
        self.trapped_entries += int(np.count_nonzero(trapped & ~self._trapped))
        self._run, self._counted, new = stays(self._run, self._counted, trapped, off, self.dwell_frames)
        self.trapped_events += int(np.count_nonzero(new))
        self._trapped = np.array(trapped, dtype=bool)

    def metrics(self, dt_s: float, weights: bool = True) -> dict[str, Any]:
        """Figures for the run's metrics: mean/p90 of ρ_avoid (``weights``: not for the baseline,
        which has none), local-minimum time, entries and events, near misses.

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
        out["local_minimum_entries"] = self.trapped_entries
        out["local_minimum_events"] = self.trapped_events
        out["near_miss_time_s"] = float(self.near_miss.sum() * dt_s)
        out["near_miss_cells"] = [[int(a), int(b), int(self.near_miss[a, b])] for a, b in zip(ix, iy, strict=True)]
        return out


def dwell_frames(dt_s: float, frame_ticks: int) -> int:
    """Perception frames of control tick ``dt_s`` s, one per ``frame_ticks`` ticks, in
    :data:`LOCAL_MINIMUM_DWELL_S` (at least one)."""
    return max(1, int(np.ceil(LOCAL_MINIMUM_DWELL_S / (dt_s * frame_ticks) - 1e-9)))


def off_target(in_section: NDArray[Any], error_m: Array, tolerance_m: float) -> NDArray[np.bool_]:
    """Where a vehicle may be in a local-minimum event ``(..., N)``: in the bore and farther than
    ``tolerance_m`` (the mission's goal tolerance) from its target."""
    return np.asarray(in_section, dtype=bool) & (np.asarray(error_m) > tolerance_m)


def stays(
    run: NDArray[np.int64], counted: NDArray[np.bool_], trapped: NDArray[Any], off: NDArray[Any] | bool, dwell: int
) -> tuple[NDArray[np.int64], NDArray[np.bool_], NDArray[np.bool_]]:
    """One frame of the local-minimum stays ``(..., N)``: each vehicle's frames in its current
    stay, whether the stay has been counted, and the events of this frame: stays ``dwell``
    frames long or longer, not counted yet, of vehicles ``off`` their target in the bore."""
    run = np.where(trapped, run + 1, 0)
    new = (run >= dwell) & np.asarray(off, dtype=bool) & ~counted
    return run, (counted | new) & (run > 0), new
