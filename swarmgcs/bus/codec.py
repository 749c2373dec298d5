"""Versioned binary encoding of the bus messages (issue 6 part 1): vehicle state and topology.

Sans-IO: bytes in, frozen messages out, and back. All fields little-endian, no padding.

Header, 8 bytes, in every message::

    offset size type  field
    0      2    bytes magic b"SG"
    2      1    u8    version (1)
    3      1    u8    kind: 1 = vehicle state, 2 = topology
    4      4    u32   swarm id: CRC-32 of the swarm name in UTF-8 (:func:`swarm_id`)

Vehicle state (kind 1), 71 bytes in all, key ``swarmgcs/<swarm>/uav/<id>/state``::

    8      2    u16   vehicle id (MAVLink system id, 1–65535)
    10     1    u8    flags: bit 0 = leader; other bits zero in version 1
    11     4    u32   sequence number, +1 per publish by this vehicle (wraps never in practice:
                      2.7 years at 50 Hz)
    15     8    f64   mission time of the state, s
    23     12   3×f32 position p, mission frame, m
    35     12   3×f32 velocity v, m/s
    47     12   3×f32 emergency repulsion R_i of §2.4.2 (zeros allowed)
    59     12   3×f32 rotational field T_i of §2.4.3 (zeros allowed)

float32 keeps 8 µm at 100 m and 1 µm/s at 10 m/s, far below GNSS/telemetry noise.

Topology (kind 2), key ``swarmgcs/<swarm>/topology``, ``N`` vehicles, ``B = ceil(N²/8)``::

    8      4    u32   sequence number
    12     8    f64   mission time the topology was evaluated, s
    20     8    f64   algebraic connectivity λ₂ of the graph in use (second-smallest Laplacian
                      eigenvalue)
    28     2    u16   N
    30     2N   N×u16 vehicle ids, the row/column order of the matrices
    30+2N  B    bits  adjacency a_ij, row-major, numpy.packbits order (MSB first)
    30+2N+B B   bits  relayed: a_ij was added to keep the graph connected (range alone splits it)

Command (kind 3), 23 bytes, key ``swarmgcs/<swarm>/command`` (the monitor to the agents)::

    8      4    u32   sequence number, +1 per command sent by this sender
    12     8    f64   the sender's time, s (informational: a monitor has no vehicle clock)
    20     1    u8    command: 1 = safe stop (every addressed agent runs its shutdown: the
                      autopilot's stop, then land)
    21     2    u16   target vehicle id, 0 = every vehicle

Decoding raises :class:`DecodeError` with a ``reason`` the receiver counts by:
``malformed`` (length, magic, kind, flags, non-finite numbers), ``unknown_version``,
``foreign_swarm``.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from swarmgcs.errors import BusError

MAGIC = b"SG"
VERSION = 1
KIND_STATE = 1
KIND_TOPOLOGY = 2
KIND_COMMAND = 3
COMMAND_SAFE_STOP = 1

_HEADER = struct.Struct("<2sBBI")
STATE_STRUCT = struct.Struct("<2sBBIHBId12f")  #: public: the publisher packs states into its own buffer
_TOPO_FIXED = struct.Struct("<2sBBIIddH")
_COMMAND = struct.Struct("<2sBBIIdBH")
STATE_SIZE = STATE_STRUCT.size  #: 71 bytes
FLAG_LEADER = 0x01

Vec3 = tuple[float, float, float]
Reason = Literal["malformed", "unknown_version", "foreign_swarm"]


def swarm_id(name: str) -> int:
    """The 32-bit swarm id carried in every header: CRC-32 of the UTF-8 name."""
    return zlib.crc32(name.encode("utf-8")) & 0xFFFFFFFF


class DecodeError(ValueError):
    """Bytes that are not a valid message for this swarm; ``reason`` says which kind of drop."""

    def __init__(self, reason: Reason, message: str) -> None:
        super().__init__(message)
        self.reason: Reason = reason


def _vec3(x: object) -> Vec3:
    if type(x) is tuple and len(x) == 3 and all(type(c) is float for c in x):
        return x  # the decoder's fast path
    a = np.asarray(x, float).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class VehicleState:
    """One vehicle's broadcast state (§2.3.8 consensus, §2.4.2 cooperative avoidance).

    Vectors are mission frame, SI units; ``r``/``t`` are the avoidance vectors R_i, T_i that the
    neighbours' cooperative term ``C_i`` uses (m/s², zeros when avoidance is off).
    """

    vehicle_id: int
    seq: int
    t_s: float
    p_m: Vec3
    v_mps: Vec3
    r_mps2: Vec3 = (0.0, 0.0, 0.0)
    t_mps2: Vec3 = (0.0, 0.0, 0.0)
    leader: bool = False

    def __post_init__(self) -> None:
        for name in ("p_m", "v_mps", "r_mps2", "t_mps2"):
            object.__setattr__(self, name, _vec3(getattr(self, name)))
        if not 0 < self.vehicle_id <= 0xFFFF:
            raise BusError(f"vehicle_id: must be 1..65535, got {self.vehicle_id}")
        if not 0 <= self.seq <= 0xFFFFFFFF:
            raise BusError(f"seq: must fit in 32 bits, got {self.seq}")


@dataclass(frozen=True)
class TopologyMessage:
    """The adjacency in use (§2.3.8, Table 1 topology change), in the order of ``ids``."""

    seq: int
    t_s: float
    lambda2: float
    ids: tuple[int, ...]
    adjacency: NDArray[np.bool_] = field(compare=False)
    relayed: NDArray[np.bool_] = field(compare=False)

    def __post_init__(self) -> None:
        n = len(self.ids)
        for name in ("adjacency", "relayed"):
            a = np.asarray(getattr(self, name), bool)
            if a.shape != (n, n):
                raise BusError(f"{name}: must be ({n}, {n}), got {a.shape}")
            a = a.copy()
            a.flags.writeable = False
            object.__setattr__(self, name, a)


def encode_state(swarm: int, s: VehicleState) -> bytes:
    """The 71-byte kind-1 message for ``s`` in swarm ``swarm`` (see the module docstring)."""
    return STATE_STRUCT.pack(
        MAGIC,
        VERSION,
        KIND_STATE,
        swarm,
        s.vehicle_id,
        FLAG_LEADER if s.leader else 0,
        s.seq,
        s.t_s,
        *s.p_m,
        *s.v_mps,
        *s.r_mps2,
        *s.t_mps2,
    )


def _check_header(data: bytes, swarm: int, kind: int) -> None:
    if len(data) < _HEADER.size:
        raise DecodeError("malformed", f"{len(data)} bytes is shorter than the header")
    magic, version, k, sid = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DecodeError("malformed", f"bad magic {magic!r}")
    if version != VERSION:
        raise DecodeError("unknown_version", f"version {version}, this build reads {VERSION}")
    if sid != swarm:
        raise DecodeError("foreign_swarm", f"swarm id {sid:#010x}, expected {swarm:#010x}")
    if k != kind:
        raise DecodeError("malformed", f"kind {k}, expected {kind}")


def decode_state(data: bytes, swarm: int) -> VehicleState:
    """Parse a kind-1 message; raise :class:`DecodeError` for anything this swarm must drop."""
    _check_header(data, swarm, KIND_STATE)
    if len(data) != STATE_SIZE:
        raise DecodeError("malformed", f"state is {STATE_SIZE} bytes, got {len(data)}")
    _, _, _, _, vid, flags, seq, t_s, *f = STATE_STRUCT.unpack(data)
    if flags & ~FLAG_LEADER:
        raise DecodeError("malformed", f"unknown flag bits {flags:#04x}")
    if vid == 0 or not math.isfinite(t_s) or not all(math.isfinite(x) for x in f):
        raise DecodeError("malformed", "vehicle id 0 or a non-finite number")
    p, v, r, t = (tuple(f[k : k + 3]) for k in (0, 3, 6, 9))
    return VehicleState(vid, seq, t_s, p, v, r, t, bool(flags & FLAG_LEADER))


def peek_state(data: bytes, swarm: int) -> VehicleState | None:
    """:func:`decode_state`, or None when the bytes would be dropped (the channel model's look)."""
    try:
        return decode_state(data, swarm)
    except DecodeError:
        return None


def encode_topology(swarm: int, m: TopologyMessage) -> bytes:
    """The kind-2 message for ``m`` (see the module docstring)."""
    n = len(m.ids)
    if n > 0xFFFF or any(not 0 < i <= 0xFFFF for i in m.ids):
        raise BusError("topology: ids must be 1..65535 and at most 65535 of them")
    head = _TOPO_FIXED.pack(MAGIC, VERSION, KIND_TOPOLOGY, swarm, m.seq, m.t_s, m.lambda2, n)
    ids = struct.pack(f"<{n}H", *m.ids)
    return head + ids + np.packbits(m.adjacency.ravel()).tobytes() + np.packbits(m.relayed.ravel()).tobytes()


def decode_topology(data: bytes, swarm: int) -> TopologyMessage:
    """Parse a kind-2 message; raise :class:`DecodeError` for anything this swarm must drop."""
    _check_header(data, swarm, KIND_TOPOLOGY)
    if len(data) < _TOPO_FIXED.size:
        raise DecodeError("malformed", "topology shorter than its fixed part")
    _, _, _, _, seq, t_s, lam, n = _TOPO_FIXED.unpack_from(data)
    nb = (n * n + 7) // 8
    if len(data) != _TOPO_FIXED.size + 2 * n + 2 * nb:
        raise DecodeError("malformed", f"topology of {n} vehicles cannot be {len(data)} bytes")
    if not (math.isfinite(t_s) and math.isfinite(lam)):
        raise DecodeError("malformed", "non-finite time or λ₂")
    off = _TOPO_FIXED.size
    ids = struct.unpack_from(f"<{n}H", data, off)
    off += 2 * n
    raw = np.frombuffer(data, np.uint8, 2 * nb, off)
    adj = np.unpackbits(raw[:nb], count=n * n).astype(bool).reshape(n, n)
    rel = np.unpackbits(raw[nb:], count=n * n).astype(bool).reshape(n, n)
    return TopologyMessage(seq, t_s, lam, tuple(ids), adj, rel)


_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")


def check_swarm_name(name: str) -> str:
    """``name`` if it can be one Zenoh key chunk (letters, digits, ``-``, ``_``), else :class:`BusError`."""
    if not name or not set(name) <= _NAME_CHARS:
        raise BusError(f"swarm name {name!r}: use letters, digits, '-' and '_' only")
    return name


def state_key(swarm_name: str, vehicle_id: int) -> str:
    """``swarmgcs/<swarm>/uav/<id>/state``."""
    check_swarm_name(swarm_name)
    return f"swarmgcs/{swarm_name}/uav/{vehicle_id}/state"


def state_key_all(swarm_name: str) -> str:
    """The subscription key for every vehicle's state: ``swarmgcs/<swarm>/uav/*/state``."""
    check_swarm_name(swarm_name)
    return f"swarmgcs/{swarm_name}/uav/*/state"


def topology_key(swarm_name: str) -> str:
    """``swarmgcs/<swarm>/topology``."""
    check_swarm_name(swarm_name)
    return f"swarmgcs/{swarm_name}/topology"


@dataclass(frozen=True)
class Command:
    """A command on ``swarmgcs/<swarm>/command``: ``command`` (:data:`COMMAND_SAFE_STOP`) for
    vehicle ``target`` (0: every vehicle)."""

    seq: int
    t_s: float
    command: int
    target: int = 0

    def addresses(self, vehicle_id: int) -> bool:
        return self.target in (0, vehicle_id)


def encode_command(swarm: int, c: Command) -> bytes:
    """The 23-byte kind-3 message for ``c``."""
    return _COMMAND.pack(MAGIC, VERSION, KIND_COMMAND, swarm, c.seq, c.t_s, c.command, c.target)


def decode_command(data: bytes, swarm: int) -> Command:
    """Parse a kind-3 message; raise :class:`DecodeError` for anything this swarm must drop
    (an unknown command number is malformed: an agent never guesses what was meant)."""
    _check_header(data, swarm, KIND_COMMAND)
    if len(data) != _COMMAND.size:
        raise DecodeError("malformed", f"a command is {_COMMAND.size} bytes, not {len(data)}")
    _, _, _, _, seq, t_s, command, target = _COMMAND.unpack(data)
    if command != COMMAND_SAFE_STOP or not math.isfinite(t_s):
        raise DecodeError("malformed", f"unknown command {command}")
    return Command(seq, t_s, command, target)


def command_key(swarm_name: str) -> str:
    """``swarmgcs/<swarm>/command``."""
    check_swarm_name(swarm_name)
    return f"swarmgcs/{swarm_name}/command"
