"""Obstacles (§2.2.2, §3.1.2) and contact tests."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from swarmgcs.world.obstacles import ObstacleBand, ObstacleLayoutError, Obstacles, generate_obstacles
from swarmgcs.world.world import World


def test_layout_has_the_four_groups_by_arc_length(mission, world):
    tunnel = world.tunnel
    obs = world.obstacles
    assert len(obs) == 15 and np.all(obs.radii_m == 1.0)
    # Recover each centre's arc-length band: its cross-section is where it was drawn.
    bands = mission.obstacles.bands
    counts = [b.count for b in bands]
    start = 0
    for band, count in zip(bands, counts, strict=True):
        for c in obs.centres_m[start : start + count]:
            # the drawn arc length s has C(t(s)) in the plane ⊥ T through c
            ts = np.linspace(0, 1, 20001)
            plane = np.einsum("ij,ij->i", c - tunnel.centreline(ts), tunnel.tangent(ts))
            t_plane = ts[np.argmin(np.abs(plane))]
            s = float(tunnel.arc_length(t_plane))
            assert band.from_m - 0.01 <= s <= band.to_m + 0.01
            off = np.linalg.norm(c - tunnel.centreline(t_plane))
            assert off <= mission.obstacles.radial_fraction_max * tunnel.radius(t_plane) + 1e-6
        start += count


def test_layout_spacing_and_determinism(mission):
    a = mission.build_world(7).obstacles.centres_m
    b = mission.build_world(7).obstacles.centres_m
    c = mission.build_world(8).obstacles.centres_m
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    d = np.linalg.norm(a[:, None] - a[None], axis=-1) + np.eye(len(a)) * 1e9
    assert d.min() >= mission.obstacles.min_spacing_m


def test_impossible_layout_fails_clearly(world):
    with pytest.raises(ObstacleLayoutError, match="cannot place 50 obstacles"):
        generate_obstacles(world.tunnel, (ObstacleBand(50, 10.0, 11.0),), 1.0, 0.1, 4.0, seed=0)


def _one_obstacle_world(world, centre):
    return World(world.tunnel, Obstacles(np.array([centre], float), np.array([1.0])), 0.5)


def test_contacts_obstacle_wall_and_uav(world):
    w = _one_obstacle_world(world, [50.0, 20.0, 20.0])
    p = np.array(
        [
            [51.4, 20.0, 20.0],  # 1.4 m from the centre < r_o + r_uav = 1.5: touching
            [51.6, 20.0, 30.0],  # clear of the obstacle
            [50.0, 20.0, 34.6],  # d_wall = 15 − 14.6 = 0.4 ≤ 0.5: wall
            [51.6, 20.0, 30.8],  # 0.8 m from vehicle 1: vehicles touch (< 1.0)
        ]
    )
    c = w.contacts(p)
    assert c.obstacle.tolist() == [0, -1, -1, -1]
    assert c.wall.tolist() == [False, False, True, False]
    assert c.uav.tolist() == [-1, 3, -1, 1]
    cl = w.clearances(p)
    assert_allclose(cl.obstacle_m[0], 1.4 - 1.5)
    assert_allclose(cl.wall_m[2], 0.4 - 0.5)
    assert_allclose(cl.uav_separation_m[1], 0.8)


def test_contacts_match_a_plain_loop(world):
    rng = np.random.default_rng(4)
    p = world.tunnel.centreline(rng.uniform(0, 1, 12)) + rng.normal(0, 8, (12, 3))
    c = world.contacts(p)
    r = world.uav_radius_m
    for i in range(12):
        gaps = [
            np.linalg.norm(p[i] - cj) - rj - r
            for cj, rj in zip(world.obstacles.centres_m, world.obstacles.radii_m, strict=True)
        ]
        j = int(np.argmin(gaps))
        assert c.obstacle[i] == (j if gaps[j] < 0 else -1)
        others = [np.linalg.norm(p[i] - p[k]) if k != i else np.inf for k in range(12)]
        k = int(np.argmin(others))
        assert c.uav[i] == (k if others[k] < 2 * r else -1)


def test_density_is_the_gaussian_sum(world):
    obs = world.obstacles
    x = np.array([40.0, 15.0, 20.0])
    ref = sum(np.exp(-np.sum((x - c) ** 2) / (2 * 25.0)) for c in obs.centres_m)
    assert_allclose(obs.density(x, 5.0), ref)
