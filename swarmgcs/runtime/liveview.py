"""The pilot's terminal display during ``swarmgcs fly``, drawn with rich on stderr.

:func:`render` is pure: a :class:`SwarmStatus` in, a rich renderable out. :class:`LiveView`
redraws it at most ~4 times a second, on stderr so that stdout stays clean for ``--json``.
When stderr is not a terminal (CI, a pipe) it prints one plain line per phase change instead;
when disabled (``--quiet``) it prints nothing at all.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from types import TracebackType

from rich.console import Console, Group, JustifyMethod, RenderableType
from rich.live import Live
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from swarmgcs.flight.status import SwarmStatus, VehicleStatus

__all__ = [
    "REDRAW_INTERVAL_S",
    "STALE_AFTER_S",
    "LiveView",
    "SwarmStatus",
    "VehicleStatus",
    "link_state",
    "phase_line",
    "render",
]

#: Telemetry older than this (s) on a link that is still up is shown as stale. Position arrives
#: at 30-50 Hz, so half a second without it is already a dozen missed messages.
STALE_AFTER_S = 0.5
#: Shortest time between two redraws (s): ~4 Hz is as fast as a person reads a table, and
#: redrawing at the 50 Hz control rate would cost the event loop for nothing.
REDRAW_INTERVAL_S = 0.25
#: Flags shown in red: the pilot must act or the vehicle is lost. Others are shown in yellow.
ALARM_FLAGS = frozenset({"FAILSAFE", "CRASHED", "COLLISION", "LOST", "EMERGENCY"})


def link_state(v: VehicleStatus, stale_after_s: float = STALE_AFTER_S) -> tuple[str, str]:
    """``(text, rich style)`` of a vehicle's link: ``ok``, ``stale 0.7 s`` or ``lost 3.2 s``."""
    if not v.link_ok:
        return f"lost {v.telemetry_age_s:.1f} s", "bold red"
    if v.telemetry_age_s > stale_after_s:
        return f"stale {v.telemetry_age_s:.1f} s", "yellow"
    return "ok", "green"


def _progress(p: float) -> float:
    return 0.0 if not math.isfinite(p) else min(max(p, 0.0), 1.0)


def _header(status: SwarmStatus) -> Table:
    p = _progress(status.leader_progress)
    grid = Table.grid(padding=(0, 1))
    grid.add_column(no_wrap=True)
    grid.add_column(width=30)
    grid.add_column(no_wrap=True)
    grid.add_row(
        Text.assemble(
            (status.mission, "bold"),
            "  phase ",
            (status.phase, "bold cyan"),
            f"  t {status.mission_time_s:7.1f} s  leader in tunnel",
        ),  # fmt: skip
        ProgressBar(total=1.0, completed=p, width=30),
        f"{100 * p:3.0f} %",
    )
    return grid


def _vehicle_table(status: SwarmStatus, stale_after_s: float) -> Table:
    table = Table(expand=False, header_style="bold")
    columns: tuple[tuple[str, JustifyMethod], ...] = (
        ("id", "right"), ("role", "left"), ("link", "left"), ("mode", "left"),
        ("armed", "left"), ("err m", "right"), ("trig", "right"), ("setpt Hz", "right"),
    )  # fmt: skip
    for name, justify in columns:
        table.add_column(name, justify=justify, no_wrap=True)
    table.add_column("flags", min_width=8)  # the only column that may wrap
    for v in status.vehicles:
        link_text, link_style = link_state(v, stale_after_s)
        flags = Text(" ").join(Text(f, style="bold red" if f in ALARM_FLAGS else "yellow") for f in v.flags)
        table.add_row(
            str(v.id),
            v.role,
            Text(link_text, style=link_style),
            v.mode,
            Text("ARMED", style="bold") if v.armed else Text("disarmed", style="dim"),
            "—" if v.error_m is None or not math.isfinite(v.error_m) else f"{v.error_m:.2f}",
            str(v.triggers),
            f"{v.setpoint_rate_hz:.1f}",
            flags,
        )
    return table


def render(status: SwarmStatus, stale_after_s: float = STALE_AFTER_S) -> RenderableType:
    """The whole display for ``status``: header (mission, phase, time, leader's progress bar),
    a table with one row per vehicle, and the message line if any. Pure: no I/O."""
    parts: list[RenderableType] = [_header(status), _vehicle_table(status, stale_after_s)]
    if status.message:
        parts.append(Text(status.message, style="bold"))
    return Group(*parts)


def phase_line(status: SwarmStatus) -> str:
    """The plain line printed on a phase change when there is no live display."""
    return (
        f"[{status.mission_time_s:7.1f} s] {status.mission}: phase {status.phase}"
        f" (leader {100 * _progress(status.leader_progress):.0f} % through the tunnel)"
    )


class LiveView:
    """Redraws :func:`render` of the latest status, at most every ``min_interval_s`` (and at
    once on a phase change).

    ``console`` defaults to a rich console on stderr. ``enabled=False`` (``--quiet``): nothing is
    ever written. If the console is not a terminal, no live display: one :func:`phase_line` per
    phase change. ``clock`` (monotonic s) can be injected for tests.
    """

    def __init__(
        self,
        console: Console | None = None,
        *,
        enabled: bool = True,
        min_interval_s: float = REDRAW_INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.console = console if console is not None else Console(stderr=True)
        self.enabled = enabled
        self.min_interval_s = min_interval_s
        self._clock = clock
        self._live: Live | None = None
        self._last_draw_s = -math.inf
        self._pending: SwarmStatus | None = None
        self._last_phase: str | None = None
        self.draws = 0  #: redraws of the live display so far

    @property
    def live(self) -> bool:
        """True while a live display is shown (enabled, started, on a terminal)."""
        return self._live is not None

    def start(self) -> None:
        """Start the live display (if enabled and on a terminal). Idempotent."""
        if not self.enabled or self._live is not None or not self.console.is_terminal:
            return
        # stdout is not redirected: it carries --json. stderr is, so log lines appear above.
        self._live = Live(console=self.console, auto_refresh=False, redirect_stdout=False, redirect_stderr=True)
        self._live.start()

    def update(self, status: SwarmStatus) -> None:
        """Show ``status``: redraw now if the last redraw is ``min_interval_s`` old or the phase
        changed (a phase change such as an abort must not wait), else keep it for the next
        redraw (or :meth:`stop`). On a terminal, updates before :meth:`start` are not shown."""
        if not self.enabled:
            return
        if self._live is None:
            if status.phase != self._last_phase:
                self._last_phase = status.phase
                if not self.console.is_terminal:
                    self.console.print(phase_line(status), markup=False, highlight=False, soft_wrap=True)
            return
        new_phase, self._last_phase = status.phase != self._last_phase, status.phase
        self._pending = status
        now = self._clock()
        if new_phase or now - self._last_draw_s >= self.min_interval_s:
            self._draw(now)

    def _draw(self, now: float) -> None:
        assert self._live is not None and self._pending is not None
        self._live.update(render(self._pending), refresh=True)
        self._pending = None
        self._last_draw_s = now
        self.draws += 1

    def stop(self) -> None:
        """Draw the last status if it is still pending, and end the live display. Idempotent."""
        if self._live is None:
            return
        if self._pending is not None:
            self._draw(self._clock())
        self._live.stop()
        self._live = None

    def __enter__(self) -> LiveView:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
