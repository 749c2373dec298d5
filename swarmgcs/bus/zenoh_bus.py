"""The bus on Eclipse Zenoh (issue 6 parts 1 and 3): configuration and the thin transport.

Configuration: :class:`ZenohConfig` → :func:`zenoh_config_entries` (plain JSON5 entries, pure)
→ :func:`build_zenoh_config` (a ``zenoh.Config``). Every session is a **peer** with multicast
scouting and gossip **off** and explicit endpoints; the default listens on ``tcp/127.0.0.1:0``
(an ephemeral loopback port) and connects nowhere, so nothing leaves the machine unless a user
configures endpoints. Wildcard listen addresses (``0.0.0.0``, ``[::]``) are refused: to reach
other machines, listen on a named interface address or connect to a router
(``connect_endpoints=("tcp/HOST:7447",)``, peer mode still).

Transport: :class:`ZenohBus` publishes the encoded state on ``swarmgcs/<swarm>/uav/<id>/state``
and subscribes to ``swarmgcs/<swarm>/uav/*/state`` and ``swarmgcs/<swarm>/topology``. Zenoh
calls the subscriber callback on its own threads; the callback only copies the payload, stamps
the arrival time and puts both on a thread-safe queue (and, given an asyncio loop, sets
:attr:`ZenohBus.arrived` through ``loop.call_soon_threadsafe``). It never blocks and never touches
the receiver: the consumer drains the queue in :meth:`~ZenohBus.neighbours`, on its own thread.
"""

from __future__ import annotations

import asyncio
import json
import queue
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from swarmgcs.bus.channel import Channel, Inbox, WallDistance
from swarmgcs.bus.codec import (
    DecodeError,
    TopologyMessage,
    decode_topology,
    encode_topology,
    state_key,
    state_key_all,
    swarm_id,
    topology_key,
)
from swarmgcs.bus.endpoint import BusEndpoint
from swarmgcs.bus.receiver import StateReceiver
from swarmgcs.bus.topology import Topology
from swarmgcs.errors import BusError

if TYPE_CHECKING:
    import zenoh

    from swarmgcs.mission.schema import BusConfig

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9.\-]+):(\d{1,5})$")
_WILDCARDS = {"0.0.0.0", "[::]", "[0:0:0:0:0:0:0:0]"}


def _check_endpoint(e: str, what: str) -> str:
    m = _ENDPOINT.match(e)
    if m is None or int(m.group(3)) > 65535:
        raise BusError(f"zenoh {what} endpoint {e!r}: expected PROTO/HOST:PORT, e.g. tcp/127.0.0.1:7447")
    if m.group(2) in _WILDCARDS:
        raise BusError(
            f"zenoh {what} endpoint {e!r}: wildcard addresses are refused; name the interface "
            "address to listen on, or connect to a router (tcp/HOST:7447)"
        )
    return e


@dataclass(frozen=True)
class ZenohConfig:
    """How a process joins the bus (issue 6 part 3). Defaults stay on this machine.

    ``listen_endpoints``: where this session accepts peers (``tcp/127.0.0.1:0`` = any free
    loopback port). ``connect_endpoints``: peers or a router to dial, e.g. ``tcp/HOST:7447``
    (what ``--zenoh-connect`` sets; ``--zenoh-listen`` sets ``listen_endpoints``).
    """

    mode: Literal["peer"] = "peer"
    listen_endpoints: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect_endpoints: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.mode != "peer":
            raise BusError(f"zenoh mode {self.mode!r}: only 'peer' is supported (a router is reached by connect)")
        for e in self.listen_endpoints:
            _check_endpoint(e, "listen")
        for e in self.connect_endpoints:
            _check_endpoint(e, "connect")

    @classmethod
    def from_config(cls, bus: BusConfig) -> ZenohConfig:
        """The mission's ``bus`` section."""
        return cls("peer", bus.listen_endpoints, bus.connect_endpoints)

    def with_overrides(
        self, listen: tuple[str, ...] | None = None, connect: tuple[str, ...] | None = None
    ) -> ZenohConfig:
        """A copy with the CLI's ``--zenoh-listen``/``--zenoh-connect`` applied (None: keep)."""
        return ZenohConfig(
            self.mode,
            self.listen_endpoints if listen is None else tuple(listen),
            self.connect_endpoints if connect is None else tuple(connect),
        )


def zenoh_config_entries(cfg: ZenohConfig) -> dict[str, Any]:
    """The JSON5 entries :func:`build_zenoh_config` inserts, key path → value (pure)."""
    return {
        "mode": cfg.mode,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "listen/endpoints": list(cfg.listen_endpoints),
        "connect/endpoints": list(cfg.connect_endpoints),
    }


def build_zenoh_config(cfg: ZenohConfig) -> zenoh.Config:
    """A ``zenoh.Config`` from ``cfg``: peer, explicit endpoints, multicast scouting and gossip off."""
    import zenoh

    zc = zenoh.Config()
    for key, value in zenoh_config_entries(cfg).items():
        zc.insert_json5(key, json.dumps(value))
    return zc


def open_session(cfg: ZenohConfig) -> zenoh.Session:
    """``zenoh.open(build_zenoh_config(cfg))``, with a :class:`BusError` a user can act on."""
    import zenoh

    try:
        return zenoh.open(build_zenoh_config(cfg))
    except zenoh.ZError as exc:
        raise BusError(
            f"cannot open a zenoh session (listen {list(cfg.listen_endpoints)}, "
            f"connect {list(cfg.connect_endpoints)}): {exc}"
        ) from exc


class ZenohBus(BusEndpoint):
    """One vehicle's (``vehicle_id``) or an observer's (None) endpoint on a Zenoh session.

    ``clock``: mission time now, s (stamps arrivals; shared by every agent). ``channel``: an
    emulated radio channel applied on receipt (loss, delay; None in the field, where the radio
    is real). Several endpoints may share one session (all vehicles in one ground station).
    """

    def __init__(
        self,
        session: zenoh.Session,
        swarm_name: str,
        vehicle_id: int | None,
        ids: tuple[int, ...] | list[int],
        clock: Callable[[], float],
        stale_s: float = 0.5,
        channel: Channel | None = None,
        wall_distance: WallDistance | None = None,
        loop: asyncio.AbstractEventLoop | None = None,
        record_delays: bool = False,
        record_arrivals: bool = False,
    ) -> None:
        sid = swarm_id(swarm_name)
        ids = tuple(ids)
        inbox = Inbox(
            StateReceiver(sid, vehicle_id, stale_s),
            ids,
            channel,
            None,
            wall_distance,
            record_delays,
            record_arrivals,
        )
        super().__init__(sid, vehicle_id, ids, inbox)
        self.swarm_name = swarm_name
        self.clock = clock
        self.loop = loop
        #: Set on ``loop`` (thread-safely) whenever a sample arrives; the consumer clears it before
        #: awaiting it again (``arrived.clear(); await arrived.wait(); bus.neighbours(now)``).
        self.arrived = asyncio.Event()
        self.topology_drops = 0
        self._topology: TopologyMessage | None = None
        self._q: queue.SimpleQueue[tuple[int, bytes, float]] = queue.SimpleQueue()
        # express=False lets Zenoh batch what queues up while its TX thread is not scheduled; with
        # express every sample takes a batch slot, and a stall of a few tens of ms on a loaded
        # machine filled the queue and dropped bursts of samples (3 of 8 test runs lost 2–5 of 50,
        # in a row). Congestion control stays "drop": a publisher never blocks the control loop.
        self._pub = (
            session.declare_publisher(state_key(swarm_name, vehicle_id), express=False)
            if vehicle_id is not None
            else None
        )
        self._topo_pub: Any = None
        self._session = session
        self._subs = [
            session.declare_subscriber(state_key_all(swarm_name), lambda s: self._on_sample(0, s)),
            session.declare_subscriber(topology_key(swarm_name), lambda s: self._on_sample(1, s)),
        ]

    # Runs on a Zenoh thread: copy, stamp, enqueue, wake; nothing that can block.
    def _on_sample(self, kind: int, sample: Any) -> None:
        self._q.put((kind, sample.payload.to_bytes(), self.clock()))
        if self.loop is not None:
            try:
                self.loop.call_soon_threadsafe(self.arrived.set)
            except RuntimeError:  # the loop has closed; the queue still holds the sample
                pass

    def _send(self, data: bytes) -> None:
        assert self._pub is not None
        self._pub.put(data)

    def _drain(self) -> None:
        while True:
            try:
                kind, data, arrival = self._q.get_nowait()
            except queue.Empty:
                return
            if kind == 0:
                self.inbox.offer(data, arrival)
            else:
                try:
                    m = decode_topology(data, self.swarm)
                except DecodeError:
                    self.topology_drops += 1
                    continue
                if self._topology is None or m.seq > self._topology.seq or m.t_s > self._topology.t_s:
                    self._topology = m

    def publish_topology(self, topology: Topology) -> None:
        """Put the adjacency in use on ``swarmgcs/<swarm>/topology`` (the ground station or the leader)."""
        if self._topo_pub is None:
            self._topo_pub = self._session.declare_publisher(topology_key(self.swarm_name), express=False)
        m = TopologyMessage(
            topology.seq,
            topology.t_s,
            topology.lambda2,
            self.ids,
            topology.adjacency,
            topology.relayed,
        )
        self._topo_pub.put(encode_topology(self.swarm, m))

    def latest_topology(self) -> TopologyMessage | None:
        """The newest topology heard on the bus (including this session's own)."""
        self._drain()
        return self._topology

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self._subs = []
        for p in (self._pub, self._topo_pub):
            if p is not None:
                p.undeclare()
        self._pub = self._topo_pub = None
