"""Loopback-only Zenoh sessions for the bus tests."""

from __future__ import annotations

import json
import time
from collections.abc import Callable

from swarmgcs.bus.zenoh_bus import ZenohConfig, build_zenoh_config, open_session
from swarmgcs.runtime.local_swarm import free_port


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
