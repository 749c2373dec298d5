"""The batched simulator (issue 13 part 4): many seeds flown in lock step, one set of arrays.

Every seed is the single-run simulator's flight (:class:`~swarmgcs.sim.simulator.Flight`: its
own world, plan, control-core state and records). Each tick runs the pieces of
:func:`~swarmgcs.core.swarm.swarm_step` in its order: the tunnel's closest points of every seed
in one query, each seed's targets and law input, the composite AETIPC law of all seeds as one
:func:`~swarmgcs.core.aetipc.aetipc_step` over ``(B, N, ·)`` arrays, each seed's avoidance, the
observer and lead of all (:func:`~swarmgcs.core.swarm.shape_command`), each seed's safety
filter, the transmission of all, each seed's goal test and record; then all plants as one
``(B, N, ·)`` state through :func:`~swarmgcs.core.dynamics.plant_step`: the leading batch axis
the core allows. A seed that reaches its goal leaves the batch at that tick (its rows are
dropped, the others' untouched), so each seed's result is the single-run ``sim``'s to the bit
(``tests/test_batch.py``): the batched pieces are elementwise per vehicle (their only reductions
are over a vehicle's own 3-vector or its own trigger window, or ``min``/``max``), and each seed's
progress factor and obstacle distances are its own.

What is still flown seed by seed (the formation targets, perception and avoidance, the safety
filter with each seed's obstacles, the goal test) is most of a tick's CPU: see
``docs/decisions.md`` (issue 13 part 4) for the measured ratio and what batching the rest takes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.aetipc import ControllerState, StepOutput, aetipc_step
from swarmgcs.core.avoidance_loop import AvoidancePlan, AvoidanceState, AvoidanceTick, avoidance_step
from swarmgcs.core.dynamics import PlantState
from swarmgcs.core.observer import ObserverState
from swarmgcs.core.safety import SafetyOut, SafetyPlan, SafetyState, safety_check_batch, safety_filter, safety_init
from swarmgcs.core.swarm import Avoided, LawInput, shape_command, swarm_avoidance, swarm_finish, swarm_safety
from swarmgcs.core.transmission import TransmissionState, transmission_step
from swarmgcs.mission.schema import Mission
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
    # AETIPC's law, observer, lead and transmission step every seed at once, their memory
    # kept (B, N, ·) here; the baseline's step (issue 13) is flown seed by seed.
    memory = None
    obstacles = None  # (B, K, 3): every seed's obstacles, when avoidance steps batched
    if first.baseline is None:
        names = Memory._fields if uniform(flights) else Memory._fields[:-2]
        memory = Memory(*(stack_tree([getattr(f.state, name) for f in flights]) for name in names))
        if memory.avoidance is not None:
            obstacles = np.stack([cast(AvoidancePlan, f.plan.avoidance).obstacles_m for f in flights])
    for k in range(first.max_ticks):
        t = k * dt_s
        if memory is not None:
            memory, held = _aetipc_tick(flights, active, memory, body, t, obstacles)
        else:
            held = np.stack([flights[i].control(body.p[j], body.v[j], t) for j, i in enumerate(active)])
        done = np.array([flights[i].reached for i in active])
        if done.any():
            keep = ~done
            active, body, held = active[keep], take_plants(body, keep), held[keep]
            memory = take_tree(memory, keep) if memory is not None else None
            obstacles = obstacles[keep] if obstacles is not None else None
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
    avoidance: AvoidanceState | None = None  #: when the batch is :func:`uniform`, else each seed's own
    safety: SafetyState | None = None  #: as ``avoidance``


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
    """Whether the seeds' avoidance can step as one ``(B, N, ·)`` batch: one tunnel, the same
    number of vehicles and of obstacles, avoidance on for all and the safety filter on for all
    or none (the article's tunnel mission: every seed draws 15 obstacles in the one tunnel).
    Else each seed's avoidance and filter step alone."""
    first = flights[0]
    plan = first.plan.avoidance
    if plan is None or not isinstance(first.world.tunnel, Tunnel):
        return False
    shape = plan.obstacles_m.shape
    return all(
        f.world.tunnel == first.world.tunnel
        and f.plan.avoidance is not None
        and f.plan.avoidance.obstacles_m.shape == shape
        and f.tr.p.shape[1:] == first.tr.p.shape[1:]
        and (f.plan.safety is None) == (first.plan.safety is None)
        for f in flights
    )


def _urgent(rows: Sequence[NDArray[np.bool_] | None]) -> NDArray[np.bool_] | None:
    return None if rows[0] is None else np.stack(cast(Sequence[NDArray[np.bool_]], rows))


def _aetipc_tick(
    flights: Sequence[Flight],
    active: NDArray[np.int64],
    memory: Memory,
    body: PlantState,
    t: float,
    obstacles: Array | None = None,
) -> tuple[Memory, Array]:
    """One AETIPC tick of the active seeds (:func:`~swarmgcs.core.swarm.swarm_after_law`'s
    pieces in its order): each seed's targets and law input, the composite law of all of them
    as one ``(B, N, ·)`` step, the avoidance of all (``obstacles`` ``(B, K, 3)`` given: the batch
    is :func:`uniform`; else each seed's), the observer and lead of all, each seed's safety
    filter, the transmission of all, each seed's goal test and record. Returns the new memory
    and what every vehicle holds ``(B, N, 3)``."""
    p, v = body.p, body.v
    seeds = [flights[i] for i in active]
    plan = seeds[0].plan
    both, closest = _closest(flights, active, p)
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
    avoid_memory = memory.avoidance
    if avoid_memory is not None and obstacles is not None and both is not None:
        avoid_memory, avoided = _avoid_all(seeds, avoid_memory, p, v, laws, out, both, memory.transmission, obstacles)
        command = out.command_mps2 if avoided is None else avoided.command_mps2
        rho_form = None if avoided is None else 1.0 - avoided.rho_avoid
        urgent_avoid = None if avoided is None else avoided.urgent
        ticks = [None if avoided is None else take_tree(avoided, j) for j in range(len(seeds))]
        per_seed = [
            Avoided(
                None,
                tick,
                out.command_mps2[j] if tick is None else tick.command_mps2,
                None if tick is None else tick.urgent,
            )
            for j, tick in enumerate(ticks)
        ]
    else:
        per_seed = [swarm_avoidance(f.state, f.plan, p[j], v[j], laws[j], outs[j]) for j, f in enumerate(seeds)]
        command = np.stack([a.command for a in per_seed])
        rho = [a.rho_form for a in per_seed]
        rho_form = None if rho[0] is None else np.stack(rho)
        urgent_avoid = None
    obs, tx, command = shape_command(
        plan, memory.observer, memory.transmission, v, command, out.fired, t, None, rho_form
    )
    safety_memory = memory.safety
    if avoid_memory is not None and obstacles is not None and both is not None and plan.safety is not None:
        safety_memory, safe, command, urgent = _safety_all(
            seeds, safety_memory, p, v, command, tx, obs, both, urgent_avoid, obstacles
        )
    else:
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
            for j, (f, a) in enumerate(zip(seeds, per_seed, strict=True))
        ]
        command = np.stack([s[2] for s in safe])
        urgent = _urgent([s[3] for s in safe])
    tx, sent = transmission_step(tx, command, out.fired, t, plan.mission.transmission, None, urgent)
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
            per_seed[j],
            safe[j][0],
            safe[j][1],
            command[j],
        )
        held.append(f.record(p[j], v[j], t, tick))
    return Memory(ctrl, obs, tx, avoid_memory, safety_memory), np.stack(held)


def _safety_all(
    seeds: Sequence[Flight],
    state: SafetyState | None,
    p: Array,
    v: Array,
    command: Array,
    tx: TransmissionState,
    obs: ObserverState | None,
    closest: Closest,
    urgent: NDArray[np.bool_] | None,
    obstacles: Array,
) -> tuple[SafetyState, list[tuple[None, SafetyOut]], Array, NDArray[np.bool_]]:
    """:func:`~swarmgcs.core.swarm.swarm_safety` of every seed of a :func:`uniform` batch: the
    test of all at once (:func:`~swarmgcs.core.safety.safety_check_batch`), the projection only
    for the seeds with a vehicle whose command misses a constraint, each by its own
    :func:`~swarmgcs.core.safety.safety_filter` (rare: seed 42 never needs one). Returns the
    batch's filter state, each seed's ``(None, output)``, the commands ``(B, N, 3)`` and who is
    urgent ``(B, N)``."""
    plan = cast(SafetyPlan, seeds[0].plan.safety)
    held = tx.held_mps2
    state = safety_init(p, held) if state is None else state
    d_hat = obs.d_hat if obs is not None else None
    radii = np.stack([cast(SafetyPlan, f.plan.safety).obstacle_radii_m for f in seeds])
    check = safety_check_batch(plan, state, p, v, command, held, d_hat, closest, obstacles, radii)
    need, unsafe = check.need, check.unsafe_held
    outs = [SafetyOut(command[j], need[j], unsafe[j]) for j in range(len(seeds))]
    rows = np.flatnonzero(need.any(axis=-1))
    if len(rows):
        command = command.copy()
        for j in rows:
            f = seeds[j]
            _, outs[j] = safety_filter(
                cast(SafetyPlan, f.plan.safety),
                SafetyState(state.a_est_mps2[j]),
                p[j],
                v[j],
                command[j],
                held[j],
                None if d_hat is None else d_hat[j],
                take_tree(closest, int(j)),
            )
            command[j] = outs[j].command_mps2
    urgent = unsafe if urgent is None else urgent | unsafe
    return check.state, [(None, o) for o in outs], command, urgent


def _avoid_all(
    seeds: Sequence[Flight],
    state: AvoidanceState,
    p: Array,
    v: Array,
    laws: Sequence[LawInput],
    out: StepOutput,
    closest: Closest,
    tx: TransmissionState,
    obstacles: Array,
) -> tuple[AvoidanceState, AvoidanceTick | None]:
    """:func:`~swarmgcs.core.swarm.swarm_avoidance` of every seed of a :func:`uniform` batch as
    one ``(B, N, ·)`` step: each seed's progress ``t/T_total``, elastic factor and slots, its
    obstacles ``(B, K, 3)``; the state ``(B, N, ·)``."""
    plan = seeds[0].plan
    avoidance = plan.avoidance
    if avoidance is None:
        return state, None
    progress = np.array([law.elapsed_s / f.plan.t_total_s for f, law in zip(seeds, laws, strict=True)])[:, None]
    sigma = np.array([float(law.targets.sigma) for law in laws])[:, None]
    p_d = np.stack([law.targets.p_d for law in laws])
    return avoidance_step(
        state, avoidance, p, v, out.command_mps2, closest, progress, sigma, tx.held_mps2, p_d, obstacles
    )
