"""`swarmgcs fly` against its emulator child in lock step (issue 14 part 4): the same seed gives
the same flight, to the bit, whatever else the machine is doing.

Each personality flies ``missions/tunnel.yaml --seed 42`` twice, unpaced (``--speedup max``: the
tests' wall time is the two processes' own work); the second PX4 flight runs beside two CPU
burners (this is a 2-core box), which before lock-step made the emulator fall behind.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ..conftest import TUNNEL_YAML
from .test_fly_network import ENV, _fly, _offset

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


def _fly_seed_42(out: Path, personality: str) -> dict:
    proc = _fly(
        [
            str(TUNNEL_YAML),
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
            str(_offset()),
        ],
        timeout_s=400,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _burners(n: int = 2) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _same_flight(a: Path, b: Path, ma: dict, mb: dict) -> None:
    assert {k: ma[k] for k in KEYS} == {k: mb[k] for k in KEYS}
    ta, tb = np.load(a / "trajectory.npz"), np.load(b / "trajectory.npz")
    assert sorted(ta.files) == sorted(tb.files)
    for key in ta.files:
        np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_the_same_seed_flies_the_same_flight_idle_and_under_load(tmp_path, personality):
    first = _fly_seed_42(tmp_path / "a", personality)
    assert first["reached_goal"] and first["collisions"]["total"] == 0
    assert first["setpoint_rate_hz"] <= 10.0
    burners = _burners() if personality == "px4" else []
    try:
        second = _fly_seed_42(tmp_path / "b", personality)
    finally:
        for b in burners:
            b.kill()
            b.wait(10)
    _same_flight(tmp_path / "a", tmp_path / "b", first, second)
    kinds = [json.loads(line)["kind"] for line in (tmp_path / "b" / "events.jsonl").read_text().splitlines()]
    assert "lockstep_lost" not in kinds and "lockstep_bytes_lost" not in kinds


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
