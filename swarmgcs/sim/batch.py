"""The batched simulator (issue 13 part 4): many seeds flown in lock step, one set of arrays.

Every seed is the single-run simulator's flight (:class:`~swarmgcs.sim.simulator.Flight`: its
own world, plan, records). When the seeds are **uniform** (:func:`uniform`: one tunnel, the
same vehicles, slots, path and fit, the same number of obstacles, no consensus radio; every
seed of the article's ``missions/tunnel.yaml``), the whole tick runs over ``(B, N, ·)`` arrays
(:func:`_uniform_tick`, :func:`~swarmgcs.core.swarm.swarm_step`'s pieces in its order): the
tunnel's closest points, the formation targets
(:func:`~swarmgcs.core.swarm.formation_targets_batch`), the composite AETIPC law, perception and
avoidance with each seed's obstacles ``(B, K, 3)``, the observer and lead, the safety filter's
test (:func:`~swarmgcs.core.safety.safety_check_batch`; the projection, rare, by the seed's own
filter), the transmission, the goal and form-up tests
(:func:`~swarmgcs.core.swarm.formation_progress_batch`, the per-swarm floats as ``(B,)``
arrays) and the record (each seed's trajectory a view of ``(B, T, N, ·)`` arrays); then all
plants through :func:`~swarmgcs.core.dynamics.plant_step`. Otherwise the law, observer, lead,
transmission and plants are batched and the rest is flown seed by seed (:func:`_aetipc_tick`);
the APF-A* baseline's tick is flown seed by seed. A seed that reaches its goal leaves the batch
at that tick (its rows are dropped, nothing is padded).

Each seed's result is the single-run ``sim``'s to the bit (``tests/test_batch.py``): what is
batched is elementwise per vehicle, or a reduction over a vehicle's own 3-vector, its own
targets or trigger window (the last axis, the same length in any batch), or ``min``/``max``;
a gate the single run takes on its whole swarm (``if any: compute``) is taken per swarm
(:func:`~swarmgcs.core.avoidance.per_swarm`, the safety filter's reach checks as ``(B,)``
flags); the float arithmetic of a swarm's scalars is the same operations in the same order on
``(B,)`` arrays, but for ``atan2`` and BLAS's ``ddot``, whose numpy forms differ from the float
ones in the last bit, which are taken as the single run takes them. ``docs/decisions.md``
(issue 13 part 4) has the reasoning piece by piece and the measured ratio.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

import swarmgcs.core.swarm as swarm_module
from swarmgcs.core.aetipc import ControllerState, aetipc_step
from swarmgcs.core.apf_astar import ApfPlan, apf_command, pack_paths, plan_path
from swarmgcs.core.avoidance import nearest_distance
from swarmgcs.core.avoidance_loop import AvoidancePlan, AvoidanceState, avoidance_step
from swarmgcs.core.dynamics import PlantState
from swarmgcs.core.observer import ObserverState
from swarmgcs.core.safety import (
    SafetyPlan,
    SafetyState,
    obstacle_gaps,
    safety_check_batch,
    safety_filter,
    safety_init,
)
from swarmgcs.core.swarm import (
    Progress,
    SwarmPlan,
    formation_targets_batch,
    same_formation,
    shape_command,
    swarm_avoidance,
    swarm_finish,
    swarm_safety,
)
from swarmgcs.core.transmission import TransmissionState, transmission_step
from swarmgcs.mission.schema import Mission
from swarmgcs.sim.avoidance_record import (
    NEAR_MISS_M,
    RISK_CELL_M,
    RISK_X_M,
    RISK_Y_M,
    AvoidanceRecord,
    off_target,
    stays,
)
from swarmgcs.sim.simulator import Flight, Policy, SimResult, start_flight
from swarmgcs.world.tunnel import Closest, Tunnel

Array = NDArray[np.float64]
T = TypeVar("T")


def stack_tree(states: Sequence[T]) -> T:
    """States of the seeds of a batch (NamedTuples of arrays, nested, None kept) as one, the
    batch axis leading: each array ``(B, ·)``."""
    return cast(T, _stack(states))


def take_tree(state: T, keep: NDArray[np.bool_] | NDArray[np.int64] | int) -> T:
    """The rows ``keep`` of a batch's state (a mask, indices or one seed's index)."""
    return cast(T, _take(state, keep))


def _stack(states: Sequence[Any]) -> Any:
    first = states[0]
    if first is None:
        return None
    if isinstance(first, tuple):
        return type(first)(*(_stack(parts) for parts in zip(*states, strict=True)))
    if isinstance(first, (bool, int, float)):  # one per swarm (a flag, a tick's time): alike in lock step
        if any(s != first for s in states):
            raise ValueError(f"seeds in lock step differ in a per-swarm value: {sorted(set(states))}")
        return first
    return np.stack(states)


def _take(state: Any, keep: Any) -> Any:
    # Called for every seed's rows of every batched state each tick: arrays first, no generators.
    if isinstance(state, np.ndarray):
        return state[keep]
    if isinstance(state, tuple):
        return tuple.__new__(type(state), [_take(part, keep) for part in state])
    return state  # None, or a per-swarm scalar


def stack_plants(bodies: Sequence[PlantState]) -> PlantState:
    """The plants of a batch as one state, the batch axis leading: ``(B, N, ·)``."""
    return stack_tree(bodies)


def take_plants(body: PlantState, keep: NDArray[np.bool_] | NDArray[np.int64]) -> PlantState:
    """The rows ``keep`` of a batch's plant state (a mask or indices over the batch axis)."""
    return take_tree(body, keep)


def simulate_batch(
    mission: Mission,
    seeds: Sequence[int],
    policy: Policy | None = None,
    plant: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[SimResult]:
    """Fly ``mission`` once per seed of ``seeds``, all in lock step; returns each seed's
    :class:`SimResult` in order, equal to :func:`~swarmgcs.sim.simulator.simulate`'s for that
    seed but for ``wall_time_s`` (here 0: the batch has no per-seed clock).
    ``progress(done, total)`` is called as seeds finish."""
    started = [start_flight(mission, s, policy, plant) for s in seeds]
    flights: list[Flight] = [f for f, _ in started]
    if not flights:
        return []
    body = stack_plants([b for _, b in started])
    active = np.arange(len(flights))
    first = flights[0]
    dt_s = first.mission.dt_s
    # A uniform batch (the article's mission): the whole tick over (B, N, ·), either method.
    if uniform(flights):
        (_fly_uniform if first.baseline is None else _fly_uniform_apf)(flights, body, progress)
        return [f.result() for f in flights]
    # Otherwise AETIPC's law, observer, lead and transmission step every seed at once, their
    # memory kept (B, N, ·) here, the rest seed by seed; the baseline's step (issue 13) is
    # flown seed by seed.
    memory = None
    if first.baseline is None:
        memory = Memory(*(stack_tree([getattr(f.state, name) for f in flights]) for name in Memory._fields))
    for k in range(first.max_ticks):
        t = k * dt_s
        if memory is not None:
            memory, held = _aetipc_tick(flights, active, memory, body, t)
        else:
            held = np.stack([flights[i].control(body.p[j], body.v[j], t) for j, i in enumerate(active)])
        done = np.array([flights[i].reached for i in active])
        if done.any():
            keep = ~done
            active, body, held = active[keep], take_plants(body, keep), held[keep]
            memory = take_tree(memory, keep) if memory is not None else None
            if progress is not None:
                progress(len(flights) - len(active), len(flights))
            if not len(active):
                break
        body = first.fly(body, held)
    if progress is not None and len(active):
        progress(len(flights), len(flights))
    return [f.result() for f in flights]


class Memory(NamedTuple):
    """The batch's share of the seeds' swarm states, ``(B, N, ·)``: what the per-vehicle pieces
    of a tick remember (the fields are :class:`~swarmgcs.core.swarm.SwarmState`'s)."""

    controller: ControllerState
    observer: ObserverState | None
    transmission: TransmissionState


def _closest(
    flights: Sequence[Flight], active: NDArray[np.int64], p: Array
) -> tuple[Closest | None, list[Closest | None]]:
    """Every seed's closest points at once when the seeds share one tunnel (they draw only the
    obstacles), from last tick's warm starts: ``(the batch's (B, N), each seed's)``; else None
    for each (each seed asks its own)."""
    tunnel = flights[active[0]].world.tunnel
    if isinstance(tunnel, Tunnel) and all(flights[i].world.tunnel == tunnel for i in active):
        guesses = [flights[i].state.t_guess for i in active]
        known = [g for g in guesses if g is not None]
        if not known or len(known) == len(guesses):  # the first tick's or warm starts: all alike
            both = tunnel.closest(p, np.stack(known) if known else None)
            return both, [take_tree(both, j) for j in range(len(active))]
    return None, [None] * len(active)


def uniform(flights: Sequence[Flight]) -> bool:
    """Whether the seeds can step as one ``(B, N, ·)`` batch: one tunnel, the same vehicles,
    slots and formation, the same number of obstacles, no consensus radio; for AETIPC also
    avoidance on for all and the safety filter on for all or none (the article's tunnel mission:
    every seed draws 15 obstacles in the one tunnel). Else each seed's avoidance, filter or
    baseline step alone."""
    first = flights[0]
    m = first.mission
    if not isinstance(first.world.tunnel, Tunnel) or m.gains.k_c > 0.0:
        return False  # no consensus radio batched (issue 13 part 3): each seed's own
    count = len(first.world.obstacles)
    alike = all(
        f.world.tunnel == first.world.tunnel
        and len(f.world.obstacles) == count
        and f.tr.p.shape[1:] == first.tr.p.shape[1:]
        and f.plan.leader == first.plan.leader
        and np.array_equal(f.plan.slots, first.plan.slots)
        and f.mission == m
        for f in flights
    )
    if not alike or not same_formation([f.plan for f in flights]):
        return False
    if first.baseline is not None:
        return True
    plan = first.plan.avoidance
    if plan is None:
        return False
    shape = plan.obstacles_m.shape
    return all(
        f.plan.avoidance is not None
        and f.plan.avoidance.obstacles_m.shape == shape
        and (f.plan.safety is None) == (first.plan.safety is None)
        for f in flights
    )


def _urgent(rows: Sequence[NDArray[np.bool_] | None]) -> NDArray[np.bool_] | None:
    return None if rows[0] is None else np.stack(cast(Sequence[NDArray[np.bool_]], rows))


def _aetipc_tick(
    flights: Sequence[Flight], active: NDArray[np.int64], memory: Memory, body: PlantState, t: float
) -> tuple[Memory, Array]:
    """One AETIPC tick of the active seeds (:func:`~swarmgcs.core.swarm.swarm_after_law`'s
    pieces in its order): each seed's targets and law input, the composite law of all of them
    as one ``(B, N, ·)`` step, each seed's avoidance, the observer and lead of all, each seed's
    safety filter, the transmission of all, each seed's goal test and record. Returns the new
    memory and what every vehicle holds ``(B, N, 3)``."""
    p, v = body.p, body.v
    seeds = [flights[i] for i in active]
    plan = seeds[0].plan
    _, closest = _closest(flights, active, p)
    laws = [f.law_input(p[j], v[j], t, closest[j]) for j, f in enumerate(seeds)]
    e = np.stack([law.e for law in laws])
    ev = np.stack([law.ev for law in laws])
    xi = np.array([law.xi for law in laws], dtype=float)[:, None]  # each seed's own clock

    def d_obs() -> Array:
        return np.stack([law.d_obs() for law in laws])

    forces = [law.f_consensus for law in laws]
    f_consensus: Array | float = 0.0
    if any(not isinstance(f, float) or f != 0.0 for f in forces):  # a consensus term (issue 13)
        f_consensus = np.stack([np.broadcast_to(f, e.shape[1:]) for f in forces])
    ctrl, out = aetipc_step(memory.controller, e, ev, v, d_obs, t, xi, plan.params, f_consensus=f_consensus)
    outs = [take_tree(out, j) for j in range(len(seeds))]
    avoided = [swarm_avoidance(f.state, f.plan, p[j], v[j], laws[j], outs[j]) for j, f in enumerate(seeds)]
    command = np.stack([a.command for a in avoided])
    rho = [a.rho_form for a in avoided]
    rho_form = None if rho[0] is None else np.stack(cast(list[Array], rho))
    obs, tx, command = shape_command(
        plan, memory.observer, memory.transmission, v, command, out.fired, t, None, rho_form
    )
    safe = [
        swarm_safety(
            f.state,
            f.plan,
            p[j],
            v[j],
            command[j],
            take_tree(tx, j),
            take_tree(obs, j),
            laws[j].targets.closest,
            a.urgent,
        )
        for j, (f, a) in enumerate(zip(seeds, avoided, strict=True))
    ]
    command = np.stack([s[2] for s in safe])
    tx, sent = transmission_step(
        tx, command, out.fired, t, plan.mission.transmission, None, _urgent([s[3] for s in safe])
    )
    held = []
    for j, f in enumerate(seeds):
        f.state, tick = swarm_finish(
            f.state,
            f.plan,
            p[j],
            t,
            laws[j],
            take_tree(ctrl, j),
            outs[j],
            take_tree(tx, j),
            sent[j],
            take_tree(obs, j),
            avoided[j],
            safe[j][0],
            safe[j][1],
            command[j],
        )
        held.append(f.record(p[j], v[j], t, tick))
    return Memory(ctrl, obs, tx), np.stack(held)


def _safety_all(
    seeds: Sequence[Flight],
    state: SafetyState | None,
    p: Array,
    v: Array,
    command: Array,
    tx: TransmissionState,
    obs: ObserverState | None,
    closest: Closest,
    radii: Array,
    obstacles: Array,
    gaps: Array | None = None,
) -> tuple[SafetyState, NDArray[np.bool_], NDArray[np.bool_], Array]:
    """:func:`~swarmgcs.core.swarm.swarm_safety` of every seed of a :func:`uniform` batch: the
    test of all at once (:func:`~swarmgcs.core.safety.safety_check_batch`), the projection only
    for the seeds with a vehicle whose command misses a constraint, each by its own
    :func:`~swarmgcs.core.safety.safety_filter` (rare: seed 42 never needs one). Returns the
    batch's filter state, where it acted and where a hold is unsafe ``(B, N)``, and the
    commands ``(B, N, 3)``."""
    plan = cast(SafetyPlan, seeds[0].plan.safety)
    held = tx.held_mps2
    state = safety_init(p, held) if state is None else state
    d_hat = obs.d_hat if obs is not None else None
    check = safety_check_batch(plan, state, p, v, command, held, d_hat, closest, obstacles, radii, gaps)
    need = check.need
    rows = np.flatnonzero(need.any(axis=-1))
    if len(rows):
        command = command.copy()
        for j in rows.tolist():
            f = seeds[j]
            _, out = safety_filter(
                cast(SafetyPlan, f.plan.safety),
                SafetyState(state.a_est_mps2[j]),
                p[j],
                v[j],
                command[j],
                held[j],
                None if d_hat is None else d_hat[j],
                take_tree(closest, j),
            )
            command[j] = out.command_mps2
    return check.state, need, check.unsafe_held, command


class Batch(NamedTuple):
    """A :func:`uniform` batch's whole control-core memory: the fields of
    :class:`~swarmgcs.core.swarm.SwarmState`, arrays ``(B, N, ·)`` and its per-swarm floats
    ``(B,)`` (:class:`~swarmgcs.core.swarm.Progress`, written back into each seed's state when
    it leaves), and its seeds' worlds as arrays."""

    controller: ControllerState
    observer: ObserverState | None
    transmission: TransmissionState
    avoidance: AvoidanceState
    safety: SafetyState | None
    t_guess: Array | None  #: (B, N) last tick's closest-point parameters
    offsets_prev: Array | None  #: (B, N, 3) last tick's slot offsets
    progress: Progress  #: (B,) the reference, the form-up and goal clocks
    obstacles: Array  #: (B, K, 3) every seed's obstacle centres, m
    radii: Array  #: (B, K) their radii, m
    goal: Array  #: (B, N, 3) every seed's goal slots, m


class Records(NamedTuple):
    """The batch's records, tick first ``(T, B, N, ·)``: a tick is recorded for every seed by one
    assignment per array; each seed's rows (and its frame counts, kept here) are written into
    its own records when it leaves (:func:`_leave`). Its near-miss map is a view of its row of
    ``near_miss``."""

    t: Array
    p: Array
    v: Array
    p_d: Array
    v_d: Array
    held: Array
    threshold: Array
    fired: NDArray[np.bool_]
    sent: NDArray[np.bool_]
    t_star: Array
    rho: Array | None  #: (T, B, N) ρ_avoid (None: no avoidance record)
    near_miss: NDArray[np.int64] | None  #: (B, nx, ny) the near-miss maps
    trapped_ticks: NDArray[np.int64]  #: (B,) local-minimum vehicle-ticks
    trapped_entries: NDArray[np.int64]  #: (B,) local-minimum entries
    trapped_events: NDArray[np.int64]  #: (B,) local-minimum events (stays of the dwell)
    trapped: NDArray[np.bool_]  #: (B, N) who was trapped on the last frame
    run: NDArray[np.int64]  #: (B, N) each vehicle's frames in its current stay
    counted: NDArray[np.bool_]  #: (B, N) that stay is counted as an event
    gap_m: Array  #: (B,) each seed's obstacle radius plus vehicle radius, m
    dwell: int  #: frames a stay in a local minimum lasts to be an event (the records')


_TRAJECTORY = ("t", "p", "v", "p_d", "v_d", "held", "threshold", "fired", "sent", "t_star")


def _records(flights: Sequence[Flight], weights: bool = True) -> Records:
    """Batch arrays for the flights' records, tick first ``(T, B, ·)`` (a tick's record is one
    contiguous write); each flight's filled rows are copied into its own record when it leaves
    (:func:`_leave`), so its arrays are laid out as the single run's. The near-miss maps are
    views of ``(B, nx, ny)``. ``weights``: record ρ_avoid (the APF-A* baseline has none)."""
    b = len(flights)
    arrays = []
    for name in _TRAJECTORY:
        one = getattr(flights[0].tr, name)
        arrays.append(np.zeros(one.shape[:1] + (b,) + one.shape[1:], one.dtype))
    avoids = [f.avoid for f in flights]
    rho = near = None
    n = flights[0].tr.p.shape[-2]
    gaps = np.zeros(b)
    dwell = 1
    if all(a is not None for a in avoids):
        recs = cast(list[AvoidanceRecord], avoids)
        one_rho = recs[0].rho
        rho = np.zeros(one_rho.shape[:1] + (b,) + one_rho.shape[1:]) if weights else None
        near = np.zeros((b,) + recs[0].near_miss.shape, np.int64)
        for j, a in enumerate(recs):
            a.near_miss = near[j]
        gaps = np.array([a.gap_m for a in recs])
        dwell = recs[0].dwell_frames
    t, p, v, p_d, v_d, held, threshold, fired, sent, t_star = arrays
    return Records(
        t,
        p,
        v,
        p_d,
        v_d,
        held,
        threshold,
        fired,
        sent,
        t_star,
        rho,
        near,
        trapped_ticks=np.zeros(b, np.int64),
        trapped_entries=np.zeros(b, np.int64),
        trapped_events=np.zeros(b, np.int64),
        trapped=np.zeros((b, n), bool),
        run=np.zeros((b, n), np.int64),
        counted=np.zeros((b, n), bool),
        gap_m=gaps,
        dwell=dwell,
    )


def _record_frames(
    records: Records,
    rows: NDArray[np.int64],
    p: Array,
    d_obs_m: Array,
    trapped: NDArray[Any],
    frame_ticks: int,
    off: NDArray[np.bool_],
) -> None:
    """:meth:`AvoidanceRecord.record_frame` of every seed at once (the batch's ``rows``): the
    same cells (the same float arithmetic elementwise), integer counts."""
    near_miss = records.near_miss
    if near_miss is None:
        return
    near = d_obs_m - records.gap_m[rows][:, None] < NEAR_MISS_M
    if np.count_nonzero(near):
        b, n = np.nonzero(near)
        ix = ((p[b, n, 0] - RISK_X_M[0]) / RISK_CELL_M).astype(int)
        iy = ((p[b, n, 1] - RISK_Y_M[0]) / RISK_CELL_M).astype(int)
        ok = (ix >= 0) & (ix < near_miss.shape[1]) & (iy >= 0) & (iy < near_miss.shape[2])
        np.add.at(near_miss, (rows[b[ok]], ix[ok], iy[ok]), frame_ticks)
    records.trapped_ticks[rows] += np.count_nonzero(trapped, axis=-1) * frame_ticks
    records.trapped_entries[rows] += np.count_nonzero(trapped & ~records.trapped[rows], axis=-1)
    run, counted, new = stays(records.run[rows], records.counted[rows], trapped, off, records.dwell)
    records.trapped_events[rows] += np.count_nonzero(new, axis=-1)
    records.run[rows] = run
    records.counted[rows] = counted
    records.trapped[rows] = trapped


def _fly_uniform(flights: Sequence[Flight], body: PlantState, progress: Callable[[int, int], None] | None) -> None:
    """Fly a :func:`uniform` batch to the end: every piece of the tick over ``(B, N, ·)``."""
    states = [f.state for f in flights]
    radii = np.stack([np.asarray(f.world.obstacles.radii_m, float) for f in flights])
    batch = Batch(
        stack_tree([s.controller for s in states]),
        stack_tree([s.observer for s in states]),
        stack_tree([s.transmission for s in states]),
        stack_tree([cast(AvoidanceState, s.avoidance) for s in states]),
        stack_tree([s.safety for s in states]),
        stack_tree([s.t_guess for s in states]),
        stack_tree([s.offsets_prev for s in states]),
        Progress.of(states),
        np.stack([cast(AvoidancePlan, f.plan.avoidance).obstacles_m for f in flights]),
        radii,
        np.stack([f.plan.goal_m for f in flights]),
    )
    records = _records(flights)
    rows: list[Any] = [None, [], []]  # the active rows last seen, their flights and plans

    def step(active: NDArray[np.int64], batch: Batch, body: PlantState, t: float, k: int) -> Any:
        if rows[0] is not active:  # the seeds' and plans' lists kept between leavings
            rows[:] = [active, [flights[i] for i in active.tolist()], []]
            rows[2] = [f.plan for f in rows[1]]
        return _uniform_tick(rows[1], rows[2], active, batch, records, body, t, k)

    _lockstep(flights, body, batch, records, step, progress)


def _lockstep(
    flights: Sequence[Flight],
    body: PlantState,
    batch: Any,
    records: Records,
    step: Callable[[NDArray[np.int64], Any, PlantState, float, int], tuple[Any, Array, NDArray[np.bool_]]],
    progress: Callable[[int, int], None] | None,
) -> None:
    """Fly a :func:`uniform` batch to the end, either method: each tick ``step(active, batch,
    body, t, k)`` gives the new memory (a NamedTuple with a ``progress``), what every vehicle
    holds and who reached the goal; the seeds that did leave the batch (:func:`_leave`), the
    rest fly on through the plant."""
    first = flights[0]
    dt_s = first.mission.dt_s
    active = np.arange(len(flights))
    for k in range(first.max_ticks):
        batch, held, done = step(active, batch, body, k * dt_s, k)
        if done.any():
            _leave(flights, active[done], batch.progress, np.flatnonzero(done), k, records)
            for i in active[done]:
                flights[i].reached = True
            keep = ~done
            active, body, held = active[keep], take_plants(body, keep), held[keep]
            batch = take_tree(batch, keep)
            if progress is not None:
                progress(len(flights) - len(active), len(flights))
            if not len(active):
                break
        body = first.fly(body, held)
    if len(active):
        _leave(flights, active, batch.progress, np.arange(len(active)), first.max_ticks - 1, records)
        if progress is not None:
            progress(len(flights), len(flights))


def _leave(
    flights: Sequence[Flight],
    seeds: NDArray[np.int64],
    progress: Progress,
    rows: NDArray[np.int64],
    k: int,
    records: Records,
) -> None:
    """Seeds ``seeds`` (the batch's ``rows``) end their flight on tick ``k``: what they kept in
    the batch (the per-swarm floats, the records' lengths and frame counts) goes back into their
    own state and records."""
    length = k + 1
    for i, j in zip(seeds.tolist(), rows.tolist(), strict=True):
        f = flights[i]
        f.state = progress.into(f.state, j)
        for name in _TRAJECTORY:
            getattr(f.tr, name)[:length] = getattr(records, name)[:length, i]
        f.tr.length = length
        if f.avoid is not None:
            if records.rho is not None:
                f.avoid.rho[:length] = records.rho[:length, i]
                f.avoid.length = length  # its near-miss map: a view of the records'
            counts = (int(records.trapped_ticks[i]), int(records.trapped_entries[i]), int(records.trapped_events[i]))
            f.avoid.set_frames(*counts, records.run[i], records.counted[i])


def _uniform_tick(
    seeds: Sequence[Flight],
    plans: Sequence[SwarmPlan],
    active: NDArray[np.int64],
    batch: Batch,
    records: Records,
    body: PlantState,
    t: float,
    k: int,
) -> tuple[Batch, Array, NDArray[np.bool_]]:
    """One control tick of a :func:`uniform` batch, :func:`~swarmgcs.core.swarm.swarm_step`'s
    pieces in its order, each over ``(B, N, ·)``: the closest points, the formation targets
    (:func:`~swarmgcs.core.swarm.formation_targets_batch`), the composite law, avoidance, the
    observer and lead, the safety filter's test (its projection per seed where a command misses),
    the transmission, the goal and form-up tests (:func:`~swarmgcs.core.swarm.formation_progress_batch`)
    and the record. ``seeds``: the flights of the batch's rows (``active``), ``plans`` theirs.
    Returns the new memory, what every vehicle holds ``(B, N, 3)`` and who reached the goal
    ``(B,)``."""
    p, v = body.p, body.v
    plan = plans[0]
    m = plan.mission
    closest = cast(Tunnel, seeds[0].world.tunnel).closest(p, batch.t_guess)
    state = batch.progress
    state = state._replace(t0_s=np.where(np.isnan(state.t0_s), t, state.t0_s))
    targets = formation_targets_batch(plans, state, p, v, closest, batch.offsets_prev, batch.goal)
    e = targets.p_d - p
    ev = targets.v_d - v
    elapsed = t - state.t0_s
    t_total = plan.t_total_s  # alike across the batch (same_formation)
    xi = np.minimum(m.trigger.c_g * elapsed / t_total, 1.0)[:, None]  # progress_factor, per seed
    obstacles, radii = batch.obstacles, batch.radii

    # Every vehicle's gap to every obstacle: the law's d_obs and the safety filter's reach check
    # take the same floats, computed once.
    gaps = obstacle_gaps(p, obstacles, radii) if obstacles.shape[-2] else None

    def d_obs() -> Array:  # law_input's, per seed's obstacles
        return np.full(p.shape[:-1], np.inf) if gaps is None else gaps.min(axis=-1)

    ctrl, out = aetipc_step(batch.controller, e, ev, v, d_obs, t, xi, plan.params)
    avoidance = cast(AvoidancePlan, plan.avoidance)
    sigma = cast(Array, targets.sigma)[:, None]
    avoid, atick = avoidance_step(
        batch.avoidance,
        avoidance,
        p,
        v,
        out.command_mps2,
        closest,
        (elapsed / t_total)[:, None],
        sigma,
        batch.transmission.held_mps2,
        targets.p_d,
        obstacles,
    )
    obs, tx, command = shape_command(
        plan, batch.observer, batch.transmission, v, atick.command_mps2, out.fired, t, None, 1.0 - atick.rho_avoid
    )
    safety_state = batch.safety
    urgent = atick.urgent
    if plan.safety is not None:
        safety_state, acted, unsafe, command = _safety_all(
            seeds, safety_state, p, v, command, tx, obs, closest, radii, obstacles, gaps
        )
        urgent = urgent | unsafe
        for j in np.flatnonzero((acted | unsafe).any(axis=-1)).tolist():  # a seed's count moves only there
            seeds[j].safety.record(acted[j], unsafe[j])
    tx, sent = transmission_step(tx, command, out.fired, t, m.transmission, None, urgent)
    state, reached = swarm_module.formation_progress_batch(plans, state, out.error_m, p[:, plan.leader], t, elapsed)
    # The record: one assignment per array for every seed (tick-first arrays, copied into each
    # seed's own record when it leaves).
    rows: NDArray[np.int64] | slice = slice(None) if len(active) == records.t.shape[1] else active
    for name, value in (
        ("p", p),
        ("v", v),
        ("p_d", targets.p_d),
        ("v_d", targets.v_d),
        ("held", tx.held_mps2),
        ("threshold", out.threshold_m),
        ("fired", out.fired),
        ("sent", sent),
        ("t_star", closest.t),
    ):
        getattr(records, name)[k, rows] = value
    records.t[k, rows] = t
    if records.rho is not None:
        records.rho[k, rows] = atick.rho_avoid
    frame = atick.perceived
    if frame is not None:
        off = off_target(closest.in_section, out.error_m, m.control.goal_tolerance_m)
        _record_frames(records, active, p, frame.d_obs_m, frame.field.trapped, avoidance.frame_ticks, off)
    new = Batch(ctrl, obs, tx, avoid, safety_state, closest.t, targets.offsets, state, obstacles, radii, batch.goal)
    return new, tx.held_mps2, reached


class ApfBatch(NamedTuple):
    """A :func:`uniform` batch of APF-A* flights' memory: the fields of
    :class:`~swarmgcs.core.apf_astar.ApfState` its tick reads, ``(B, N, ·)``, and the per-swarm
    floats and worlds as :class:`Batch` keeps them."""

    t_guess: Array | None  #: (B, N) last tick's closest-point parameters
    offsets_prev: Array | None  #: (B, N, 3) last tick's slot offsets
    progress: Progress  #: (B,) the reference, the form-up and goal clocks
    obstacles: Array  #: (B, M, 3) every seed's obstacle centres, m
    radii: Array  #: (B, M) their radii, m
    goal: Array  #: (B, N, 3) every seed's goal slots, m
    paths: Array  #: (B, N, K, 3) every vehicle's smoothed path, padded (pack_paths)
    path_len: NDArray[np.int64]  #: (B, N) each path's own length
    next_plan_s: float  #: when the paths are planned again (the same tick for every seed)


def _fly_uniform_apf(flights: Sequence[Flight], body: PlantState, progress: Callable[[int, int], None] | None) -> None:
    """Fly a :func:`uniform` batch of APF-A* flights to the end, every piece of
    :func:`~swarmgcs.core.apf_astar.apf_step` over ``(B, N, ·)`` but the replanning, which is
    each vehicle's own search of its own world."""
    first = flights[0]
    states = [f.state for f in flights]
    n = first.tr.p.shape[1]
    batch = ApfBatch(
        stack_tree([s.t_guess for s in states]),
        stack_tree([s.offsets_prev for s in states]),
        Progress.of(states),
        np.stack([np.asarray(f.world.obstacles.centres_m, float).reshape(-1, 3) for f in flights]),
        np.stack([np.asarray(f.world.obstacles.radii_m, float) for f in flights]),
        np.stack([f.plan.goal_m for f in flights]),
        np.zeros((len(flights), n, 1, 3)),
        np.ones((len(flights), n), np.int64),
        -np.inf,
    )
    records = _records(flights, weights=False)

    def step(active: NDArray[np.int64], batch: ApfBatch, body: PlantState, t: float, k: int) -> Any:
        return _apf_tick(flights, active, batch, records, body, t, k)

    _lockstep(flights, body, batch, records, step, progress)


def _apf_tick(
    flights: Sequence[Flight],
    active: NDArray[np.int64],
    batch: ApfBatch,
    records: Records,
    body: PlantState,
    t: float,
    k: int,
) -> tuple[ApfBatch, Array, NDArray[np.bool_]]:
    """One tick of a :func:`uniform` APF-A* batch in :func:`~swarmgcs.core.apf_astar.apf_step`'s
    order: the closest points, the formation targets, the replanning when due, the command
    (:func:`~swarmgcs.core.apf_astar.apf_command`), the goal and form-up tests and the record
    (the frame's close passes and local minima on AETIPC's perception-frame ticks, as
    :meth:`~swarmgcs.sim.simulator.Flight.control` records them). Returns the new memory, the
    commands ``(B, N, 3)`` and who reached the goal ``(B,)``."""
    p, v = body.p, body.v
    seeds = [flights[i] for i in active]
    plans = [f.plan for f in seeds]
    plan = plans[0]
    closest = cast(Tunnel, seeds[0].world.tunnel).closest(p, batch.t_guess)
    state = batch.progress
    state = state._replace(t0_s=np.where(np.isnan(state.t0_s), t, state.t0_s))
    targets = formation_targets_batch(plans, state, p, v, closest, batch.offsets_prev, batch.goal)
    paths, path_len, next_plan = batch.paths, batch.path_len, batch.next_plan_s
    if t >= next_plan:
        own = [
            pack_paths([plan_path(cast(ApfPlan, f.baseline), i, p[j, i]) for i in range(p.shape[1])])
            for j, f in enumerate(seeds)
        ]
        longest = max(x.shape[1] for x, _ in own)
        paths = np.stack([pack_paths(list(x), longest)[0] for x, _ in own])
        path_len = np.stack([lengths for _, lengths in own])
        next_plan = t + cast(ApfPlan, seeds[0].baseline).replan_s
    command, trapped = apf_command(
        cast(ApfPlan, seeds[0].baseline), p, v, closest, batch.obstacles, batch.radii, batch.goal, paths, path_len
    )
    error = np.sqrt(((targets.p_d - p) ** 2).sum(axis=-1))
    state, reached = swarm_module.formation_progress_batch(plans, state, error, p[:, plan.leader], t, t - state.t0_s)
    rows: NDArray[np.int64] | slice = slice(None) if len(active) == records.t.shape[1] else active
    for name, value in (
        ("p", p),
        ("v", v),
        ("p_d", targets.p_d),
        ("v_d", targets.v_d),
        ("held", command),
        ("sent", True),
        ("t_star", closest.t),
    ):
        getattr(records, name)[k, rows] = value
    records.t[k, rows] = t
    frame_ticks = plan.mission.perception_frame_ticks
    if k % frame_ticks == 0:
        off = off_target(closest.in_section, error, plan.mission.control.goal_tolerance_m)
        _record_frames(records, active, p, nearest_distance(p, batch.obstacles), trapped, frame_ticks, off)
    new = ApfBatch(
        closest.t, targets.offsets, state, batch.obstacles, batch.radii, batch.goal, paths, path_len, next_plan
    )
    return new, command, reached
