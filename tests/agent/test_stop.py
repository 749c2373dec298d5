"""The one stop path of ``swarmgcs agent`` (issue 14; fly's: tests/gcs/test_fly_network.py).

SIGTERM to every agent mid-formation: each runs its runner's safe stop (hold, then land) before
it exits 143. Checked in each agent's tlog (its vehicle's acknowledgements and last heartbeat)
and then from the emulator itself, which outlives the agents: listened to on the agents' own
ports once they are gone, every vehicle is in AUTO.LAND, holds its horizontal position and is
descending or down, not flying on.
"""

from __future__ import annotations

import json
import math
import os
import signal
import time

import pytest

from sitl_bridge import emulator_urls
from swarmgcs.runtime.local_swarm import LocalSwarm

from ..gcs.test_fly_network import _tlog_messages
from .test_agents_network import IDS, _offset

pytestmark = [pytest.mark.network, pytest.mark.slow]
SPEEDUP = 2.0
#: PX4's custom_mode for AUTO.LAND: main mode 4 (AUTO) in bits 16-23, sub mode 6 (LAND) in 24-31.
_AUTO, _LAND = 4, 6


def _px4_landing(custom_mode: int) -> bool:
    return (custom_mode >> 16) & 0xFF == _AUTO and (custom_mode >> 24) & 0xFF == _LAND


def _listen_to_emulator(offset: int, wall_s: float) -> dict[int, dict[str, list]]:
    """The emulator's own telemetry on each vehicle's offboard port (the agents' ports, free once
    they have exited) for ``wall_s``: per vehicle id, its HEARTBEATs and LOCAL_POSITION_NEDs."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    conns = {
        vid: mavutil.mavlink_connection(url, source_system=254)
        for vid, url in zip(IDS, emulator_urls("px4", len(IDS), offset), strict=True)
    }
    seen: dict[int, dict[str, list]] = {vid: {"HEARTBEAT": [], "LOCAL_POSITION_NED": []} for vid in IDS}
    try:
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            for vid, conn in conns.items():
                while (msg := conn.recv_match(type=list(seen[vid]), blocking=False)) is not None:
                    if msg.get_srcSystem() == vid:
                        seen[vid][msg.get_type()].append(msg)
            time.sleep(0.01)
    finally:
        for conn in conns.values():
            conn.close()
    return seen


def test_sigterm_to_every_agent_mid_flight_leaves_every_vehicle_stopped_then_landing(clear_tolerant_yaml, tmp_path):
    offset = _offset()
    swarm = LocalSwarm(clear_tolerant_yaml, IDS, SPEEDUP, offset, tmp_path)
    try:
        deadline = time.monotonic() + 180
        events = [tmp_path / f"uav{vid}" / "events.jsonl" for vid in IDS]
        while time.monotonic() < deadline:  # every agent in formation: the swarm in flight
            if all(e.exists() and '"phase":"formation"' in e.read_text() for e in events):
                break
            time.sleep(0.2)
        else:
            pytest.fail("the agents never all reached the formation phase")
        time.sleep(2.0)  # mid-flight
        for p in swarm.agents.values():
            p.send_signal(signal.SIGTERM)
        res = swarm.wait(120)
        heard = _listen_to_emulator(offset, 3.0)  # the emulator still flies the vehicles
    finally:
        swarm.close()
    for vid, (rc, _m, err) in res.items():
        assert rc == 143 and "terminated (SIGTERM)" in err, (vid, err[-1500:])
        tlog = tmp_path / f"uav{vid}" / f"vehicle{vid}.tlog"
        acks = [a for a in _tlog_messages(tlog, ["COMMAND_ACK"]) if a.command == 176 and a.get_srcSystem() == vid]
        assert [a.result for a in acks[-2:]] == [0, 0]  # hold accepted, then land accepted
        beats = [h for h in _tlog_messages(tlog, ["HEARTBEAT"]) if h.get_srcSystem() == vid]
        assert _px4_landing(beats[-1].custom_mode), f"vehicle {vid} not in AUTO.LAND"
        kinds = [
            json.loads(line)["kind"] for line in (tmp_path / f"uav{vid}" / "events.jsonl").read_text().splitlines()
        ]
        assert "signal" in kinds and "shutdown_done" in kinds and kinds[-1] == "end"
    for vid in IDS:  # from the emulator's side, after every agent has gone
        beats, pos = heard[vid]["HEARTBEAT"], heard[vid]["LOCAL_POSITION_NED"]
        assert beats and pos, f"the emulator sent nothing for vehicle {vid}"
        assert all(_px4_landing(h.custom_mode) for h in beats), f"vehicle {vid} left AUTO.LAND"
        first, last = pos[0], pos[-1]
        assert math.hypot(last.x - first.x, last.y - first.y) < 0.5, f"vehicle {vid} flies on"
        assert math.hypot(last.vx, last.vy) < 0.3 and last.vz > -0.1, (vid, last)  # NED: vz > 0 descends
        assert last.z >= first.z - 0.05, f"vehicle {vid} climbs"  # NED: z grows downwards
