"""The batched simulator (issue 13 part 4): many seeds flown in lock step, one set of arrays.

Every seed is the single-run simulator's flight (:class:`~swarmgcs.sim.simulator.Flight`: its
own world, plan, control-core state and records); the batch steps them tick by tick together
and flies all their plants as one ``(B, N, ·)`` state through the same
:func:`~swarmgcs.core.dynamics.plant_step` (the leading batch axis the core allows). A seed that
reaches its goal leaves the batch at that tick (its rows are dropped, the others' untouched), so
each seed's result is the single-run ``sim``'s to the bit (``tests/test_batch.py``; elementwise
numpy results do not depend on the batch's shape, and the plant reduces only over each
vehicle's own 3-vector).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.aetipc import ControllerState, aetipc_step
from swarmgcs.core.dynamics import PlantState
from swarmgcs.mission.schema import Mission
from swarmgcs.sim.simulator import Flight, Policy, SimResult, start_flight

Array = NDArray[np.float64]
T = TypeVar("T")


def stack_tree(states: Sequence[T]) -> T:
    """States of the seeds of a batch (NamedTuples of arrays, nested, None kept) as one, the
    batch axis leading: each array ``(B, ·)``."""
    first = states[0]
    if first is None:
        return first
    if isinstance(first, tuple):
        return type(first)(*(stack_tree(parts) for parts in zip(*states, strict=True)))  # type: ignore[return-value]
    return np.stack(states)  # type: ignore[return-value]


def take_tree(state: T, keep: NDArray[np.bool_] | NDArray[np.int64] | int) -> T:
    """The rows ``keep`` of a batch's state (a mask, indices or one seed's index)."""
    if state is None:
        return state
    if isinstance(state, tuple):
        return type(state)(*(take_tree(part, keep) for part in state))  # type: ignore[return-value]
    return state[keep]  # type: ignore[index, no-any-return]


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
    laws = [flights[i].law_input(p[j], v[j], t) for j, i in enumerate(active)]
    e = np.stack([law.e for law in laws])
    ev = np.stack([law.ev for law in laws])
    xi = np.array([law.xi for law in laws], dtype=float)[:, None]  # each seed's own clock

    def d_obs() -> Array:
        return np.stack([law.d_obs() for law in laws])

    ctrl, out = aetipc_step(ctrl, e, ev, v, d_obs, t, xi, flights[active[0]].plan.params)
    held = [
        flights[i].after_law(p[j], v[j], t, laws[j], take_tree(ctrl, j), take_tree(out, j))
        for j, i in enumerate(active)
    ]
    return ctrl, np.stack(held)
