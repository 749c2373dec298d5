"""The channel model on the in-memory bus: measured loss, the §3.3.2 delay model, determinism,
topology gating."""

from __future__ import annotations

import numpy as np
import pytest

from swarmgcs.bus.channel import Channel, DelayModel
from swarmgcs.bus.codec import VehicleState, encode_state
from swarmgcs.bus.memory import InMemoryNetwork
from swarmgcs.bus.receiver import stack_tables
from swarmgcs.bus.topology import evaluate_topology
from swarmgcs.core.consensus import formation_consensus_received
from swarmgcs.errors import BusError
from swarmgcs.mission.schema import CommunicationConfig

IDS = (1, 2, 3, 4, 5)
CROSS = np.array([[0, 8, 0], [0, -8, 0], [0, 0, 0], [0, 0, 8], [0, 0, -8]], float) + [
    40.0,
    0.0,
    20.0,
]
DT = 0.02


def fly(net, ticks, p=CROSS, t0=0.0):
    v = np.tile([1.5, 0.0, 0.0], (5, 1))
    tables = []
    for k in range(ticks):
        t = t0 + k * DT
        tables = net.exchange(t, p + v * t, v, leader_index=2)
    return tables


def test_measured_loss_at_15_percent_is_within_12_to_18_percent():
    # 5 vehicles × 4 links × 400 ticks = 8000 link samples: σ of the rate ≈ 0.4 %, the band is ±7.5σ.
    net = InMemoryNetwork("tunnel", IDS, loss=0.15, delay=DelayModel(), rng=np.random.default_rng(2026))
    fly(net, 400)
    offered = sum(net.endpoint(i).channel_counts.offered for i in IDS)
    lost = sum(net.endpoint(i).channel_counts.lost for i in IDS)
    assert offered == 8000
    assert 0.12 <= lost / offered <= 0.18
    for i in IDS:  # and per vehicle, 1600 samples each (σ ≈ 0.9 %)
        assert 0.12 <= net.endpoint(i).channel_counts.loss_rate <= 0.18


def test_the_loss_rate_follows_the_configured_value():
    for loss in (0.0, 0.5):
        net = InMemoryNetwork("tunnel", IDS, loss=loss, delay=None, rng=np.random.default_rng(1))
        fly(net, 200)
        rate = np.mean([net.endpoint(i).channel_counts.loss_rate for i in IDS])
        assert abs(rate - loss) < 0.03


def test_delays_follow_the_basic_model():
    dm = DelayModel(base_s=0.01, distance_s=0.01, jitter_s=0.005, range_m=20.0)
    net = InMemoryNetwork("tunnel", IDS, loss=0.0, delay=dm, rng=np.random.default_rng(5), record_delays=True)
    fly(net, 300)
    rec = np.array([d for i in IDS for d in net.endpoint(i).inbox.delays])
    d_ij, tau = rec[:, 2], rec[:, 3]
    floor = 0.01 + 0.01 * d_ij / 20.0
    xi = (tau - floor) / 0.005  # must be U(0, 1)
    assert xi.min() >= 0.0 and xi.max() < 1.0
    assert abs(xi.mean() - 0.5) < 0.02 and abs(xi.var() - 1 / 12) < 0.01
    # Deciles of ξ against U(0, 1) (6000 samples: each decile ≈ 600 ± 23).
    counts = np.histogram(xi, bins=10, range=(0, 1))[0]
    assert counts.min() > 500 and counts.max() < 700
    # Longer links are slower: the 16 m opposite arms against the 8 m links to the leader.
    assert tau[np.isclose(d_ij, 16.0)].mean() - tau[np.isclose(d_ij, 8.0)].mean() == pytest.approx(0.004, abs=5e-4)


def test_a_sample_reaches_the_table_after_its_delay_and_no_sooner():
    dm = DelayModel(base_s=0.01, distance_s=0.01, jitter_s=0.0, range_m=20.0)
    net = InMemoryNetwork("tunnel", (1, 2), loss=0.0, delay=dm, rng=np.random.default_rng(0))
    a, b = net.endpoint(1), net.endpoint(2)
    b.publish_now(0.0, (10.0, 0, 0), (0, 0, 0))
    a.publish_now(0.0, (0.0, 0, 0), (0, 0, 0))
    # b published before a's position was known to a's inbox (link length 0): τ = 0.01 s.
    assert not a.neighbours(0.0099).valid[1]
    assert a.neighbours(0.0100).valid[1]
    # Now both positions are known: 10 m apart, τ = 0.01 + 0.01·10/20 = 0.015 s.
    b.publish_now(1.0, (10.0, 0, 0), (0, 0, 0))
    assert a.neighbours(1.0149).seq[1] == 0
    tab = a.neighbours(1.015)
    assert tab.seq[1] == 1 and tab.age_s[1] == pytest.approx(0.015)


def test_enhanced_delay_adds_the_wall_multipath_term():
    dm = DelayModel(
        base_s=0.01,
        distance_s=0.01,
        jitter_s=0.005,
        range_m=20.0,
        enhanced=True,
        wall_s=0.005,
        wall_decay_per_m=0.5,
        osc_per_m=0.25,
    )
    # d = 1 m: sin(2π·0.25·1) = 1; d_wall = 2 m: exp(−1) → +0.005·0.3679
    assert float(dm.delay_s(1.0, 0.5, 2.0)) == pytest.approx(0.01 + 0.0005 + 0.0025 + 0.005 * np.exp(-1.0))
    # d = 3 m: sin = −1, at the wall (d_wall = 0): −0.005, still ≥ 0
    assert float(dm.delay_s(3.0, 0.0, 0.0)) == pytest.approx(0.01 + 0.0015 - 0.005)
    assert float(DelayModel(enhanced=False).delay_s(1.0, 0.5, 0.0)) == pytest.approx(0.0130)
    assert float(dm.delay_s(1.0, 0.5, 2.0, relayed=True)) == pytest.approx(float(dm.delay_s(1.0, 0.5, 2.0)) + 0.01)


def test_enhanced_model_on_the_bus_uses_the_nearer_wall():
    dm = DelayModel(jitter_s=0.0, enhanced=True)
    net = InMemoryNetwork(
        "tunnel",
        (1, 2),
        delay=dm,
        rng=np.random.default_rng(0),
        record_delays=True,
        wall_distance=lambda p: 15.0 - np.abs(p[:, 1]),
    )  # walls at y = ±15
    a, b = net.endpoint(1), net.endpoint(2)
    a.publish_now(0.0, (0.0, 14.0, 0), (0, 0, 0))  # 1 m from the wall
    b.publish_now(0.0, (1.0, 14.0, 0), (0, 0, 0))  # 1 m away along the wall
    a.neighbours(1.0)
    ((_, _, d_ij, tau),) = a.inbox.delays
    assert d_ij == pytest.approx(1.0)
    assert tau == pytest.approx(0.01 + 0.0005 + 0.005 * np.exp(-0.5) * 1.0)


def test_delay_model_from_the_mission_section():
    dm = DelayModel.from_config(CommunicationConfig(delay_model="enhanced", delay_distance_s=0.02))
    assert dm.enhanced and dm.distance_s == 0.02 and dm.base_s == 0.01 and dm.range_m == 20.0


def test_same_seed_same_tables_and_consensus_other_seed_differs():
    def run(seed):
        net = InMemoryNetwork("tunnel", IDS, loss=0.15, delay=DelayModel(), rng=np.random.default_rng(seed))
        return fly(net, 120)

    a, b, c = run(11), run(11), run(12)
    assert all(x.same_as(y) for x, y in zip(a, b, strict=True))
    assert not all(x.same_as(y) for x, y in zip(a, c, strict=True))
    v = np.tile([1.5, 0.0, 0.0], (5, 1))
    f = [formation_consensus_received(CROSS, v, CROSS, *stack_tables(t), np.ones((5, 5)), 1.0, 0.5) for t in (a, b)]
    np.testing.assert_array_equal(f[0], f[1])


def test_a_link_outcome_does_not_depend_on_other_links():
    # Per-link generators: serving links in another order draws the same fate for each.
    ch1 = Channel(IDS, 0.3, DelayModel(), np.random.default_rng(9))
    ch2 = Channel(IDS, 0.3, DelayModel(), np.random.default_rng(9))
    links = [(s, r) for s in IDS for r in IDS if s != r]
    out1 = {(s, r): [ch1.transmit(s, r, 8.0) for _ in range(20)] for s, r in links}
    out2 = {(s, r): [ch2.transmit(s, r, 8.0) for _ in range(20)] for s, r in reversed(links)}
    assert out1 == out2


def test_topology_gates_who_hears_whom():
    p = np.array([[0, 0, 0], [5, 0, 0], [30, 0, 0], [60, 0, 0], [65, 0, 0]], float)
    net = InMemoryNetwork("tunnel", IDS)
    net.set_topology(evaluate_topology(p, 20.0, keep_connected=False))
    tabs = net.exchange(0.0, p, np.zeros((5, 3)))
    np.testing.assert_array_equal(
        np.stack([t.valid for t in tabs]),
        [[0, 1, 0, 0, 0], [1, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 1], [0, 0, 0, 1, 0]],
    )
    assert net.endpoint(3).channel_counts.unlinked == 4
    net.set_topology(evaluate_topology(p, 20.0, keep_connected=True))
    valid = np.stack([t.valid for t in net.exchange(0.02, p, np.zeros((5, 3)))])
    np.testing.assert_array_equal(valid, valid.T)
    assert valid[1, 2] and valid[2, 3]  # relays: 5→30 m (25 m) and 30→60 m (30 m)


def test_relayed_links_take_one_more_hop_of_delay():
    p = np.array([[0, 0, 0], [25, 0, 0]], float)
    dm = DelayModel(jitter_s=0.0)
    net = InMemoryNetwork("tunnel", (1, 2), delay=dm, rng=np.random.default_rng(0), record_delays=True)
    net.set_topology(evaluate_topology(p, 20.0, True))
    net.exchange(0.0, p, np.zeros((2, 3)))
    net.exchange(0.02, p, np.zeros((2, 3)))
    tau = net.endpoint(1).inbox.delays[-1][3]
    assert tau == pytest.approx(0.01 + 0.01 * 25 / 20 + 0.01)


def test_raw_injected_bytes_are_counted_by_every_receiver():
    net = InMemoryNetwork("tunnel", IDS)
    obs = net.observer()
    net.inject(b"junk", 0.0)
    net.inject(encode_state(12345, VehicleState(2, 0, 0.0, (0, 0, 0), (0, 0, 0))), 0.0)
    net.endpoint(1).neighbours(0.0)
    obs.neighbours(0.0)
    for ep in (net.endpoint(1), obs):
        assert ep.drops.malformed == 1 and ep.drops.foreign_swarm == 1 and ep.drops.accepted == 0


def test_lossy_network_without_a_generator_is_refused():
    with pytest.raises(BusError, match="Generator"):
        InMemoryNetwork("tunnel", IDS, loss=0.15)
    with pytest.raises(BusError):
        InMemoryNetwork("tunnel", IDS).endpoint(1).publish(VehicleState(2, 0, 0.0, (0, 0, 0), (0, 0, 0)))


def test_the_per_sample_delay_path_equals_the_vectorised_model():
    rng = np.random.default_rng(4)
    d, xi, dw = rng.uniform(0, 40, 200), rng.random(200), rng.uniform(-1, 10, 200)
    rel = rng.random(200) < 0.3
    for enhanced in (False, True):
        dm = DelayModel(enhanced=enhanced)
        vec = dm.delay_s(d, xi, dw, rel)
        one = [dm.delay_one_s(float(a), float(b), float(c), bool(r)) for a, b, c, r in zip(d, xi, dw, rel, strict=True)]
        np.testing.assert_allclose(one, vec, rtol=1e-12, atol=1e-15)
