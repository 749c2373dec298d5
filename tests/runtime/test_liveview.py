"""The live view shows what a pilot needs, redraws at most ~4 Hz, and keeps quiet when asked."""

from __future__ import annotations

import io
from typing import Any

import pytest
from rich.console import Console

from swarmgcs.runtime.liveview import LiveView, SwarmStatus, VehicleStatus, link_state, render


def _vehicle(i: int, **kw) -> VehicleStatus:
    base: dict[str, Any] = dict(
        id=i,
        role="leader" if i == 1 else "follower",
        link_ok=True,
        telemetry_age_s=0.05,
        mode="OFFBOARD",
        armed=True,
        error_m=None if i == 1 else 0.1 * i,
        triggers=3 * i,
        setpoint_rate_hz=20.0,
        flags=(),
    )
    base.update(kw)
    return VehicleStatus(**base)


def _status(
    phase: str = "transit",
    t_s: float = 12.0,
    message: str = "vehicle 3 lost: holding formation without it",
) -> SwarmStatus:
    return SwarmStatus(
        mission="tunnel",
        phase=phase,
        mission_time_s=t_s,
        leader_progress=0.42,
        vehicles=(
            _vehicle(1),
            _vehicle(2, telemetry_age_s=0.7, mode="GUIDED"),
            _vehicle(3, link_ok=False, telemetry_age_s=3.2, armed=False, flags=("FAILSAFE",)),
            _vehicle(4, mode="POSCTL", flags=("CRASHED", "GEOFENCE")),
        ),
        message=message,
    )


def _text(renderable, width: int = 100) -> str:
    buf = io.StringIO()
    Console(file=buf, width=width, force_terminal=False).print(renderable)
    return buf.getvalue()


def _row(text: str, vehicle_id: int) -> str:
    (line,) = [ln for ln in text.splitlines() if ln.split("│")[1:2] and ln.split("│")[1].strip() == str(vehicle_id)]
    return line


def test_render_shows_phase_progress_and_every_vehicle():
    text = _text(render(_status()))
    header = text.splitlines()[0]
    assert "tunnel" in header and "phase transit" in header and "12.0 s" in header
    assert "42 %" in header and "━" in header  # the progress bar is drawn
    assert "vehicle 3 lost: holding formation without it" in text
    row1, row2, row3, row4 = (_row(text, i) for i in (1, 2, 3, 4))
    assert "leader" in row1 and "ok" in row1 and "OFFBOARD" in row1 and "ARMED" in row1
    assert "—" in row1  # the leader has no formation error
    assert "stale 0.7 s" in row2 and "GUIDED" in row2 and "0.20" in row2 and "6" in row2
    assert "lost 3.2 s" in row3 and "disarmed" in row3 and "FAILSAFE" in row3
    assert "ok" not in row3.replace("lost", "")
    assert "POSCTL" in row4 and "CRASHED GEOFENCE" in row4 and "20.0" in row4
    assert all(len(line) <= 100 for line in text.splitlines())


def test_render_fits_and_clamps_progress():
    done = SwarmStatus("tunnel", "exit", 80.0, 1.0000001, (_vehicle(1),))
    assert "100 %" in _text(render(done))
    before = SwarmStatus("tunnel", "takeoff", 0.0, -0.2, (_vehicle(1),))
    assert "  0 %" in _text(render(before))


def test_link_state_colours():
    assert link_state(_vehicle(1)) == ("ok", "green")
    assert link_state(_vehicle(1, telemetry_age_s=0.7)) == ("stale 0.7 s", "yellow")
    assert link_state(_vehicle(1, link_ok=False, telemetry_age_s=3.24)) == (
        "lost 3.2 s",
        "bold red",
    )
    colour = Console(file=io.StringIO(), width=100, force_terminal=True, color_system="truecolor")
    colour.print(render(_status()))
    out = colour.file.getvalue()
    assert "\x1b[1;31mlost 3.2 s" in out and "\x1b[33mstale 0.7 s" in out and "\x1b[32mok" in out


@pytest.mark.parametrize(
    "kw,needle",
    [
        ({"role": "wingman"}, "role"),
        ({"telemetry_age_s": -1.0}, ">= 0"),
        ({"triggers": -1}, ">= 0"),
    ],
)
def test_vehicle_status_validates(kw, needle):
    with pytest.raises(ValueError, match=needle):
        _vehicle(2, **kw)


class FakeClock:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


def _tty_view(clock: FakeClock) -> tuple[LiveView, io.StringIO]:
    out = io.StringIO()
    console = Console(file=out, width=100, force_terminal=True, color_system=None)
    return LiveView(console, clock=clock), out


def test_updates_10_ms_apart_draw_once_then_the_next_after_the_interval():
    clock = FakeClock()
    view, out = _tty_view(clock)
    view.start()
    assert view.live
    view.update(_status(message="first update"))
    clock.t_s += 0.010
    view.update(_status(message="second update"))
    assert view.draws == 1
    assert "first update" in out.getvalue() and "second update" not in out.getvalue()
    clock.t_s += 0.300
    view.update(_status(message="third update"))
    assert view.draws == 2 and "third update" in out.getvalue()
    clock.t_s += 0.010
    view.update(_status(message="fourth update"))
    assert view.draws == 2 and "fourth update" not in out.getvalue()
    view.stop()  # the last status is not lost: stop draws it
    assert view.draws == 3 and "fourth update" in out.getvalue()
    view.stop()
    assert view.draws == 3 and not view.live


def test_a_phase_change_is_drawn_at_once():
    clock = FakeClock()
    view, out = _tty_view(clock)
    with view:
        view.update(_status("transit"))
        clock.t_s += 0.010
        view.update(_status("abort"))
        assert view.draws == 2 and "phase abort" in out.getvalue()
        clock.t_s += 0.010
        view.update(_status("abort"))
        assert view.draws == 2


def test_a_steady_50_hz_stream_redraws_at_4_hz():
    clock = FakeClock()
    view, _ = _tty_view(clock)
    with view:
        for i in range(100):  # 2 s at 50 Hz
            view.update(_status(t_s=i * 0.02))
            clock.t_s += 0.02
    assert 8 <= view.draws <= 9


def test_disabled_view_writes_nothing_even_on_a_terminal():
    out = io.StringIO()
    view = LiveView(Console(file=out, force_terminal=True), enabled=False)
    with view:
        for phase in ("takeoff", "transit", "exit"):
            view.update(_status(phase))
    assert out.getvalue() == "" and view.draws == 0 and not view.live


def test_not_a_terminal_prints_one_plain_line_per_phase_change():
    out = io.StringIO()
    view = LiveView(Console(file=out, width=100, force_terminal=False), clock=FakeClock())
    with view:
        assert not view.live
        for phase in ("takeoff", "takeoff", "transit", "transit", "transit", "exit"):
            view.update(_status(phase))
    lines = out.getvalue().splitlines()
    assert [ln.split("phase ")[1].split()[0] for ln in lines] == ["takeoff", "transit", "exit"]
    assert lines[1] == "[   12.0 s] tunnel: phase transit (leader 42 % through the tunnel)"
    assert "\x1b" not in out.getvalue() and view.draws == 0


def test_default_console_is_stderr_and_stdout_stays_clean(capsys):
    view = LiveView()  # stderr is captured by pytest: not a terminal
    with view:
        view.update(_status("takeoff"))
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "phase takeoff" in captured.err
