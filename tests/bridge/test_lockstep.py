"""The lock-step time protocol (issue 14 part 4): the server's state machine alone (lines, byte
counts and wall time in; lines and whether to step out), then the bridge serving it on a socket."""

from __future__ import annotations

import json
import socket
import time

import pytest

from sitl_bridge.bridge import Bridge
from sitl_bridge.config import BridgeConfig
from sitl_bridge.lockstep import BYTES_WAIT_WALL_S, LockstepServer, Mode, ProtocolError, encode

from .helpers import free_port_plan

STEP = 0.01


def _lines(out: list[tuple[int, bytes]], cid: int | None = None) -> list[dict]:
    return [json.loads(line) for c, line in out if cid is None or c == cid]


def _hello(server: LockstepServer, links, now: float = 0.0) -> tuple[int, list[dict]]:
    cid = server.connect()
    return cid, _lines(server.receive(cid, encode({"op": "hello", "links": links}), now))


def _run_to(server: LockstepServer, cid: int, t: float, sent: list[int], now: float) -> list[dict]:
    return _lines(server.receive(cid, encode({"op": "run_to", "t_s": t, "sent": sent}), now))


def _advance(server: LockstepServer, now: float, wall: float = 0.0, limit: int = 1000) -> tuple[float, list[dict]]:
    """Step as the bridge does while the server allows; returns the new time and the reports."""
    reports: list[dict] = []
    for _ in range(limit):
        if not server.may_step(now, wall):
            break
        now = round(now + STEP, 9)
        reports += _lines(server.stepped(now))
    return now, reports


def test_time_holds_until_hello_then_steps_only_as_far_as_granted():
    server = LockstepServer(STEP, count=2)
    assert server.mode is Mode.HOLD and not server.may_step(0.0, 0.0)
    cid, out = _hello(server, [[0, 0], [1, 0]])
    assert out == [{"op": "ready", "step_s": STEP, "count": 2, "now_s": 0.0}]
    assert not server.may_step(0.0, 0.0)  # ready, but nothing granted yet
    assert _run_to(server, cid, 0.02, [0, 0], 0.0) == []
    server.bytes_out(0, 0, 100)
    server.bytes_out(1, 1, 50)  # a link the client does not fly: not counted for it
    now, reports = _advance(server, 0.0)
    assert now == pytest.approx(0.02)  # two physics steps, not one more
    assert reports == [{"op": "at", "t_s": 0.02, "sent": [100, 0]}]
    assert _advance(server, now) == (now, [])  # and no further without a grant


def test_the_report_counts_what_went_out_on_each_of_the_clients_links():
    server = LockstepServer(STEP, count=2)
    cid, _ = _hello(server, [[1, 0], [0, 0]])
    _run_to(server, cid, 0.01, [0, 0], 0.0)
    assert server.may_step(0.0, 0.0)
    server.bytes_out(0, 0, 30)
    server.bytes_out(1, 0, 5)
    server.bytes_out(1, 1, 999)
    assert _lines(server.stepped(0.01)) == [{"op": "at", "t_s": 0.01, "sent": [5, 30]}]  # hello's order
    _run_to(server, cid, 0.02, [0, 0], 0.01)
    server.bytes_out(0, 0, 10)
    assert _lines(server.stepped(0.02)) == [{"op": "at", "t_s": 0.02, "sent": [5, 40]}]  # cumulative


def test_a_grant_already_reached_is_reported_at_once():
    server = LockstepServer(STEP, count=1)
    cid, _ = _hello(server, [[0, 0]], now=0.5)
    assert _run_to(server, cid, 0.5, [0], 0.5) == [{"op": "at", "t_s": 0.5, "sent": [0]}]


def test_no_step_until_every_byte_the_client_counted_has_arrived():
    server = LockstepServer(STEP, count=2)
    cid, _ = _hello(server, [[0, 0], [1, 0]])
    _run_to(server, cid, 0.02, [60, 40], 0.0)
    server.bytes_in(0, 0, 60)
    assert not server.may_step(0.0, 0.0)  # vehicle 2's 40 bytes are still on their way
    server.bytes_in(1, 0, 39)
    assert not server.may_step(0.0, 0.1)
    server.bytes_in(1, 0, 1)
    assert server.may_step(0.0, 0.2)


def test_counted_bytes_that_never_come_are_written_off_after_the_wall_timeout():
    server = LockstepServer(STEP, count=1)
    cid, _ = _hello(server, [[0, 0]])
    _run_to(server, cid, 0.01, [100], 0.0)
    server.bytes_in(0, 0, 60)  # a 40-byte datagram was lost in the kernel
    assert not server.may_step(0.0, 10.0)
    assert server.wall_deadline() == pytest.approx(10.0 + BYTES_WAIT_WALL_S)
    assert not server.may_step(0.0, 10.0 + BYTES_WAIT_WALL_S - 0.01)
    assert server.may_step(0.0, 10.0 + BYTES_WAIT_WALL_S)
    assert server.bytes_written_off == 40
    _run_to(server, cid, 0.02, [150], 0.01)
    server.bytes_in(0, 0, 50)
    assert server.may_step(0.01, 13.0)  # 110 arrived + 40 written off: no new wait


def test_several_clients_each_grant_for_their_own_vehicles_and_time_goes_to_the_minimum():
    server = LockstepServer(STEP, count=2, expected_clients=2)
    a, out_a = _hello(server, [[0, 0]])
    assert out_a == [] and server.mode is Mode.HOLD  # holds until both said hello
    assert not server.may_step(0.0, 0.0)
    b = server.connect()
    out = _lines(server.receive(b, encode({"op": "hello", "links": [[1, 0]]}), 0.0), None)
    assert server.mode is Mode.LOCKSTEP
    assert [m["op"] for m in out] == ["ready", "ready"]  # both at once, when time can move
    assert _run_to(server, a, 0.05, [0], 0.0) == []
    _run_to(server, b, 0.03, [0], 0.0)
    server.bytes_out(0, 0, 11)
    server.bytes_out(1, 0, 22)
    now, reports = _advance(server, 0.0)
    assert now == pytest.approx(0.03) and reports == [{"op": "at", "t_s": 0.03, "sent": [22]}]
    _run_to(server, b, 0.06, [0], now)
    now, reports = _advance(server, now)
    assert now == pytest.approx(0.05) and reports == [{"op": "at", "t_s": 0.05, "sent": [11]}]


def test_when_every_client_has_gone_time_runs_free_and_a_new_client_takes_it_back():
    server = LockstepServer(STEP, count=1)
    cid, _ = _hello(server, [[0, 0]])
    _run_to(server, cid, 0.01, [0], 0.0)
    server.disconnect(cid)
    assert server.mode is Mode.FREE and server.may_step(0.0, 0.0)
    cid2, out = _hello(server, [[0, 0]], now=3.0)
    assert out[0]["now_s"] == 3.0 and server.mode is Mode.LOCKSTEP
    assert not server.may_step(3.0, 0.0)


def test_a_connection_that_never_said_hello_neither_holds_nor_frees_time():
    server = LockstepServer(STEP, count=1)
    probe = server.connect()
    server.disconnect(probe)
    assert server.mode is Mode.HOLD
    cid, _ = _hello(server, [[0, 0]])
    idle = server.connect()  # connected, silent
    _run_to(server, cid, 0.01, [0], 0.0)
    assert server.may_step(0.0, 0.0)
    server.disconnect(idle)
    assert server.mode is Mode.LOCKSTEP


def test_a_stream_link_must_be_connected_before_its_client_is_ready():
    server = LockstepServer(STEP, count=2)
    server.stream_links({(0, 0), (1, 0)})
    server.link_connected(0, 0, 0.0)
    cid, out = _hello(server, [[0, 0], [1, 0]])
    assert out == [] and not server.may_step(0.0, 0.0)
    assert _lines(server.link_connected(1, 0, 0.0)) == [{"op": "ready", "step_s": STEP, "count": 2, "now_s": 0.0}]


@pytest.mark.parametrize(
    ("first", "line", "why"),
    [
        (None, b"{not json\n", "not a JSON line"),
        (None, encode({"op": "fly"}), "unknown op"),
        (None, encode({"op": "hello", "links": [[5, 0]]}), "bad link"),
        (None, encode({"op": "hello", "links": [[0, 0], [0, 0]]}), "listed twice"),
        (None, encode({"op": "run_to", "t_s": 1.0, "sent": [0]}), "before ready"),
        ("hello", encode({"op": "run_to", "t_s": 1.0, "sent": [0, 0]}), "1 byte counts"),
        ("hello", encode({"op": "run_to", "t_s": float("nan"), "sent": [0]}), "finite"),
        ("hello", encode({"op": "hello", "links": [[0, 0]]}), "twice"),
    ],
)
def test_protocol_errors_are_refused(first, line, why):
    server = LockstepServer(STEP, count=1)
    cid = server.connect()
    if first:
        server.receive(cid, encode({"op": "hello", "links": [[0, 0]]}), 0.0)
    with pytest.raises(ProtocolError, match=why):
        server.receive(cid, line, 0.0)


def test_a_grant_may_not_go_back_in_time():
    server = LockstepServer(STEP, count=1)
    cid, _ = _hello(server, [[0, 0]])
    _run_to(server, cid, 0.5, [0], 0.0)
    with pytest.raises(ProtocolError, match="before the previous grant"):
        _run_to(server, cid, 0.4, [0], 0.0)


def test_lines_may_arrive_split_and_joined():
    server = LockstepServer(STEP, count=1)
    cid = server.connect()
    data = encode({"op": "hello", "links": [[0, 0]]}) + encode({"op": "run_to", "t_s": 0.0, "sent": [0]})
    assert server.receive(cid, data[:7], 0.0) == []
    assert [m["op"] for m in _lines(server.receive(cid, data[7:], 0.0))] == ["ready", "at"]


# --------------------------------------------------------------------------- the bridge on a socket


class _TimeClient:
    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.file = self.sock.makefile("rb")

    def send(self, msg: dict) -> None:
        self.sock.sendall(encode(msg))

    def read(self) -> dict:
        return json.loads(self.file.readline())

    def close(self) -> None:
        self.file.close()
        self.sock.close()


@pytest.mark.network
def test_the_bridge_advances_only_when_granted_and_counts_its_telemetry():
    cfg = BridgeConfig(count=2, personality="px4", speedup=1.0, ports=free_port_plan(), lockstep=True)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # where vehicle 1's offboard link sends
    listener.bind(("127.0.0.1", cfg.ports.px4(0)[0][1]))
    listener.settimeout(10)
    with Bridge(cfg) as bridge:
        client = _TimeClient(cfg.ports.lockstep_port())
        try:
            client.send({"op": "hello", "links": [[0, 0]]})
            assert client.read() == {"op": "ready", "step_s": STEP, "count": 2, "now_s": 0.0}
            assert bridge.now_s == 0.0
            client.send({"op": "run_to", "t_s": 1.0, "sent": [0]})
            at = client.read()
            assert at["t_s"] == 1.0 and bridge.sim.steps == 100  # exactly the grant, whole steps
            got = 0
            while got < at["sent"][0]:
                got += len(listener.recv(65536))
            assert got == at["sent"][0] > 0  # every byte reported arrived, none more
            assert bridge.sim.steps == 100  # no grant, no time: the wall does not move it
        finally:
            client.close()
        deadline = time.monotonic() + 10
        while bridge.sim.steps <= 100 and time.monotonic() < deadline:  # the client left: free run
            time.sleep(0.01)
        assert bridge.lockstep is not None and bridge.lockstep.mode is Mode.FREE and bridge.sim.steps > 100
    listener.close()
