"""The fly-to reference (issue 11, item 5): a trapezoidal speed profile on straight legs."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from swarmgcs.core.reference import (
    segment_arrived,
    segment_duration_s,
    segment_init,
    segment_plan,
    segment_step,
)

DT = 0.02  # the missions' 50 Hz control
TOL = 1e-9


def _fly(plan, dt=DT, max_ticks=100_000):
    """Every tick's (p_ref, v_ref) until all references arrived (and one tick more)."""
    st = segment_init(plan)
    ps, vs = [plan.start_m.copy()], [np.zeros_like(plan.start_m)]
    for _ in range(max_ticks):
        st, p, v = segment_step(st, plan, dt)
        ps.append(p)
        vs.append(v)
        if segment_arrived(st, plan).all():
            st, p, v = segment_step(st, plan, dt)  # it stays there, at rest
            ps.append(p)
            vs.append(v)
            return st, np.array(ps), np.array(vs)
    raise AssertionError("never arrived")


def _random_legs(rng, n):
    start = rng.uniform(-30, 30, (n, 3))
    target = start + rng.normal(size=(n, 3)) * rng.choice([0.0, 0.05, 1.0, 5.0, 20.0], size=(n, 1))
    return start, target


@pytest.mark.parametrize("together", [True, False])
@pytest.mark.parametrize("seed", range(6))
def test_never_overshoots_stays_within_limits_and_stops_exactly_on_target(seed, together):
    rng = np.random.default_rng(seed)
    start, target = _random_legs(rng, 7)
    speed, accel = rng.uniform(0.5, 3.0), rng.uniform(0.2, 2.0)
    plan = segment_plan(start, target, speed, accel, together=together)
    st, p, v = _fly(plan)
    # stops exactly on the target, at rest
    assert_array_equal(p[-1], target)
    assert_array_equal(p[-2], target)
    assert_array_equal(v[-1], 0.0)
    assert_array_equal(st.speed_mps, 0.0)
    # never past the target: the distance along the leg never exceeds its length, and the
    # point never leaves the segment
    along = np.einsum("kni,ni->kn", p - start, plan.direction)
    assert (along <= plan.length_m + TOL).all() and (along >= -TOL).all()
    off = p - start - along[..., None] * plan.direction
    assert np.abs(off).max() < 1e-9
    # the remaining distance never grows: monotone progress, no swing
    rem = np.linalg.norm(target - p, axis=-1)
    assert (np.diff(rem, axis=0) <= TOL).all()
    # speed and acceleration within the (full) limits
    sp = np.linalg.norm(v, axis=-1)
    assert sp.max() <= speed + TOL
    acc = np.linalg.norm(np.diff(v, axis=0), axis=-1) / DT
    assert acc.max() <= accel * (1 + 1e-6) + TOL
    # and within each vehicle's own (scaled) limits
    assert (sp <= plan.speed_mps + TOL).all()
    assert (acc <= plan.accel_mps2 * (1 + 1e-6) + TOL).all()
    # p_ref is the integral of v_ref
    assert_allclose(p[1:] - p[:-1], v[1:] * DT, atol=1e-9)
    # it takes no longer than segment_duration_s
    assert (len(p) - 2) * DT <= segment_duration_s(plan, DT) + TOL


def test_reaches_the_speed_limit_and_takes_the_trapezoids_time():
    plan = segment_plan([[0.0, 0.0, 10.0]], [[20.0, 0.0, 10.0]], 1.5, 0.5)
    _, p, v = _fly(plan)
    assert np.linalg.norm(v, axis=-1).max() == pytest.approx(1.5)
    t = (len(p) - 2) * DT
    assert t == pytest.approx(20.0 / 1.5 + 1.5 / 0.5, abs=0.1)  # 16.3 s
    assert segment_duration_s(plan, DT) == pytest.approx(20.0 / 1.5 + 1.5 / 0.5 + 3 * DT)


def test_a_short_leg_is_a_triangle():
    plan = segment_plan([[0.0, 0.0, 0.0]], [[0.0, 2.0, 0.0]], 1.5, 0.5)  # 2 m < v²/a = 4.5 m
    _, p, v = _fly(plan)
    assert np.linalg.norm(v, axis=-1).max() == pytest.approx(1.0, abs=0.02)  # √(a·d)
    assert (len(p) - 2) * DT == pytest.approx(2.0 * np.sqrt(2.0 / 0.5), abs=0.1)


def test_zero_distance_is_fine():
    start = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    plan = segment_plan(start, start, 1.5, 0.5)
    assert_array_equal(plan.length_m, 0.0)
    assert_array_equal(plan.direction, 0.0)
    st = segment_init(plan)
    assert segment_arrived(st, plan).all()
    assert segment_duration_s(plan, DT) == 0.0
    st, p, v = segment_step(st, plan, DT)
    assert_array_equal(p, start)
    assert_array_equal(v, 0.0)
    assert np.isfinite(p).all()


def test_zero_distance_among_others_stays_put():
    start = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    target = np.array([[10.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    plan = segment_plan(start, target, 1.5, 0.5)
    _, p, v = _fly(plan)
    assert_array_equal(p[:, 1], np.broadcast_to(start[1], p[:, 1].shape))
    assert_array_equal(v[:, 1], 0.0)
    assert_array_equal(p[-1], target)


def test_together_all_arrive_on_the_same_tick_on_one_fraction_of_the_way():
    start = np.array([[0.0, 0.0, 0.0], [0.0, 10.0, 0.0], [3.0, 0.0, 0.0]])
    target = np.array([[20.0, 0.0, 0.0], [0.0, 15.0, 0.0], [3.0, 0.0, 1.0]])
    plan = segment_plan(start, target, 1.5, 0.5, together=True)
    st = segment_init(plan)
    arrivals = []
    for _ in range(2000):
        st, p, _ = segment_step(st, plan, DT)
        frac = st.s_m / plan.length_m
        assert_allclose(frac, frac[0], rtol=1e-9, atol=1e-12)  # the same λ(t) for all
        arrivals.append(segment_arrived(st, plan).copy())
        if arrivals[-1].all():
            break
    first = [next(k for k, a in enumerate(arrivals) if a[i]) for i in range(3)]
    assert first[0] == first[1] == first[2]
    # each at its own pace instead: the short legs arrive first
    own = segment_plan(start, target, 1.5, 0.5, together=False)
    assert_array_equal(own.speed_mps, 1.5)
    assert segment_duration_s(own, DT) == pytest.approx(segment_duration_s(plan, DT))


@pytest.mark.parametrize("together", [True, False])
def test_vectorised_equals_a_per_vehicle_loop(together):
    rng = np.random.default_rng(7)
    start, target = _random_legs(rng, 9)
    plan = segment_plan(start, target, 1.5, 0.5, together=together)
    st = segment_init(plan)
    singles = [
        segment_plan(start[i : i + 1], target[i : i + 1], plan.speed_mps[i], plan.accel_mps2[i], together=False)
        for i in range(9)
    ]
    sts = [segment_init(s) for s in singles]
    vec, loop = [], []
    while not segment_arrived(st, plan).all():
        st, p, v = segment_step(st, plan, DT)
        vec.append((p, v, st.s_m, st.speed_mps))
        rows = []
        for i, s in enumerate(singles):
            sts[i], pi, vi = segment_step(sts[i], s, DT)
            rows.append((pi[0], vi[0], sts[i].s_m[0], sts[i].speed_mps[0]))
        loop.append(tuple(np.array(c) for c in zip(*rows, strict=True)))
    for a, b in zip(vec, loop, strict=True):
        for x, y in zip(a, b, strict=True):
            assert_array_equal(x, y)


def test_rejects_non_positive_limits():
    with pytest.raises(ValueError):
        segment_plan([[0.0, 0, 0]], [[1.0, 0, 0]], 0.0, 0.5)
    with pytest.raises(ValueError):
        segment_plan([[0.0, 0, 0]], [[1.0, 0, 0]], 1.5, -1.0)
