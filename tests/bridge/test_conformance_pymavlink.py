"""Conformance with pymavlink's ``mavutil`` (an independent client) over the real ports.

PX4: ``udpin:127.0.0.1:14540+i`` (the vehicle sends to it, like PX4 SITL); ArduPilot:
``tcp:127.0.0.1:5760+10·i``. Ports are shifted by a random offset to stay clear of a real SITL.
"""

from __future__ import annotations

import os
import time

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from sitl_bridge.bridge import Bridge  # noqa: E402
from sitl_bridge.config import BridgeConfig, TimingConfig  # noqa: E402

from .helpers import ACCEL_ONLY, free_port_plan  # noqa: E402

pytestmark = pytest.mark.network
SPEEDUP = 5.0


def _connect(url: str, sysid: int) -> mavutil.mavfile:
    m = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="ardupilotmega")
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        if hb is not None and hb.get_srcSystem() == sysid:
            m.target_system, m.target_component = sysid, 1
            return m
    raise AssertionError(f"no heartbeat from {sysid} on {url}")


def _cmd(m, command: int, *p: float, sysid: int) -> int:
    params = list(p) + [0.0] * (7 - len(p))
    m.mav.command_long_send(sysid, 1, command, 0, *params)
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == command and ack.get_srcSystem() == sysid:
            return ack.result
    raise AssertionError(f"no ACK for {command}")


def _latest(m, mtype: str, wall_s: float = 0.3):
    """The newest ``mtype`` after draining what the socket has buffered for ``wall_s``."""
    last = None
    t0 = time.monotonic()
    while time.monotonic() - t0 < wall_s:
        msg = m.recv_match(type=mtype, blocking=True, timeout=0.05)
        if msg is not None:
            last = msg
    return last


def _stream_accel(m, sysid: int, ned: tuple[float, float, float], sim_s: float, bridge: Bridge) -> None:
    """Stream an acceleration setpoint (and a GCS heartbeat) at 50 Hz wall (deliberate pacing of
    a sender) for ``sim_s`` of the bridge's sim time: a slowed or stalled host stretches the wall
    time, not what the vehicle was commanded (these windows were wall times: 0.4 s wall was 2 s
    of sim time at speedup 5 only on a host that kept up)."""
    t0, deadline = bridge.now_s, time.monotonic() + 30
    while bridge.now_s - t0 < sim_s and time.monotonic() < deadline:
        m.mav.set_position_target_local_ned_send(0, sysid, 1, 1, ACCEL_ONLY, 0, 0, 0, 0, 0, 0, *ned, 0, 0)
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        time.sleep(0.02)


def test_pymavlink_px4_swarm_each_vehicle_on_its_own_port():
    cfg = BridgeConfig(
        count=3,
        personality="px4",
        speedup=SPEEDUP,
        ports=free_port_plan(),
        homes_m=((0, 0, 0), (0, 5, 0), (0, 10, 0)),
        telemetry_rate_hz=20.0,
    )
    with Bridge(cfg) as bridge:
        conns = [_connect(url, i + 1) for i, url in enumerate(bridge.urls())]
        try:
            m = conns[1]  # fly vehicle 2 only
            assert _cmd(m, 176, 1, 6, 0, sysid=2) == 0  # DO_SET_MODE OFFBOARD
            _stream_accel(m, 2, (0, 0, 0), 1.5, bridge)
            assert _cmd(m, 400, 1, sysid=2) == 0
            _stream_accel(m, 2, (0, 0, -2.0), 2.0, bridge)  # climb
            _stream_accel(m, 2, (0, 0, 1.0), 1.0, bridge)
            _stream_accel(m, 2, (0.0, 1.0, 0.0), 2.0, bridge)  # east = mission -y (bearing 0)
            v = bridge.vehicles
            assert v[1].position_m[2] > 1.0 and v[1].velocity_m[1] < -0.5
            assert v[0].landed and v[2].landed and not v[0].armed
            lpn = _latest(m, "LOCAL_POSITION_NED")
            assert lpn.get_srcSystem() == 2 and lpn.z < -1.0  # NED from its own home
            gpi = _latest(m, "GLOBAL_POSITION_INT")
            assert gpi.relative_alt > 1000
            # vehicle 1's link never saw vehicle 2's traffic
            hb = _latest(conns[0], "HEARTBEAT", 0.5)
            assert hb.get_srcSystem() == 1 and not hb.base_mode & 128
        finally:
            for c in conns:
                c.close()


def test_pymavlink_px4_gcs_link_on_14550_carries_all_vehicles():
    ports = free_port_plan()
    gcs_port = ports.px4(0)[1][1]
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, dialect="ardupilotmega")
    try:
        cfg = BridgeConfig(count=2, personality="px4", speedup=SPEEDUP, ports=ports, homes_m=((0, 0, 0), (0, 5, 0)))
        with Bridge(cfg):
            seen = set()
            deadline = time.monotonic() + 5
            while len(seen) < 2 and time.monotonic() < deadline:
                hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
                if hb is not None:
                    seen.add(hb.get_srcSystem())
            assert seen == {1, 2}
    finally:
        gcs.close()


def test_pymavlink_ardupilot_tcp_streams_guided_takeoff_accel():
    cfg = BridgeConfig(
        count=2,
        personality="ardupilot",
        speedup=SPEEDUP,
        ports=free_port_plan(),
        homes_m=((0, 0, 0), (0, 5, 0)),
        timing=TimingConfig(ekf_origin_delay_s=1.0),
    )
    with Bridge(cfg) as bridge:
        url = bridge.urls()[1]
        assert url.endswith(str(cfg.ports.ardupilot(1)[0]))
        m = _connect(url, 2)
        try:
            assert not bridge.vehicles[0].booted  # vehicle 1 still waits for its client
            m.mav.request_data_stream_send(2, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 10, 1)
            assert m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3) is not None
            assert _cmd(m, 176, 1, 4, sysid=2) == 0  # GUIDED
            assert _cmd(m, 400, 1, sysid=2) == 0
            assert _cmd(m, 22, 0, 0, 0, 0, 0, 0, 4.0, sysid=2) == 0
            ap = bridge.vehicles[1]
            deadline = time.monotonic() + 10
            while ap.position_m[2] < 3.9 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert ap.position_m[2] == pytest.approx(4.0, abs=0.15)
            t0 = bridge.now_s
            _stream_accel(m, 2, (1.0, 0, 0), 2.0, bridge)  # 2 s sim of 1 m/s² north
            accel_s = bridge.now_s - t0  # sim time it had (a loaded host may slow sim time)
            assert accel_s > 1.0
            assert ap.velocity_m[0] == pytest.approx(accel_s, abs=0.35)  # minus setpoint latency
            lpn = _latest(m, "LOCAL_POSITION_NED")
            assert lpn.vx > 1.0
            # the second link (5762+10·i) serves a watcher too
            watcher = _connect(f"tcp:127.0.0.1:{cfg.ports.ardupilot(1)[1]}", 2)
            watcher.close()
        finally:
            m.close()
