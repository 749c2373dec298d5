"""Communication topology (article §2.3.8, Table 1: range 20 m, topology change every 10 s).

Pure graph math on ``(N, 3)`` positions and ``(N, N)`` boolean adjacency (``a_ij``: i hears j;
symmetric here, zero diagonal), plus :class:`TopologyManager`, which re-evaluates the graph on a
fixed period of mission time.

Connectivity management: when range alone splits the swarm, the shortest links between the
components are added (Kruskal over components: the shortest link joining two different
components first, until one component is left) and flagged ``relayed``. In the field such a
link is carried by a relay (a vehicle or the ground station bridging the gap); in the simulator
it is a link with the delay of its length plus one extra ``τ_base`` hop
(:mod:`swarmgcs.bus.channel`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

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


@dataclass(frozen=True)
class Topology:
    """The graph in use from mission time ``t_s`` until the next evaluation."""

    seq: int
    t_s: float
    adjacency: BoolArray = field(compare=False)  #: (N, N) a_ij, i hears j
    relayed: BoolArray = field(compare=False)  #: (N, N) links added for connectivity
    lambda2: float = 0.0  #: algebraic connectivity of ``adjacency``
    lambda2_range: float = 0.0  #: λ₂ of the range graph alone (0 when range splits the swarm)


def evaluate_topology(p_m: ArrayLike, range_m: float, keep_connected: bool, seq: int = 0, t_s: float = 0.0) -> Topology:
    """The range graph of ``p_m`` ``(N, 3)``, made connected by relays if ``keep_connected``."""
    a = range_adjacency(p_m, range_m)
    lam_range = algebraic_connectivity(a)
    if keep_connected:
        a2, rel = connect_components(p_m, a)
    else:
        a2, rel = a, np.zeros_like(a)
    return Topology(seq, t_s, a2, rel, algebraic_connectivity(a2), lam_range)


def full_topology(n: int) -> Topology:
    """Everyone hears everyone (λ₂ = N): the bus without a range model."""
    a = ~np.eye(n, dtype=bool)
    return Topology(0, 0.0, a, np.zeros((n, n), bool), float(n) if n > 1 else 0.0, float(n) if n > 1 else 0.0)


class TopologyManager:
    """Re-evaluates the topology every ``period_s`` of mission time (Table 1: 10 s).

    :meth:`update` with the vehicles' positions each tick; it returns the new :class:`Topology`
    on the ticks it changes (the first call always evaluates) and None otherwise; the one in use
    is :attr:`current`.
    """

    def __init__(self, range_m: float, period_s: float, keep_connected: bool = True) -> None:
        self.range_m = float(range_m)
        self.period_s = float(period_s)
        self.keep_connected = keep_connected
        self.current: Topology | None = None
        self._next_s = -np.inf

    def update(self, t_s: float, p_m: ArrayLike) -> Topology | None:
        if t_s < self._next_s:
            return None
        seq = 0 if self.current is None else self.current.seq + 1
        self.current = evaluate_topology(p_m, self.range_m, self.keep_connected, seq, t_s)
        # Periods are counted from the first evaluation, so a late tick does not shift the grid.
        first = t_s if not np.isfinite(self._next_s) else self._next_s
        self._next_s = first + self.period_s * (np.floor((t_s - first) / self.period_s) + 1)
        return self.current
