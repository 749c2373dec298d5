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
    scale = np.minimum(1.0, np.asarray(limit) / np.maximum(norm, 1e-12))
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
