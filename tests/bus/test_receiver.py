"""The receiver's bookkeeping: latest per neighbour, ages, and every kind of drop counted."""

from __future__ import annotations

import numpy as np

from swarmgcs.bus.codec import VehicleState, encode_state, swarm_id
from swarmgcs.bus.receiver import StateReceiver, Verdict

SW = swarm_id("tunnel")
IDS = (1, 2, 3)


def st(vid, seq, t, x=0.0):
    return encode_state(SW, VehicleState(vid, seq, t, (x, 0, 0), (1.0, 0, 0), leader=vid == 3))


def test_latest_sample_per_neighbour_with_age_in_mission_order():
    r = StateReceiver(SW, own_id=1, stale_s=0.5)
    assert r.ingest(st(3, 0, 1.00, 5.0), 1.01) is Verdict.ACCEPTED
    assert r.ingest(st(2, 0, 1.00, 2.0), 1.01) is Verdict.ACCEPTED
    assert r.ingest(st(3, 1, 1.02, 6.0), 1.03) is Verdict.ACCEPTED
    tab = r.table(IDS, now_s=1.10)
    assert tab.ids == IDS
    np.testing.assert_array_equal(tab.valid, [False, True, True])  # own row never valid
    np.testing.assert_allclose(tab.p_m[1:, 0], [2.0, 6.0])
    np.testing.assert_allclose(tab.age_s[1:], [0.10, 0.08])
    assert np.isnan(tab.p_m[0]).all()
    np.testing.assert_array_equal(tab.leader, [False, False, True])
    np.testing.assert_array_equal(tab.seq, [-1, 0, 1])


def test_every_drop_is_counted_by_reason():
    r = StateReceiver(SW, own_id=1, stale_s=0.5)
    assert r.ingest(st(2, 5, 1.0), 1.0) is Verdict.ACCEPTED
    assert r.ingest(st(2, 5, 1.0), 1.0) is Verdict.DUPLICATE
    assert r.ingest(st(2, 4, 0.98), 1.01) is Verdict.OUT_OF_ORDER
    assert r.ingest(st(2, 9, 1.0), 1.6) is Verdict.STALE  # 0.6 s old on arrival
    assert r.ingest(st(1, 0, 1.0), 1.0) is Verdict.OWN
    assert r.ingest(b"\x00" * 71, 1.0) is Verdict.MALFORMED
    assert r.ingest(st(2, 6, 1.0)[:2] + b"\x07" + st(2, 6, 1.0)[3:], 1.0) is Verdict.UNKNOWN_VERSION
    assert (
        r.ingest(encode_state(swarm_id("grid25"), VehicleState(2, 6, 1.0, (0, 0, 0), (0, 0, 0))), 1.0)
        is Verdict.FOREIGN_SWARM
    )
    c = r.counts
    assert (
        c.accepted,
        c.duplicate,
        c.out_of_order,
        c.stale,
        c.own,
        c.malformed,
        c.unknown_version,
        c.foreign_swarm,
    ) == (1, 1, 1, 1, 1, 1, 1, 1)
    assert c.dropped == 7
    assert r.latest()[2].seq == 5  # none of the drops replaced the held sample


def test_held_sample_goes_stale_in_the_table():
    r = StateReceiver(SW, own_id=None, stale_s=0.5)
    r.ingest(st(2, 0, 1.0), 1.0)
    assert r.table(IDS, 1.5).valid[1]
    assert not r.table(IDS, 1.51).valid[1]


def test_a_restarted_sender_is_taken_once_its_old_sample_is_stale():
    r = StateReceiver(SW, own_id=1, stale_s=0.5)
    r.ingest(st(2, 1000, 1.0), 1.0)
    assert r.ingest(st(2, 0, 1.2), 1.2) is Verdict.OUT_OF_ORDER  # the old one is still fresh
    assert r.ingest(st(2, 0, 2.0), 2.0) is Verdict.ACCEPTED  # counts from 0 again after a restart
    assert r.latest()[2].seq == 0


def test_observer_keeps_everyone():
    r = StateReceiver(SW, own_id=None, stale_s=0.5)
    for vid in IDS:
        r.ingest(st(vid, 0, 0.0), 0.0)
    assert r.table(IDS, 0.0).valid.all()
