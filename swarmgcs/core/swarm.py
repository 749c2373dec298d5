"""One control tick for the whole swarm: targets, AETIPC, transmission (§2.3, §2.5, §3.1.4).

The simulator and the live ground station call :func:`swarm_step` with the vehicles' positions
and velocities (true state in the simulator, telemetry in the ground station) and the mission
time; it returns what each vehicle should now hold and which setpoints go out. Pure: the state
goes in and comes out, nothing is read from a clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple, cast

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.aetipc import AetipcParams, ControllerState, StepOutput, aetipc_step, controller_init
from swarmgcs.core.assignment import assign_slots
from swarmgcs.core.avoidance_loop import AvoidancePlan, AvoidanceState, AvoidanceTick, avoidance_init, avoidance_step
from swarmgcs.core.comm import (
    CommPlan,
    CommState,
    Received,
    comm_draws,
    comm_init,
    comm_step,
    consensus_input,
    received,
)
from swarmgcs.core.dynamics import PlantModel
from swarmgcs.core.fit import FitPlan, fit_at
from swarmgcs.core.formation import (
    ReferencePath,
    ReferenceState,
    along_path,
    elastic_factor,
    follower_offsets,
    heading_from_tangent,
    leader_reference_step,
    leader_slowdown,
    recovery_weight,
    rotate_z,
    slot_offsets,
    stretch_factor,
)
from swarmgcs.core.observer import (
    ObserverParams,
    ObserverState,
    compensate,
    observer_init,
    observer_step,
)
from swarmgcs.core.plant_models import by_name
from swarmgcs.core.safety import (
    SafetyOut,
    SafetyParams,
    SafetyPlan,
    SafetyState,
    plant_lag_s,
    safety_filter,
    safety_init,
)
from swarmgcs.core.transmission import (
    TransmissionState,
    lead_command,
    transmission_init,
    transmission_step,
)
from swarmgcs.core.trigger import progress_factor
from swarmgcs.mission.schema import Mission
from swarmgcs.world.tunnel import Closest
from swarmgcs.world.world import World

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SwarmPlan:
    """Per-flight constants: the mission, its world, the slots, the leader's path, the goal."""

    mission: Mission
    world: World
    params: AetipcParams
    slots: Array  #: (N, 3) standard offsets in spacings (forward, left, up)
    leader: int  #: index of the leader
    followers: NDArray[np.int64]
    path: ReferencePath
    goal_m: Array  #: (N, 3) every vehicle's standard slot at the goal (§3.1.4 recovery target)
    end_m: Array  #: P_e, where the leader's path ends
    t_total_s: float  #: T_total of §2.3.6: the nominal traverse time at cruise speed
    observer: ObserverParams | None = None  #: the disturbance observer (issue 11), None: off
    avoidance: AvoidancePlan | None = None  #: perception and avoidance (issue 3), None: off
    safety: SafetyPlan | None = None  #: the safety filter (issue 12), None: off
    fit: FitPlan | None = None  #: the formation's fit to the bore (issue 12), None: the article's law
    comm: CommPlan | None = None  #: the sim's radio for consensus (issue 13), None: states as given

    @classmethod
    def build(cls, mission: Mission, world: World, leader_start_m: Array, plant: PlantModel | None = None) -> SwarmPlan:
        """The plan of ``mission`` in ``world``, the leader's path from ``leader_start_m``;
        ``plant``: what the vehicles fly (its lag sets the safety filter's horizon; default the
        mission's ``plant``).

        ``slots`` are the mission's set of slots as flown: with ``formation.assign: hungarian``
        vehicle ``i`` flies the slot :func:`formup_assignment` gives it (from the mission's staging
        points, so every agent builds the same plan), with ``as_listed`` its own ``slot``.
        """
        m = mission
        leader = m.leader_index
        slots, fit = formup_assignment(m, world)
        depth = end_depth_m(m, fit, slots, leader)
        path = ReferencePath.through_tunnel(leader_start_m, world.tunnel, depth)
        end_point, end_tangent = path.at(path.length_m)
        end_offsets = fitted_offsets(
            m, fit, slots, float(world.tunnel.closest(end_point).t), 1.0, 1.0, leader, path, path.length_m
        )
        goal = end_point + end_offsets(float(heading_from_tangent(end_tangent)))
        followers = np.array([i for i in range(len(m.vehicles)) if i != leader], dtype=np.int64)
        return cls(
            m,
            world,
            AetipcParams.from_mission(m),
            slots,
            leader,
            followers,
            path,
            goal,
            end_point,
            path.length_m / m.leader.cruise_speed_mps,
            observer_params(m),
            AvoidancePlan.build(m, world) if m.avoidance.enabled else None,
            safety_plan(m, world, plant),
            fit if m.formation.fit else None,
        )


def end_depth_m(m: Mission, fit: FitPlan, slots: Array, leader: int) -> float:
    """How far behind the leader the formation's deepest slot is at the exit, m: the formation
    ends with it at the exit plane (issue 12), 0 for the article's cross.

    The standard slots at full scale, spread along the axis where the fit spreads them at the
    exit: a line of 16 abreast that the fit turns into a 36 m column left its tail among the
    tunnel's last obstacles, held off its goal slot until the time limit (family ``mixed``,
    training seed 11).
    """
    spacing = m.formation.spacing_m
    forward = slots[:, 0] * spacing
    if m.formation.fit:
        _sig, sig_std, axial = fit_at(fit, 1.0, 1.0, leader)
        if axial is not None:
            forward = slots[:, 0] * min(1.0, sig_std) * spacing + axial
    return max(0.0, -float(forward.min()))


def safety_plan(m: Mission, world: World, plant: PlantModel | None = None) -> SafetyPlan | None:
    """The safety filter of mission ``m`` in ``world`` for vehicles flying ``plant`` (None: off)."""
    cfg = m.safety
    if not cfg.enabled:
        return None
    model = plant if plant is not None else by_name(m.plant_name(), m.limits.v_max_mps, m.limits.a_max_mps2)
    a_max = m.limits.a_max_mps2  # the mission's command limit, already capped for the autopilot
    brake = cfg.brake_fraction * a_max
    lag = (plant_lag_s(model, brake) if cfg.lag_s is None else cfg.lag_s) + m.dt_s  # + the tick held
    params = SafetyParams(
        m.limits.uav_radius_m,
        cfg.margin_m,
        brake,
        cfg.gamma_per_s,
        lag,
        m.dt_s,
        a_max,
        cfg.max_constraints,
        cfg.sweeps,
        cfg.hold_tolerance_mps2,
        cfg.mouth_m,
    )
    obstacles = world.obstacles
    return SafetyPlan.build(params, world.tunnel, obstacles.centres_m, obstacles.radii_m)


def formup_assignment(m: Mission, world: World) -> tuple[Array, FitPlan]:
    """Who flies which slot (issue 12 part 4): ``(slots (N, 3), fit)`` in vehicle order.

    Each slot's point at form-up is where :func:`swarm_step` puts it with the leader at its
    staging point (the fit there included); with ``assign: hungarian`` the followers take the
    slots by :func:`~swarmgcs.core.assignment.assign_slots` from their staging points."""
    listed = np.array([v.slot for v in m.vehicles], dtype=float)
    leader = m.leader_index
    fit = FitPlan.build(world.tunnel, listed, leader, m.formation, m.limits)
    if m.formation.assign == "as_listed":
        return listed, fit
    staging = np.array([v.staging_m for v in m.vehicles], dtype=float)
    c = world.tunnel.closest(staging[leader])
    t0 = float(c.t)
    sigma = elastic_factor(float(c.radius), 0.0, m.formation, m.limits.v_max_mps)
    path = ReferencePath.through_tunnel(staging[leader], world.tunnel)
    offsets = fitted_offsets(m, fit, listed, t0, sigma, None, leader, path, 0.0)(world.tunnel.heading(t0))
    order = assign_slots(staging, staging[leader] + offsets, leader)
    return listed[order], fit.permuted(order)


def fitted_offsets(
    m: Mission,
    fit: FitPlan,
    slots: Array,
    t_leader: float,
    sigma: float,
    standard: float | None,
    leader: int,
    path: ReferencePath | None = None,
    s_m: float = 0.0,
) -> Callable[[float], Array]:
    """Slot offsets ``(N, 3)`` m at a leader station as a function of the heading: the elastic
    slots at ``sigma`` (``standard`` not None: the standard slots at that scale), fitted unless
    ``formation.fit`` is off; with ``path``, slots with a forward part follow it from the
    leader's arc length ``s_m`` (:func:`~swarmgcs.core.formation.along_path`)."""
    sig, sig_std, axial = fit_at(fit if m.formation.fit else None, t_leader, sigma, leader)
    scale = sig if standard is None else min(standard, sig_std)

    def at(heading: float) -> Array:
        base = slots * scale
        if axial is not None:
            base = base.copy()
            base[:, 0] += axial / m.formation.spacing_m
        offsets = slot_offsets(base, m.formation.spacing_m, heading)
        if path is None:
            return offsets
        return along_path(offsets, base * m.formation.spacing_m, path, s_m)

    return at


def observer_params(m: Mission) -> ObserverParams | None:
    """The mission's disturbance observer at its control rate (None when disabled)."""
    o = m.observer
    if not o.enabled:
        return None
    return ObserverParams(o.bandwidth_rad_s, o.damping, o.model_delay_s, o.model_tau_s, o.max_mps2, m.dt_s)


class SwarmState(NamedTuple):
    controller: ControllerState
    transmission: TransmissionState
    reference: ReferenceState
    t_guess: Array | None  #: last tick's closest-point parameters (warm start)
    offsets_prev: Array | None  #: last tick's slot offsets, for the target velocity
    go: bool  #: form-up done, the traverse has begun
    formup_time_s: float | None  #: when form-up ended, s from the first step
    goal_since_s: float | None
    t0_s: float | None = None  #: time of the first step: the traverse's clock starts there
    observer: ObserverState | None = None  #: the disturbance observer's memory (issue 11)
    avoidance: AvoidanceState | None = None  #: the avoidance step's memory (issue 3, issue 14)
    safety: SafetyState | None = None  #: the safety filter's acceleration estimate (issue 12)
    comm: CommState | None = None  #: the sim's radio (issue 13), when the plan has one


class SwarmTick(NamedTuple):
    command_mps2: Array  #: (N, 3) what the control core asks for this tick (led, when sent with a lead)
    held_mps2: Array  #: (N, 3) what each vehicle holds after this tick's transmissions
    sent: NDArray[np.bool_]  #: (N,) a setpoint goes out to this vehicle now
    fired: NDArray[np.bool_]  #: (N,) AETIPC trigger
    threshold_m: Array  #: (N,) δ^final
    error_m: Array  #: (N,) ‖p^d − p‖
    p_d: Array  #: (N, 3) targets
    v_d: Array  #: (N, 3) target velocities
    closest: Closest
    reached: bool  #: the goal has been held for goal_hold_s
    avoidance: AvoidanceTick | None = None  #: this tick's avoidance output, for the caller to record
    safety: SafetyOut | None = None  #: this tick's safety filter output (issue 12)


def swarm_init(n: int, plan: SwarmPlan) -> SwarmState:
    obs = observer_init((n,), plan.observer) if plan.observer is not None else None
    avoid = avoidance_init(n) if plan.avoidance is not None else None
    return SwarmState(
        controller_init((n,), plan.params),
        transmission_init((n,)),
        ReferenceState(0.0, 0.0),
        None,
        None,
        False,
        None,
        None,
        None,
        obs,
        avoid,
    )


class Targets(NamedTuple):
    """Where the formation wants every vehicle this tick (§2.5, §3.1.4)."""

    closest: Closest  #: the tunnel's closest points of the vehicles
    p_d: Array  #: (N, 3) targets: the leader's reference point, the followers' slots
    v_d: Array  #: (N, 3) their velocities
    offsets: Array  #: (N, 3) the slots' offsets from the leader (the next tick's ``offsets_prev``)
    sigma: float  #: the elastic factor flown (after the fit)


def formation_targets(
    plan: SwarmPlan, state: SwarmState, p: Array, v: Array, closest: Closest | None = None
) -> Targets:
    """The leader's reference and the followers' slots around the leader (elastic, fitted to the
    bore, slots behind the leader along its path), with their velocities: what
    :func:`swarm_step` tracks, and what a baseline method is measured against (issue 13).
    ``closest``: the tunnel's closest points of ``p`` from ``state.t_guess``, when the caller has
    them (the batched simulator asks for every seed's at once)."""
    m = plan.mission
    fc, lim = m.formation, m.limits
    li = plan.leader
    closest = plan.world.tunnel.closest(p, state.t_guess) if closest is None else closest
    p_l, v_l = p[li], v[li]
    speed_l = math.sqrt(float(v_l @ v_l))
    heading = plan.world.tunnel.heading(float(closest.t[li]))
    sigma = elastic_factor(closest.radius[li], speed_l, fc, lim.v_max_mps)
    sigma, sigma_std, axial = fit_at(plan.fit, float(closest.t[li]), sigma, li)  # issue 12: fit the bore
    local = follower_offsets(
        plan.slots, fc, heading, sigma, stretch_factor(speed_l, fc), p, plan.goal_m, sigma_std, axial, local=True
    )
    offsets = along_path(rotate_z(local, heading), local, plan.path, state.reference.s_m)
    offsets_prev = offsets if state.offsets_prev is None else state.offsets_prev
    p_d = p_l + offsets
    v_d = v_l + (offsets - offsets_prev) / plan.params.dt_s
    ref = state.reference
    ref_point, ref_tangent = plan.path.at(ref.s_m)
    p_d[li] = ref_point
    v_d[li] = ref.speed_mps * ref_tangent
    return Targets(closest, p_d, v_d, offsets, float(sigma))


class Progress(NamedTuple):
    """The per-swarm floats of B swarms' :class:`SwarmState` as ``(B,)`` arrays (issue 13 part
    4; NaN for None): the leader's reference, the form-up and goal clocks."""

    s_m: Array  #: the reference's arc length, m
    speed_mps: Array  #: its speed, m/s
    go: NDArray[np.bool_]  #: form-up done
    formup_time_s: Array  #: when form-up ended (NaN: not yet)
    goal_since_s: Array  #: since when the goal is held (NaN: it is not)
    t0_s: Array  #: the first step's time (NaN: before it)

    @classmethod
    def of(cls, states: Sequence[SwarmState]) -> Progress:
        def nan(x: float | None) -> float:
            return math.nan if x is None else x

        return cls(
            np.array([st.reference.s_m for st in states], float),
            np.array([st.reference.speed_mps for st in states], float),
            np.array([st.go for st in states], bool),
            np.array([nan(st.formup_time_s) for st in states], float),
            np.array([nan(st.goal_since_s) for st in states], float),
            np.array([nan(st.t0_s) for st in states], float),
        )

    def into(self, state: SwarmState, j: int) -> SwarmState:
        """Swarm ``j``'s floats written back into its ``state``."""

        def opt(x: float) -> float | None:
            return None if math.isnan(x) else float(x)

        ref = ReferenceState(float(self.s_m[j]), float(self.speed_mps[j]))
        return state._replace(
            reference=ref,
            go=bool(self.go[j]),
            formup_time_s=opt(self.formup_time_s[j]),
            goal_since_s=opt(self.goal_since_s[j]),
            t0_s=opt(self.t0_s[j]),
        )


def same_formation(plans: Sequence[SwarmPlan]) -> bool:
    """Whether :func:`formation_targets_batch` can fly these swarms as one: one leader, the same
    slots, reference path, goal point and fit (the seeds of one mission draw only obstacles)."""
    a = plans[0]

    def same_fit(x: FitPlan | None, y: FitPlan | None) -> bool:
        if x is None or y is None:
            return x is y
        return all(np.array_equal(getattr(x, n), getattr(y, n)) for n in ("t_tab", "sigma_fit", "spread_m", "ranks"))

    return all(
        b.leader == a.leader
        and np.array_equal(b.slots, a.slots)
        and np.array_equal(b.followers, a.followers)
        and np.array_equal(b.path.s_m, a.path.s_m)
        and np.array_equal(b.path.points_m, a.path.points_m)
        and np.array_equal(b.path.tangents, a.path.tangents)
        and np.array_equal(b.end_m, a.end_m)
        and b.t_total_s == a.t_total_s
        and same_fit(b.fit, a.fit)
        for b in plans
    )


def _path_at(path: ReferencePath, s_m: Array) -> tuple[Array, Array]:
    """:meth:`ReferencePath.at` of B arc lengths ``(B,)``: points and tangents ``(B, 3)``, each
    row what ``at`` gives alone (the same lookup and the same operations, elementwise)."""
    knots = path.s_m
    s = np.minimum(np.maximum(s_m, 0.0), knots[-1])
    k = np.minimum(np.maximum(np.searchsorted(knots, s, side="right") - 1, 0), len(knots) - 2)
    w = (s - knots[k]) / (knots[k + 1] - knots[k])
    u = (1.0 - w)[:, None]
    w = w[:, None]
    pts, tan = path.points_m, path.tangents
    return pts[k] * u + pts[k + 1] * w, tan[k] * u + tan[k + 1] * w


def _fit_rows(fit: FitPlan | None, t_leader: Array, sigma: Array, leader: int) -> tuple[Array, Array, Array | None]:
    """:func:`~swarmgcs.core.fit.fit_at` of B swarms: ``(σ (B,), σ_standard (B,), axial (B, N)
    or None)``, NaN rows of ``axial`` where a swarm has none."""
    if fit is None:
        return sigma, np.ones(sigma.shape), None
    t = np.minimum(np.maximum(t_leader, 0.0), 1.0)
    sigma_fit = np.interp(t, fit.t_tab, fit.sigma_fit)
    spread = np.interp(t, fit.t_tab, fit.spread_m)
    axial = None
    if bool((spread > 0.0).any()):
        axial = np.where((spread > 0.0)[:, None], -(fit.ranks - fit.ranks[leader]) * spread[:, None], np.nan)
    as_is = np.isinf(sigma_fit) | ((sigma_fit >= sigma) & (sigma_fit >= 1.0))
    return (
        np.where(as_is, sigma, np.minimum(sigma, sigma_fit)),
        np.where(as_is, 1.0, np.minimum(1.0, sigma_fit)),
        axial,
    )


def formation_targets_batch(
    plans: Sequence[SwarmPlan],
    progress: Progress,
    p: Array,
    v: Array,
    closest: Closest,
    offsets_prev: Array | None,
    goal_m: Array,
) -> Targets:
    """:func:`formation_targets` of B swarms of one formation (:func:`same_formation`) at once
    (issue 13 part 4), each to the bit: ``p, v`` ``(B, N, 3)``, ``closest`` ``(B, N)``, last
    tick's offsets ``(B, N, 3)`` (None on the first tick), each swarm's goal slots ``goal_m``
    ``(B, N, 3)``; returns the targets as ``(B, N, ·)`` arrays, ``sigma`` ``(B,)``.

    What :func:`formation_targets` computes as floats for its swarm is computed here on
    ``(B,)`` arrays by the same operations in the same order (IEEE arithmetic, ``min``/``max``,
    ``np.interp`` and a correctly rounded square root give the same bits on arrays as on
    floats), but for the two whose numpy forms differ from the float ones in the last bit on
    this machine: the leader's ``v·v`` is BLAS's ``ddot`` as alone (through matmul's
    vector-vector loop, not an einsum), and the heading's ``atan2``, with its ``cos``/``sin``,
    is taken swarm by swarm by ``math`` as alone. What it computes on ``(N, ·)`` arrays is
    computed once on ``(B, N, ·)`` with each swarm's floats as a ``(B, 1)`` column (a scale of
    exactly 1 and an absent axial shift leave a slot as it is). Slots that follow the path
    (:func:`~swarmgcs.core.formation.along_path`) are moved swarm by swarm, where any do."""
    plan = plans[0]
    m = plan.mission
    fc, lim = m.formation, m.limits
    li = plan.leader
    tunnel = plan.world.tunnel
    t_l = closest.t[:, li]
    v_l = v[:, li]
    # v_l @ v_l of each swarm: matmul's vector-vector loop is the same BLAS ddot as ``@`` on 1-D
    speed = np.sqrt(np.matmul(v_l[:, None, :], v_l[:, :, None])[:, 0, 0])
    headings = [tunnel.heading(t_j) for t_j in t_l.tolist()]  # math.atan2, as alone
    cos_h = np.array([math.cos(h) for h in headings])[:, None]
    sin_h = np.array([math.sin(h) for h in headings])[:, None]
    # elastic_factor, fit_at and stretch_factor of each swarm's floats
    gamma = 1.0 + fc.beta_v * (speed / lim.v_max_mps - 0.5)
    sigma = fc.sigma_base * np.minimum(closest.radius[:, li] / fc.ref_radius_m, 1.0) * gamma
    sigma, sigma_std, axial = _fit_rows(plan.fit, t_l, sigma, li)
    stretch = 1.0 + np.minimum(fc.stretch_spm * np.maximum(speed - fc.stretch_speed_mps, 0.0), fc.stretch_max)
    sig, std, stretch_col = sigma[:, None], sigma_std[:, None], stretch[:, None]
    # follower_offsets(..., local=True)
    base = plan.slots * fc.spacing_m
    lam = recovery_weight(p, goal_m, fc.recovery_distance_m)  # (B, N)
    dynamic = (1.0 - lam) * sig
    standard = lam * std  # a σ_standard of 1 leaves lam to the bit
    local = base * (dynamic + standard)[..., None]
    local[..., 0] = base[..., 0] * (dynamic * stretch_col + standard)
    if axial is not None:
        shifted = ~np.isnan(axial)
        local[..., 0] = np.where(shifted, local[..., 0] + np.where(shifted, axial, 0.0), local[..., 0])
    # rotate_z by each swarm's heading
    offsets = np.empty(local.shape)
    x, y = local[..., 0], local[..., 1]
    offsets[..., 0] = cos_h * x - sin_h * y
    offsets[..., 1] = sin_h * x + cos_h * y
    offsets[..., 2] = local[..., 2]
    moving = (np.abs(local[..., 0]) > 1e-9).any(axis=-1)
    for j in np.flatnonzero(moving).tolist():
        offsets[j] = along_path(offsets[j], local[j], plans[j].path, float(progress.s_m[j]))
    prev = offsets if offsets_prev is None else offsets_prev
    p_d = p[:, li : li + 1] + offsets
    v_d = v[:, li : li + 1] + (offsets - prev) / plan.params.dt_s
    ref_point, ref_tangent = _path_at(plan.path, progress.s_m)
    p_d[:, li] = ref_point
    v_d[:, li] = progress.speed_mps[:, None] * ref_tangent
    return Targets(closest, p_d, v_d, offsets, cast(float, sigma))


def formation_progress_batch(
    plans: Sequence[SwarmPlan], progress: Progress, error_m: Array, p_leader: Array, t_s: float, elapsed_s: Array
) -> tuple[Progress, NDArray[np.bool_]]:
    """:func:`formation_progress` of B swarms of one formation (:func:`same_formation`) at
    once, each to the bit: ``error_m`` ``(B, N)``, ``p_leader`` ``(B, 3)``, ``elapsed_s``
    ``(B,)``; returns the new floats and who reached the goal ``(B,)``. Its float arithmetic on
    ``(B,)`` arrays, the same operations in the same order (``leader_slowdown``'s and
    ``leader_reference_step``'s)."""
    plan = plans[0]
    m = plan.mission
    fc, ld = m.formation, m.leader
    follower_err = error_m[:, plan.followers]
    tol = m.control.goal_tolerance_m
    length = plan.path.length_m
    at_goal = (progress.s_m >= length) & (follower_err < tol).all(axis=-1)
    for j in np.flatnonzero(at_goal).tolist():  # the leader's distance to P_e, as alone (BLAS's norm)
        at_goal[j] = float(np.linalg.norm(p_leader[j] - plan.end_m)) < tol
    goal_since = np.where(at_goal, np.where(np.isnan(progress.goal_since_s), t_s, progress.goal_since_s), np.nan)
    reached = at_goal & (t_s - goal_since >= m.control.goal_hold_s)
    go = progress.go
    start = ~go & ((follower_err < fc.formup_tolerance_m).all(axis=-1) | (elapsed_s >= fc.formup_timeout_s))
    formup = np.where(start, elapsed_s, progress.formup_time_s)
    go = go | start
    if len(plan.followers):
        worst = follower_err.max(axis=-1)
        eta = np.minimum(np.maximum(fc.spacing_m * fc.slowdown_alpha / np.maximum(worst, 1e-9), fc.slowdown_min), 1.0)
    else:
        eta = np.ones(go.shape)
    # leader_reference_step
    accel, dt_s = ld.accel_mps2, plan.params.dt_s
    target = np.where(go, eta * ld.cruise_speed_mps, 0.0)
    remaining = np.maximum(length - progress.s_m, 0.0)
    half_step = 0.5 * accel * dt_s
    target = np.minimum(target, np.sqrt(2.0 * accel * remaining + half_step**2) - half_step)
    dv = np.minimum(np.maximum(target - progress.speed_mps, -accel * dt_s), accel * dt_s)
    speed = np.maximum(progress.speed_mps + dv, 0.0)
    s = np.minimum(progress.s_m + speed * dt_s, length)
    speed = np.where(s >= length, np.maximum(progress.speed_mps - accel * dt_s, 0.0), speed)
    return Progress(s, speed, go, formup, goal_since, progress.t0_s), reached


def formation_progress(
    plan: SwarmPlan, state: SwarmState, error_m: Array, p_leader: Array, t_s: float, elapsed_s: float
) -> tuple[bool, float | None, float | None, bool, ReferenceState]:
    """After a tick with tracking errors ``error_m`` ``(N,)``: the goal test (the leader within
    tolerance of ``P_e`` and every follower of its slot, held ``goal_hold_s``), the form-up test,
    and the leader's reference advanced with the §3.1.4 slowdown. Returns ``(go, formup_time_s,
    goal_since_s, reached, reference)``."""
    m = plan.mission
    fc = m.formation
    ref = state.reference
    follower_err = error_m[plan.followers]
    tol = m.control.goal_tolerance_m
    at_goal = (
        ref.s_m >= plan.path.length_m
        and float(np.linalg.norm(p_leader - plan.end_m)) < tol
        and bool((follower_err < tol).all())
    )
    goal_since = (t_s if state.goal_since_s is None else state.goal_since_s) if at_goal else None
    reached = goal_since is not None and t_s - goal_since >= m.control.goal_hold_s

    # Form up, then traverse with the slowdown (§3.1.4).
    go, formup_time = state.go, state.formup_time_s
    if not go and (bool((follower_err < fc.formup_tolerance_m).all()) or elapsed_s >= fc.formup_timeout_s):
        go, formup_time = True, elapsed_s
    eta = float(leader_slowdown(follower_err, fc)) if len(plan.followers) else 1.0
    ref = leader_reference_step(
        ref, go, eta, m.leader.cruise_speed_mps, m.leader.accel_mps2, plan.path.length_m, plan.params.dt_s
    )
    return go, formup_time, goal_since, reached, ref


class LawInput(NamedTuple):
    """What the composite law of one tick is given (:func:`law_input`), and the targets it
    tracks: the first half of :func:`swarm_step`, which the batched simulator runs per seed
    before it steps every seed's law as one set of arrays (issue 13 part 4)."""

    targets: Targets
    e: Array  #: (N, 3) p^d − p, m
    ev: Array  #: (N, 3) v^d − v, m/s
    d_obs: Callable[[], Array]  #: (N,) the nearest obstacle surface, m: asked for only when one fires
    t0_s: float  #: the first step's time
    elapsed_s: float  #: since the first step
    xi: Array | float  #: the progress factor of §2.3.6
    f_consensus: Array | float = 0.0  #: (N, 3) the §2.3.8 consensus input (0: k_c = 0)
    comm: CommState | None = None  #: the sim's radio after this tick (:func:`consensus_term`)


def law_input(
    state: SwarmState,
    plan: SwarmPlan,
    p: Array,
    v: Array,
    t_s: float,
    closest: Closest | None = None,
    heard: Received | None = None,
) -> LawInput:
    """The targets and the composite law's input of one tick (see :func:`swarm_step`;
    ``closest`` as :func:`formation_targets` takes it, ``heard`` as :func:`consensus_term`)."""
    m = plan.mission
    targets = formation_targets(plan, state, p, v, closest)
    e = targets.p_d - p
    ev = targets.v_d - v
    obstacles = plan.world.obstacles

    def d_obs() -> Array:  # nearest obstacle surface; the impulse law asks for it when one fires
        if not len(obstacles):
            return np.full(len(p), np.inf)
        diff = p[:, None, :] - obstacles.centres_m
        return (np.sqrt(np.einsum("nmi,nmi->nm", diff, diff)) - obstacles.radii_m).min(axis=1)

    # Mission progress counts from the first step (the live ground station's clock has already
    # run through take-off and staging when the formation phase begins).
    t0 = t_s if state.t0_s is None else state.t0_s
    elapsed = t_s - t0
    xi = progress_factor(elapsed, plan.t_total_s, m.trigger)
    comm, f_cons = consensus_term(plan, state, p, v, targets.offsets, t_s, targets.closest, heard)
    return LawInput(targets, e, ev, d_obs, t0, elapsed, xi, f_cons, comm)


def swarm_step(
    state: SwarmState,
    plan: SwarmPlan,
    p: Array,
    v: Array,
    t_s: float,
    keepalive_s: float | None = None,
    observed: tuple[Array, Array] | None = None,
    heard: Received | None = None,
) -> tuple[SwarmState, SwarmTick]:
    """One tick for every vehicle: the leader's reference and the followers' slots (§2.5,
    §3.1.4), the composite AETIPC law (§2.3.9), avoidance blending when the plan has it (§2.5.2;
    its memory in ``state.avoidance``, what the caller records in ``tick.avoidance``), the
    transmission decision, then the goal test, the form-up test and the leader's reference
    advance (with the slowdown of §3.1.4) for the next tick. ``observed`` is the disturbance
    observer's input when it is not ``(v, held)``: the velocity as measured and what each vehicle
    held then (the live ground station predicts ``p, v`` past the telemetry's age). With
    ``gains.k_c > 0`` the consensus term (§2.3.8) uses the neighbours as ``plan.comm``'s radio
    delivers them (sim), else as ``heard`` (an agent's bus table), else ``p, v`` as given.
    """
    law = law_input(state, plan, p, v, t_s, heard=heard)
    ctrl, out = aetipc_step(
        state.controller, law.e, law.ev, v, law.d_obs, t_s, law.xi, plan.params, f_consensus=law.f_consensus
    )
    return swarm_after_law(state, plan, p, v, t_s, law, ctrl, out, keepalive_s, observed)


def swarm_after_law(
    state: SwarmState,
    plan: SwarmPlan,
    p: Array,
    v: Array,
    t_s: float,
    law: LawInput,
    ctrl: ControllerState,
    out: StepOutput,
    keepalive_s: float | None = None,
    observed: tuple[Array, Array] | None = None,
) -> tuple[SwarmState, SwarmTick]:
    """The second half of :func:`swarm_step`, given the tick's law input and the composite
    law's new state and output: avoidance, the observer, the lead, the safety filter, the
    transmission, then the goal and form-up tests and the reference's advance. The batched
    simulator runs the same pieces, the per-vehicle ones (:func:`shape_command`,
    ``transmission_step``) over every seed at once."""
    avoided = swarm_avoidance(state, plan, p, v, law, out)
    obs, tx, command = shape_command(
        plan, state.observer, state.transmission, v, avoided.command, out.fired, t_s, observed, avoided.rho_form
    )
    safety, safe, command, urgent = swarm_safety(
        state, plan, p, v, command, tx, obs, law.targets.closest, avoided.urgent
    )
    tx, sent = transmission_step(tx, command, out.fired, t_s, plan.mission.transmission, keepalive_s, urgent)
    return swarm_finish(state, plan, p, t_s, law, ctrl, out, tx, sent, obs, avoided, safety, safe, command)


class Avoided(NamedTuple):
    """The tick's command with avoidance blended in (:func:`swarm_avoidance`)."""

    avoidance: AvoidanceState | None  #: the avoidance step's new memory
    tick: AvoidanceTick | None  #: what the caller records (None: avoidance off)
    command: Array  #: (N, 3) m/s²
    urgent: NDArray[np.bool_] | None  #: (N,) send now (None: avoidance off)

    @property
    def rho_form(self) -> Array | None:
        """(N,) the formation's weight in this tick's blend (None: avoidance off)."""
        return None if self.tick is None else 1.0 - self.tick.rho_avoid


def swarm_avoidance(state: SwarmState, plan: SwarmPlan, p: Array, v: Array, law: LawInput, out: StepOutput) -> Avoided:
    """Avoidance blended into the composite law's command (§2.5.2), when the plan has it."""
    command = out.command_mps2
    avoid = state.avoidance
    if plan.avoidance is None or avoid is None:
        return Avoided(avoid, None, command, None)
    closest, sigma = law.targets.closest, law.targets.sigma
    progress = law.elapsed_s / plan.t_total_s
    held = state.transmission.held_mps2
    p_d = law.targets.p_d
    avoid, tick = avoidance_step(avoid, plan.avoidance, p, v, command, closest, progress, float(sigma), held, p_d)
    return Avoided(avoid, tick, tick.command_mps2, tick.urgent)


def shape_command(
    plan: SwarmPlan,
    obs: ObserverState | None,
    tx: TransmissionState,
    v: Array,
    command: Array,
    fired: NDArray[np.bool_],
    t_s: float,
    observed: tuple[Array, Array] | None = None,
    rho_form: Array | None = None,
) -> tuple[ObserverState | None, TransmissionState, Array]:
    """The disturbance observer's compensation and the command lead, per vehicle
    ``(..., N, 3)``: returns ``(observer, transmission state, command)``. ``rho_form``
    ``(..., N)``: the blend's formation weight; with ``observer.compensate: formation`` only that
    share of ``d̂`` is compensated (None: all of it)."""
    m = plan.mission
    lim = m.limits
    if obs is not None and plan.observer is not None:  # issue 11: fly what the law asked for
        v_seen, held_seen = (v, tx.held_mps2) if observed is None else observed
        obs = observer_step(obs, v_seen, held_seen, plan.observer)
        d_hat = obs.d_hat
        if rho_form is not None and m.observer.compensate == "formation":
            # Issue 12: beside obstacles the blend gives the tracking law's damping a tenth of its
            # weight; compensating drag in full then left the vehicle undamped (docs/decisions.md,
            # "What the `narrow` pathology is"). Where avoidance dominates, the drag damps it.
            d_hat = d_hat * rho_form[..., None]
        command = compensate(command, d_hat, lim.a_max_mps2)
    if m.transmission.lead_s > 0.0:  # what is sent leads the command by about half a hold
        tx, command = lead_command(
            tx, command, fired, t_s, m.transmission.lead_s, m.transmission.lead_filter_s, lim.a_max_mps2
        )
    return obs, tx, command


def swarm_safety(
    state: SwarmState,
    plan: SwarmPlan,
    p: Array,
    v: Array,
    command: Array,
    tx: TransmissionState,
    obs: ObserverState | None,
    closest: Closest,
    urgent: NDArray[np.bool_] | None,
) -> tuple[SafetyState | None, SafetyOut | None, Array, NDArray[np.bool_] | None]:
    """The safety filter (issue 12), when the plan has it: ``(its state, its output, the
    command made safe, urgent with the unsafe holds added)``."""
    safety = state.safety
    if plan.safety is None:
        return safety, None, command, urgent
    safety = safety_init(p, tx.held_mps2) if safety is None else safety
    d_hat = obs.d_hat if obs is not None else None
    safety, safe = safety_filter(plan.safety, safety, p, v, command, tx.held_mps2, d_hat, closest)
    urgent = safe.unsafe_held if urgent is None else urgent | safe.unsafe_held
    return safety, safe, safe.command_mps2, urgent


def swarm_finish(
    state: SwarmState,
    plan: SwarmPlan,
    p: Array,
    t_s: float,
    law: LawInput,
    ctrl: ControllerState,
    out: StepOutput,
    tx: TransmissionState,
    sent: NDArray[np.bool_],
    obs: ObserverState | None,
    avoided: Avoided,
    safety: SafetyState | None,
    safe: SafetyOut | None,
    command: Array,
) -> tuple[SwarmState, SwarmTick]:
    """The goal and form-up tests and the reference's advance, then the new state and the tick."""
    closest, p_d, v_d, offsets, _ = law.targets
    go, formup_time, goal_since, reached, ref = formation_progress(
        plan, state, out.error_m, p[plan.leader], t_s, law.elapsed_s
    )
    new_state = SwarmState(
        ctrl,
        tx,
        ref,
        closest.t,
        offsets,
        go,
        formup_time,
        goal_since,
        law.t0_s,
        obs,
        avoided.avoidance,
        safety,
        law.comm,
    )
    tick = SwarmTick(
        command,
        tx.held_mps2,
        sent,
        out.fired,
        out.threshold_m,
        out.error_m,
        p_d,
        v_d,
        closest,
        reached,
        avoided.tick,
        safe,
    )
    return new_state, tick


def consensus_term(
    plan: SwarmPlan,
    state: SwarmState,
    p: Array,
    v: Array,
    offsets: Array,
    t_s: float,
    closest: Closest,
    heard: Received | None,
) -> tuple[CommState | None, Array | float]:
    """``(comm state, F_consensus)`` of this tick (issue 13); ``0.0`` and no radio when ``k_c = 0``,
    so the flight is the one without consensus to the bit."""
    m = plan.mission
    if m.gains.k_c <= 0.0:
        return state.comm, 0.0
    comm, table = state.comm, heard
    if plan.comm is not None:
        comm = comm_init(p.shape[:-1], plan.comm) if comm is None else comm
        sending = None
        silent = m.consensus.leader_silent_at
        if silent is not None and state.reference.s_m >= silent * plan.path.length_m:
            sending = np.ones(p.shape[:-1], bool)
            sending[..., plan.leader] = False  # issue 13 test knob: the leader is lost to the radio
        draws = comm_draws(plan.comm.seed, comm.k, p.shape[:-1] + (p.shape[-2],))
        comm = comm_step(comm, plan.comm, p, v, t_s, draws, sending, closest.d_wall)
        table = received(comm, plan.comm, t_s)
    return comm, consensus_input(p, v, offsets, plan.leader, m.consensus.w1, m.consensus.w2, table)
