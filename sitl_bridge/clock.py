"""Lock-step simulated time at speedup K.

Simulated time advances only in whole physics steps. The asyncio layer asks :meth:`steps_due`
how many steps wall time allows and runs exactly those; a late host never skips physics.
If the host falls more than ``max_catchup_wall_s`` behind, the clock re-anchors instead of
bursting, so simulated time runs slower than K× wall; the wall time so lost is :attr:`slip_wall_s`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class LockstepClock:
    """Sim time = ``steps · step_s``; target = ``(wall − anchor) · speedup``."""

    step_s: float
    speedup: float
    #: Largest wall-time backlog worked off in a burst. Reason: on a shared 2-core host with two
    #: CPU-bound neighbours the bridge was descheduled for up to ~150 ms at a time (measured
    #: with tools/bench_bridge.py); 200 ms absorbs that, while a burst still bunches at most
    #: 10 samples of a 50 Hz stream. Longer stalls slow sim time instead (``slip_wall_s``).
    max_catchup_wall_s: float = 0.2
    #: ... and never more than this much sim time in one burst. Reason: a burst runs sim time
    #: faster than wall time, so a client streaming setpoints at wall rate (MAVSDK 20 Hz, a GCS
    #: keep-alive at 2.5 Hz) would look silent to the autopilot's loss timers, which count sim
    #: time; 0.1 s stays below PX4's 0.5 s offboard proof-of-life and COM_OF_LOSS_T.
    max_catchup_sim_s: float = 0.1
    wall: Callable[[], float] = field(default=time.monotonic)
    steps: int = 0
    slip_wall_s: float = 0.0
    _anchor_wall_s: float | None = None
    _anchor_steps: int = 0

    def _now_wall(self) -> float:
        clock: Callable[[], float] = self.wall
        return clock()

    @property
    def now_s(self) -> float:
        """Current simulated time, s."""
        return self.steps * self.step_s

    def start(self) -> None:
        self._anchor_wall_s = self._now_wall()
        self._anchor_steps = self.steps

    def _target_steps(self, wall_s: float) -> int:
        assert self._anchor_wall_s is not None
        elapsed_sim = (wall_s - self._anchor_wall_s) * self.speedup
        return self._anchor_steps + int(elapsed_sim / self.step_s + 1e-9)

    def steps_due(self) -> int:
        """How many steps to run now (0 if ahead); re-anchors when too far behind."""
        if self._anchor_wall_s is None:
            self.start()
        now = self._now_wall()
        due = self._target_steps(now) - self.steps
        burst_sim_s = min(self.max_catchup_wall_s * self.speedup, self.max_catchup_sim_s)
        max_burst = max(1, int(burst_sim_s / self.step_s + 1e-9))
        if due > max_burst:
            # Host is late: run a bounded burst and let sim time fall behind wall time.
            self.slip_wall_s += (due - max_burst) * self.step_s / self.speedup
            self._anchor_wall_s = now
            self._anchor_steps = self.steps + max_burst
            return max_burst
        return max(0, due)

    def advance(self) -> float:
        """Advance by one step; returns the new sim time."""
        self.steps += 1
        return self.now_s

    def wall_until_next_step(self) -> float:
        """Wall seconds until the next step is due (≥ 0)."""
        if self._anchor_wall_s is None:
            return 0.0
        next_wall = self._anchor_wall_s + (self.steps + 1 - self._anchor_steps) * self.step_s / self.speedup
        return max(0.0, next_wall - self._now_wall())

    @property
    def lag_s(self) -> float:
        """Simulated seconds the clock is behind ``speedup × wall`` right now (≥ 0)."""
        if self._anchor_wall_s is None:
            return 0.0
        return max(0.0, (self._target_steps(self._now_wall()) - self.steps) * self.step_s)
