"""Five ``swarmgcs agent`` processes and one emulator process (issue 6, Done when 3 and 4), in one
flight: the five fly into the tunnel, the leader's agent is killed mid-tunnel, the other four
elect a new leader and fly on to the goal. (Two flights of the whole mission once, one without the
kill, 76 s of the suite's idle time each; now one flight of the tunnel's first half with its five
obstacles, holding at the goal: before the kill it is the flight without one.)

Each agent has its own MAVLink link (the emulator's offboard port for its vehicle) and its own
Zenoh session (peer, scouting off, listening on its own 127.0.0.1 port, connected to the others').
Speedup 2: six processes share the 2-core box; at speedup 4 agents missed the 1 s setpoint
timeout on this box. The mission is a tunnel-mission variant with a 2 s setpoint timeout
(tests/mission_text.py says why; docs/decisions.md).
"""

from __future__ import annotations

import json
import os
import random
import signal
import time

import numpy as np
import pytest

from swarmgcs.mission import load_mission
from swarmgcs.runtime.local_swarm import (
    BusListener,
    LocalSwarm,
    election_latency_s,
    pooled_follower_errors,
    tunnel_errors,
)

from ..bus.helpers import assert_loopback_only
from ..conftest import simulated

pytestmark = [pytest.mark.network, pytest.mark.slow]
SPEEDUP = 2.0
IDS = [1, 2, 3, 4, 5]
#: The leader's agent is killed once the leader is this far along the tunnel; the formation
#: error is compared with the simulator's before that, over the first WINDOW of it.
KILL_PROGRESS = 0.5
WINDOW = 0.45


def _offset() -> int:
    return random.randrange(50, 90) * 100 + random.randrange(50, 99)


def test_five_agents_fly_into_the_tunnel_lose_their_leader_elect_a_new_one_and_reach_the_goal(tunnel_yaml, tmp_path):
    mission = load_mission(tunnel_yaml)  # the tunnel's first half, holding at the goal (mission_text.py)
    world = mission.build_world(42)
    swarm = LocalSwarm(tunnel_yaml, IDS, SPEEDUP, _offset(), tmp_path)
    listener = BusListener(swarm.endpoints())
    assert_loopback_only(listener.config)
    try:
        deadline = time.monotonic() + 200
        while time.monotonic() < deadline:  # wait for the leader well inside the tunnel
            lead = [s for s in listener.snapshot()[-50:] if s.vehicle_id == 3]
            if lead and float(world.tunnel.closest(np.array(lead[-1].p_m)).t) > KILL_PROGRESS:
                break
            time.sleep(0.05)
        else:
            pytest.fail(f"the leader never got {KILL_PROGRESS:.0%} into the tunnel")
        killed_at = max(s.t_s for s in listener.snapshot() if s.vehicle_id == 3)
        os.kill(swarm.agents[3].pid, signal.SIGKILL)
        swarm.agents.pop(3).wait(10)
        res = swarm.wait(300)
        samples = listener.snapshot()
        topologies = list(listener.topologies)
    finally:
        listener.close()
        swarm.close()
    new_id, latency_s = election_latency_s(samples, 3)
    assert new_id == 1 and latency_s < 1.0, (new_id, latency_s)  # the lowest live id, within 1 s
    assert {s.vehicle_id for s in samples if s.leader} == {1, 3}  # nobody else ever claimed the lead
    # The leader's agent publishes the topology every 10 s, the new leader's after the kill.
    assert any(m.t_s < killed_at for m in topologies) and any(m.t_s > killed_at + 1.0 for m in topologies)
    assert all(m.ids == tuple(IDS) and m.lambda2 > 0.0 for m in topologies)
    goals = []
    for vid, (rc, m, err) in res.items():
        assert rc == 0, f"agent {vid}: {err[-2000:]}"
        # No collision (the criterion). Not asserted: the simulator's 0.2 m clearance: in
        # one suite run agent 2 stalled 0.75 s of wall time (1.5 s of mission time) on the loaded
        # box, its vehicle flew on its held setpoint meanwhile and passed 0.1 m from an obstacle.
        assert m["reached_goal"] and m["collisions"]["total"] == 0
        assert [v for _, v in m["elections"]] == [1]
        events = [json.loads(line) for line in (tmp_path / f"uav{vid}" / "events.jsonl").read_text().splitlines()]
        phases = [e["phase"] for e in events if e["kind"] == "phase"]
        assert phases == ["connect", "preflight", "configure", "launch", "staging", "staged", "formation", "finish"]
        goals.append(next(e["t_s"] for e in events if e["kind"] == "goal"))
        bus = next(e for e in events if e["kind"] == "bus")  # the Zenoh config each agent used: loopback only
        assert bus["listen"] == [f"tcp/127.0.0.1:{swarm.ports[vid]}"] and len(bus["connect"]) == 4
        assert all(e.startswith("tcp/127.0.0.1:") for e in bus["connect"])
    assert max(goals) - min(goals) <= 0.5  # every agent decided the goal from the bus, about together
    # Before the kill the agents fly the simulator's formation: the followers' own errors over
    # the first WINDOW of the tunnel, against the simulator's (same seed and plant) over the same.
    tr = simulated(mission, 42).trajectory
    followers = [k for k in range(len(IDS)) if k != mission.leader_index]
    sim = float(np.percentile(tunnel_errors(world, tr.p[:, followers], tr.p_d[:, followers], WINDOW), 50))
    p50 = float(np.percentile(pooled_follower_errors(mission, world, tmp_path, progress_max=WINDOW), 50))
    assert abs(p50 - sim) <= 0.25 * sim, (p50, sim)
