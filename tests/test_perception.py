"""§2.4.1 sector optical flow: hand-built geometries and a plain-loop reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmgcs.core.perception import (
    KIND_OBSTACLE,
    KIND_VEHICLE,
    KIND_WALL,
    PerceptionParams,
    gather_targets,
    perceive,
    sector_weights,
)

P = PerceptionParams()


def one(p_i, v_i, q, vq=None, params=P):
    """Perceive targets ``q`` (list of 3-vectors) from a single vehicle."""
    q = np.asarray(q, dtype=float)[None]
    vq = np.zeros_like(q) if vq is None else np.asarray(vq, dtype=float)[None]
    p = np.asarray(p_i, dtype=float)[None]
    v = np.asarray(v_i, dtype=float)[None]
    return perceive(p, v, q, vq, np.ones(q.shape[:2], dtype=bool), params)


# ---------------------------------------------------------------- plain-loop reference


def reference_perceive(p, v, tgt_p, tgt_v, valid, prm: PerceptionParams):
    """Per vehicle, per target, straight from §2.4.1 (and the module's stated Choices)."""
    n, m = valid.shape
    beta = sector_weights(prm.n_sectors) if prm.sector_weights is None else prm.sector_weights
    of = np.zeros((n, 3))
    vis = np.zeros((n, m), dtype=bool)
    sec = np.zeros((n, m), dtype=int)
    for i in range(n):
        speed = math.sqrt(sum(c * c for c in v[i]))
        axis = [1.0, 0.0, 0.0] if speed < prm.v_heading_min_mps else [c / speed for c in v[i]]
        hs = math.hypot(v[i][0], v[i][1])
        yaw = 0.0 if hs < prm.v_heading_min_mps else math.atan2(v[i][1], v[i][0])
        info = []
        for j in range(m):
            rel = [tgt_p[i, j, c] - p[i, c] for c in range(3)]
            d = math.sqrt(sum(c * c for c in rel))
            cosang = sum(rel[c] * axis[c] for c in range(3)) / max(d, 1e-9)
            ok = (
                valid[i, j]
                and prm.r_blind_m < d <= prm.r_sense_m
                and cosang >= math.cos(math.radians(prm.fov_deg) / 2) - 1e-12
            )
            th = (math.atan2(rel[1], rel[0]) - yaw + math.pi) % (2 * math.pi)
            k = min(int(th // (2 * math.pi / prm.n_sectors)), prm.n_sectors - 1)
            info.append((ok, rel, d, k))
            vis[i, j] = ok
            sec[i, j] = k
        for j in range(m):
            ok, rel, d, k = info[j]
            if not ok:
                continue
            w = 1.0 / (1.0 + (d / prm.w_ref_m) ** 2)
            for l_ in range(m):
                ok_l, rel_l, d_l, k_l = info[l_]
                if not ok_l or k_l != k or l_ == j:
                    continue
                c = sum(rel[a] * rel_l[a] for a in range(3)) / (d * d_l)
                if c > prm.gamma_occ and d_l < d:
                    w *= 1.0 - prm.gamma_occ
                    break
            dij = math.exp(-prm.alpha_d_per_m * d)
            for a in range(3):
                of[i, a] += beta[k] * w * (tgt_v[i, j, a] - v[i, a]) * dij / d**2
    return of, vis, sec


@pytest.mark.parametrize("n_s", [4, 8, 12, 16])
def test_vectorised_matches_loop(n_s):
    rng = np.random.default_rng(n_s)
    prm = PerceptionParams(n_sectors=n_s)
    n, k = 5, 15
    p = rng.uniform([0, -10, 10], [40, 10, 30], (n, 3))
    v = rng.normal(0, 2, (n, 3))
    v[0] = 0.0  # hover: heading fallback
    v[1] = [0.0, 0.0, 1.0]  # vertical: yaw fallback
    obs = rng.uniform([0, -10, 10], [40, 10, 30], (k, 3))
    obs[0] = p[2] + 2.0 * _unit(v[2])  # inside the blind zone
    obs[1] = p[2] + 6.0 * _unit(v[2])  # and a pair that occlude one another
    obs[2] = p[2] + 9.0 * _unit(v[2]) + [0, 0.3, 0]
    wall = p + rng.normal(0, 8, (n, 3))
    tp, tv, valid, _ = gather_targets(p, v, obs, wall)
    res = perceive(p, v, tp, tv, valid, prm)
    of, vis, sec = reference_perceive(p, v, tp, tv, valid, prm)
    np.testing.assert_array_equal(res.visible, vis)
    np.testing.assert_array_equal(res.sector[vis], sec[vis])
    np.testing.assert_allclose(res.of, of, rtol=1e-12, atol=1e-15)
    assert res.occluded.any(), "the geometry was built to contain an occlusion"


def test_batch_axis_matches_per_scenario():
    rng = np.random.default_rng(7)
    b, n, k = 3, 5, 15
    p = rng.uniform(0, 30, (b, n, 3))
    v = rng.normal(0, 2, (b, n, 3))
    obs = rng.uniform(0, 30, (b, k, 3))
    wall = p + 5.0
    tp, tv, valid, _ = gather_targets(p, v, obs, wall)
    batched = perceive(p, v, tp, tv, valid, P).of
    for s in range(b):
        tps, tvs, vs, _ = gather_targets(p[s], v[s], obs[s], wall[s])
        np.testing.assert_allclose(batched[s], perceive(p[s], v[s], tps, tvs, vs, P).of)


def _unit(x):
    return x / np.linalg.norm(x)


# ---------------------------------------------------------------- hand-built geometries


def test_sector_weights_article_profile():
    np.testing.assert_allclose(sector_weights(8), [0.12, 0.135, 0.15, 0.18, 0.18, 0.15, 0.135, 0.12])
    for n_s in (4, 12, 16):
        w = sector_weights(n_s)
        np.testing.assert_allclose(w, w[::-1])  # left-right symmetric
        assert w.max() <= 0.18 and w.min() >= 0.12


def test_static_obstacle_ahead_brakes_with_exact_magnitude():
    # Vehicle at origin flying +x at 2 m/s, obstacle 5 m dead ahead: flow = β·w·(0 − v)·D/d².
    res = one([0, 0, 0], [2, 0, 0], [[5, 0, 0]])
    w = 1 / (1 + (5 / 3.5) ** 2)
    expected = 0.18 * w * math.exp(-0.35 * 5) / 25 * np.array([-2.0, 0, 0])
    assert res.visible[0, 0]
    assert res.sector[0, 0] == 4  # 0-based: sector 5, one of the two forward sectors
    np.testing.assert_allclose(res.of[0], expected, rtol=1e-12)


def test_forward_sectors_straddle_heading():
    # Just left of ahead → sector 5 (index 4), just right → sector 4 (index 3), heading +y.
    res = one([0, 0, 0], [0, 3, 0], [[-0.1, 5, 0], [0.1, 5, 0]])
    assert list(res.sector[0]) == [4, 3]


def test_abeam_obstacle_is_seen_in_side_sector_and_brakes_less():
    ahead = one([0, 0, 0], [2, 0, 0], [[6, 0, 0]]).of[0]
    abeam = one([0, 0, 0], [2, 0, 0], [[0, 6, 0]])
    # Left abeam: θ_rel = π/2 + π = 3π/2 → sector 7 (index 6), β = 0.135.
    assert abeam.sector[0, 0] == 6
    np.testing.assert_allclose(abeam.of[0], ahead * 0.135 / 0.18, rtol=1e-12)


def test_obstacle_behind_is_outside_the_270_degree_fov():
    res = one([0, 0, 0], [2, 0, 0], [[-6, 0, 0]])
    assert not res.visible[0, 0]
    np.testing.assert_allclose(res.of[0], 0.0)
    # 130° off the heading is inside the 270° FOV (limit 135°), 140° is not.
    a_in, a_out = math.radians(130), math.radians(140)
    res = one(
        [0, 0, 0],
        [2, 0, 0],
        [[6 * math.cos(a_in), 6 * math.sin(a_in), 0], [6 * math.cos(a_out), 6 * math.sin(a_out), 0]],
    )
    assert list(res.visible[0]) == [True, False]


def test_blind_zone_and_range_limits():
    res = one([0, 0, 0], [2, 0, 0], [[2.9, 0, 0], [3.0, 0, 0], [3.1, 0, 0], [25.0, 0, 0], [25.1, 0, 0]])
    assert list(res.visible[0]) == [False, False, True, True, False]


def test_occluded_target_is_attenuated_by_one_minus_gamma():
    near, far = [5, 0, 0], [10, 0.2, 0]
    both = one([0, 0, 0], [2, 0, 0], [near, far])
    alone = one([0, 0, 0], [2, 0, 0], [far])
    assert list(both.occluded[0]) == [False, True]
    np.testing.assert_allclose(both.flow[0, 1], alone.flow[0, 0] * (1 - P.gamma_occ), rtol=1e-12)
    # Well apart in bearing: no occlusion.
    apart = one([0, 0, 0], [2, 0, 0], [near, [10, 6, 0]])
    assert not apart.occluded.any()


def test_zero_velocity_uses_plus_x_heading():
    res = one([0, 0, 0], [0, 0, 0], [[6, 0, 0], [-6, 0, 0]], vq=[[1, 0, 0], [1, 0, 0]])
    # Ahead (+x) visible, behind (−x) in the blind cone; the moving target yields flow along +x.
    assert list(res.visible[0]) == [True, False]
    assert res.sector[0, 0] == 4
    assert res.of[0, 0] > 0 and abs(res.of[0, 1]) < 1e-15


def test_neighbour_moving_with_us_gives_no_flow():
    res = one([0, 0, 0], [2, 0, 0], [[0, 8, 0]], vq=[[2, 0, 0]])
    assert res.visible[0, 0]
    np.testing.assert_allclose(res.of[0], 0.0, atol=1e-15)


def test_gather_targets_layout_and_wall_as_static_target():
    p = np.array([[0.0, 0, 0], [0, 8, 0]])
    v = np.array([[2.0, 0, 0], [2, 0, 0]])
    obs = np.array([[5.0, 0, 0]])
    wall = np.array([[0.0, -10, 0], [0, 18, 0]])
    tp, tv, valid, kind = gather_targets(p, v, obs, wall)
    assert tp.shape == (2, 4, 3)
    assert list(kind) == [KIND_VEHICLE, KIND_VEHICLE, KIND_OBSTACLE, KIND_WALL]
    np.testing.assert_array_equal(valid, [[False, True, True, True], [True, False, True, True]])
    np.testing.assert_allclose(tp[0, 3], [0, -10, 0])
    np.testing.assert_allclose(tv[:, 2:], 0.0)
    # The wall 10 m to the right of vehicle 0 brakes it (static target) in a right-hand sector.
    res = perceive(p, v, tp, tv, valid, P)
    assert res.visible[0, 3] and res.sector[0, 3] in (1, 2)
    assert res.flow[0, 3, 0] < 0


def test_params_reject_nonsense():
    with pytest.raises(ValueError):
        PerceptionParams(r_blind_m=30.0)
    with pytest.raises(ValueError):
        PerceptionParams(n_sectors=4, sector_weights=(0.1, 0.2))
