"""Five :class:`AgentRunner` (one per vehicle) on an in-memory bus against the emulator's sans-IO
swarm: the distributed mode without sockets, deterministic, on simulated time."""

from __future__ import annotations

from sitl_bridge.config import BridgeConfig
from sitl_bridge.mission_config import config_from_mission
from sitl_bridge.sim import SwarmSim
from swarmgcs.bus.memory import InMemoryNetwork
from swarmgcs.flight.agent import AgentRunner
from swarmgcs.mission.schema import Mission

from ..gcs.harness import FAST_TIMING


class InMemoryAgents:
    def __init__(self, mission: Mission, seed: int | None = None) -> None:
        self.mission = mission
        self.world = mission.build_world(seed)
        cfg = config_from_mission(mission, BridgeConfig(timing=FAST_TIMING), seed=seed, personality="px4")
        self.sim = SwarmSim(cfg)
        self.ids = [v.id for v in mission.vehicles]
        self.net = InMemoryNetwork(mission.bus.swarm, self.ids, mission.bus.stale_s)
        self.observer = self.net.observer()
        self.events: list[list[tuple[str, float, dict]]] = [[] for _ in self.ids]
        self.runners = [
            AgentRunner(
                mission,
                self.world,
                f"mem:px4:{vid}",
                vid,
                self.net.endpoint(vid),
                lambda k, t, _e=self.events[i], **f: _e.append((k, t, f)),
            )
            for i, vid in enumerate(self.ids)
        ]
        self.alive = [True] * len(self.ids)  #: False: that agent was killed (its process is gone)
        self.heard: list = []  #: what the observer heard each step: {id: VehicleState}

    def kill(self, vehicle_id: int) -> None:
        self.alive[self.ids.index(vehicle_id)] = False

    def step(self) -> None:
        for i, _link, data in self.sim.step():
            if _link == 0 and self.alive[i]:
                self.runners[i].receive(0, data, self.sim.now_s, datagram=True)
        for i, r in enumerate(self.runners):
            if not self.alive[i] or r.done:
                continue
            r.step(self.sim.now_s)
            for _, data in r.take_outgoing():
                for j, link, d in self.sim.receive(i, data, 0):
                    if link == 0 and self.alive[j]:
                        self.runners[j].receive(0, d, self.sim.now_s, datagram=True)

    def done(self) -> bool:
        return all(r.done for i, r in enumerate(self.runners) if self.alive[i])

    def run(self, max_s: float, until=None) -> None:
        end = self.sim.now_s + max_s
        while self.sim.now_s < end and not self.done():
            self.step()
            if until is not None and until(self):
                return
