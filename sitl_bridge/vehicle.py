"""Physics of the whole swarm at once: the shared point mass (article §2.1), on the ground
until takeoff, falling when its motors are off.

State lives in ``(N, 3)`` arrays in the mission frame (x along the tunnel, y left, z up; m, m/s,
m/s²). The integrator is :func:`swarmgcs.core.dynamics.point_mass_step`, the acceleration lag
:func:`swarmgcs.core.dynamics.lag_step`: this module adds only what a real vehicle has and the
article's point mass does not (ground contact, gravity with motors off, wind, estimate noise).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import lag_step, point_mass_step

from .config import DynamicsConfig

Array = NDArray[np.float64]

#: Standard gravity (m/s²), what a vehicle with its motors off falls with.
GRAVITY_MPS2 = 9.80665


class Fleet:
    """N point masses stepped together at a fixed ``dt``.

    ``thrust[i]`` False (disarmed, crashed or failed) makes vehicle i fall freely if airborne
    and stay put on the ground. A landed vehicle leaves the ground only when its commanded
    vertical acceleration is upward (z > 0), as a multicopter needs thrust above hover.
    """

    def __init__(self, homes_m: Array, dyn: DynamicsConfig) -> None:
        homes = np.asarray(homes_m, dtype=float).reshape(-1, 3)
        self.n = homes.shape[0]
        self.dyn = dyn
        self.p = homes.copy()
        self.v = np.zeros_like(self.p)
        self.a = np.zeros_like(self.p)
        self.ground_z = homes[:, 2].copy()
        self.landed = np.ones(self.n, dtype=bool)
        self.thrust = np.zeros(self.n, dtype=bool)
        self.a_cmd = np.zeros_like(self.p)
        self.steps = 0
        self._wind = np.asarray(dyn.wind_mps, dtype=float)
        self._rng = np.random.default_rng(dyn.seed)

    def step(self, dt_s: float) -> Array:
        """Advance one step with ``self.a_cmd`` / ``self.thrust``; returns touchdown speeds
        (m/s, ≥ 0) of vehicles that reached the ground this step, 0 elsewhere."""
        dyn = self.dyn
        thrust = self.thrust
        lifting = thrust & (self.a_cmd[:, 2] > 1e-9)
        stay = self.landed & ~lifting
        a_lagged = lag_step(self.a, self.a_cmd, dt_s, dyn.tau_s)
        if dyn.wind_drag_per_s > 0.0:
            a_lagged = a_lagged + dyn.wind_drag_per_s * (self._wind - self.v)
        gravity = np.array([0.0, 0.0, -GRAVITY_MPS2])
        a_eff = np.where(thrust[:, None], a_lagged, gravity)
        p_next, v_next = point_mass_step(self.p, self.v, a_eff, dt_s, dyn.v_max_mps, dyn.a_max_mps2)
        falling = ~thrust
        if falling.any():
            # Free fall is not limited by the autopilot's a_max / v_max.
            pf, vf = point_mass_step(
                self.p[falling], self.v[falling], a_eff[falling], dt_s, math.inf, math.inf
            )
            p_next[falling], v_next[falling] = pf, vf
        p_next[stay] = self.p[stay]
        v_next[stay] = 0.0
        a_eff[stay] = 0.0
        below = (p_next[:, 2] < self.ground_z) | (
            (p_next[:, 2] <= self.ground_z) & (v_next[:, 2] <= 0.0)
        )
        touch = below & ~stay
        impact = np.where(touch, np.maximum(0.0, -v_next[:, 2]), 0.0)
        p_next[below, 2] = self.ground_z[below]
        v_next[below] = 0.0
        a_eff[below] = 0.0
        self.p, self.v, self.a = p_next, v_next, a_eff
        self.landed = stay | below
        self.steps += 1
        return impact

    def measured_position(self, i: int) -> Array:
        """Position estimate of vehicle i: truth plus white noise of σ ``position_noise_m``."""
        if self.dyn.position_noise_m <= 0.0:
            return self.p[i]
        return self.p[i] + self._rng.normal(0.0, self.dyn.position_noise_m, 3)

    def measured_positions(self) -> Array:
        """Position estimates of all vehicles, ``(N, 3)`` (one noise draw per call)."""
        if self.dyn.position_noise_m <= 0.0:
            return self.p
        return self.p + self._rng.normal(0.0, self.dyn.position_noise_m, self.p.shape)
