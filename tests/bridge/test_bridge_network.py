"""The asyncio bridge: lock-step under speedup, faults on real links, CLI."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from sitl_bridge.bridge import Bridge  # noqa: E402
from sitl_bridge.cli import build_parser, config_from_args  # noqa: E402
from sitl_bridge.config import BridgeConfig, FaultConfig, LinkFault, LinkFaultRule  # noqa: E402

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
    cfg = BridgeConfig(count=2, personality="px4", speedup=8.0, ports=free_port_plan(), telemetry_rate_hz=10.0)
    with Bridge(cfg) as bridge:
        m = mavutil.mavlink_connection(bridge.urls()[0], source_system=255)
        try:
            m.wait_heartbeat(timeout=5)
            t_sim0, t_wall0, slip0 = bridge.now_s, time.monotonic(), bridge.slip_wall_s
            hbs = _count(m, "HEARTBEAT", 1.0)
            sim_dt = bridge.now_s - t_sim0
            wall_dt = time.monotonic() - t_wall0
            slip = bridge.slip_wall_s - slip0
        finally:
            m.close()
        # Sim time runs at K x wall, except for wall time the host lost, which is reported
        # (slip) rather than made up by skipping physics.
        assert sim_dt + 8.0 * slip == pytest.approx(8.0 * wall_dt, rel=0.05)
        assert slip < 0.3 * wall_dt
        assert 6 <= len(hbs) <= 10  # 1 Hz in sim time = ~8 per wall second
        assert bridge.sim.steps == round(bridge.now_s / cfg.dynamics.step_s)  # whole steps only
        assert bridge.errors == 0
        stamps = [h._timestamp for h in hbs]
        assert stamps == sorted(stamps)


@pytest.mark.network
def test_uplink_outage_and_downlink_latency_on_a_real_link():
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
            m1.mav.command_long_send(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)
            assert m1.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3) is None
            assert not bridge.vehicles[0].armed
            while bridge.now_s < 4.1:
                time.sleep(0.02)
            m1.mav.command_long_send(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)
            assert m1.recv_match(type="COMMAND_ACK", blocking=True, timeout=2).result == 0
            # Vehicle 2's telemetry arrives 0.5 s (sim) late: its time_boot_ms lags the bridge.
            lpn = _count(m2, "LOCAL_POSITION_NED", 0.5)[-1]
            lag_s = bridge.now_s - lpn.time_boot_ms / 1000.0
            assert 0.45 <= lag_s <= 0.5 + 0.15 * 4.0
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
        env={**os.environ, "PYTHONPATH": os.getcwd()},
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
