"""The simulator's radio between the vehicles (article §3.3.2, Table 1) and the consensus input it
feeds (§2.3.8): what each vehicle i has last received from each j, tick by tick.

Pure: :func:`comm_step` takes a :class:`CommState` and this tick's true states and random draws
and returns the next state; :func:`comm_draws` makes the draws from the run's seed and the tick
count (its own stream, so turning the model on moves no other random number of the run).

The model, per ordered link j → i and control tick (every vehicle sends its state each tick):

- **topology** (Table 1: "topology change 10 s"): the range graph ``‖p_i − p_j‖ ≤ range_m`` of the
  true positions, made connected by relayed links if ``keep_connected``
  (:func:`~swarmgcs.core.topology.connect_components`), is evaluated on the first tick and then
  every ``topology_period_s`` of mission time; ``a_ij`` between refreshes is the graph in use.
- **range per message**: a sample leaves only over a link of the graph in use *and* within
  ``range_m`` at the moment it is sent (the radio's range is physical; the 10 s graph is who
  listens to whom), or over a relayed link (carried by a relay, one ``τ_base`` more).
- **loss**: Bernoulli, ``loss`` per sample and link (Table 1: 15 %), independent.
- **delay** (§3.3.2): ``τ = τ_base + α·d_ij/r_comm + β·ξ`` (+ ``γ·exp(−δ_w·d_wall)·sin(2π f_osc d_ij)``
  in the enhanced model, ``d_wall`` the smaller of the two vehicles'), ``+ τ_base`` over a relay;
  ``d_ij`` at the time of sending: :class:`DelayModel`, the bus's model too (:mod:`swarmgcs.bus.channel`).
- **delivery**: a sample is held from the tick it arrives (``t_send + τ ≤ t``); a vehicle keeps the
  newest-measured sample per sender (an older one arriving late is dropped, as the bus receiver
  does). Samples still in flight after ``horizon_s`` are dropped as late (none at Table 1's
  constants: τ ≤ 0.045 s on a 40 m relayed link, the horizon is 0.1 s).
- **staleness**: a held sample older than ``stale_s`` (the mission's ``bus.stale_s``) is not used.

Arrays: positions/velocities ``(..., N, 3)``; link arrays ``(..., N, N)`` with row i the receiver
and column j the sender; pending samples ``(..., D, N, ...)`` in a ring of ``D`` send ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmgcs.core.consensus import formation_consensus, formation_consensus_received
from swarmgcs.core.topology import connect_components
from swarmgcs.mission.schema import CommunicationConfig, Mission

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

COMM_STREAM = 13  # Reason: the number; keeps these draws apart from any other use of the seed
HORIZON_S = 0.1  # Reason: > 2× the longest Table-1 delay (0.045 s on a 40 m relayed link)


@dataclass(frozen=True)
class DelayModel:
    """Parameters of the §3.3.2 delay model (seconds, metres, 1/m)."""

    base_s: float = 0.01  #: τ_base, Table 1
    distance_s: float = 0.01  #: α: extra delay at the edge of range
    jitter_s: float = 0.005  #: β: width of the uniform jitter
    range_m: float = 20.0  #: r_comm, Table 1
    enhanced: bool = False  #: add the wall-multipath term
    wall_s: float = 0.005  #: γ: amplitude of the multipath term
    wall_decay_per_m: float = 0.5  #: δ_w
    osc_per_m: float = 0.25  #: f_osc, cycles per metre of link length

    @classmethod
    def from_config(cls, comm: CommunicationConfig) -> DelayModel:
        """The mission's ``communication`` section (Table 1, §3.3.2)."""
        return cls(
            comm.delay_base_s,
            comm.delay_distance_s,
            comm.delay_jitter_s,
            comm.range_m,
            comm.delay_model == "enhanced",
            comm.delay_wall_s,
            comm.wall_decay_per_m,
            comm.osc_per_m,
        )

    def delay_one_s(self, d_ij_m: float, xi: float, d_wall_m: float = math.inf, relayed: bool = False) -> float:
        """:meth:`delay_s` for one link, in plain floats (the per-sample path)."""
        tau = self.base_s + self.distance_s * d_ij_m / self.range_m + self.jitter_s * xi
        if self.enhanced:
            dw = max(d_wall_m, 0.0)
            tau += (
                self.wall_s * math.exp(-self.wall_decay_per_m * dw) * math.sin(2.0 * math.pi * self.osc_per_m * d_ij_m)
            )
        if relayed:
            tau += self.base_s
        return max(tau, 0.0)

    def delay_s(
        self,
        d_ij_m: ArrayLike,
        xi: ArrayLike,
        d_wall_m: ArrayLike = np.inf,
        relayed: ArrayLike = False,
    ) -> Array:
        """τ for link lengths ``d_ij_m``, jitter draws ``xi`` in [0, 1), wall distances (vectorised)."""
        d = np.asarray(d_ij_m, float)
        tau = self.base_s + self.distance_s * d / self.range_m + self.jitter_s * np.asarray(xi, float)
        if self.enhanced:
            dw = np.maximum(np.asarray(d_wall_m, float), 0.0)
            tau = tau + self.wall_s * np.exp(-self.wall_decay_per_m * dw) * np.sin(2.0 * np.pi * self.osc_per_m * d)
        tau = tau + self.base_s * np.asarray(relayed, bool)
        return np.maximum(tau, 0.0)


class CommPlan(NamedTuple):
    """The constants of the model (the mission's ``communication`` and ``bus`` sections)."""

    range_m: float
    loss: float
    delay: DelayModel  #: the §3.3.2 delay (the bus's channel flies the same model)
    topology_period_s: float
    keep_connected: bool
    stale_s: float
    dt_s: float
    seed: int  #: the run's seed (the draws' stream is ``(COMM_STREAM, seed, tick)``)

    @classmethod
    def from_mission(cls, m: Mission, seed: int) -> CommPlan:
        c = m.communication
        return cls(
            c.range_m,
            c.loss,
            DelayModel.from_config(c),
            c.topology_period_s,
            c.keep_connected,
            m.bus.stale_s,
            m.dt_s,
            int(seed),
        )

    @property
    def slots(self) -> int:
        """``D``: send ticks kept in flight (enqueue precedes delivery, so ``(D − 1)·dt ≥ horizon``)."""
        return int(math.ceil(HORIZON_S / self.dt_s - 1e-9)) + 1


class CommCounts(NamedTuple):
    """Per-link totals ``(..., N, N)`` since the start: what the radio did to the samples."""

    offered: IntArray  #: the sender sent and the link is in the graph in use
    out_of_range: IntArray  #: offered, but farther than range_m at sending (and not relayed)
    lost: IntArray  #: in range, dropped by the Bernoulli loss
    late: IntArray  #: still in flight after the horizon


class CommState(NamedTuple):
    k: int  #: ticks stepped
    rx_p: Array  #: (..., N, N, 3) last received position of j at i, m
    rx_v: Array  #: (..., N, N, 3) its velocity, m/s
    rx_t: Array  #: (..., N, N) when it was measured, s (−inf: never)
    pend_p: Array  #: (..., D, N, 3) samples in flight, by send tick
    pend_v: Array  #: (..., D, N, 3)
    pend_t: Array  #: (..., D) their measurement (= send) time, s
    pend_arrive: Array  #: (..., D, N, N) arrival time at i of j's sample, s (inf: none)
    adjacency: BoolArray  #: (..., N, N) the graph in use
    relayed: BoolArray  #: (..., N, N) its relayed links
    next_topology_s: float  #: when the graph is next evaluated (−inf: on the first tick)
    counts: CommCounts


def comm_init(shape: tuple[int, ...], plan: CommPlan) -> CommState:
    """Nothing received, nothing in flight, for vehicles of shape ``shape`` (``(N,)`` or ``(B, N)``)."""
    *batch, n = shape
    b = tuple(batch)
    d = plan.slots
    z = np.zeros(b + (n, n), np.int64)
    return CommState(
        0,
        np.full(b + (n, n, 3), np.nan),
        np.full(b + (n, n, 3), np.nan),
        np.full(b + (n, n), -np.inf),
        np.zeros(b + (d, n, 3)),
        np.zeros(b + (d, n, 3)),
        np.full(b + (d,), -np.inf),
        np.full(b + (d, n, n), np.inf),
        np.zeros(b + (n, n), bool),
        np.zeros(b + (n, n), bool),
        -math.inf,
        CommCounts(z, z.copy(), z.copy(), z.copy()),
    )


def comm_draws(seed: int, k: int, shape: tuple[int, ...]) -> Array:
    """Uniform draws ``shape + (2,)`` in [0, 1) for tick ``k`` of the run seeded ``seed``: ``[..., 0]``
    decides loss, ``[..., 1]`` is the delay's ξ. Counter-based (a fresh generator per tick from
    ``(COMM_STREAM, seed, k)``), so a state carries no generator and a tick's draws do not depend
    on how many were taken before."""
    return np.random.default_rng([COMM_STREAM, int(seed), int(k)]).random(shape + (2,))


def pair_distances(p: Array) -> Array:
    """``‖p_i − p_j‖`` ``(..., N, N)`` of positions ``(..., N, 3)``."""
    d = p[..., :, None, :] - p[..., None, :, :]
    return np.sqrt(np.einsum("...k,...k->...", d, d))


def link_delay_s(plan: CommPlan, d_ij_m: Array, xi: Array, d_wall_m: Array | None, relayed: BoolArray) -> Array:
    """τ of §3.3.2 for link lengths ``d_ij_m`` ``(..., N, N)`` and jitter draws ``xi`` (same shape),
    ``≥ 0``; ``d_wall_m`` ``(..., N)``: each vehicle's wall distance (the link's is the smaller)."""
    if d_wall_m is None:
        return plan.delay.delay_s(d_ij_m, xi, np.inf, relayed)
    dw = np.minimum(d_wall_m[..., :, None], d_wall_m[..., None, :])
    return plan.delay.delay_s(d_ij_m, xi, dw, relayed)


def range_graph(plan: CommPlan, p: Array) -> tuple[BoolArray, BoolArray]:
    """The graph of positions ``(..., N, 3)``: ``(adjacency, relayed)`` ``(..., N, N)``."""
    n = p.shape[-2]
    a = (pair_distances(p) <= plan.range_m) & ~np.eye(n, dtype=bool)
    relayed = np.zeros_like(a)
    if plan.keep_connected:  # every 10 s only: a plain loop over the batch is cheap
        for idx in np.ndindex(a.shape[:-2]):
            a[idx], relayed[idx] = connect_components(p[idx], a[idx])
    return a, relayed


def _topology(state: CommState, plan: CommPlan, p: Array, t_s: float) -> CommState:
    if t_s < state.next_topology_s:
        return state
    a, relayed = range_graph(plan, p)
    nxt = t_s if not math.isfinite(state.next_topology_s) else state.next_topology_s
    while nxt <= t_s + 1e-9:  # periods counted from the first evaluation (as the bus's TopologyManager)
        nxt += plan.topology_period_s
    return state._replace(adjacency=a, relayed=relayed, next_topology_s=nxt)


def _deliver(state: CommState, t_s: float) -> CommState:
    """Move the samples due by ``t_s`` into the received table (newest measurement wins)."""
    due = state.pend_arrive <= t_s  # (..., D, N, N)
    if not np.count_nonzero(due):
        return state
    score = np.where(due, state.pend_t[..., :, None, None], -np.inf)
    best = np.argmax(score, axis=-3)  # (..., N, N): the slot of the newest due sample per link
    best_t = np.take_along_axis(score, best[..., None, :, :], axis=-3)[..., 0, :, :]
    newer = best_t > state.rx_t
    d, n = state.pend_p.shape[-3], state.pend_p.shape[-2]
    batch = state.pend_p.shape[:-3]
    flat = (best * n + np.arange(n)).reshape(batch + (n * n, 1))  # row (slot, sender) of each link

    def gather(x: Array) -> Array:  # x (..., D, N_sender, 3) -> (..., N_recv, N_sender, 3)
        return np.take_along_axis(x.reshape(batch + (d * n, 3)), flat, axis=-2).reshape(batch + (n, n, 3))

    return state._replace(
        rx_p=np.where(newer[..., None], gather(state.pend_p), state.rx_p),
        rx_v=np.where(newer[..., None], gather(state.pend_v), state.rx_v),
        rx_t=np.where(newer, best_t, state.rx_t),
        pend_arrive=np.where(due, np.inf, state.pend_arrive),
    )


def comm_step(
    state: CommState,
    plan: CommPlan,
    p: Array,
    v: Array,
    t_s: float,
    draws: Array,
    sending: BoolArray | None = None,
    d_wall_m: Array | None = None,
) -> CommState:
    """One tick: refresh the graph if due, send every vehicle's true state ``p, v`` ``(..., N, 3)``
    measured at ``t_s`` (``sending`` ``(..., N)``: who transmits; default all), then deliver what
    has arrived by ``t_s``. ``draws`` ``(..., N, N, 2)`` from :func:`comm_draws`; ``d_wall_m``
    ``(..., N)`` the wall distances (the enhanced delay model only)."""
    state = _topology(state, plan, p, t_s)
    slot = state.k % plan.slots
    d_ij = pair_distances(p)
    link = state.adjacency
    if sending is not None:
        link = link & np.asarray(sending, bool)[..., None, :]
    reach = link & ((d_ij <= plan.range_m) | state.relayed)
    lost = reach & (draws[..., 0] < plan.loss)
    ok = reach & ~lost
    arrive = np.where(ok, t_s + link_delay_s(plan, d_ij, draws[..., 1], d_wall_m, state.relayed), np.inf)
    late_new = ok & (arrive > t_s + (plan.slots - 1) * plan.dt_s + 1e-9)
    arrive = np.where(late_new, np.inf, arrive)
    late_old = np.isfinite(state.pend_arrive[..., slot, :, :])  # overwritten while still in flight
    pend_p, pend_v = state.pend_p.copy(), state.pend_v.copy()
    pend_t, pend_arrive = state.pend_t.copy(), state.pend_arrive.copy()
    pend_p[..., slot, :, :] = p
    pend_v[..., slot, :, :] = v
    pend_t[..., slot] = t_s
    pend_arrive[..., slot, :, :] = arrive
    c = state.counts
    counts = CommCounts(
        c.offered + link,
        c.out_of_range + (link & ~reach),
        c.lost + lost,
        c.late + late_new + late_old,
    )
    state = state._replace(
        k=state.k + 1, pend_p=pend_p, pend_v=pend_v, pend_t=pend_t, pend_arrive=pend_arrive, counts=counts
    )
    return _deliver(state, t_s)


class Received(NamedTuple):
    """Neighbour states as one or every vehicle holds them: row i what vehicle i holds of each j."""

    p_m: Array  #: (..., N, N, 3)
    v_mps: Array  #: (..., N, N, 3)
    valid: BoolArray  #: (..., N, N): fresh, in the graph in use; the diagonal is ignored


def received(state: CommState, plan: CommPlan, t_s: float) -> Received:
    """The table at ``t_s``: fresh samples (age ≤ ``stale_s``) over the graph in use, carried
    forward by their age at constant velocity (as the agents carry the bus's samples, issue 6)."""
    age = t_s - state.rx_t
    valid = state.adjacency & np.isfinite(age) & (age <= plan.stale_s)
    a = np.where(valid, age, 0.0)[..., None]
    return Received(state.rx_p + state.rx_v * a, state.rx_v, valid)


def consensus_input(
    p: Array,
    v: Array,
    offsets_m: Array,
    leader: int,
    w1: float,
    w2: float,
    table: Received | None,
) -> Array:
    """``F_consensus`` ``(..., N, 3)`` (§2.3.8, the spec's offset Choice): each vehicle's own state
    is its own, its neighbours' as in ``table`` (None: everyone hears everyone's ``p, v`` as given,
    the ground station's case). The leader does not listen (its row is zero), so consensus never
    pulls it off its reference (docs/decisions.md, the bus)."""
    n = p.shape[-2]
    listen = ~np.eye(n, dtype=bool)
    listen[leader] = False
    if table is None:
        return formation_consensus(p, v, offsets_m, listen, w1, w2)
    return formation_consensus_received(p, v, offsets_m, table.p_m, table.v_mps, table.valid, listen, w1, w2)


def comm_summary(state: CommState) -> dict[str, float]:
    """What the radio did over a run (for the simulator's metrics): samples offered over the
    graph, the fractions out of range, lost and late (of those offered and in range)."""
    c = state.counts
    offered = float(c.offered.sum())
    in_range = offered - float(c.out_of_range.sum())
    return {
        "offered": offered,
        "out_of_range_fraction": float(c.out_of_range.sum()) / offered if offered else 0.0,
        "loss_rate": float(c.lost.sum()) / in_range if in_range else 0.0,
        "late_fraction": float(c.late.sum()) / in_range if in_range else 0.0,
    }
