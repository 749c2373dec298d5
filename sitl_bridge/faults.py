"""Faults on a byte channel: loss, added latency and outage windows, outside protocol logic.

A :class:`FaultyPipe` sits between the transport and the autopilot on one direction of one
link. It is sans-IO too: ``push(data, now_s)`` offers a datagram (or TCP chunk), ``due(now_s)``
returns what may pass by then. The autopilot never knows faults exist (design rule: faults are
wrappers around the byte channel, not branches in logic).
"""

from __future__ import annotations

import heapq
import random

from .config import FaultConfig, LinkFault

#: Largest datagram the PX4 endpoints send (bytes). Reason: PX4 fills UDP packets up to its
#: buffer; under the 1500-byte Ethernet MTU avoids fragmentation on any interface.
MAX_DATAGRAM_BYTES = 1400

#: Directions, as :class:`LinkFaults` keys them: client → vehicle, vehicle → client.
UP, DOWN = 0, 1


def datagrams(packets: list[bytes], limit: int = MAX_DATAGRAM_BYTES) -> list[bytes]:
    """Join whole MAVLink packets into datagrams of at most ``limit`` bytes (one step's output
    of one link goes out this way, so a lost datagram loses all it carried)."""
    out: list[bytes] = []
    cur = bytearray()
    for pkt in packets:
        if cur and len(cur) + len(pkt) > limit:
            out.append(bytes(cur))
            cur = bytearray()
        cur += pkt
    if cur:
        out.append(bytes(cur))
    return out


class FaultyPipe:
    """One direction of one link. Loss is seeded; latency keeps order (FIFO by due time)."""

    def __init__(self, fault: LinkFault, seed: int) -> None:
        self.fault = fault
        self._rng = random.Random(seed)
        self._queue: list[tuple[float, int, bytes]] = []
        self._seq = 0
        self.dropped = 0
        self.passed = 0

    def in_outage(self, now_s: float) -> bool:
        return any(a <= now_s < b for a, b in self.fault.outages_s)

    def push(self, data: bytes, now_s: float) -> list[bytes]:
        """Offer ``data`` at sim time ``now_s``; returns what passes immediately (no latency)."""
        if self.in_outage(now_s) or (self.fault.loss > 0.0 and self._rng.random() < self.fault.loss):
            self.dropped += 1
            return []
        if self.fault.latency_s <= 0.0:
            self.passed += 1
            return [data]
        self._seq += 1
        heapq.heappush(self._queue, (now_s + self.fault.latency_s, self._seq, data))
        return []

    def due(self, now_s: float) -> list[bytes]:
        """Datagrams whose latency has elapsed by ``now_s`` (dropped if it is now an outage)."""
        out: list[bytes] = []
        while self._queue and self._queue[0][0] <= now_s + 1e-12:
            _, _, data = heapq.heappop(self._queue)
            if self.in_outage(now_s):
                self.dropped += 1
                continue
            self.passed += 1
            out.append(data)
        return out

    @property
    def pending(self) -> int:
        return len(self._queue)


class LinkFaults:
    """Every faulty direction of every link of a swarm, from one :class:`FaultConfig`.

    Sans-IO: the asyncio bridge and the in-memory harness (``tests/gcs/harness.py``) both route
    bytes through it, so a fault config drops the same datagrams wherever it flies (the seeds
    depend only on the config's seed, the vehicle, the link and the direction). Links and
    directions without a fault have no pipe and pass untouched.
    """

    def __init__(self, faults: FaultConfig, count: int, links: tuple[int, ...] = (0, 1)) -> None:
        self.pipes: dict[tuple[int, int, int], FaultyPipe] = {}
        for i in range(count):
            for link in links:
                for d, name in ((UP, "up"), (DOWN, "down")):
                    fault = faults.link_fault(i + 1, link, name)
                    if not fault.is_clean:
                        seed = faults.seed * 100003 + i * 4 + link * 2 + d
                        self.pipes[(i, link, d)] = FaultyPipe(fault, seed)

    def __bool__(self) -> bool:
        return bool(self.pipes)

    def up(self, index: int, link: int, data: bytes, now_s: float) -> list[bytes]:
        """What of ``data`` (client → vehicle ``index``) passes at once."""
        pipe = self.pipes.get((index, link, UP))
        return [data] if pipe is None else pipe.push(data, now_s)

    def down(self, out: list[tuple[int, int, bytes]], now_s: float) -> list[tuple[int, int, bytes]]:
        """A step's outgoing packets ``(vehicle, link, bytes)`` as datagrams per link
        (:func:`datagrams`), minus what the faults drop or delay."""
        grouped: dict[tuple[int, int], list[bytes]] = {}
        for index, link, data in out:
            grouped.setdefault((index, link), []).append(data)
        passed: list[tuple[int, int, bytes]] = []
        for (index, link), packets in grouped.items():
            pipe = self.pipes.get((index, link, DOWN))
            for dgram in datagrams(packets):
                passed.extend((index, link, d) for d in ([dgram] if pipe is None else pipe.push(dgram, now_s)))
        return passed

    def due(self, now_s: float) -> list[tuple[int, int, int, bytes]]:
        """Delayed datagrams due by ``now_s``: ``(vehicle, link, direction, bytes)``."""
        out: list[tuple[int, int, int, bytes]] = []
        for (index, link, d), pipe in self.pipes.items():
            if pipe.pending:
                out.extend((index, link, d, data) for data in pipe.due(now_s))
        return out

    @property
    def dropped(self) -> int:
        return sum(p.dropped for p in self.pipes.values())

    @property
    def passed(self) -> int:
        return sum(p.passed for p in self.pipes.values())
