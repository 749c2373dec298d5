"""The radio channel model (article §3.3.2, Table 1) and the receive-side inbox that applies it.

Delay of a sample from j to i, basic model (§3.3.2)::

    τ = τ_base + α·‖p_i − p_j‖/r_comm + β·ξ,            ξ ~ U(0, 1)

enhanced model, adding wall multipath::

    τ += γ·exp(−δ_w·d_wall)·sin(2π·f_osc·‖p_i − p_j‖)

with ``d_wall`` the smaller of the two vehicles' wall distances (the antenna nearer the wall sets
the multipath), clamped so ``τ ≥ 0``. A relayed link (:mod:`swarmgcs.bus.topology`) adds one more
``τ_base`` for the extra hop. Loss is Bernoulli with probability ``loss`` per sample and link.

Every ordered link (j → i) draws from its own generator, spawned from the one
``numpy.random.Generator`` given, so the outcome of a link does not depend on the order in which
other links are served: with the same seed the same samples are lost and delayed alike.

:class:`Inbox` is the sans-IO receive path both bus implementations share: bytes in with their
arrival time → topology gate (is j a neighbour of i in the graph in use) → loss and delay →
delay line → :class:`~swarmgcs.bus.receiver.StateReceiver` when their time comes.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarmgcs.bus.codec import VehicleState, peek_state
from swarmgcs.bus.receiver import StateReceiver
from swarmgcs.bus.topology import Topology
from swarmgcs.core.comm import DelayModel

__all__ = ["Channel", "DelayModel", "Inbox", "InboxCounts", "WallDistance"]

Array = NDArray[np.float64]
WallDistance = Callable[[Array], Array]  #: positions (K, 3) m -> wall distances (K,) m


class Channel:
    """Bernoulli loss and the delay model over the ordered links of vehicles ``ids``."""

    def __init__(
        self,
        ids: tuple[int, ...] | list[int],
        loss: float,
        delay: DelayModel | None,
        rng: np.random.Generator,
    ) -> None:
        self.ids = tuple(ids)
        self.index = {vid: k for k, vid in enumerate(self.ids)}
        self.loss = float(loss)
        self.delay = delay
        n = len(self.ids)
        self._rng = rng.spawn(n * n)

    def transmit(
        self,
        sender: int,
        receiver: int,
        d_ij_m: float,
        d_wall_m: float = np.inf,
        relayed: bool = False,
    ) -> float | None:
        """Delay (s) of one sample ``sender → receiver`` (vehicle ids), or None if it is lost."""
        g = self._rng[self.index[receiver] * len(self.ids) + self.index[sender]]
        u_loss, xi = g.random(2)  # always both, so a link's stream stays aligned
        if u_loss < self.loss:
            return None
        if self.delay is None:
            return 0.0
        return self.delay.delay_one_s(d_ij_m, float(xi), d_wall_m, relayed)


@dataclass(frozen=True)
class InboxCounts:
    """What the channel did to the samples offered to one vehicle (before the receiver's own drops)."""

    offered: int = 0  #: samples from other vehicles of the swarm that reached the inbox
    unlinked: int = 0  #: not neighbours in the topology in use
    lost: int = 0  #: dropped by the Bernoulli loss
    delivered: int = 0  #: handed to the receiver after their delay

    @property
    def loss_rate(self) -> float:
        """Lost over those that had a link (the measured loss of §3.3.2 / Table 1)."""
        linked = self.offered - self.unlinked
        return self.lost / linked if linked else 0.0


class Inbox:
    """Receive path of vehicle ``own_id``: topology gate, channel, delay line, receiver.

    ``channel`` None: no loss, no delay. ``topology`` None (or set later with
    :attr:`topology`): everyone is a neighbour. ``wall_distance`` is needed only for the
    enhanced delay model. ``record_delays`` keeps ``(sender, receiver, d_ij, τ)`` per delivered
    sample in :attr:`delays`, ``record_arrivals`` ``(sender, t_sample, arrival)`` per offered
    sample in :attr:`arrivals` (tests and the bench).
    """

    def __init__(
        self,
        receiver: StateReceiver,
        ids: tuple[int, ...] | list[int],
        channel: Channel | None = None,
        topology: Topology | None = None,
        wall_distance: WallDistance | None = None,
        record_delays: bool = False,
        record_arrivals: bool = False,
    ) -> None:
        self.receiver = receiver
        self.ids = tuple(ids)
        self.index = {vid: k for k, vid in enumerate(self.ids)}
        self.channel = channel
        self.topology = topology
        self.wall_distance = wall_distance
        self.own_p_m: Array | None = None  #: this vehicle's position, for link lengths
        self.delays: list[tuple[int, int, float, float]] | None = [] if record_delays else None
        #: ``(sender, t_sample, arrival)`` per offered sample: transport latency (the bench)
        self.arrivals: list[tuple[int, float, float]] | None = [] if record_arrivals else None
        # (release time, tie, bytes, the decoded state or None: decoded once, on offer)
        self._heap: list[tuple[float, int, bytes, VehicleState | None]] = []
        self._tie = itertools.count()
        self._offered = self._unlinked = self._lost = self._delivered = 0

    @property
    def counts(self) -> InboxCounts:
        return InboxCounts(self._offered, self._unlinked, self._lost, self._delivered)

    def offer(self, data: bytes, arrival_s: float, state: VehicleState | None = None) -> None:
        """Bytes received at mission time ``arrival_s``; they reach the receiver in :meth:`release`.

        ``state``: the bytes already decoded for this swarm (the in-memory network decodes each
        publish once for all receivers); None: decoded here.
        """
        own = self.receiver.own_id
        s = peek_state(data, self.receiver.swarm) if state is None else state
        if s is None or s.vehicle_id == own or s.vehicle_id not in self.index or own not in self.index:
            self._push(arrival_s, data)  # the receiver counts it (malformed, own, …) or keeps it (observer)
            return
        self._offered += 1
        if self.arrivals is not None:
            self.arrivals.append((s.vehicle_id, s.t_s, arrival_s))
        relayed = False
        if self.topology is not None:
            i, j = self.index[own], self.index[s.vehicle_id]
            if not self.topology.adjacency[i, j]:
                self._unlinked += 1
                return
            relayed = bool(self.topology.relayed[i, j])
        if self.channel is None:
            self._push(arrival_s, data, s)
            return
        p_j = np.asarray(s.p_m)
        p_i = p_j if self.own_p_m is None else self.own_p_m
        d_ij = math.dist(p_i, p_j)
        d_wall = np.inf
        if self.wall_distance is not None and self.channel.delay is not None and self.channel.delay.enhanced:
            d_wall = float(np.min(self.wall_distance(np.stack([p_i, p_j]))))
        tau = self.channel.transmit(s.vehicle_id, own, d_ij, d_wall, relayed)
        if tau is None:
            self._lost += 1
            return
        if self.delays is not None:
            self.delays.append((s.vehicle_id, own, d_ij, tau))
        self._push(max(arrival_s, s.t_s + tau), data, s)

    def _push(self, release_s: float, data: bytes, state: VehicleState | None = None) -> None:
        heapq.heappush(self._heap, (release_s, next(self._tie), data, state))

    def release(self, now_s: float) -> int:
        """Hand every sample due by ``now_s`` to the receiver (in due order); returns how many."""
        k = 0
        while self._heap and self._heap[0][0] <= now_s:
            t, _, data, state = heapq.heappop(self._heap)
            if state is None:
                self.receiver.ingest(data, t)
            else:
                self.receiver.ingest_state(state, t)
            k += 1
        self._delivered += k
        return k
