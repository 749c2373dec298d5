"""The inter-vehicle consensus bus (issue 6): state encoding, receiver, topology, channel model,
and the in-memory and Zenoh implementations of one :class:`BusEndpoint` interface.

Zenoh is imported only by :mod:`swarmgcs.bus.zenoh_bus` functions that need it.
"""

from swarmgcs.bus.channel import Channel, DelayModel, Inbox, InboxCounts
from swarmgcs.bus.codec import TopologyMessage, VehicleState, decode_state, encode_state, swarm_id
from swarmgcs.bus.endpoint import BusEndpoint
from swarmgcs.bus.memory import InMemoryBus, InMemoryNetwork
from swarmgcs.bus.receiver import DropCounts, NeighbourTable, StateReceiver, Verdict, stack_tables
from swarmgcs.bus.swarm_bus import BusTick, SwarmBus
from swarmgcs.bus.topology import (
    Topology,
    TopologyManager,
    algebraic_connectivity,
    evaluate_topology,
)

__all__ = [
    "BusEndpoint",
    "BusTick",
    "SwarmBus",
    "Channel",
    "DelayModel",
    "DropCounts",
    "InMemoryBus",
    "InMemoryNetwork",
    "Inbox",
    "InboxCounts",
    "NeighbourTable",
    "StateReceiver",
    "Topology",
    "TopologyManager",
    "TopologyMessage",
    "Verdict",
    "VehicleState",
    "algebraic_connectivity",
    "decode_state",
    "encode_state",
    "evaluate_topology",
    "stack_tables",
    "swarm_id",
]
