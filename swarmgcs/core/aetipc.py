"""One AETIPC control step for every vehicle (article §2.3.6–§2.3.9): the core's entry point.

The simulator, the bench and the live runtime call :func:`aetipc_step` with the same arrays; it
composes the trigger, the impulse, the anti-windup between-trigger law and the terminal law.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import saturate
from swarmgcs.core.laws import (
    between_trigger_law,
    composite_law,
    impulse_law,
    integral_decay,
    integral_update,
    norm,
    terminal_law,
)
from swarmgcs.core.trigger import TriggerState, trigger_init, trigger_step
from swarmgcs.mission.schema import (
    GainsConfig,
    ImpulseConfig,
    Mission,
    TerminalConfig,
    TriggerConfig,
)

Array = NDArray[np.float64]


class AetipcParams(NamedTuple):
    """The parameters one control step needs (from the mission)."""

    trigger: TriggerConfig
    impulse: ImpulseConfig
    gains: GainsConfig
    terminal: TerminalConfig
    a_max_mps2: float
    dt_s: float

    @classmethod
    def from_mission(cls, m: Mission) -> AetipcParams:
        return cls(m.trigger, m.impulse, m.gains, m.terminal, m.limits.a_max_mps2, m.dt_s)


class ControllerState(NamedTuple):
    trigger: TriggerState
    integral_ms: Array  #: anti-windup integral I_i, ``(..., N, 3)`` m·s


class StepOutput(NamedTuple):
    command_mps2: Array  #: tracking command after saturation, ``(..., N, 3)``
    fired: NDArray[np.bool_]  #: the trigger fired this step, ``(..., N)``
    threshold_m: Array  #: δ^final used this step, ``(..., N)``
    error_m: Array  #: ‖e_i‖, ``(..., N)``


def controller_init(
    shape: tuple[int, ...], params: AetipcParams, first_error_m: Array | None = None
) -> ControllerState:
    """Fresh controller memory for vehicles of shape ``shape`` (e.g. ``(N,)`` or ``(B, N)``)."""
    return ControllerState(trigger_init(shape, params.trigger, first_error_m), np.zeros(shape + (3,)))


def aetipc_step(
    state: ControllerState,
    e: Array,
    ev: Array,
    v: Array,
    d_obs_m: Array | Callable[[], Array],
    t_s: float,
    xi: Array | float,
    params: AetipcParams,
    f_optical: Array | float = 0.0,
    f_consensus: Array | float = 0.0,
) -> tuple[ControllerState, StepOutput]:
    """The composite AETIPC law for all vehicles at once (§2.3.9, Eq. 50).

    ``e = p^d − p`` and ``ev = v^d − v`` ``(..., N, 3)``; ``v`` the vehicles' velocities;
    ``d_obs_m`` distance to the nearest obstacle surface ``(..., N)``, or a function that returns
    it (only the impulse law needs it: it is then computed only on ticks where a vehicle fires);
    ``xi`` the progress factor of §2.3.6 (``gains.damping: absolute`` replaces ``ev`` by ``−v``,
    the article's literal law); ``f_optical``/``f_consensus`` the §2.3.8 inputs (zero until perception and
    the bus supply them). Returns the new state and the saturated command.
    """
    if params.gains.damping == "absolute":  # the article as printed: k_d·(−v), k_b·(−v)
        ev = -v
    e_norm = norm(e)
    trig, fired, threshold = trigger_step(state.trigger, e_norm, t_s, xi, params.trigger)
    integral = integral_update(state.integral_ms, e, params.dt_s, params.gains.i_max_ms)
    integral_eff = integral * integral_decay(v, params.gains.c_v_s2pm2)[..., None]
    # The composite law picks one law per vehicle; only the laws some vehicle needs are
    # evaluated (the same result as evaluating all three: each is elementwise per vehicle).
    terminal = e_norm < params.terminal.d_term_m
    not_fired = ~fired
    zeros = np.zeros(e.shape)
    if np.count_nonzero(fired):  # count_nonzero: a cheaper any() on (N,) masks
        d_obs = d_obs_m() if callable(d_obs_m) else d_obs_m
        u_imp = impulse_law(e, e_norm, d_obs, params.impulse, params.a_max_mps2)
    else:
        u_imp = zeros
    need_term = np.count_nonzero(terminal & not_fired)
    u_term = terminal_law(e, e_norm, ev, params.terminal) if need_term else zeros
    if np.count_nonzero(not_fired & ~terminal):
        e_law = e
        e_max = params.gains.e_max_m
        if e_max > 0.0 and np.count_nonzero(e_norm > e_max):
            # issue 11: a far target is approached at a bounded speed (k_p·e_max/k_d), not
            # with a command that grows with the distance and saturates a lagging plant
            e_law = e * np.minimum(1.0, e_max / np.maximum(e_norm, 1e-12))[..., None]
        u_nt = between_trigger_law(e_law, ev, integral_eff, f_optical, f_consensus, params.gains)
    else:
        u_nt = zeros
    u = composite_law(fired, e_norm, u_imp, u_term, u_nt, params.terminal.d_term_m)
    return ControllerState(trig, integral), StepOutput(saturate(u, params.a_max_mps2), fired, threshold, e_norm)
