"""Autopilot-agnostic guidance laws: what acceleration a flight mode asks of the point mass.

All vectors are mission-frame 3-tuples (m, m/s, m/s²; z up). Plain floats, not numpy: these
run per vehicle per step and 3-vectors are cheaper as tuples. The gains are the emulator's
(a critically-damped-ish PD, ζ≈0.7), not an autopilot's; seen from outside only the resulting
speeds and times matter, and those come from the autopilots' parameters (climb/land speeds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec = tuple[float, float, float]

#: Position gain (1/s) of position hold/track. Reason: with KV below, ζ = 0.71, settling ~4 s.
KP_POS_PER_S = 1.0
#: Velocity gain (1/s). Reason: KV = 2·KP gives ζ = 1/√2 for the PD on a point mass.
KV_VEL_PER_S = 2.0
#: Velocity gain (1/s) of climbs and descents at a set speed: tight enough to reach the speed
#: within ~1 s, like a multicopter's vertical velocity loop.
KV_VERTICAL_PER_S = 3.0
#: Fraction of the acceleration limit the speed shaping plans to brake with, leaving the rest
#: to the velocity loop so it stops without overshoot (reason: with KV_VERTICAL_PER_S the loop
#: lags ~0.3 s; planning at half the limit keeps the overshoot under 5 cm).
SHAPING_DECEL_FRACTION = 0.5


def vec3(seq) -> Vec:  # noqa: ANN001 - any 3-sequence of numbers (tuple, ndarray)
    """A 3-sequence of numbers as a float 3-tuple."""
    return (float(seq[0]), float(seq[1]), float(seq[2]))


def add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(a: Vec, k: float) -> Vec:
    return (a[0] * k, a[1] * k, a[2] * k)


def clip_norm(a: Vec, limit: float) -> Vec:
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    return a if n <= limit or n == 0.0 else scale(a, limit / n)


def clip_xy(a: Vec, limit: float) -> Vec:
    n = math.hypot(a[0], a[1])
    if n <= limit or n == 0.0:
        return a
    k = limit / n
    return (a[0] * k, a[1] * k, a[2])


def sqrt_speed(err_m: float, a_mps2: float, v_max_mps: float) -> float:
    """Speed toward a target that lets a constant deceleration ``a`` stop on it (ArduPilot's
    ``sqrt_controller`` shape, linear near zero), capped at ``v_max``."""
    e = abs(err_m)
    a_mps2 = a_mps2 * SHAPING_DECEL_FRACTION
    v = min(v_max_mps, math.sqrt(2.0 * a_mps2 * e) if e > 0.05 else a_mps2 * e / math.sqrt(0.1 * a_mps2))
    return math.copysign(v, err_m)


@dataclass(frozen=True)
class Limits:
    """Speed and acceleration limits of a mode (m/s, m/s²)."""

    v_xy_mps: float
    v_up_mps: float
    v_down_mps: float
    a_xy_mps2: float
    a_z_mps2: float


def to_point(p: Vec, v: Vec, target: Vec, lim: Limits) -> Vec:
    """Fly to / hold ``target`` with shaped speed per axis group; returns the acceleration."""
    e = sub(target, p)
    exy = math.hypot(e[0], e[1])
    if exy > 1e-9:
        s = sqrt_speed(exy, lim.a_xy_mps2, lim.v_xy_mps) / exy
        vdx, vdy = e[0] * s, e[1] * s
    else:
        vdx = vdy = 0.0
    vdz = sqrt_speed(e[2], lim.a_z_mps2, lim.v_up_mps if e[2] > 0 else lim.v_down_mps)
    ax = KV_VERTICAL_PER_S * (vdx - v[0])
    ay = KV_VERTICAL_PER_S * (vdy - v[1])
    az = KV_VERTICAL_PER_S * (vdz - v[2])
    a = clip_xy((ax, ay, az), lim.a_xy_mps2)
    return (a[0], a[1], max(-lim.a_z_mps2, min(lim.a_z_mps2, a[2])))


def track(
    p: Vec,
    v: Vec,
    pos: Vec | None,
    vel: Vec | None,
    acc: Vec | None,
    kp_xy: float = KP_POS_PER_S,
    kv_xy: float = KV_VEL_PER_S,
) -> Vec:
    """Track an offboard/guided setpoint: any of position, velocity feed-forward, acceleration
    feed-forward. Acceleration alone is passed through unchanged (the point mass)."""
    a = acc if acc is not None else (0.0, 0.0, 0.0)
    if pos is None and vel is None:
        return a
    vd = vel if vel is not None else (0.0, 0.0, 0.0)
    if pos is not None:
        e = sub(pos, p)
        vd = (vd[0] + kp_xy * e[0], vd[1] + kp_xy * e[1], vd[2] + KP_POS_PER_S * e[2])
    return (
        a[0] + kv_xy * (vd[0] - v[0]),
        a[1] + kv_xy * (vd[1] - v[1]),
        a[2] + KV_VEL_PER_S * (vd[2] - v[2]),
    )


def descend(p: Vec, v: Vec, hold_xy: tuple[float, float], speed_mps: float, lim: Limits) -> Vec:
    """Hold horizontal position and descend at ``speed_mps`` (landing, PX4's no-RC descend)."""
    h = to_point(p, v, (hold_xy[0], hold_xy[1], p[2]), lim)
    az = KV_VERTICAL_PER_S * (-speed_mps - v[2])
    return (h[0], h[1], max(-lim.a_z_mps2, min(lim.a_z_mps2, az)))


def brake(v: Vec, gain_per_s: float, a_limit_mps2: float) -> Vec:
    """Velocity to zero with a P law (ArduPilot's stop after GUID_TIMEOUT)."""
    return clip_norm(scale(v, -gain_per_s), a_limit_mps2)
