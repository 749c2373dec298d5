"""Faults on a byte channel: loss, added latency and outage windows, outside protocol logic.

A :class:`FaultyPipe` sits between the transport and the autopilot on one direction of one
link. It is sans-IO too: ``push(data, now_s)`` offers a datagram (or TCP chunk), ``due(now_s)``
returns what may pass by then. The autopilot never knows faults exist (design rule: faults are
wrappers around the byte channel, not branches in logic).
"""

from __future__ import annotations

import heapq
import random

from .config import LinkFault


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
