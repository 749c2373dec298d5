"""MAVLink byte transports opened from MAVProxy-style URLs, for asyncio.

A transport only moves bytes: it hands whatever arrives to ``on_bytes`` and writes what it is
given. It knows nothing of MAVLink framing; the caller's MAVLink parser reassembles messages.
UDP datagrams are delivered whole; TCP and serial deliver chunks as the OS returns them.

Accepted URLs (see :func:`parse_url`)::

    udpin:HOST:PORT     bind HOST:PORT, reply to the peer heard most recently
    udpout:HOST:PORT    send to HOST:PORT from an ephemeral local port, receive its replies
                        (only datagrams from HOST:PORT: the socket is connect()-ed)
    tcp:HOST:PORT       connect; reconnect with backoff when refused or dropped (ArduPilot SITL)
    tcpin:HOST:PORT     listen; one client at a time (a new client replaces the old one)
    serial:DEVICE:BAUD  serial port, e.g. serial:/dev/ttyUSB0:57600
    DEVICE:BAUD         the same, e.g. /dev/ttyACM0:115200 (also DEVICE,BAUD as pymavlink takes)

Serial ports are implemented with the standard library in :mod:`swarmgcs.runtime.serialport`.

Sending never blocks and never raises for a link that is down: MAVLink is lossy by design (every
stream is periodic, every command is retried by the layer above), so a message that cannot go
out now is dropped and counted in :attr:`Transport.stats`, never queued for later.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import ipaddress
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, cast

from swarmgcs.errors import TransportError

__all__ = [
    "ACCEPTED_FORMS",
    "Endpoint",
    "ReconnectPolicy",
    "Transport",
    "TransportError",
    "TransportStats",
    "open_transport",
    "parse_url",
]

Kind = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
OnBytes = Callable[[bytes], None]

ACCEPTED_FORMS = (
    "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
    "serial:DEVICE:BAUD, DEVICE:BAUD (e.g. /dev/ttyACM0:115200)"
)
_NET_KINDS = ("udpin", "udpout", "tcp", "tcpin")
_STANDARD_BAUDS = (
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000,
    921600, 1000000, 1152000, 1500000, 2000000, 2500000, 3000000, 3500000, 4000000,
)  # fmt: skip
#: Bytes a stream transport may hold unsent before it drops new messages: at 57600 baud that is
#: about 11 s of radio time, beyond which queued setpoints are stale and only add latency.
WRITE_BUFFER_LIMIT_BYTES = 64 * 1024
#: A TCP connection that lasted less than this (s) counts as a failure for the backoff, so a
#: server that accepts and drops at once is not hammered in a tight loop.
_STABLE_CONNECTION_S = 1.0


@dataclass(frozen=True)
class Endpoint:
    """Where a link goes: ``host``/``port`` for network kinds, ``device``/``baud`` for serial.

    The fields not used by ``kind`` are ``None``.
    """

    kind: Kind
    host: str | None = None
    port: int | None = None
    device: str | None = None
    baud: int | None = None


@dataclass(frozen=True)
class ReconnectPolicy:
    """Exponential backoff for ``tcp:`` (and reopening a lost serial device).

    The wait after the n-th consecutive failure is ``min(initial_s * factor**(n-1), max_s)``;
    it resets once a connection has stayed up for 1 s. ``connect_timeout_s`` bounds one connect
    attempt (a black-holed host would otherwise take the OS's ~2 min SYN timeout).
    """

    initial_s: float = 0.2
    max_s: float = 5.0
    factor: float = 2.0
    connect_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        if not (0 < self.initial_s <= self.max_s) or self.factor < 1 or self.connect_timeout_s <= 0:
            raise ValueError(f"invalid ReconnectPolicy {self}")

    def delay_s(self, failures: int) -> float:
        """Wait in s after ``failures`` (>= 1) consecutive failed attempts."""
        return float(min(self.initial_s * self.factor ** max(failures - 1, 0), self.max_s))


@dataclass(frozen=True)
class TransportStats:
    """Counters of one transport since it was opened (a snapshot).

    ``datagrams_in``/``datagrams_out`` count UDP datagrams, or for TCP and serial the chunks read
    and the :meth:`Transport.send` calls written. ``dropped``/``bytes_dropped`` count sends that
    were discarded (link down, no peer yet, write buffer full, closed). ``connections`` counts
    links established: TCP connects or accepts, serial opens, udpin peer changes (the first peer
    counts), 1 for udpout. ``connect_failures`` counts failed connect/reopen attempts, and
    ``errors`` socket errors reported by the OS (e.g. ICMP port unreachable) and exceptions
    raised by ``on_bytes`` (reported to the event loop's exception handler, the link stays up).
    """

    bytes_in: int = 0
    bytes_out: int = 0
    datagrams_in: int = 0
    datagrams_out: int = 0
    dropped: int = 0
    bytes_dropped: int = 0
    connections: int = 0
    connect_failures: int = 0
    errors: int = 0


def _bad(url: str, what: str) -> TransportError:
    return TransportError(f"bad MAVLink URL {url!r}: {what}; accepted forms: {ACCEPTED_FORMS}")


def _parse_port(url: str, text: str, kind: str) -> int:
    if not (text.isascii() and text.isdecimal()):
        raise _bad(url, f"port {text!r} is not a number" if text else "port missing")
    port = int(text)
    if port > 65535:
        raise _bad(url, f"port {port} is out of range 1..65535")
    if port == 0 and kind in ("udpout", "tcp"):
        raise _bad(url, f"{kind} needs the remote's port, not 0")
    return port


def _parse_host(url: str, text: str) -> str:
    if text.startswith("//"):
        raise _bad(url, "no '//' after the scheme (write tcp:127.0.0.1:5760, not tcp://...)")
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
        try:
            ipaddress.IPv6Address(text)
        except ValueError:
            raise _bad(url, f"{text!r} in brackets is not an IPv6 address") from None
        return text
    if not text:
        raise _bad(url, "host missing (e.g. 127.0.0.1)")
    if ":" in text:
        raise _bad(url, f"host {text!r} contains ':' (write IPv6 addresses in brackets)")
    if any(c.isspace() for c in text):
        raise _bad(url, f"host {text!r} contains whitespace")
    return text


def _parse_serial(url: str, rest: str) -> Endpoint:
    sep = max(rest.rfind(":"), rest.rfind(","))
    device, baud_text = (rest[:sep], rest[sep + 1 :]) if sep >= 0 else (rest, "")
    if not device:
        raise _bad(url, "serial device missing (e.g. /dev/ttyUSB0)")
    if not baud_text:
        raise _bad(url, "baud rate missing (e.g. /dev/ttyUSB0:57600)")
    if not (baud_text.isascii() and baud_text.isdecimal()):
        raise _bad(url, f"baud rate {baud_text!r} is not a number")
    baud = int(baud_text)
    if baud not in _STANDARD_BAUDS:
        raise _bad(url, f"baud rate {baud} is not a standard rate ({', '.join(map(str, _STANDARD_BAUDS))})")
    return Endpoint("serial", device=device, baud=baud)


def parse_url(url: str) -> Endpoint:
    """Parse a link URL (forms in the module docstring) into an :class:`Endpoint`.

    Port 0 is allowed for ``udpin``/``tcpin`` (the OS picks a free port; see
    :attr:`Transport.local_address`). Host names are resolved when the link opens.

    Raises:
        TransportError: one line naming the URL, what is wrong and the accepted forms.
    """
    text = url.strip()
    if not text:
        raise _bad(url, "empty")
    if text.startswith("/"):
        return _parse_serial(url, text)
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise _bad(url, "no scheme")
    if scheme == "serial":
        return _parse_serial(url, rest)
    if scheme not in _NET_KINDS:
        hint = " (say udpin: to listen or udpout: to send)" if scheme == "udp" else ""
        raise _bad(url, f"unknown scheme {scheme!r}{hint}")
    if rest.startswith("["):  # [IPv6]:PORT
        close = rest.find("]")
        if close < 0:
            raise _bad(url, "'[' without ']' around an IPv6 address")
        host_text, sep, port_text = (
            rest[: close + 1],
            rest[close + 1 : close + 2],
            rest[close + 2 :],
        )
        if sep != ":":
            raise _bad(url, "port missing" if not sep else "expected ':' after ']'")
    else:
        host_text, sep, port_text = rest.rpartition(":")
        if not sep:
            if rest.startswith("//"):
                _parse_host(url, rest)
            raise _bad(url, "port missing")
    kind = cast(Kind, scheme)
    return Endpoint(kind, host=_parse_host(url, host_text), port=_parse_port(url, port_text, kind))


def _loopback_bind(host: str) -> dict[str, Any]:
    """Keyword arguments binding a udpout socket to the loopback interface when the remote is on
    it, so that it does not listen on every interface; none for a remote elsewhere."""
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return {}
    if not ip.is_loopback:
        return {}
    return {"local_addr": ("::1" if ip.version == 6 else "127.0.0.1", 0)}


class Transport(abc.ABC):
    """A MAVLink byte link. Create with :func:`open_transport`; close with :meth:`close`."""

    def __init__(self, endpoint: Endpoint, on_bytes: OnBytes) -> None:
        self.endpoint = endpoint
        self._on_bytes = on_bytes
        self._c: dict[str, int] = dict.fromkeys(TransportStats.__dataclass_fields__, 0)
        self._closed = False

    @property
    @abc.abstractmethod
    def connected(self) -> bool:
        """True while bytes can go out: TCP/serial connected, udpin has heard a peer, udpout
        open (UDP has no connection: whether anyone listens is the MAVLink layer's question)."""

    @property
    def stats(self) -> TransportStats:
        """Snapshot of the counters (see :class:`TransportStats`)."""
        return TransportStats(**self._c)

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Bound (host, port) of a socket transport (useful with port 0); None for serial and
        for ``tcp:`` before its first connection."""
        return None

    @property
    def peer(self) -> tuple[str, int] | None:
        """(host, port) of the other end bytes go to: udpin's latest peer, udpout's remote, the
        current TCP connection's peer; None when there is none yet, and for serial."""
        return None

    def send(self, data: bytes) -> None:
        """Queue ``data`` for sending without blocking.

        If the link is not connected yet (or any more), has no peer to reply to, is closed, or
        its write buffer is full, ``data`` is dropped and counted — MAVLink is lossy anyway, and
        the layer above resends. Never raises for a down link.
        """
        if self._closed or not self.connected or not self._write(data):
            self._drop(data)
            return
        self._c["bytes_out"] += len(data)
        self._c["datagrams_out"] += 1

    async def close(self) -> None:
        """Stop reconnecting and close the socket or device. Idempotent."""
        if self._closed:
            return
        self._closed = True
        await self._close()

    @abc.abstractmethod
    def _write(self, data: bytes) -> bool:
        """Hand ``data`` to the OS or asyncio; False means it was not taken (count a drop)."""

    @abc.abstractmethod
    async def _close(self) -> None: ...

    def _drop(self, data: bytes) -> None:
        self._c["dropped"] += 1
        self._c["bytes_dropped"] += len(data)

    def _deliver(self, data: bytes) -> None:
        self._c["bytes_in"] += len(data)
        self._c["datagrams_in"] += 1
        try:
            self._on_bytes(data)
        except Exception as exc:  # a parser bug must not take the link down
            self._c["errors"] += 1
            asyncio.get_running_loop().call_exception_handler(
                {"message": f"on_bytes raised for {self!r}", "exception": exc}
            )

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.endpoint}>"


# ----------------------------------------------------------------------------------------- UDP


class _DatagramProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: _Udp) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.owner._received(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.owner._c["errors"] += 1


class _Udp(Transport):
    _transport: asyncio.DatagramTransport

    async def _open(self, **kwargs: Any) -> None:
        loop = asyncio.get_running_loop()
        try:
            self._transport, _ = await loop.create_datagram_endpoint(lambda: _DatagramProtocol(self), **kwargs)
        except (OSError, ValueError) as exc:  # ValueError: asyncio found no usable address
            why = getattr(exc, "strerror", None) or exc
            raise TransportError(f"cannot open {_url(self.endpoint)}: {why}") from exc

    @property
    def local_address(self) -> tuple[str, int] | None:
        return self._transport.get_extra_info("sockname")[:2]

    def _received(self, data: bytes, addr: Any) -> None:
        self._deliver(data)

    async def _close(self) -> None:
        self._transport.close()


class _UdpIn(_Udp):
    """Replies go to the peer heard most recently only: pymavlink's udpin fans out to every peer
    ever heard, which with one link per vehicle would send one vehicle's setpoints to another."""

    _peer: Any = None

    @property
    def peer(self) -> tuple[str, int] | None:
        return None if self._peer is None else self._peer[:2]

    @property
    def connected(self) -> bool:
        return self._peer is not None and not self._closed

    def _received(self, data: bytes, addr: Any) -> None:
        if addr != self._peer:
            self._peer = addr
            self._c["connections"] += 1
        self._deliver(data)

    def _write(self, data: bytes) -> bool:
        self._transport.sendto(data, self._peer)
        return True


class _UdpOut(_Udp):
    """UDP is connectionless: ``connected`` is True while the socket is open. The socket is
    ``connect()``-ed, so the kernel only passes up datagrams from HOST:PORT."""

    @property
    def connected(self) -> bool:
        return not self._closed

    @property
    def peer(self) -> tuple[str, int] | None:
        return self._transport.get_extra_info("peername")[:2]

    def _write(self, data: bytes) -> bool:
        self._transport.sendto(data)
        return True


# ------------------------------------------------------------------------------------- streams


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, owner: _Stream) -> None:
        self.owner = owner
        self.lost: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self.owner._attach(self)

    def data_received(self, data: bytes) -> None:
        if self.owner._current is self:
            self.owner._deliver(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._detach(self)
        if not self.lost.done():
            self.lost.set_result(None)


class _Stream(Transport):
    """Common part of ``tcp`` and ``tcpin``: one current connection at a time."""

    _current: _StreamProtocol | None = None

    @property
    def connected(self) -> bool:
        return self._current is not None and not self._closed

    @property
    def peer(self) -> tuple[str, int] | None:
        t = self._current.transport if self._current else None
        return None if t is None else t.get_extra_info("peername")[:2]

    def _attach(self, proto: _StreamProtocol) -> None:
        old, self._current = self._current, proto
        if old is not None and old.transport is not None:
            old.transport.close()
        self._c["connections"] += 1

    def _detach(self, proto: _StreamProtocol) -> None:
        if self._current is proto:
            self._current = None

    def _write(self, data: bytes) -> bool:
        t = self._current.transport if self._current else None
        if t is None or t.is_closing() or t.get_write_buffer_size() > WRITE_BUFFER_LIMIT_BYTES:
            return False
        t.write(data)
        return True

    def _close_current(self) -> None:
        if self._current is not None and self._current.transport is not None:
            self._current.transport.close()


class _TcpClient(_Stream):
    def __init__(self, endpoint: Endpoint, on_bytes: OnBytes, policy: ReconnectPolicy) -> None:
        super().__init__(endpoint, on_bytes)
        self._policy = policy
        self._task = asyncio.get_running_loop().create_task(self._run(), name=repr(self))
        self._sockname: tuple[str, int] | None = None

    @property
    def local_address(self) -> tuple[str, int] | None:
        # From the live connection: `connected` turns True in connection_made, before
        # create_connection returns to _run (a test saw the gap under load).
        t = self._current.transport if self._current else None
        return t.get_extra_info("sockname")[:2] if t is not None else self._sockname

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        failures = 0
        while not self._closed:
            try:
                transport, proto = await asyncio.wait_for(
                    loop.create_connection(lambda: _StreamProtocol(self), *_address(self.endpoint)),
                    self._policy.connect_timeout_s,
                )
            except (OSError, TimeoutError):
                failures += 1
                self._c["connect_failures"] += 1
                await asyncio.sleep(self._policy.delay_s(failures))
                continue
            self._sockname = transport.get_extra_info("sockname")[:2]
            t_up_s = loop.time()
            await proto.lost
            if loop.time() - t_up_s >= _STABLE_CONNECTION_S:
                failures = 0
            else:  # accepted then dropped at once (a crashing SITL): back off as for a refusal
                failures += 1
                await asyncio.sleep(self._policy.delay_s(failures))

    async def _close(self) -> None:
        self._task.cancel()
        self._close_current()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task


class _TcpServer(_Stream):
    """Listens; a new client replaces the current one, whose connection is closed. Rejecting the
    newcomer instead would lock out a vehicle that rebooted and left a half-open connection."""

    _server: asyncio.Server

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            self._server = await loop.create_server(lambda: _StreamProtocol(self), *_address(self.endpoint))
        except (OSError, ValueError) as exc:  # ValueError: asyncio found no usable address
            why = getattr(exc, "strerror", None) or exc
            raise TransportError(f"cannot open {_url(self.endpoint)}: {why}") from exc

    @property
    def local_address(self) -> tuple[str, int] | None:
        return self._server.sockets[0].getsockname()[:2]

    async def _close(self) -> None:
        self._server.close()
        self._close_current()
        await self._server.wait_closed()


# ------------------------------------------------------------------------------------ open


def _address(ep: Endpoint) -> tuple[str, int]:
    """(host, port) to bind or connect; ``localhost`` is taken as 127.0.0.1, as MAVProxy and
    SITL mean it (resolvers that put ::1 first would otherwise split a link across families)."""
    assert ep.host is not None and ep.port is not None, ep
    return ("127.0.0.1" if ep.host == "localhost" else ep.host), ep.port


def _url(ep: Endpoint) -> str:
    if ep.kind == "serial":
        return f"serial:{ep.device}:{ep.baud}"
    host = f"[{ep.host}]" if ep.host and ":" in ep.host else ep.host
    return f"{ep.kind}:{host}:{ep.port}"


async def open_transport(url: str, on_bytes: OnBytes, *, reconnect: ReconnectPolicy | None = None) -> Transport:
    """Open the link ``url`` (forms in :func:`parse_url`); ``on_bytes`` gets every arrival.

    ``on_bytes(data)`` runs in the event loop for each datagram (whole) or stream chunk (any
    size); it must not block. ``tcp:`` returns at once and keeps connecting in the background
    (with ``reconnect``, default :class:`ReconnectPolicy()`); sockets that listen are bound
    before this returns. A serial device that later disappears is reopened with ``reconnect``.

    Raises:
        TransportError: bad URL; cannot bind (address in use, ...); serial device cannot be
            opened or configured, or this platform has no termios.
    """
    ep = parse_url(url)
    policy = reconnect or ReconnectPolicy()
    if ep.kind == "udpin":
        udpin = _UdpIn(ep, on_bytes)
        await udpin._open(local_addr=_address(ep))
        return udpin
    if ep.kind == "udpout":
        udpout = _UdpOut(ep, on_bytes)
        host, port = _address(ep)
        await udpout._open(remote_addr=(host, port), **_loopback_bind(host))
        udpout._c["connections"] = 1
        return udpout
    if ep.kind == "tcp":
        return _TcpClient(ep, on_bytes, policy)
    if ep.kind == "tcpin":
        server = _TcpServer(ep, on_bytes)
        await server._open()
        return server
    from swarmgcs.runtime.serialport import open_serial  # termios is POSIX-only

    return open_serial(ep, on_bytes, policy, url)
