"""Serial-port MAVLink transport with the standard library only (pyserial is not a dependency).

The device is opened non-blocking, put in raw 8N1 mode with ``termios`` and watched with
``loop.add_reader``, so nothing blocks the event loop. POSIX only (Linux, macOS).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os

from swarmgcs.errors import TransportError
from swarmgcs.runtime.transport import (
    WRITE_BUFFER_LIMIT_BYTES,
    Endpoint,
    OnBytes,
    ReconnectPolicy,
    Transport,
)

try:
    import termios
except ImportError:  # pragma: no cover - Windows
    termios = None  # type: ignore[assignment]

__all__ = ["SerialTransport", "open_serial"]

_READ_CHUNK_BYTES = 4096


def _configure_tty(fd: int, baud: int) -> None:
    """Raw 8N1, no flow control, ignore modem lines, at ``baud`` (the equivalent of cfmakeraw)."""
    speed = getattr(termios, f"B{baud}", None)
    if speed is None:
        raise OSError(f"baud rate {baud} not supported by this system's termios")
    iflag, oflag, cflag, lflag, _, _, cc = termios.tcgetattr(fd)
    iflag &= ~(
        termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP | termios.INLCR
        | termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF | termios.IXANY
    )  # fmt: skip
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | getattr(termios, "CRTSCTS", 0))
    cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
    cc[termios.VMIN], cc[termios.VTIME] = 1, 0
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, speed, speed, cc])


class SerialTransport(Transport):
    """Stdlib serial port: a non-blocking fd watched with ``loop.add_reader``; writes that the
    tty cannot take yet wait in a bounded buffer drained by ``loop.add_writer``. If the device
    goes away (USB radio unplugged: read gives EIO or EOF), it is reopened with backoff."""

    def __init__(self, endpoint: Endpoint, on_bytes: OnBytes, policy: ReconnectPolicy) -> None:
        super().__init__(endpoint, on_bytes)
        self._policy = policy
        self._loop = asyncio.get_running_loop()
        self._fd: int | None = None
        self._out = bytearray()
        self._reopen_task: asyncio.Task[None] | None = None

    @property
    def connected(self) -> bool:
        return self._fd is not None and not self._closed

    def _open_fd(self) -> None:
        assert self.endpoint.device is not None and self.endpoint.baud is not None
        fd = os.open(self.endpoint.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            _configure_tty(fd, self.endpoint.baud)
        except (OSError, termios.error):
            os.close(fd)
            raise
        self._fd = fd
        self._c["connections"] += 1
        self._loop.add_reader(fd, self._on_readable)

    def _on_readable(self) -> None:
        assert self._fd is not None
        try:
            data = os.read(self._fd, _READ_CHUNK_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:  # EOF or EIO: the device is gone
            self._lose()
            return
        self._deliver(data)

    def _write(self, data: bytes) -> bool:
        if len(self._out) + len(data) > WRITE_BUFFER_LIMIT_BYTES:
            return False
        was_empty = not self._out
        self._out += data
        if was_empty:
            self._flush()
            if self._fd is None:  # the write found the device gone: this data is lost
                return False
            if self._out:
                self._loop.add_writer(self._fd, self._flush)
        return True

    def _flush(self) -> None:
        if self._fd is None:
            return
        try:
            n = os.write(self._fd, self._out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._lose()
            return
        del self._out[:n]
        if not self._out:
            self._loop.remove_writer(self._fd)

    def _close_fd(self) -> None:
        if self._fd is not None:
            self._loop.remove_reader(self._fd)
            self._loop.remove_writer(self._fd)
            os.close(self._fd)
            self._fd = None
        self._out.clear()

    def _lose(self) -> None:
        self._close_fd()
        if not self._closed and self._reopen_task is None:
            self._reopen_task = self._loop.create_task(self._reopen(), name=f"reopen {self!r}")

    async def _reopen(self) -> None:
        failures = 0
        while not self._closed:
            failures += 1
            await asyncio.sleep(self._policy.delay_s(failures))
            try:
                self._open_fd()
            except (OSError, termios.error):
                self._c["connect_failures"] += 1
                continue
            break
        self._reopen_task = None

    async def _close(self) -> None:
        if self._reopen_task is not None:
            self._reopen_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reopen_task
        self._close_fd()


def open_serial(ep: Endpoint, on_bytes: OnBytes, policy: ReconnectPolicy, url: str) -> SerialTransport:
    """Open and configure the serial device of ``ep`` (kind ``serial``); see ``open_transport``.

    Raises:
        TransportError: no termios on this platform; the device does not exist, cannot be
            opened (permissions: add the user to ``dialout``) or is not a tty.
    """
    if termios is None:  # pragma: no cover - Windows
        raise TransportError(f"cannot open {url!r}: serial ports need POSIX termios (Linux, macOS)")
    t = SerialTransport(ep, on_bytes, policy)
    try:
        t._open_fd()
    except termios.error as exc:
        why = exc.args[-1] if exc.args else exc
        if exc.args and exc.args[0] == errno.ENOTTY:
            why = f"not a serial device ({why})"
        raise TransportError(f"cannot open serial device {ep.device!r} ({url!r}): {why}") from exc
    except OSError as exc:
        why = exc.strerror or str(exc)
        if exc.errno in (errno.EACCES, errno.EPERM):
            why += " (on Linux, add your user to the dialout group and log in again)"
        raise TransportError(f"cannot open serial device {ep.device!r} ({url!r}): {why}") from exc
    return t
