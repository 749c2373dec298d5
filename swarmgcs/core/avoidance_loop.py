"""Perception and avoidance in the control loop (issue 3), as a pure step (issue 14).

:func:`~swarmgcs.core.avoidance_command.avoidance_command` is one perception frame's command; a
run also needs what each vehicle last broadcast (its ``R`` and ``T`` for the cooperative term,
§2.4.2), the tunnel geometry as arrays (look-ahead point, §2.4.3), who can hear whom
(communication range, Table 1) and the last perception frame. That memory is an
:class:`AvoidanceState` (part of :class:`~swarmgcs.core.swarm.SwarmState`); the per-flight
constants an :class:`AvoidancePlan`; :func:`avoidance_step` takes a state and returns a new one
with an :class:`AvoidanceTick`, which the caller records (the simulator's near-miss map and
``ρ_avoid`` history, :mod:`swarmgcs.sim.avoidance_record`).

Perception runs at its own frame rate (``perception.rate_hz``, a whole fraction of the control
rate): on a frame tick the step perceives and builds ``F_OF`` and the weights; between frames
it blends each tick's fresh tracking command with the last frame's ``F_OF`` and weights, as a
vehicle whose camera delivers fewer frames than its controller ticks would.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.avoidance import AvoidanceParams
from swarmgcs.core.avoidance_command import AvoidanceCommand, avoidance_command
from swarmgcs.core.blending import BlendingParams, blend
from swarmgcs.core.perception import PerceptionParams
from swarmgcs.mission.schema import Mission
from swarmgcs.world.tunnel import Closest, Tunnel, TunnelGeometry
from swarmgcs.world.world import World

Array = NDArray[np.float64]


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
        rotation_velocity=a.rotation_velocity,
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


@dataclass(frozen=True, eq=False)
class AvoidancePlan:
    """Per-flight constants of the avoidance step: parameters, tunnel tables, obstacles."""

    perception: PerceptionParams
    avoidance: AvoidanceParams
    blending: BlendingParams
    tunnel: TunnelGeometry
    t_tab: Array  #: (2001,) centreline parameters t
    t_look_tab: Array  #: (2001,) the look-ahead point's t for a vehicle at each t_tab (lookahead_m further on)
    obstacles_m: Array  #: (K, 3) obstacle centres, m
    range_m: float  #: communication range: who hears whose broadcast fields, m
    spacing_m: float  #: formation spacing (its diameter is 2·spacing·σ), m
    density_sigma_m: float  #: σ of the §3.1.2 obstacle density, m
    lookahead_lane: bool  #: each vehicle keeps its own offset from the centreline in the look-ahead point
    urgent_rho: float  #: ρ_avoid at or above which a moved command is sent at once
    urgent_tolerance_mps2: float  #: how far the command must have moved from what is held, m/s²
    frame_ticks: int  #: control ticks per perception frame
    slot_wall_m: float = 0.0  #: the wall distance a slot nearer the wall is felt at, m (0: off)

    @classmethod
    def build(cls, mission: Mission, world: World) -> AvoidancePlan:
        perception, avoidance, blending = params_from_mission(mission)
        cfg = mission.avoidance
        # The look-ahead point's t against the vehicle's t* (lookahead_m further along the arc),
        # tabulated once: one interpolation a tick.
        t_tab = np.linspace(0.0, 1.0, 2001)
        s_tab = np.asarray(world.tunnel.arc_length(t_tab), dtype=float)
        t_look_tab = np.interp(s_tab + avoidance.lookahead_m, s_tab, t_tab)
        return cls(
            perception,
            avoidance,
            blending,
            world.tunnel,
            t_tab,
            t_look_tab,
            np.ascontiguousarray(world.obstacles.centres_m, dtype=float),
            mission.communication.range_m,
            mission.formation.spacing_m,
            mission.obstacles.density_sigma_m,
            cfg.lookahead_lane,
            cfg.urgent_rho,
            cfg.urgent_tolerance_mps2,
            mission.perception_frame_ticks,
            cfg.slot_wall_m,
        )


class AvoidanceState(NamedTuple):
    """What the avoidance step remembers from one tick to the next."""

    r_nb: Array  #: (N, 3) the repulsion R each vehicle last broadcast (§2.4.2)
    t_nb: Array  #: (N, 3) the rotation T each vehicle last broadcast
    to_frame: int  #: control ticks until the next perception frame
    frame: AvoidanceCommand | None  #: the last perception frame's output, None before the first


class AvoidanceTick(NamedTuple):
    """One tick's output: the command and what the caller records."""

    command_mps2: Array  #: (N, 3) the tracking command with avoidance blended in
    urgent: NDArray[np.bool_]  #: (N,) send now: avoidance dominates and the command moved
    rho_avoid: Array  #: (N,) this tick's avoidance weight
    perceived: AvoidanceCommand | None  #: the frame perceived on this tick (None between frames)


def avoidance_init(n: int) -> AvoidanceState:
    """The state before the first tick: nothing broadcast, a frame due at once."""
    return AvoidanceState(np.zeros((n, 3)), np.zeros((n, 3)), 0, None)


def avoidance_step(
    state: AvoidanceState,
    plan: AvoidancePlan,
    p: Array,
    v: Array,
    u_track: Array,
    closest: Closest,
    progress: Array | float,
    sigma: Array | float,
    held: Array,
    p_d: Array | None = None,
    obstacles_m: Array | None = None,
) -> tuple[AvoidanceState, AvoidanceTick]:
    """Blend avoidance into ``u_track`` ``(N, 3)`` m/s² for vehicles at ``p, v`` ``(N, 3)``.

    A batch of swarms (issue 13 part 4) passes ``(B, N, ·)`` arrays, a state whose arrays are
    ``(B, N, ·)`` (its ``to_frame`` one for all: they fly in lock step), ``progress`` and
    ``sigma`` as ``(B, 1)`` columns and each swarm's obstacle centres ``obstacles_m`` ``(B, K, 3)``
    (default: the plan's); each swarm's bits are the ones it gets alone.

    ``closest``: this tick's closest-point query of ``p``; ``progress``: ``t/T_total``;
    ``sigma``: the formation's elastic factor (its diameter is ``2·spacing·σ``);
    ``held``: what each vehicle holds now ``(N, 3)``; ``p_d``: the vehicles' slots ``(N, 3)``,
    whose wall distance sets how the wall is felt (:func:`slot_wall_stretch`). The tick's ``urgent`` asks the
    transmission to send at once where avoidance dominates (``ρ_avoid ≥ urgent_rho``) and the
    command moved by more than ``urgent_tolerance_mps2`` from what the vehicle holds.
    """
    if state.to_frame > 0 and state.frame is not None:  # between frames: the last frame's field
        frame = state.frame
        u = blend(u_track, frame.f_of, frame.rho_form, frame.rho_avoid, plan.blending.a_max_mps2)
        tick = AvoidanceTick(u, _urgent(u, frame.rho_avoid, held, plan), frame.rho_avoid, None)
        return state._replace(to_frame=state.to_frame - 1), tick
    look = plan.tunnel.centreline(np.interp(closest.t, plan.t_tab, plan.t_look_tab))
    axis = bore_axis_point(plan.tunnel, p, closest)
    if plan.lookahead_lane:  # keep each vehicle's own offset from the centreline
        look += p - axis
    out = avoidance_command(
        p,
        v,
        u_track,
        plan.obstacles_m if obstacles_m is None else obstacles_m,
        axis,
        closest.radius,
        look,
        state.r_nb,
        state.t_nb,
        plan.range_m,
        progress,
        2.0 * plan.spacing_m * sigma,
        plan.perception,
        plan.avoidance,
        plan.blending,
        plan.density_sigma_m,
        slot_wall_stretch(plan, p_d, closest.t),
    )
    # R and T are broadcast for the next frame's cooperative term C.
    new_state = AvoidanceState(out.field.r, out.field.t, plan.frame_ticks - 1, out)
    return new_state, AvoidanceTick(out.u, _urgent(out.u, out.rho_avoid, held, plan), out.rho_avoid, out)


def slot_wall_stretch(plan: AvoidancePlan, p_d: Array | None, t_guess: Array | None = None) -> Array | None:
    """How much farther than it is each vehicle feels the wall, ``(N,)`` (None: as it is).
    ``t_guess``: centreline parameters near the slots' (the vehicles'), for a cheap test that
    no slot is near the wall (the answer unchanged to the bit, None).

    ``max(1, slot_wall_m / d_wall(slot))``, with the slot's wall distance measured from the
    bore's axis (:func:`bore_axis_point`). A formation fitted to a tight bore (issue 12) puts
    slots 2–3 m from the wall; there the article's field pushed a vehicle on its slot inward at
    1.5 m/s² and its blend gave the formation a weight of 0.3, so the vehicle settled 2 m inside
    its slot and never met the goal test (family ``mixed``, training seed 39, a 4 × 3 grid in a
    7.5 m bore). Stretched, the vehicle on its slot feels the wall at ``slot_wall_m``; at the wall
    itself the stretch changes nothing (0 stays 0), and the safety filter keeps the margin.
    """
    if p_d is None or plan.slot_wall_m <= 0.0:
        return None
    if isinstance(plan.tunnel, Tunnel) and t_guess is not None:
        # Every slot far from the wall: none is stretched, so the answer is None, found without
        # the cold search below. The closest point's axis distance is at most ‖p_d − C(t)‖ for
        # any t (t* is the nearest centreline point; before the entrance or past the exit the
        # axis point is nearer still) and R(t*) ≥ Tunnel.radius_floor (≥ r_min), so the wall is
        # at least that floor less ‖p_d − C(t_w)‖ away for the t_w a warm start from t_guess reaches.
        warm = plan.tunnel.closest(p_d, t_guess)
        floor = plan.tunnel.radius_floor(p_d, warm.d_tunnel)
        far = (floor - warm.d_tunnel >= plan.slot_wall_m + 1e-3).all(axis=-1)
        if bool(far.all()):
            return None
        if far.ndim:  # a batch of swarms (issue 13 part 4): the cold search for those near the wall
            # A far swarm's answer alone is None, which avoidance_command reads as a stretch of 1.
            near = ~far
            stretch = np.ones(p_d.shape[:-1])
            stretch[near] = _cold_stretch(plan, p_d[near])
            return np.maximum(stretch, 1.0) if np.count_nonzero(stretch > 1.0) else None
    stretch = _cold_stretch(plan, p_d)
    if not np.count_nonzero(stretch > 1.0):
        return None
    return np.maximum(stretch, 1.0)


def _cold_stretch(plan: AvoidancePlan, p_d: Array) -> Array:
    """``slot_wall_m / d_wall(slot)`` of :func:`slot_wall_stretch` from a cold closest-point search
    of the slots ``p_d`` ``(..., N, 3)`` (each point's own: any rows of a batch give their bits)."""
    c = plan.tunnel.closest(p_d)
    axis = bore_axis_point(plan.tunnel, p_d, c)
    off = p_d - axis
    d_wall = c.radius - np.sqrt(np.einsum("...i,...i->...", off, off))
    return plan.slot_wall_m / np.maximum(d_wall, 1e-3)


def bore_axis_point(tunnel: TunnelGeometry, p: Array, closest: Closest) -> Array:
    """The point of the bore's axis a vehicle's wall is measured from: ``C(t*)`` inside the
    section; before the entrance or past the exit, the axis carried on straight along the end
    tangent (issue 12). Measured from ``C(0)`` itself, a vehicle staged 12 m before the entrance
    of an 8.6 m bore read its own distance to the entrance as its distance from the axis, felt the
    whole wall repulsion toward the entrance and a wall-dominated blend, and its form-up ran into
    the 30 s timeout (family ``narrow``, training seed 1)."""
    if bool(closest.in_section.all()):
        return closest.point
    tangent = tunnel.tangent(closest.t)
    axial = np.einsum("...i,...i->...", p - closest.point, tangent)
    outside = ~closest.in_section
    return np.where(outside[..., None], closest.point + axial[..., None] * tangent, closest.point)


def _urgent(u: Array, rho_avoid: Array, held: Array, plan: AvoidancePlan) -> NDArray[np.bool_]:
    """Vehicles to send to at once: avoidance dominates and the command moved (see :func:`avoidance_step`)."""
    urgent = rho_avoid >= plan.urgent_rho
    if np.count_nonzero(urgent):  # count_nonzero: a cheaper any() on (N,) masks
        moved = u - held
        urgent &= np.einsum("...i,...i->...", moved, moved) > plan.urgent_tolerance_mps2**2
    return urgent
