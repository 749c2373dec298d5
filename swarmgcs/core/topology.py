"""Communication graph math (article §2.3.8, Table 1: range 20 m): pure functions on ``(N, 3)``
positions and ``(N, N)`` boolean adjacency (``a_ij``: i hears j; symmetric here, zero diagonal).

Connectivity management: when range alone splits the swarm, the shortest links between the
components are added (Kruskal over components: the shortest link joining two different
components first, until one component is left) and flagged ``relayed``. In the field such a
link is carried by a relay (a vehicle or the ground station bridging the gap).

Shared by the bus (:mod:`swarmgcs.bus.topology`) and the simulator's communication model
(:mod:`swarmgcs.core.comm`), which is why it lives in the core.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def distances(p_m: ArrayLike) -> Array:
    """Pairwise distances ``(N, N)`` m of positions ``(N, 3)``."""
    p = np.asarray(p_m, float)
    d = p[:, None, :] - p[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", d, d))


def range_adjacency(p_m: ArrayLike, range_m: float) -> BoolArray:
    """``a_ij = ‖p_i − p_j‖ ≤ range_m`` for i ≠ j, ``(N, N)`` bool."""
    a = distances(p_m) <= range_m
    np.fill_diagonal(a, False)
    return a


def components(adjacency: ArrayLike) -> NDArray[np.int64]:
    """Connected-component label ``(N,)`` of every vehicle (labels 0, 1, … by lowest member)."""
    a = np.asarray(adjacency, bool)
    a = a | a.T
    n = len(a)
    label = np.full(n, -1, np.int64)
    nxt = 0
    for s in range(n):
        if label[s] >= 0:
            continue
        stack = [s]
        label[s] = nxt
        while stack:
            i = stack.pop()
            for j in np.flatnonzero(a[i] & (label < 0)):
                label[j] = nxt
                stack.append(int(j))
        nxt += 1
    return label


def connect_components(p_m: ArrayLike, adjacency: ArrayLike) -> tuple[BoolArray, BoolArray]:
    """Add the shortest inter-component links until the graph is connected.

    Returns ``(adjacency, relayed)``, both ``(N, N)`` symmetric bool; ``relayed`` marks the
    added links. Ties in length go to the lowest ``(i, j)``, so the result is deterministic.
    """
    a = np.asarray(adjacency, bool).copy()
    a = a | a.T
    relayed = np.zeros_like(a)
    d = distances(p_m)
    while True:
        lab = components(a)
        if lab.max() <= 0:
            return a, relayed
        cross = lab[:, None] != lab[None, :]
        cand = np.where(cross, d, np.inf)
        i, j = np.unravel_index(int(np.argmin(cand)), cand.shape)
        a[i, j] = a[j, i] = True
        relayed[i, j] = relayed[j, i] = True


def laplacian(adjacency: ArrayLike) -> Array:
    """Graph Laplacian ``L = D − A`` ``(N, N)`` of the (float) weights, diagonal of A ignored."""
    a = np.asarray(adjacency, float).copy()
    np.fill_diagonal(a, 0.0)
    return np.diag(a.sum(axis=1)) - a


def algebraic_connectivity(adjacency: ArrayLike) -> float:
    """λ₂, the second-smallest eigenvalue of the symmetrised Laplacian; > 0 iff connected.

    One vehicle alone: 0.0 by convention.
    """
    a = np.asarray(adjacency, float)
    if len(a) < 2:
        return 0.0
    lap = laplacian(0.5 * (a + a.T))
    return float(np.linalg.eigvalsh(lap)[1])
