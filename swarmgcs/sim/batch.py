"""The batched simulator (issue 13 part 4): many seeds flown in lock step, one set of arrays.

Every seed is the single-run simulator's flight (:class:`~swarmgcs.sim.simulator.Flight`: its
own world, plan, control-core state and records). Each tick the batch runs every seed's first
half of :func:`~swarmgcs.core.swarm.swarm_step` (targets, the law's input), then the composite
AETIPC law of all seeds as one :func:`~swarmgcs.core.aetipc.aetipc_step` over ``(B, N, ·)``
arrays (its memory kept batched here), then every seed's second half (avoidance, observer,
lead, safety filter, transmission, the goal test), and flies all plants as one ``(B, N, ·)``
state through :func:`~swarmgcs.core.dynamics.plant_step`: the leading batch axis the core
allows. A seed that reaches its goal leaves the batch at that tick (its rows are dropped, the
others' untouched), so each seed's result is the single-run ``sim``'s to the bit
(``tests/test_batch.py``): the law and the plant are elementwise per vehicle (their only
reductions are over a vehicle's own 3-vector or its own trigger window), and each seed's
progress factor and obstacle distances are its own.

What is still flown seed by seed (the formation targets, perception and avoidance, the safety
filter with each seed's obstacles, the transmission) is most of a tick's CPU: see
``docs/decisions.md`` (issue 13 part 4) for the measured ratio and what batching the rest takes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.aetipc import ControllerState, aetipc_step
from swarmgcs.core.dynamics import PlantState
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
    return np.stack(states)


def _take(state: Any, keep: Any) -> Any:
    if state is None:
        return None
    if isinstance(state, tuple):
        return type(state)(*(_take(part, keep) for part in state))
    return state[keep]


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
    # AETIPC's law steps every seed at once, its memory kept (B, N, ·) here; the baseline's
    # step (issue 13) is flown seed by seed.
    aetipc = first.baseline is None
    ctrl = stack_tree([f.state.controller for f in flights]) if aetipc else None
    for k in range(first.max_ticks):
        t = k * dt_s
        if ctrl is not None:
            ctrl, held = _aetipc_tick(flights, active, ctrl, body, t)
        else:
            held = np.stack([flights[i].control(body.p[j], body.v[j], t) for j, i in enumerate(active)])
        done = np.array([flights[i].reached for i in active])
        if done.any():
            keep = ~done
            active, body, held = active[keep], take_plants(body, keep), held[keep]
            ctrl = take_tree(ctrl, keep) if ctrl is not None else None
            if progress is not None:
                progress(len(flights) - len(active), len(flights))
            if not len(active):
                break
        body = first.fly(body, held)
    if progress is not None and len(active):
        progress(len(flights), len(flights))
    return [f.result() for f in flights]


def _aetipc_tick(
    flights: Sequence[Flight], active: NDArray[np.int64], ctrl: ControllerState, body: PlantState, t: float
) -> tuple[ControllerState, Array]:
    """One AETIPC tick of the active seeds: each seed's targets and law input, the composite
    law of all of them as one ``(B, N, ·)`` step, then each seed's avoidance, filter and
    transmission. Returns the law's new memory and what every vehicle holds ``(B, N, 3)``."""
    p, v = body.p, body.v
    closest: list[Closest | None] = [None] * len(active)
    tunnel = flights[active[0]].world.tunnel
    if isinstance(tunnel, Tunnel) and all(flights[i].world.tunnel == tunnel for i in active):
        # One tunnel (the seeds draw only the obstacles): every seed's closest points at once.
        guesses = [flights[i].state.t_guess for i in active]
        known = [g for g in guesses if g is not None]
        if not known or len(known) == len(guesses):  # the first tick's or warm starts: all alike
            both = tunnel.closest(p, np.stack(known) if known else None)
            closest = [take_tree(both, j) for j in range(len(active))]
    laws = [flights[i].law_input(p[j], v[j], t, closest[j]) for j, i in enumerate(active)]
    e = np.stack([law.e for law in laws])
    ev = np.stack([law.ev for law in laws])
    xi = np.array([law.xi for law in laws], dtype=float)[:, None]  # each seed's own clock

    def d_obs() -> Array:
        return np.stack([law.d_obs() for law in laws])

    forces = [law.f_consensus for law in laws]
    f_consensus: Array | float = 0.0
    if any(not isinstance(f, float) or f != 0.0 for f in forces):  # a consensus term (issue 13)
        f_consensus = np.stack([np.broadcast_to(f, e.shape[1:]) for f in forces])
    ctrl, out = aetipc_step(ctrl, e, ev, v, d_obs, t, xi, flights[active[0]].plan.params, f_consensus=f_consensus)
    held = [
        flights[i].after_law(p[j], v[j], t, laws[j], take_tree(ctrl, j), take_tree(out, j))
        for j, i in enumerate(active)
    ]
    return ctrl, np.stack(held)
