"""swarmgcs.core.consensus against hand-worked values and a plain loop (§2.3.8)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmgcs.core.consensus import (
    agent_consensus,
    formation_consensus,
    formation_consensus_received,
)


def loop_consensus(p, v, o, a, w1, w2):
    n = len(p)
    out = np.zeros((n, 3))
    for i in range(n):
        for j in range(n):
            if i != j and a[i, j]:
                delta = o[j] - o[i]
                out[i] += a[i, j] * (w1 * ((p[j] - p[i]) - delta) + w2 * (v[j] - v[i]))
    return out


def test_hand_worked_two_vehicles():
    # Desired: vehicle 1 is 8 m to the left (+y) of vehicle 0; it is at 6 m and 1 m/s slower in x.
    p = np.array([[0.0, 0.0, 0.0], [0.0, 6.0, 0.0]])
    v = np.array([[2.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    o = np.array([[0.0, 0.0, 0.0], [0.0, 8.0, 0.0]])
    a = np.array([[0, 1], [1, 0]], bool)
    f = formation_consensus(p, v, o, a, w1=1.0, w2=0.5)
    # i=0: (p1 − p0) − δ01 = (0, 6, 0) − (0, 8, 0) = (0, −2, 0); v1 − v0 = (−1, 0, 0) → (−0.5, −2, 0)
    np.testing.assert_allclose(f[0], [-0.5, -2.0, 0.0])
    np.testing.assert_allclose(f[1], [0.5, 2.0, 0.0])


def test_formation_held_exactly_gives_zero_and_plain_consensus_would_not():
    o = np.array([[0, 0, 0], [0, 8, 0], [0, -8, 0], [0, 0, 8], [0, 0, -8]], float)
    p = o + [40.0, 1.0, 20.0]
    v = np.tile([3.0, 0.0, 0.0], (5, 1))
    a = ~np.eye(5, dtype=bool)
    np.testing.assert_allclose(formation_consensus(p, v, o, a, 1.0, 0.5), 0.0, atol=1e-12)
    # The article's printed law (consensus on p itself) would pull the cross together.
    assert np.abs(formation_consensus(p, v, np.zeros_like(o), a, 1.0, 0.5)).max() > 10.0


def test_matches_plain_loop_with_weights_and_batches():
    rng = np.random.default_rng(7)
    b, n = 4, 6
    p, v, o = rng.normal(size=(3, b, n, 3)) * [[[[10.0]]], [[[2.0]]], [[[8.0]]]]
    a = rng.random((b, n, n)) * (rng.random((b, n, n)) < 0.6)
    f = formation_consensus(p, v, o, a, 0.8, 0.3)
    assert f.shape == (b, n, 3)
    for k in range(b):
        np.testing.assert_allclose(f[k], loop_consensus(p[k], v[k], o[k], a[k], 0.8, 0.3), rtol=1e-12, atol=1e-12)


def test_diagonal_of_adjacency_is_ignored():
    rng = np.random.default_rng(1)
    p, v, o = rng.normal(size=(3, 4, 3))
    a = np.ones((4, 4))
    np.testing.assert_allclose(
        formation_consensus(p, v, o, a, 1, 1),
        formation_consensus(p, v, o, a * ~np.eye(4, dtype=bool), 1, 1),
    )


def test_received_equals_true_state_version_when_tables_are_exact():
    rng = np.random.default_rng(3)
    n = 5
    p, v, o = rng.normal(size=(3, n, 3)) * 5
    a = rng.random((n, n)) < 0.7
    rp = np.broadcast_to(p, (n, n, 3)).copy()
    rv = np.broadcast_to(v, (n, n, 3)).copy()
    valid = ~np.eye(n, dtype=bool)
    np.testing.assert_allclose(
        formation_consensus_received(p, v, o, rp, rv, valid, a, 1.0, 0.5),
        formation_consensus(p, v, o, a, 1.0, 0.5),
        atol=1e-12,
    )


def test_received_ignores_invalid_entries_even_if_nan():
    rng = np.random.default_rng(4)
    n = 4
    p, v, o = rng.normal(size=(3, n, 3))
    rp = np.broadcast_to(p, (n, n, 3)).copy()
    rv = np.broadcast_to(v, (n, n, 3)).copy()
    valid = ~np.eye(n, dtype=bool)
    valid[0, 2] = False  # vehicle 0 holds nothing fresh from 2
    rp[0, 2] = np.nan
    rv[0, 2] = np.nan
    a = np.ones((n, n), bool)
    f = formation_consensus_received(p, v, o, rp, rv, valid, a, 1.0, 0.5)
    assert np.isfinite(f).all()
    a_without = a.copy()
    a_without[0, 2] = False
    np.testing.assert_allclose(f[0], formation_consensus(p, v, o, a_without, 1.0, 0.5)[0], atol=1e-12)


def test_received_uses_the_stale_values_it_holds_not_the_truth():
    p = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    v = np.zeros((2, 3))
    o = np.zeros((2, 3))
    rp = np.array([[[np.nan] * 3, [9.0, 0, 0]], [[0.5, 0, 0], [np.nan] * 3]])  # as last received
    rv = np.zeros((2, 2, 3))
    valid = np.array([[False, True], [True, False]])
    f = formation_consensus_received(p, v, o, rp, rv, valid, np.ones((2, 2)), 1.0, 0.0)
    np.testing.assert_allclose(f, [[9.0, 0, 0], [-9.5, 0, 0]])


@pytest.mark.parametrize("i", [0, 2, 4])
def test_agent_consensus_is_one_row_of_the_stacked_version(i):
    rng = np.random.default_rng(10 + i)
    n = 5
    p, v, o = rng.normal(size=(3, n, 3)) * 4
    rp, rv = rng.normal(size=(2, n, n, 3))
    valid = rng.random((n, n)) < 0.8
    a = rng.random((n, n)) < 0.7
    full = formation_consensus_received(p, v, o, rp, rv, valid, a, 1.0, 0.5)
    one = agent_consensus(i, p[i], v[i], o, rp[i], rv[i], valid[i], a[i], 1.0, 0.5)
    np.testing.assert_allclose(one, full[i], atol=1e-12)
