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

from swarmgcs.core.topology import (  # the graph math lives in the core (issue 13: the sim's comm model)
    algebraic_connectivity as algebraic_connectivity,
)
from swarmgcs.core.topology import components as components
from swarmgcs.core.topology import connect_components as connect_components
from swarmgcs.core.topology import distances as distances
from swarmgcs.core.topology import laplacian as laplacian
from swarmgcs.core.topology import range_adjacency as range_adjacency

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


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
