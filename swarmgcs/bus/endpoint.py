"""The one bus interface both implementations give a vehicle (issue 6 part 1).

A :class:`BusEndpoint` is one vehicle's (or one observer's) attachment to the bus:
:meth:`~BusEndpoint.publish` its state, :meth:`~BusEndpoint.neighbours` for the table of what it
holds about the others at a mission time. Subclasses only move bytes: the in-memory network
(:mod:`swarmgcs.bus.memory`) and Zenoh (:mod:`swarmgcs.bus.zenoh_bus`); everything else is the
shared sans-IO :class:`~swarmgcs.bus.channel.Inbox`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from swarmgcs.bus.channel import Inbox, InboxCounts
from swarmgcs.bus.codec import VehicleState, encode_state
from swarmgcs.bus.receiver import DropCounts, NeighbourTable
from swarmgcs.bus.topology import Topology
from swarmgcs.errors import BusError


class BusEndpoint:
    """Base of both implementations. ``vehicle_id`` None: an observer that publishes nothing."""

    def __init__(self, swarm: int, vehicle_id: int | None, ids: tuple[int, ...], inbox: Inbox) -> None:
        self.swarm = swarm
        self.vehicle_id = vehicle_id
        self.ids = ids
        self.inbox = inbox
        self._seq = 0

    # -- sending ---------------------------------------------------------------------------
    def publish(self, state: VehicleState) -> None:
        """Send ``state`` (its ``vehicle_id`` must be this endpoint's) to the others."""
        if state.vehicle_id != self.vehicle_id:
            raise BusError(f"endpoint of vehicle {self.vehicle_id} cannot publish for {state.vehicle_id}")
        self.inbox.own_p_m = np.asarray(state.p_m)
        self._seq = max(self._seq, state.seq + 1)
        self._send(encode_state(self.swarm, state))

    def publish_now(
        self,
        t_s: float,
        p_m: ArrayLike,
        v_mps: ArrayLike,
        r_mps2: ArrayLike = (0.0, 0.0, 0.0),
        t_mps2: ArrayLike = (0.0, 0.0, 0.0),
        leader: bool = False,
    ) -> VehicleState:
        """Publish with the next sequence number; returns the state sent."""
        if self.vehicle_id is None:
            raise BusError("an observer endpoint publishes nothing")
        s = VehicleState(self.vehicle_id, self._seq, float(t_s), p_m, v_mps, r_mps2, t_mps2, leader)  # type: ignore[arg-type]
        self.publish(s)
        return s

    def _send(self, data: bytes) -> None:
        raise NotImplementedError

    # -- receiving -------------------------------------------------------------------------
    def _drain(self) -> None:
        """Move bytes the transport received into the inbox (Zenoh: from its threads' queue)."""

    def neighbours(self, now_s: float) -> NeighbourTable:
        """The neighbour table at mission time ``now_s``, rows in mission order (``ids``)."""
        self._drain()
        self.inbox.release(now_s)
        return self.inbox.receiver.table(self.ids, now_s)

    def latest(self, now_s: float = math.inf) -> dict[int, VehicleState]:
        """Latest accepted sample of every vehicle heard from by mission time ``now_s`` (no
        staleness filter; the default releases every sample still held in the delay line)."""
        self._drain()
        self.inbox.release(now_s)
        return self.inbox.receiver.latest()

    def set_topology(self, topology: Topology | None) -> None:
        """The graph in use (gates which vehicles this one hears); None: everyone."""
        self.inbox.topology = topology

    @property
    def drops(self) -> DropCounts:
        return self.inbox.receiver.counts

    @property
    def channel_counts(self) -> InboxCounts:
        return self.inbox.counts

    def close(self) -> None:
        """Release the transport (nothing for the in-memory bus)."""
