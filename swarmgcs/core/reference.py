"""A speed-limited reference for point-to-point flight (issue 11, item 5): staging, the finish.

Each vehicle's reference point moves on the straight segment from where it started to its
target with a trapezoidal speed profile: it ramps up at ``accel_mps2`` to ``speed_mps``, cruises
and brakes at ``accel_mps2`` so that it stops exactly on the target, never past it (the discrete
stopping distance, as :func:`swarmgcs.core.formation.leader_reference_step` does for the
leader). The vehicles then *track* ``(p_ref, v_ref)`` with the AETIPC law, as the formation phase
does, instead of flying at a step of the target (which, on ArduPilot's open-loop acceleration
with its 5 m/s³ jerk limit, swung ±11 m about the landing points; docs/decisions.md).

Choice: all vehicles arrive together. One speed profile over the longest leg sets the fraction
``λ(t)`` of the way every vehicle has come; each vehicle's speed and acceleration limits are
scaled by its distance over the longest, so the shorter legs fly slower (never faster than the
limits). The phase ends when the last vehicle arrives either way, so arriving together costs no
time; the shorter legs fly slower (smaller tracking errors, less drag); and the swarm's shape
moves on the straight line from the start configuration to the target one (two vehicles'
relative offset goes straight from its start value to its target value), instead of early
arrivals hovering in the way of neighbours still flying. ``together=False`` gives each vehicle
its own pace at the full limits.

Pure and vectorised: ``(N, 3)`` / ``(N,)`` arrays, no I/O, no clock, state in → state out.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Legs shorter than this are no leg: the reference sits on the target from the start.
_MIN_LENGTH_M = 1e-9
#: The tick that comes this close to the target lands on it (floating-point rounding).
_SNAP_M = 1e-9


class SegmentPlan(NamedTuple):
    """The constants of one fly-to, per vehicle ``(N, ·)``."""

    start_m: Array  #: ``(N, 3)`` where each reference starts
    target_m: Array  #: ``(N, 3)`` where it stops
    direction: Array  #: ``(N, 3)`` unit vector start → target (zero for a zero-length leg)
    length_m: Array  #: ``(N,)`` the leg's length
    speed_mps: Array  #: ``(N,)`` each reference's speed limit
    accel_mps2: Array  #: ``(N,)`` each reference's acceleration (and braking) limit


class SegmentState(NamedTuple):
    """How far along its leg each reference is ``(N,)`` (m) and how fast it moves (m/s)."""

    s_m: Array
    speed_mps: Array


def segment_plan(
    start_m: ArrayLike,
    target_m: ArrayLike,
    speed_mps: float | ArrayLike,
    accel_mps2: float | ArrayLike,
    together: bool = True,
) -> SegmentPlan:
    """The plan from ``start_m`` to ``target_m`` ``(N, 3)`` at ``speed_mps`` and ``accel_mps2``.

    ``together``: scale each vehicle's limits by its leg over the longest, so that all arrive at
    once (the module's Choice); else every vehicle flies at the full limits (its own pace).
    """
    start = np.array(start_m, dtype=float, ndmin=2)
    target = np.broadcast_to(np.asarray(target_m, float), start.shape).copy()
    delta = target - start
    length = np.sqrt(np.einsum("ni,ni->n", delta, delta))
    leg = length > _MIN_LENGTH_M
    direction = np.where(leg[:, None], delta / np.where(leg, length, 1.0)[:, None], 0.0)
    length = np.where(leg, length, 0.0)
    speed = np.broadcast_to(np.asarray(speed_mps, float), length.shape).astype(float)
    accel = np.broadcast_to(np.asarray(accel_mps2, float), length.shape).astype(float)
    if (speed <= 0.0).any() or (accel <= 0.0).any():
        raise ValueError("segment_plan: speed_mps and accel_mps2 must be > 0")
    if together and leg.any():
        scale = length / length.max()
        # A zero-length leg keeps positive limits (it never moves): no division by zero.
        scale = np.where(leg, scale, 1.0)
        speed = speed * scale
        accel = accel * scale
    return SegmentPlan(start, target, direction, length, speed, accel)


def segment_init(plan: SegmentPlan) -> SegmentState:
    """Every reference at its start, at rest."""
    n = plan.length_m.shape[0]
    return SegmentState(np.zeros(n), np.zeros(n))


def segment_step(state: SegmentState, plan: SegmentPlan, dt_s: float) -> tuple[SegmentState, Array, Array]:
    """Advance every reference by one tick ``dt_s``; returns the new state, ``p_ref`` and
    ``v_ref`` ``(N, 3)`` at the end of the tick.

    The speed moves by at most ``accel·Δt`` toward the speed limit, never above the largest
    speed that still stops on the target when it then falls by ``accel·Δt`` per tick
    (:func:`stopping_speed_mps`, the exact discrete stopping distance), and the point advances
    by it. The last tick lands exactly on the target (the cap is then the remaining distance
    over ``Δt``); the reference then rests there. ``v_ref`` is the tick's displacement over
    ``Δt``, so ``p_ref`` is the sum of ``v_ref·Δt`` and the speed never rises or falls by more
    than ``accel·Δt`` a tick.
    """
    a = plan.accel_mps2
    remaining = np.maximum(plan.length_m - state.s_m, 0.0)
    target = np.minimum(plan.speed_mps, stopping_speed_mps(remaining, a, dt_s))
    dv = np.clip(target - state.speed_mps, -a * dt_s, a * dt_s)
    speed = np.maximum(state.speed_mps + dv, 0.0)
    s = state.s_m + speed * dt_s
    arrived = s >= plan.length_m - _SNAP_M  # rounding: the last tick lands within 1 nm
    s = np.where(arrived, plan.length_m, s)
    moved = (s - state.s_m) / dt_s  # the speed, but for the rounding on the last tick
    speed = np.where(arrived, 0.0, speed)
    p_ref = np.where(arrived[:, None], plan.target_m, plan.start_m + plan.direction * s[:, None])
    v_ref = plan.direction * moved[:, None]
    return SegmentState(s, speed), p_ref, v_ref


def stopping_speed_mps(remaining_m: Array, accel_mps2: Array, dt_s: float) -> Array:
    """The largest speed ``v`` at which a point can advance ``v·Δt`` this tick and still stop
    within ``remaining_m`` when its speed then falls by ``a·Δt`` a tick (``(N,)``).

    With ``x = v/(a·Δt)`` and ``m = ⌊x⌋`` the distance is ``a·Δt²·((m+1)·x − m(m+1)/2)``
    (this tick, then ``m`` ticks at ``v − j·a·Δt``), continuous and increasing in ``x``; it is
    inverted exactly. (The continuous ``v²/(2a) + v·Δt/2`` of
    :func:`~swarmgcs.core.formation.leader_reference_step` is up to ``a·Δt²/8`` short, which
    leaves a little too much speed for the last tick.) Below one tick's braking (``m = 0``) it is
    ``remaining/Δt``: the last tick lands on the target.
    """
    unit = accel_mps2 * dt_s * dt_s
    u = remaining_m / unit
    m = np.floor((np.sqrt(8.0 * u + 1.0) - 1.0) / 2.0)
    m = np.where(m * (m + 1.0) / 2.0 > u, m - 1.0, m)  # rounding in the square root
    m = np.where((m + 1.0) * (m + 2.0) / 2.0 <= u, m + 1.0, m)
    x = (u + m * (m + 1.0) / 2.0) / (m + 1.0)
    return x * accel_mps2 * dt_s


def segment_arrived(state: SegmentState, plan: SegmentPlan) -> NDArray[np.bool_]:
    """Which references have reached their target ``(N,)``."""
    return state.s_m >= plan.length_m


def segment_duration_s(plan: SegmentPlan, dt_s: float) -> float:
    """When the last reference reaches its target (s), an upper bound: the continuous
    trapezoid's (or triangle's) time ``d/v + v/a`` (``2·√(d/a)`` when it never cruises) of the
    slowest leg, plus the discrete profile's lag (its braking ends on whole ticks: at most ``3·Δt``
    more; tests/test_reference.py checks it)."""
    d, v, a = plan.length_m, plan.speed_mps, plan.accel_mps2
    cruises = d >= v * v / a
    t = np.where(cruises, d / v + v / a, 2.0 * np.sqrt(d / a))
    t = np.where(d > 0.0, t, 0.0)
    return float(t.max()) + 3.0 * dt_s if t.size and float(t.max()) > 0.0 else 0.0
