"""Wire the ground station's FlightRunner to the emulator's sans-IO swarm, in memory.

No sockets, no event loop: both sides take bytes and time and give bytes back, so a whole
mission flies deterministically in a test, on simulated time. Link faults (the mission's
``emulator.faults`` and ``faults=``) act here as in the emulator's bridge, through the same
:class:`~sitl_bridge.faults.LinkFaults`: seeded loss per link and direction, latency and outages
in simulated time, on the same datagrams (one per vehicle and step).
"""

from __future__ import annotations

from dataclasses import replace

from sitl_bridge.config import BridgeConfig, FaultConfig, LinkFault, TimingConfig
from sitl_bridge.faults import DOWN, UP, FaultyPipe, LinkFaults
from sitl_bridge.mission_config import config_from_mission
from sitl_bridge.sim import SwarmSim
from swarmgcs.flight.runner import FlightRunner
from swarmgcs.mavlink.router import LinkPlan
from swarmgcs.mission.schema import Mission

#: Short autopilot timings so tests need not wait ArduPilot's 40 s EKF start.
FAST_TIMING = TimingConfig(ekf_origin_delay_s=2.0, land_disarm_delay_s=2.0)


class InMemoryFlight:
    def __init__(
        self,
        mission: Mission,
        seed: int | None = None,
        personality: str = "px4",
        timing: TimingConfig = FAST_TIMING,
        faults: FaultConfig | None = None,
        bridge_params: tuple[tuple[str, float], ...] = (),
        latency_s: float = 0.0,
        one_link: bool = False,
    ) -> None:
        self.mission = mission
        self.world = mission.build_world(seed)
        base = BridgeConfig(timing=timing, faults=faults or FaultConfig(), params=bridge_params)
        cfg = config_from_mission(mission, base, seed=seed, personality=personality)
        self.sim = SwarmSim(cfg)
        self.faults = LinkFaults(cfg.faults, cfg.count, links=(0,))
        #: The ground station runs: False once it is "killed" (no more steps, no more bytes).
        self.gcs_alive = True
        for ap in self.sim.vehicles:
            if not ap.booted:
                ap.client_connected(0, self.sim.now_s)
        names = [f"mem:{personality}:{i + 1}" for i in range(len(mission.vehicles))]
        self.events: list[tuple[str, float, dict]] = []
        #: Every vehicle on one link (issue 15), as a mesh radio or mavlink-router presents them:
        #: their bytes all reach the ground station's port 0, and every vehicle hears all it sends.
        self.one_link = one_link
        plan = LinkPlan.shared([f"mem:{personality}"], [v.system_id for v in mission.vehicles]) if one_link else names
        self.runner = FlightRunner(mission, self.world, plan, lambda k, t, **f: self.events.append((k, t, f)))
        self.uplink_alive = [True] * len(mission.vehicles)
        self.downlink_alive = [True] * len(mission.vehicles)
        #: One-way delay added to every datagram, both directions (sim s).
        self.latency_s = latency_s
        self._down: list[tuple[float, int, bytes]] = []
        self._up: list[tuple[float, int, bytes]] = []

    @property
    def now_s(self) -> float:
        return self.sim.now_s

    def _deliver(self, out) -> None:
        out = [o for o in out if o[1] == 0]
        if self.faults:
            out = self.faults.down(out, self.sim.now_s)
        for i, _link, data in out:
            if self.downlink_alive[i] and self.gcs_alive:
                port = self._port(i)
                if self.latency_s > 0:
                    self._down.append((self.sim.now_s + self.latency_s, port, data))
                else:
                    self.runner.receive(port, data, self.sim.now_s, datagram=True)

    def _due(self, queue: list[tuple[float, int, bytes]]) -> list[tuple[int, bytes]]:
        now = self.sim.now_s + 1e-9
        ready = [(i, d) for t, i, d in queue if t <= now]
        queue[:] = [q for q in queue if q[0] > now]
        return ready

    def _uplink(self, i: int, data: bytes) -> None:
        for passed in self.faults.up(i, 0, data, self.sim.now_s) if self.faults else [data]:
            self._deliver(self.sim.receive(i, passed, 0))

    def step(self) -> None:
        if self.faults:
            for i, _link, d, data in self.faults.due(self.sim.now_s):
                if d == UP:
                    self._deliver(self.sim.receive(i, data, 0))
                elif d == DOWN and self.downlink_alive[i] and self.gcs_alive:
                    self.runner.receive(self._port(i), data, self.sim.now_s, datagram=True)
        self._deliver(self.sim.step())
        for i, data in self._due(self._down):
            if self.gcs_alive:
                self.runner.receive(i, data, self.sim.now_s, datagram=True)
        for i, data in self._due(self._up):
            self._uplink(i, data)
        if not self.gcs_alive:  # killed: the emulator runs on, nothing steps the ground station
            return
        self.runner.step(self.sim.now_s)
        for port, data in self.runner.take_outgoing():
            for i in range(len(self.sim.vehicles)) if self.one_link else (port,):
                if self.uplink_alive[i]:
                    if self.latency_s > 0:
                        self._up.append((self.sim.now_s + self.latency_s, i, data))
                    else:
                        self._uplink(i, data)

    def _port(self, i: int) -> int:
        """The ground station's link that vehicle ``i``'s bytes arrive on."""
        return 0 if self.one_link else i

    def add_outage(self, index: int, start_s: float, end_s: float) -> None:
        """Vehicle ``index``'s link down both ways from ``start_s`` to ``end_s`` (sim s), on top of
        its faults (for an outage placed by what the flight did, e.g. mid-formation)."""
        for d in (UP, DOWN):
            pipe = self.faults.pipes.get((index, 0, d))
            if pipe is None:
                pipe = self.faults.pipes[(index, 0, d)] = FaultyPipe(LinkFault(), seed=index * 4 + d)
            pipe.fault = replace(pipe.fault, outages_s=pipe.fault.outages_s + ((start_s, end_s),))

    def kill(self) -> None:
        """The ground station's process killed (SIGKILL): it is never stepped again, and the
        bytes it had queued but not sent are gone (``_up``: what was in flight still lands)."""
        self.gcs_alive = False

    def run(self, max_s: float, until=None) -> None:
        end = self.sim.now_s + max_s
        while self.sim.now_s < end and (not self.runner.done or not self.gcs_alive):
            self.step()
            if until is not None and until(self):
                return

    def kinds(self) -> list[str]:
        return [k for k, _, _ in self.events]

    def phases(self) -> list[str]:
        return [f["phase"] for k, _, f in self.events if k == "phase"]
