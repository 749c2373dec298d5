"""The bridge: the sans-IO swarm (:mod:`sitl_bridge.sim`) + sockets + a clock.

The clock is the wall at ``speedup`` (:class:`~sitl_bridge.clock.LockstepClock`), or with
``cfg.lockstep`` the clients' grants (:mod:`sitl_bridge.lockstep`: a time server on
``cfg.ports.lockstep_port()``; the wall again once every client has gone).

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
from .faults import UP, LinkFaults
from .lockstep import LockstepServer, Mode, ProtocolError, encode
from .personalities import PERSONALITIES
from .sim import SwarmSim
from .transport import TcpEndpoint, UdpEndpoint

#: The endpoint index of the one offboard port every vehicle shares (``PortPlan.one_port``).
ONE_PORT = -1


class Bridge:
    """N emulated vehicles on their simulators' loopback ports, stepped in lock-step."""

    def __init__(self, cfg: BridgeConfig) -> None:
        self.cfg = cfg
        self.sim = SwarmSim(cfg)
        self._udp = PERSONALITIES[cfg.personality].transport == "udp"
        self.clock = LockstepClock(cfg.dynamics.step_s, cfg.speedup)
        self.endpoints: dict[tuple[int, int], UdpEndpoint | TcpEndpoint] = {}
        self._pipes = LinkFaults(cfg.faults, cfg.count)
        self._task: asyncio.Task | None = None
        #: Steps that raised (should stay 0; the stepping goes on regardless).
        self.errors = 0
        self._running = False
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        #: The lock-step time server (None without ``cfg.lockstep``).
        self.lockstep: LockstepServer | None = None
        if cfg.lockstep:
            self.lockstep = LockstepServer(cfg.dynamics.step_s, cfg.count, cfg.lockstep_clients)
            if not self._udp:
                self.lockstep.stream_links({(i, link) for i in range(cfg.count) for link in (0, 1)})
        self._time_server: asyncio.base_events.Server | None = None
        self._time_writers: dict[int, asyncio.StreamWriter] = {}
        self._wake = asyncio.Event()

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
        """Client MAVLink URLs of the primary link of each vehicle (pymavlink style; with
        ``ports.one_port`` the one URL, for every vehicle)."""
        p = self.cfg.ports
        if self._udp:
            return [f"udpin:127.0.0.1:{p.px4(0 if p.one_port else i)[0][1]}" for i in range(self.cfg.count)]
        return [f"tcp:127.0.0.1:{p.ardupilot(0 if p.one_port else i)[0]}" for i in range(self.cfg.count)]

    # -- byte routing ---------------------------------------------------------------------
    def _on_receive(self, index: int, link: int, data: bytes) -> None:
        if index == ONE_PORT:  # the swarm's one offboard port: every vehicle hears it (a radio)
            for i in range(self.cfg.count):
                self._on_receive(i, link, data)
            return
        if self.lockstep is not None:
            self.lockstep.bytes_in(index, link, len(data))
            self._wake.set()
        for chunk in self._pipes.up(index, link, data, self.sim.now_s):
            self._deliver(index, link, chunk)

    def _deliver(self, index: int, link: int, data: bytes) -> None:
        out = self.sim.receive(index, data, link)
        if self._udp:
            self.sim.vehicles[index].drop_partial(link)
        self._send(out)

    def _on_connect(self, index: int, link: int) -> None:
        if index == ONE_PORT:  # a client on the swarm's one port: connected to every vehicle
            for i in range(self.cfg.count):
                self._on_connect(i, link)
            return
        self.sim.vehicles[index].client_connected(link, self.sim.now_s)
        if self.lockstep is not None:
            self._reply(self.lockstep.link_connected(index, link, self.sim.now_s))
            self._wake.set()

    def _on_disconnect(self, index: int, link: int) -> None:
        if self.lockstep is not None and index != ONE_PORT:
            self.lockstep.link_connected(index, link, self.sim.now_s, up=False)

    def _emit(self, index: int, link: int, ep: UdpEndpoint | TcpEndpoint, data: bytes) -> None:
        """Hand ``data`` to the socket, counting for the lock-step what really went out."""
        if ep.send(data) and self.lockstep is not None:
            self.lockstep.bytes_out(index, link, len(data))

    def _send(self, out: list[tuple[int, int, bytes]]) -> None:
        if not out:
            return
        # Only links with a socket: bytes for a link nobody opened are not offered to the faults.
        out = [o for o in out if (o[0], o[1]) in self.endpoints]
        for index, link, dgram in self._pipes.down(out, self.sim.now_s):
            self._emit(index, link, self.endpoints[(index, link)], dgram)

    def _drain_delayed(self) -> None:
        for index, link, d, data in self._pipes.due(self.sim.now_s):
            if d == UP:
                self._deliver(index, link, data)
            else:
                ep = self.endpoints.get((index, link))
                if ep is not None:
                    self._emit(index, link, ep, data)

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        """Open every endpoint, then start stepping."""
        p = self.cfg.ports
        shared: UdpEndpoint | TcpEndpoint | None = None
        if p.one_port and self._udp:
            shared = UdpEndpoint(ONE_PORT, 0, *p.px4(0)[0], self._on_receive)
        elif p.one_port:
            shared = TcpEndpoint(
                ONE_PORT, 0, p.ardupilot(0)[0], self._on_receive, self._on_connect, self._on_disconnect
            )
        if shared is not None:
            await shared.open()
            for i in range(self.cfg.count):
                self.endpoints[(i, 0)] = shared
        for i in range(self.cfg.count):
            if self._udp:
                for link, (local, remote) in enumerate(p.px4(i)):
                    if (i, link) in self.endpoints:
                        continue
                    udp = UdpEndpoint(i, link, local, remote, self._on_receive)
                    await udp.open()
                    self.endpoints[(i, link)] = udp
            else:
                for link, port in enumerate(p.ardupilot(i)):
                    if (i, link) in self.endpoints:
                        continue
                    tcp = TcpEndpoint(i, link, port, self._on_receive, self._on_connect, self._on_disconnect)
                    await tcp.open()
                    self.endpoints[(i, link)] = tcp
        if self.lockstep is not None:
            self._time_server = await asyncio.start_server(self._time_client, "127.0.0.1", p.lockstep_port())
        self._running = True
        self.clock.start()
        self._task = asyncio.create_task(self._run() if self.lockstep is None else self._run_lockstep())

    def _step(self) -> None:
        """One physics step and what it sends."""
        try:
            if self._pipes:
                self._drain_delayed()
            self._send(self.sim.step())
        except Exception as exc:  # noqa: BLE001 - one bad step must not stop the swarm
            self.errors += 1
            if self.errors <= 3:
                print(f"sitl-bridge: step failed: {exc!r}", file=sys.stderr, flush=True)
        self.clock.advance()

    async def _run(self) -> None:
        while self._running:
            await self._run_wall()

    async def _run_wall(self) -> None:
        """The steps the wall clock has made due, then a sleep until the next one."""
        due = self.clock.steps_due()
        for n in range(due):
            if n:
                # Catching up: let the loop read what arrived before the next step, so
                # input is stamped with the sim time it arrived in.
                await asyncio.sleep(0)
                if not self._running:
                    return
            self._step()
        await asyncio.sleep(self.clock.wall_until_next_step())

    async def _run_lockstep(self) -> None:
        """Step as far as every client granted; run on the wall clock once they have all gone."""
        server = self.lockstep
        assert server is not None
        loop = asyncio.get_running_loop()
        free = False
        while self._running:
            if server.mode is Mode.FREE:
                if not free:  # re-anchor the wall clock where the clients left time
                    free = True
                    self.clock.steps = self.sim.steps
                    self.clock.start()
                    msg = f"sitl-bridge: every lock-step client has gone at sim {self.now_s:.2f} s: running free"
                    print(msg, file=sys.stderr, flush=True)
                await self._run_wall()
                continue
            free = False
            burst = 0
            while server.may_step(self.sim.now_s, loop.time()):
                self._step()
                self._reply(server.stepped(self.sim.now_s))
                burst += 1
                if burst % 100 == 0:  # a long grant: let the sockets in (other clients, signals)
                    await asyncio.sleep(0)
                    if not self._running or server.mode is not Mode.LOCKSTEP:
                        break
            else:
                self._wake.clear()
                deadline = server.wall_deadline()
                if deadline is None:
                    await self._wake.wait()
                else:
                    try:
                        await asyncio.wait_for(self._wake.wait(), max(0.0, deadline - loop.time()))
                    except TimeoutError:
                        pass

    # -- the lock-step time server -----------------------------------------------------------
    def _reply(self, out: list[tuple[int, bytes]]) -> None:
        for cid, line in out:
            w = self._time_writers.get(cid)
            if w is not None and not w.is_closing():
                w.write(line)

    async def _time_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        server = self.lockstep
        assert server is not None
        peer = writer.get_extra_info("peername")
        if peer is None or not str(peer[0]).startswith("127."):
            writer.close()
            return
        cid = server.connect()
        self._time_writers[cid] = writer
        try:
            while data := await reader.read(1 << 16):
                try:
                    self._reply(server.receive(cid, data, self.sim.now_s))
                except ProtocolError as exc:
                    writer.write(encode({"op": "error", "reason": str(exc)}))
                    print(f"sitl-bridge: lock-step client dropped: {exc}", file=sys.stderr, flush=True)
                    break
                self._wake.set()
        except (OSError, asyncio.CancelledError):
            pass
        finally:
            server.disconnect(cid)
            self._time_writers.pop(cid, None)
            self._wake.set()
            writer.close()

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
        if self._time_server is not None:
            self._time_server.close()
            for w in list(self._time_writers.values()):
                w.close()
            self._time_server = None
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
