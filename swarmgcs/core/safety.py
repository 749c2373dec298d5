"""The safety filter (issue 12 part 2): control-barrier-function constraints on every command.

Every command is projected, before it is held or sent, onto the accelerations that keep each
vehicle out of the walls, the obstacles and its neighbours (Wang, Ames & Egerstedt, *Safety
barrier certificates for collision-free multirobot systems*, IEEE T-RO 33(3), 2017). For a
hazard at surface distance ``d`` beyond the kept margin, closing at ``−ḋ``, with a braking
acceleration ``a_b`` to spare, the barrier is the double integrator's

    h = √(2·a_b·d) + ḋ ≥ 0                (the vehicle can still stop short of the margin)

and a command ``a`` is safe when ``ḣ(a) ≥ −γ·h``: affine in ``a``, one half-space ``n·a ≥ b``
per hazard, ``n`` the unit normal pointing away from it. A pair of vehicles shares its
constraint half and half (both brake: ``a_b`` each, ``2·a_b`` between them), as Wang et al.'s
decentralised form does, so an agent that knows only its own command can keep its half.

Two things the article's point mass does not have, and a real autopilot does:

* **Lag.** A new setpoint acts only after the autopilot's delay, lag and (ArduPilot) jerk ramp,
  lumped into one first-order lag ``T = lag_s``. For a vehicle whose acceleration ``a`` follows
  the setpoint ``u`` through ``T·ȧ = u − a``, the point ``y = p + T·v`` moves as a double
  integrator driven by ``u`` itself (``ẏ = v + T·a``, ``ÿ = a + T·ȧ = u``), so the barrier is
  written on ``y``: where ``p`` is nearest a hazard its velocity toward it is zero and ``y = p``,
  so ``y`` kept out keeps ``p`` out. ``a`` is not measured: :class:`SafetyState` carries each
  vehicle's estimate, the same lag applied to what it has held.
* **The hold.** A vehicle holds its setpoint until the next event. The caller checks every tick
  whether what each vehicle holds is still safe (:attr:`SafetyOut.unsafe_held`) and, where it
  is not, sends the filtered command at once: a hold is never kept past the tick at which it
  stops being safe (one control tick is added to ``T`` for that sampling).

The projection is the exact Euclidean projection of the command onto the intersection of the
half-spaces and the ``a_max`` ball (Dykstra's algorithm over the ``max_constraints`` tightest
constraints of each vehicle, vectorised over vehicles); a command that already satisfies them
all is returned untouched, which is almost every tick. Pure: a state in, a new state out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import PlantModel
from swarmgcs.world.tunnel import Closest, TunnelGeometry

Array = NDArray[np.float64]

#: Below this squared norm a direction is undefined (a vehicle on the centreline, two at one point).
_TINY = 1e-12


@dataclass(frozen=True)
class SafetyParams:
    """The filter's constants (the mission's ``safety`` section; the plant's lag)."""

    r_uav_m: float  #: vehicle radius (§3.1.2 r_uav)
    margin_m: float  #: clearance kept beyond contact, m
    brake_mps2: float  #: a_b, the braking acceleration each barrier counts on
    gamma_per_s: float  #: γ of ḣ ≥ −γ·h: how fast a barrier may be approached
    lag_s: float  #: T: the autopilot's response lumped into one lag, plus one control tick
    dt_s: float  #: the control period (the estimate's step)
    a_max_mps2: float  #: the command's norm limit (what the vehicle can fly)
    max_constraints: int  #: constraints kept per vehicle (the tightest)
    sweeps: int  #: Dykstra sweeps (each over the kept constraints and the a_max ball)
    hold_tolerance_mps2: float  #: a held setpoint is unsafe when it misses a bound by more
    mouth_m: float  #: before the entrance, the bore's wall counts within this distance of its plane


def plant_lag_s(model: PlantModel, brake_mps2: float) -> float:
    """How long after a setpoint is sent the vehicle is braking at ``brake_mps2``, s (worst axis).

    Delay, then the lag's time constant (a first-order lag reaches the new value's effect on the
    velocity one ``τ`` late), then, with a jerk limit, half the ramp from ``+a_b`` to ``−a_b``
    (a linear ramp of ``Δa`` at jerk ``J`` costs as much velocity as a step ``Δa/(2J)`` late).
    """
    worst = 0.0
    for axis in range(3):
        jerk = model.jerk_mps3[axis]
        ramp = (2.0 * brake_mps2) / (2.0 * jerk) if math.isfinite(jerk) and jerk > 0 else 0.0
        worst = max(worst, model.delay_s[axis] + model.tau_s[axis] + ramp)
    return worst


@dataclass(frozen=True, eq=False)
class SafetyPlan:
    """Per-flight constants: the parameters and the hazards that do not move."""

    params: SafetyParams
    tunnel: TunnelGeometry | None  #: None: no walls (tests of pairs or obstacles alone)
    obstacle_centres_m: Array  #: (M, 3)
    obstacle_radii_m: Array  #: (M,)
    t_tab: Array  #: centreline parameters of :attr:`slope_tab`
    slope_tab: Array  #: R'(s) at :attr:`t_tab` (:func:`radius_slope_table`)
    grade: float = 0.0  #: max |R'(s)|: the most the bore's radius changes per metre

    @classmethod
    def build(cls, params: SafetyParams, tunnel: TunnelGeometry | None, centres_m: Array, radii_m: Array) -> SafetyPlan:
        t_tab, slope = radius_slope_table(tunnel) if tunnel is not None else (np.zeros(1), np.zeros(1))
        centres = np.asarray(centres_m, float).reshape(-1, 3)
        return cls(params, tunnel, centres, np.asarray(radii_m, float), t_tab, slope, float(np.abs(slope).max()))


class SafetyState(NamedTuple):
    """What the filter remembers: each vehicle's estimated acceleration ``(..., N, 3)``, m/s²."""

    a_est_mps2: Array


def safety_init(p: Array, held_mps2: Array | None = None) -> SafetyState:
    """Vehicles at ``p`` ``(..., N, 3)`` that have flown ``held_mps2`` (default: hovering) for ever."""
    return SafetyState(np.zeros(np.shape(p)) if held_mps2 is None else np.array(held_mps2, float))


class SafetyOut(NamedTuple):
    command_mps2: Array  #: (..., N, 3) the filtered command
    acted: NDArray[np.bool_]  #: (..., N) the filter changed this vehicle's command
    unsafe_held: NDArray[np.bool_]  #: (..., N) what this vehicle holds is no longer safe: send now


class Constraints(NamedTuple):
    """Half-spaces ``normal·a ≥ bound`` on each vehicle's acceleration: ``(..., N, K, 3)``, ``(..., N, K)``.

    Columns ``[pairs_from:]`` are the other vehicles', in vehicle order (none when no pair is
    near); the ones before, the walls' and the obstacles'."""

    normal: Array
    bound: Array
    pairs_from: int = 0


def _dot(a: Array, b: Array) -> Array:
    return np.einsum("...i,...i->...", a, b)


def pairwise_offsets(a: Array, b: Array) -> Array:
    """``a_i − b_j`` for points ``a`` ``(..., N, 3)`` and ``b`` ``(..., M, 3)``: ``(..., N, M, 3)``,
    C-contiguous. Built one coordinate at a time: the same subtractions as the broadcast
    ``a[..., :, None, :] − b[..., None, :, :]``, whose inner loop (the 3-vector) is the slow one
    on a batch's arrays."""
    shape = np.broadcast_shapes(a.shape[:-2], b.shape[:-2]) + (a.shape[-2], b.shape[-2], 3)
    out = np.empty(shape)
    for i in range(3):
        np.subtract(a[..., :, None, i], b[..., None, :, i], out=out[..., i])
    return out


def _unit(diff: Array, dist: Array) -> Array:
    """``diff / dist[..., None]`` one coordinate at a time (the same divisions)."""
    out = np.empty(diff.shape)
    for i in range(3):
        np.divide(diff[..., i], dist, out=out[..., i])
    return out


def obstacle_gaps(p: Array, centres_m: Array, radii_m: Array) -> Array:
    """Surface gap ``‖p_i − c_j‖ − r_j`` of every vehicle to every obstacle, ``(..., N, M)`` m, for
    ``p`` ``(..., N, 3)``, ``centres_m`` ``(..., M, 3)``, ``radii_m`` ``(..., M)``: the floats of
    the composite law's ``d_obs`` and of the safety filter's reach check, so a batch computes them
    once a tick."""
    diff = pairwise_offsets(p, centres_m)
    return np.sqrt(_dot(diff, diff)) - radii_m[..., None, :]


def _bound(d: Array, d_rate: Array, curvature: Array, brake: float, gamma: float, limit: float) -> Array:
    """``b`` of ``n·a ≥ b`` for barriers at distance ``d`` closing at ``−d_rate``.

    ``ḣ = a_b·ḋ/√(2·a_b·d) + d̈`` with ``d̈ = n·a + curvature``; ``ḣ ≥ −γh`` gives
    ``b = −γh − a_b·ḋ/√(2·a_b·d) − curvature``. The barrier counts on braking at ``a_b``; what is
    asked may go up to ``limit`` (the vehicle's whole command range), the headroom that pulls a
    state a sampled tick has carried past the barrier back inside. Inside the margin (``d ≤ 0``)
    the vehicle must leave at ``limit``.
    """
    root = np.sqrt(2.0 * brake * np.maximum(d, 1e-9))
    h = root + d_rate
    b = -gamma * h - brake * d_rate / root - curvature
    b = np.where(d > 0.0, b, limit)
    return np.minimum(b, limit)


def reach_m(w: float, a: float, brake: float, gamma: float, curvature: float) -> float:
    """Distance beyond which no barrier can bind: for any closing speed up to ``w`` and any
    command up to ``a`` in norm, ``b ≤ −a`` (so ``n·u ≥ b`` holds for every such ``u``).

    From :func:`_bound` with ``ḋ ≥ −w``: ``b ≤ −γx + γw + a_b·w/x + c``, ``x = √(2·a_b·d)``, which
    is ``≤ −a`` once ``γx² − (γw + a + c)·x − a_b·w ≥ 0``; ``c`` bounds the curvature term.
    """
    big_b = gamma * w + a + curvature
    x = (big_b + math.sqrt(big_b * big_b + 4.0 * gamma * brake * w)) / (2.0 * gamma)
    return x * x / (2.0 * brake)


def constraints(
    plan: SafetyPlan,
    p: Array,
    v: Array,
    a_now: Array,
    closest: Closest | None = None,
    a_bound: Array | None = None,
) -> Constraints:
    """Every vehicle's barrier constraints on its lag-shifted point ``y = p + T·v``.

    ``p, v, a_now``: ``(..., N, 3)`` (``a_now``: each vehicle's acceleration, estimated).
    Returns the constraints, ``K = 1 + M + N`` per vehicle (the wall, every
    obstacle, every other vehicle; a pair with itself is void). ``closest``: the tunnel's
    closest points of ``p`` when the caller has them. ``a_bound`` ``(..., N)``: the largest
    acceleration norm the caller will test against the constraints; given, a class of hazards
    (walls, obstacles, pairs) that is beyond :func:`reach_m` of every vehicle is left out, since
    no such acceleration can miss its bound (the common case in open space; it costs a tenth).
    """
    q = plan.params
    lag = q.lag_s
    p_hat = p + v * lag  # y
    v_hat = v + a_now * lag  # ẏ
    parts_n: list[Array] = []
    parts_b: list[Array] = []
    near_wall = near_obstacles = near_pairs = True
    c = None if plan.tunnel is None else (plan.tunnel.closest(p) if closest is None else closest)
    if a_bound is not None:  # whole-swarm bounds, as floats: a few operations decide each class
        speed = float(np.sqrt(_dot(v, v).max()))
        w = speed + float(np.sqrt(_dot(a_now, a_now).max())) * lag  # ‖ẏ‖'s bound
        a_top = float(np.max(a_bound))
        gamma, brake = q.gamma_per_s, q.brake_mps2
        keep = q.r_uav_m + q.margin_m + speed * lag  # + ‖y − p‖'s bound
        if c is not None:
            # Before the entrance or past the exit (and within reach of it): the face or the bore is near.
            before = ~c.in_section & (c.d_tunnel < c.radius + q.mouth_m + 20.0)
            slack = float(np.where(c.in_section, c.d_wall, np.where(before, 0.0, np.inf)).min())
            # The bore's radius changes by R'(s) along the shift and closes at R'·v_axial.
            grade = plan.grade
            w_wall = w * (1.0 + grade)
            near_wall = slack - keep - grade * speed * lag <= reach_m(w_wall, a_top, brake, gamma, w * w)  # ρ ≥ 1 m
        if len(plan.obstacle_radii_m):
            diff = p[..., :, None, :] - plan.obstacle_centres_m
            gap = float((np.sqrt(_dot(diff, diff)) - plan.obstacle_radii_m).min())
            near_obstacles = gap - keep <= reach_m(w, a_top, brake, gamma, 0.0)
        if p.shape[-2] > 1:
            diff = p[..., :, None, :] - p[..., None, :, :]
            sq = _dot(diff, diff)
            sq[..., np.arange(p.shape[-2]), np.arange(p.shape[-2])] = np.inf
            sep = math.sqrt(float(sq.min()))
            near_pairs = sep - 2.0 * keep + q.margin_m <= reach_m(2.0 * w, 2.0 * a_top, 2.0 * brake, gamma, 0.0)
    if c is not None and near_wall:
        n_w, b_w = _wall(plan, p_hat, v_hat, c)
        parts_n.append(n_w[..., None, :])
        parts_b.append(b_w[..., None])

    if len(plan.obstacle_radii_m) and near_obstacles:
        diff = p_hat[..., :, None, :] - plan.obstacle_centres_m  # (..., N, M, 3)
        dist = np.sqrt(np.maximum(_dot(diff, diff), _TINY))
        n_o = diff / dist[..., None]
        d = dist - plan.obstacle_radii_m - q.r_uav_m - q.margin_m
        rate = _dot(n_o, v_hat[..., :, None, :])
        tangential = np.maximum(_dot(v_hat, v_hat)[..., None] - rate * rate, 0.0) / dist
        parts_n.append(n_o)
        parts_b.append(_bound(d, rate, tangential, q.brake_mps2, q.gamma_per_s, q.a_max_mps2))

    n_veh = p.shape[-2]
    if n_veh > 1 and near_pairs:
        diff = p_hat[..., :, None, :] - p_hat[..., None, :, :]  # (..., N, N, 3): i away from j
        dv = v_hat[..., :, None, :] - v_hat[..., None, :, :]
        sq = _dot(diff, diff)
        dist = np.sqrt(np.maximum(sq, _TINY))
        n_p = diff / dist[..., None]
        d = dist - 2.0 * q.r_uav_m - q.margin_m
        rate = _dot(n_p, dv)
        tangential = np.maximum(_dot(dv, dv) - rate * rate, 0.0) / dist
        # Relative braking 2·a_b, each vehicle keeps half of the relative bound.
        b = 0.5 * _bound(d, rate, tangential, 2.0 * q.brake_mps2, q.gamma_per_s, 2.0 * q.a_max_mps2)
        eye = np.eye(n_veh, dtype=bool)
        b = np.where(eye, -np.inf, b)  # a vehicle and itself: no constraint
        parts_n.append(np.where(eye[..., None], 0.0, n_p))
        parts_b.append(b)

    if not parts_n:
        shape = p.shape[:-1]
        return Constraints(np.zeros(shape + (0, 3)), np.zeros(shape + (0,)))
    n_all, b_all = np.concatenate(parts_n, axis=-2), np.concatenate(parts_b, axis=-1)
    return Constraints(n_all, b_all, b_all.shape[-1] - (n_veh if n_veh > 1 and near_pairs else 0))


def _wall(plan: SafetyPlan, p: Array, v: Array, c: Closest) -> tuple[Array, Array]:
    """The bore's constraint for vehicles at ``p, v`` (predicted): normal and bound.

    ``c``: the closest centreline points of the vehicles' present positions; the predicted
    position is measured from the same station (its shift along the tunnel within the horizon is
    a fraction of a metre, against a bend radius of tens of metres), the radius corrected by
    ``R'(s)`` for that shift. Inside the section the wall is the bore's, ``n`` toward the
    centreline; ``ḋ = n·v + R'(s)·v_axial`` (the bore narrowing ahead closes on the vehicle) and
    the curvature ``−v_⊥²/ρ`` (a concave wall comes at a vehicle that moves round it). Before the
    entrance plane and within ``mouth_m`` of it, a vehicle inside the bore's disc has the bore's
    wall ahead of it; one outside the disc has the entrance face (normal −tangent). Past the
    exit plane, the same with the exit face (normal +tangent): a follower that falls back into
    the exit from outside has the rim ahead of it (family ``mixed``, training seed 19, came
    within 0.14 m of it). Elsewhere (far from either plane) no wall: ``b = −inf``.
    """
    q = plan.params
    tunnel = plan.tunnel
    assert tunnel is not None
    tangent = tunnel.tangent(c.t)
    rel = p - c.point
    axial = _dot(rel, tangent)
    radial = rel - axial[..., None] * tangent
    rho = np.sqrt(np.maximum(_dot(radial, radial), _TINY))
    n = -radial / rho[..., None]
    v_axial = _dot(v, tangent)
    v_rad = -_dot(n, v)  # outward speed
    v_perp_sq = np.maximum(_dot(v, v) - v_axial * v_axial - v_rad * v_rad, 0.0)
    slope = np.interp(c.t, plan.t_tab, plan.slope_tab)
    d = c.radius + slope * axial - rho - q.r_uav_m - q.margin_m
    rate = _dot(n, v) + slope * v_axial
    b = _bound(d, rate, -v_perp_sq / np.maximum(rho, 1.0), q.brake_mps2, q.gamma_per_s, q.a_max_mps2)

    before = (c.t <= 0.0) & (axial < 0.0)
    after = (c.t >= 1.0) & (axial > 0.0)
    active = c.in_section | (before & (-axial <= q.mouth_m)) | (after & (axial <= q.mouth_m))
    for side, sign in ((before, -1.0), (after, 1.0)):
        if np.count_nonzero(side):
            face = side & (rho >= c.radius - q.r_uav_m - q.margin_m)  # outside the disc: the face
            d_face = sign * axial - q.r_uav_m - q.margin_m
            zero = np.zeros_like(d_face)
            b_face = _bound(d_face, sign * v_axial, zero, q.brake_mps2, q.gamma_per_s, q.a_max_mps2)
            n = np.where(face[..., None], sign * tangent, n)
            b = np.where(face, b_face, b)
    return n, np.where(active, b, -np.inf)


def radius_slope_table(tunnel: TunnelGeometry, samples: int = 2001) -> tuple[Array, Array]:
    """``(t, R'(s))`` tabulated along the tunnel: how fast the bore's radius changes per metre."""
    t = np.linspace(0.0, 1.0, samples)
    s = np.asarray(tunnel.arc_length(t), float)
    r = np.asarray(tunnel.radius(t), float)
    return t, np.gradient(r, s)


def project(u0: Array, cons: Constraints, offset: Array, a_max: float, k: int, sweeps: int) -> Array:
    """Project ``u0`` ``(..., N, 3)`` onto ``{u : n·(u + offset) ≥ b for all constraints, ‖u‖ ≤ a_max}``.

    ``offset``: what the plant adds to the setpoint (the observer's disturbance estimate), so
    the constraints hold on the acceleration flown. Dykstra's alternating projections over the
    ``k`` tightest constraints (smallest slack at ``u0``) and the ball, ``sweeps`` times; exact in
    the limit. First, per vehicle, the projection onto its most violated constraint alone: where
    that meets every other constraint and the ball it is the answer (the set lies inside that
    half-space), and Dykstra runs only for the rest.
    """
    n, b = cons.normal, cons.bound - _dot(cons.normal, offset[..., None, :])
    slack = _dot(n, u0[..., None, :]) - b
    if b.shape[-1] == 0:
        return u0.copy()
    worst = np.argmin(slack, axis=-1)[..., None]
    n_w = np.take_along_axis(n, worst[..., None], axis=-2)[..., 0, :]
    u1 = u0 + np.maximum(-np.take_along_axis(slack, worst, axis=-1), 0.0) * n_w
    ok = (_dot(n, u1[..., None, :]) - b >= -1e-9).all(axis=-1) & (_dot(u1, u1) <= a_max * a_max)
    if ok.all():
        return u1
    if ok.any():
        rest = ~ok
        u1[rest] = project(u0[rest], Constraints(cons.normal[rest], cons.bound[rest]), offset[rest], a_max, k, sweeps)
        return u1
    kk = min(k, b.shape[-1])
    if kk < b.shape[-1]:
        idx = np.argpartition(slack, kk - 1, axis=-1)[..., :kk]
        n = np.take_along_axis(n, idx[..., None], axis=-2)
        b = np.take_along_axis(b, idx, axis=-1)
    u = u0.copy()
    incr = np.zeros(n.shape)
    incr_ball = np.zeros(u.shape)
    for _ in range(sweeps):
        for j in range(kk):
            y = u + incr[..., j, :]
            nj = n[..., j, :]
            step = np.maximum(b[..., j] - _dot(nj, y), 0.0)
            u = y + step[..., None] * nj
            incr[..., j, :] = y - u
        y = u + incr_ball
        norm = np.sqrt(_dot(y, y))
        u = y * np.minimum(1.0, a_max / np.maximum(norm, 1e-12))[..., None]
        incr_ball = y - u
    return u


def violation(u: Array, cons: Constraints, offset: Array) -> Array:
    """How far ``u`` misses its worst constraint, m/s² (≤ 0: safe), ``(..., N)``."""
    if cons.bound.shape[-1] == 0:
        return np.full(u.shape[:-1], -np.inf)
    miss = cons.bound - _dot(cons.normal, (u + offset)[..., None, :])
    return miss.max(axis=-1)


def safety_filter(
    plan: SafetyPlan,
    state: SafetyState,
    p: Array,
    v: Array,
    command_mps2: Array,
    held_mps2: Array,
    offset_mps2: Array | None = None,
    closest: Closest | None = None,
) -> tuple[SafetyState, SafetyOut]:
    """Filter ``command_mps2`` ``(..., N, 3)`` for vehicles at ``p, v`` that have held ``held_mps2``
    over the tick just ended.

    ``offset_mps2``: what the plant adds to a setpoint (the disturbance observer's estimate;
    None: nothing), so the barriers hold on what is flown; ``closest``: the tunnel's closest
    points of ``p`` if the caller has them. A vehicle whose command already satisfies every
    constraint keeps it to the bit.
    """
    q = plan.params
    offset = np.zeros(p.shape) if offset_mps2 is None else offset_mps2
    flown, flown_held = command_mps2 + offset, held_mps2 + offset
    # The acceleration estimate follows what was flown through the lag (exact for a held value).
    decay = math.exp(-q.dt_s / q.lag_s) if q.lag_s > 0.0 else 0.0
    a_now = flown_held + (state.a_est_mps2 - flown_held) * decay
    a_bound = np.sqrt(np.maximum(_dot(flown, flown), _dot(flown_held, flown_held)))
    cons = constraints(plan, p, v, a_now, closest, a_bound)
    unsafe_held = violation(held_mps2, cons, offset) > q.hold_tolerance_mps2
    need = violation(command_mps2, cons, offset) > 0.0
    command = command_mps2
    if np.count_nonzero(need):
        command = _solve(command_mps2, cons, offset, need, q)
    return SafetyState(a_now), SafetyOut(command, need, unsafe_held)


def _solve(u0: Array, cons: Constraints, offset: Array, need: NDArray[np.bool_], q: SafetyParams) -> Array:
    """The filtered commands (see :func:`project`) for the vehicles in ``need``, then two repairs
    where the constraints of one vehicle cannot all be met (squeezed between hazards):

    1. **A pair's share moves to the partner.** What vehicle ``i`` could not keep of its half of a
       pair's bound, the partner ``j`` takes on top of its own half, and is projected again, so the
       pair's whole constraint still holds when one of the two is pinned.
    2. **Walls and obstacles come first.** A vehicle still missing a wall's or an obstacle's bound
       is projected onto those alone (and the ball): a pair's constraint is the one given up, since
       the partner (step 1) and its own filter still act on it.
    """
    u = u0.copy()
    idx = np.nonzero(need)
    u[idx] = project(
        u0[idx], Constraints(cons.normal[idx], cons.bound[idx]), offset[idx], q.a_max_mps2, q.max_constraints, q.sweeps
    )
    bound = cons.bound
    k0 = cons.pairs_from
    if k0 < bound.shape[-1]:  # 1: the pairs' unmet shares, moved to the partners
        flown = (u + offset)[..., None, :]
        miss = np.maximum(bound[..., k0:] - _dot(cons.normal[..., k0:, :], flown), 0.0)  # (..., N, N): i's miss on j
        miss = np.where(np.isfinite(miss), miss, 0.0)
        if np.count_nonzero(miss > 1e-9):
            bound = bound.copy()
            bound[..., k0:] = bound[..., k0:] + np.swapaxes(miss, -1, -2)  # j takes what i missed
            again = (np.swapaxes(miss, -1, -2) > 1e-9).any(axis=-1)
            ja = np.nonzero(again)
            u[ja] = project(
                u0[ja], Constraints(cons.normal[ja], bound[ja]), offset[ja], q.a_max_mps2, q.max_constraints, q.sweeps
            )
    if k0 > 0:  # 2: walls and obstacles before pairs
        static = Constraints(cons.normal[..., :k0, :], cons.bound[..., :k0])
        short = violation(u, static, offset) > 1e-6
        if np.count_nonzero(short):
            si = np.nonzero(short)
            u[si] = project(
                u[si],
                Constraints(static.normal[si], static.bound[si]),
                offset[si],
                q.a_max_mps2,
                q.max_constraints,
                q.sweeps,
            )
    return u


def _reach_rows(w: Array, a: Array, brake: Array | float, gamma: float, curvature: Array | float) -> Array:
    """:func:`reach_m` of every swarm of a batch, ``(B,)`` m: the same operations in the same
    order, on arrays (IEEE arithmetic and a correctly rounded square root, as ``math``'s)."""
    big_b = gamma * w + a + curvature
    x = (big_b + np.sqrt(big_b * big_b + 4.0 * gamma * brake * w)) / (2.0 * gamma)
    return x * x / (2.0 * brake)


# An obstacle beyond the reach of a command this much stronger than any the swarm has (and
# farther than _PRUNE_SCALE times that reach plus _PRUNE_EXTRA_M) misses its bound by at least
# this much: rounding (~1e-15 relative) cannot bring it near 0. Reason: a margin of its own
# scale, so that leaving such obstacles out provably changes no test of safety_check_batch.
_PRUNE_MISS_MPS2 = 1.0
_PRUNE_SCALE = 1.5  # Reason: a further margin on the reach itself (a distance of ~metres)
_PRUNE_EXTRA_M = 1.0  # Reason: and one of a vehicle's size, against any rounding of the gaps


def _within_reach(
    plan: SafetyPlan, gaps: Array, keep: Array, reach: Array, centres_m: Array, radii_m: Array
) -> tuple[Array, Array]:
    """The obstacles of each swarm ``(b, M', ·)`` whose bound may be missed by a command, in
    their order, padded by repeating the first (a repeat leaves a ``max`` as it is).

    For an obstacle whose every vehicle is farther than ``reach`` (:func:`reach_m` of a command
    ``_PRUNE_MISS_MPS2`` stronger than any the swarm's), :func:`_bound` gives
    ``b ≤ −(a + _PRUNE_MISS_MPS2)`` for every closing speed up to ``w``, so its miss
    ``b − n·u ≤ −_PRUNE_MISS_MPS2`` for every command ``‖u‖ ≤ a``: it can make neither test
    (``miss > 0``, ``miss > hold_tolerance ≥ 0``) true, and the others' misses are the same
    floats. ``gaps`` ``(b, N, M)``: each vehicle's surface gap; ``keep``: the prediction's reach
    and the margins ``(b,)``, as the reach check takes them."""
    if plan.params.hold_tolerance_mps2 < 0.0:
        return centres_m, radii_m
    near = gaps.min(axis=-2) - keep[:, None] <= (_PRUNE_SCALE * reach + _PRUNE_EXTRA_M)[:, None]
    count = np.count_nonzero(near, axis=-1)
    k = int(count.max())
    if k == near.shape[-1] or not k:
        return centres_m, radii_m
    order = np.argsort(~near, axis=-1, kind="stable")[:, :k]
    order = np.where(np.arange(k) < count[:, None], order, order[:, :1])
    return np.take_along_axis(centres_m, order[..., None], axis=-2), np.take_along_axis(radii_m, order, axis=-1)


class BatchCheck(NamedTuple):
    """:func:`safety_check_batch`'s answer for a batch of swarms ``(B, N, ·)``."""

    state: SafetyState  #: the acceleration estimates ``(B, N, 3)``
    need: NDArray[np.bool_]  #: (B, N) the command misses a constraint: the filter must act
    unsafe_held: NDArray[np.bool_]  #: (B, N) what the vehicle holds is no longer safe


def safety_check_batch(
    plan: SafetyPlan,
    state: SafetyState,
    p: Array,
    v: Array,
    command_mps2: Array,
    held_mps2: Array,
    offset_mps2: Array | None,
    closest: Closest,
    centres_m: Array,
    radii_m: Array,
    gap_m: Array | None = None,
) -> BatchCheck:
    """The safety filter's test of B swarms at once (issue 13 part 4): for each swarm, what
    :func:`safety_filter` decides before it projects anything, to the bit.

    ``p, v, command_mps2, held_mps2, offset_mps2`` ``(B, N, 3)``; ``closest``: ``(B, N)``; each
    swarm's obstacles ``centres_m`` ``(B, M, 3)``, ``radii_m`` ``(B, M)``; ``plan``: one swarm's
    plan (its tunnel and parameters, alike across the batch). Each swarm's reach checks
    (:func:`constraints` with ``a_bound``) are its own, as ``(B,)`` flags: a class of hazards a
    swarm leaves out alone is not built for it, so the worst miss of every vehicle is the one it
    has alone (``max`` is exact in any order). Where ``need`` has a
    vehicle, the caller runs that swarm's :func:`safety_filter` for the projection.
    ``gap_m``: :func:`obstacle_gaps` of ``p`` if the caller has them (else computed here)."""
    q = plan.params
    offset = np.zeros(p.shape) if offset_mps2 is None else offset_mps2
    flown, flown_held = command_mps2 + offset, held_mps2 + offset
    decay = math.exp(-q.dt_s / q.lag_s) if q.lag_s > 0.0 else 0.0
    a_now = flown_held + (state.a_est_mps2 - flown_held) * decay
    a_bound = np.sqrt(np.maximum(_dot(flown, flown), _dot(flown_held, flown_held)))
    lag = q.lag_s
    p_hat = p + v * lag
    v_hat = v + a_now * lag
    # The reach checks of constraints(), per swarm.
    speed = np.sqrt(_dot(v, v).max(axis=-1))
    w = speed + np.sqrt(_dot(a_now, a_now).max(axis=-1)) * lag
    a_top = a_bound.max(axis=-1)
    gamma, brake = q.gamma_per_s, q.brake_mps2
    keep = q.r_uav_m + q.margin_m + speed * lag
    c = closest
    before = ~c.in_section & (c.d_tunnel < c.radius + q.mouth_m + 20.0)
    slack = np.where(c.in_section, c.d_wall, np.where(before, 0.0, np.inf)).min(axis=-1)
    grade = plan.grade
    w_wall = w * (1.0 + grade)
    near_wall = slack - keep - grade * speed * lag <= _reach_rows(w_wall, a_top, brake, gamma, w * w)
    m = radii_m.shape[-1]
    n_veh = p.shape[-2]
    near_obstacles = np.zeros(speed.shape, bool)
    if m:
        gaps = obstacle_gaps(p, centres_m, radii_m) if gap_m is None else gap_m
        gap = gaps.min(axis=(-2, -1))
        near_obstacles = gap - keep <= _reach_rows(w, a_top, brake, gamma, 0.0)
    near_pairs = np.zeros(speed.shape, bool)
    if n_veh > 1:
        diff = pairwise_offsets(p, p)
        sq = _dot(diff, diff)
        sq[..., np.arange(n_veh), np.arange(n_veh)] = np.inf
        sep = np.sqrt(sq.min(axis=(-2, -1)))
        near_pairs = sep - 2.0 * keep + q.margin_m <= _reach_rows(2.0 * w, 2.0 * a_top, 2.0 * brake, gamma, 0.0)

    u_cmd = (command_mps2 + offset)[..., None, :]
    u_held = (held_mps2 + offset)[..., None, :]
    worst_cmd = np.full(p.shape[:-1], -np.inf)
    worst_held = np.full(p.shape[:-1], -np.inf)

    def rows_of(near: NDArray[np.bool_]) -> NDArray[np.int64] | slice:
        """The swarms that keep a class: all of them as a slice (no copies), else their indices."""
        return slice(None) if bool(near.all()) else np.flatnonzero(near)

    def count(normal: Array, bound: Array, rows: NDArray[np.int64] | slice) -> None:
        """Add a class's worst miss, built for the swarms ``rows`` that keep it."""
        for u, worst in ((u_cmd, worst_cmd), (u_held, worst_held)):
            miss = (bound - _dot(normal, u[rows])).max(axis=-1)
            worst[rows] = np.maximum(worst[rows], miss)

    # Each class is built only for the swarms that keep it (the same rows, the same values).
    if plan.tunnel is not None and bool(near_wall.any()):
        rows = rows_of(near_wall)
        c_rows = Closest(c.t[rows], c.point[rows], c.d_tunnel[rows], c.d_wall[rows], c.radius[rows], c.in_section[rows])
        n_w, b_w = _wall(plan, p_hat[rows], v_hat[rows], c_rows)
        count(n_w[..., None, :], b_w[..., None], rows)
    if m and bool(near_obstacles.any()):
        rows = rows_of(near_obstacles)
        ph, vh = p_hat[rows], v_hat[rows]
        reach = _reach_rows(w[rows], a_top[rows] + _PRUNE_MISS_MPS2, brake, gamma, 0.0)
        centres, radii = _within_reach(plan, gaps[rows], keep[rows], reach, centres_m[rows], radii_m[rows])
        diff = pairwise_offsets(ph, centres)  # (b, N, M', 3)
        dist = np.sqrt(np.maximum(_dot(diff, diff), _TINY))
        n_o = _unit(diff, dist)
        d = dist - radii[..., None, :] - q.r_uav_m - q.margin_m
        rate = _dot(n_o, vh[..., :, None, :])
        tangential = np.maximum(_dot(vh, vh)[..., None] - rate * rate, 0.0) / dist
        count(n_o, _bound(d, rate, tangential, q.brake_mps2, q.gamma_per_s, q.a_max_mps2), rows)
    if n_veh > 1 and bool(near_pairs.any()):
        rows = rows_of(near_pairs)
        ph, vh = p_hat[rows], v_hat[rows]
        diff = pairwise_offsets(ph, ph)
        dv = pairwise_offsets(vh, vh)
        sq = _dot(diff, diff)
        dist = np.sqrt(np.maximum(sq, _TINY))
        n_p = _unit(diff, dist)
        d = dist - 2.0 * q.r_uav_m - q.margin_m
        rate = _dot(n_p, dv)
        tangential = np.maximum(_dot(dv, dv) - rate * rate, 0.0) / dist
        b = 0.5 * _bound(d, rate, tangential, 2.0 * q.brake_mps2, q.gamma_per_s, 2.0 * q.a_max_mps2)
        eye = np.eye(n_veh, dtype=bool)
        b = np.where(eye, -np.inf, b)
        count(np.where(eye[..., None], 0.0, n_p), b, rows)
    unsafe_held = worst_held > q.hold_tolerance_mps2
    need = worst_cmd > 0.0
    return BatchCheck(SafetyState(a_now), need, unsafe_held)
