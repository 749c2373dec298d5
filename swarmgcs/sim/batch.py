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

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import PlantState
from swarmgcs.mission.schema import Mission
from swarmgcs.sim.simulator import Flight, Policy, SimResult, start_flight


def stack_plants(bodies: Sequence[PlantState]) -> PlantState:
    """The plants of a batch as one state, the batch axis leading: ``(B, N, ·)``."""
    fields = [np.stack(parts) if parts[0] is not None else None for parts in zip(*bodies, strict=True)]
    return PlantState(*fields)


def take_plants(body: PlantState, keep: NDArray[np.bool_] | NDArray[np.int64]) -> PlantState:
    """The rows ``keep`` of a batch's plant state (a mask or indices over the batch axis)."""
    return PlantState(*(None if f is None else f[keep] for f in body))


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
    for k in range(first.max_ticks):
        t = k * dt_s
        held = np.stack([flights[i].control(body.p[j], body.v[j], t) for j, i in enumerate(active)])
        done = np.array([flights[i].reached for i in active])
        if done.any():
            keep = ~done
            active, body, held = active[keep], take_plants(body, keep), held[keep]
            if progress is not None:
                progress(len(flights) - len(active), len(flights))
            if not len(active):
                break
        body = first.fly(body, held)
    if progress is not None and len(active):
        progress(len(flights), len(flights))
    return [f.result() for f in flights]
