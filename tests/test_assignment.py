"""Who flies which slot (issue 12 part 4): the Hungarian form-up assignment."""

from dataclasses import replace

import numpy as np
from numpy.testing import assert_array_equal

from swarmgcs.core.assignment import assign_slots, closest_approach, segments_cross
from swarmgcs.core.swarm import SwarmPlan, fitted_offsets


def test_hungarian_uncrosses_paths_that_the_listed_order_crosses():
    """Two followers staged on the wrong sides of the leader: as listed, their straight paths to
    their slots cross at the leader's side; assigned, they do not, and the leader keeps its slot."""
    start = np.array([[0.0, 0.0, 0.0], [-5.0, -8.0, 0.0], [-5.0, 8.0, 0.0]])
    slots = np.array([[0.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, -10.0, 0.0]])  # listed: 1 left, 2 right
    order = assign_slots(start, slots, leader=0)
    assert_array_equal(order, [0, 2, 1])
    as_listed, assigned = slots, slots[order]
    assert segments_cross(start, as_listed, 0.5) and not segments_cross(start, assigned, 2.0)
    # Flown at once, the listed paths meet (they swap sides through the same point); the assigned
    # ones stay 16 m apart: their closest approach is where they start.
    assert closest_approach(start, as_listed)[1, 2] < 1e-9
    assert closest_approach(start, assigned)[1, 2] == 16.0


def test_the_leader_keeps_its_slot_even_where_a_follower_stages_on_it():
    start = np.array([[5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 6.0, 0.0]])
    slots = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    order = assign_slots(start, slots, leader=1)
    assert order[1] == 1
    assert_array_equal(order, [0, 1, 2])


def test_closest_approach_against_a_plain_loop():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(6, 3)) * 5, rng.normal(size=(6, 3)) * 5
    out = closest_approach(a, b)
    tau = np.linspace(0.0, 1.0, 20001)
    for i in range(6):
        for j in range(6):
            if i != j:
                d = np.linalg.norm((a[i] - a[j]) + tau[:, None] * ((b[i] - a[i]) - (b[j] - a[j])), axis=1)
                assert abs(out[i, j] - d.min()) < 1e-6


def _swapped(mission):
    """The article's mission with the listed slots of vehicles 2 and 5 (right, left) exchanged:
    each is staged on the other's side (5 m apart in the line abreast, 10 m from the leader)."""
    by_id = {v.id: v for v in mission.vehicles}
    vehicles = tuple(
        replace(v, slot=by_id[5].slot) if v.id == 2 else replace(v, slot=by_id[2].slot) if v.id == 5 else v
        for v in mission.vehicles
    )
    return replace(mission, vehicles=vehicles)


def test_the_plan_flies_the_assigned_slots_and_the_goal_follows(mission, world):
    staging = np.array([v.staging_m for v in mission.vehicles])
    listed = np.array([v.slot for v in mission.vehicles])
    plan = SwarmPlan.build(mission, world, staging[mission.leader_index])
    assert_array_equal(plan.slots, listed)  # the article's line abreast already matches its cross

    swapped = _swapped(mission)
    hung = SwarmPlan.build(swapped, world, staging[mission.leader_index])
    kept = SwarmPlan.build(
        replace(swapped, formation=replace(swapped.formation, assign="as_listed")), world, staging[mission.leader_index]
    )
    assert_array_equal(hung.slots, listed)  # the assignment undoes the swap
    assert_array_equal(kept.slots, [v.slot for v in swapped.vehicles])
    assert_array_equal(hung.goal_m, plan.goal_m)
    li = mission.leader_index
    assert_array_equal(hung.slots[li], [0.0, 0.0, 0.0])

    def formup_points(p: SwarmPlan):
        assert p.fit is not None
        c = world.tunnel.closest(staging[li])
        return staging[li] + fitted_offsets(swapped, p.fit, p.slots, float(c.t), 1.0, None, li)(
            world.tunnel.heading(float(c.t))
        )

    worst_kept = closest_approach(staging, formup_points(kept)).min()
    worst_hung = closest_approach(staging, formup_points(hung)).min()
    assert worst_kept < 2.5 < 4.0 < worst_hung
    assert segments_cross(staging, formup_points(kept), 1.0) and not segments_cross(staging, formup_points(hung), 1.0)


def test_every_ground_station_builds_the_same_assignment(mission, world):
    """The runner builds its plan from the leader's telemetry, each agent from the mission's staging
    point: the assignment comes from the mission's staging points alone, so they agree."""
    swapped = _swapped(mission)
    staging = np.array([v.staging_m for v in swapped.vehicles])
    li = swapped.leader_index
    a = SwarmPlan.build(swapped, world, staging[li])
    b = SwarmPlan.build(swapped, world, staging[li] + [0.7, -0.4, 0.3])  # where the telemetry put it
    assert_array_equal(a.slots, b.slots)
    assert_array_equal(a.fit.ranks, b.fit.ranks)
