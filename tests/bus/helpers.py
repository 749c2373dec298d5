"""Loopback-only Zenoh sessions for the bus tests."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Callable

from swarmgcs.bus.zenoh_bus import ZenohConfig, build_zenoh_config, open_session

# Ports other tools of this project (and PX4/ArduPilot SITL, Zenoh's default) use.
_AVOID = [(14540, 14600), (5760, 6100), (18570, 18600), (7447, 7447)]


def free_port() -> int:
    """A free TCP port on 127.0.0.1 outside the ranges other tests and SITL use."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if not any(lo <= port <= hi for lo, hi in _AVOID):
            return port


def loopback_configs(n: int) -> list[ZenohConfig]:
    """``n`` peers in a full mesh: each listens on its own loopback port and dials all earlier ones."""
    ports = [free_port() for _ in range(n)]
    return [
        ZenohConfig(
            "peer",
            (f"tcp/127.0.0.1:{ports[k]}",),
            tuple(f"tcp/127.0.0.1:{ports[j]}" for j in range(k)),
        )
        for k in range(n)
    ]


def read_json(zc, key: str):
    """A value of a ``zenoh.Config`` as Python (``get_json`` returns JSON text)."""
    return json.loads(zc.get_json(key))


def assert_loopback_only(cfg: ZenohConfig) -> None:
    """The generated ``zenoh.Config`` is a peer, scouting off, every endpoint on 127.0.0.1."""
    zc = build_zenoh_config(cfg)
    assert read_json(zc, "mode") == "peer"
    assert read_json(zc, "scouting/multicast/enabled") is False
    assert read_json(zc, "scouting/gossip/enabled") is False
    listen = read_json(zc, "listen/endpoints")
    connect = read_json(zc, "connect/endpoints")
    assert isinstance(listen, list) and listen, listen
    for e in listen + connect:
        assert e.startswith("tcp/127.0.0.1:"), e


def open_mesh(n: int):
    cfgs = loopback_configs(n)
    for c in cfgs:
        assert_loopback_only(c)
    return [open_session(c) for c in cfgs]


def wait_until(pred: Callable[[], bool], timeout_s: float = 5.0, step_s: float = 0.005) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return pred()
