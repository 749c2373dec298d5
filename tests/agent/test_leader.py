"""The leader election rule and the re-plan after a loss (sans-IO, pure)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmgcs.core.formation import ReferenceState, follower_offsets, heading_from_tangent
from swarmgcs.core.leader import elect_leader, replan
from swarmgcs.core.swarm import SwarmPlan

IDS = (1, 2, 3, 4, 5)


def test_the_mission_leader_leads_while_live_else_the_lowest_live_id():
    assert elect_leader(IDS, [True] * 5, 3) == 3
    assert elect_leader(IDS, [True, True, False, True, True], 3) == 1
    assert elect_leader(IDS, [False, True, False, True, True], 3) == 2
    assert elect_leader(IDS, [False, False, False, False, True], 3) == 5
    assert elect_leader(IDS, [False] * 5, 3) is None
    # the mission leader back (a restarted agent) leads again: the rule has no memory
    assert elect_leader(IDS, [True, True, True, False, False], 3) == 3
    # ids need not be sorted or contiguous
    assert elect_leader((7, 2, 9), [True, True, False], 9) == 2


def test_every_agent_with_the_same_samples_elects_the_same_leader():
    rng = np.random.default_rng(0)
    for _ in range(200):
        live = rng.random(5) < 0.6
        votes = {elect_leader(IDS, live.copy(), 3) for _agent in range(5)}
        assert len(votes) == 1


@pytest.fixture(scope="module")
def plan(mission, world):
    staging = np.array([v.staging_m for v in mission.vehicles])
    return SwarmPlan.build(mission, world, staging[mission.leader_index])


def test_replan_after_leader_loss_keeps_every_slot_and_starts_at_the_new_leader(mission, world, plan):
    # The cross mid-tunnel: centre C(0.4), slots 8 m apart; UAV 3 (index 2, the centre) is lost.
    tunnel = world.tunnel
    c = tunnel.centreline(0.4)
    heading = tunnel.heading(0.4)
    from swarmgcs.core.formation import elastic_factor, slot_offsets

    sigma = float(elastic_factor(tunnel.radius(0.4), 1.5, mission.formation, mission.limits.v_max_mps))
    p = c + slot_offsets(plan.slots, mission.formation.spacing_m, heading, sigma)
    v = np.tile(1.5 * tunnel.tangent(0.4), (5, 1))
    live = np.array([True, True, False, True, True])
    new, ref = replan(plan, plan, 0, live, p, v, ReferenceState(40.0, 1.5))
    assert new.leader == 0 and list(new.followers) == [1, 3, 4]
    np.testing.assert_allclose(new.path.points_m[0], p[0])  # from where the new leader is
    assert ref.s_m == 0.0 and ref.speed_mps == pytest.approx(1.5, abs=0.05)  # no stop
    # Every follower's target right after the re-plan is where it already is: nobody is sent
    # into the centre slot, where the lost vehicle hovers.
    fc = mission.formation
    off = follower_offsets(new.slots, fc, heading, sigma, 1.0, p, new.goal_m)
    np.testing.assert_allclose((p[0] + off)[[1, 3, 4]], p[[1, 3, 4]], atol=1e-6)
    # The new reference runs parallel to the centreline through UAV 1's slot (8 m up) ...
    point, tangent = new.path.at(new.path.length_m / 2)
    cl = tunnel.closest(point)
    assert cl.d_tunnel == pytest.approx(8.0 * min(1.0, float(cl.radius) / fc.ref_radius_m), abs=0.3)
    # ... to that slot at the goal, and the goal slots are the mission's.
    np.testing.assert_allclose(new.goal_m[[0, 1, 3, 4]], plan.goal_m[[0, 1, 3, 4]], atol=0.2)
    np.testing.assert_allclose(new.end_m, plan.goal_m[0], atol=0.2)
    assert heading_from_tangent(new.path.at(new.path.length_m)[1]) == pytest.approx(
        heading_from_tangent(plan.path.at(plan.path.length_m)[1]), abs=0.05
    )


def test_replan_after_a_follower_loss_changes_only_the_followers(plan):
    live = np.array([True, False, True, True, True])
    p = np.zeros((5, 3))
    ref = ReferenceState(12.0, 1.4)
    new, ref2 = replan(plan, plan, plan.leader, live, p, p, ref)
    assert list(new.followers) == [0, 3, 4] and new.path is plan.path and ref2 == ref
