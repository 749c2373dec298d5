"""Disturbance observer: each vehicle's unmodelled acceleration, estimated online (issue 11).

Not in the article, whose plant is an ideal point mass. A real vehicle answering acceleration
setpoints adds what no setpoint asked for: drag (PX4 SIH: 1 m/s² per m/s), a thrust bias, wind,
and the autopilot's own response (delay, lag, rate limit). The ground station has what it needs
to see it: the setpoint each vehicle holds and the velocity it reports. The observer runs a
nominal model of the response (the setpoint delayed by ``model_delay_s`` through a first-order lag
``model_tau_s``) and a second-order Luenberger observer on velocity and disturbance:

    v̂' = a_nom + d̂ + l1·(v − v̂),   d̂' = l2·(v − v̂),   l1 = 2ζω, l2 = ω²

so ``d̂`` follows a constant disturbance with no steady error, and noise above ω is filtered.
The command sent is then ``u − d̂`` (:func:`compensate`): the vehicle flies what the law asked.

Pure and vectorised over ``(..., N, 3)``: the state goes in and comes out.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import saturate

Array = NDArray[np.float64]


class ObserverParams(NamedTuple):
    bandwidth_rad_s: float  #: ω of the observer's error dynamics
    damping: float  #: ζ
    model_delay_s: float  #: nominal delay of the vehicle's response to a setpoint
    model_tau_s: float  #: nominal first-order lag after that delay
    max_mps2: float  #: the estimate's norm is kept within this
    dt_s: float  #: the control period the observer is stepped at


class ObserverState(NamedTuple):
    v_hat: Array  #: (..., N, 3) the observer's velocity
    d_hat: Array  #: (..., N, 3) the disturbance estimate (m/s²)
    queue: Array  #: (..., N, K, 3) the last K held setpoints, newest first (nominal delay line)
    a_nom: Array  #: (..., N, 3) the nominal response after the lag
    started: bool  #: False until the first measurement seeds v̂


def observer_init(shape: tuple[int, ...], params: ObserverParams) -> ObserverState:
    """A fresh observer for vehicles of shape ``shape`` (e.g. ``(N,)``): no disturbance known."""
    k = max(int(round(params.model_delay_s / params.dt_s)), 0) + 1
    z = np.zeros(shape + (3,))
    return ObserverState(z, z.copy(), np.zeros(shape + (k, 3)), z.copy(), False)


def observer_step(state: ObserverState, v: Array, held_mps2: Array, params: ObserverParams) -> ObserverState:
    """Advance one control period: ``held_mps2`` is what each vehicle held over the period just
    ended, ``v`` the velocity measured at its end. Returns the new state."""
    if not state.started:  # the first sample only seeds v̂ (nothing held yet to compare with)
        q = np.repeat(np.asarray(held_mps2, float)[..., None, :], state.queue.shape[-2], axis=-2)
        return ObserverState(np.array(v, dtype=float), state.d_hat, q, np.array(held_mps2, float), True)
    dt = params.dt_s
    q = state.queue
    if q.shape[-2] > 1:
        q = np.concatenate((np.asarray(held_mps2, float)[..., None, :], q[..., :-1, :]), axis=-2)
    else:
        q = np.asarray(held_mps2, float)[..., None, :].copy()
    u_delayed = q[..., -1, :]
    if params.model_tau_s > 0.0:
        a_nom = state.a_nom + (u_delayed - state.a_nom) * (1.0 - math.exp(-dt / params.model_tau_s))
    else:
        a_nom = u_delayed
    w = params.bandwidth_rad_s
    l1, l2 = 2.0 * params.damping * w * dt, w * w * dt
    v_pred = state.v_hat + (a_nom + state.d_hat) * dt
    r = v - v_pred
    d_hat = saturate(state.d_hat + l2 * r, params.max_mps2)
    return ObserverState(v_pred + l1 * r, d_hat, q, a_nom, True)


def compensate(command_mps2: Array, d_hat: Array, a_max_mps2: float) -> Array:
    """The setpoint that makes the vehicle fly ``command``: ``sat(command − d̂, a_max)``."""
    return saturate(command_mps2 - d_hat, a_max_mps2)
