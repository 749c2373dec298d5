"""§2.4.2–2.4.4 avoidance fields: direction and magnitude on hand-built geometries, loop reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmgcs.core.avoidance import (
    AvoidanceParams,
    avoidance_field,
    cooperative,
    field_weights,
    local_minimum,
    lookahead,
    nearest_distance,
    obstacle_density,
    optical_flow_force,
    repulsion,
    rotational,
    wall_repulsion,
)

A = AvoidanceParams()


def r_one(p, q, params=A):
    p = np.asarray(p, float)[None]
    q = np.asarray(q, float)[None]
    return repulsion(p, q, np.ones(q.shape[:2], bool), params)


def t_one(p, v, q, params=A):
    p = np.asarray(p, float)[None]
    v = np.asarray(v, float)[None]
    q = np.asarray(q, float)[None]
    _, close = repulsion(p, q, np.ones(q.shape[:2], bool), params)
    return rotational(p, v, q, close, params)[0]


# ---------------------------------------------------------------- emergency repulsion R


def test_repulsion_obstacle_ahead_pushes_back_with_printed_magnitude():
    r, close = r_one([0, 0, 0], [[3, 0, 0]])
    expected = A.kappa_r_mps2 * (1 - 3 / A.r_safe_m) ** 2
    np.testing.assert_allclose(r[0], [-expected, 0, 0], rtol=1e-12)
    assert close[0, 0]


def test_repulsion_abeam_and_outside_r_safe():
    r, _ = r_one([0, 0, 0], [[0, 2, 0]])  # left abeam → push right (−y)
    assert r[0, 1] < 0 and abs(r[0, 0]) < 1e-12 and abs(r[0, 2]) < 1e-12
    r, close = r_one([0, 0, 0], [[A.r_safe_m + 0.01, 0, 0]])
    np.testing.assert_allclose(r[0], 0.0)
    assert not close.any()


def test_repulsion_inside_blind_zone_still_acts():
    # 2 m is inside the 3 m perception blind zone; O_close is decided by distance alone.
    r, _ = r_one([0, 0, 0], [[2, 0, 0]])
    assert r[0, 0] < -5.0


def test_repulsion_inverse_form():
    prm = AvoidanceParams(repulsion_form="inverse", kappa_r_mps2=50.0)
    r, _ = r_one([0, 0, 0], [[2, 0, 0]], prm)
    np.testing.assert_allclose(r[0, 0], -50.0 * (1 / 2 - 1 / prm.r_safe_m) ** 2, rtol=1e-12)


def test_repulsion_grows_monotonically_as_obstacle_nears():
    mags = [np.linalg.norm(r_one([0, 0, 0], [[d, 0, 0]])[0]) for d in (5.5, 4, 3, 2, 1.7)]
    assert all(a < b for a, b in zip(mags, mags[1:], strict=False))


def test_repulsion_mask_excludes_targets():
    p = np.zeros((1, 3))
    q = np.array([[[2.0, 0, 0], [0, 2, 0]]])
    r, _ = repulsion(p, q, np.array([[False, True]]), A)
    assert r[0, 0] == 0 and r[0, 1] < 0


# ---------------------------------------------------------------- rotational field T


def test_printed_rotational_is_perpendicular_to_motion_and_offset():
    p, v, q = [0, 0, 0], [2, 0, 0], [[3, 1, 0]]
    t = t_one(p, v, q, AvoidanceParams(rotation="printed"))
    away = np.array(p) - np.array(q[0])
    expected_dir = np.cross(away, v) / np.linalg.norm(np.cross(away, v))
    mag = A.kappa_t_mps2 * math.exp(-math.sqrt(10) / A.r_rot_m)
    np.testing.assert_allclose(t, mag * expected_dir, rtol=1e-12)
    assert abs(t @ np.array(v)) < 1e-12 and abs(t @ away) < 1e-12


def test_tangential_rotational_slides_round_on_the_side_already_taken():
    # Obstacle ahead and 1 m to the right (−y): T points left-forward, tangent to the sphere
    # about the obstacle, in the plane of offset and motion, perpendicular to the offset.
    p, v, q = np.zeros(3), np.array([2.0, 0, 0]), np.array([3.0, -1, 0])
    t = t_one(p, v, [q])
    away = p - q
    mag = A.kappa_t_mps2 * math.exp(-math.sqrt(10) / A.r_rot_m)
    expected = np.cross(np.cross(away, v), away)
    np.testing.assert_allclose(t, mag * expected / np.linalg.norm(expected), rtol=1e-12)
    assert abs(t @ away) < 1e-12 and abs(t[2]) < 1e-12
    assert t[1] > 0 and t[0] > 0
    # Mirror image: obstacle to the left → T to the right.
    assert t_one(p, v, [[3.0, 1, 0]])[1] < 0


@pytest.mark.parametrize("rotation", ["tangential", "printed"])
def test_rotational_dead_ahead_picks_left_of_heading(rotation):
    prm = AvoidanceParams(rotation=rotation)
    t = t_one([0, 0, 0], [2, 0, 0], [[3, 0, 0]], prm)
    mag = A.kappa_t_mps2 * math.exp(-3 / A.r_rot_m)
    np.testing.assert_allclose(t, [0, mag, 0], rtol=1e-12)
    # Heading +y: left is −x. Vertical flight: +y.
    np.testing.assert_allclose(t_one([0, 0, 0], [0, 2, 0], [[0, 3, 0]], prm), [-mag, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(t_one([0, 0, 0], [0, 0, 2], [[0, 0, 3]], prm), [0, mag, 0], rtol=1e-12)
    # Dead behind too.
    np.testing.assert_allclose(t_one([0, 0, 0], [2, 0, 0], [[-3, 0, 0]], prm), [0, mag, 0], rtol=1e-12)


def test_rotational_zero_at_hover_and_outside_r_safe():
    np.testing.assert_allclose(t_one([0, 0, 0], [0, 0, 0], [[3, 1, 0]]), 0.0)
    np.testing.assert_allclose(t_one([0, 0, 0], [2, 0, 0], [[7, 1, 0]]), 0.0)


# ---------------------------------------------------------------- cooperative C


def test_cooperative_averages_neighbours_fields():
    r = np.array([[1.0, 0, 0], [0, 2, 0], [0, 0, 4]])
    t = np.array([[0.0, 1, 0], [0, 0, 0], [0, 0, 2]])
    a = np.array([[1, 1, 1], [1, 0, 0], [0, 0, 0]], float)  # diagonal ignored
    c = cooperative(r, t, a)
    np.testing.assert_allclose(c[0], ((r[1] + t[1]) + (r[2] + t[2])) / 2)
    np.testing.assert_allclose(c[1], r[0] + t[0])
    np.testing.assert_allclose(c[2], 0.0)


# ---------------------------------------------------------------- wall W and look-ahead G


@pytest.mark.parametrize("side", [+1.0, -1.0])
def test_wall_pushes_toward_centreline_on_either_side(side):
    radius = 15.0
    p = np.array([[0.0, side * 12.0, 20.0]])
    c = np.array([[0.0, 0.0, 20.0]])
    w = wall_repulsion(p, c, np.array([radius]), A)
    mag = A.kappa_w_mps2 * (12 / 15) ** A.eta_wall
    np.testing.assert_allclose(w[0], [0, -side * mag, 0], rtol=1e-12)


def test_wall_zero_on_centreline_and_capped_outside():
    c = np.array([[0.0, 0, 20]])
    np.testing.assert_allclose(wall_repulsion(c.copy(), c, np.array([15.0]), A), 0.0)
    w = wall_repulsion(np.array([[0.0, 0, 40]]), c, np.array([15.0]), A)
    np.testing.assert_allclose(w[0], [0, 0, -A.kappa_w_mps2])


def test_lookahead_unit_direction_times_gain():
    g = lookahead(np.array([[0.0, 0, 0]]), np.array([[3.0, 4, 0]]), A)
    np.testing.assert_allclose(g[0], A.kappa_g_mps2 * np.array([0.6, 0.8, 0]))


# ---------------------------------------------------------------- local minimum


def test_local_minimum_detects_head_on_and_enhances_rotation():
    r = np.array([[-5.0, 0, 0], [0, -5, 0]])
    w = np.zeros((2, 3))
    v = np.array([[2.0, 0, 0], [2, 0, 0]])
    lam, trapped = local_minimum(r, w, v, A)
    np.testing.assert_allclose(lam, [10 / (10 + A.eps), 0.0])
    assert list(trapped) == [True, False]
    # In the full field the trapped vehicle's T is multiplied by μ_local.
    p = np.zeros((1, 3))
    q = np.array([[[3.0, 0.05, 0]]])
    kw = dict(
        tgt_p=q,
        mask=np.ones((1, 1), bool),
        closest=p.copy(),
        radius_m=np.array([15.0]),
        look_point=np.array([[10.0, 0, 0]]),
        r_nb=np.zeros((1, 3)),
        t_nb=np.zeros((1, 3)),
        adjacency=np.zeros((1, 1)),
        d_obs_m=np.array([3.0]),
        progress=0.2,
    )
    fld = avoidance_field(p, np.array([[2.0, 0, 0]]), params=A, **kw)
    assert fld.trapped[0]
    t_plain = rotational(p, np.array([[2.0, 0, 0]]), q, np.ones((1, 1), bool), A)
    np.testing.assert_allclose(fld.t, A.mu_local * t_plain)


# ---------------------------------------------------------------- weights and sum


def test_field_weights_env_and_task_dependence():
    a = field_weights(np.array([0.0, np.inf]), np.array([np.inf, 0.0]), 0.0, A)
    base = np.array(A.alpha_base)
    env = np.array(A.env_gain)
    np.testing.assert_allclose(a[0], base * (1 + env * np.array([1, 1, 0, 0, 1])))
    np.testing.assert_allclose(a[1], base * (1 + env * np.array([0, 0, 1, 0, 0])))
    far = field_weights(np.array([np.inf]), np.array([np.inf]), np.array([1.0]), A)
    np.testing.assert_allclose(far[0], base * np.array([1, 1, 1, 0, 1]))  # look-ahead faded out
    assert np.all(field_weights(np.array([1.0]), np.array([1.0]), 7.0, A) >= 0)


def reference_field(p, v, tgt_p, mask, closest, radius, look, r_nb, t_nb, adj, d_obs, prog, prm):
    """Plain per-vehicle loop over §2.4.2–2.4.4 (module Choices included)."""
    n, m = mask.shape
    out = np.zeros((n, 3))
    for i in range(n):
        r = np.zeros(3)
        t = np.zeros(3)
        speed = math.sqrt(float(v[i] @ v[i]))
        for j in range(m):
            away = p[i] - tgt_p[i, j]
            d = math.sqrt(float(away @ away))
            if not mask[i, j] or d >= prm.r_safe_m:
                continue
            if prm.repulsion_form == "linear":
                g = (1 - d / prm.r_safe_m) ** 2
            else:
                g = (1 / d - 1 / prm.r_safe_m) ** 2
            r += prm.kappa_r_mps2 * g * away / d
            if speed >= prm.v_min_mps:
                cr = np.cross(away, v[i])
                if prm.rotation == "tangential":
                    cr_dir = np.cross(cr, away)
                else:
                    cr_dir = cr
                if np.linalg.norm(cr) / (d * speed) >= prm.dead_ahead_sin:
                    direction = cr_dir / np.linalg.norm(cr_dir)
                else:
                    left = np.array([-v[i, 1], v[i, 0], 0.0])
                    direction = left / np.linalg.norm(left) if np.linalg.norm(left) > 1e-9 else np.array([0.0, 1, 0])
                t += prm.kappa_t_mps2 * math.exp(-d / prm.r_rot_m) * direction
        inward = closest[i] - p[i]
        dt = float(np.linalg.norm(inward))
        w = prm.kappa_w_mps2 * min(dt / radius[i], 1.0) ** prm.eta_wall * inward / max(dt, 1e-12)
        gv = look[i] - p[i]
        gg = prm.kappa_g_mps2 * gv / max(np.linalg.norm(gv), 1e-12)
        nb = [k for k in range(n) if k != i and adj[i, k] > 0]
        c = sum((adj[i, k] * (r_nb[k] + t_nb[k]) for k in nb), np.zeros(3)) / max(len(nb), 1)
        rw = r + w
        lam = -(rw @ v[i]) / (np.linalg.norm(rw) * speed + prm.eps)
        if lam > prm.lambda_th:
            t = prm.mu_local * t
        d_wall = radius[i] - dt
        fo = math.exp(-max(d_obs[i], 0) / prm.env_length_m)
        fw = math.exp(-max(d_wall, 0) / prm.env_length_m)
        tau = min(max(prog, 0.0), 1.0)
        fields = [r, t, w, gg, c]
        prox = [fo, fo, fw, 0.0, fo]
        for x in range(5):
            alpha = prm.alpha_base[x] * (1 + prm.env_gain[x] * prox[x]) * max(1 + prm.task_gain[x] * tau, 0.0)
            out[i] += alpha * fields[x]
    return out


@pytest.mark.parametrize("form", ["linear", "inverse"])
@pytest.mark.parametrize("rotation", ["tangential", "printed"])
def test_avoidance_field_vectorised_matches_loop(form, rotation):
    rng = np.random.default_rng(3)
    prm = AvoidanceParams(repulsion_form=form, rotation=rotation)
    n, m = 5, 19
    p = rng.uniform([0, -5, 15], [20, 5, 25], (n, 3))
    v = rng.normal(0, 2, (n, 3))
    v[0] = 0.0
    tgt = rng.uniform([0, -5, 15], [20, 5, 25], (n, m, 3))
    tgt[1, 0] = p[1] + 3.0 * v[1] / np.linalg.norm(v[1])  # dead ahead
    mask = rng.random((n, m)) > 0.2
    closest = p + rng.normal(0, 3, (n, 3))
    radius = rng.uniform(15, 20, n)
    look = p + rng.normal(0, 10, (n, 3))
    r_nb = rng.normal(0, 1, (n, 3))
    t_nb = rng.normal(0, 1, (n, 3))
    adj = (rng.random((n, n)) > 0.4).astype(float)
    d_obs = rng.uniform(1, 10, n)
    fld = avoidance_field(p, v, tgt, mask, closest, radius, look, r_nb, t_nb, adj, d_obs, 0.4, prm)
    ref = reference_field(p, v, tgt, mask, closest, radius, look, r_nb, t_nb, adj, d_obs, 0.4, prm)
    np.testing.assert_allclose(fld.f_avoid, ref, rtol=1e-10, atol=1e-12)
    assert np.linalg.norm(fld.r, axis=-1).max() > 0  # the geometry exercises R


def test_avoidance_field_batch_axis():
    rng = np.random.default_rng(4)
    b, n, m = 2, 3, 6
    args = dict(
        p=rng.uniform(0, 10, (b, n, 3)),
        v=rng.normal(0, 2, (b, n, 3)),
        tgt_p=rng.uniform(0, 10, (b, n, m, 3)),
        mask=np.ones((b, n, m), bool),
        closest=rng.uniform(0, 10, (b, n, 3)),
        radius_m=np.full((b, n), 15.0),
        look_point=rng.uniform(0, 10, (b, n, 3)),
        r_nb=rng.normal(0, 1, (b, n, 3)),
        t_nb=rng.normal(0, 1, (b, n, 3)),
        adjacency=np.ones((b, n, n)),
        d_obs_m=rng.uniform(1, 5, (b, n)),
        progress=0.5,
    )
    full = avoidance_field(params=A, **args).f_avoid
    for s in range(b):
        one_ = {k: (val[s] if isinstance(val, np.ndarray) else val) for k, val in args.items()}
        np.testing.assert_allclose(full[s], avoidance_field(params=A, **one_).f_avoid)


def test_nearest_distance_and_density():
    p = np.array([[0.0, 0, 0], [10, 0, 0]])
    c = np.array([[3.0, 4, 0], [10, 0, 1]])
    np.testing.assert_allclose(nearest_distance(p, c), [5.0, 1.0])
    np.testing.assert_allclose(nearest_distance(p, np.zeros((0, 3))), [np.inf, np.inf])
    rho = obstacle_density(p, c, 5.0)
    np.testing.assert_allclose(rho[0], math.exp(-25 / 50) + math.exp(-101 / 50))


def test_optical_flow_force_sum():
    of = np.array([[1.0, 2, 3]])
    fa = np.array([[0.5, 0, 0]])
    np.testing.assert_allclose(optical_flow_force(of, fa, A), A.k_of * of + fa)


def test_params_reject_unknown_form():
    with pytest.raises(ValueError):
        AvoidanceParams(repulsion_form="quadratic")
    with pytest.raises(ValueError):
        AvoidanceParams(rotation="clockwise")


def test_before_the_entrance_the_wall_is_the_extended_bore_s():
    """Issue 12: a vehicle staged before the entrance measures its wall from the bore's axis
    carried on straight, not from the entrance's centre point (which read its distance to the
    entrance as its distance from the axis and pushed it at the entrance)."""
    from swarmgcs.core.avoidance_loop import bore_axis_point
    from swarmgcs.world.tunnel import Tunnel

    tunnel = Tunnel((10.0, 0.0, 20.0), (90.0, 0.0, 20.0), 0.0, 8.6, 0.0, 8.6)
    p = np.array([[-2.0, 3.0, 21.0], [50.0, 2.0, 20.0]])
    c = tunnel.closest(p)
    axis = bore_axis_point(tunnel, p, c)
    np.testing.assert_allclose(axis[0], [-2.0, 0.0, 20.0], atol=1e-9)  # on the extended axis, abreast
    np.testing.assert_allclose(axis[1], c.point[1])  # inside: the closest centreline point
    assert np.linalg.norm(p[0] - axis[0]) < 3.2 < c.d_tunnel[0]
