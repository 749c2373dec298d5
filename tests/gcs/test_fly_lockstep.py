"""`swarmgcs fly` against its emulator child in lock step (issue 14 part 4): the same seed gives
the same flight, to the bit, whatever else the machine is doing.

Each personality flies the first half of ``missions/tunnel.yaml --seed 42`` twice at once, unpaced (``--speedup
max``: the wall time is the processes' own work), each flight load for the other on this 2-core
box; the PX4 pair also runs beside two CPU burners, which before lock-step made the emulator fall
behind, and one of its emulators is stopped (SIGSTOP) for 1.5 s mid-tunnel: a stall that only
delays that flight.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ..conftest import TUNNEL_YAML
from ..mission_text import hovering, short, write_variant
from .test_fly_network import ENV, _offset, _tlog_messages

pytestmark = [pytest.mark.network, pytest.mark.slow]

#: What must not change between two flights of one seed (the issue's "same result").
KEYS = (
    "reached_goal",
    "mission_time_s",
    "collisions",
    "formation_error_mean_m",
    "formation_error_p50_m",
    "formation_error_p90_m",
    "min_obstacle_clearance_m",
    "min_uav_separation_m",
    "triggers",
    "setpoints_sent",
    "control_ticks",
)


def _start(out: Path, personality: str, offset: int, mission: Path = TUNNEL_YAML) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarmgcs",
            "fly",
            str(mission),
            "--personality",
            personality,
            "--seed",
            "42",
            "--speedup",
            "max",
            "--json",
            "--quiet",
            "--out",
            str(out),
            "--port-offset",
            str(offset),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )


def _result(proc: subprocess.Popen) -> dict:
    stdout, stderr = proc.communicate(timeout=400)
    assert proc.returncode == 0, stderr
    return json.loads(stdout)


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _stall_the_emulator(fly_pid: int, events: Path, stall_s: float) -> None:
    """Once the formation phase has begun, stop the emulator child for ``stall_s`` wall s."""
    deadline = time.monotonic() + 300
    while not (events.exists() and '"phase":"formation"' in events.read_text()):
        assert time.monotonic() < deadline, "the flight never reached the formation phase"
        time.sleep(0.05)
    (emulator,) = _children(fly_pid)
    os.kill(emulator, signal.SIGSTOP)
    try:
        time.sleep(stall_s)  # the stall itself: nothing to wait for
    finally:
        os.kill(emulator, signal.SIGCONT)


def _burners(n: int = 2) -> list[subprocess.Popen]:
    """CPU burners, at nice 10 so the test's own wall time stays bounded (the full-priority case
    is measured in docs/decisions.md): they still take every idle cycle and preempt at wake-ups."""
    return [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=lambda: os.nice(10)) for _ in range(n)
    ]


def _same_flight(a: Path, b: Path, ma: dict, mb: dict) -> None:
    assert {k: ma[k] for k in KEYS} == {k: mb[k] for k in KEYS}
    ta, tb = np.load(a / "trajectory.npz"), np.load(b / "trajectory.npz")
    assert sorted(ta.files) == sorted(tb.files)
    for key in ta.files:
        np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_the_same_seed_flies_the_same_flight_idle_and_under_load(tmp_path, personality):
    """Two flights at once (each the other's load); for PX4 also two burners, and one flight's
    emulator stopped for 1.5 s mid-tunnel."""
    offset = _offset()
    burners = _burners() if personality == "px4" else []
    # Both fly the tunnel's first half with its five obstacles, holding at the goal: the same
    # checks of lock step at half the CPU (tests/mission_text.py); the PX4 flight is also checked
    # against the simulator on that mission. The article's whole mission is flown over MAVLink by
    # tests/gcs/test_flight.py (in memory, both autopilots), and the suite must stay under 5 min.
    mission = write_variant(tmp_path, "short.yaml", short, hovering)
    procs = []
    try:
        procs = [
            _start(tmp_path / "a", personality, offset, mission),
            _start(tmp_path / "b", personality, offset + 1000, mission),
        ]
        if personality == "px4":
            _stall_the_emulator(procs[1].pid, tmp_path / "b" / "events.jsonl", 1.5)
        first, second = (_result(p) for p in procs)
    finally:
        for p in procs + burners:
            if p.poll() is None:
                p.kill()
                p.wait(10)
    _same_flight(tmp_path / "a", tmp_path / "b", first, second)
    for run in ("a", "b"):
        kinds = [json.loads(line)["kind"] for line in (tmp_path / run / "events.jsonl").read_text().splitlines()]
        assert "lockstep_lost" not in kinds and "lockstep_bytes_lost" not in kinds
    _a_good_flight(tmp_path / "a", first, personality, mission)


def _a_good_flight(out: Path, m: dict, personality: str, mission: Path) -> None:
    """What ``swarmgcs fly`` on the embedded emulator must give (issue 5): the goal with no contact,
    at most 10 setpoints/s, PX4's formation error within 25 % of the simulator's on the same seed
    and plant, and the run folder: one readable tlog per vehicle, events, metrics, plots. (This was
    a flight of its own in test_fly_network.py; one of the pair above is the same flight.)"""
    assert m["reached_goal"] and m["collisions"]["total"] == 0
    assert m["setpoint_rate_hz"] <= 10.0
    assert m["min_obstacle_clearance_m"] >= 0.2
    if personality == "px4":  # the mission's own autopilot: the simulator flies the same plant
        from swarmgcs.mission import load_mission

        from ..conftest import simulated

        sim = simulated(load_mission(mission), 42).metrics
        assert abs(m["formation_error_p50_m"] - sim["formation_error_p50_m"]) <= 0.25 * sim["formation_error_p50_m"]
    for vid in range(1, 6):
        hb = _tlog_messages(out / f"vehicle{vid}.tlog", ["HEARTBEAT"])
        assert any(h.get_srcSystem() == vid for h in hb) and any(h.get_srcSystem() == 255 for h in hb)
    kinds = [json.loads(line)["kind"] for line in (out / "events.jsonl").read_text().splitlines()]
    assert {"phase", "setpoint", "goal", "end"} <= set(kinds)
    assert (out / "metrics.json").exists() and (out / "flight_3d.png").exists()


def test_an_emulator_that_cannot_start_fails_the_flight_at_once_with_its_log(tmp_path):
    offset = _offset()
    from sitl_bridge.config import PortPlan

    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", PortPlan(offset=offset).px4(0)[0][0]))  # vehicle 1's own port: taken
    try:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "swarmgcs",
                "fly",
                str(TUNNEL_YAML),
                "--speedup",
                "max",
                "--quiet",
                "--out",
                str(tmp_path / "run"),
                "--port-offset",
                str(offset),
            ],
            capture_output=True,
            text=True,
            timeout=60,
            env=ENV,
        )
    finally:
        blocker.close()
    assert proc.returncode == 1, proc.stderr
    assert "the emulator exited with status 1 before it was ready" in proc.stderr
    assert "address already in use" in proc.stderr.lower()  # the child's own last log lines


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--lockstep"], "--lockstep: for --connect URLs"),
        (["--speedup", "max", "--connect", "udpin:127.0.0.1:14540"], "--speedup max: only in lock step"),
    ],
)
def test_lockstep_and_max_speed_without_an_emulator_to_step_are_usage_errors(capsys, args, needle):
    from swarmgcs.cli.main import main
    from swarmgcs.mission import load_mission

    n = len(load_mission(TUNNEL_YAML).vehicles)  # one --connect per vehicle: only the option is wrong
    urls = [a for a in args if a.startswith("udpin:")]
    extra = [x for i in range(1, n) for x in ("--connect", f"udpin:127.0.0.1:{14540 + i}")] if urls else []
    assert main(["fly", str(TUNNEL_YAML), *args, *extra, "--quiet"]) == 2
    assert needle in capsys.readouterr().err
