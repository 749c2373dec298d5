"""The APF-A* baseline's planner on hand-built cases (issue 13): A* finds the known shortest path
around a wall, and the smoothing spline passes through its waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmgcs.core.grid_path import NoPath, astar, descend, goal_fields, path_length, smooth_path


def _wall_grid() -> np.ndarray:
    """A 7 × 7 × 1 grid with a wall at x = 3 for y = 0..4: the way round is through y = 5 or 6."""
    free = np.ones((7, 7, 1), dtype=bool)
    free[3, 0:5, 0] = False
    return free


def test_astar_finds_the_known_shortest_path_around_a_wall():
    free = _wall_grid()
    path = astar(free, (0, 0, 0), (6, 0, 0))
    assert path[0] == (0, 0, 0) and path[-1] == (6, 0, 0)
    assert all(free[c] for c in path)
    steps = np.diff(np.array(path), axis=0)
    assert (np.abs(steps) <= 1).all() and (np.abs(steps).sum(axis=1) > 0).all()  # 26-connected moves
    # Shortest: diagonally up to (2, 4)... the wall's end is at y = 4, so the path must reach y = 5
    # at x = 3: from (0,0) that is 5 steps up with 3 across (3 diagonals + 2 straight), and the same
    # down again: 2·(3·√2 + 2) cells.
    assert path_length(path) == pytest.approx(2 * (3 * math.sqrt(2) + 2))
    assert (3, 5, 0) in path


def test_the_goal_field_gives_astars_shortest_path_from_any_start():
    """The replanning reads the shortest path off one backward search per goal (issue 13): from
    every free cell, a path of A*'s length, of free 26-connected moves, ending at the goal."""
    free = _wall_grid()
    field = goal_fields(free, [(6, 0, 0)])[0]
    for start in map(tuple, np.argwhere(free)):
        start = tuple(int(x) for x in start)
        path = descend(free, field, start)
        assert path[0] == start and path[-1] == (6, 0, 0) and all(free[c] for c in path)
        assert (np.abs(np.diff(np.array(path), axis=0)) <= 1).all()
        assert path_length(path) == pytest.approx(path_length(astar(free, start, (6, 0, 0))))
    rng = np.random.default_rng(0)  # and on random 3-D clutter, cut-off cells included
    for _ in range(20):
        free = rng.random((9, 7, 5)) > 0.35
        cells = [tuple(int(x) for x in c) for c in np.argwhere(free)]
        goal, start = cells[0], cells[-1]
        field = goal_fields(free, [goal])[0]
        try:
            want = path_length(astar(free, start, goal))
        except NoPath:
            with pytest.raises(NoPath):
                descend(free, field, start)
            continue
        assert path_length(descend(free, field, start)) == pytest.approx(want)


def test_astar_goes_straight_on_an_open_grid_and_diagonally_in_3d():
    free = np.ones((5, 5, 5), dtype=bool)
    assert astar(free, (0, 0, 0), (4, 0, 0)) == [(i, 0, 0) for i in range(5)]
    assert astar(free, (0, 0, 0), (4, 4, 4)) == [(i, i, i) for i in range(5)]


def test_astar_says_when_there_is_no_way_through():
    free = _wall_grid()
    free[3, :, 0] = False  # the wall now spans the grid
    with pytest.raises(NoPath, match="no free path"):
        astar(free, (0, 0, 0), (6, 0, 0))
    with pytest.raises(NoPath, match="goal cell"):
        astar(_wall_grid(), (0, 0, 0), (3, 0, 0))


def test_the_smoothed_path_passes_through_every_waypoint_and_stays_near_the_polyline():
    waypoints = np.array([[0.0, 0, 0], [2, 0, 0], [4, 2, 0], [6, 2, 1], [8, 0, 1]])
    samples = smooth_path(waypoints, spacing_m=0.05)
    assert np.allclose(samples[0], waypoints[0]) and np.allclose(samples[-1], waypoints[-1])
    for w in waypoints:  # every waypoint is on the curve (to within half a sample spacing)
        assert np.linalg.norm(samples - w, axis=1).min() < 0.05
    steps = np.linalg.norm(np.diff(samples, axis=0), axis=1)
    assert steps.max() < 0.1  # sampled about every 5 cm
    assert path_length(samples) >= path_length(waypoints)  # a curve through them is no shorter


def test_two_waypoints_give_their_segment_and_repeats_are_dropped():
    samples = smooth_path([[0.0, 0, 0], [0, 0, 0], [3, 0, 0]], spacing_m=1.0)
    assert np.allclose(samples, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])


# --- the composite force (swarmgcs/core/apf.py) ------------------------------------------------


def _forces(p, leader=0, obstacles=((20.0, 0.0, 0.0),), radii=(1.0,), centre=None, d_tunnel=None, radius=10.0):
    from swarmgcs.core.apf import ApfParams, apf_forces

    p = np.asarray(p, dtype=float)
    centre = np.zeros_like(p) if centre is None else np.asarray(centre, dtype=float)
    d_tunnel = np.linalg.norm(p - centre, axis=-1) if d_tunnel is None else np.asarray(d_tunnel, dtype=float)
    return apf_forces(
        p, [100.0, 0.0, 0.0], obstacles, radii, centre, d_tunnel, np.full(len(p), radius), leader, ApfParams()
    )


def test_each_apf_force_points_the_right_way():
    # vehicle 0 (the leader) at the origin, vehicle 1 4 m to its left, an obstacle 5 m ahead of 0
    f = _forces([[0.0, 0, 0], [0.0, 4, 0]], obstacles=[[5.0, 0, 0]], centre=[[0.0, 0, 0], [0.0, 0, 0]])
    assert np.allclose(f["att"], [[1, 0, 0], [0.99920064, -0.03996803, 0]])  # toward the goal, unit
    assert f["rep_obs"][0, 0] < 0 and np.isclose(f["rep_obs"][0, 1], 0)  # away from the obstacle ahead
    assert np.isclose(np.linalg.norm(f["rep_obs"][0]), 15 * (1 / 4 - 1 / 10) ** 2)  # 4 m from its surface
    assert f["rep_uav"][0, 1] < 0 and f["rep_uav"][1, 1] > 0  # the two push apart, equally
    assert np.allclose(f["rep_uav"][0], -f["rep_uav"][1])
    assert np.allclose(f["follow"][0], 0) and np.allclose(f["follow"][1], [0, -2, 0])  # followers to the leader
    assert np.allclose(f["tunnel"][0], 0)  # on the centreline: no tunnel force
    assert f["tunnel"][1, 1] < 0 and np.isclose(np.linalg.norm(f["tunnel"][1]), 12 * (4 / 10) ** 2)  # to the centre


def test_repulsion_stops_at_its_range_and_the_tunnel_pull_grows_toward_the_wall():
    far = _forces([[0.0, 0, 0], [0.0, 16, 0]], obstacles=[[12.0, 0, 0]], centre=[[0.0, 0, 0], [0.0, 0, 0]])
    assert np.allclose(far["rep_obs"], 0) and np.allclose(far["rep_uav"], 0)  # 11 m and 16 m: beyond d0
    near, nearer = (
        np.linalg.norm(_forces([[0.0, y, 0], [0.0, -30, 0]], obstacles=[[50.0, 0, 0]])["tunnel"][0]) for y in (3, 8)
    )
    assert nearer > near > 0


def test_the_composite_command_weights_path_apf_and_damping_with_the_obstacle_density():
    from swarmgcs.core.apf import ApfParams, apf_acceleration

    zero = {"att": np.zeros((1, 3))}
    a = apf_acceleration(zero, [[0.0, 0, 0]], [[0.0, 0, 2]], [[10.0, 0, 0]], [0.0], ApfParams())
    assert np.allclose(a, [[1.5, 0, -1.2]])  # w_path toward the waypoint, −w_damp·v
    dense = apf_acceleration(
        {"att": np.array([[0.0, 1, 0]])}, [[0.0, 0, 0]], [[0.0, 0, 0]], [[10.0, 0, 0]], [1.0], ApfParams()
    )
    assert np.allclose(dense, [[0.75, 3.75, 0]])  # ρ = 1: w_path 1.5·0.5, w_apf 2.5·1.5
