"""Perception and avoidance in the control loop (issue 3): the state around the pure core.

:func:`swarmgcs.core.avoidance_command.avoidance_command` is pure; a run also needs what each
vehicle last broadcast (its ``R`` and ``T`` for the cooperative term, §2.4.2), the tunnel
geometry as arrays (look-ahead point, §2.4.3), who can hear whom (communication range, Table 1),
the last perception frame, and a record of where the avoidance weight rose (for the plots). This
class holds that and is the simulator's single call site; the live runtime uses it the same way.

Perception runs at its own frame rate (``perception.rate_hz``, a whole fraction of the control
rate): on a frame tick the layer perceives and builds ``F_OF`` and the weights; between frames
it blends each tick's fresh tracking command with the last frame's ``F_OF`` and weights, as a
vehicle whose camera delivers fewer frames than its controller ticks would.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.avoidance import AvoidanceParams
from swarmgcs.core.avoidance_command import AvoidanceCommand, avoidance_command
from swarmgcs.core.blending import BlendingParams, blend
from swarmgcs.core.perception import PerceptionParams
from swarmgcs.mission.schema import Mission
from swarmgcs.world.tunnel import Closest
from swarmgcs.world.world import World

Array = NDArray[np.float64]

#: Top-down grid of the near-miss map (mission frame, m): covers the Table 1 tunnel
#: (x 10–90 m, centreline y 0–20 m, radius ≤ 20 m) with a margin; 2 m cells.
RISK_X_M = (0.0, 100.0)
RISK_Y_M = (-24.0, 46.0)
RISK_CELL_M = 2.0
#: A vehicle-tick counts as a close pass when its obstacle clearance (surface to surface) is
#: below this: a centre distance under 3.5 m, about twice d_safe = 1.7 m.
NEAR_MISS_M = 2.0


def params_from_mission(m: Mission) -> tuple[PerceptionParams, AvoidanceParams, BlendingParams]:
    """The three parameter sets of the core from a mission's ``perception``/``avoidance`` sections."""
    a = m.avoidance
    perception = PerceptionParams(
        r_blind_m=m.perception.r_blind_m,
        r_sense_m=m.perception.r_sense_m,
        fov_deg=m.perception.fov_deg,
        n_sectors=m.perception.sectors,
        sector_weights=a.sector_weights or None,
        alpha_d_per_m=a.alpha_d_per_m,
        w_ref_m=a.w_ref_m,
        gamma_occ=a.gamma_occ,
    )
    avoidance = AvoidanceParams(
        r_safe_m=a.r_safe_m,
        kappa_r_mps2=a.kappa_r_mps2,
        repulsion_form=a.repulsion_form,
        rotation=a.rotation,
        kappa_t_mps2=a.kappa_t_mps2,
        r_rot_m=a.r_rot_m,
        kappa_w_mps2=a.kappa_w_mps2,
        eta_wall=a.eta_wall,
        kappa_g_mps2=a.kappa_g_mps2,
        lookahead_m=a.lookahead_m,
        lambda_th=a.lambda_th,
        mu_local=a.mu_local,
        alpha_base=a.alpha_base,
        env_gain=a.env_gain,
        env_length_m=a.env_length_m,
        task_gain=a.task_gain,
        k_of=m.gains.k_f,
    )
    blending = BlendingParams(
        rho_min=a.rho_min,
        lambda_obs_m2=a.lambda_obs_m2,
        lambda_wall_m2=a.lambda_wall_m2,
        c_density=a.c_density,
        a_max_mps2=m.limits.a_max_mps2,
    )
    return perception, avoidance, blending


class AvoidanceLayer:
    """One run's avoidance state for ``N`` vehicles; call :meth:`step` once per control tick."""

    def __init__(self, mission: Mission, world: World, capacity: int) -> None:
        self.perception, self.avoidance, self.blending = params_from_mission(mission)
        self.cfg = mission.avoidance
        self.tunnel = world.tunnel
        # The look-ahead point's t against the vehicle's t* (lookahead_m further along the arc),
        # tabulated once: one interpolation a tick.
        self._t_tab = np.linspace(0.0, 1.0, 2001)
        s_tab = np.asarray(world.tunnel.arc_length(self._t_tab), dtype=float)
        self._t_look_tab = np.interp(s_tab + self.avoidance.lookahead_m, s_tab, self._t_tab)
        self.obstacles = np.ascontiguousarray(world.obstacles.centres_m, dtype=float)
        self.gap_m = float(world.obstacles.radii_m.max()) + world.uav_radius_m if len(world.obstacles) else 0.0
        self.range_m = mission.communication.range_m
        self.spacing_m = mission.formation.spacing_m
        self.density_sigma_m = mission.obstacles.density_sigma_m
        n = len(mission.vehicles)
        self.r_nb = np.zeros((n, 3))
        self.t_nb = np.zeros((n, 3))
        #: ρ_avoid per tick ``(T, N)`` and the near-miss count per top-down cell.
        self.rho = np.zeros((capacity, n))
        self.length = 0
        nx = int(round((RISK_X_M[1] - RISK_X_M[0]) / RISK_CELL_M))
        ny = int(round((RISK_Y_M[1] - RISK_Y_M[0]) / RISK_CELL_M))
        self.near_miss = np.zeros((nx, ny), dtype=np.int64)
        self.trapped_ticks = 0
        #: Control ticks per perception frame, the ticks to the next frame, the last frame's output.
        self.frame_ticks = mission.perception_frame_ticks
        self._to_frame = 0
        self._frame: AvoidanceCommand | None = None

    def step(
        self,
        p: Array,
        v: Array,
        u_track: Array,
        closest: Closest,
        progress: float,
        sigma: float,
        held: Array,
    ) -> tuple[Array, NDArray[np.bool_]]:
        """Blend avoidance into ``u_track`` ``(N, 3)``; returns ``(command (N, 3), urgent (N,))``.

        ``closest``: this tick's closest-point query of ``p``; ``progress``: ``t/T_total``;
        ``sigma``: the formation's elastic factor (its diameter is ``2·spacing·σ``);
        ``held``: what each vehicle holds now. ``urgent`` asks the transmission to send at once
        where avoidance dominates (``ρ_avoid ≥ urgent_rho``) and the command moved by more than
        ``urgent_tolerance_mps2`` from what the vehicle holds.
        """
        if self._to_frame > 0 and self._frame is not None:  # between frames: the last frame's field
            self._to_frame -= 1
            frame = self._frame
            u = blend(u_track, frame.f_of, frame.rho_form, frame.rho_avoid, self.blending.a_max_mps2)
            return u, self._urgent(u, frame.rho_avoid, held)
        self._to_frame = self.frame_ticks - 1
        look = self.tunnel.centreline(np.interp(closest.t, self._t_tab, self._t_look_tab))
        if self.cfg.lookahead_lane:  # keep each vehicle's own offset from the centreline
            look += p - closest.point
        out = avoidance_command(
            p,
            v,
            u_track,
            self.obstacles,
            closest.point,
            closest.radius,
            look,
            self.r_nb,
            self.t_nb,
            self.range_m,
            progress,
            2.0 * self.spacing_m * sigma,
            self.perception,
            self.avoidance,
            self.blending,
            self.density_sigma_m,
        )
        self.r_nb, self.t_nb = out.field.r, out.field.t  # broadcast for the next frame's C
        self._frame = out
        # The near-miss map and the local-minimum time count control ticks: a frame stands for
        # the frame_ticks ticks it is held.
        near = out.d_obs_m - self.gap_m < NEAR_MISS_M
        if np.count_nonzero(near):
            ix = ((p[near, 0] - RISK_X_M[0]) / RISK_CELL_M).astype(int)
            iy = ((p[near, 1] - RISK_Y_M[0]) / RISK_CELL_M).astype(int)
            ok = (ix >= 0) & (ix < self.near_miss.shape[0]) & (iy >= 0) & (iy < self.near_miss.shape[1])
            np.add.at(self.near_miss, (ix[ok], iy[ok]), self.frame_ticks)
        self.trapped_ticks += int(np.count_nonzero(out.field.trapped)) * self.frame_ticks
        return out.u, self._urgent(out.u, out.rho_avoid, held)

    def _urgent(self, u: Array, rho_avoid: Array, held: Array) -> NDArray[np.bool_]:
        """Vehicles to send to at once: avoidance dominates and the command moved (see :meth:`step`);
        also records this tick's ρ_avoid."""
        if self.length < self.rho.shape[0]:
            self.rho[self.length] = rho_avoid
            self.length += 1
        urgent = rho_avoid >= self.cfg.urgent_rho
        if np.count_nonzero(urgent):  # count_nonzero: a cheaper any() on (N,) masks
            moved = u - held
            urgent &= np.einsum("ni,ni->n", moved, moved) > self.cfg.urgent_tolerance_mps2**2
        return urgent

    def metrics(self, dt_s: float) -> dict[str, Any]:
        """Figures for the run's metrics: mean/p90 of ρ_avoid, local-minimum time, near misses.

        ``near_miss_cells`` is the sparse near-miss map ``[[ix, iy, vehicle-ticks], ...]`` on the
        ``RISK_*`` grid (a list, so the bench leaves it out of its statistics and the heat map
        reads it from ``runs.jsonl``).
        """
        rho = self.rho[: self.length]
        ix, iy = np.nonzero(self.near_miss)
        return {
            "avoidance_weight_mean": float(rho.mean()) if rho.size else 0.0,
            "avoidance_weight_p90": float(np.percentile(rho, 90)) if rho.size else 0.0,
            "local_minimum_time_s": self.trapped_ticks * dt_s,
            "near_miss_time_s": float(self.near_miss.sum() * dt_s),
            "near_miss_cells": [[int(a), int(b), int(self.near_miss[a, b])] for a, b in zip(ix, iy, strict=True)],
        }
