"""Many vehicles on one MAVLink link, and forwarding to other ground stations (issue 15), sans-IO.

A mesh radio, ``mavlink-router`` or MAVProxy delivers several autopilots on one byte stream.
:class:`LinkRouter` stands between the ground station's transports ("ports", one per ``--connect``
URL) and its per-vehicle :class:`~swarmgcs.mavlink.link.VehicleLink`: it parses a shared port's
bytes (MAVLink 1 and 2 framing, pymavlink's parser) and hands every frame to the link of the
vehicle whose system id is in its header. A vehicle is bound to the port its autopilot's first HEARTBEAT came
in on; its outgoing bytes go out there (before that, on every port it may be heard on, so a
router that waits to hear a ground station first hears one). Messages from systems that are not
in the mission (another ground station's 255, a vehicle flown by someone else) are counted and
ignored, never an error.

A :class:`LinkPlan` says which vehicle may be heard on which port: a port of its own (one URL
per vehicle, the vehicle bound to whatever autopilot answers there, as before issue 15), or by
system id on one port or on any.

:class:`Forwarder` is MAVProxy's ``--out``: every message received from the vehicles goes to
each forward target, and what the targets send back is dropped, or with ``commands`` routed to
the vehicles by its ``target_system``.

Nothing here opens a socket or reads a clock: ports are indices, bytes go in and come out.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from swarmgcs.mavlink.codec import Codec, MAVLinkMessage, mavlink

#: Largest chunk forwarded at once (bytes). Reason: under the 1500-byte Ethernet MTU, so a
#: forward to another host is never fragmented (a TCP or serial read can hold 4 kB of frames).
FORWARD_CHUNK_BYTES = 1400


def is_autopilot_heartbeat(msg: MAVLinkMessage) -> bool:
    """A HEARTBEAT from an autopilot (component 1, not a ground station): what binds a link."""
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
        and msg.type != mavlink.MAV_TYPE_GCS
    )


@dataclass(frozen=True)
class LinkPlan:
    """Which vehicle (mission order) may be heard on which port (``urls`` order).

    ``ports[v]``: the port vehicle ``v`` is on, or None: any port that hears its system id.
    ``sysids[v]``: the system id it is matched by, or None: the first autopilot heard on its port
    (the port must then be its alone). Vehicles that may meet on a port need distinct system ids.

    Raises:
        ValueError: a plan that could hand one vehicle's messages to another (the message names
        the vehicles), or a port nobody is heard on.
    """

    urls: tuple[str, ...]
    ports: tuple[int | None, ...]
    sysids: tuple[int | None, ...]

    def __post_init__(self) -> None:
        n = len(self.ports)
        if len(self.sysids) != n or n == 0:
            raise ValueError(f"{n} ports for {len(self.sysids)} system ids")
        for v, p in enumerate(self.ports):
            if p is not None and not 0 <= p < len(self.urls):
                raise ValueError(f"vehicle {v}: port {p} of {len(self.urls)}")
        for v, s in enumerate(self.sysids):
            port = self.ports[v]
            if s is None and (port is None or len(self.candidates(port)) > 1):
                raise ValueError(f"vehicle {v}: no system id, on a port others may be heard on")
        for p in range(len(self.urls)):
            here = [self.sysids[v] for v in self.candidates(p)]
            if not here:
                raise ValueError(f"{self.urls[p]}: no vehicle is heard on it")
            twice = sorted({s for s in here if s is not None and here.count(s) > 1})
            if twice:
                raise ValueError(f"{self.urls[p]}: system id {twice[0]} for two vehicles")

    @classmethod
    def one_per_vehicle(cls, urls: Sequence[str], sysids: Sequence[int | None] | None = None) -> LinkPlan:
        """One port per vehicle, in mission order (each bound to the autopilot that answers, or
        where ``sysids[v]`` is given, to that system only)."""
        return cls(tuple(urls), tuple(range(len(urls))), tuple(sysids or (None,) * len(urls)))

    @classmethod
    def shared(cls, urls: Sequence[str], sysids: Sequence[int]) -> LinkPlan:
        """Every vehicle on whichever of ``urls`` hears its system id."""
        return cls(tuple(urls), (None,) * len(sysids), tuple(sysids))

    def candidates(self, port: int) -> list[int]:
        """The vehicles that may be heard on ``port``."""
        return [v for v, p in enumerate(self.ports) if p is None or p == port]

    def name(self, v: int) -> str:
        """How errors name vehicle ``v``'s link: its URL, and its system id where it is matched by one."""
        p, s = self.ports[v], self.sysids[v]
        where = self.urls[p] if p is not None else " or ".join(self.urls)
        return where if s is None else f"{where} sysid {s}"


class LinkRouter:
    """Which vehicle's link gets the bytes of a port, and which ports a vehicle's bytes go to (see
    the module docstring). ``bound[v]``: the port vehicle ``v`` was heard on, None until then.

    A port one vehicle has to itself (:meth:`whole`) is not parsed here: its bytes go to that
    vehicle's link as they came. A shared port's bytes are parsed here for their header system
    ids (:meth:`receive`), and each vehicle's frames then go to its link as received, to be
    decoded there again: the link's own parser holds its signing state (issue 15 part 1: the
    signature check, the replay window, the counters), so a shared link checks signatures exactly
    as a link of its own does. The price is a second parse of every frame on a shared port.
    """

    def __init__(self, plan: LinkPlan) -> None:
        self.plan = plan
        self._decoders = [Codec() for _ in plan.urls]
        self.bound: list[int | None] = [p if s is None else None for p, s in zip(plan.ports, plan.sysids, strict=True)]
        #: per port: the one vehicle that takes everything heard there (a port of its own), else None
        self._whole: list[int | None] = []
        #: per port: system id -> vehicle
        self._by_sysid: list[dict[int, int]] = []
        for p in range(len(plan.urls)):
            here = plan.candidates(p)
            whole = here[0] if len(here) == 1 and plan.sysids[here[0]] is None else None
            self._whole.append(whole)
            self._by_sysid.append({s: v for v in here if (s := plan.sysids[v]) is not None})
        self.heard: list[set[int]] = [set() for _ in plan.urls]  #: system ids heard, per port
        self.ignored: Counter[int] = Counter()  #: messages from systems not in the plan, by system id
        #: messages of a vehicle heard on another port than the one it was bound to (a second radio)
        self.elsewhere = 0

    @property
    def bad_frames(self) -> int:
        """Corrupt frames the shared ports' parsers dropped."""
        return sum(d.bad_frames for d in self._decoders)

    def whole(self, port: int) -> int | None:
        """The vehicle that takes every byte of ``port`` (a port of its own), None for a shared port."""
        return self._whole[port]

    def note(self, port: int, msgs: Sequence[MAVLinkMessage]) -> None:
        """What the vehicle of a port of its own decoded (for :meth:`missing` and :meth:`port_of_sysid`)."""
        heard = self.heard[port]
        for msg in msgs:
            heard.add(msg.get_srcSystem())

    def receive(self, port: int, data: bytes, datagram: bool = False) -> list[tuple[int | None, MAVLinkMessage]]:
        """Bytes from shared ``port`` as ``(vehicle, message)`` in arrival order: the vehicle whose
        link should decode ``message.get_msgbuf()`` (one bound here, or an unbound one's autopilot
        HEARTBEAT: :meth:`bind` it once its link took it), None: ignored."""
        msgs = self._decoders[port].decode(data, datagram)
        table, bound, heard = self._by_sysid[port], self.bound, self.heard[port]
        out: list[tuple[int | None, MAVLinkMessage]] = []
        for msg in msgs:
            sysid = msg.get_srcSystem()
            heard.add(sysid)
            v = table.get(sysid)
            if v is None:
                self.ignored[sysid] += 1
            elif bound[v] == port or (bound[v] is None and is_autopilot_heartbeat(msg)):
                out.append((v, msg))
                continue
            elif bound[v] is not None:
                self.elsewhere += 1
            out.append((None, msg))
        return out

    def bind(self, v: int, port: int) -> None:
        """Vehicle ``v``'s link took its autopilot's HEARTBEAT from ``port``: its bytes go there now."""
        if self.bound[v] is None:
            self.bound[v] = port

    def ports_of(self, v: int) -> tuple[int, ...]:
        """Where vehicle ``v``'s bytes go: its port once bound, else every port it may be heard on."""
        p = self.bound[v]
        if p is not None:
            return (p,)
        fixed = self.plan.ports[v]
        return (fixed,) if fixed is not None else tuple(range(len(self.plan.urls)))

    def port_of_sysid(self, sysid: int) -> int | None:
        """The port the vehicle with system id ``sysid`` was heard on, None if none was."""
        for p, table in enumerate(self._by_sysid):
            v = table.get(sysid)
            if v is not None and self.bound[v] == p:
                return p
        for p, whole in enumerate(self._whole):  # a port of its own: whatever system answers there
            if whole is not None and sysid in self.heard[p]:
                return p
        return None

    def missing(self, vehicles: Sequence[int]) -> str:
        """One line naming ``vehicles`` (never heard): by URL on a port of their own, by system id
        on a shared one, with the system ids each port they may be on did hear."""
        plan = self.plan
        names = [plan.name(v) if plan.sysids[v] is None else f"sysid {plan.sysids[v]}" for v in vehicles]
        ports = sorted({p for v in vehicles if plan.sysids[v] is not None for p in self.ports_of(v)})
        heard = "; ".join(
            f"{plan.urls[p]} heard {', '.join(map(str, sorted(self.heard[p]))) or 'nothing'}" for p in ports
        )
        return ", ".join(names) + (f" ({heard})" if heard else "")


class Forwarder:
    """MAVProxy's ``--out``: the vehicles' traffic to ``count`` forward targets, and theirs back.

    :meth:`outgoing` joins messages received from the vehicles into the bytes every target gets.
    :meth:`incoming` takes a target's bytes: dropped (counted in :attr:`dropped`) unless
    ``commands``; then each message with a ``target_system`` goes to the port of that vehicle
    (0: to every port), and a message without one (a ground station's HEARTBEAT) or for a system
    nobody heard is dropped. Forwarded bytes are passed on as received, never re-encoded.
    """

    def __init__(self, router: LinkRouter, count: int, commands: bool = False) -> None:
        self.router = router
        self.commands = commands
        self._decoders = [Codec() for _ in range(count)]
        self.dropped = 0  #: messages from the targets not passed to any vehicle
        self.passed = 0  #: messages from the targets passed to a vehicle port

    @staticmethod
    def outgoing(msgs: Sequence[MAVLinkMessage]) -> list[bytes]:
        """The bytes of ``msgs`` (as received) for every forward target: whole frames joined into
        chunks of at most :data:`FORWARD_CHUNK_BYTES` (one datagram each on UDP)."""
        out: list[bytes] = []
        cur = bytearray()
        for m in msgs:
            frame = m.get_msgbuf()
            if cur and len(cur) + len(frame) > FORWARD_CHUNK_BYTES:
                out.append(bytes(cur))
                cur = bytearray()
            cur += frame
        if cur:
            out.append(bytes(cur))
        return out

    def incoming(self, target: int, data: bytes, datagram: bool = False) -> list[tuple[int, bytes]]:
        """Bytes from forward target ``target``: ``(port, bytes)`` to send to the vehicles."""
        msgs = self._decoders[target].decode(data, datagram)
        if not self.commands:
            self.dropped += len(msgs)
            return []
        out: list[tuple[int, bytes]] = []
        everywhere = tuple(range(len(self.router.plan.urls)))
        for msg in msgs:
            sysid = getattr(msg, "target_system", None) if "target_system" in msg.get_fieldnames() else None
            ports: tuple[int, ...] = ()
            if sysid == 0:
                ports = everywhere
            elif sysid is not None:
                p = self.router.port_of_sysid(sysid)
                ports = () if p is None else (p,)
            if not ports:
                self.dropped += 1
                continue
            self.passed += 1
            data_out = bytes(msg.get_msgbuf())
            out.extend((p, data_out) for p in ports)
        return out
