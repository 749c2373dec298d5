"""Small asyncio helpers shared by the runtime tests."""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import Callable


async def eventually(condition: Callable[[], bool], timeout_s: float = 3.0, what: str = "") -> None:
    """Poll ``condition`` every 5 ms until it holds; fail the test after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what or condition}")
        await asyncio.sleep(0.005)


def free_tcp_port(kind: int = socket.SOCK_STREAM) -> int:
    """A loopback port (TCP, or UDP with ``socket.SOCK_DGRAM``) that was free a moment ago.

    The OS picks it from the ephemeral range, well away from the MAVLink ports others test on.
    """
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Sink:
    """``on_bytes`` callback that keeps every arrival, in order."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []

    def __call__(self, data: bytes) -> None:
        self.chunks.append(data)

    @property
    def data(self) -> bytes:
        return b"".join(self.chunks)


def run(coro_fn: Callable[..., object]) -> Callable[..., None]:
    """Decorator: run an ``async def`` test in a fresh event loop, failing it after 10 s.

    (pytest-asyncio is not a dependency; this is all the tests need.)
    """
    import functools

    @functools.wraps(coro_fn)
    def wrapper(*args: object, **kwargs: object) -> None:
        asyncio.run(asyncio.wait_for(coro_fn(*args, **kwargs), 10.0))  # type: ignore[arg-type]

    return wrapper
