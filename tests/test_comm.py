"""The simulator's radio for consensus (core/comm.py, §3.3.2) and consensus through it (issue 13)."""

from dataclasses import replace

import numpy as np
import pytest

from swarmgcs.core.aetipc import AetipcParams
from swarmgcs.core.comm import (
    CommPlan,
    DelayModel,
    Received,
    comm_draws,
    comm_init,
    comm_step,
    consensus_input,
    received,
)
from swarmgcs.core.dynamics import point_mass_step
from swarmgcs.core.swarm import SwarmPlan, swarm_init, swarm_step

DT = 0.02  # the mission's 50 Hz control tick


def _plan(delay_distance_s: float = 0.01, delay_jitter_s: float = 0.005, **kw) -> CommPlan:
    base = dict(
        range_m=20.0,
        loss=0.15,
        delay=DelayModel(0.01, delay_distance_s, delay_jitter_s, 20.0),
        topology_period_s=10.0,
        keep_connected=False,
        stale_s=0.5,
        dt_s=DT,
        seed=7,
    )
    base.update(kw)
    return CommPlan(**base)  # type: ignore[arg-type]


def _cross() -> np.ndarray:
    """Five vehicles 8 m apart (the cross), all within 20 m of each other."""
    return np.array([[0, 0, 20], [0, 8, 20], [0, -8, 20], [0, 0, 28], [0, 0, 12]], float)


def _run(plan: CommPlan, p_of_t, ticks: int, v=None):
    state = comm_init((5,), plan)
    v = np.zeros((5, 3)) if v is None else v
    for k in range(ticks):
        t = k * DT
        state = comm_step(state, plan, p_of_t(t), v, t, comm_draws(plan.seed, state.k, (5, 5)))
    return state


def test_loses_about_the_configured_fraction_with_a_seeded_generator():
    plan = _plan()
    state = _run(plan, lambda t: _cross(), 400)
    offered = state.counts.offered.sum()
    assert offered == 400 * 20  # every ordered pair of 5, every tick
    rate = state.counts.lost.sum() / offered
    assert abs(rate - 0.15) < 0.015  # 3.7 σ of a binomial over 8000 samples
    again = _run(plan, lambda t: _cross(), 400)
    assert np.array_equal(again.counts.lost, state.counts.lost)  # same seed, same losses
    other = _run(plan._replace(seed=8), lambda t: _cross(), 400)
    assert not np.array_equal(other.counts.lost, state.counts.lost)


def test_never_delivers_out_of_range():
    """Vehicle 4 flies off at 10 m/s from t = 2 s: once past 20 m from a neighbour nothing more
    of it arrives there, though the 10 s graph still links them (range is checked per sample)."""

    def p_of_t(t):
        p = _cross()
        p[4, 0] += 10.0 * max(0.0, t - 2.0)
        return p

    plan = _plan(loss=0.0)
    state = comm_init((5,), plan)
    for k in range(250):  # 5 s: the graph of t = 0 stays in use
        t = k * DT
        p = p_of_t(t)
        before = state.rx_t
        state = comm_step(state, plan, p, np.zeros((5, 3)), t, comm_draws(plan.seed, state.k, (5, 5)))
        for i, j in np.argwhere(state.rx_t != before):  # what arrived this tick, and when it left
            q = p_of_t(float(state.rx_t[i, j]))
            assert np.linalg.norm(q[i] - q[j]) <= 20.0
    assert state.adjacency[0, 4] and state.adjacency[4, 0]  # still linked in the graph in use
    assert state.counts.out_of_range[0, 4] > 0
    # 0 → 4 is √(8² + x²): 20 m at x = 18.3 m, t = 3.83 s; nothing measured after that arrives
    assert 3.78 < state.rx_t[0, 4] <= 2.0 + np.sqrt(20.0**2 - 8.0**2) / 10.0
    # never in range (a far sixth vehicle, no relays): never heard
    plan6 = _plan(loss=0.0)
    p6 = np.vstack([_cross(), [[100.0, 0, 20]]])
    s6 = comm_init((6,), plan6)
    for k in range(50):
        s6 = comm_step(s6, plan6, p6, np.zeros((6, 3)), k * DT, comm_draws(1, k, (6, 6)))
    assert np.isneginf(s6.rx_t[:5, 5]).all() and np.isneginf(s6.rx_t[5, :5]).all()
    assert np.isfinite(s6.rx_t[0, 1])


def test_delivers_with_the_delay_model():
    """τ = τ_base + α·d/r + β·ξ: 8 m links with α = 0.025 s and no jitter take 0.02 s, 16 m ones
    0.03 s; a sample is held from the first tick at or after its arrival."""
    plan = _plan(loss=0.0, delay_distance_s=0.025, delay_jitter_s=0.0)
    v = np.zeros((5, 3))
    v[:, 0] = 3.0  # a moving swarm, so the held position says when it was measured

    def p_of_t(t):
        return _cross() + v * t

    state = _run(plan, p_of_t, 100, v)
    t = 99 * DT
    # 0 → 1 is 8 m: τ = 0.01 + 0.025·0.4 = 0.02 s, held one tick later; 1 → 2 is 16 m: 0.03 s, two ticks
    assert state.rx_t[0, 1] == pytest.approx(t - DT)
    assert state.rx_t[1, 2] == pytest.approx(t - 2 * DT)
    np.testing.assert_allclose(state.rx_p[1, 2], p_of_t(t - 2 * DT)[2])
    table = received(state, plan, t)  # carried forward by the age: where it is now
    np.testing.assert_allclose(table.p_m[1, 2], p_of_t(t)[2], atol=1e-12)
    assert table.valid[1, 2] and not table.valid[1, 1]


def test_refreshes_the_topology_every_ten_seconds():
    """Vehicle 4 starts 40 m away and is within range from t = 3 s; it is heard only after the
    graph is re-evaluated at t = 10 s, and the evaluations fall at 0, 10, 20 s."""

    def p_of_t(t):
        p = _cross()
        if t < 3.0:
            p[4, 0] += 40.0
        return p

    plan = _plan(loss=0.0)
    state = comm_init((5,), plan)
    heard_at, refreshes = None, []
    for k in range(1100):
        t = k * DT
        before = state.next_topology_s
        state = comm_step(state, plan, p_of_t(t), np.zeros((5, 3)), t, comm_draws(plan.seed, state.k, (5, 5)))
        if state.next_topology_s != before:
            refreshes.append(round(t, 6))
        if heard_at is None and np.isfinite(state.rx_t[0, 4]):
            heard_at = t
    assert refreshes == [0.0, 10.0, 20.0]
    assert heard_at is not None and 10.0 <= heard_at <= 10.0 + 3 * DT


def test_consensus_with_received_states_pulls_a_displaced_follower_to_its_slot():
    """Everyone in its slot but follower 1, 1 m off to the left: through the radio (no loss),
    follower 1's F_consensus points back to its slot; the leader's is zero (it does not listen)."""
    plan = _plan(loss=0.0)
    offsets = _cross() - _cross()[0]
    p = _cross().copy()
    p[1, 1] += 1.0
    state = _run(plan, lambda t: p, 10)
    f = consensus_input(p, np.zeros((5, 3)), offsets, 0, 1.0, 0.5, received(state, plan, 9 * DT))
    assert f[1, 1] < -0.5 and abs(f[1, 0]) < 1e-9 and abs(f[1, 2]) < 1e-9
    np.testing.assert_array_equal(f[0], 0.0)
    # the same with nothing fresh: no term at all
    stale = received(state, plan, 9 * DT + 1.0)
    f0 = consensus_input(p, np.zeros((5, 3)), offsets, 0, 1.0, 0.5, stale)
    np.testing.assert_array_equal(f0, 0.0)
    # with every state exact, the received form equals the full-knowledge one
    exact = Received(np.broadcast_to(p, (5, 5, 3)), np.zeros((5, 5, 3)), ~np.eye(5, dtype=bool))
    np.testing.assert_allclose(consensus_input(p, np.zeros((5, 3)), offsets, 0, 1.0, 0.5, exact), f)


@pytest.fixture(scope="module")
def bare(mission):
    """The tunnel without avoidance, and its plan (built once: building takes most of a second)."""
    m = replace(mission, avoidance=replace(mission.avoidance, enabled=False))
    p = np.array([v.staging_m for v in m.vehicles], dtype=float)
    return m, SwarmPlan.build(m, m.build_world(42), p[m.leader_index])


def _fly(bare, k_c: float, comm: CommPlan | None, ticks: int = 150):
    base, plan = bare
    m = replace(base, gains=replace(base.gains, k_c=k_c))
    plan = replace(plan, mission=m, params=AetipcParams.from_mission(m), comm=comm)
    p = np.array([v.staging_m for v in m.vehicles], dtype=float)
    v = np.zeros_like(p)
    state = swarm_init(len(p), plan)
    held = []
    for k in range(ticks):
        state, tick = swarm_step(state, plan, p, v, k * m.dt_s)
        held.append(tick.held_mps2.copy())
        p, v = point_mass_step(p, v, tick.held_mps2, m.dt_s, m.limits.v_max_mps, m.limits.a_max_mps2)
    return np.array(held), p, state


def test_k_c_zero_flies_the_flight_without_consensus_to_the_bit(bare):
    radio = CommPlan.from_mission(bare[0], 42)
    held0, p0, s0 = _fly(bare, 0.0, None)
    held1, p1, s1 = _fly(bare, 0.0, radio)
    assert np.array_equal(held0, held1) and np.array_equal(p0, p1)
    assert s1.comm is None  # the radio is not even stepped
    held2, p2, s2 = _fly(bare, 1.0, radio)
    assert not np.array_equal(held0, held2)  # the term does act when on
    assert s2.comm is not None and s2.comm.counts.lost.sum() > 0
    held3, p3, _ = _fly(bare, 1.0, radio)
    assert np.array_equal(held2, held3)  # and deterministically


def test_an_agent_uses_only_fresh_bus_samples():
    """Agent mode (issue 13): the table is the bus's states as received; a vehicle whose sample is
    stale counts for nothing, wherever it was last heard; a fresh one pulls as in the full case."""
    from swarmgcs.flight.agent import heard_over_bus

    offsets = _cross() - _cross()[0]
    p = _cross().copy()
    p[1, 1] += 1.0
    v = np.zeros((5, 3))
    valid = np.array([True, False, True, False, True])  # vehicle 3 stale (and 1 is the agent itself)
    far = p.copy()
    far[3] += [50.0, -30.0, 7.0]
    f = consensus_input(p, v, offsets, 0, 1.0, 0.5, heard_over_bus(p, v, valid))
    f_far = consensus_input(far, v, offsets, 0, 1.0, 0.5, heard_over_bus(far, v, valid))
    np.testing.assert_array_equal(f[1], f_far[1])
    assert f[1, 1] < -0.5  # the displaced agent is still pulled back by the fresh ones
    f_all = consensus_input(p, v, offsets, 0, 1.0, 0.5, heard_over_bus(p, v, np.ones(5, bool)))
    np.testing.assert_allclose(f_all, consensus_input(p, v, offsets, 0, 1.0, 0.5, None))


def test_a_batch_of_swarms_gets_what_each_gets_alone():
    """The leading batch axis (the batched simulator's): two swarms stepped as one, each with its
    own seed's draws, hold exactly what each holds when stepped alone."""
    plan = _plan(keep_connected=True)
    p = np.stack([_cross(), _cross() * [1.0, 3.0, 1.0]])  # the second wider: 1 and 2 need relays
    v = np.zeros((2, 5, 3))
    both = comm_init((2, 5), plan)
    alone = [comm_init((5,), plan), comm_init((5,), plan)]
    for k in range(60):
        t = k * DT
        draws = [comm_draws(s, k, (5, 5)) for s in (3, 4)]
        both = comm_step(both, plan, p, v, t, np.stack(draws))
        alone = [comm_step(alone[b], plan, p[b], v[b], t, draws[b]) for b in range(2)]
    for b in range(2):
        np.testing.assert_array_equal(both.rx_t[b], alone[b].rx_t)
        np.testing.assert_array_equal(both.rx_p[b], alone[b].rx_p)
        np.testing.assert_array_equal(both.adjacency[b], alone[b].adjacency)
    assert alone[1].relayed.any() and not alone[0].relayed.any()
