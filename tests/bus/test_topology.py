"""Topology math (range graph, relays, λ₂) and the periodic manager (§2.3.8, Table 1)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmgcs.bus.topology import (
    TopologyManager,
    algebraic_connectivity,
    components,
    connect_components,
    evaluate_topology,
    full_topology,
    laplacian,
    range_adjacency,
)

CROSS = np.array([[0, 8, 0], [0, -8, 0], [0, 0, 0], [0, 0, 8], [0, 0, -8]], float)  # leader in the middle


def test_range_graph_of_the_cross():
    a = range_adjacency(CROSS, 20.0)
    assert a.sum() == 20 and not a.diagonal().any()  # all 16 m and 11.3 m links are within 20 m
    a = range_adjacency(CROSS, 12.0)
    # Opposite arms are 16 m apart: only those links are missing.
    assert not a[0, 1] and not a[3, 4] and a[0, 3] and a[2].sum() == 4


@pytest.mark.parametrize(
    "adj, lam",
    [
        (np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]]), 1.0),  # path P3: eigenvalues 0, 1, 3
        (~np.eye(4, dtype=bool), 4.0),  # K4: 0, 4, 4, 4
        (np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]]), 0.0),  # two pieces
        (np.array([[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0]]), 2 - np.sqrt(2)),  # P4
    ],
)
def test_algebraic_connectivity_hand_values(adj, lam):
    assert algebraic_connectivity(adj) == pytest.approx(lam, abs=1e-12)


def test_laplacian_rows_sum_to_zero():
    a = np.random.default_rng(0).random((5, 5)) < 0.5
    a = a | a.T
    np.testing.assert_allclose(laplacian(a).sum(axis=1), 0.0)


def test_split_swarm_is_joined_by_the_shortest_links_flagged_relayed():
    # Two pairs 30 m apart along x (range 20 m): 0-1 and 2-3; the closest cross pair is 1-2 (25 m).
    p = np.array([[0, 0, 0], [5, 0, 0], [30, 0, 0], [36, 0, 0]], float)
    a = range_adjacency(p, 20.0)
    assert components(a).tolist() == [0, 0, 1, 1]
    joined, relayed = connect_components(p, a)
    assert components(joined).max() == 0
    assert np.argwhere(relayed).tolist() == [[1, 2], [2, 1]]
    topo = evaluate_topology(p, 20.0, keep_connected=True)
    assert topo.lambda2_range == pytest.approx(0.0, abs=1e-12)
    assert topo.lambda2 == pytest.approx(2 - np.sqrt(2))  # a path of 4
    assert not evaluate_topology(p, 20.0, keep_connected=False).relayed.any()


def test_three_pieces_take_two_relays():
    p = np.array([[0, 0, 0], [50, 0, 0], [0, 70, 0]], float)
    topo = evaluate_topology(p, 20.0, True)
    assert topo.relayed.sum() == 4  # 0-1 (50 m) and 0-2 (70 m), both directions
    assert topo.relayed[0, 1] and topo.relayed[0, 2] and not topo.relayed[1, 2]
    assert topo.lambda2 == pytest.approx(1.0)


def test_full_topology():
    t = full_topology(5)
    assert t.adjacency.sum() == 20 and t.lambda2 == 5.0


def test_manager_re_evaluates_every_period_only():
    m = TopologyManager(20.0, period_s=10.0)
    near = CROSS
    far = CROSS * 3.0  # 24 m arms: the range graph breaks
    assert m.update(0.0, near) is not None
    assert m.current.relayed.sum() == 0
    for t in np.arange(0.02, 10.0, 0.02):
        if t < 9.999:
            assert m.update(float(t), far) is None  # still the graph of t = 0
    changed = m.update(10.0, far)
    assert changed is not None and changed.seq == 1 and changed.t_s == 10.0
    assert changed.relayed.any() and changed.lambda2 > 0.0
    assert m.update(19.99, near) is None
    assert m.update(25.0, near).seq == 2  # a late tick evaluates at once …
    assert m.update(29.99, near) is None  # … and the grid stays at 10 s multiples
    assert m.update(30.0, near) is not None
