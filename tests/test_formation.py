"""Leader–follower targets (§2.5.1, §3.1.4) and the leader's reference."""

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from swarmgcs.core.formation import (
    ReferencePath,
    ReferenceState,
    elastic_factor,
    follower_offsets,
    heading_from_tangent,
    leader_reference_step,
    leader_slowdown,
    recovery_weight,
    rotate_z,
    slot_offsets,
    stretch_factor,
)


def test_rotate_z_quarter_turn():
    out = rotate_z(np.array([[1.0, 0, 0], [0, 1.0, 2.0]]), np.pi / 2)
    assert_allclose(out, [[0, 1, 0], [-1, 0, 2]], atol=1e-12)


def test_cross_slots_rotate_with_the_leader_heading(mission):
    slots = np.array([v.slot for v in mission.vehicles])
    off = slot_offsets(slots, 8.0, np.pi / 4)
    by_id = dict(zip([v.id for v in mission.vehicles], off, strict=True))
    assert_allclose(by_id[1], [0, 0, 8])  # up stays up
    assert_allclose(by_id[4], [0, 0, -8])
    assert_allclose(by_id[5], [-8 / np.sqrt(2), 8 / np.sqrt(2), 0])  # left of a 45° heading
    assert_allclose(by_id[2], [8 / np.sqrt(2), -8 / np.sqrt(2), 0])  # right
    assert_allclose(by_id[3], [0, 0, 0])


def test_elastic_factor_follows_tunnel_radius_and_speed(mission):
    cfg = replace(mission.formation, beta_v=0.2)
    # σ = 1·min(1, 15/20)·(1 + 0.2(6/12 − 0.5)) = 0.75
    assert_allclose(elastic_factor(15.0, 6.0, cfg, 12.0), 0.75)
    assert_allclose(elastic_factor(25.0, 12.0, cfg, 12.0), 1.0 * 1.0 * 1.1)


def test_stretch_factor(mission):
    cfg = mission.formation
    assert_allclose(stretch_factor([3.0, 5.0, 10.0, 30.0], cfg), [1.0, 1.0, 1.1, 1.2])


def test_recovery_blends_to_the_standard_slot_near_the_goal(mission):
    cfg = mission.formation
    slots = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    goal = np.zeros((2, 3))
    far = np.array([[100.0, 0, 0], [100.0, 0, 0]])
    near = np.zeros((2, 3))
    mid = np.array([[17.5, 0, 0], [17.5, 0, 0]])  # λ = 1 − 17.5/35 = ½
    assert_allclose(recovery_weight(mid, goal, 35.0), [0.5, 0.5])
    sigma, stretch = 0.5, 1.2
    assert_allclose(follower_offsets(slots, cfg, 0.0, sigma, stretch, far, goal), [[0, 4, 0], [8 * 0.5 * 1.2, 0, 0]])
    assert_allclose(follower_offsets(slots, cfg, 0.0, sigma, stretch, near, goal), [[0, 8, 0], [8, 0, 0]])
    # halfway: ½·dynamic + ½·standard
    assert_allclose(follower_offsets(slots, cfg, 0.0, sigma, stretch, mid, goal), [[0, 6, 0], [0.5 * 4.8 + 4, 0, 0]])


def test_leader_slowdown(mission):
    cfg = mission.formation  # d_spacing 8, α 1.2 → 9.6 m
    assert_allclose(leader_slowdown(np.array([1.0, 2.0]), cfg), 1.0)
    assert_allclose(leader_slowdown(np.array([1.0, 12.0]), cfg), 0.8)
    assert_allclose(leader_slowdown(np.array([100.0]), cfg), 0.5)


def test_reference_path_runs_from_start_through_the_centreline(world):
    start = np.array([1.51, -8.49, 20.0])
    path = ReferencePath.through_tunnel(start, world.tunnel)
    assert path.length_m == pytest.approx(np.linalg.norm(start - [10, 0, 20]) + world.tunnel.length_m, abs=1e-3)
    p0, t0 = path.at(0.0)
    assert_allclose(p0, start)
    p_end, t_end = path.at(1e9)
    assert_allclose(p_end, [90, 0, 20])
    assert heading_from_tangent(t_end) == pytest.approx(-np.pi / 4, abs=1e-3)
    mid, _ = path.at(path.length_m - world.tunnel.length_m / 2)
    assert np.linalg.norm(mid - world.tunnel.closest(mid[None]).point[0]) < 1e-3


def test_leader_reference_ramps_cruises_and_stops_at_the_end():
    ref = ReferenceState(0.0, 0.0)
    # before go: stays put
    ref = leader_reference_step(ref, False, 1.0, 1.5, 0.5, 100.0, 0.02)
    assert ref == ReferenceState(0.0, 0.0)
    speeds = []
    for _ in range(20000):
        ref = leader_reference_step(ref, True, 1.0, 1.5, 0.5, 100.0, 0.02)
        speeds.append(ref.speed_mps)
    assert max(speeds) == pytest.approx(1.5)
    assert np.all(np.abs(np.diff(speeds)) <= 0.5 * 0.02 + 1e-12)  # never beyond the ramp
    assert ref.s_m == 100.0 and ref.speed_mps == 0.0
    # η halves the cruise speed
    slow = ReferenceState(10.0, 0.75)
    assert leader_reference_step(slow, True, 0.5, 1.5, 0.5, 100.0, 0.02).speed_mps == pytest.approx(0.75)


def test_slots_behind_the_leader_follow_its_path_round_a_bend():
    """A column's slots bend with the tunnel (issue 12): each lies on the leader's path at its
    distance behind, its left and up parts in the path's frame there; slots in the
    cross-section keep their heading-rotated offsets to the bit."""
    from swarmgcs.core.formation import along_path
    from swarmgcs.world.tunnel import Tunnel

    tunnel = Tunnel((10.0, 0.0, 20.0), (90.0, 0.0, 20.0), 30.0, 12.0, 0.0, 12.0)  # a 30 m bend
    path = ReferencePath.through_tunnel([0.0, 0.0, 20.0], tunnel)
    s_leader = 60.0
    leader_point, tangent = path.at(s_leader)
    heading = float(heading_from_tangent(tangent))
    local = np.array([[0.0, 0.0, 0.0], [0.0, 4.0, 0.0], [-20.0, 0.0, 0.0], [-40.0, 2.0, 1.0]])
    rotated = rotate_z(local, heading)
    out = along_path(rotated, local, path, s_leader)
    assert np.array_equal(out[:2], rotated[:2])
    behind, _ = path.points_at(np.array([s_leader - 20.0]))
    assert_allclose(leader_point + out[2], behind[0], atol=1e-9)
    # Straight behind the leader the tail would leave the bore; along the path it stays near the axis.
    for k in (2, 3):
        straight = tunnel.closest(leader_point + rotated[k]).d_tunnel
        bent = tunnel.closest(leader_point + out[k]).d_tunnel
        assert bent <= np.linalg.norm(local[k, 1:]) + 0.05 < straight
