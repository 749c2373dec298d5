"""Transports move bytes intact and in order, reply to the right peer, and reconnect.

These run in real time on loopback and tolerate scheduler stalls by waiting for events, never
for a time: every check waits (``eventually``, up to 3 s) for the arrival, connection or count
it is about, and a claim that something did *not* happen is proven by a later marker that did
(``test_udpin_replies_to_the_latest_peer_only``); the backoff test checks lower bounds on the
gaps between attempts, which a stall can only lengthen.
"""

from __future__ import annotations

import asyncio
import os
import socket

import pytest

from swarmgcs.errors import SwarmgcsError
from swarmgcs.runtime.transport import (
    Endpoint,
    ReconnectPolicy,
    TransportError,
    open_transport,
    parse_url,
)

from .helpers import Sink, eventually, free_tcp_port, run

FAST = ReconnectPolicy(initial_s=0.02, max_s=0.1, connect_timeout_s=1.0)


# ------------------------------------------------------------------------------ URL parsing


@pytest.mark.parametrize(
    "url,expected",
    [
        ("udpin:127.0.0.1:14550", Endpoint("udpin", host="127.0.0.1", port=14550)),
        ("udpin:127.0.0.1:0", Endpoint("udpin", host="127.0.0.1", port=0)),
        ("udpout:127.0.0.1:14555", Endpoint("udpout", host="127.0.0.1", port=14555)),
        ("tcp:localhost:5760", Endpoint("tcp", host="localhost", port=5760)),
        ("tcpin:127.0.0.1:5762", Endpoint("tcpin", host="127.0.0.1", port=5762)),
        ("tcp:[::1]:5760", Endpoint("tcp", host="::1", port=5760)),
        ("  udpout:127.0.0.1:9  ", Endpoint("udpout", host="127.0.0.1", port=9)),
        ("serial:/dev/ttyUSB0:57600", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
        ("/dev/ttyACM0:115200", Endpoint("serial", device="/dev/ttyACM0", baud=115200)),
        ("/dev/ttyACM0,921600", Endpoint("serial", device="/dev/ttyACM0", baud=921600)),
        (
            "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0:57600",
            Endpoint(
                "serial",
                device="/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0",
                baud=57600,
            ),
        ),
        (
            "serial:/dev/serial/by-id/usb-Holybro_Pixhawk-if00:57600",
            Endpoint("serial", device="/dev/serial/by-id/usb-Holybro_Pixhawk-if00", baud=57600),
        ),
    ],
)
def test_parse_url_accepted_forms(url, expected):
    assert parse_url(url) == expected


@pytest.mark.parametrize(
    "url,needle",
    [
        ("", "empty"),
        ("   ", "empty"),
        ("localhost", "no scheme"),
        ("udp:127.0.0.1:14550", "say udpin: to listen or udpout: to send"),
        ("http:127.0.0.1:80", "unknown scheme 'http'"),
        ("ttyUSB0:57600", "unknown scheme 'ttyUSB0'"),
        ("tcp://127.0.0.1:5760", "no '//'"),
        ("udp://:14540", "unknown scheme 'udp'"),
        ("tcp:127.0.0.1", "port missing"),
        ("tcp:127.0.0.1:", "port missing"),
        ("tcp:127.0.0.1:fifty", "port 'fifty' is not a number"),
        ("tcp:127.0.0.1:-1", "port '-1' is not a number"),
        ("udpin:127.0.0.1:65536", "port 65536 is out of range"),
        ("udpout:127.0.0.1:0", "udpout needs the remote's port, not 0"),
        ("tcp:127.0.0.1:0", "tcp needs the remote's port, not 0"),
        ("tcp::5760", "host missing"),
        ("tcp:127.0.0.1:5760:1", "contains ':'"),
        ("tcp:::1:5760", "contains ':'"),
        ("tcp:[not-v6]:5760", "is not an IPv6 address"),
        ("tcp:[::1]", "port missing"),
        ("tcp:[::1]5760", "expected ':' after ']'"),
        ("tcp:[::1:5760", "'[' without ']'"),
        ("tcp:[::1]:", "port missing"),
        ("tcp:127.0.0.1:５７６０", "is not a number"),
        ("tcp:my host:5760", "whitespace"),
        ("serial:/dev/ttyUSB0", "baud rate missing"),
        ("/dev/ttyUSB0", "baud rate missing"),
        ("serial::57600", "serial device missing"),
        ("serial:", "serial device missing"),
        ("/dev/ttyUSB0:fast", "baud rate 'fast' is not a number"),
        ("/dev/ttyUSB0:12345", "baud rate 12345 is not a standard rate"),
    ],
)
def test_parse_url_errors_are_one_line_naming_url_and_forms(url, needle):
    with pytest.raises(TransportError) as info:
        parse_url(url)
    message = str(info.value)
    assert isinstance(info.value, SwarmgcsError)
    assert needle in message
    assert repr(url) in message
    assert "accepted forms: udpin:HOST:PORT" in message and "DEVICE:BAUD" in message
    assert "\n" not in message


def test_open_transport_rejects_a_bad_url_before_opening_anything():
    async def go():
        await open_transport("udp:127.0.0.1:9", Sink())

    with pytest.raises(TransportError, match="unknown scheme"):
        asyncio.run(go())


# -------------------------------------------------------------------------------------- UDP


@pytest.mark.network
@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
@run
async def test_udpin_udpout_pair_both_ways_whole_datagrams_in_order(host):
    server_in, client_in = Sink(), Sink()
    server = await open_transport(f"udpin:{host}:0", server_in)
    bound, port = server.local_address
    assert bound == "127.0.0.1" and port > 0
    client = await open_transport(f"udpout:{host}:{port}", client_in)
    try:
        assert client.local_address[0] == "127.0.0.1"  # loopback, not 0.0.0.0
        assert client.peer == ("127.0.0.1", port)
        assert not server.connected  # no peer heard yet: replies are dropped and counted
        server.send(b"early")
        assert server.stats.dropped == 1 and server.stats.bytes_dropped == 5
        up = [bytes([i]) * (1 + i * 7) for i in range(40)]
        for d in up:
            client.send(d)
        await eventually(lambda: len(server_in.chunks) == len(up), what="uplink datagrams")
        assert server_in.chunks == up  # whole, intact, in order
        assert server.connected and server.peer == client.local_address
        down = [os.urandom(200 + i) for i in range(20)]
        for d in down:
            server.send(d)
        await eventually(lambda: len(client_in.chunks) == len(down), what="downlink datagrams")
        assert client_in.chunks == down
        s, c = server.stats, client.stats
        assert (s.datagrams_in, s.bytes_in) == (len(up), sum(map(len, up)))
        assert (s.datagrams_out, s.bytes_out) == (len(down), sum(map(len, down)))
        assert (c.datagrams_in, c.datagrams_out) == (len(down), len(up))
        assert s.connections == 1
    finally:
        await client.close()
        await server.close()
    client.send(b"after close")
    assert client.stats.dropped == 1 and not client.connected


@pytest.mark.network
@run
async def test_udpin_replies_to_the_latest_peer_only():
    """Replies go to the peer heard last, and to no other.

    "No other" is proven with a marker, not a pause: after the replies to one peer, the other
    peer speaks, the server replies to it, and that reply must be the first thing it got since
    its own last reply (loopback UDP keeps the order of one socket's datagrams to another).
    """
    server = await open_transport("udpin:127.0.0.1:0", Sink())
    port = server.local_address[1]
    a_in, b_in = Sink(), Sink()
    a = await open_transport(f"udpout:127.0.0.1:{port}", a_in)
    b = await open_transport(f"udpout:127.0.0.1:{port}", b_in)
    try:
        a.send(b"hello from a")
        await eventually(lambda: server.peer == a.local_address, what="peer a")
        server.send(b"to a")
        await eventually(lambda: a_in.chunks == [b"to a"], what="a's reply")
        b.send(b"hello from b")
        await eventually(lambda: server.peer == b.local_address, what="switch to peer b")
        for i in range(5):
            server.send(b"to b %d" % i)
        await eventually(lambda: len(b_in.chunks) == 5, what="b's replies")
        assert b_in.chunks == [b"to b %d" % i for i in range(5)]
        assert server.stats.connections == 2
        a.send(b"a again")  # a speaks again: replies follow it back
        await eventually(lambda: server.peer == a.local_address, what="switch back to a")
        server.send(b"to a again")
        await eventually(lambda: a_in.chunks[-1:] == [b"to a again"], what="a's second reply")
        # "to a again" is a marker: it left the server's socket after the five replies to b, and
        # loopback UDP between two sockets keeps order, so any of those fanned out to a would
        # have reached a before it.
        assert a_in.chunks == [b"to a", b"to a again"]
        b.send(b"b again")  # and the same marker the other way round
        await eventually(lambda: server.peer == b.local_address, what="switch back to b")
        server.send(b"to b again")
        await eventually(lambda: b_in.chunks[-1:] == [b"to b again"], what="b's second reply")
        assert b_in.chunks == [b"to b %d" % i for i in range(5)] + [b"to b again"]
        assert a_in.chunks == [b"to a", b"to a again"]
        assert server.stats.connections == 4  # a, b, a, b
    finally:
        for t in (a, b, server):
            await t.close()


@pytest.mark.network
@run
async def test_udpin_bind_failure_is_a_transport_error():
    first = await open_transport("udpin:127.0.0.1:0", Sink())
    try:
        with pytest.raises(TransportError, match="cannot open udpin:127.0.0.1:"):
            await open_transport(f"udpin:127.0.0.1:{first.local_address[1]}", Sink())
    finally:
        await first.close()


@pytest.mark.network
@run
async def test_an_exception_in_on_bytes_is_reported_and_the_link_survives():
    loop = asyncio.get_running_loop()
    reported = []
    loop.set_exception_handler(lambda _loop, ctx: reported.append(ctx["exception"]))
    got = []

    def fussy(data: bytes) -> None:
        if data == b"bad":
            raise ValueError("parser bug")
        got.append(data)

    server = await open_transport("udpin:127.0.0.1:0", fussy)
    client = await open_transport(f"udpout:127.0.0.1:{server.local_address[1]}", Sink())
    try:
        for d in (b"one", b"bad", b"two"):
            client.send(d)
        await eventually(lambda: got == [b"one", b"two"], what="datagrams around the bad one")
        assert [str(e) for e in reported] == ["parser bug"]
        assert server.stats.errors == 1
    finally:
        await client.close()
        await server.close()


# -------------------------------------------------------------------------------------- TCP


async def _echo_server(port: int, accepted: list):
    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        accepted.append(writer)
        while data := await reader.read(65536):
            writer.write(data)
        writer.close()

    return await asyncio.start_server(handle, "127.0.0.1", port)


@pytest.mark.network
@run
async def test_tcp_client_connects_once_the_server_appears_and_reconnects_after_drops():
    port = free_tcp_port()
    echo = Sink()
    client = await open_transport(f"tcp:127.0.0.1:{port}", echo, reconnect=FAST)
    try:
        # Nobody listens yet (SITL not started): refused, retried with backoff, sends dropped.
        await eventually(lambda: client.stats.connect_failures >= 2, what="refused attempts")
        assert not client.connected
        client.send(b"lost")
        assert client.stats.dropped == 1
        accepted: list = []
        server = await _echo_server(port, accepted)
        await eventually(lambda: client.connected, what="first connect")
        assert client.peer == ("127.0.0.1", port) and client.local_address[0] == "127.0.0.1"
        payload = os.urandom(100_000)
        for i in range(0, len(payload), 1000):
            client.send(payload[i : i + 1000])
        await eventually(lambda: len(echo.data) == len(payload), what="echo of 100 kB")
        assert echo.data == payload  # intact and in order across chunking
        assert client.stats.connections == 1

        # The server drops the connection (SITL restart): the client reconnects by itself.
        accepted[-1].close()
        await eventually(lambda: client.stats.connections == 2 and client.connected, what="reconnect")
        client.send(b"after reconnect")
        await eventually(lambda: echo.data.endswith(b"after reconnect"), what="echo after reconnect")

        # The server goes away entirely, then comes back on the same port.
        server.close()
        for w in accepted:
            w.close()
        await server.wait_closed()
        await eventually(lambda: not client.connected, what="disconnect")
        failures = client.stats.connect_failures
        await eventually(lambda: client.stats.connect_failures > failures, what="retrying")
        server = await _echo_server(port, accepted)
        await eventually(lambda: client.stats.connections == 3 and client.connected, what="third connect")
        client.send(b"back again")
        await eventually(lambda: echo.data.endswith(b"back again"), what="echo after restart")
        server.close()
        for w in accepted:
            w.close()
    finally:
        await client.close()
    assert not client.connected


@pytest.mark.network
@run
async def test_tcpin_accepts_one_client_at_a_time_the_newest_wins():
    got = Sink()
    server = await open_transport("tcpin:127.0.0.1:0", got)
    port = server.local_address[1]
    try:
        server.send(b"nobody")
        assert server.stats.dropped == 1 and not server.connected
        r1, w1 = await asyncio.open_connection("127.0.0.1", port)
        await eventually(lambda: server.connected, what="accept")
        assert server.peer == w1.get_extra_info("sockname")
        w1.write(b"from one")
        await eventually(lambda: got.data == b"from one", what="client 1 bytes")
        server.send(b"to one")
        assert await r1.readexactly(6) == b"to one"

        r2, w2 = await asyncio.open_connection("127.0.0.1", port)
        await eventually(lambda: server.stats.connections == 2, what="second accept")
        assert await asyncio.wait_for(r1.read(), 2.0) == b""  # the old client was closed
        server.send(b"to two")
        assert await r2.readexactly(6) == b"to two"
        w2.write(b" from two")
        await eventually(lambda: got.data == b"from one from two", what="client 2 bytes")

        w2.close()
        await eventually(lambda: not server.connected, what="client 2 gone")
        w1.close()
    finally:
        await server.close()


# ----------------------------------------------------------------------------------- serial


def _read_available(fd: int) -> bytes:
    try:
        return os.read(fd, 65536)
    except (BlockingIOError, OSError):
        return b""


@pytest.mark.parametrize("form", ["serial:{path}:57600", "{path}:115200"])
@run
async def test_serial_round_trip_over_a_pty(form):
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.set_blocking(master, False)
    got = Sink()
    t = await open_transport(form.format(path=path), got)
    os.close(slave)  # the transport opened the device by its path
    try:
        assert t.connected and t.stats.connections == 1
        # Raw mode: bytes that a cooked tty would eat or translate pass untouched.
        up = bytes(range(256)) * 8 + b"\x03\x04\r\n\x11\x13\xfd\xfe"
        os.write(master, up)
        await eventually(lambda: got.data == up, what="bytes from the autopilot side")
        down = os.urandom(20_000)  # more than the pty holds at once: exercises the writer path
        for i in range(0, len(down), 500):
            t.send(down[i : i + 500])
        received = bytearray()

        def drained() -> bool:
            received.extend(_read_available(master))
            return len(received) >= len(down)

        await eventually(drained, what="bytes to the autopilot side")
        assert bytes(received) == down
        assert t.stats.bytes_out == len(down) and t.stats.dropped == 0
        os.close(master)  # the other side goes away (USB radio unplugged)
        await eventually(lambda: not t.connected, what="device loss detected")
        t.send(b"x")
        assert t.stats.dropped == 1
    finally:
        await t.close()


@run
async def test_serial_missing_device_is_a_clear_transport_error(tmp_path):
    with pytest.raises(TransportError, match=r"cannot open serial device .*nope.*No such file"):
        await open_transport(f"serial:{tmp_path}/nope:57600", Sink())


@run
async def test_serial_device_that_is_not_a_tty_is_a_clear_transport_error(tmp_path):
    f = tmp_path / "plain"
    f.write_bytes(b"")
    with pytest.raises(TransportError, match="cannot open serial device .*not a serial device"):
        await open_transport(f"{f}:57600", Sink())


@pytest.mark.network
@run
async def test_tcp_server_that_accepts_and_drops_at_once_is_retried_with_backoff():
    """A connection dropped at once counts as a failure: the client backs off, not hammers.

    Stall-tolerant: instead of counting accepts in a fixed 0.5 s wall window (a stalled loop
    made fewer), it waits for 6 accepts and checks each gap between them is at least the
    backoff step (0.02, 0.04, 0.08, then 0.1 s). A stall only lengthens gaps, so the lower
    bound, which is the claim ("not thousands"), holds on any load.
    """
    port = free_tcp_port()
    accepts = []

    async def slam(reader, writer):
        accepts.append(asyncio.get_running_loop().time())
        writer.close()

    server = await asyncio.start_server(slam, "127.0.0.1", port)
    client = await open_transport(f"tcp:127.0.0.1:{port}", Sink(), reconnect=FAST)
    try:
        await eventually(lambda: len(accepts) >= 6, what="6 accepts")
    finally:
        await client.close()
        # a connect the client made just before closing may still be in the server's backlog
        await eventually(lambda: len(accepts) >= client.stats.connections, what="last accept")
        server.close()
        await server.wait_closed()
    gaps = [b - a for a, b in zip(accepts, accepts[1:], strict=False)]
    steps = [FAST.delay_s(k) for k in range(1, len(accepts))]
    # 2 ms: the event loop's clock granularity (a sleep may end up to one tick early)
    assert all(g >= s - 0.002 for g, s in zip(gaps, steps, strict=True)), (gaps, steps)
    assert client.stats.connections == len(accepts)


@pytest.mark.network
@run
async def test_udpout_to_a_closed_port_counts_the_icmp_error_and_keeps_going():
    port = free_tcp_port(socket.SOCK_DGRAM)
    t = await open_transport(f"udpout:127.0.0.1:{port}", Sink())
    try:
        for _ in range(3):
            t.send(b"anyone?")
            await asyncio.sleep(0.01)  # deliberate pacing of the sender: one datagram per 10 ms
        await eventually(lambda: t.stats.errors >= 1, what="ICMP port unreachable")
        assert t.connected and t.stats.datagrams_out == 3
    finally:
        await t.close()


@pytest.mark.network
@run
async def test_tcp_drops_instead_of_queueing_when_the_peer_does_not_read():
    stalled = asyncio.Event()

    async def never_read(reader, writer):
        await stalled.wait()
        writer.close()

    server = await asyncio.start_server(never_read, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    client = await open_transport(f"tcp:127.0.0.1:{port}", Sink(), reconnect=FAST)
    try:
        await eventually(lambda: client.connected, what="connect")
        chunk = b"\x55" * 10_000
        for _ in range(2_000):  # 20 MB without yielding: more than kernel buffers hold
            client.send(chunk)
        s = client.stats
        assert s.dropped > 0 and s.bytes_out + s.bytes_dropped == 2_000 * len(chunk)
        assert client.connected  # a slow peer is not a dead one
    finally:
        stalled.set()
        await client.close()
        server.close()
        await server.wait_closed()


@run
async def test_serial_drops_instead_of_queueing_when_the_device_does_not_read():
    master, slave = os.openpty()
    t = await open_transport(f"{os.ttyname(slave)}:57600", Sink())
    try:
        for _ in range(100):  # 1 MB into a pty nobody reads
            t.send(b"\xaa" * 10_000)
        s = t.stats
        assert s.dropped > 0 and s.bytes_out + s.bytes_dropped == 1_000_000
        assert s.bytes_out <= 64 * 1024 + 10_000 + 65_536  # our bounded buffer + the pty's own
    finally:
        await t.close()
        os.close(master)
        os.close(slave)


@run
async def test_serial_device_that_comes_back_is_reopened(tmp_path):
    """A USB radio unplugged and plugged back: the same path leads to the device again."""
    link = tmp_path / "ttyRADIO"
    master1, slave1 = os.openpty()
    link.symlink_to(os.ttyname(slave1))
    got = Sink()
    t = await open_transport(f"serial:{link}:57600", got, reconnect=FAST)
    os.close(slave1)
    try:
        os.write(master1, b"before")
        await eventually(lambda: got.data == b"before", what="bytes before unplug")
        os.close(master1)  # unplugged
        await eventually(lambda: not t.connected, what="loss detected")
        link.unlink()
        await eventually(lambda: t.stats.connect_failures >= 1, what="reopen attempts")
        master2, slave2 = os.openpty()  # plugged back in
        link.symlink_to(os.ttyname(slave2))
        await eventually(lambda: t.connected, what="reopened")
        assert t.stats.connections == 2
        os.write(master2, b" after")
        await eventually(lambda: got.data == b"before after", what="bytes after replug")
        t.send(b"hello again")
        os.set_blocking(master2, False)
        received = bytearray()

        def drained() -> bool:
            received.extend(_read_available(master2))
            return bytes(received) == b"hello again"

        await eventually(drained, what="bytes to the replugged device")
        os.close(master2)
        os.close(slave2)
    finally:
        await t.close()
