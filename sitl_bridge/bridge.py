"""The bridge: the sans-IO swarm (:mod:`sitl_bridge.sim`) + sockets + a lock-step clock.

Python API (issue 5 uses it inside ``swarmgcs fly``; tests use the sync form)::

    cfg = BridgeConfig(count=5, personality="px4", speedup=10.0, homes_m=(...),
                       origin=GeoOrigin(...))
    bridge = Bridge(cfg)
    await bridge.start()
    bridge.vehicles[i].position_m, .velocity_m, .armed, .mode_name, .landed, .crashed
    await bridge.stop()

    with Bridge(cfg) as bridge:   # runs its own event loop in a background thread
        ...
"""

from __future__ import annotations

import asyncio
import sys
import threading
from typing import Any

from .clock import LockstepClock
from .config import BridgeConfig
from .faults import FaultyPipe
from .personalities import PERSONALITIES
from .sim import SwarmSim
from .transport import MAX_DATAGRAM_BYTES, TcpEndpoint, UdpEndpoint

UP, DOWN = 0, 1


def _chunks(data: list[bytes], limit: int = MAX_DATAGRAM_BYTES) -> list[bytes]:
    """Join whole MAVLink packets into datagrams of at most ``limit`` bytes."""
    out: list[bytes] = []
    cur = bytearray()
    for pkt in data:
        if cur and len(cur) + len(pkt) > limit:
            out.append(bytes(cur))
            cur = bytearray()
        cur += pkt
    if cur:
        out.append(bytes(cur))
    return out


class Bridge:
    """N emulated vehicles on their simulators' loopback ports, stepped in lock-step."""

    def __init__(self, cfg: BridgeConfig) -> None:
        self.cfg = cfg
        self.sim = SwarmSim(cfg)
        self._udp = PERSONALITIES[cfg.personality].transport == "udp"
        self.clock = LockstepClock(cfg.dynamics.step_s, cfg.speedup)
        self.endpoints: dict[tuple[int, int], UdpEndpoint | TcpEndpoint] = {}
        self._pipes: dict[tuple[int, int, int], FaultyPipe] = {}
        for i in range(cfg.count):
            for link in (0, 1):
                for d, name in ((UP, "up"), (DOWN, "down")):
                    fault = cfg.faults.link_fault(i + 1, link, name)
                    if not fault.is_clean:
                        seed = cfg.faults.seed * 100003 + i * 4 + link * 2 + d
                        self._pipes[(i, link, d)] = FaultyPipe(fault, seed)
        self._task: asyncio.Task | None = None
        #: Steps that raised (should stay 0; the stepping goes on regardless).
        self.errors = 0
        self._running = False
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    # -- inspection -----------------------------------------------------------------------
    @property
    def vehicles(self) -> list:
        """Per-vehicle autopilots: ``position_m``, ``velocity_m``, ``armed``, ``mode_name``,
        ``landed``, ``crashed``, ``counters``, ``statustexts`` (mission frame, SI units)."""
        return self.sim.vehicles

    @property
    def now_s(self) -> float:
        """Simulated seconds since start."""
        return self.sim.now_s

    @property
    def lag_s(self) -> float:
        """Simulated seconds the bridge is currently behind ``speedup × wall``."""
        return self.clock.lag_s

    @property
    def slip_wall_s(self) -> float:
        """Wall seconds by which simulated time has fallen behind for good (host too slow)."""
        return self.clock.slip_wall_s

    def urls(self) -> list[str]:
        """Client MAVLink URLs of the primary link of each vehicle (pymavlink style)."""
        p = self.cfg.ports
        if self._udp:
            return [f"udpin:127.0.0.1:{p.px4(i)[0][1]}" for i in range(self.cfg.count)]
        return [f"tcp:127.0.0.1:{p.ardupilot(i)[0]}" for i in range(self.cfg.count)]

    # -- byte routing ---------------------------------------------------------------------
    def _on_receive(self, index: int, link: int, data: bytes) -> None:
        pipe = self._pipes.get((index, link, UP))
        chunks = [data] if pipe is None else pipe.push(data, self.sim.now_s)
        for chunk in chunks:
            self._deliver(index, link, chunk)

    def _deliver(self, index: int, link: int, data: bytes) -> None:
        out = self.sim.receive(index, data, link)
        if self._udp:
            self.sim.vehicles[index].drop_partial(link)
        self._send(out)

    def _on_connect(self, index: int, link: int) -> None:
        self.sim.vehicles[index].client_connected(link, self.sim.now_s)

    def _send(self, out: list[tuple[int, int, bytes]]) -> None:
        if not out:
            return
        grouped: dict[tuple[int, int], list[bytes]] = {}
        for index, link, data in out:
            grouped.setdefault((index, link), []).append(data)
        now = self.sim.now_s
        for (index, link), packets in grouped.items():
            ep = self.endpoints.get((index, link))
            if ep is None:
                continue
            pipe = self._pipes.get((index, link, DOWN))
            for dgram in _chunks(packets):
                for passed in [dgram] if pipe is None else pipe.push(dgram, now):
                    ep.send(passed)

    def _drain_delayed(self) -> None:
        now = self.sim.now_s
        for (index, link, d), pipe in self._pipes.items():
            if not pipe.pending:
                continue
            for data in pipe.due(now):
                if d == UP:
                    self._deliver(index, link, data)
                else:
                    ep = self.endpoints.get((index, link))
                    if ep is not None:
                        ep.send(data)

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        """Open every endpoint, then start stepping."""
        p = self.cfg.ports
        for i in range(self.cfg.count):
            if self._udp:
                for link, (local, remote) in enumerate(p.px4(i)):
                    udp = UdpEndpoint(i, link, local, remote, self._on_receive)
                    await udp.open()
                    self.endpoints[(i, link)] = udp
            else:
                for link, port in enumerate(p.ardupilot(i)):
                    tcp = TcpEndpoint(i, link, port, self._on_receive, self._on_connect)
                    await tcp.open()
                    self.endpoints[(i, link)] = tcp
        self._running = True
        self.clock.start()
        self._task = asyncio.create_task(self._run())

    async def _run(self) -> None:
        while self._running:
            due = self.clock.steps_due()
            for n in range(due):
                if n:
                    # Catching up: let the loop read what arrived before the next step, so
                    # input is stamped with the sim time it arrived in.
                    await asyncio.sleep(0)
                    if not self._running:
                        return
                try:
                    if self._pipes:
                        self._drain_delayed()
                    self._send(self.sim.step())
                except Exception as exc:  # noqa: BLE001 - one bad step must not stop the swarm
                    self.errors += 1
                    if self.errors <= 3:
                        print(f"sitl-bridge: step failed: {exc!r}", file=sys.stderr, flush=True)
                self.clock.advance()
            await asyncio.sleep(self.clock.wall_until_next_step())

    async def stop(self) -> None:
        """Stop stepping and close every endpoint."""
        self._running = False
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None
        for ep in self.endpoints.values():
            ep.close()
        self.endpoints.clear()
        await asyncio.sleep(0)

    async def __aenter__(self) -> Bridge:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    # -- sync form for tests ---------------------------------------------------------------
    def __enter__(self) -> Bridge:
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._thread = threading.Thread(target=loop.run_forever, name="sitl-bridge", daemon=True)
        self._thread.start()
        try:
            asyncio.run_coroutine_threadsafe(self.start(), loop).result(timeout=10)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        loop = self._loop
        assert loop is not None and self._thread is not None
        asyncio.run_coroutine_threadsafe(self.stop(), loop).result(timeout=10)
        loop.call_soon_threadsafe(loop.stop)
        self._thread.join(timeout=10)
        loop.close()
        self._loop = self._thread = None

    def call(self, fn: Any, *args: Any) -> Any:
        """Run ``fn(*args)`` on the bridge's loop thread (sync form) and return its result."""
        assert self._loop is not None

        async def _do() -> Any:
            return fn(*args)

        return asyncio.run_coroutine_threadsafe(_do(), self._loop).result(timeout=10)
