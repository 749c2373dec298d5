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
    norm = np.sqrt(np.einsum("...i,...i->...", u, u))
    if not isinstance(limit, float):
        limit = np.asarray(limit)
    scale = np.minimum(1.0, limit / np.maximum(norm, 1e-12))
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
    p: Array, v: Array, t_from_s: float, t_to_s: float, cmd_times_s: Array, cmd_accels: Array, delay_s: float,
    v_max_mps: float,
) -> tuple[Array, Array]:
    """Carry one vehicle's state ``(3,)`` measured at ``t_from_s`` to ``t_to_s`` under the setpoints
    it holds meanwhile (a Smith predictor; not in the article, whose simulation has no latency).

    ``cmd_times_s`` ``(K,)`` ascending send times and ``cmd_accels`` ``(K, 3)`` the setpoints; each
    reaches the vehicle ``delay_s`` after it was sent and is held until the next one arrives.
    Exact for the point mass of §2.1 while the speed limit is not reached (then it is applied at
    each breakpoint).
    """
    arrive = np.asarray(cmd_times_s, float) + delay_s
    held_idx = int(np.searchsorted(arrive, t_from_s, side="right")) - 1
    t = t_from_s
    p = np.array(p, dtype=float)
    v = np.array(v, dtype=float)
    k = held_idx
    while t < t_to_s - 1e-12:
        a = cmd_accels[k] if k >= 0 else np.zeros(3)
        t_next = min(t_to_s, arrive[k + 1]) if k + 1 < len(arrive) else t_to_s
        tau = t_next - t
        p = p + v * tau + 0.5 * a * tau * tau
        v = saturate(v + a * tau, v_max_mps)
        t = t_next
        k += 1 if k + 1 < len(arrive) and t >= arrive[k + 1] - 1e-12 else 0
    return p, v
