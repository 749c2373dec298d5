"""Five ``swarmgcs agent`` processes and one emulator process (issue 6, Done when 3 and 4).

Each agent has its own MAVLink link (the emulator's offboard port for its vehicle) and its own
Zenoh session (peer, scouting off, listening on its own 127.0.0.1 port, connected to the others').
Speedup 2: six processes share the 2-core box; at speedup 4 agents missed the 1 s setpoint
timeout on this box. The mission is the tunnel mission with a 2 s setpoint timeout
(conftest.py says why; docs/decisions.md).
"""

from __future__ import annotations

import json
import os
import random
import signal
import time

import numpy as np
import pytest

from swarmgcs.runtime.local_swarm import BusListener, LocalSwarm, election_latency_s, pooled_follower_errors
from swarmgcs.sim.simulator import simulate

from ..bus.helpers import assert_loopback_only

pytestmark = [pytest.mark.network, pytest.mark.slow]
SPEEDUP = 2.0
IDS = [1, 2, 3, 4, 5]


def _offset() -> int:
    return random.randrange(50, 90) * 100 + random.randrange(50, 99)


def test_five_agent_processes_fly_the_tunnel_to_the_goal(mission, world, tunnel_yaml, tmp_path):
    swarm = LocalSwarm(tunnel_yaml, IDS, SPEEDUP, _offset(), tmp_path)
    try:
        res = swarm.wait(400)
    finally:
        swarm.close()
    for vid, (rc, m, err) in res.items():
        assert rc == 0, f"agent {vid}: {err[-2000:]}"
        assert m["reached_goal"] and m["collisions"]["total"] == 0 and m["elections"] == []
        assert m["min_obstacle_clearance_m"] >= 0.2
    for vid in IDS:  # the Zenoh config each agent used: loopback only
        events = [json.loads(line) for line in (tmp_path / f"uav{vid}" / "events.jsonl").read_text().splitlines()]
        bus = next(e for e in events if e["kind"] == "bus")
        assert bus["listen"] == [f"tcp/127.0.0.1:{swarm.ports[vid]}"] and len(bus["connect"]) == 4
        assert all(e.startswith("tcp/127.0.0.1:") for e in bus["connect"])
    sim = simulate(mission, 42).metrics["formation_error_p50_m"]
    p50 = float(np.percentile(pooled_follower_errors(mission, world, tmp_path), 50))
    assert abs(p50 - sim) <= 0.25 * sim, (p50, sim)


def test_killing_the_leader_agent_mid_tunnel_elects_a_new_leader_within_a_second(mission, world, tunnel_yaml, tmp_path):
    swarm = LocalSwarm(tunnel_yaml, IDS, SPEEDUP, _offset(), tmp_path)
    listener = BusListener(swarm.endpoints())
    assert_loopback_only(listener.config)
    try:
        deadline = time.monotonic() + 200
        while time.monotonic() < deadline:  # wait for the leader well inside the tunnel
            lead = [s for s in listener.snapshot()[-50:] if s.vehicle_id == 3]
            if lead and float(world.tunnel.closest(np.array(lead[-1].p_m)).t) > 0.35:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the leader never got 35 % into the tunnel")
        os.kill(swarm.agents[3].pid, signal.SIGKILL)
        swarm.agents.pop(3).wait(10)
        res = swarm.wait(300)
        samples = listener.snapshot()
    finally:
        listener.close()
        swarm.close()
    new_id, latency_s = election_latency_s(samples, 3)
    assert new_id == 1 and latency_s < 1.0, (new_id, latency_s)  # the lowest live id, within 1 s
    assert {s.vehicle_id for s in samples if s.leader} == {1, 3}  # nobody else ever claimed the lead
    for vid, (rc, m, err) in res.items():
        assert rc == 0, f"agent {vid}: {err[-2000:]}"
        assert m["reached_goal"] and m["collisions"]["total"] == 0
        assert [v for _, v in m["elections"]] == [1]
