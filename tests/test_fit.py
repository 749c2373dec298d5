"""Formations that fit the bore (issue 12 part 3): scale, axial spread, recovery; hand-built bores."""

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from swarmgcs.core.fit import (
    FitPlan,
    fit_at,
    free_radius_m,
    spread_needed_m,
    spread_ranks,
    taper_envelope,
)
from swarmgcs.core.formation import follower_offsets
from swarmgcs.world.tunnel import Tunnel

#: A 3 × 3 grid in the cross-section, the leader (index 4) in the centre.
GRID = np.array([[0.0, a, b] for b in (1.0, 0.0, -1.0) for a in (1.0, 0.0, -1.0)])
LEADER = 4


def _straight(radius_m: float) -> Tunnel:
    return Tunnel((0.0, 0.0, 0.0), (100.0, 0.0, 0.0), 0.0, radius_m, 0.0, radius_m)


def _cfg(mission, spacing_m=4.0):
    """The mission's formation at ``spacing_m``, the elastic factor 1 in any bore of 1 m or more
    (r_ref 1 m): only the fit shrinks it."""
    return replace(mission.formation, spacing_m=spacing_m, ref_radius_m=1.0)


def _shape(mission, tunnel, t, sigma=1.0, slots=GRID, leader=LEADER):
    """The fitted offsets (N, 3) at leader station t (heading 0), far from the goal."""
    cfg = _cfg(mission)
    fit = FitPlan.build(tunnel, slots, leader, cfg, mission.limits)
    sig, sig_std, axial = fit_at(fit, t, sigma, leader)
    far = np.full((len(slots), 3), 1e6)
    return follower_offsets(slots, cfg, 0.0, sig, 1.0, np.zeros((len(slots), 3)), far, sig_std, axial), fit


def _separations(offsets):
    d = np.linalg.norm(offsets[:, None] - offsets[None], axis=-1)
    return d[np.triu_indices(len(offsets), 1)]


def test_a_grid_fits_a_wide_bore_at_full_scale(mission):
    fit = FitPlan.build(_straight(20.0), GRID, LEADER, _cfg(mission), mission.limits)
    assert fit_at(fit, 0.5, 1.0, LEADER) == (1.0, 1.0, None)  # the article's law, untouched


def test_a_narrower_bore_shrinks_the_grid_to_exactly_the_free_radius(mission):
    off, _ = _shape(mission, _straight(6.0), 0.5)
    free = float(free_radius_m(6.0, mission.limits, mission.formation))  # 6 − 0.5 − 0.2 − 1.7 = 3.6 m
    assert free == pytest.approx(3.6)
    assert_allclose(np.linalg.norm(off[:, 1:], axis=1).max(), free, rtol=1e-12)
    assert_allclose(off[:, 0], 0.0, atol=1e-12)  # still one layer: 2.55 m apart, above 2.4 m
    assert _separations(off).min() == pytest.approx(3.6 / np.sqrt(2))


def test_a_very_narrow_bore_spreads_the_grid_along_the_axis_keeping_min_separation(mission):
    off, _ = _shape(mission, _straight(3.0), 0.5)
    d_min = mission.formation.min_separation_m
    free = 3.0 - 2.4
    assert np.linalg.norm(off[:, 1:], axis=1).max() == pytest.approx(free)
    assert _separations(off).min() >= d_min * (1 - 1e-9)
    assert off[LEADER, 0] == 0.0 and (off[:, 0] <= 1e-12).all()  # the leader in front, the rest behind
    assert -off[:, 0].min() > 8 * 1.5  # a near column: the tail over 12 m back (8 ranks)


def test_the_column_of_a_cross_in_a_bore_one_vehicle_wide(mission):
    cross = np.array([[0.0, 0, 1], [0, -1, 0], [0, 0, 0], [0, 0, -1], [0, 1, 0]])
    off, _ = _shape(mission, _straight(0.7 + 1.7), 0.5, slots=cross, leader=2)  # free radius 0
    assert_allclose(off[:, 1:], 0.0, atol=1e-12)  # all on the axis
    assert_allclose(np.sort(-off[:, 0]), np.arange(5) * mission.formation.min_separation_m, atol=1e-9)


def test_the_formation_reshapes_ahead_of_a_narrowing_and_recovers_after(mission):
    """Wide (20 m) at both ends, 3 m in the middle: full scale, spread, full scale again; the slots
    move at most ``fit_taper`` m per metre the leader flies, and the pairs stay apart throughout."""
    tunnel = Tunnel((0.0, 0.0, 0.0), (200.0, 0.0, 0.0), 0.0, 20.0, 0.85, 3.0)
    cfg = _cfg(mission)
    fit = FitPlan.build(tunnel, GRID, LEADER, cfg, mission.limits)
    ts = np.linspace(0.0, 1.0, 2001)
    far = np.full((9, 3), 1e6)
    shapes = []
    for t in ts:
        s, s_std, ax = fit_at(fit, float(t), 1.0, LEADER)
        shapes.append(follower_offsets(GRID, cfg, 0.0, s, 1.0, np.zeros((9, 3)), far, s_std, ax))
    shapes = np.array(shapes)
    assert fit_at(fit, 0.0, 1.0, LEADER) == (1.0, 1.0, None)
    assert fit_at(fit, 1.0, 1.0, LEADER) == (1.0, 1.0, None)  # recovered
    assert -shapes[1000, :, 0].min() > 10.0  # spread at the narrowest
    for shape in shapes:
        assert _separations(shape).min() >= cfg.min_separation_m * (1 - 1e-6)
    ds = np.diff(np.asarray(tunnel.arc_length(ts)))
    move = np.linalg.norm(np.diff(shapes, axis=0), axis=-1).max(axis=1) / ds
    # Cross-section and axis each change at most fit_taper m per m (the table is interpolated).
    assert move.max() <= np.sqrt(2) * cfg.fit_taper * 1.05


def test_spread_needed_against_a_plain_loop(mission):
    ranks = spread_ranks(GRID, LEADER)
    assert sorted(ranks) == list(range(9)) and ranks[LEADER] == 0
    for sigma in (0.0, 0.2, 0.5, 1.0):
        want = 0.0
        for j in range(9):
            for k in range(j + 1, 9):
                db = np.linalg.norm((GRID[j] - GRID[k]) * 4.0)
                want = max(want, np.sqrt(max(0.0, 2.4**2 - sigma**2 * db**2)) / abs(ranks[j] - ranks[k]))
        assert spread_needed_m(sigma, GRID, 4.0, ranks, 2.4) == pytest.approx(want)
    assert_allclose(
        spread_needed_m(np.array([0.0, 0.2]), GRID, 4.0, ranks, 2.4),
        [spread_needed_m(0.0, GRID, 4.0, ranks, 2.4), spread_needed_m(0.2, GRID, 4.0, ranks, 2.4)],
    )


def test_taper_envelope_against_a_plain_loop():
    rng = np.random.default_rng(1)
    s = np.sort(rng.uniform(0, 50, 40))
    v = rng.uniform(0, 10, 40)
    low = taper_envelope(s, v, 3.0, 5.0, 0.5, lower=True)
    high = taper_envelope(s, v, 0.0, 0.0, 0.5, lower=False)
    for k in range(40):
        dist = [max(sj - s[k] - 5.0, 0.0) + max(s[k] - 3.0 - sj, 0.0) for sj in s]
        assert low[k] == pytest.approx(min(vj + 0.5 * d for vj, d in zip(v, dist, strict=True)))
        assert high[k] == pytest.approx(max(vj - 0.5 * abs(sj - s[k]) for vj, sj in zip(v, s, strict=True)))


def test_the_articles_cross_never_binds(mission, world):
    """The article's tunnel fits its cross everywhere (σ_fit ≥ 1.4 > 1): targets as before."""
    slots = np.array([v.slot for v in mission.vehicles])
    fit = FitPlan.build(world.tunnel, slots, mission.leader_index, mission.formation, mission.limits)
    assert fit.sigma_fit.min() > 1.4 and fit.spread_m.max() == 0.0


def test_a_formation_spread_at_the_exit_ends_with_its_tail_at_the_exit(mission):
    """Issue 12: the leader's path runs past the exit by the depth the fit gives the formation
    there, so a grid spread into a column in a narrow bore ends with its tail at the exit plane."""
    from swarmgcs.core.swarm import end_depth_m

    cfg = _cfg(mission)
    m = replace(mission, formation=cfg)
    fit = FitPlan.build(_straight(3.0), GRID, LEADER, cfg, mission.limits)
    off, _ = _shape(mission, _straight(3.0), 1.0)
    depth = end_depth_m(m, fit, GRID, LEADER)
    assert depth == pytest.approx(-off[:, 0].min()) and depth > 12.0
    wide = FitPlan.build(_straight(20.0), GRID, LEADER, cfg, mission.limits)
    assert end_depth_m(m, wide, GRID, LEADER) == 0.0  # fits at full scale: no depth, as before
