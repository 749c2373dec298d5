"""Vehicle dynamics shared by the simulator, the bench and the emulator.

All arrays are ``(..., N, 3)`` in the mission frame; positions in m, velocities in m/s,
accelerations in m/s². The acceleration is the net (kinematic) acceleration: the autopilot
compensates gravity, as PX4 and ArduPilot do for an acceleration setpoint.

Two plants: the article's discrete point mass (§2.1, :func:`point_mass_step`) and the
identified plant of an autopilot answering acceleration setpoints (:class:`PlantModel`,
:func:`plant_step`): pure delay, rate (jerk) limit, first-order lag (or, per axis, a second-order
response), gain, bias, tilt limit and drag (visible, or hidden by the autopilot's loops but
still spent inside its tilt limit), the model ``sysid.py`` fits to real SITL
(``../shared/reference/real-sitl/``), extended where the recordings need it. The fitted
models are in :mod:`swarmgcs.core.plant_models`; the point mass is the model with every
embellishment off (:data:`IDEAL`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import NamedTuple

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


def predict_held(
    p: Array,
    v: Array,
    t_from_s: float | Array,
    t_to_s: float | Array,
    cmd_times_s: Array,
    cmd_accels: Array,
    delay_s: float | Array,
    v_max_mps: float,
    extra_mps2: Array | float = 0.0,
) -> tuple[Array, Array]:
    """Carry each vehicle's state measured at ``t_from_s`` to ``t_to_s`` under the setpoints it
    holds meanwhile (a Smith predictor; not in the article, whose simulation has no latency).

    ``p, v``: ``(N, 3)`` (or one vehicle's ``(3,)``); ``t_from_s``, ``t_to_s``, ``delay_s``:
    scalars or ``(N,)``. ``cmd_times_s`` ``(N, K)`` (``(K,)``) ascending send times per vehicle,
    ``-inf`` for slots not used yet, and ``cmd_accels`` ``(N, K, 3)`` (``(K, 3)``) the setpoints;
    each reaches the vehicle ``delay_s`` after it was sent and is held until the next one
    arrives. Exact for the point mass of §2.1 while the speed limit is not reached (then it is
    applied at each breakpoint). Vectorised over the vehicles: one pass per setpoint that
    arrives inside the window (usually one or two), not one call per vehicle. ``extra_mps2``
    (``(N, 3)`` or scalar) is added to what each vehicle holds: the disturbance observer's
    estimate of what the plant adds of its own (drag, bias, wind; issue 11).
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
    extra = np.broadcast_to(np.asarray(extra_mps2, float), (n, 3)) if np.ndim(extra_mps2) else float(extra_mps2)
    t = t_from.copy()
    active = t < t_to - 1e-12
    while active.any():
        a = np.where((k >= 0)[:, None], accels[rows, np.maximum(k, 0)] if k_len else 0.0, 0.0) + extra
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


# -- the identified plant ------------------------------------------------------------------

Vec3 = tuple[float, float, float]

#: Standard gravity (m/s²): the tilt limit is a horizontal acceleration of g·tan(tilt).
GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class PlantModel:
    """How an autopilot's vehicle answers an acceleration setpoint, per mission axis (x, y, z up).

    ``u`` (the setpoint held) → delayed by ``delay_s`` → rate-limited to ``jerk_mps3`` (inf:
    none) → first-order lag ``tau_s`` → ``gain·(·) + bias_mps2`` is the thrust-side acceleration,
    its horizontal part limited to ``g·tan(tilt_max_deg)`` and its vertical part to
    ``[−a_down_max, a_up_max]``; the vehicle then accelerates by that minus the drag on its
    air-relative velocity ``w = v − wind``: ``drag_per_s·w + drag_quad_per_m·w·|w|`` per axis.
    ``v_max_mps`` caps the speed (the article's §2.1 projection; inf for a real autopilot, whose
    acceleration feed-forward has no speed limit). Horizontal axes must be equal (the mission
    frame's x can point anywhere). Arrays are built once per model (:attr:`arrays`).

    Optional extensions (all off by default, so older models are unchanged):

    * ``wn_rad_s`` > 0 on an axis replaces that axis's first-order lag by the second-order
      response ``ÿ + 2ζωₙẏ + ωₙ²y = ωₙ²r`` (natural frequency ``wn_rad_s``, damping ``zeta``;
      unit DC gain, overshoot ``exp(−ζπ/√(1−ζ²))`` for ζ < 1), discretised exactly for a held
      input. ``tau_s`` then keeps its meaning for the users of a first-order latency (the
      emulator's lead, the observer's nominal model): the best first-order fit of that axis.
    * ``jerk_overspeed_up_mps`` / ``jerk_overspeed_down_mps``: above these climb / sink speeds
      the vertical jerk limit is raised by ``2·|v_z|/limit`` (ArduPilot's position controller
      does so with its target speed; the plant uses the vehicle's velocity).
    * ``hidden_drag_per_s`` / ``hidden_drag_quad_per_m``: drag the autopilot's own loops cancel
      (GUIDED with GUID_OPTIONS 0 tracks a kinematic target): the vehicle does not show it, but
      the thrust that fights it counts against the tilt limit, so at speed less of the
      command is left before the limit bites.
    """

    name: str
    delay_s: Vec3 = (0.0, 0.0, 0.0)
    jerk_mps3: Vec3 = (math.inf, math.inf, math.inf)
    tau_s: Vec3 = (0.0, 0.0, 0.0)
    gain: Vec3 = (1.0, 1.0, 1.0)
    drag_per_s: Vec3 = (0.0, 0.0, 0.0)
    drag_quad_per_m: Vec3 = (0.0, 0.0, 0.0)
    bias_mps2: Vec3 = (0.0, 0.0, 0.0)
    tilt_max_deg: float = 90.0  #: 90: no tilt limit
    a_up_max_mps2: float = math.inf
    a_down_max_mps2: float = math.inf
    v_max_mps: float = math.inf
    a_max_mps2: float = math.inf  #: §2.1's sat(a, a_max) on the command (the ideal plant only)
    wn_rad_s: Vec3 = (0.0, 0.0, 0.0)  #: second-order natural frequency per axis (0: first-order lag)
    zeta: Vec3 = (1.0, 1.0, 1.0)  #: second-order damping ratio per axis (where ``wn_rad_s`` > 0)
    hidden_drag_per_s: Vec3 = (0.0, 0.0, 0.0)  #: drag cancelled by the autopilot, inside the tilt limit
    hidden_drag_quad_per_m: Vec3 = (0.0, 0.0, 0.0)
    #: Vertical climb / sink speeds (m/s) above which the vertical jerk limit grows with the
    #: speed, ×2·|v_z|/limit (ArduPilot's ``calculate_overspeed_gain``; inf: never)
    jerk_overspeed_up_mps: float = math.inf
    jerk_overspeed_down_mps: float = math.inf

    def __post_init__(self) -> None:
        for name in (
            "delay_s",
            "jerk_mps3",
            "tau_s",
            "gain",
            "drag_per_s",
            "drag_quad_per_m",
            "wn_rad_s",
            "zeta",
            "hidden_drag_per_s",
            "hidden_drag_quad_per_m",
        ):
            x = getattr(self, name)
            if len(x) != 3 or x[0] != x[1]:
                raise ValueError(f"{name}: give 3 values with x = y (horizontal is isotropic), got {x}")
            if name != "gain" and min(x) < 0.0:
                raise ValueError(f"{name}: must be >= 0, got {x}")
        if any(w > 0.0 and z <= 0.0 for w, z in zip(self.wn_rad_s, self.zeta, strict=True)):
            raise ValueError(f"zeta: must be > 0 where wn_rad_s > 0, got {self.zeta}")

    @cached_property
    def arrays(self) -> PlantArrays:
        tilt = math.radians(min(self.tilt_max_deg, 90.0))
        a_xy = math.inf if tilt >= math.pi / 2 - 1e-9 else GRAVITY_MPS2 * math.tan(tilt)
        return PlantArrays(
            np.array(self.delay_s, float),
            np.array(self.jerk_mps3, float),
            np.array(self.tau_s, float),
            np.array(self.gain, float),
            np.array(self.drag_per_s, float),
            np.array(self.drag_quad_per_m, float),
            np.array(self.bias_mps2, float),
            a_xy,
            any(j < math.inf for j in self.jerk_mps3),
            any(d > 0.0 for d in self.drag_quad_per_m),
            np.array(self.wn_rad_s, float),
            np.array(self.zeta, float),
            np.array(self.hidden_drag_per_s, float),
            np.array(self.hidden_drag_quad_per_m, float),
            any(w > 0.0 for w in self.wn_rad_s),
            any(d > 0.0 for d in self.hidden_drag_per_s + self.hidden_drag_quad_per_m),
        )

    def response_coefficients(self, dt_s: float) -> tuple[Array, Array, Array, Array, Array, Array]:
        """The per-axis update of the lag stage over one step of ``dt_s`` with the input held:
        ``y' = f11·y + f12·ẏ + g1·r``, ``ẏ' = f21·y + f22·ẏ + g2·r``; returns
        ``(f11, f12, f21, f22, g1, g2)``, each ``(3,)``. Exact (the matrix exponential of
        ``[[0, 1], [−ωₙ², −2ζωₙ]]``) on second-order axes; the first-order lag (``ẏ`` ≡ 0) on
        the others. Cached per step length."""
        return _response_coefficients(self, float(dt_s))

    def delay_steps(self, dt_s: float) -> NDArray[np.int64]:
        """The delay of each axis in whole plant steps (the plant's resolution). Cached per step
        length: the emulator's physics step and the simulator's substeps ask every step."""
        return _delay_steps(self, float(dt_s))

    @property
    def is_ideal(self) -> bool:
        """No delay, lag, rate limit, drag or bias: the article's point mass."""
        a = self.arrays
        return (
            not a.delay.any()
            and not a.tau.any()
            and not a.has_jerk
            and bool((a.gain == 1.0).all())
            and not a.drag.any()
            and not a.has_quad
            and not a.bias.any()
            and not a.has_second
            and not a.has_hidden
        )


class PlantArrays(NamedTuple):
    delay: Array
    jerk: Array
    tau: Array
    gain: Array
    drag: Array
    drag_quad: Array
    bias: Array
    a_xy_max: float
    has_jerk: bool
    has_quad: bool
    wn: Array
    zeta: Array
    hidden_drag: Array
    hidden_drag_quad: Array
    has_second: bool
    has_hidden: bool


@lru_cache(maxsize=64)
def _delay_steps(model: PlantModel, dt_s: float) -> NDArray[np.int64]:
    return np.round(np.asarray(model.delay_s) / dt_s).astype(np.int64)


@lru_cache(maxsize=64)
def _response_coefficients(model: PlantModel, dt_s: float) -> tuple[Array, Array, Array, Array, Array, Array]:
    f11, f12, f21, f22, g1, g2 = (np.zeros(3) for _ in range(6))
    for i in range(3):
        wn, z, tau = model.wn_rad_s[i], model.zeta[i], model.tau_s[i]
        if wn > 0.0:
            # e^{At} = e^{st}[c·I + S·(A − sI)], s = −ζωₙ, q² = ωₙ²(ζ² − 1) (Cayley–Hamilton, 2×2).
            s, q2 = -z * wn, wn * wn * (z * z - 1.0)
            if q2 > 1e-12:
                q = math.sqrt(q2)
                c, sn = math.cosh(q * dt_s), math.sinh(q * dt_s) / q
            elif q2 < -1e-12:
                q = math.sqrt(-q2)
                c, sn = math.cos(q * dt_s), math.sin(q * dt_s) / q
            else:
                c, sn = 1.0, dt_s
            e = math.exp(s * dt_s)
            f11[i], f12[i] = e * (c + sn * z * wn), e * sn
            f21[i], f22[i] = -e * sn * wn * wn, e * (c - sn * z * wn)
            # A held input r is a fixed point at y = r, ẏ = 0: g = (I − Φ)·(1, 0).
            g1[i], g2[i] = 1.0 - f11[i], -f21[i]
        else:
            alpha = 1.0 - math.exp(-dt_s / tau) if tau > 0.0 else 1.0
            f11[i], g1[i] = 1.0 - alpha, alpha
    return f11, f12, f21, f22, g1, g2


class PlantState(NamedTuple):
    """One plant's memory, ``(..., N, ·)``: the vehicles' state and the command pipeline."""

    p: Array  #: positions (m)
    v: Array  #: velocities (m/s)
    queue: Array  #: ``(..., N, K, 3)`` the last K commands, newest first (the delay line)
    rate: Array  #: the delayed command after the rate limit (m/s²)
    lagged: Array  #: after the first-order lag (or the second-order response) (m/s²)
    #: d/dt of ``lagged`` on second-order axes (m/s³); None = 0 (a plant without one, or at rest)
    lagged_rate: Array | None = None


def plant_init(p: Array, v: Array, model: PlantModel, dt_s: float, u0: Array | None = None) -> PlantState:
    """A plant at ``p, v`` that has held ``u0`` (default 0) for ever."""
    p = np.array(p, dtype=float)
    v = np.array(v, dtype=float)
    k = int(model.delay_steps(dt_s).max()) + 1
    u = np.zeros_like(p) if u0 is None else np.broadcast_to(np.asarray(u0, float), p.shape).copy()
    queue = np.repeat(u[..., None, :], k, axis=-2)
    return PlantState(p, v, queue, u.copy(), u.copy(), np.zeros_like(u))


def plant_thrust(
    state: PlantState,
    model: PlantModel,
    u: Array,
    dt_s: float,
    wind_mps: Array | float = 0.0,
) -> tuple[PlantState, Array]:
    """Advance the command pipeline by one step under setpoint ``u``; returns the new state
    (``p, v`` unchanged) and the thrust-side acceleration (gain, bias and limits applied) the
    ground station sees: with a hidden drag, what is left of the limited thrust once that drag
    (at ``state.v`` in the air moving at ``wind_mps``) is fought."""
    a = model.arrays
    q = state.queue
    if q.shape[-2] > 1:
        q = np.concatenate((np.asarray(u, float)[..., None, :], q[..., :-1, :]), axis=-2)
        nd = model.delay_steps(dt_s)
        ud = np.stack([q[..., nd[i], i] for i in range(3)], axis=-1)
    else:
        q = np.asarray(u, float)[..., None, :].copy()
        ud = q[..., 0, :]
    if a.has_jerk:
        step = a.jerk * dt_s
        if model.jerk_overspeed_up_mps < math.inf or model.jerk_overspeed_down_mps < math.inf:
            vz = state.v[..., 2]
            over = np.maximum(2.0 * vz / model.jerk_overspeed_up_mps, -2.0 * vz / model.jerk_overspeed_down_mps)
            gain_z = np.where(over > 2.0, over, 1.0)  # ×1 up to the limit, then 2·|v|/limit (≥ 2)
            step = np.concatenate((np.broadcast_to(step[:2], vz.shape + (2,)), (step[2] * gain_z)[..., None]), axis=-1)
        rate = state.rate + np.clip(ud - state.rate, -step, step)
    else:
        rate = ud
    lagged_rate = state.lagged_rate
    if a.has_second:
        f11, f12, f21, f22, g1, g2 = model.response_coefficients(dt_s)
        y = state.lagged
        yd = np.zeros_like(y) if lagged_rate is None else lagged_rate
        lagged = f11 * y + f12 * yd + g1 * rate
        lagged_rate = f21 * y + f22 * yd + g2 * rate
    elif a.tau.any():
        alpha = model.response_coefficients(dt_s)[4]  # 1 − e^{−Δt/τ} per axis, 1 without a lag
        lagged = state.lagged + (rate - state.lagged) * alpha
    else:
        lagged = rate
    thrust = a.gain * lagged + a.bias
    hidden = None
    if a.has_hidden:
        w = state.v - wind_mps
        hidden = a.hidden_drag * w + a.hidden_drag_quad * w * np.abs(w)
        thrust = thrust + hidden
    if a.a_xy_max < math.inf:
        h = np.hypot(thrust[..., 0], thrust[..., 1])
        scale = np.minimum(1.0, a.a_xy_max / np.maximum(h, 1e-12))
        thrust = np.concatenate((thrust[..., :2] * scale[..., None], thrust[..., 2:]), axis=-1)
    if model.a_up_max_mps2 < math.inf or model.a_down_max_mps2 < math.inf:
        z = np.clip(thrust[..., 2], -model.a_down_max_mps2, model.a_up_max_mps2)
        thrust = np.concatenate((thrust[..., :2], z[..., None]), axis=-1)
    if model.a_max_mps2 < math.inf:
        thrust = saturate(thrust, model.a_max_mps2)
    if hidden is not None:
        thrust = thrust - hidden
    return PlantState(state.p, state.v, q, rate, lagged, lagged_rate), thrust


def plant_drag(model: PlantModel, v: Array, wind_mps: Array | float = 0.0) -> Array:
    """The drag deceleration (m/s², along the air-relative velocity) of the model at ``v``."""
    a = model.arrays
    w = v - wind_mps
    drag = a.drag * w
    if a.has_quad:
        drag = drag + a.drag_quad * w * np.abs(w)
    return drag


def plant_step(
    state: PlantState,
    model: PlantModel,
    u: Array,
    dt_s: float,
    wind_mps: Array | float = 0.0,
    extra_mps2: Array | float = 0.0,
) -> tuple[PlantState, Array]:
    """One step of the identified plant under setpoint ``u`` ``(..., N, 3)``; returns the new
    state and the acceleration the vehicles had over the step.

    ``wind_mps`` (broadcastable to ``v``) moves the air the drag acts against; ``extra_mps2``
    adds any other acceleration (gravity with the motors off, a disturbance). Integration is
    the article's (§2.1): ``p += v·Δt``, then ``v += a·Δt``, speed-limited to ``v_max_mps``.
    """
    state, thrust = plant_thrust(state, model, u, dt_s, wind_mps)
    acc = thrust - plant_drag(model, state.v, wind_mps) + extra_mps2
    p = state.p + state.v * dt_s
    v = state.v + acc * dt_s
    if model.v_max_mps < math.inf:
        v = saturate(v, model.v_max_mps)
    return state._replace(p=p, v=v), acc
