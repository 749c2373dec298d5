"""The per-tick composition equals its parts, and steers a vehicle round an obstacle."""

from __future__ import annotations

import numpy as np

from swarmgcs.core.avoidance import AvoidanceParams, avoidance_field, nearest_distance, obstacle_density
from swarmgcs.core.avoidance_command import avoidance_command, wall_points
from swarmgcs.core.blending import BlendingParams, avoidance_weight, blend, spatial_factor
from swarmgcs.core.dynamics import point_mass_step
from swarmgcs.core.perception import KIND_WALL, PerceptionParams, gather_targets, perceive

P, A, B = PerceptionParams(), AvoidanceParams(), BlendingParams()


def _scene(rng, batch=()):
    n, k = 5, 15
    p = rng.uniform([10, -8, 12], [40, 8, 28], batch + (n, 3))
    v = rng.normal(0, 1.5, batch + (n, 3))
    obs = rng.uniform([10, -8, 12], [40, 8, 28], batch + (k, 3))
    closest = p.copy()
    closest[..., 1] = 0.0
    closest[..., 2] = 20.0
    radius = np.full(batch + (n,), 16.0)
    look = closest + np.array([10.0, 0, 0])
    r_nb = rng.normal(0, 1, batch + (n, 3))
    t_nb = rng.normal(0, 1, batch + (n, 3))
    adj = np.ones(batch + (n, n))
    u_track = rng.normal(0, 3, batch + (n, 3))
    return p, v, u_track, obs, closest, radius, look, r_nb, t_nb, adj


def test_composition_equals_public_functions():
    p, v, u_track, obs, closest, radius, look, r_nb, t_nb, adj = _scene(np.random.default_rng(5))
    out = avoidance_command(p, v, u_track, obs, closest, radius, look, r_nb, t_nb, adj, 0.3, 16.0, P, A, B)
    wall = wall_points(p, closest, radius)
    tp, tv, valid, kind = gather_targets(p, v, obs, wall)
    of = perceive(p, v, tp, tv, valid, P).of
    d_obs = nearest_distance(p, obs)
    repel = valid & (kind != KIND_WALL)
    fld = avoidance_field(p, v, tp, repel, closest, radius, look, r_nb, t_nb, adj, d_obs, 0.3, A, tgt_v=tv)
    f_of = A.k_of * of + fld.f_avoid
    d_wall = radius - np.linalg.norm(p - closest, axis=-1)
    rf, ra = avoidance_weight(
        d_obs, d_wall, B, density=obstacle_density(p, obs, 5.0), gamma_spatial=spatial_factor(2 * radius, 16.0)
    )
    np.testing.assert_allclose(out.of, of, rtol=1e-12)
    np.testing.assert_allclose(out.f_of, f_of, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out.rho_avoid, ra, rtol=1e-12)
    np.testing.assert_allclose(out.u, blend(u_track, f_of, rf, ra, B.a_max_mps2), rtol=1e-12)
    np.testing.assert_allclose(out.d_obs_m, d_obs)


def test_batch_axis_matches_per_scenario():
    args = _scene(np.random.default_rng(6), batch=(3,))
    full = avoidance_command(*args, 0.5, 16.0, P, A, B).u
    for s in range(3):
        one = avoidance_command(*(a[s] for a in args), 0.5, 16.0, P, A, B).u
        np.testing.assert_allclose(full[s], one, rtol=1e-12)


def test_wall_points_on_either_side():
    p = np.array([[0.0, 5, 20], [0, -5, 20], [0, 0, 20]])
    c = np.array([[0.0, 0, 20]] * 3)
    np.testing.assert_allclose(wall_points(p, c, np.full(3, 15.0)), [[0, 15, 20], [0, -15, 20], [0, 15, 20]])


def _fly_at_obstacle(avoid):
    """One vehicle tracks a target 40 m straight ahead through a sphere on its path."""
    dt = 0.02
    p = np.array([[0.0, 0.0, 20.0]])
    v = np.array([[1.5, 0.0, 0.0]])
    obs = np.array([[15.0, 0.0, 20.0]])
    goal = np.array([[40.0, 0.0, 20.0]])
    d_min = np.inf
    r_nb = t_nb = np.zeros((1, 3))
    for _ in range(int(40 / dt)):
        e = goal - p
        u_track = np.clip(2.0 * e, -3, 3) + 1.5 * (np.array([[1.5, 0, 0]]) - v)
        closest = np.array([[p[0, 0], 0.0, 20.0]])
        out = avoidance_command(
            p,
            v,
            u_track,
            obs,
            closest,
            np.array([16.0]),
            closest + [10, 0, 0],
            r_nb,
            t_nb,
            np.zeros((1, 1)),
            0.2,
            16.0,
            P,
            avoid,
            B,
        )
        p, v = point_mass_step(p, v, out.u, dt, 12.0, 10.0)
        d_min = min(d_min, float(np.linalg.norm(p - obs)))
    return d_min, p[0]


def test_closed_loop_vehicle_flies_round_an_obstacle_dead_ahead():
    # The blended command keeps it outside d_safe = 1.7 m and still gets it past the obstacle.
    d_min, p = _fly_at_obstacle(A)
    assert d_min >= 1.7
    assert p[0] > 38.0  # got past, not stuck in a local minimum


def test_printed_rotational_field_stalls_behind_a_dead_ahead_obstacle():
    # Why the default is "tangential" (docs/decisions.md): the literal cross product swirls the
    # vehicle about the obstacle's line of travel, so repulsion and tracking balance 4 m short.
    d_min, p = _fly_at_obstacle(AvoidanceParams(rotation="printed"))
    assert d_min >= 1.7
    assert p[0] < 13.0


def test_formation_mates_flying_together_do_not_turn_one_another():
    """Issue 12: ``T`` about another vehicle turns the relative velocity. Two vehicles 3 m apart,
    side by side, both at 4 m/s forward: read with the printed ``v_i`` each pushes the other
    forward at κ_t·e^-1 (the runaway of a tight grid); relative, not at all. About a still
    obstacle the two readings are one field, and a head-on pair still turns."""
    tgt_p = lambda p: np.stack([p[[1]], p[[0]]])  # noqa: E731 (each vehicle's one target)
    p = np.array([[0.0, 0.0, 20.0], [0.0, 3.0, 20.0]])
    together = np.array([[4.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    closest, radius = np.array([[0.0, 1.5, 20.0]] * 2), np.full(2, 16.0)
    nb, adj, mask = np.zeros((2, 3)), np.zeros((2, 2)), np.ones((2, 1), dtype=bool)
    own = AvoidanceParams(rotation_velocity="own")

    def t_field(v, params, tgt_v):
        args = (p, v, tgt_p(p), mask, closest, radius, closest, nb, nb, adj, np.full(2, np.inf), 0.5, params)
        return avoidance_field(*args, tgt_v=tgt_v).t

    printed = t_field(together, own, tgt_p(together))
    np.testing.assert_allclose(printed[:, 0], 4.0 * np.exp(-1.0), rtol=1e-12)  # along the motion
    np.testing.assert_allclose(t_field(together, A, tgt_p(together)), 0.0, atol=1e-15)
    still = np.zeros((2, 1, 3))  # the target as a still obstacle: the printed field either way
    np.testing.assert_allclose(t_field(together, A, still), printed, rtol=1e-12)
    head_on = np.array([[4.0, 0.0, 0.0], [-4.0, 0.0, 0.0]])
    swirl = t_field(head_on, A, tgt_p(head_on))
    assert swirl[0, 0] > 1.0 and swirl[1, 0] < -1.0  # each turned along its motion past the other
