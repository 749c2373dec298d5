"""Five agents, one per vehicle, each with only its own link and the bus (in memory), against the
emulator's sans-IO swarm: the distributed mode's logic, deterministic and without sockets (the
full flight with five agent processes is tests/agent/test_agents_network.py)."""

from __future__ import annotations

import pytest

from swarmgcs.flight.outcome import Outcome
from swarmgcs.mission import load_mission
from swarmgcs.sim.metrics import flight_metrics

from .harness import InMemoryAgents

pytestmark = pytest.mark.slow


def test_the_leader_lost_mid_tunnel_a_new_leader_within_a_second_and_the_rest_reach_the_goal(tunnel_yaml):
    mission = load_mission(tunnel_yaml)  # the tunnel's first half, holding at the goal (mission_text.py)
    f = InMemoryAgents(mission, seed=42)
    lead = f.runners[mission.leader_index]
    f.run(300, until=lambda f: lead.phase == "formation" and lead.formation_time_s > 20.0)
    assert lead.formation_time_s > 20.0
    f.kill(3)  # its agent is gone: no setpoints, no samples; PX4 holds after the 2 s timeout
    seen = {"old": None, "new": None}

    def watch(f: InMemoryAgents) -> bool:
        heard = f.observer.latest(f.sim.now_s)
        seen["old"] = heard[3].t_s
        if seen["new"] is None:
            seen["new"] = next(((vid, s.t_s) for vid, s in heard.items() if vid != 3 and s.leader), None)
        return False

    f.run(300, until=watch)
    new_id, t_new = seen["new"]
    assert new_id == 1 and t_new - seen["old"] < 1.0  # lowest live id, within 1 s on the bus
    for r in f.runners:
        if r.vehicle_id == 3:
            continue
        assert r.outcome is Outcome.COMPLETED and r.reached_goal, (r.vehicle_id, r.error)
        assert [vid for _, vid in r.elections] == [1]  # one election, the same result everywhere
        m = flight_metrics(r.trajectory, f.world, True, r.formation_time_s, 0.0)
        assert m["collisions"]["total"] == 0
    assert not any(ap.crashed for ap in f.sim.vehicles)
    assert f.sim.vehicles[2].mode_name == "AUTO.LOITER"  # the lost leader holds where it was
    assert f.runners[0].status().vehicles[0].role == "leader"  # the live view shows the election
    assert f.runners[1].status().vehicles[0].role == "follower"
    assert len({t for r in f.runners if r.vehicle_id != 3 for t, _ in r.elections}) <= 2  # same tick or next
