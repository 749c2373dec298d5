"""`swarmgcs fly` as a user runs it: real loopback sockets, the emulator in its own process.

The embedded emulator flies in lock step (issue 14), so its flight runs unpaced (`--speedup max`)
and the Ctrl+C test at speedup 4; the separate ArduPilot bridge is real time, at speedup 4 (a
2-core CI box keeps up with margin).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl_bridge import emulator_urls

from ..conftest import ROOT, TUNNEL_YAML
from ..mission_text import clear, hovering, short, write_variant

pytestmark = [pytest.mark.network, pytest.mark.slow]
SPEEDUP = "4"
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


@pytest.fixture(scope="module")
def clear_yaml(tmp_path_factory) -> Path:
    """The tunnel's first half without obstacles, holding at the goal, for the tests about links
    and shutdown (tests/mission_text.py)."""
    return write_variant(tmp_path_factory.mktemp("missions"), "clear.yaml", clear, short, hovering)


def _offset() -> int:
    return random.randrange(50, 90) * 100 + random.randrange(0, 50)


def _fly(args: list[str], timeout_s: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "swarmgcs", "fly", *args], capture_output=True, text=True, timeout=timeout_s, env=ENV
    )


def _tlog_messages(path: Path, types: list[str]) -> list:
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    out = []
    while (msg := conn.recv_match(type=types)) is not None:
        out.append(msg)
    return out


def test_fly_connects_to_a_separate_ardupilot_bridge_with_its_own_homes(clear_yaml, tmp_path):
    """``sitl-bridge`` started apart (as SITL would be), ``fly --connect`` to each vehicle. Both in
    lock step (``sitl-bridge --lockstep``, ``fly --lockstep``): in real time at speedup 4 this
    flight lost telemetry for 2.4 s once with the box at load 4 (the ArduPilot plant alone needs
    0.6 of a core at that speed), and the test is about URLs and homes, not the host's timing."""
    offset = _offset()
    emu = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_bridge",
            "--mission",
            str(clear_yaml),
            "--personality",
            "ardupilot",
            "--speedup",
            SPEEDUP,
            "--port-offset",
            str(offset),
            "--ekf-origin-delay-s",
            "5",
            "--lockstep",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=ENV,
    )
    try:
        args = [str(clear_yaml), "--speedup", "max", "--json", "--quiet", "--out", str(tmp_path / "run")]
        args += ["--lockstep", "--port-offset", str(offset)]
        for url in emulator_urls("ardupilot", 5, offset):
            assert url.startswith("tcp:127.0.0.1:")
            args += ["--connect", url]
        proc = _fly(args)
    finally:
        emu.terminate()
        emu.wait(10)
    assert proc.returncode == 0, proc.stderr
    m = json.loads(proc.stdout)
    assert m["reached_goal"] and m["collisions"]["total"] == 0 and m["setpoint_rate_hz"] <= 10.0
    # every vehicle reported its own EKF origin: the homes differ, so do the origins
    origins = set()
    for vid in range(1, 6):
        msgs = _tlog_messages(tmp_path / "run" / f"vehicle{vid}.tlog", ["GPS_GLOBAL_ORIGIN"])
        assert msgs
        origins.add((msgs[-1].latitude, msgs[-1].longitude))
    assert len(origins) == 5


@pytest.mark.parametrize(
    ("sig", "status", "said"), [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")]
)
def test_ctrl_c_or_sigterm_mid_flight_leaves_every_vehicle_stopped_then_landing(
    clear_yaml, tmp_path, sig, status, said
):
    """The one stop path of fly (and agent: tests/agent/test_stop.py): the runner's safe stop
    on Ctrl+C and on SIGTERM, seen in each vehicle's own telemetry: hold then land accepted, the
    last heartbeat in AUTO.LAND."""
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarmgcs",
            "fly",
            str(clear_yaml),
            "--speedup",
            SPEEDUP,
            "--quiet",
            "--out",
            str(out),
            "--port-offset",
            str(_offset()),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    events = out / "events.jsonl"
    deadline = time.monotonic() + 120

    def mid_flight() -> bool:  # in the formation phase, with formation setpoints already sent
        text = events.read_text() if events.exists() else ""
        _, marker, after = text.partition('"phase":"formation"')
        return bool(marker) and after.count('"kind":"setpoint"') >= 20

    while not mid_flight():
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("the flight never got into the formation phase")
        time.sleep(0.05)  # polling the events file: the event itself is waited for
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert said in err
    for vid in range(1, 6):
        tlog = out / f"vehicle{vid}.tlog"
        acks = [a for a in _tlog_messages(tlog, ["COMMAND_ACK"]) if a.command == 176 and a.get_srcSystem() == vid]
        assert [a.result for a in acks[-2:]] == [0, 0]  # hold accepted, then land accepted
        beats = [h for h in _tlog_messages(tlog, ["HEARTBEAT"]) if h.get_srcSystem() == vid]
        last = beats[-1].custom_mode
        assert (last >> 16) & 0xFF == 4 and (last >> 24) & 0xFF == 6, f"vehicle {vid} not in AUTO.LAND"
    kinds = [json.loads(line)["kind"] for line in events.read_text().splitlines()]
    assert "signal" in kinds and "shutdown_done" in kinds and kinds[-1] == "end"


def test_a_bad_url_is_a_usage_error_before_anything_starts(tmp_path):
    urls = ["udp:127.0.0.1:5"] + ["udpin:127.0.0.1:14540"] * 4
    proc = _fly(
        [str(TUNNEL_YAML), "--out", str(tmp_path / "run"), *[a for u in urls for a in ("--connect", u)]], timeout_s=30
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad MAVLink URL 'udp:127.0.0.1:5'" in lines[0] and "udpin:" in lines[0]
    assert not (tmp_path / "run").exists()  # nothing started, nothing recorded
