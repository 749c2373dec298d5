"""Five agents, one per vehicle, each with only its own link and the bus (in memory), against the
emulator's sans-IO swarm: the distributed mode's logic, deterministic and without sockets."""

from __future__ import annotations

import numpy as np
import pytest

from swarmgcs.flight.agent import own_formation_errors
from swarmgcs.flight.outcome import Outcome
from swarmgcs.flight.runner import landing_points
from swarmgcs.sim.metrics import flight_metrics
from swarmgcs.sim.simulator import simulate

from .harness import InMemoryAgents

pytestmark = pytest.mark.slow


def _follower_p50(f: InMemoryAgents, skip: tuple[int, ...] = ()) -> float:
    li = f.mission.leader_index
    errs = [own_formation_errors(r.trajectory, r.k, f.world) for r in f.runners if r.k != li and r.vehicle_id not in skip]
    return float(np.percentile(np.concatenate(errs), 50))


def test_five_agents_fly_the_tunnel_through_the_obstacles_like_the_ground_station(mission):
    f = InMemoryAgents(mission, seed=42)
    f.run(400)
    land = landing_points(mission, f.world.tunnel)
    for i, r in enumerate(f.runners):
        assert r.done and r.outcome is Outcome.COMPLETED, (r.vehicle_id, r.error)
        assert r.reached_goal and r.elections == []  # the mission's leader led throughout
        ap = f.sim.vehicles[i]
        assert ap.landed and not ap.armed and not ap.crashed
        assert np.linalg.norm(ap.position_true[:2] - land[i, :2]) < 1.5
        m = flight_metrics(r.trajectory, f.world, True, r.formation_time_s, 0.0)  # this agent's view
        assert m["collisions"]["total"] == 0 and m["min_obstacle_clearance_m"] >= 0.2
    phases = [e["phase"] for k, _, e in f.events[0] if k == "phase"]
    assert phases == ["connect", "preflight", "configure", "launch", "staging", "staged", "formation", "finish"]
    sim = simulate(mission, 42).metrics["formation_error_p50_m"]
    assert abs(_follower_p50(f) - sim) <= 0.25 * sim
    # the goal was decided by every agent from the bus within a tick or two of the others
    goals = [next(t for k, t, _ in ev if k == "goal") for ev in f.events]
    assert max(goals) - min(goals) <= 0.1


def test_the_leader_lost_mid_tunnel_a_new_leader_within_a_second_and_the_rest_reach_the_goal(mission):
    f = InMemoryAgents(mission, seed=42)
    lead = f.runners[mission.leader_index]
    f.run(300, until=lambda f: lead.phase == "formation" and lead.formation_time_s > 30.0)
    assert lead.formation_time_s > 30.0
    f.kill(3)  # its agent is gone: no setpoints, no samples; PX4 holds after the 1 s timeout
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
