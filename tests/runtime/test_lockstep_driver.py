"""The ground station's lock-step driver (issue 14 part 4): the byte tap alone, then the driver
against a time server of the test's own on a loopback socket, including its wall-clock safety
nets (timeouts shortened)."""

from __future__ import annotations

import asyncio
import json
from types import SimpleNamespace
from typing import Any

import pytest

from swarmgcs.runtime import lockstep
from swarmgcs.runtime.lockstep import ByteTap, LockstepDriver


def test_the_tap_holds_bytes_until_a_report_covers_them_and_splits_a_stream_at_the_count():
    got: list[bytes] = []
    tap = ByteTap(got.append, datagram=False, on_arrival=lambda: None)
    tap(b"before")  # pass-through until counting begins (the hello)
    tap.start_counting()
    tap(b"abcdef")
    tap(b"ghij")
    assert got == [b"before"] and tap.missing(12) == 2
    tap.release(8)
    assert got == [b"before", b"abcdef", b"gh"]
    tap.release(10)
    assert got[-1] == b"ij" and tap.missing(10) == 0


def test_the_tap_delivers_whole_datagrams_and_writes_off_what_never_came():
    got: list[bytes] = []
    tap = ByteTap(got.append, datagram=True, on_arrival=lambda: None)
    tap.start_counting()
    tap(b"12345")
    assert tap.write_off(8) == 3  # a 3-byte datagram was lost
    tap.release(8)
    assert got == [b"12345"]
    tap(b"67")
    assert tap.missing(10) == 0
    tap.release(10)
    assert got == [b"12345", b"67"]


class _Transport:
    def __init__(self) -> None:
        self.stats = SimpleNamespace(bytes_out=0)
        self.connected = True
        self.endpoint = SimpleNamespace(kind="udpin")


def _session(events: list) -> Any:
    fed: list[tuple[int, bytes]] = []
    return SimpleNamespace(
        links=[SimpleNamespace(url="udpin:127.0.0.1:1")],
        transports=[_Transport()],
        feed=lambda i, data: fed.append((i, data)),
        fed=fed,
        recorder=SimpleNamespace(event=lambda kind, t_s, **kw: events.append((kind, t_s, kw))),
        check=None,
        runner=SimpleNamespace(outcome=None, error=None),
    )


async def _server(handler) -> tuple[asyncio.Server, int]:
    server = await asyncio.start_server(handler, "127.0.0.1", 0)
    return server, server.sockets[0].getsockname()[1]


@pytest.mark.network
def test_the_driver_grants_a_period_feeds_the_counted_bytes_at_the_granted_time_and_sends_its_counts():
    async def main() -> None:
        seen: list[dict] = []
        session = _session([])

        async def handler(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            while line := await reader.readline():
                msg = json.loads(line)
                seen.append(msg)
                if msg["op"] == "hello":
                    writer.write(b'{"op":"ready","step_s":0.01,"count":1,"now_s":0.0}\n')
                elif msg["op"] == "run_to":
                    tap(b"xyz")  # the emulator's telemetry, "arriving" before its report
                    writer.write(json.dumps({"op": "at", "t_s": msg["t_s"], "sent": [3 * len(seen[1:])]}).encode())
                    writer.write(b"\n")

        server, port = await _server(handler)
        driver = LockstepDriver(await asyncio.open_connection("127.0.0.1", port), [(0, 0)], 0.02, float("inf"))
        tap = driver.receiver(session, 0)
        await driver.start(session)
        session.transports[0].stats.bytes_out = 40  # the setpoints the session sent meanwhile
        await driver.advance(session)
        assert driver.clock.now_s() == 0.02 and session.fed == [(0, b"xyz")]
        await driver.advance(session)
        assert driver.clock.now_s() == pytest.approx(0.04) and len(session.fed) == 2
        assert seen[0] == {"op": "hello", "links": [[0, 0]]}
        assert seen[1] == {"op": "run_to", "t_s": 0.02, "sent": [40]}
        server.close()

    asyncio.run(main())


@pytest.mark.network
def test_missing_bytes_are_written_off_and_a_silent_emulator_lets_the_flight_run_free(monkeypatch):
    monkeypatch.setattr(lockstep, "BYTES_WAIT_WALL_S", 0.05)
    monkeypatch.setattr(lockstep, "AT_WAIT_WALL_S", 0.1)

    async def main() -> None:
        events: list = []
        session = _session(events)
        grants = 0

        async def handler(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            nonlocal grants
            while line := await reader.readline():
                msg = json.loads(line)
                if msg["op"] == "hello":
                    writer.write(b'{"op":"ready","step_s":0.01,"count":1,"now_s":0.0}\n')
                elif msg["op"] == "run_to":
                    grants += 1
                    if grants == 1:  # reports 10 bytes that never come; then goes silent
                        writer.write(json.dumps({"op": "at", "t_s": msg["t_s"], "sent": [10]}).encode() + b"\n")

        server, port = await _server(handler)
        driver = LockstepDriver(await asyncio.open_connection("127.0.0.1", port), [(0, 0)], 0.02, 10.0)
        driver.receiver(session, 0)
        await driver.start(session)
        await driver.advance(session)
        assert [e[0] for e in events] == ["lockstep_bytes_lost"] and events[0][2]["bytes"] == {0: 10}
        assert driver.clock.now_s() == 0.02
        await driver.advance(session)  # no report: the time link is closed, time runs on the wall
        assert [e[0] for e in events] == ["lockstep_bytes_lost", "lockstep_lost"]
        assert driver.clock.free
        t = driver.clock.now_s()
        await asyncio.sleep(0.05)
        assert driver.clock.now_s() > t
        server.close()

    asyncio.run(main())
