"""The versioned binary encoding (swarmgcs.bus.codec) against its documented byte layout."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from swarmgcs.bus.codec import (
    STATE_SIZE,
    DecodeError,
    TopologyMessage,
    VehicleState,
    check_swarm_name,
    decode_state,
    decode_topology,
    encode_state,
    encode_topology,
    state_key,
    swarm_id,
)
from swarmgcs.errors import BusError, SwarmgcsError

SW = swarm_id("tunnel")
S = VehicleState(3, 77, 12.5, (40.25, -1.5, 20.0), (3.0, 0.0, -0.25), (0.5, 0.0, 0.0), (0.0, 0.125, 0.0), True)


def test_swarm_id_is_crc32_of_the_name():
    assert swarm_id("tunnel") == zlib.crc32(b"tunnel")
    assert swarm_id("tunnel") != swarm_id("grid25")


def test_state_is_71_bytes_at_the_documented_offsets():
    data = encode_state(SW, S)
    assert len(data) == STATE_SIZE == 71
    assert data[0:2] == b"SG" and data[2] == 1 and data[3] == 1
    assert struct.unpack_from("<I", data, 4)[0] == SW
    assert struct.unpack_from("<H", data, 8)[0] == 3
    assert data[10] == 0x01  # leader flag
    assert struct.unpack_from("<I", data, 11)[0] == 77
    assert struct.unpack_from("<d", data, 15)[0] == 12.5
    assert struct.unpack_from("<3f", data, 23) == (40.25, -1.5, 20.0)
    assert struct.unpack_from("<3f", data, 35) == (3.0, 0.0, -0.25)
    assert struct.unpack_from("<3f", data, 47) == (0.5, 0.0, 0.0)
    assert struct.unpack_from("<3f", data, 59) == (0.0, 0.125, 0.0)


def test_state_round_trip_within_float32():
    s = VehicleState(200, 2**32 - 1, 1234.000001, (91.123456, 0.1, 19.9), (-11.9, 0.3, 0.0))
    back = decode_state(encode_state(SW, s), SW)
    assert (back.vehicle_id, back.seq, back.t_s, back.leader) == (
        200,
        2**32 - 1,
        1234.000001,
        False,
    )
    np.testing.assert_allclose(back.p_m, s.p_m, atol=1e-5)
    np.testing.assert_allclose(back.v_mps, s.v_mps, atol=1e-6)
    assert back.r_mps2 == (0.0, 0.0, 0.0)
    assert decode_state(encode_state(SW, S), SW) == S  # values exact in float32


def _patch(data: bytes, offset: int, fmt: str, *values) -> bytes:
    b = bytearray(data)
    struct.pack_into(fmt, b, offset, *values)
    return bytes(b)


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda d: d[:-1], "malformed"),
        (lambda d: d + b"\0", "malformed"),
        (lambda d: d[:5], "malformed"),
        (lambda d: b"XX" + d[2:], "malformed"),
        (lambda d: _patch(d, 3, "<B", 2), "malformed"),  # a topology kind on the state key
        (lambda d: _patch(d, 10, "<B", 0x81), "malformed"),  # unknown flag bit
        (lambda d: _patch(d, 8, "<H", 0), "malformed"),  # vehicle id 0
        (lambda d: _patch(d, 15, "<d", float("nan")), "malformed"),
        (lambda d: _patch(d, 27, "<f", float("inf")), "malformed"),
        (lambda d: _patch(d, 2, "<B", 2), "unknown_version"),
        (lambda d: _patch(d, 4, "<I", swarm_id("other")), "foreign_swarm"),
    ],
)
def test_bad_state_bytes_raise_with_a_reason(mutate, reason):
    with pytest.raises(DecodeError) as exc:
        decode_state(mutate(encode_state(SW, S)), SW)
    assert exc.value.reason == reason


def test_unencodable_state_is_a_bus_error():
    with pytest.raises(BusError):
        VehicleState(0, 0, 0.0, (0, 0, 0), (0, 0, 0))
    with pytest.raises(SwarmgcsError):
        VehicleState(1, -1, 0.0, (0, 0, 0), (0, 0, 0))


def test_topology_round_trip_and_layout():
    rng = np.random.default_rng(0)
    ids = (1, 2, 3, 4, 5)
    adj = rng.random((5, 5)) < 0.5
    rel = adj & (rng.random((5, 5)) < 0.3)
    m = TopologyMessage(9, 20.0, 0.381966, ids, adj, rel)
    data = encode_topology(SW, m)
    assert len(data) == 30 + 2 * 5 + 2 * 4  # ceil(25/8) = 4 bytes per matrix
    assert data[3] == 2
    assert struct.unpack_from("<IddH", data, 8) == (9, 20.0, 0.381966, 5)
    assert struct.unpack_from("<5H", data, 30) == ids
    np.testing.assert_array_equal(np.unpackbits(np.frombuffer(data, np.uint8, 4, 40), count=25).reshape(5, 5), adj)
    back = decode_topology(data, SW)
    assert (back.seq, back.t_s, back.lambda2, back.ids) == (9, 20.0, 0.381966, ids)
    np.testing.assert_array_equal(back.adjacency, adj)
    np.testing.assert_array_equal(back.relayed, rel)


def test_bad_topology_bytes():
    m = TopologyMessage(1, 0.0, 1.0, (1, 2), np.array([[0, 1], [1, 0]], bool), np.zeros((2, 2), bool))
    data = encode_topology(SW, m)
    with pytest.raises(DecodeError, match="cannot be"):
        decode_topology(data[:-1], SW)
    with pytest.raises(DecodeError) as exc:
        decode_topology(data, swarm_id("x"))
    assert exc.value.reason == "foreign_swarm"
    with pytest.raises(DecodeError):
        decode_state(data, SW)  # a topology is never a state


def test_keys_and_swarm_names():
    assert state_key("tunnel", 3) == "swarmgcs/tunnel/uav/3/state"
    assert check_swarm_name("grid-25_a") == "grid-25_a"
    for bad in ("", "a/b", "a*", "a b", "ä"):
        with pytest.raises(BusError):
            check_swarm_name(bad)
