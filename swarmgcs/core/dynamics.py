"""Point-mass vehicle dynamics (article §2.1), shared by the simulator and the emulator.

All arrays are ``(..., N, 3)`` in the mission frame; positions in m, velocities in m/s,
accelerations in m/s². The acceleration is the net (kinematic) acceleration: the autopilot
compensates gravity, as PX4 and ArduPilot do for an acceleration setpoint.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def saturate(u: Array, limit: float | Array) -> Array:
    """``sat(u, a)`` of the spec: scale each 3-vector down to norm ``limit`` if longer (§2.1).

    ``u``: ``(..., 3)``; ``limit``: scalar or broadcastable to ``u[..., 0]``. Returns a new array.
    """
    sq = np.einsum("...i,...i->...", u, u)
    if isinstance(limit, float):
        # Nothing to scale (the common case): ‖u‖² ≤ fl(limit²) gives ‖u‖ ≤ limit, so every scale
        # below would be exactly 1; skip the arithmetic (u·1 is u to the bit). NaN: the long way.
        if limit >= 1e-12 and np.count_nonzero(sq <= limit * limit) == sq.size:
            return u.copy()
    else:
        limit = np.asarray(limit)
    scale = np.minimum(1.0, limit / np.maximum(np.sqrt(sq), 1e-12))
    return u * scale[..., None]


def point_mass_step(
    p: Array, v: Array, a: Array, dt_s: float, v_max_mps: float, a_max_mps2: float
) -> tuple[Array, Array]:
    """One step of the article's discrete point mass (§2.1, Eqs. 3–6).

    ``p(k+1) = p(k) + v(k)·Δt``; ``v(k+1) = v(k) + sat(a(k), a_max)·Δt``, then the speed limit
    by scalar projection ``v ← min(v_max/‖v‖, 1)·v``. Returns ``(p_next, v_next)``.
    """
    a_sat = saturate(a, a_max_mps2)
    p_next = p + v * dt_s
    v_next = saturate(v + a_sat * dt_s, v_max_mps)
    return p_next, v_next


def lag_step(a_actual: Array, a_cmd: Array, dt_s: float, tau_s: float) -> Array:
    """First-order lag of the realised acceleration toward the command (not in the article).

    Models an autopilot's attitude loop for the emulator: ``ȧ = (a_cmd − a)/τ``, discretised
    exactly (``a += (a_cmd − a)·(1 − e^{−Δt/τ})``). ``tau_s <= 0`` means no lag.
    """
    if tau_s <= 0.0:
        return np.array(a_cmd, dtype=float, copy=True)
    alpha = 1.0 - np.exp(-dt_s / tau_s)
    return a_actual + (a_cmd - a_actual) * alpha



def predict_held(
    p: Array, v: Array, t_from_s: float | Array, t_to_s: float | Array, cmd_times_s: Array, cmd_accels: Array,
    delay_s: float | Array, v_max_mps: float,
) -> tuple[Array, Array]:
    """Carry each vehicle's state measured at ``t_from_s`` to ``t_to_s`` under the setpoints it
    holds meanwhile (a Smith predictor; not in the article, whose simulation has no latency).

    ``p, v``: ``(N, 3)`` (or one vehicle's ``(3,)``); ``t_from_s``, ``t_to_s``, ``delay_s``:
    scalars or ``(N,)``. ``cmd_times_s`` ``(N, K)`` (``(K,)``) ascending send times per vehicle,
    ``-inf`` for slots not used yet, and ``cmd_accels`` ``(N, K, 3)`` (``(K, 3)``) the setpoints;
    each reaches the vehicle ``delay_s`` after it was sent and is held until the next one
    arrives. Exact for the point mass of §2.1 while the speed limit is not reached (then it is
    applied at each breakpoint). Vectorised over the vehicles: one pass per setpoint that
    arrives inside the window (usually one or two), not one call per vehicle.
    """
    single = np.ndim(p) == 1
    p = np.array(p, dtype=float, ndmin=2)
    v = np.array(v, dtype=float, ndmin=2)
    n = p.shape[0]
    times = np.asarray(cmd_times_s, float).reshape(n, -1)
    accels = np.asarray(cmd_accels, float).reshape(n, -1, 3)
    t_from = np.broadcast_to(np.asarray(t_from_s, float), (n,))
    t_to = np.broadcast_to(np.asarray(t_to_s, float), (n,))
    arrive = times + np.broadcast_to(np.asarray(delay_s, float), (n,))[:, None]
    k_len = arrive.shape[1]
    rows = np.arange(n)
    k = np.count_nonzero(arrive <= t_from[:, None], axis=1) - 1  # the setpoint held at t_from
    t = t_from.copy()
    active = t < t_to - 1e-12
    while active.any():
        a = np.where((k >= 0)[:, None], accels[rows, np.maximum(k, 0)] if k_len else 0.0, 0.0)
        has_next = k + 1 < k_len
        next_arrive = arrive[rows, np.minimum(k + 1, k_len - 1)] if k_len else t_to
        t_next = np.where(has_next, np.minimum(t_to, next_arrive), t_to)
        tau = (t_next - t)[:, None]
        p = np.where(active[:, None], p + v * tau + 0.5 * a * tau * tau, p)
        v = np.where(active[:, None], saturate(v + a * tau, v_max_mps), v)
        t = np.where(active, t_next, t)
        k = k + (active & has_next & (t >= next_arrive - 1e-12))
        active = t < t_to - 1e-12
    return (p[0], v[0]) if single else (p, v)
