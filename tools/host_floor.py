"""The host's own floor, measured beside a benchmark in the same run (issue 14).

:class:`HostFloor` sleeps 1 ms in a loop, on a thread of an otherwise idle process, and records
how late each sleep ends: the lateness any real-time figure of the benchmark sits on, since a
tick or a sample crosses at least one such wake-up. After each sleep it runs a fixed ~0.1 ms of
pure-Python work; that work taking over 20 ms means the vCPU was paused while it ran (the guest
then counts the pause as the thread's own CPU time). Both kinds count as stalls of the host.

``mode="thread"``: a thread of this process (right when this process only waits, e.g. on a
subprocess). ``mode="process"``: a spawned process of its own (right when this process does the
benchmark's work itself, so the sleeper does not measure our GIL or event loop instead).

    with HostFloor() as floor:
        run_the_benchmark()
    print(floor.summary())  # late_p50_ms, late_p99_ms, late_max_ms, stalls_over_20ms, ...
"""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
from typing import Any, Literal

PERIOD_S = 0.001
STALL_S = 0.020


def _sleep_loop(stop: Any, period_s: float, stall_s: float) -> dict[str, list]:
    """Sleep ``period_s`` until ``stop`` is set; lateness per sleep (s), and the stalls as
    ``(UNIX start s, ms)`` for late wake-ups and for slow fixed work."""
    late: list[float] = []
    stalls: list[tuple[float, float]] = []
    slow_work_ms: list[float] = []
    while not stop.is_set():
        t0, u0 = time.monotonic(), time.time()
        time.sleep(period_s)
        t1 = time.monotonic()
        late.append(t1 - t0 - period_s)
        if t1 - t0 - period_s > stall_s:
            stalls.append((u0, (t1 - t0) * 1e3))
        total = 0
        for k in range(3000):  # ~0.1 ms
            total += k
        t2 = time.monotonic()
        if t2 - t1 > stall_s:
            slow_work_ms.append((t2 - t1) * 1e3)
            stalls.append((u0 + (t1 - t0), (t2 - t1) * 1e3))
    return {"late_s": late, "stalls": stalls, "slow_work_ms": slow_work_ms}


def _child(conn: Any, stop: Any, period_s: float, stall_s: float) -> None:
    conn.send("looping")
    conn.send(_sleep_loop(stop, period_s, stall_s))
    conn.close()


def _percentile(sorted_values: list[float], q: float) -> float:
    """Linear-interpolated percentile ``q`` (0..100) of an already sorted list (numpy's default)."""
    if not sorted_values:
        return float("nan")
    x = (len(sorted_values) - 1) * q / 100.0
    lo = int(x)
    hi = min(lo + 1, len(sorted_values) - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (x - lo)


class HostFloor:
    """A 1 ms sleeper beside a benchmark; use as a context manager, then read :meth:`summary`."""

    def __init__(
        self, mode: Literal["thread", "process"] = "thread", period_s: float = PERIOD_S, stall_s: float = STALL_S
    ) -> None:
        self.mode = mode
        self.period_s = period_s
        self.stall_s = stall_s
        self.late_s: list[float] = []
        self.stalls: list[tuple[float, float]] = []  #: (UNIX start s, ms)
        self.slow_work_ms: list[float] = []
        self.duration_s = 0.0
        self._t0 = 0.0
        self._worker: Any = None
        self._result: dict[str, list] = {}

    def __enter__(self) -> HostFloor:
        self._t0 = time.monotonic()
        if self.mode == "process":
            ctx = mp.get_context("spawn")
            self._stop: Any = ctx.Event()
            self._conn, child_conn = ctx.Pipe(duplex=False)
            self._worker = ctx.Process(
                target=_child, args=(child_conn, self._stop, self.period_s, self.stall_s), daemon=True
            )
            self._worker.start()
            child_conn.close()
            if not self._conn.poll(60.0) or self._conn.recv() != "looping":  # started, not just spawned
                raise RuntimeError("the host-floor sleeper process did not start")
            self._t0 = time.monotonic()
        else:
            self._stop = threading.Event()

            def run() -> None:
                self._result = _sleep_loop(self._stop, self.period_s, self.stall_s)

            self._worker = threading.Thread(target=run, daemon=True)
            self._worker.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self.mode == "process":
            self._result = self._conn.recv()
            self._worker.join(10.0)
        else:
            self._worker.join()
        self.duration_s = time.monotonic() - self._t0
        self.late_s = self._result["late_s"]
        self.stalls = [tuple(s) for s in self._result["stalls"]]
        self.slow_work_ms = self._result["slow_work_ms"]

    def summary(self) -> dict[str, Any]:
        """Lateness of the 1 ms sleeps in ms (p50, p99, max), how many sleeps, how many stalls
        over 20 ms (late wake-ups, and the fixed work taking that long), the longest stall."""
        late = sorted(self.late_s)
        wake = sum(x > self.stall_s for x in late)
        return {
            "mode": self.mode,
            "sleep_ms": self.period_s * 1e3,
            "duration_s": round(self.duration_s, 3),
            "sleeps": len(late),
            "late_p50_ms": _percentile(late, 50) * 1e3,
            "late_p99_ms": _percentile(late, 99) * 1e3,
            "late_max_ms": (late[-1] if late else float("nan")) * 1e3,
            "stalls_over_20ms": wake + len(self.slow_work_ms),
            "late_wake_ups_over_20ms": wake,
            "fixed_work_over_20ms": len(self.slow_work_ms),
            "stall_max_ms": max((ms for _, ms in self.stalls), default=0.0),
        }

    def line(self) -> str:
        """The summary in one line, for a tool's text output."""
        s = self.summary()
        return (
            f"host floor ({s['mode']}, {s['duration_s']:.0f} s beside the run): a {s['sleep_ms']:g} ms sleep woke late "
            f"by p50 {s['late_p50_ms']:.3f} ms, p99 {s['late_p99_ms']:.2f} ms, max {s['late_max_ms']:.1f} ms "
            f"({s['sleeps']} sleeps); {s['stalls_over_20ms']} stalls over 20 ms "
            f"({s['late_wake_ups_over_20ms']} late wake-ups, {s['fixed_work_over_20ms']} in the fixed work)"
        )
