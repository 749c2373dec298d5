"""The bus on Zenoh over loopback: same tables as in memory, an independent subscriber decodes
the documented layout, loss and delay emulated on receipt, the asyncio hand-off."""

from __future__ import annotations

import asyncio
import struct
import threading
import time

import numpy as np
import pytest

from swarmgcs.bus.channel import Channel, DelayModel
from swarmgcs.bus.codec import VehicleState, encode_state, state_key, swarm_id
from swarmgcs.bus.memory import InMemoryNetwork
from swarmgcs.bus.receiver import stack_tables
from swarmgcs.bus.topology import evaluate_topology
from swarmgcs.bus.zenoh_bus import ZenohBus
from swarmgcs.core.consensus import formation_consensus_received

from .helpers import open_mesh, wait_until

pytestmark = pytest.mark.network

IDS = (1, 2, 3, 4, 5)
CROSS = np.array([[0, 8, 0], [0, -8, 0], [0, 0, 0], [0, 0, 8], [0, 0, -8]], float) + [
    40.0,
    0.0,
    20.0,
]


class Clock:
    """A mission clock the test sets by hand (arrival stamps on Zenoh's threads read it)."""

    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


def probe(publish, heard, timeout_s: float = 10.0) -> bool:
    """Publish until ``heard()``: the sessions are connected and the subscriptions known."""
    return wait_until(lambda: (publish(), heard())[1], timeout_s, 0.02)


@pytest.fixture(scope="module")
def mesh():
    sessions = open_mesh(5)
    yield sessions
    for s in sessions:
        s.close()


def test_zenoh_and_in_memory_give_identical_tables_and_consensus(mesh):
    clock = Clock()
    zb = [ZenohBus(mesh[k], "tunnel", vid, IDS, clock, record_arrivals=True) for k, vid in enumerate(IDS)]
    mem = InMemoryNetwork("tunnel", IDS)
    rng = np.random.default_rng(3)

    # Wait until every receiver has heard every other vehicle's publisher (the mesh is up and each
    # subscription is known to each publishing session), with probes that leave the tables and the
    # accepted counts alone: samples 10 s old at clock 0, which every receiver drops as stale (a
    # late probe is dropped the same way). Receipt is the event, not a pause.
    def heard_every_other(b: ZenohBus, vid: int) -> bool:
        b.latest()  # drain the queue into the inbox, which records each arrival's sender
        assert b.inbox.arrivals is not None  # the inbox records arrivals in this test
        return {a[0] for a in b.inbox.arrivals} == set(IDS) - {vid}

    assert probe(
        lambda: [b.publish(VehicleState(vid, 0, -10.0, CROSS[0], (0, 0, 0))) for b, vid in zip(zb, IDS, strict=True)],
        lambda: all(heard_every_other(b, vid) for b, vid in zip(zb, IDS, strict=True)),
    )
    assert all(b.drops.accepted == 0 and not b.latest() for b in zb)
    ticks = 5
    for k in range(ticks):
        t = 1.0 + 0.02 * k
        clock.t_s = t
        p = CROSS + rng.normal(size=(5, 3))
        v = rng.normal(size=(5, 3))
        for j, vid in enumerate(IDS):
            s = VehicleState(vid, k, t, p[j], v[j], rng.normal(size=3), rng.normal(size=3), leader=j == 2)
            zb[j].publish(s)
            mem.endpoint(vid).publish(s)
    assert wait_until(lambda: all(b.latest() is not None and b.drops.accepted == 4 * ticks for b in zb), 5.0)
    now = 1.0 + 0.02 * ticks
    t_z = [b.neighbours(now) for b in zb]
    t_m = [mem.endpoint(vid).neighbours(now) for vid in IDS]
    assert all(a.same_as(b) for a, b in zip(t_z, t_m, strict=True))
    assert all(t.valid.sum() == 4 for t in t_z)
    f = [
        formation_consensus_received(CROSS, np.zeros((5, 3)), CROSS, *stack_tables(t), np.ones((5, 5)), 1.0, 0.5)
        for t in (t_z, t_m)
    ]
    np.testing.assert_array_equal(f[0], f[1])
    for b in zb:
        b.close()


def test_an_independent_subscriber_decodes_every_vehicle_at_the_rate(mesh):
    """One ground-station session carries all five vehicles at 50 Hz; a separate session with a
    plain Zenoh subscriber decodes the bytes with the documented layout, not with our codec.

    This one must stay real time (the claim is the rate), so it tolerates stalls by what it
    measures: the rate is the median gap between the samples' own send stamps (a stall widens a
    few gaps and cannot move the median), the end is the last sample's arrival (waited for, not
    slept on), and up to 5 % may be dropped by Zenoh's congestion control while its thread is
    not scheduled (a publisher never blocks the control loop); with two CPU burners on the
    2-core box it passed 3 of 3."""
    gcs, listener = mesh[0], mesh[1]
    got: dict[int, list[tuple[int, float, tuple]]] = {vid: [] for vid in IDS}
    lock = threading.Lock()

    def on_sample(sample):
        data = sample.payload.to_bytes()
        magic, version, kind, sid, vid, flags, seq, t_s = struct.unpack_from("<2sBBIHBId", data)
        p = struct.unpack_from("<3f", data, 23)
        assert (magic, version, kind, sid, len(data)) == (b"SG", 1, 1, swarm_id("tunnel"), 71)
        assert str(sample.key_expr) == f"swarmgcs/tunnel/uav/{vid}/state"
        with lock:
            got[vid].append((seq, t_s, p))

    sub = listener.declare_subscriber("swarmgcs/tunnel/uav/*/state", on_sample)
    t0 = time.monotonic()
    clock = lambda: time.monotonic() - t0  # noqa: E731
    buses = [ZenohBus(gcs, "tunnel", vid, IDS, clock) for vid in IDS]
    # Every publisher must know of the subscriber first, or its first samples go nowhere.
    assert probe(
        lambda: [b.publish_now(clock(), CROSS[0], (0, 0, 0)) for b in buses],
        lambda: all(got[vid] for vid in IDS),
    )
    first_seq = {b.vehicle_id: b._seq for b in buses}  # probes are below these and left out
    rate_hz, duration_s = 50.0, 1.0
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < duration_s:
        for j, b in enumerate(buses):
            b.publish_now(clock(), CROSS[j] + [0.1 * k, 0, 0], (5.0, 0, 0), leader=j == 2)
        k += 1
        time.sleep(max(0.0, start + k / rate_hz - time.monotonic()))  # deliberate: pace the sender at 50 Hz

    def last_arrived() -> bool:
        with lock:
            return all(got[vid] and got[vid][-1][0] == first_seq[vid] + k - 1 for vid in IDS)

    wait_until(last_arrived, 3.0)  # the last sample of each (if one was dropped: go on after 3 s)
    sub.undeclare()
    for j, vid in enumerate(IDS):
        run = [g for g in got[vid] if g[0] >= first_seq[vid]]
        seqs = [s for s, _, _ in run]
        # In order, none repeated; Zenoh's congestion control may drop one on a loaded box (the
        # publisher must never block the control loop), so allow 5 %.
        assert seqs == sorted(set(seqs)) and seqs[0] >= first_seq[vid] and seqs[-1] < first_seq[vid] + k
        assert len(seqs) >= 0.95 * k, (vid, len(seqs), k)
        ts = np.array([t for _, t, _ in run])
        assert abs(1.0 / np.median(np.diff(ts)) - rate_hz) < 5.0
        assert run[-1][2][1] == pytest.approx(CROSS[j][1])
    for b in buses:
        b.close()


def test_loss_emulated_on_zenoh_is_within_12_to_18_percent(mesh):
    """The emulated loss, drawn on receipt, is 15 % ± 4.6σ of 3000 samples.

    Stall-tolerant by flow control: the sender publishes 100 samples, then waits until the
    receiver has them all before the next 100 (at most 100 in flight, 7 kB), so Zenoh's
    congestion control, which drops what its queue cannot hold while its thread is not
    scheduled, drops none: every sample is offered to the emulated channel (asserted; it was
    90 % of them, with a 1 ms pause per 10 samples)."""
    clock = Clock()
    rx = ZenohBus(
        mesh[0],
        "tunnel",
        1,
        IDS,
        clock,
        channel=Channel(IDS, 0.15, DelayModel(), np.random.default_rng(8)),
        record_arrivals=True,
    )
    tx = ZenohBus(mesh[1], "tunnel", 2, IDS, clock)
    assert probe(lambda: tx.publish_now(0.0, (0, 0, 0), (0, 0, 0)), lambda: rx._q.qsize() > 0)
    # The probes' stragglers out of the way: a marker (stamped -1 s) sent after them arrives after
    # them; once the receiver has recorded its arrival (before the emulated loss), all are in.
    tx.publish_now(-1.0, (0, 0, 0), (0, 0, 0))
    assert wait_until(lambda: (rx.neighbours(0.0), any(a[1] == -1.0 for a in rx.inbox.arrivals))[1], 5.0)
    base = rx.channel_counts
    n = 3000  # σ of the rate ≈ 0.65 %: the band is ±4.6σ
    for k in range(1, n + 1):
        tx.publish_now(0.0, (5.0, 0, 0), (0, 0, 0))
        if k % 100 == 0:
            assert wait_until(lambda k=k: (rx.neighbours(0.0), rx.channel_counts.offered - base.offered >= k)[1], 10.0)
    c = rx.channel_counts
    offered, lost = c.offered - base.offered, c.lost - base.lost
    assert offered == n  # flow control: the transport dropped none
    assert 0.12 <= lost / offered <= 0.18
    rx.close()
    tx.close()


def test_delay_emulated_on_zenoh_holds_a_sample_until_its_time(mesh):
    """A sample is held until its send time plus the modelled delay τ (0.06 s), not released before.

    Stall-tolerant by mission time: the mission clock is set by hand (it was the wall clock), so
    a sample that Zenoh or this thread delivers late is still stamped as arriving when it was
    sent, and its release time is exactly send + τ whatever the host did meanwhile (with the
    wall clock, a delivery more than τ late would have been released late and failed)."""
    clock = Clock()
    clock.t_s = 1.0
    dm = DelayModel(base_s=0.05, distance_s=0.02, jitter_s=0.0, range_m=20.0)
    rx = ZenohBus(
        mesh[0],
        "tunnel",
        1,
        IDS,
        clock,
        channel=Channel(IDS, 0.0, dm, np.random.default_rng(0)),
        record_delays=True,
    )
    tx = ZenohBus(mesh[1], "tunnel", 2, IDS, clock)
    rx.publish_now(clock(), (0.0, 0, 0), (0, 0, 0))  # the receiver's own position, for the link length
    assert probe(lambda: tx.publish_now(clock(), (10.0, 0, 0), (0, 0, 0)), lambda: rx._q.qsize() > 0)
    # Take the warm-up samples out of the way: a marker sent after them arrives after them (one
    # publisher's samples keep their order), so once the newest marker is held every earlier
    # sample is in or lost. Markers are sent until one is held: Zenoh may drop a sample when its
    # thread is not scheduled (one CI run on the loaded box never saw a single marker in 5 s).
    markers: list = []

    def newest_marker_held() -> bool:
        latest = rx.latest()
        return 2 in latest and latest[2].seq == markers[-1].seq

    assert probe(lambda: markers.append(tx.publish_now(clock(), (10.0, 0, 0), (0, 0, 0))), newest_marker_held)
    sent_s = clock()
    s = tx.publish_now(sent_s, (10.0, 0, 0), (0, 0, 0))
    tau = 0.05 + 0.02 * 10 / 20  # 0.06 s
    assert wait_until(lambda: rx._q.qsize() > 0, 2.0)  # arrived (loopback: well under τ)
    assert rx.neighbours(sent_s + tau - 1e-6).seq[1] < s.seq  # still in the delay line
    tab = rx.neighbours(sent_s + tau + 1e-9)
    assert tab.seq[1] == s.seq and tab.age_s[1] == pytest.approx(tau, abs=1e-6)
    assert rx.inbox.delays[-1][3] == pytest.approx(tau)
    rx.close()
    tx.close()


def test_callbacks_only_enqueue_and_wake_the_asyncio_loop(mesh):
    async def main():
        loop = asyncio.get_running_loop()
        clock = Clock()
        rx = ZenohBus(mesh[0], "tunnel", 1, IDS, clock, loop=loop)
        tx = ZenohBus(mesh[1], "tunnel", 2, IDS, clock)
        threads = set()
        orig = rx._on_sample

        def spy(kind, sample):
            threads.add(threading.get_ident())
            orig(kind, sample)

        rx._on_sample = spy  # the subscriber looks it up per sample
        for _ in range(200):
            tx.publish_now(0.0, (1.0, 0, 0), (0, 0, 0))
            try:
                await asyncio.wait_for(rx.arrived.wait(), 0.05)
                break
            except TimeoutError:
                pass
        assert rx.arrived.is_set()
        # The callback ran on a Zenoh thread and left the receiver alone: nothing ingested yet.
        assert threads and threading.get_ident() not in threads
        assert rx.drops.accepted == 0 and rx.inbox.counts.offered == 0
        assert rx.neighbours(0.0).valid[1]  # the consumer drains on its own thread
        rx.close()
        tx.close()

    asyncio.run(main())


def test_topology_and_foreign_samples_over_zenoh(mesh):
    clock = Clock()
    a = ZenohBus(mesh[0], "tunnel", 3, IDS, clock)
    b = ZenohBus(mesh[1], "tunnel", 1, IDS, clock)
    p = np.array([[0, 0, 0], [5, 0, 0], [30, 0, 0], [60, 0, 0], [65, 0, 0]], float)
    topo = evaluate_topology(p, 20.0, True, seq=4, t_s=30.0)
    assert wait_until(lambda: (a.publish_topology(topo), b.latest_topology() is not None)[1], 10.0, 0.02)
    m = b.latest_topology()
    assert (m.seq, m.t_s, m.ids) == (4, 30.0, IDS) and m.lambda2 == pytest.approx(topo.lambda2)
    np.testing.assert_array_equal(m.adjacency, topo.adjacency)
    np.testing.assert_array_equal(m.relayed, topo.relayed)
    # Another swarm's bytes on our key, and junk, are counted and dropped.
    raw = mesh[0].declare_publisher(state_key("tunnel", 2))
    raw.put(encode_state(swarm_id("grid25"), VehicleState(2, 0, 0.0, (0, 0, 0), (0, 0, 0))))
    raw.put(b"\x01\x02")
    assert wait_until(lambda: (b.neighbours(0.0), b.drops.foreign_swarm == 1 and b.drops.malformed == 1)[1], 5.0)
    assert not b.neighbours(0.0).valid.any()
    raw.undeclare()
    a.close()
    b.close()
