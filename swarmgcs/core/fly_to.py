"""One control tick of point-to-point flight (staging, the finish; issue 11, item 5).

The AETIPC law tracks the speed-limited reference of :mod:`swarmgcs.core.reference` (``e =
p_ref − p``, ``ev = v_ref − v``, as the formation phase tracks its moving targets) instead of a
step of the target, and the event-triggered transmission decides which vehicles get the new
command. :class:`~swarmgcs.flight.runner.FlightRunner` flies it on telemetry; the tests fly it
on the identified plants. Pure: state in → state out, ``(N, 3)`` arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmgcs.core.aetipc import (
    AetipcParams,
    ControllerState,
    StepOutput,
    aetipc_step,
    controller_init,
)
from swarmgcs.core.observer import (
    ObserverParams,
    ObserverState,
    compensate,
    observer_init,
    observer_step,
)
from swarmgcs.core.reference import (
    SegmentPlan,
    SegmentState,
    segment_arrived,
    segment_init,
    segment_plan,
    segment_step,
)
from swarmgcs.core.safety import SafetyOut, SafetyPlan, SafetyState, safety_filter, safety_init
from swarmgcs.core.transmission import TransmissionState, transmission_init, transmission_step
from swarmgcs.mission.schema import FlyToConfig, TransmissionConfig

Array = NDArray[np.float64]


class FlyToState(NamedTuple):
    plan: SegmentPlan
    reference: SegmentState
    controller: ControllerState
    transmission: TransmissionState
    observer: ObserverState | None = None  #: the disturbance observer (issue 11), None: off
    safety: SafetyState | None = None  #: the safety filter's memory (issue 12), None: not yet

    @property
    def reference_arrived(self) -> bool:
        """Every vehicle's reference is on its target."""
        return bool(segment_arrived(self.reference, self.plan).all())


class FlyToTick(NamedTuple):
    p_ref: Array  #: ``(N, 3)`` the reference point this tick
    v_ref: Array  #: ``(N, 3)`` its velocity
    out: StepOutput  #: the AETIPC step's output (command, fired, threshold, ‖e‖)
    sent: NDArray[np.bool_]  #: ``(N,)`` who gets a new setpoint
    held_mps2: Array  #: ``(N, 3)`` what every vehicle holds after this tick
    reference_arrived: bool  #: every reference is on its target
    safety: SafetyOut | None = None  #: what the safety filter did this tick (issue 12)


def fly_to_init(
    p: Array,
    targets: ArrayLike,
    cfg: FlyToConfig,
    params: AetipcParams,
    transmission: TransmissionState | None = None,
    observer: ObserverParams | None = None,
    observer_state: ObserverState | None = None,
) -> FlyToState:
    """Start a fly-to from the vehicles' positions ``p`` to ``targets`` ``(N, 3)``: the references
    at rest where the vehicles are, all arriving together; fresh controller memory;
    ``transmission`` what the vehicles hold (default: nothing sent yet, the first tick sends);
    ``observer`` the disturbance observer's parameters (None: off), ``observer_state`` what it
    has learnt so far (default: nothing)."""
    n = np.shape(p)[0]
    plan = segment_plan(p, targets, cfg.speed_mps, cfg.accel_mps2, together=True)
    obs = None
    if observer is not None:
        obs = observer_state if observer_state is not None else observer_init((n,), observer)
    return FlyToState(
        plan,
        segment_init(plan),
        controller_init((n,), params),
        transmission_init((n,)) if transmission is None else transmission,
        obs,
    )


def fly_to_step(
    state: FlyToState,
    p: Array,
    v: Array,
    t_s: float,
    t_rel_s: float,
    params: AetipcParams,
    tx_cfg: TransmissionConfig,
    keepalive_s: float | None = None,
    observer: ObserverParams | None = None,
    observed: tuple[Array, Array] | None = None,
    safety: SafetyPlan | None = None,
) -> tuple[FlyToState, FlyToTick]:
    """One tick at mission time ``t_s`` (``t_rel_s`` since the fly-to began, the trigger's clock):
    advance the references by one control period, fly the AETIPC law at them and decide the
    transmissions. No obstacles (``d_obs`` infinite, as before), no progress factor. With
    ``observer`` (and an observer state) the command is compensated for the estimated
    disturbance, as in the formation phase (``observed`` as in
    :func:`~swarmgcs.core.swarm.swarm_step`). With ``safety`` every command goes through the
    safety filter (issue 12: staging and the finish keep the vehicles apart and off the walls)."""
    ref, p_ref, v_ref = segment_step(state.reference, state.plan, params.dt_s)
    n = p.shape[0]
    ctrl, out = aetipc_step(state.controller, p_ref - p, v_ref - v, v, np.full(n, np.inf), t_rel_s, 0.0, params)
    command, obs = out.command_mps2, state.observer
    if obs is not None and observer is not None:
        v_seen, held_seen = (v, state.transmission.held_mps2) if observed is None else observed
        obs = observer_step(obs, v_seen, held_seen, observer)
        command = compensate(command, obs.d_hat, params.a_max_mps2)
    safe, memory, urgent = None, state.safety, None
    if safety is not None:
        held = state.transmission.held_mps2
        memory = safety_init(p, held) if memory is None else memory
        memory, safe = safety_filter(safety, memory, p, v, command, held, obs.d_hat if obs is not None else None)
        command, urgent = safe.command_mps2, safe.unsafe_held
    tx, sent = transmission_step(state.transmission, command, out.fired, t_s, tx_cfg, keepalive_s, urgent)
    new = FlyToState(state.plan, ref, ctrl, tx, obs, memory)
    return new, FlyToTick(p_ref, v_ref, out, sent, tx.held_mps2, new.reference_arrived, safe)
