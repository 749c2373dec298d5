"""Test helpers: drive a sans-IO swarm with pymavlink-encoded bytes (no sockets, no loop)."""

from __future__ import annotations

import math
import random
from dataclasses import replace

from sitl_bridge.config import BridgeConfig, PortPlan, TimingConfig
from sitl_bridge.mav import mavlink, new_codec
from sitl_bridge.sim import SwarmSim

M = mavlink
ACCEL_ONLY = 0x0C3F  # 3135: ignore position, velocity, yaw, yaw rate


def free_port_plan() -> PortPlan:
    """Ports shifted to a random block clear of a real SITL and of other test runs: offsets
    9100-14149, apart from the network tests' 5000-9098, and every port below Linux's ephemeral
    range (32768 and up; with offsets of 20000-40000 the lock-step port once met a port the
    kernel had just given another socket of the suite, EADDRINUSE)."""
    return PortPlan(offset=random.randrange(91, 141) * 100 + random.randrange(0, 50))


class Driver:
    """A ground station of our own, talking bytes to one vehicle of a :class:`SwarmSim`."""

    def __init__(self, cfg: BridgeConfig, sysid: int = 255, compid: int = 190, links=(0,)) -> None:
        self.links = set(links)
        self.sim = SwarmSim(cfg)
        self.gcs = new_codec(sysid, compid)
        self.received: list = []
        for ap in self.sim.vehicles:
            if not ap.booted:
                ap.client_connected(0, self.sim.now_s)

    def vehicle(self, sysid: int = 1):
        return self.sim.vehicles[sysid - 1]

    def _parse(self, out) -> list:
        msgs: list = []
        for _, link, data in out:
            if link not in self.links:
                continue
            msgs.extend(self.gcs.parse_buffer(data) or [])
        self.received.extend(msgs)
        return msgs

    def send(self, msg, sysid: int = 1, link: int = 0, codec=None) -> list:
        data = msg.pack(codec or self.gcs)
        return self._parse(self.sim.receive(sysid - 1, data, link))

    def send_raw(self, data: bytes, sysid: int = 1, link: int = 0) -> list:
        return self._parse(self.sim.receive(sysid - 1, data, link))

    def run(self, seconds: float, every=None, every_s: float = 0.05) -> list:
        """Step ``seconds`` of sim time; call ``every()`` each ``every_s`` (a setpoint stream)."""
        msgs = []
        steps = int(round(seconds / self.sim.step_s))
        k = max(1, int(round(every_s / self.sim.step_s)))
        for n in range(steps):
            if every is not None and n % k == 0:
                msgs.extend(every())
            msgs.extend(self._parse(self.sim.step()))
        return msgs

    def command(self, cmd: int, *params: float, sysid: int = 1, link: int = 0):
        p = list(params) + [0.0] * (7 - len(params))
        msgs = self.send(M.MAVLink_command_long_message(sysid, 1, cmd, 0, *p), sysid, link)
        acks = [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == cmd]
        assert acks, f"no COMMAND_ACK for {cmd}"
        return acks[-1]

    def heartbeat(self, sysid: int = 1, link: int = 0) -> list:
        return self.send(
            M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
            sysid,
            link,
        )

    def accel(
        self,
        ned: tuple[float, float, float],
        sysid: int = 1,
        mask: int = ACCEL_ONLY,
        frame: int = 1,
        pos=(0.0, 0.0, 0.0),
        vel=(0.0, 0.0, 0.0),
    ) -> list:
        return self.send(
            M.MAVLink_set_position_target_local_ned_message(0, sysid, 1, frame, mask, *pos, *vel, *ned, 0.0, 0.0),
            sysid,
        )

    def setpoint(
        self,
        mask: int,
        frame: int = 1,
        pos=(0.0, 0.0, 0.0),
        vel=(0.0, 0.0, 0.0),
        acc=(0.0, 0.0, 0.0),
        sysid: int = 1,
    ) -> list:
        return self.send(
            M.MAVLink_set_position_target_local_ned_message(0, sysid, 1, frame, mask, *pos, *vel, *acc, 0.0, 0.0),
            sysid,
        )

    def last(self, mtype: str, msgs=None):
        src = self.received if msgs is None else msgs
        for m in reversed(src):
            if m.get_type() == mtype:
                return m
        return None

    def texts(self, msgs=None) -> list[str]:
        src = self.received if msgs is None else msgs
        return [m.text for m in src if m.get_type() == "STATUSTEXT"]


def px4_cfg(**kw) -> BridgeConfig:
    base = BridgeConfig(count=1, personality="px4", telemetry_rate_hz=10.0)
    return replace(base, **kw)


def ap_cfg(**kw) -> BridgeConfig:
    base = BridgeConfig(
        count=1,
        personality="ardupilot",
        telemetry_rate_hz=10.0,
        timing=TimingConfig(ekf_origin_delay_s=0.0, wait_for_client=False),
    )
    return replace(base, **kw)


def px4_cm(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def isclose(a: float, b: float, tol: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= tol
