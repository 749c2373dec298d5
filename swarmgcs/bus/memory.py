"""The in-memory bus (issue 6 part 1): every vehicle in one process, deterministic.

For the simulator and the bench. A publish is encoded and offered to every other endpoint's
inbox at once, where the seeded channel (:mod:`swarmgcs.bus.channel`) applies loss and delay per
link; the same bytes and the same receiver as on Zenoh, so with no loss and no delay both give
identical neighbour tables.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmgcs.bus.channel import Channel, DelayModel, Inbox, WallDistance
from swarmgcs.bus.codec import peek_state, swarm_id
from swarmgcs.bus.endpoint import BusEndpoint
from swarmgcs.bus.receiver import NeighbourTable, StateReceiver, stack_tables
from swarmgcs.bus.topology import Topology
from swarmgcs.errors import BusError

Array = NDArray[np.float64]


class InMemoryBus(BusEndpoint):
    """One vehicle's endpoint on an :class:`InMemoryNetwork`."""

    def __init__(self, network: InMemoryNetwork, vehicle_id: int | None, inbox: Inbox) -> None:
        super().__init__(network.swarm, vehicle_id, network.ids, inbox)
        self.network = network

    def _send(self, data: bytes) -> None:
        self.network.deliver(self, data)


class InMemoryNetwork:
    """All vehicles ``ids`` of swarm ``swarm_name`` on one simulated radio network.

    ``loss``/``delay``: the channel (Table 1: 0.15, :class:`DelayModel`); ``rng`` seeds it
    (required when ``loss > 0`` or ``delay`` is given). ``stale_s``: the receivers' stale limit.
    """

    def __init__(
        self,
        swarm_name: str,
        ids: ArrayLike,
        stale_s: float = 0.5,
        loss: float = 0.0,
        delay: DelayModel | None = None,
        rng: np.random.Generator | None = None,
        wall_distance: WallDistance | None = None,
        record_delays: bool = False,
    ) -> None:
        self.swarm_name = swarm_name
        self.swarm = swarm_id(swarm_name)
        self.ids = tuple(int(i) for i in np.asarray(ids).ravel())
        self.stale_s = stale_s
        if (loss > 0 or delay is not None) and rng is None:
            raise BusError("an in-memory network with loss or delay needs an explicit numpy Generator")
        self.channel = Channel(self.ids, loss, delay, rng) if rng is not None else None
        self.wall_distance = wall_distance
        self.record_delays = record_delays
        self.endpoints = {vid: self._make(vid) for vid in self.ids}
        self.observers: list[InMemoryBus] = []

    def _make(self, vid: int | None) -> InMemoryBus:
        inbox = Inbox(
            StateReceiver(self.swarm, vid, self.stale_s),
            self.ids,
            self.channel if vid is not None else None,
            None,
            self.wall_distance,
            self.record_delays,
        )
        return InMemoryBus(self, vid, inbox)

    def endpoint(self, vehicle_id: int) -> InMemoryBus:
        return self.endpoints[vehicle_id]

    def observer(self) -> InMemoryBus:
        """An endpoint that hears every vehicle with no loss or delay (a test's independent listener)."""
        ob = self._make(None)
        self.observers.append(ob)
        return ob

    def deliver(self, sender: InMemoryBus, data: bytes) -> None:
        s = peek_state(data, self.swarm)
        arrival = s.t_s if s is not None else 0.0
        for ep in list(self.endpoints.values()) + self.observers:
            if ep is not sender:
                ep.inbox.offer(data, arrival, s)

    def inject(self, data: bytes, arrival_s: float) -> None:
        """Raw bytes onto the air (tests: malformed, foreign-swarm or replayed samples)."""
        for ep in list(self.endpoints.values()) + self.observers:
            ep.inbox.offer(data, arrival_s)

    def set_topology(self, topology: Topology | None) -> None:
        """The graph in use for every vehicle (from :class:`~swarmgcs.bus.topology.TopologyManager`)."""
        for ep in self.endpoints.values():
            ep.set_topology(topology)

    def exchange(
        self,
        t_s: float,
        p_m: ArrayLike,
        v_mps: ArrayLike,
        leader_index: int | None = None,
        r_mps2: ArrayLike | None = None,
        t_mps2: ArrayLike | None = None,
    ) -> list[NeighbourTable]:
        """One tick for the whole swarm: every vehicle publishes row k of ``p_m``/``v_mps`` ``(N, 3)``
        (and ``r_mps2``/``t_mps2`` ``(N, 3)``), then every vehicle's table at ``t_s`` is returned,
        in mission order. :func:`~swarmgcs.bus.receiver.stack_tables` turns them into the
        consensus arrays."""
        p = np.asarray(p_m, float)
        v = np.asarray(v_mps, float)
        zeros = np.zeros_like(p)
        r = zeros if r_mps2 is None else np.asarray(r_mps2, float)
        t = zeros if t_mps2 is None else np.asarray(t_mps2, float)
        for k, vid in enumerate(self.ids):
            self.endpoints[vid].publish_now(t_s, p[k], v[k], r[k], t[k], leader_index == k)
        return [self.endpoints[vid].neighbours(t_s) for vid in self.ids]

    def received(
        self, t_s: float, p_m: ArrayLike, v_mps: ArrayLike, leader_index: int | None = None
    ) -> tuple[Array, Array, NDArray[np.bool_]]:
        """:meth:`exchange`, stacked: ``received_p (N, N, 3)``, ``received_v``, ``valid (N, N)``."""
        return stack_tables(self.exchange(t_s, p_m, v_mps, leader_index))
