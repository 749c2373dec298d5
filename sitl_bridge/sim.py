"""The swarm without I/O: fleet physics, one autopilot per vehicle, collisions, failures.

``SwarmSim.step()`` advances sim time by one physics step and returns every vehicle's
outgoing bytes as ``[(vehicle_index, link, bytes), ...]``. Tests drive it directly; the
asyncio bridge only adds sockets and a wall clock around it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .autopilot import Autopilot
from .config import BridgeConfig
from .estimate import SwarmEstimate
from .personalities import PERSONALITIES
from .vehicle import Fleet

Outgoing = list[tuple[int, int, bytes]]


def describe_contact(contacts: Any, i: int) -> str | None:
    """What vehicle i touches, in words, from a ``World.contacts`` result (or None)."""
    obstacle = int(np.asarray(contacts.obstacle)[i])
    if obstacle >= 0:
        return f"obstacle {obstacle}"
    if bool(np.asarray(contacts.wall)[i]):
        return "tunnel wall"
    uav = int(np.asarray(contacts.uav)[i])
    if uav >= 0:
        return f"vehicle {uav + 1}"
    return None


class SwarmSim:
    """N vehicles stepped in lock-step at ``cfg.dynamics.physics_rate_hz``."""

    def __init__(self, cfg: BridgeConfig, n_links: int = 2) -> None:
        self.cfg = cfg
        homes = np.array([cfg.home_of(i) for i in range(cfg.count)], dtype=float)
        self.fleet = Fleet(homes, cfg.dynamics, cfg.personality)
        cls = PERSONALITIES[cfg.personality]
        self.estimate = SwarmEstimate(self.fleet, homes, cfg.origin)
        self.vehicles = [
            Autopilot(cfg, i, self.fleet, cls, cfg.origin, n_links, self.estimate) for i in range(cfg.count)
        ]
        self.step_s = cfg.dynamics.step_s
        self.steps = 0
        self.world = cfg.world
        self._failures = sorted(cfg.faults.failures, key=lambda f: f.at_s)

    @property
    def now_s(self) -> float:
        return self.steps * self.step_s

    def receive(self, index: int, data: bytes, link: int) -> Outgoing:
        """Bytes for vehicle ``index`` on ``link`` at the current sim time; returns replies."""
        out = self.vehicles[index].receive_bytes(data, self.now_s, link)
        return [(index, lk, b) for lk, b in out]

    def step(self) -> Outgoing:
        """One physics step: control, integrate, collide, then telemetry due at the new time."""
        now = self.now_s
        while self._failures and self._failures[0].at_s <= now + 1e-9:
            f = self._failures.pop(0)
            if 1 <= f.vehicle <= len(self.vehicles):
                self.vehicles[f.vehicle - 1].fail(f.kind)
        for ap in self.vehicles:
            ap.control(now)
        impact = self.fleet.step(self.step_s)
        self.steps += 1
        now = self.now_s
        if self.world is not None:
            self._collide()
        out: Outgoing = []
        for i, ap in enumerate(self.vehicles):
            ap.after_step(now, float(impact[i]))
            for link, data in ap.tick(now):
                out.append((i, link, data))
        return out

    def _collide(self) -> None:
        flying = ~self.fleet.landed | self.fleet.thrust
        if not flying.any():
            return
        contacts = self.world.contacts(self.fleet.p)
        for i, ap in enumerate(self.vehicles):
            if ap.crashed or not flying[i]:
                continue
            what = describe_contact(contacts, i)
            if what is not None:
                ap.crash(what)

    def run(self, seconds: float) -> Outgoing:
        """Step for ``seconds`` of sim time; returns everything sent."""
        out: Outgoing = []
        for _ in range(int(round(seconds / self.step_s))):
            out.extend(self.step())
        return out
