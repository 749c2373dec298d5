"""One port for the whole swarm, and a second ground station alongside (issue 15), on loopback.

The emulator serves its five vehicles behind one port (``PortPlan.one_port``: PX4 on UDP,
ArduPilot on TCP, as ``mavlink-router`` presents a swarm); ``fly`` connects to it with one ``--connect`` URL and
forwards everything to a listener standing in for QGroundControl, which asks vehicle 2 for a
parameter through the forward (``--forward-commands``) and gets vehicle 2's answer.
"""

from __future__ import annotations

import asyncio
import json
import random
import struct
from dataclasses import replace

import pytest

from sitl_bridge.bridge import Bridge
from sitl_bridge.config import BridgeConfig, PortPlan
from sitl_bridge.mission_config import config_from_mission
from swarmgcs.mavlink.codec import Codec
from swarmgcs.runtime.app import FlyOptions, fly

pytestmark = pytest.mark.network

#: Wall s for each awaited event: heartbeats come at 1 Hz, so 10 s is a wide margin on a loaded box.
EVENT_TIMEOUT_S = 10.0


class FakeQGroundControl(asyncio.DatagramProtocol):
    """A UDP listener (as QGroundControl listens on 14550): what it hears, by system id."""

    def __init__(self, sysids: set[int], param: str) -> None:
        self.param = param
        self.codec = Codec(255, 190)  # QGroundControl's own ids
        self.transport: asyncio.DatagramTransport | None = None
        self.heartbeats: set[int] = set()
        self.everyone = asyncio.get_running_loop().create_future()
        self.answer = asyncio.get_running_loop().create_future()
        self.sysids = sysids
        self.peer = None
        self.answers: list[tuple[int, float]] = []

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.peer = addr
        for msg in self.codec.decode(data, datagram=True):
            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.heartbeats.add(msg.get_srcSystem())
                if self.heartbeats >= self.sysids and not self.everyone.done():
                    self.everyone.set_result(None)
            if msg.get_type() == "PARAM_VALUE" and msg.param_id.rstrip("\x00") == self.param:
                self.answers.append((msg.get_srcSystem(), msg.param_value))
                if not self.answer.done():
                    self.answer.set_result(None)

    def ask(self, sysid: int) -> None:
        assert self.transport is not None and self.peer is not None
        msg = self.codec.mav.param_request_read_encode(sysid, 1, self.param.encode(), -1)
        self.transport.sendto(self.codec.encode(msg), self.peer)


def _px4_int(value: float) -> int:
    """PX4 sends an INT32 parameter bytewise in PARAM_VALUE's float."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


@pytest.mark.parametrize(
    "personality,param,decode",
    [("px4", "MAV_SYS_ID", _px4_int), ("ardupilot", "MAV_SYSID", int)],  # UDP 14540; TCP 5760
)
def test_one_port_swarm_forwarded_to_a_second_gcs_whose_command_reaches_its_vehicle(
    mission, tmp_path, personality, param, decode
):
    offset = random.randrange(50, 90) * 100 + random.randrange(0, 50)
    clear = replace(mission, obstacles=replace(mission.obstacles, bands=()))

    async def run() -> None:
        loop = asyncio.get_running_loop()
        base = BridgeConfig(ports=PortPlan(offset=offset, one_port=True))
        bridge = Bridge(config_from_mission(clear, base, personality=personality))
        await bridge.start()
        (url,) = set(bridge.urls())  # one URL for all five
        qgc_transport, qgc = await loop.create_datagram_endpoint(
            lambda: FakeQGroundControl({1, 2, 3, 4, 5}, param), local_addr=("127.0.0.1", 0)
        )
        port = qgc_transport.get_extra_info("sockname")[1]
        options = FlyOptions(
            urls=(url,),
            forwards=(f"udpout:127.0.0.1:{port}",),
            forward_commands=True,
            out=tmp_path / "run",
            quiet=True,
            bus=False,
        )
        flight = asyncio.create_task(fly(clear, options))
        try:
            await asyncio.wait_for(qgc.everyone, EVENT_TIMEOUT_S)
            qgc.ask(2)
            await asyncio.wait_for(qgc.answer, EVENT_TIMEOUT_S)
        finally:
            flight.cancel()
            try:
                await flight
            except asyncio.CancelledError:
                pass
            qgc_transport.close()
            await bridge.stop()
        assert qgc.heartbeats >= {1, 2, 3, 4, 5}
        # vehicle 2 answered, the others ignored what was not theirs
        assert {src for src, _ in qgc.answers} == {2}
        assert decode(qgc.answers[0][1]) == 2

    asyncio.run(run())
    events = [json.loads(line) for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    assert events[0]["kind"] == "start" and events[0]["sysids"] == [1, 2, 3, 4, 5]
    assert events[-1]["kind"] == "end" and events[-1]["forward"] == {"passed": 1, "dropped": 0}
    for vid in range(1, 6):  # one tlog per vehicle, though they shared a link
        assert (tmp_path / "run" / f"vehicle{vid}.tlog").stat().st_size > 0
