"""Tunnel geometry (§2.2.1), closest point and walls (§2.2.2), against brute force."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from swarmgcs.world.tunnel import Tunnel


@pytest.fixture(scope="module")
def tunnel(world):
    return world.tunnel


def test_centreline_ends_and_mid_offset(tunnel):
    assert_allclose(tunnel.centreline(0.0), [10, 0, 20])
    assert_allclose(tunnel.centreline(1.0), [90, 0, 20])
    assert_allclose(tunnel.centreline(0.5), [50, 20, 20])  # h·4·½·½ = h = 20 m


def test_radius_profile_and_floor(tunnel):
    assert_allclose(tunnel.radius([0.0, 1.0]), [20.0, 20.0])
    # R_b(1 − α sin²(πt)) = 20·(1 − 0.3·0.5) = 17 at t = 1/4
    assert_allclose(tunnel.radius(0.25), 17.0)
    # 14 m at the midpoint, floored at r_min = 15 m
    assert_allclose(tunnel.radius(0.5), 15.0)


def test_frame_is_orthonormal_and_right_handed(tunnel):
    t = np.linspace(0, 1, 11)
    tan, lat, up = tunnel.frame(t)
    for a in (tan, lat, up):
        assert_allclose(np.linalg.norm(a, axis=1), 1.0)
    assert_allclose(np.einsum("ij,ij->i", tan, lat), 0.0, atol=1e-12)
    assert_allclose(np.cross(tan, lat), up, atol=1e-12)
    assert_allclose(tan[0], np.array([1, 1, 0]) / np.sqrt(2))  # C'(0) = (80, 4h, 0) = (80, 80, 0)
    assert lat[0, 1] > 0  # lateral points left (+y) at the entrance


def test_arc_length_matches_numeric_integral(tunnel):
    ts = np.linspace(0, 1, 200001)
    pts = tunnel.centreline(ts)
    ref = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
    assert tunnel.length_m == pytest.approx(ref, abs=1e-3)
    assert tunnel.length_m == pytest.approx(91.82, abs=0.01)
    assert_allclose(tunnel.param_at(tunnel.arc_length(0.3)), 0.3, atol=1e-6)


def _brute_force(tunnel, p, samples=400001):
    """Nearest of ``samples`` centreline points to each of ``p``, by exhaustive search. The
    squared distances to all samples come as |c|² − 2 c·q + |q|² (one matrix-vector product
    per point, ~10x faster than a norm of the differences; the rounding, ~1e-8 m², cannot move
    the minimum by more than the 0.2 mm sample spacing); the distance at the minimum is exact."""
    ts = np.linspace(0, 1, samples)
    c = tunnel.centreline(ts)
    c2 = np.einsum("ij,ij->i", c, c)
    out_t, out_d = [], []
    for q in p:
        k = int(np.argmin(c2 - 2.0 * (c @ q)))
        out_t.append(ts[k])
        out_d.append(float(np.linalg.norm(c[k] - q)))
    return np.array(out_t), np.array(out_d)


def test_closest_point_exact_to_1cm_against_brute_force(tunnel):
    rng = np.random.default_rng(1)
    pts = np.concatenate(
        [
            rng.uniform([-20, -40, -20], [120, 60, 60], (150, 3)),  # anywhere, also outside
            tunnel.surface(rng.uniform(0, 1, 100), rng.uniform(0, 2 * np.pi, 100)) * 0.999,
        ]
    )
    got = tunnel.closest(pts)
    t_ref, d_ref = _brute_force(tunnel, pts)
    assert_allclose(got.d_tunnel, d_ref, atol=0.01)
    assert_allclose(got.point, tunnel.centreline(t_ref), atol=0.05)
    assert_allclose(got.d_wall, got.radius - got.d_tunnel)


def test_closest_warm_start_agrees_with_cold(tunnel):
    rng = np.random.default_rng(2)
    t = rng.uniform(0, 1, 50)
    p = tunnel.centreline(t) + rng.normal(0, 5, (50, 3))
    cold = tunnel.closest(p)
    warm = tunnel.closest(p + 0.2, t_guess=cold.t)
    assert_allclose(warm.d_tunnel, tunnel.closest(p + 0.2).d_tunnel, atol=1e-6)


def test_closest_batches_like_a_loop(tunnel):
    rng = np.random.default_rng(3)
    p = rng.uniform([0, -10, 5], [100, 30, 35], (4, 6, 3))
    batch = tunnel.closest(p)
    for b in range(4):
        single = tunnel.closest(p[b])
        assert_allclose(batch.d_tunnel[b], single.d_tunnel)
        assert_allclose(batch.t[b], single.t)


def test_wall_distance_and_section(tunnel):
    c = tunnel.closest(np.array([[50, 20, 20], [50, 20, 34], [0, -10, 20], [100, 0, 20]]))
    assert_allclose(c.d_wall[:2], [15.0, 1.0], atol=1e-9)  # at mid-tunnel R = 15 m
    assert c.in_section.tolist() == [True, True, False, False]  # before the entrance, past the exit


def test_mesh_is_80_by_30_on_the_surface(tunnel):
    verts = tunnel.mesh_vertices()
    assert verts.shape == (80, 30, 3)
    t = np.linspace(0, 1, 80)[:, None]
    d = np.linalg.norm(verts - tunnel.centreline(t), axis=-1)
    assert_allclose(d, np.broadcast_to(tunnel.radius(t), d.shape), atol=1e-9)
    mesh = tunnel.mesh()
    assert mesh.vertices.shape == (2400, 3)
    assert mesh.faces.shape == (2 * 79 * 30, 3)


def test_straight_tunnel_closest_is_perpendicular_foot():
    t = Tunnel((0, 0, 0), (10, 0, 0), 0.0, 2.0, 0.0, 1.0)
    c = t.closest(np.array([[3.0, 1.0, 1.0]]))
    assert_allclose(c.t, [0.3])
    assert_allclose(c.d_tunnel, [np.sqrt(2)])
