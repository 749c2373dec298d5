"""The asyncio bridge: lock-step under speedup, faults on real links, CLI."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from sitl_bridge.bridge import Bridge  # noqa: E402
from sitl_bridge.cli import build_parser, config_from_args  # noqa: E402
from sitl_bridge.config import BridgeConfig, FaultConfig, LinkFault, LinkFaultRule  # noqa: E402

from ..conftest import ENV  # noqa: E402
from .helpers import free_port_plan  # noqa: E402


def _count(m, mtype: str, wall_s: float) -> list:
    got = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < wall_s:
        msg = m.recv_match(type=mtype, blocking=True, timeout=0.05)
        if msg is not None:
            got.append(msg)
    return got


@pytest.mark.network
def test_speedup_advances_sim_time_k_times_wall_in_whole_steps():
    """Sim time runs at K x wall, except for the wall time the host lost, which is reported.

    Stall-tolerant: the claim is the identity sim + lag + K·slip = K·wall, which holds however
    much the host stalls, with the clock's four figures read together on the bridge's own thread
    (read from this thread, a stall between two reads broke it: 7.76 against 9.75); the
    heartbeats are counted against the sim time that passed (1 Hz in sim time), not the wall
    time. The bound on the slip only checks that sim time did run well ahead of the wall (at
    least 2x); it was 0.3 of the wall time, and a run with two CPU burners on the shared 2-core
    box (load 7, a 1 ms sleeper woke p99 18 ms late) slipped 0.38 s in 1.03 s, so it is 0.75.
    """
    cfg = BridgeConfig(count=2, personality="px4", speedup=8.0, ports=free_port_plan(), telemetry_rate_hz=10.0)
    with Bridge(cfg) as bridge:
        m = mavutil.mavlink_connection(bridge.urls()[0], source_system=255)
        try:
            m.wait_heartbeat(timeout=5)
            clock = lambda: (bridge.now_s, time.monotonic(), bridge.slip_wall_s, bridge.lag_s)  # noqa: E731
            t_sim0, t_wall0, slip0, lag0 = bridge.call(clock)
            hbs = _count(m, "HEARTBEAT", 1.0)
            t_sim1, t_wall1, slip1, lag1 = bridge.call(clock)
            sim_dt, wall_dt, slip = t_sim1 - t_sim0, t_wall1 - t_wall0, slip1 - slip0
        finally:
            m.close()
        # Sim time runs at K x wall, except for wall time the host lost, which is reported
        # (slip) rather than made up by skipping physics, and the steps due but not yet run (lag).
        assert sim_dt + (lag1 - lag0) + 8.0 * slip == pytest.approx(8.0 * wall_dt, rel=0.05)
        assert slip < 0.75 * wall_dt
        assert abs(len(hbs) - sim_dt) <= 2  # 1 Hz in sim time (~8 per wall second on an idle host)
        assert bridge.sim.steps == round(bridge.now_s / cfg.dynamics.step_s)  # whole steps only
        assert bridge.errors == 0
        stamps = [h._timestamp for h in hbs]
        assert stamps == sorted(stamps)


@pytest.mark.network
def test_uplink_outage_and_downlink_latency_on_a_real_link():
    """An uplink outage drops what is sent in it; a downlink latency delays what is received.

    Without pauses that stand for events: the arm sent in the outage is shown dropped, not late,
    by the vehicle's own packet counter, unchanged until the outage ends and one up after the
    arm sent then is acknowledged (this client sends nothing else). The latency is the lower
    envelope of (sim time at receipt − time_boot_ms) over every LOCAL_POSITION_NED read in
    0.5 s: a late read by this thread raises it on some samples, not on all of them.
    """
    faults = FaultConfig(
        links=(
            LinkFaultRule(LinkFault(outages_s=((0.0, 4.0),)), vehicle=1, link=0, direction="up"),
            LinkFaultRule(LinkFault(latency_s=0.5), vehicle=2, link=0, direction="down"),
        )
    )
    cfg = BridgeConfig(
        count=2,
        personality="px4",
        speedup=4.0,
        ports=free_port_plan(),
        faults=faults,
        homes_m=((0, 0, 0), (0, 3, 0)),
        telemetry_rate_hz=10.0,
    )
    with Bridge(cfg) as bridge:
        m1 = mavutil.mavlink_connection(bridge.urls()[0], source_system=255)
        m2 = mavutil.mavlink_connection(bridge.urls()[1], source_system=255)
        try:
            m1.wait_heartbeat(timeout=5)
            # During the uplink outage, the arm command never reaches vehicle 1.
            ap = bridge.vehicles[0]
            packets = ap.counters.packets
            assert bridge.now_s < 3.5, "the test thread was stalled past the outage"
            m1.mav.command_long_send(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)
            while bridge.now_s < 4.1:
                assert not ap.armed and ap.counters.packets == packets
                time.sleep(0.02)  # polls sim time: the wait is for the outage's end
            m1.mav.command_long_send(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)
            acks = []
            deadline = time.monotonic() + 5
            while not acks[-1:] and time.monotonic() < deadline:
                ack = m1.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
                if ack is not None and ack.command == 400:
                    acks.append(ack)
            assert [a.result for a in acks] == [0] and ap.armed
            assert ap.counters.packets == packets + 1  # the second arm only: the first was lost
            # Vehicle 2's telemetry arrives 0.5 s (sim) late: its time_boot_ms lags the bridge.
            lags = []
            t0 = time.monotonic()
            while time.monotonic() - t0 < 0.5:
                lpn = m2.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.05)
                if lpn is not None:
                    lags.append(bridge.now_s - lpn.time_boot_ms / 1000.0)
            assert lags and 0.45 <= min(lags) <= 0.5 + 0.15 * 4.0
        finally:
            m1.close()
            m2.close()


def test_cli_parses_mission_faults_and_failures():
    args = build_parser().parse_args(
        [
            "--mission",
            "missions/tunnel.yaml",
            "--personality",
            "ardupilot",
            "--speedup",
            "5",
            "--link-fault",
            "loss=0.2,latency_s=0.05,outage=10-15,vehicle=1,link=0,dir=up",
            "--fail",
            "2@30:power",
            "--param",
            "GUID_TIMEOUT=2",
            "--ekf-origin-delay-s",
            "1",
        ]
    )
    cfg = config_from_args(args)
    assert cfg.count == 5 and cfg.personality == "ardupilot" and cfg.speedup == 5.0
    assert cfg.world is not None and cfg.homes_m[2] == (1.51, -8.49, 0.0)
    rule = cfg.faults.links[0]
    assert (rule.fault.loss, rule.fault.latency_s, rule.fault.outages_s) == (
        0.2,
        0.05,
        ((10.0, 15.0),),
    )
    assert (rule.vehicle, rule.link, rule.direction) == (1, 0, "up")
    assert cfg.faults.failures[0].vehicle == 2 and cfg.faults.failures[0].kind == "power"
    assert cfg.params == (("GUID_TIMEOUT", 2.0),) and cfg.timing.ekf_origin_delay_s == 1.0


def test_cli_spawn_points_and_errors():
    cfg = config_from_args(build_parser().parse_args(["--spawn", "0,0,0", "--spawn", "5,1,0"]))
    assert cfg.count == 2 and cfg.homes_m == ((0.0, 0.0, 0.0), (5.0, 1.0, 0.0))
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--fail", "1@2:explode"])


@pytest.mark.network
def test_python_m_sitl_bridge_runs_and_serves():
    ports = free_port_plan()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_bridge",
            "--count",
            "1",
            "--speedup",
            "2",
            "--port-offset",
            str(ports.offset),
        ],
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports.px4(0)[0][1]}", source_system=255)
        hb = m.wait_heartbeat(timeout=10)
        m.close()
        assert hb is not None and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert "vehicle 1: udpin:127.0.0.1:" in err
    assert "stopped at sim" in err and proc.returncode == 0  # SIGTERM stops it cleanly


#: A stand-in for ``swarmgcs fly``: starts the emulator as its child, with ``--parent-pid`` as fly
#: passes it, prints the child's pid, and waits to be killed.
_PARENT = """
import os, signal, subprocess, sys
child = subprocess.Popen([sys.executable, "-m", "sitl_bridge", "--count", "2", "--speedup", "2",
                          "--port-offset", sys.argv[1], "--parent-pid", str(os.getpid())],
                         stderr=open(sys.argv[2], "w"))
print(child.pid, flush=True)
signal.pause()
"""


def _gone(pid: int) -> bool:
    """Exited (or a zombie its new parent has not reaped yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.network
def test_an_emulator_whose_ground_station_is_killed_flies_on_then_exits_once_disarmed(tmp_path):
    """``swarmgcs fly`` killed outright (SIGKILL) cannot stop its emulator child: the child sees its
    parent gone, lets its vehicles live out their failsafes, and exits once none is armed (here
    none ever was), instead of running on for ever."""
    ports = free_port_plan()
    log = tmp_path / "emulator.log"
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT, str(ports.offset), str(log)], stdout=subprocess.PIPE, text=True, env=ENV
    )
    assert parent.stdout is not None
    child = int(parent.stdout.readline())
    try:
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports.px4(1)[0][1]}", source_system=255)
        beats = [m.wait_heartbeat(timeout=10) for _ in range(3)]  # 2+ s: past the emulator's 1 s look
        m.close()
        assert all(hb is not None for hb in beats)
        assert not _gone(child) and "is gone" not in log.read_text()  # a live parent: it serves on
        parent.kill()
        parent.wait(10)
        deadline = time.monotonic() + 20
        while not _gone(child):
            assert time.monotonic() < deadline, "the orphaned emulator is still running"
            time.sleep(0.05)
    finally:
        if parent.poll() is None:
            parent.kill()
        if not _gone(child):
            os.kill(child, signal.SIGKILL)
    text = log.read_text()
    assert f"the ground station (pid {parent.pid}) is gone" in text and "stopped at sim" in text
