"""asyncio endpoints that only move bytes between loopback sockets and the bridge.

PX4 personality: one UDP socket per link and vehicle, bound to its SITL source port and
sending to the SITL destination port; like PX4's ``mavlink`` UDP mode it replies to the peer it
last heard from. ArduPilot personality: one TCP server per link and vehicle (one client at a
time, a new one replaces the old, as SITL's TCP serial ports do). 127.0.0.1 only (rule 3).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from . import faults

LOOPBACK = "127.0.0.1"

#: Largest datagram the PX4 endpoints send (bytes; its reason is in :mod:`sitl_bridge.faults`).
MAX_DATAGRAM_BYTES = faults.MAX_DATAGRAM_BYTES

Receive = Callable[[int, int, bytes], None]  # (vehicle index, link, data)
Connected = Callable[[int, int], None]
Disconnected = Callable[[int, int], None]


def _is_loopback(host: str) -> bool:
    return host.startswith("127.") or host == "::1"


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, endpoint: UdpEndpoint) -> None:
        self.endpoint = endpoint

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        if not _is_loopback(addr[0]):
            return
        self.endpoint.remote = (addr[0], addr[1])
        self.endpoint.on_receive(self.endpoint.index, self.endpoint.link, data)

    def error_received(self, exc: Exception) -> None:
        # Nobody listening on the remote port (ECONNREFUSED): normal until a client starts.
        self.endpoint.send_errors += 1


class UdpEndpoint:
    """One PX4 link: bound to ``127.0.0.1:local``, sending to ``127.0.0.1:remote``."""

    def __init__(self, index: int, link: int, local: int, remote: int, on_receive: Receive) -> None:
        self.index, self.link = index, link
        self.local_port = local
        self.remote = (LOOPBACK, remote)
        self.on_receive = on_receive
        self.transport: asyncio.DatagramTransport | None = None
        self.send_errors = 0

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(
            lambda: _UdpProtocol(self), local_addr=(LOOPBACK, self.local_port)
        )

    def send(self, data: bytes) -> bool:
        """Hand ``data`` to the socket; False if it was not (closed, or the OS refused it)."""
        if self.transport is not None and not self.transport.is_closing():
            try:
                self.transport.sendto(data, self.remote)
                return True
            except OSError:
                self.send_errors += 1
        return False

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class TcpEndpoint:
    """One ArduPilot serial port as a TCP server on ``127.0.0.1:port``."""

    def __init__(
        self,
        index: int,
        link: int,
        port: int,
        on_receive: Receive,
        on_connect: Connected,
        on_disconnect: Disconnected | None = None,
    ) -> None:
        self.index, self.link, self.port = index, link, port
        self.on_receive, self.on_connect, self.on_disconnect = on_receive, on_connect, on_disconnect
        self.server: asyncio.base_events.Server | None = None
        self.writer: asyncio.StreamWriter | None = None
        self._tasks: set[asyncio.Task] = set()

    async def open(self) -> None:
        self.server = await asyncio.start_server(self._client, LOOPBACK, self.port)

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        if peer is None or not _is_loopback(peer[0]):
            writer.close()
            return
        if self.writer is not None:
            self.writer.close()
        self.writer = writer
        self.on_connect(self.index, self.link)
        try:
            while True:
                data = await reader.read(4096)
                if not data:
                    break
                self.on_receive(self.index, self.link, data)
        except (OSError, asyncio.CancelledError):
            pass
        finally:
            if self.writer is writer:
                self.writer = None
                if self.on_disconnect is not None:
                    self.on_disconnect(self.index, self.link)
            writer.close()

    def send(self, data: bytes) -> bool:
        """Hand ``data`` to the connection; False if there is none or it is not reading."""
        w = self.writer
        if w is not None and not w.is_closing():
            # A client that stops reading must not grow our buffer without bound.
            if w.transport.get_write_buffer_size() < 1 << 20:
                w.write(data)
                return True
        return False

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.server is not None:
            self.server.close()
