"""The receiving side's bookkeeping (issue 6 part 1): latest sample per neighbour, and drops.

Sans-IO: :meth:`StateReceiver.ingest` takes bytes and the mission time they arrived at, and
returns what became of them; :meth:`StateReceiver.table` gives the neighbour table as arrays.
Every drop is counted by reason:

- ``malformed``, ``unknown_version``, ``foreign_swarm``: the bytes do not decode for this swarm
  (see :mod:`swarmgcs.bus.codec`);
- ``own``: this vehicle's own sample echoed back (a subscriber on ``uav/*`` sees its own);
- ``stale``: older than ``stale_s`` when it arrives (``arrival − t_sample > stale_s``);
- ``duplicate``: the same sequence number as the one held;
- ``out_of_order``: a lower sequence number than the one held — unless the held sample is
  itself stale, in which case the sender restarted (its count begins again) and it is taken.

Ages are ``now − t_sample`` on the shared mission clock, so they include the link delay.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from swarmgcs.bus.codec import DecodeError, VehicleState, decode_state

Array = NDArray[np.float64]


class Verdict(Enum):
    ACCEPTED = "accepted"
    MALFORMED = "malformed"
    UNKNOWN_VERSION = "unknown_version"
    FOREIGN_SWARM = "foreign_swarm"
    OWN = "own"
    STALE = "stale"
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"


@dataclass(frozen=True)
class DropCounts:
    """How many samples a receiver took and dropped, by reason."""

    accepted: int = 0
    malformed: int = 0
    unknown_version: int = 0
    foreign_swarm: int = 0
    own: int = 0
    stale: int = 0
    duplicate: int = 0
    out_of_order: int = 0

    @property
    def dropped(self) -> int:
        return sum(getattr(self, f.name) for f in fields(self)) - self.accepted


@dataclass(frozen=True)
class NeighbourTable:
    """What one vehicle holds about the others, in the order of ``ids`` (the mission's order).

    ``p_m``, ``v_mps``, ``r_mps2``, ``t_mps2``: ``(N, 3)``; ``t_s``, ``age_s``: ``(N,)`` s;
    ``leader``, ``valid``: ``(N,)`` bool; ``seq``: ``(N,)`` int. Rows never heard from, or heard
    from longer than the stale limit ago, and this vehicle's own row are not ``valid``; their
    numbers are NaN (never heard) or the last values (stale), and must not be used.
    """

    ids: tuple[int, ...]
    p_m: Array
    v_mps: Array
    r_mps2: Array
    t_mps2: Array
    t_s: Array
    age_s: Array
    leader: NDArray[np.bool_]
    valid: NDArray[np.bool_]
    seq: NDArray[np.int64]

    def same_as(self, other: NeighbourTable) -> bool:
        """Equal ids, validity and (NaN-aware) numbers: for comparing two bus implementations."""
        return self.ids == other.ids and all(
            np.array_equal(getattr(self, n), getattr(other, n), equal_nan=True)
            for n in ("p_m", "v_mps", "r_mps2", "t_mps2", "t_s", "age_s", "leader", "valid", "seq")
        )


class StateReceiver:
    """Latest :class:`VehicleState` per neighbour for vehicle ``own_id`` of swarm ``swarm``.

    ``stale_s``: a sample older than this (mission time) is dropped on arrival and marked not
    valid in the table. ``own_id`` None keeps every vehicle (an independent observer).
    """

    def __init__(self, swarm: int, own_id: int | None, stale_s: float) -> None:
        self.swarm = swarm
        self.own_id = own_id
        self.stale_s = float(stale_s)
        self._latest: dict[int, VehicleState] = {}
        self._counts: dict[str, int] = {f.name: 0 for f in fields(DropCounts)}

    @property
    def counts(self) -> DropCounts:
        return DropCounts(**self._counts)

    def latest(self) -> dict[int, VehicleState]:
        """A copy of the latest accepted sample of every vehicle heard from."""
        return dict(self._latest)

    def ingest(self, data: bytes, arrival_s: float) -> Verdict:
        """Take one received payload that arrived at mission time ``arrival_s``."""
        try:
            s = decode_state(data, self.swarm)
        except DecodeError as exc:
            return self._count(Verdict(exc.reason))
        return self.ingest_state(s, arrival_s)

    def ingest_state(self, s: VehicleState, arrival_s: float) -> Verdict:
        """As :meth:`ingest`, for an already decoded sample."""
        if s.vehicle_id == self.own_id:
            return self._count(Verdict.OWN)
        if arrival_s - s.t_s > self.stale_s:
            return self._count(Verdict.STALE)
        held = self._latest.get(s.vehicle_id)
        if held is not None:
            if s.seq == held.seq:
                return self._count(Verdict.DUPLICATE)
            if s.seq < held.seq and arrival_s - held.t_s <= self.stale_s:
                return self._count(Verdict.OUT_OF_ORDER)
        self._latest[s.vehicle_id] = s
        return self._count(Verdict.ACCEPTED)

    def _count(self, v: Verdict) -> Verdict:
        self._counts[v.value] += 1
        return v

    def table(self, ids: tuple[int, ...] | list[int], now_s: float) -> NeighbourTable:
        """The neighbour table at mission time ``now_s``, rows in the order of ``ids``."""
        n = len(ids)
        p, v, r, t = (np.full((n, 3), np.nan) for _ in range(4))
        ts = np.full(n, np.nan)
        leader = np.zeros(n, bool)
        seq = np.full(n, -1, np.int64)
        for k, vid in enumerate(ids):
            s = self._latest.get(vid)
            if s is None or vid == self.own_id:
                continue
            p[k], v[k], r[k], t[k] = s.p_m, s.v_mps, s.r_mps2, s.t_mps2
            ts[k], leader[k], seq[k] = s.t_s, s.leader, s.seq
        age = now_s - ts
        valid = np.isfinite(age) & (age <= self.stale_s)
        return NeighbourTable(tuple(ids), p, v, r, t, ts, age, leader, valid, seq)


def stack_tables(tables: list[NeighbourTable]) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Row i from vehicle i's table: ``received_p (N, N, 3)``, ``received_v (N, N, 3)``,
    ``valid (N, N)`` for :func:`swarmgcs.core.consensus.formation_consensus_received`."""
    return (
        np.stack([t.p_m for t in tables]),
        np.stack([t.v_mps for t in tables]),
        np.stack([t.valid for t in tables]),
    )
