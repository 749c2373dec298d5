"""The APF-A* baseline's planner on hand-built cases (issue 13): A* finds the known shortest path
around a wall, and the smoothing spline passes through its waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmgcs.core.grid_path import NoPath, astar, path_length, smooth_path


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
