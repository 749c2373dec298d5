"""Tunnel-aware avoidance field (article §2.4.2–2.4.4), vectorised over vehicles × targets.

Pure numpy over ``(..., N, 3)`` vehicle arrays and ``(..., N, M, 3)`` target arrays (mission frame,
m, m/s, m/s²). The tunnel geometry comes in as arrays (closest centreline point ``C(t*)``, radius
``R(t*)``, look-ahead point), so nothing here depends on the ``Tunnel`` class.

Readings taken where the article is silent or ambiguous (``docs/decisions.md``):

- ``O_close`` is decided by distance alone (as printed), not by the perception shell: an obstacle
  inside the 3 m blind zone still repels. Distances are centre to centre.
- ``R``: ``form="linear"`` is the printed ``κ_r(1 − d/r_safe)²``; ``form="inverse"`` is the APF
  baseline's ``κ_r(1/d − 1/r_safe)²`` (κ_r then in m³/s²). Chosen by Monte Carlo.
- ``T``: the printed ``((p_i − p_j) × v_i)^`` is perpendicular to the plane of the offset and the
  velocity: read literally it swirls the vehicle about the line through the obstacle along
  ``v_i`` and never widens the miss distance (a vehicle behind a dead-ahead sphere circles and
  stalls). The default (``rotation="tangential"``) treats the printed cross product as the axis
  of rotation and pushes along the direction of rotation about it,
  ``(((p_i − p_j) × v_i) × (p_i − p_j))^``: tangent to the sphere about the obstacle, in the
  plane of the offset and the motion, the classic vortex field; ``"printed"`` keeps the literal
  one. Both are undefined when the obstacle is dead ahead or behind (``sin∠ < dead_ahead_sin``):
  then ``T`` points left of the heading (``(ẑ × v̂)^``, or +y for vertical flight). Zero below
  ``v_min_mps`` (no heading, no rotation).
- ``T`` about another vehicle turns the relative velocity ``v_i − v_j`` (``rotation_velocity``,
  default ``"relative"``; ``"own"`` is the printed ``v_i``), so formation-mates flying together
  do not push one another along their motion; about an obstacle it is ``v_i`` as printed.
- ``W`` points inward (from ``p_i`` toward ``C(t*)``); the printed outward sign is a lost minus.
- ``f_env`` raises a field's weight by ``1 + e_x·exp(−d/ℓ_env)`` with ``d`` the nearest-obstacle
  distance (R, T, C) or the wall distance (W); ``f_task = 1 + s_x·τ``, ``τ = t/T_total`` clipped to
  [0, 1] (default: only the look-ahead fades out toward the goal).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

#: Order of the five fields in ``alpha_base`` and friends: R, T, W, G, C.
FIELDS = ("r", "t", "w", "g", "c")


@dataclass(frozen=True)
class AvoidanceParams:
    """Parameters of §2.4.2–2.4.4. None is given by the article; each default says why."""

    # Emergency repulsion. r_safe: starts 4.3 m before d_safe (1.7 m, §2.2); at the leader's
    # ~1.5 m/s that is ~3 s of warning, and 6 m < 8 m spacing keeps a nominal cross repulsion-free.
    r_safe_m: float = 6.0
    # κ_r: at d_safe the linear law gives 0.51·κ_r; 20 m/s² there saturates a_max = 10 (Table 1).
    kappa_r_mps2: float = 20.0
    repulsion_form: str = "linear"  # "linear" | "inverse"; Monte Carlo choice (decisions.md)
    # Rotational field: a sideways push a fifth of the repulsion, decaying over r_rot = 3 m.
    kappa_t_mps2: float = 4.0
    r_rot_m: float = 3.0
    # "tangential": ((p_i − p_j) × v_i) × (p_i − p_j), the direction of rotation about the printed
    # cross product; "printed": the cross product itself (a swirl about v_i, which traps a vehicle
    # behind a dead-ahead obstacle: tests/test_avoidance_command.py). Monte Carlo choice.
    rotation: str = "tangential"
    # "relative": T about another vehicle turns the relative velocity v_i − v_j, not v_i (issue 12).
    # Read literally (v_i), T pushes every vehicle along the part of its own velocity across the
    # offset to each neighbour within r_safe: in a grid at 3 m spacing ~10 m/s² along the motion,
    # so a formation that avoidance dominates ran away (family `mixed` training seed 29: the
    # grid of 15 reversed at x = 200 m and fled 1 km back out of the tunnel at 7-8 m/s). Vehicles
    # flying together have no relative motion to turn; a head-on pair still swirls. Obstacles are
    # still, so about them v_i − 0 = v_i: the article's field.
    rotation_velocity: str = "relative"
    dead_ahead_sin: float = 0.05  # ~3°: below this the printed cross product is numerically noise
    v_min_mps: float = 0.1  # below this there is no heading to rotate about
    # Wall: (d_tunnel/R)^η; η = 4 keeps it under 10 % of κ_w until 56 % of the radius.
    kappa_w_mps2: float = 6.0
    eta_wall: float = 4.0
    # Curve look-ahead: a weak pull toward the look-ahead point (Δs is applied by the caller).
    kappa_g_mps2: float = 0.5
    lookahead_m: float = 10.0
    # Local minimum: repulsion within ~37° of straight against the velocity → double T.
    lambda_th: float = 0.8
    mu_local: float = 2.0
    eps: float = 1e-6  # the printed ε of λ_i
    # Hybrid weights α_x^base for (R, T, W, G, C); C halves the neighbours' (stale) fields.
    alpha_base: tuple[float, float, float, float, float] = (1.0, 1.0, 1.0, 1.0, 0.5)
    # f_env: §2.5.3 raises avoidance 25–35 % where obstacles are dense; 0.3 at contact, e^-1 at ℓ_env.
    env_gain: tuple[float, float, float, float, float] = (0.3, 0.3, 0.3, 0.0, 0.3)
    env_length_m: float = 5.0  # σ of the §3.1.2 density: the scale the article uses for "near"
    # f_task: the look-ahead fades to 0 at the goal (terminal phase belongs to formation recovery).
    task_gain: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, -1.0, 0.0)
    k_of: float = 0.6  # Table 1 k_f (optical-flow gain, the same role as k_OF)

    @cached_property
    def _weight_arrays(self) -> tuple[Array, Array, Array]:
        """``α^base``, ``α^base·e`` and ``s`` as arrays (built once)."""
        base = np.asarray(self.alpha_base, dtype=float)
        env = np.asarray(self.env_gain, dtype=float)
        return base, base * env, np.asarray(self.task_gain, dtype=float)

    def __post_init__(self) -> None:
        if self.rotation not in ("tangential", "printed"):
            raise ValueError("rotation must be 'tangential' or 'printed'")
        if self.rotation_velocity not in ("relative", "own"):
            raise ValueError("rotation_velocity must be 'relative' or 'own'")
        if self.repulsion_form not in ("linear", "inverse"):
            raise ValueError("repulsion_form must be 'linear' or 'inverse'")
        if self.r_safe_m <= 0 or self.r_rot_m <= 0:
            raise ValueError("r_safe_m and r_rot_m must be positive")


def _norm(x: Array) -> Array:
    return np.sqrt((x * x).sum(axis=-1))


def _unit(x: Array) -> Array:
    n = _norm(x)
    return x / np.maximum(n, 1e-12)[..., None]


def per_swarm(value: Array, gate: NDArray[np.bool_], otherwise: float) -> Array:
    """``value`` ``(..., N, ·)`` where a swarm's ``gate`` ``(..., N, ·)`` has any True, else
    ``otherwise``: a gate the single swarm ``(N, ·)`` takes on its whole mask (``if any: compute,
    else otherwise``), taken per swarm of a batch ``(B, N, ·)`` (issue 13 part 4), so that each
    swarm's bits are the ones it gets alone. Without a batch axis (or with every swarm open)
    ``value`` is returned as it is."""
    if gate.ndim <= 2:
        return value
    some = gate.any(axis=(-2, -1))
    if bool(some.all()):
        return value
    return np.where(some.reshape(some.shape + (1,) * (value.ndim - some.ndim)), value, otherwise)


def _geometry(p: Array, tgt_p: Array) -> tuple[Array, Array]:
    """``away = p_i − p_j`` ``(..., N, M, 3)`` and its norm ``d`` ``(..., N, M)``."""
    away = p[..., None, :] - tgt_p
    return away, np.sqrt(np.einsum("...i,...i->...", away, away))


def _repulsion_from(away: Array, d: Array, mask: Mask, params: AvoidanceParams) -> tuple[Array, Mask]:
    close = mask & (d < params.r_safe_m)
    # the common case away from obstacles: skip the arithmetic (count_nonzero: a cheaper any())
    if not np.count_nonzero(close):
        return np.zeros(away.shape[:-2] + (3,)), close
    if params.repulsion_form == "linear":
        g = 1.0 - d * (1.0 / params.r_safe_m)
        g *= g
    else:
        g = 1.0 / np.maximum(d, 1e-6) - 1.0 / params.r_safe_m
        g *= g
    mag = close * g * (params.kappa_r_mps2 / np.maximum(d, 1e-9))
    return per_swarm(np.einsum("...m,...mi->...i", mag, away), close, 0.0), close


def repulsion(p: Array, tgt_p: Array, mask: Mask, params: AvoidanceParams) -> tuple[Array, Mask]:
    """Emergency repulsion ``R_i`` of §2.4.2, m/s².

    ``p``: ``(..., N, 3)``; ``tgt_p``: ``(..., N, M, 3)``; ``mask``: ``(..., N, M)`` bool, targets
    that may repel (obstacles, other vehicles). ``O_close = {j : d_ij < r_safe}``;
    ``R_i = Σ κ_r·g(d)·(p_i − p_j)^`` with ``g = (1 − d/r_safe)²`` (linear) or
    ``(1/d − 1/r_safe)²`` (inverse). Returns ``(R (..., N, 3), close (..., N, M) bool)``.
    """
    away, d = _geometry(p, tgt_p)
    return _repulsion_from(away, d, mask, params)


def _cross(a: Array, b: Array) -> Array:
    """``a × b`` over the last axis of ``(..., 3)`` arrays (np.cross is slow on small arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _left_of(v: Array) -> Array:
    """``(ẑ × v̂)^``: horizontal left of the heading; +y when ``v`` is vertical. ``(..., 3)``."""
    h = np.hypot(v[..., 0], v[..., 1])
    vertical = h <= 1e-9
    inv = 1.0 / np.where(vertical, 1.0, h)
    out = np.zeros(v.shape)
    out[..., 0] = np.where(vertical, 0.0, -v[..., 1] * inv)
    out[..., 1] = np.where(vertical, 1.0, v[..., 0] * inv)
    return out


def _rotational_from(
    away: Array,
    d: Array,
    v: Array,
    close: Mask,
    params: AvoidanceParams,
    speed2: Array | None = None,
    speed: Array | None = None,
) -> Array:
    # Σ_j c_j·(a_j × v) = (Σ_j c_j·a_j) × v, and ‖a × v‖² = ‖a‖²‖v‖² − (a·v)²: no per-target cross.
    if not np.count_nonzero(close):
        return np.zeros(v.shape)
    return per_swarm(_rotational_close(away, d, v, close, params, speed2, speed), close, 0.0)


def _rotational_close(
    away: Array,
    d: Array,
    v: Array,
    close: Mask,
    params: AvoidanceParams,
    speed2: Array | None = None,
    speed: Array | None = None,
) -> Array:
    if speed is None:
        speed = np.sqrt(np.einsum("...i,...i->...", v, v) if speed2 is None else speed2)
    av = np.einsum("...mi,...i->...m", away, v)
    cn, dead, _active, mag = _turn_weights(d, speed[..., None], av, close, params)
    any_dead = np.count_nonzero(dead)
    side = per_swarm((mag * dead).sum(axis=-1)[..., None] * _left_of(v), dead, 0.0) if any_dead else 0.0
    if params.rotation == "printed":
        coef = mag / np.maximum(cn, 1e-12)
        if any_dead:
            coef = np.where(dead, 0.0, coef)
        return _cross(np.einsum("...m,...mi->...i", coef, away), v) + side
    # Tangential: ((a × v) × a) = v‖a‖² − a(a·v), of norm ‖a × v‖·‖a‖.
    coef = mag / np.maximum(cn * d, 1e-12)
    if any_dead:
        coef = np.where(dead, 0.0, coef)
    along = np.einsum("...m,...m->...", coef, d * d)[..., None] * v
    return along - np.einsum("...m,...mi->...i", coef * av, away) + side


def _turn_weights(
    d: Array, speed: Array, av: Array, close: Mask, params: AvoidanceParams
) -> tuple[Array, Mask, Mask, Array]:
    """Per target ``(..., N, M)``: ``‖a × v‖``, dead ahead or behind, turning at all, and
    ``κ_t·e^(−d/r_rot)`` where it turns; ``speed`` the turned velocity's norm, ``(..., N, 1)``
    or ``(..., N, M)``, ``av`` its dot product with the offset ``a``."""
    dv = d * speed
    cn = np.sqrt(np.maximum(dv * dv - av * av, 0.0))
    dead = cn < params.dead_ahead_sin * dv
    active = close & (speed >= params.v_min_mps)
    mag = np.where(active, params.kappa_t_mps2 * np.exp(-d * (1.0 / params.r_rot_m)), 0.0)
    return cn, dead, active, mag


def _rotational_relative(away: Array, d: Array, v_rel: Array, close: Mask, params: AvoidanceParams) -> Array:
    """:func:`_rotational_from` with each target's own relative velocity ``v_rel`` ``(..., N, M, 3)``
    (``v_i − v_j``; ``v_i`` for a still obstacle) in place of the vehicle's ``v``: the same
    geometry per pair, the cross products written out per target."""
    if not np.count_nonzero(close):
        return np.zeros(away.shape[:-2] + (3,))
    speed2 = np.einsum("...mi,...mi->...m", v_rel, v_rel)
    speed = np.sqrt(speed2)
    av = np.einsum("...mi,...mi->...m", away, v_rel)
    cn, dead, active, mag = _turn_weights(d, speed, av, close, params)
    turning = dead & active
    side: Array | float = 0.0
    if np.count_nonzero(turning):  # each swarm of a batch as alone (per_swarm)
        side = per_swarm(np.einsum("...m,...mi->...i", mag * dead, _left_of(v_rel)), turning, 0.0)
    if params.rotation == "printed":
        coef = np.where(dead, 0.0, mag / np.maximum(cn, 1e-12))
        t = np.einsum("...m,...mi->...i", coef, _cross(away, v_rel)) + side
    else:
        coef = np.where(dead, 0.0, mag / np.maximum(cn * d, 1e-12))
        along = np.einsum("...m,...mi->...i", coef * d * d, v_rel)
        t = along - np.einsum("...m,...mi->...i", coef * av, away) + side
    return per_swarm(t, close, 0.0)


def rotational(p: Array, v: Array, tgt_p: Array, close: Mask, params: AvoidanceParams) -> Array:
    """Rotational field ``T_i`` of §2.4.2, m/s².

    ``T_i = κ_t·Σ_{j∈O_close} exp(−d_ij/r_rot)·τ_ij`` with ``τ_ij = ((p_i − p_j) × v_i)^`` as
    printed or, by default, ``((p_i − p_j) × v_i) × (p_i − p_j)`` normalised (module docstring),
    and the dead-ahead side where the cross product degenerates. ``p, v``: ``(..., N, 3)``;
    ``tgt_p``: ``(..., N, M, 3)``; ``close``: ``(..., N, M)`` from :func:`repulsion`.
    """
    away, d = _geometry(p, tgt_p)
    return _rotational_from(away, d, v, close, params)


def cooperative(r_nb: Array, t_nb: Array, adjacency: Array) -> Array:
    """Cooperative term ``C_i = Σ_m A_im·(R_m + T_m)/|N_i|`` of §2.4.2, m/s².

    ``r_nb, t_nb``: ``(..., N, 3)`` the fields each vehicle last broadcast (stale is allowed);
    ``adjacency``: ``(..., N, N)`` ``A_im ≥ 0`` (diagonal ignored); ``|N_i|`` counts the
    neighbours with ``A_im > 0``. Zero for a vehicle without neighbours.
    """
    a = adjacency * _off_diagonal(adjacency.shape[-1])
    deg = (a > 0).sum(axis=-1)
    s = a @ (r_nb + t_nb)
    return s / np.maximum(deg, 1)[..., None]


@lru_cache(maxsize=16)
def _off_diagonal(n: int) -> Array:
    m = 1.0 - np.eye(n)
    m.flags.writeable = False
    return m


def wall_repulsion(p: Array, closest: Array, radius_m: Array, params: AvoidanceParams) -> Array:
    """Wall repulsion ``W_i = κ_w·(d_tunnel/R(t*))^η·(C(t*) − p_i)^`` of §2.4.3, m/s².

    ``p, closest``: ``(..., N, 3)`` vehicle and closest centreline point ``C(t*)``; ``radius_m``:
    ``(..., N)`` ``R(t*)``. ``(R − d_wall)/R = d_tunnel/R``. Points toward the centreline; the
    ratio is clipped to [0, 1] so a vehicle outside the tube gets at most ``κ_w``.
    """
    inward = closest - p
    return _wall_from(inward, np.sqrt(np.einsum("...i,...i->...", inward, inward)), radius_m, params)


def _wall_from(
    inward: Array, d_t: Array, radius_m: Array, params: AvoidanceParams, ratio: Array | None = None
) -> Array:
    if ratio is None:
        ratio = np.minimum(d_t / radius_m, 1.0)
    mag = params.kappa_w_mps2 * ratio**params.eta_wall
    return (mag / np.maximum(d_t, 1e-12))[..., None] * inward


def lookahead(p: Array, look_point: Array, params: AvoidanceParams) -> Array:
    """Curve look-ahead ``G_i = κ_g·(C(t* + Δs) − p_i)^`` of §2.4.3, m/s².

    ``p, look_point``: ``(..., N, 3)``; the caller computes the look-ahead point (Δs =
    ``lookahead_m`` along the centreline). Zero when ``p`` is on the point.
    """
    return params.kappa_g_mps2 * _unit(look_point - p)


def local_minimum(
    r: Array, w: Array, v: Array, params: AvoidanceParams, speed2: Array | None = None
) -> tuple[Array, Array]:
    """Local-minimum indicator of §2.4.3: ``λ_i = −(R_i + W_i)·v_i/(‖R_i + W_i‖‖v_i‖ + ε)``.

    ``r, w, v``: ``(..., N, 3)``; ``speed2``: ``‖v‖²`` if the caller has it. Returns
    ``(λ (..., N), trapped (..., N) bool = λ > λ_th)``:
    ``λ → 1`` when the repulsion points straight against the motion.
    """
    rw = r + w
    if speed2 is None:
        speed2 = np.einsum("...i,...i->...", v, v)
    nn = np.sqrt(np.einsum("...i,...i->...", rw, rw) * speed2)
    lam = -np.einsum("...i,...i->...", rw, v) / (nn + params.eps)
    return lam, lam > params.lambda_th


def nearest_distance(p: Array, centres: Array) -> Array:
    """Centre distance from each vehicle to its nearest obstacle, ``(..., N)`` m (inf if none).

    ``p``: ``(..., N, 3)``; ``centres``: ``(K, 3)`` or ``(..., K, 3)``.
    """
    if centres.shape[-2] == 0:
        return np.full(p.shape[:-1], np.inf)
    diff = p[..., :, None, :] - centres[..., None, :, :]
    return np.sqrt(np.min(np.sum(diff * diff, axis=-1), axis=-1))


def obstacle_density(p: Array, centres: Array, sigma_m: float = 5.0) -> Array:
    """§3.1.2 density ``ρ(x) = Σ_j exp(−‖x − c_j‖²/(2σ²))`` at each vehicle, ``(..., N)``.

    ``σ = 5`` m as printed. ``p``: ``(..., N, 3)``; ``centres``: ``(K, 3)`` or ``(..., K, 3)``.
    """
    diff = p[..., :, None, :] - centres[..., None, :, :]
    return np.sum(np.exp(-np.sum(diff * diff, axis=-1) / (2.0 * sigma_m**2)), axis=-1)


def field_weights(d_obs_m: Array, d_wall_m: Array, progress: Array | float, params: AvoidanceParams) -> Array:
    """``α_x = α_x^base·f_env(d_obs, d_wall)·f_task(t/T_total)`` of §2.4.4, ``(..., N, 5)``.

    ``d_obs_m, d_wall_m``: ``(..., N)`` m; ``progress``: ``t/T_total``, scalar or ``(..., N)``,
    clipped to [0, 1]. Columns in :data:`FIELDS` order (R, T, W, G, C). See the module docstring
    for ``f_env`` and ``f_task``.
    """
    d_obs = np.asarray(d_obs_m, dtype=float)
    prox = np.empty(d_obs.shape + (5,))
    near_obstacle = np.exp(np.maximum(d_obs, 0.0) * (-1.0 / params.env_length_m))
    prox[..., 0] = prox[..., 1] = prox[..., 4] = near_obstacle
    prox[..., 2] = np.exp(np.maximum(d_wall_m, 0.0) * (-1.0 / params.env_length_m))
    prox[..., 3] = 0.0
    base, base_e, s = params._weight_arrays
    if isinstance(progress, float) or np.ndim(progress) == 0:
        tau = min(max(float(progress), 0.0), 1.0)
    else:
        tau = np.minimum(np.maximum(np.asarray(progress, dtype=float), 0.0), 1.0)[..., None]
    return (base + base_e * prox) * np.maximum(1.0 + s * tau, 0.0)


class AvoidanceField(NamedTuple):
    """The §2.4.2–2.4.4 fields of every vehicle, each ``(..., N, 3)`` m/s² (``lam``, ``trapped``:
    ``(..., N)``; ``alpha``: ``(..., N, 5)``). ``t`` is after the local-minimum enhancement;
    ``f_avoid = α_r R + α_t T + α_w W + α_g G + α_c C``."""

    r: Array
    t: Array
    w: Array
    g: Array
    c: Array
    lam: Array
    trapped: Array
    alpha: Array
    f_avoid: Array


def avoidance_field(
    p: Array,
    v: Array,
    tgt_p: Array,
    mask: Mask,
    closest: Array,
    radius_m: Array,
    look_point: Array,
    r_nb: Array,
    t_nb: Array,
    adjacency: Array,
    d_obs_m: Array,
    progress: Array | float,
    params: AvoidanceParams,
    tgt_v: Array | None = None,
) -> AvoidanceField:
    """Hybrid avoidance field ``F_avoid`` of §2.4.4 with all of its parts.

    Shapes: ``p, v, closest, look_point, r_nb, t_nb`` ``(..., N, 3)``; ``tgt_p`` ``(..., N, M, 3)``
    and ``mask`` ``(..., N, M)`` (repelling targets); ``radius_m, d_obs_m`` ``(..., N)``;
    ``adjacency`` ``(..., N, N)``; ``progress`` scalar or ``(..., N)``. ``r_nb, t_nb`` are what
    the neighbours broadcast (e.g. the previous tick's ``r`` and ``t``). ``tgt_v``: the targets'
    velocities ``(..., N, M, 3)``, which ``T`` turns relative to (None: every target still).
    """
    away, d = _geometry(p, tgt_p)
    v_rel = None if tgt_v is None else v[..., None, :] - tgt_v
    return field_from_geometry(
        away,
        d,
        p,
        v,
        mask,
        closest,
        radius_m,
        look_point,
        r_nb,
        t_nb,
        adjacency,
        d_obs_m,
        progress,
        params,
        v_rel=v_rel,
    )


def field_from_geometry(
    away: Array,
    d: Array,
    p: Array,
    v: Array,
    mask: Mask,
    closest: Array,
    radius_m: Array,
    look_point: Array,
    r_nb: Array,
    t_nb: Array,
    adjacency: Array,
    d_obs_m: Array,
    progress: Array | float,
    params: AvoidanceParams,
    d_tunnel: Array | None = None,
    speed2: Array | None = None,
    speed: Array | None = None,
    d_wall: Array | None = None,
    wall_ratio: Array | None = None,
    v_rel: Array | None = None,
) -> AvoidanceField:
    """:func:`avoidance_field` from precomputed ``away = p_i − p_j``, ``d = ‖away‖`` and
    (optionally) ``d_tunnel = ‖p − C(t*)‖``, ``speed2 = ‖v‖²``, ``speed = ‖v‖`` and
    ``d_wall = R(t*) − d_tunnel``; ``wall_ratio``: ``W``'s ``d_tunnel/R(t*)`` (clipped to [0, 1])
    when the caller measures the wall otherwise (default from ``d_tunnel``); ``v_rel``: ``v_i − v_j``
    of every target ``(..., N, M, 3)``, which ``T`` turns with ``rotation_velocity="relative"``
    (None: ``v_i`` for every target, the printed field)."""
    r, close = _repulsion_from(away, d, mask, params)
    if v_rel is not None and params.rotation_velocity == "relative":
        t = _rotational_relative(away, d, v_rel, close, params)
    else:
        t = _rotational_from(away, d, v, close, params, speed2, speed)
    if d_tunnel is None:
        d_tunnel = _norm(closest - p)
    w = _wall_from(closest - p, d_tunnel, radius_m, params, wall_ratio)
    g = lookahead(p, look_point, params)
    if np.count_nonzero(r_nb) or np.count_nonzero(t_nb):
        c = per_swarm(cooperative(r_nb, t_nb, adjacency), (r_nb != 0.0) | (t_nb != 0.0), 0.0)
    else:  # nobody broadcast a field: C = 0 (the common case away from obstacles)
        c = np.zeros(r_nb.shape)
    lam, trapped = local_minimum(r, w, v, params, speed2)
    if np.count_nonzero(trapped):
        t = np.where(trapped[..., None], params.mu_local * t, t)
    if d_wall is None:
        d_wall = radius_m - d_tunnel
    alpha = field_weights(d_obs_m, d_wall, progress, params)
    # f = α_r R + α_t T + α_w W + α_g G + α_c C: one product, then a sum over the FIELDS axis
    # (numpy adds the five slices in order, as the written-out sum would).
    terms = np.empty(alpha.shape + (3,))
    for x, field in enumerate((r, t, w, g, c)):
        terms[..., x, :] = field
    terms *= alpha[..., None]
    return AvoidanceField(r, t, w, g, c, lam, trapped, alpha, terms.sum(axis=-2))


def optical_flow_force(of: Array, f_avoid: Array, params: AvoidanceParams) -> Array:
    """``F_OF = k_OF·OF_i + F_avoid`` of §2.4.4, ``(..., N, 3)`` m/s²."""
    return params.k_of * of + f_avoid
