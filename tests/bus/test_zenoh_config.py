"""Zenoh configuration (issue 6 part 3): loopback only, scouting off, in every default."""

from __future__ import annotations

import pytest

from swarmgcs.bus.zenoh_bus import ZenohConfig, build_zenoh_config, zenoh_config_entries
from swarmgcs.errors import BusError
from swarmgcs.mission.schema import BusConfig

from .helpers import assert_loopback_only, loopback_configs, read_json


@pytest.mark.network  # loopback_configs binds 127.0.0.1 sockets to find free ports
def test_every_default_is_loopback_only_with_scouting_off(mission):
    for cfg in (
        ZenohConfig(),
        ZenohConfig.from_config(BusConfig()),
        ZenohConfig.from_config(mission.bus),
        *loopback_configs(3),
    ):
        assert_loopback_only(cfg)
    assert ZenohConfig().connect_endpoints == () and mission.bus.connect_endpoints == ()


def test_entries_are_what_the_config_holds():
    cfg = ZenohConfig("peer", ("tcp/127.0.0.1:40001",), ("tcp/127.0.0.1:40002",))
    zc = build_zenoh_config(cfg)
    for key, value in zenoh_config_entries(cfg).items():
        assert read_json(zc, key) == value


def test_a_router_endpoint_for_swarms_across_machines():
    cfg = ZenohConfig().with_overrides(connect=("tcp/10.0.0.2:7447",))
    zc = build_zenoh_config(cfg)
    assert read_json(zc, "connect/endpoints") == ["tcp/10.0.0.2:7447"]
    assert read_json(zc, "mode") == "peer"
    assert read_json(zc, "listen/endpoints") == ["tcp/127.0.0.1:0"]  # still not listening outside
    assert read_json(zc, "scouting/multicast/enabled") is False
    lst = cfg.with_overrides(listen=("tcp/192.168.1.5:7448",))
    assert lst.listen_endpoints == ("tcp/192.168.1.5:7448",) and lst.connect_endpoints == cfg.connect_endpoints


@pytest.mark.parametrize("bad", ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "udp/0.0.0.0:1"])
def test_wildcard_listen_or_connect_is_refused(bad):
    with pytest.raises(BusError, match="wildcard"):
        ZenohConfig(listen_endpoints=(bad,))
    with pytest.raises(BusError, match="wildcard"):
        ZenohConfig(connect_endpoints=(bad,))


@pytest.mark.parametrize("bad", ["127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "serial//dev/tty"])
def test_malformed_endpoints_are_refused(bad):
    with pytest.raises(BusError, match="PROTO/HOST:PORT"):
        ZenohConfig(connect_endpoints=(bad,))


def test_only_peer_mode():
    with pytest.raises(BusError, match="peer"):
        ZenohConfig(mode="client")
