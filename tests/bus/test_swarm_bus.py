"""SwarmBus: one call per tick for the whole swarm (simulator, single-process ground station)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from swarmgcs.bus.swarm_bus import SwarmBus
from swarmgcs.bus.zenoh_bus import ZenohConfig, open_session
from swarmgcs.core.consensus import formation_consensus

from .helpers import assert_loopback_only, free_port, wait_until

# The tunnel mission's cross (ids 1..5, UAV 3 leads): offsets from the leader, metres.
OFFSETS = np.array([[0, 0, 8], [0, -8, 0], [0, 0, 0], [0, 0, -8], [0, 8, 0]], float)


def test_held_formation_gives_zero_consensus_and_a_displaced_vehicle_is_pulled_back(mission):
    assert [v.id for v in mission.vehicles] == [1, 2, 3, 4, 5]
    bus = SwarmBus.in_memory(mission, np.random.default_rng(0))
    p = OFFSETS + [30.0, 0.0, 20.0]
    v = np.zeros((5, 3))
    for k in range(10):
        tick = bus.step(0.02 * k, p, v, leader_index=2)
    assert tick.topology.adjacency.sum() == 20 and tick.valid.sum() >= 12  # 15 % loss, 0.5 s stale
    f = bus.consensus(tick, p, v, OFFSETS, 1.0, 0.5, leader_index=2)
    np.testing.assert_allclose(f, 0.0, atol=1e-5)  # float32 on the wire
    p2 = p.copy()
    p2[0] += [0.0, 0.0, 2.0]  # UAV 1 drifts 2 m up
    for k in range(10, 40):
        tick = bus.step(0.02 * k, p2, v, leader_index=2)
    f = bus.consensus(tick, p2, v, OFFSETS, 1.0, 0.0, leader_index=2)
    assert tick.valid[0].sum() == 4
    np.testing.assert_allclose(f[0], [0.0, 0.0, -2.0 * 4], atol=1e-4)  # four neighbours pull it down
    np.testing.assert_allclose(f[2], 0.0)  # the leader does not listen
    assert f[1][2] == pytest.approx(2.0, abs=1e-4)  # the others are pulled toward it a little
    # With everything valid the result is the true-state consensus of the leader-less graph.
    a = tick.topology.adjacency.copy()
    a[2] = False
    np.testing.assert_allclose(f, formation_consensus(p2, v, OFFSETS, a, 1.0, 0.0), atol=1e-4)


def test_topology_is_re_evaluated_on_the_period(mission):
    bus = SwarmBus.in_memory(mission, np.random.default_rng(1))
    p = OFFSETS + [30.0, 0.0, 20.0]
    far = OFFSETS * 3.0 + [30.0, 0.0, 20.0]  # 24 m arms: range splits the swarm
    changes = []
    for k in range(0, 220):
        t = 0.1 * k
        tick = bus.step(t, p if t < 5.0 else far, np.zeros((5, 3)), leader_index=2)
        if tick.topology_changed:
            changes.append((round(t, 2), tick.topology.relayed.any()))
    assert changes == [(0.0, False), (10.0, True), (20.0, True)]
    # Every link is 24 m or more: no range links; relays make a star on the leader (λ₂ = 1).
    assert tick.topology.lambda2_range == pytest.approx(0.0, abs=1e-12)
    assert tick.topology.lambda2 == pytest.approx(1.0)
    assert tick.topology.relayed[2].sum() == 4


@pytest.mark.network
def test_zenoh_swarm_bus_in_one_ground_station_session(mission):
    cfg = ZenohConfig(listen_endpoints=(f"tcp/127.0.0.1:{free_port()}",))
    assert_loopback_only(cfg)
    session = open_session(cfg)
    t0 = time.monotonic()
    clock = lambda: time.monotonic() - t0  # noqa: E731
    bus = SwarmBus.zenoh(mission, session, clock)
    p = OFFSETS + [30.0, 0.0, 20.0]
    try:

        def ticked():
            tick = bus.step(clock(), p, np.zeros((5, 3)), leader_index=2)
            return tick.valid.sum() == 20

        assert wait_until(ticked, 5.0, 0.02)
        topo = bus.endpoints[0].latest_topology()
        assert topo is not None and topo.ids == (1, 2, 3, 4, 5) and topo.adjacency.sum() == 20
    finally:
        bus.close()
        session.close()
