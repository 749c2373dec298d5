"""Fit a :class:`~swarmgcs.core.dynamics.PlantModel` to a flight: acceleration setpoints sent,
LOCAL_POSITION_NED received (issue 11).

The method is ``sysid.py``'s (``../shared/reference/real-sitl/sysid.py``: ``Data``,
``clock_map``, ``simulate``, ``fit_lag``), ported and generalised from its scripted step runs to
any flight:

* **Time base.** Everything is fitted on a 100 Hz grid of the vehicle's own time
  (``time_boot_ms`` of LOCAL_POSITION_NED) where the samples carry it; setpoint send times are
  mapped onto it with the lower envelope of ``t_receive − t_vehicle`` in 1 s bins (sysid's
  ``clock_map``). Without vehicle times, receive time is the time base. A reboot (vehicle time
  jumping back) starts a new series; samples may come unsorted or duplicated.
* **Measured acceleration** = zero-phase Gaussian-smoothed (σ 0.04 s) d/dt of the velocity
  interpolated onto the grid; the model output and the velocity get the same smoothing.
* **Windows.** Only stretches where acceleration setpoints are being streamed are used: a
  setpoint counts if its type_mask uses the acceleration (bits 6–8 clear, force bit 9 clear) in a
  NED-aligned local frame (``MAV_FRAME_LOCAL_NED``/``LOCAL_OFFSET_NED``); a window ends at a gap
  longer than ``max_gap_s``, at any other setpoint, at a telemetry gap, or outside the caller's
  ``active`` intervals (e.g. armed and in the air; a recording's runs, each with the axes it
  excites). The ``burn_in_s`` before each interval (if streamed) only primes the model.
* **Model** per axis: ``a = gain·lag_τ(rate_J(delay_d(u))) − drag·v − quad·v|v| + c`` — a grid
  over delay (0–0.30 s, the grid step), rate (jerk) limit (none or 1.5–40 m/s³) and τ, least
  squares for gain, drag (and the quadratic drag, horizontal) and the intercept at every grid
  point, with one intercept per window and axis (wind, estimator drift, PX4's hover-thrust
  estimate moving between runs; the vertical bias is their mean). Horizontal N and E share one
  fit (the plant is isotropic), each axis weighted by the inverse of its residual variance when
  fitted alone (PX4's E estimate is 3× noisier than N's); the fits alone are kept too.
* **Excitation.** A window is fitted only on the axes it excites where that is known: a
  recording's step run on its own axis. The other axes there carry a zero command, so they fit
  only drag to estimator noise: on px4-sih-1.16 they pulled the joint fit to gain 0.96, drag
  0.93, where sysid's N fit is 1.03, 1.08.
* **Model choice.** The rate limit is kept only if it lowers the residual by more than
  ``jerk_gain`` (1 %), the quadratic drag only if it lowers it by more than ``quad_gain`` (5 %) with
  both drag terms ≥ 0; a negative linear drag is refitted as none.

The returned :class:`PlantModel` is in the mission frame (z up): gain, delay, τ, rate limit and
drag carry over; the NED vertical bias (+ = sinks) changes sign. Limits (tilt, climb) are not
fitted: they stay unlimited.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import convolve1d
from scipy.signal import lfilter

from swarmgcs.core.dynamics import PlantModel

Array = NDArray[np.float64]

DT_S = 0.01  #: the fitting grid (s), sysid's 100 Hz
SMOOTH_S = 0.04  #: σ of the zero-phase Gaussian on d/dt v (sysid's SMOOTH_S)
DELAY_GRID_S = np.round(np.arange(0.0, 0.305, DT_S), 3)
TAU_GRID_S = np.array(
    [
        0.005,
        0.01,
        0.02,
        0.03,
        0.04,
        0.05,
        0.06,
        0.07,
        0.08,
        0.09,
        0.1,
        0.11,
        0.12,
        0.14,
        0.16,
        0.18,
        0.2,
        0.22,
        0.25,
        0.27,
        0.3,
        0.33,
        0.36,
        0.4,
        0.45,
        0.5,
        0.65,
        0.8,
        1.0,
    ]
)
JERK_GRID_MPS3 = np.array([np.inf, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0, 40.0])

#: the axes (NED indices) of each fit group: N and E jointly, or one axis alone
GROUP_AXES = {"horizontal": (0, 1), "vertical": (2,), "N": (0,), "E": (1,), "D": (2,)}

#: SET_POSITION_TARGET_LOCAL_NED type_mask bits
_ACCEL_BITS = 0x1C0
_FORCE_BIT = 0x200
#: MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED: afx/afy/afz are N/E/D
NED_FRAMES = (1, 7)


def accel_used(type_mask: ArrayLike, frame: ArrayLike | None = None) -> NDArray[np.bool_]:
    """Which setpoints command an acceleration in N/E/D (bits 6–8 and 9 clear, NED frame)."""
    m = np.asarray(type_mask, dtype=np.int64)
    ok = ((m & _ACCEL_BITS) == 0) & ((m & _FORCE_BIT) == 0)
    if frame is not None:
        ok &= np.isin(np.asarray(frame, dtype=np.int64), NED_FRAMES)
    return ok


# -- inputs --------------------------------------------------------------------------------------


@dataclass
class Series:
    """One vehicle's flight (one boot). Times in s; arrays NED.

    ``sp_t``: setpoint send times (receive-time clock); ``sp_a`` ``(K, 3)``; ``sp_ok``: the
    setpoint commands an acceleration (:func:`accel_used`; default all). ``lp_t``: telemetry
    receive times, ``lp_boot``: its vehicle times (``None``/NaN: none), ``lp_p``, ``lp_v``
    ``(M, 3)``. ``active``: ``[(t0, t1)]`` receive-time intervals the fit may use (``None``: all).
    """

    sp_t: Array
    sp_a: Array
    lp_t: Array
    lp_p: Array
    lp_v: Array
    lp_boot: Array | None = None
    sp_ok: NDArray[np.bool_] | None = None
    active: list[tuple[float, float]] | None = None
    name: str = ""
    selection: str = ""  #: what the loader selected, in words
    #: per ``active`` interval, the axes (NED indices) its windows are fitted on (``None``: all);
    #: a recording's step run excites one axis, and the others only add noise
    active_axes: list[tuple[int, ...]] | None = None


def clock_map(t_recv: Array, t_vehicle: Array):
    """Receive time → vehicle time: the lower envelope of ``t_recv − t_vehicle`` in 1 s bins of
    vehicle time (the least-delayed packets), interpolated (sysid's ``clock_map``). Returns
    ``(fn, vehicle s per receive s)``."""
    d = t_recv - t_vehicle
    edges = np.arange(t_vehicle.min(), t_vehicle.max() + 1.0, 1.0)
    b = np.searchsorted(edges, t_vehicle, side="right") - 1
    hc, offs = [], []
    for k in np.unique(b):
        sel = np.flatnonzero(b == k)
        if len(sel) >= 5 or len(edges) <= 2:
            j = sel[np.argmin(d[sel])]
            hc.append(t_recv[j])
            offs.append(d[j])
    if not hc:
        j = int(np.argmin(d))
        hc, offs = [t_recv[j]], [d[j]]
    order = np.argsort(hc)
    hc_s, offs_s = np.array(hc)[order], np.array(offs)[order]
    rate = float(np.polyfit(t_recv, t_vehicle, 1)[0]) if len(t_recv) > 10 else 1.0
    return (lambda th: np.asarray(th, float) - np.interp(th, hc_s, offs_s)), rate


def split_boots(s: Series, reset_s: float = 1.0) -> list[Series]:
    """One series per boot: vehicle time going back by more than ``reset_s`` (in receive order)
    starts a new one; each keeps the setpoints sent while it was the latest."""
    if s.lp_boot is None or not np.isfinite(s.lp_boot).any():
        return [s]
    o = np.argsort(s.lp_t, kind="stable")
    tb = s.lp_boot[o]
    cut = np.flatnonzero(np.diff(tb) < -reset_s) + 1
    if not len(cut):
        return [s]
    out: list[Series] = []
    bounds = [0, *cut.tolist(), len(o)]
    tr = s.lp_t[o]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        idx = o[a:b]
        t_lo = tr[a] if a > 0 else -np.inf
        t_hi = tr[b] if b < len(o) else np.inf
        ks = (s.sp_t >= t_lo) & (s.sp_t < t_hi)
        out.append(
            Series(
                s.sp_t[ks],
                s.sp_a[ks],
                s.lp_t[idx],
                s.lp_p[idx],
                s.lp_v[idx],
                s.lp_boot[idx],
                None if s.sp_ok is None else s.sp_ok[ks],
                s.active,
                f"{s.name}#{len(out)}",
                s.selection,
                s.active_axes,
            )
        )
    return out


# -- signal helpers ------------------------------------------------------------------------------


def _kernel(dt: float, sigma: float) -> Array:
    n = int(math.ceil(3 * sigma / dt))
    k = np.exp(-0.5 * (np.arange(-n, n + 1) * dt / sigma) ** 2)
    return k / k.sum()


def gsmooth(x: Array, dt: float = DT_S, sigma: float = SMOOTH_S) -> Array:
    """Zero-phase Gaussian smoothing along axis 0, edges held (sysid's ``gsmooth``)."""
    if sigma <= 0:
        return np.asarray(x, float)
    return convolve1d(np.asarray(x, float), _kernel(dt, sigma)[::-1], axis=0, mode="nearest")


def rate_limit(u: Array, dt: float, jerks: Array) -> Array:
    """``u`` ``(T,)`` through a rate limit per jerk value → ``(T, J)``; starts at ``u[0]``."""
    step = np.asarray(jerks, float) * dt
    out = np.empty((len(u), len(step)))
    r = np.full(len(step), u[0], float)
    for k, x in enumerate(u):
        r += np.clip(x - r, -step, step)
        out[k] = r
    return out


def lag(x: Array, dt: float, tau: float) -> Array:
    """First-order lag along axis 0, exact discretisation, starting at rest at ``x[0]``."""
    alpha = 1.0 - math.exp(-dt / max(tau, 1e-12))
    zi = (1.0 - alpha) * x[:1]
    y, _ = lfilter([alpha], [1.0, alpha - 1.0], x, axis=0, zi=zi)
    return y


def simulate(u: Array, dt: float, delay_s: float, tau_s: float, jerk_mps3: float) -> Array:
    """sysid's ``simulate`` for one parameter set: delay → rate limit → lag (held before ``u[0]``)."""
    nd = int(round(delay_s / dt))
    ud = u[np.clip(np.arange(len(u)) - nd, 0, len(u) - 1)]
    return lag(rate_limit(ud, dt, np.array([jerk_mps3]))[:, 0], dt, tau_s)


# -- windows on the grid -------------------------------------------------------------------------


@dataclass
class Window:
    """One stretch of streamed acceleration setpoints on the grid (vehicle time)."""

    series: str
    t: Array  #: grid times (s)
    u: Array  #: (T, 3) held setpoint, NED
    v: Array  #: (T, 3) velocity, NED
    a: Array  #: (T, 3) measured acceleration
    fit_from: int  #: first row used in the sums (after burn-in)
    fit_to: int  #: one past the last row used
    ts: Array | None = None  #: the telemetry's sample times in the window (vehicle time)
    axes: tuple[int, ...] = (0, 1, 2)  #: the axes (NED indices) this window is fitted on


def measured_like(X: Array, t: Array, ts: Array | None, dt: float = DT_S) -> Array:
    """What the measurement pipeline makes of accelerations ``X`` ``(T, …)`` on grid ``t``:
    integrated to a velocity (held over each grid step), sampled at the telemetry times ``ts``,
    interpolated back onto the grid, differentiated and smoothed, as the measured acceleration
    is. Without ``ts`` only the smoothing. The model is compared through it, so the telemetry's
    sampling (50 Hz: a 20 ms blur) does not read as extra lag."""
    if ts is None or len(ts) < 3:
        return gsmooth(X, dt)
    V = np.concatenate((np.zeros_like(X[:1]), np.cumsum(X[:-1], 0) * dt))
    s = np.clip((ts - t[0]) / dt, 0.0, len(t) - 1.0)
    j0 = np.minimum(np.floor(s).astype(int), len(t) - 2)
    f = (s - j0).reshape(-1, *([1] * (X.ndim - 1)))
    Vs = V[j0] * (1 - f) + V[j0 + 1] * f
    k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
    g = np.clip((t - ts[k]) / np.maximum(ts[k + 1] - ts[k], 1e-9), 0.0, 1.0).reshape(-1, *([1] * (X.ndim - 1)))
    Vg = Vs[k] * (1 - g) + Vs[k + 1] * g
    return gsmooth(np.gradient(Vg, dt, axis=0), dt)


def _intervals(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _held_at_midpoints(sp_t: Array, sp_a: Array, grid: Array, dt: float) -> Array:
    """The setpoint held (zero-order, from its send time on) at the middle of each grid step
    ``[t, t + dt)``: a setpoint sent within ±dt/2 of a grid time counts from that step, so whole
    millisecond vehicle times (a grid 1 ms early) or a few ms of link latency do not move it a
    whole step."""
    k = np.searchsorted(sp_t, grid + dt / 2, side="right") - 1
    return np.where(k[:, None] >= 0, sp_a[np.maximum(k, 0)], 0.0) if len(sp_t) else np.zeros((len(grid), 3))


def windows_of(
    s: Series,
    dt: float = DT_S,
    max_gap_s: float = 0.5,
    lp_gap_s: float = 0.3,
    burn_in_s: float = 0.5,
    min_fit_s: float = 1.0,
) -> list[Window]:
    """The fitting windows of one boot series (see the module doc)."""
    lp_t = np.asarray(s.lp_t, float)
    boot = None if s.lp_boot is None else np.asarray(s.lp_boot, float)
    if boot is not None and np.isfinite(boot).sum() >= 2:
        good = np.isfinite(boot)
        h2v, _ = clock_map(lp_t[good], boot[good])
        tv, keep = boot, good
    else:
        h2v = lambda th: np.asarray(th, float)  # noqa: E731 - receive time is the time base
        tv, keep = lp_t, np.isfinite(lp_t)
    keep &= np.isfinite(s.lp_v).all(1)
    if keep.sum() < 10:
        return []
    o = np.flatnonzero(keep)[np.argsort(tv[keep], kind="stable")]
    tvs = tv[o]
    uniq = np.concatenate(([True], np.diff(tvs) > 1e-6))
    o, tvs = o[uniq], tvs[uniq]
    v_s = np.asarray(s.lp_v, float)[o]
    grid = np.arange(tvs[0], tvs[-1], dt)
    if len(grid) < 10:
        return []
    # telemetry coverage: no sample gap over lp_gap_s (plus the smoothing's reach either side)
    cover = np.ones(len(grid), bool)
    margin = 3 * SMOOTH_S + dt
    for i in np.flatnonzero(np.diff(tvs) > lp_gap_s):
        cover &= ~((grid > tvs[i] - margin) & (grid < tvs[i + 1] + margin))
    # setpoints in vehicle time, sorted
    sp_t = h2v(np.asarray(s.sp_t, float))
    ok = np.ones(len(sp_t), bool) if s.sp_ok is None else np.asarray(s.sp_ok, bool)
    ok = ok & np.isfinite(np.asarray(s.sp_a, float)).all(1)
    so = np.argsort(sp_t, kind="stable")
    sp_t, sp_a, ok = sp_t[so], np.asarray(s.sp_a, float)[so], ok[so]
    # streamed: between two consecutive accepted setpoints no more than max_gap_s apart
    streamed = np.zeros(len(grid), bool)
    if len(sp_t) >= 2:
        run = (ok[:-1] & ok[1:]) & (np.diff(sp_t) <= max_gap_s)
        lo = np.searchsorted(grid, sp_t[:-1][run], side="left")
        hi = np.searchsorted(grid, sp_t[1:][run], side="left")
        diff = np.zeros(len(grid) + 1, np.int64)
        np.add.at(diff, lo, 1)
        np.add.at(diff, hi, -1)
        streamed = np.cumsum(diff[:-1]) > 0
    usable = streamed & cover
    u_all = _held_at_midpoints(sp_t, sp_a, grid, dt)
    out = []
    burn = int(round(burn_in_s / dt))
    tail = int(math.ceil(3 * SMOOTH_S / dt))
    # each active interval on its own (its axes): the fit covers the interval, the burn-in comes
    # from just before it and the smoothing's reach from just after, where setpoints were streamed
    if s.active is None:
        parts: list[tuple[NDArray[np.bool_], tuple[int, ...]]] = [(usable, (0, 1, 2))]
    else:
        axes_of = s.active_axes or [(0, 1, 2)] * len(s.active)
        masks: dict[tuple[int, ...], NDArray[np.bool_]] = {}
        for (a0, a1), axes in zip(s.active, axes_of, strict=True):
            v0, v1 = h2v(np.array([a0, a1], float))
            m = masks.setdefault(tuple(axes), np.zeros(len(grid), bool))
            m |= (grid >= v0 - burn * dt - 1e-9) & (grid < v1 + tail * dt)
        parts = [(usable & m, axes) for axes, m in masks.items()]  # touching intervals merge
    for a, b, axes in [(a, b, ax) for m, ax in parts for a, b in _intervals(m)]:
        if (b - a) - burn - tail < int(round(min_fit_s / dt)):
            continue
        # a little telemetry either side for the derivative and the smoothing
        pa, pb = max(a - 2 * tail, 0), min(b + 2 * tail, len(grid))
        tt = grid[pa:pb]
        vv = np.stack([np.interp(tt, tvs, v_s[:, i]) for i in range(3)], 1)
        aa = gsmooth(np.gradient(vv, dt, axis=0), dt)
        sl = slice(a - pa, b - pa)
        ts = tvs[(tvs >= grid[a]) & (tvs <= grid[b - 1])]
        out.append(Window(s.name, tt[sl], u_all[a:b], vv[sl], aa[sl], burn, (b - a) - tail, ts, axes))
    return out


# -- the fit -------------------------------------------------------------------------------------


@dataclass
class AxisFit:
    """The fit of one axis group (``"horizontal"``: N and E jointly; ``"vertical"``: D)."""

    group: str
    delay_s: float
    jerk_mps3: float  #: inf: no rate limit
    tau_s: float
    gain: float
    drag_per_s: float
    drag_quad_per_m: float
    intercept_mps2: float  #: vertical: the bias (NED, + = sinks); horizontal: mean per-window intercept
    r2: dict[str, float]
    rmse_mps2: dict[str, float]
    n_samples: int
    alternatives: dict[str, dict[str, float]] = field(default_factory=dict)
    per_axis: dict[str, AxisFit] = field(default_factory=dict)  #: a joint fit: each axis alone
    weights: dict[str, float] = field(default_factory=dict)  #: a joint fit: each axis's weight

    def as_dict(self) -> dict[str, Any]:
        d = {
            k: getattr(self, k)
            for k in (
                "group",
                "delay_s",
                "tau_s",
                "gain",
                "drag_per_s",
                "drag_quad_per_m",
                "intercept_mps2",
                "r2",
                "rmse_mps2",
                "n_samples",
                "alternatives",
                "weights",
            )
        }
        d["jerk_mps3"] = None if math.isinf(self.jerk_mps3) else self.jerk_mps3
        d["per_axis"] = {k: f.as_dict() for k, f in self.per_axis.items()}
        return d


class _Sums:
    """Sufficient statistics per grid point (delay × jerk·tau column) for the linear part."""

    def __init__(self, nd: int, nc: int, nz: int) -> None:
        self.xx = np.zeros((nd, nc))
        self.xz = np.zeros((nd, nc, nz))
        self.xy = np.zeros((nd, nc))
        self.zz = np.zeros((nz, nz))
        self.zy = np.zeros(nz)
        self.yy = 0.0
        self.n = 0.0  # a weighted count once scaled
        self.x1 = np.zeros((nd, nc))  # Σx, Σz, Σy (uncentred): the mean intercept afterwards
        self.z1 = np.zeros(nz)
        self.y1 = 0.0

    def __iadd__(self, o: _Sums) -> _Sums:
        for k in ("xx", "xz", "xy", "zz", "zy", "x1", "z1"):
            setattr(self, k, getattr(self, k) + getattr(o, k))
        self.yy += o.yy
        self.y1 += o.y1
        self.n += o.n
        return self

    def scaled(self, w: float) -> _Sums:
        """These statistics weighted by ``w`` (``n`` too: the mean intercept is weighted)."""
        out = _Sums(*self.xz.shape)
        for k in ("xx", "xz", "xy", "zz", "zy", "x1", "z1", "yy", "y1"):
            setattr(out, k, getattr(self, k) * w)
        out.n = self.n * w
        return out


def _axis_sums(w: Window, i: int, centre: bool, delays: Array, taus: Array, jerks: Array, dt: float) -> _Sums:
    """Statistics of axis ``i`` of window ``w``. Regressors z: −v, −v|v| (smoothed like the data),
    then a constant; horizontal windows are centred instead (one intercept per window)."""
    u = w.u[:, i]
    R = rate_limit(u, dt, jerks)  # (T, J)
    X = np.concatenate([lag(R, dt, tau) for tau in taus], axis=1)  # (T, J·Tau), tau-major
    X = measured_like(X, w.t, w.ts, dt)
    v = gsmooth(w.v[:, i], dt)
    vq = gsmooth(w.v[:, i] * np.abs(w.v[:, i]), dt)
    a0, a1 = w.fit_from, w.fit_to
    y = w.a[a0:a1, i]
    Z = np.stack([-v[a0:a1], -vq[a0:a1], np.ones(a1 - a0)], 1)
    nds = np.round(delays / dt).astype(int)
    S = _Sums(len(nds), X.shape[1], 3)
    n = a1 - a0
    S.y1, S.z1 = float(y.sum()), Z.sum(0)
    if centre:  # one intercept per window (absorbs wind, drift, a bias that wanders)
        y = y - y.mean()
        Z = Z - Z.mean(0)
        Z[:, 2] = 0.0
    # the delay is a shift of the rows: running sums give Σx and Σx² of every shifted slice
    c1 = np.concatenate((np.zeros((1, X.shape[1])), np.cumsum(X, 0)))
    c2 = np.concatenate((np.zeros((1, X.shape[1])), np.cumsum(X * X, 0)))
    # x·[y, z] for every delay in one product (one BLAS call, not one per delay): column block
    # k of Yd holds [y, z] placed where the rows of X shifted by delay k meet them
    Y = np.concatenate((y[:, None], Z), 1)
    Yd = np.zeros((len(X), len(nds), Y.shape[1]))
    for k, nd in enumerate(nds):
        Yd[a0 - nd : a1 - nd, k] = Y
    P = (X.T @ Yd.reshape(len(X), -1)).reshape(X.shape[1], len(nds), Y.shape[1])
    for k, nd in enumerate(nds):
        lo, hi = a0 - nd, a1 - nd
        S.xx[k] = c2[hi] - c2[lo]
        S.x1[k] = c1[hi] - c1[lo]
        if centre:  # centred x: Σx² − n·mean²; y and z are centred, so x·y, x·z need no more
            S.xx[k] -= (c1[hi] - c1[lo]) ** 2 / n
        S.xy[k] = P[:, k, 0]
        S.xz[k] = P[:, k, 1:]
    S.zz = Z.T @ Z
    S.zy = Z.T @ y
    S.yy = float(y @ y)
    S.n = n
    return S


def _solve(S: _Sums, zsel: list[int]) -> tuple[Array, Array]:
    """Least squares at every grid point with regressors [x, z[zsel]]: coefficients ``(nd, nc,
    1 + len(zsel))`` and SSE ``(nd, nc)``."""
    m = len(zsel)
    nd, nc = S.xx.shape
    A = np.empty((nd, nc, m + 1, m + 1))
    bvec = np.empty((nd, nc, m + 1))
    A[..., 0, 0] = S.xx
    bvec[..., 0] = S.xy
    for j, z in enumerate(zsel):
        A[..., 0, j + 1] = A[..., j + 1, 0] = S.xz[..., z]
        bvec[..., j + 1] = S.zy[z]
        for k, z2 in enumerate(zsel):
            A[..., j + 1, k + 1] = S.zz[z, z2]
    A = A + np.eye(m + 1) * 1e-9 * (np.abs(A).max() + 1.0)
    coef = np.linalg.solve(A, bvec[..., None])[..., 0]
    sse = S.yy - np.einsum("...i,...i->...", coef, bvec)
    return coef, sse


def _sse_at(S: _Sums, k: int, c: int, coef: Array, zsel: list[int]) -> float:
    th = coef
    xx, xy = S.xx[k, c], S.xy[k, c]
    xz = S.xz[k, c, zsel]
    zz = S.zz[np.ix_(zsel, zsel)]
    zy = S.zy[zsel]
    g, b = th[0], th[1:]
    return float(S.yy - 2 * (g * xy + b @ zy) + g * g * xx + 2 * g * (b @ xz) + b @ zz @ b)


def fit_group(
    windows: Sequence[Window],
    group: str,
    dt: float = DT_S,
    delays: Array = DELAY_GRID_S,
    taus: Array = TAU_GRID_S,
    jerks: Array = JERK_GRID_MPS3,
    allow_quad: bool | None = None,
    jerk_gain: float = 0.01,
    quad_gain: float = 0.05,
    max_accel_mps2: float = math.inf,
    centre: bool = True,
    weighted: bool = True,
) -> AxisFit:
    """Fit one axis group over ``windows``: ``"horizontal"`` (N, E jointly), ``"vertical"`` (D),
    or one axis alone (``"N"``, ``"E"``, ``"D"``). A window counts for the axes in its ``axes``.
    Windows commanding more than ``max_accel_mps2`` on an axis they are fitted on are left out
    there (large steps bring in limits the model does not have: sysid fitted amplitudes ≤ 2).

    ``centre``: one intercept per window and axis (wind, estimator drift, PX4's hover-thrust
    estimate moving between runs), else one constant; ``intercept_mps2`` is the mean intercept
    either way (vertical: the bias). ``weighted``: a joint fit weights each axis by the inverse
    of its residual variance when fitted alone (PX4's E estimate is 3× noisier than N: unweighted
    it pulls the joint fit); the fits of each axis alone are in ``per_axis``."""
    vertical = group in ("vertical", "D")
    axes = GROUP_AXES[group]
    if allow_quad is None:
        allow_quad = not vertical
    delays = np.asarray(delays, float)
    jerks = np.asarray(jerks, float)
    taus = np.asarray(taus, float)
    delays = delays[np.round(delays / dt).astype(int) * dt <= 0.5 + 1e-9]
    per_axis = {i: _Sums(len(delays), len(jerks) * len(taus), 3) for i in axes}
    for w in windows:
        if w.fit_from < int(round(delays.max() / dt)):
            raise ValueError("burn-in shorter than the longest delay of the grid")
        for i in axes:
            if i in w.axes and np.abs(w.u[w.fit_from : w.fit_to, i]).max(initial=0.0) <= max_accel_mps2:
                per_axis[i] += _axis_sums(w, i, centre, delays, taus, jerks, dt)
    per_axis = {i: S for i, S in per_axis.items() if S.n > 0}
    if not per_axis:
        raise ValueError(f"no {group} data to fit: no window of streamed acceleration setpoints")
    kw: dict[str, Any] = dict(
        delays=delays,
        taus=taus,
        jerks=jerks,
        allow_quad=allow_quad,
        jerk_gain=jerk_gain,
        quad_gain=quad_gain,
        centre=centre,
    )
    if len(per_axis) == 1:
        return _fit_sums(next(iter(per_axis.values())), per_axis, group, **kw)
    alone = {i: _fit_sums(S, {i: S}, _LABELS[i], **kw) for i, S in per_axis.items()}
    wts = {i: 1.0 / max(alone[i].rmse_mps2[_LABELS[i]] ** 2, 1e-12) if weighted else 1.0 for i in per_axis}
    S = _Sums(len(delays), len(jerks) * len(taus), 3)
    for i, Si in per_axis.items():
        S += Si.scaled(wts[i])
    fit = _fit_sums(S, per_axis, group, **kw)
    fit.per_axis = {_LABELS[i]: f for i, f in alone.items()}
    fit.weights = {_LABELS[i]: round(wts[i] / max(wts.values()), 4) for i in per_axis}
    return fit


_LABELS = {0: "N", 1: "E", 2: "D"}


def _fit_sums(
    S: _Sums,
    per_axis: dict[int, _Sums],
    group: str,
    delays: Array,
    taus: Array,
    jerks: Array,
    allow_quad: bool,
    jerk_gain: float,
    quad_gain: float,
    centre: bool,
) -> AxisFit:
    """The grid search and model choice on summed statistics ``S``; R² and RMSE per axis from
    ``per_axis`` (unweighted)."""
    base = [] if centre else [2]
    lin, quad = [0, *base], [0, 1, *base]
    col_jerk = np.tile(jerks, len(taus))
    col_tau = np.repeat(taus, len(jerks))
    finite = np.isfinite(col_jerk)

    def best(zsel: list[int], jerk_ok: bool = True) -> tuple[int, int, Array, float]:
        coef, sse = _solve(S, zsel)
        if not jerk_ok:
            sse = np.where(finite[None, :], np.inf, sse)
        k, c = np.unravel_index(int(np.nanargmin(sse)), sse.shape)
        return int(k), int(c), coef[k, c], float(sse[k, c])

    def choose(zsel: list[int]) -> tuple[int, int, Array, float]:
        free = best(zsel)
        none = best(zsel, jerk_ok=False)
        return none if not finite[free[1]] or none[3] <= free[3] * (1 + jerk_gain) else free

    alts: dict[str, dict[str, float]] = {}
    cand = choose(lin)
    zsel = lin
    if cand[2][1] < 0.0:  # negative drag: none
        zsel = base
        cand = choose(zsel)
    alts["linear_drag_sse"] = {"sse": cand[3]}
    if allow_quad:
        q = choose(quad)
        alts["quadratic_drag"] = {
            "sse": q[3],
            "drag_per_s": float(q[2][1]),
            "drag_quad_per_m": float(q[2][2]),
            "delay_s": float(delays[q[0]]),
            "tau_s": float(col_tau[q[1]]),
            "gain": float(q[2][0]),
        }
        if q[2][1] >= 0.0 and q[2][2] > 0.0 and q[3] < cand[3] * (1 - quad_gain):
            cand, zsel = q, quad
    k, c, coef, _ = cand
    names = {0: "drag", 1: "quad", 2: "bias"}
    vals = {names[z]: float(coef[j + 1]) for j, z in enumerate(zsel)}
    r2, rmse = {}, {}
    for i, Si in per_axis.items():
        sse_i = _sse_at(Si, k, c, coef, zsel)
        r2[_LABELS[i]] = round(1.0 - sse_i / Si.yy, 4) if Si.yy > 0 else float("nan")
        rmse[_LABELS[i]] = round(math.sqrt(max(sse_i, 0.0) / Si.n), 4)
    if "bias" in vals:
        icpt = vals["bias"]
    else:  # the mean of the per-window intercepts: mean(y − gain·x − Σ coef·z)
        icpt = (S.y1 - coef[0] * S.x1[k, c] - sum(coef[j + 1] * S.z1[z] for j, z in enumerate(zsel))) / S.n
    return AxisFit(
        group,
        float(delays[k]),
        float(col_jerk[c]),
        float(col_tau[c]),
        float(coef[0]),
        vals.get("drag", 0.0),
        vals.get("quad", 0.0),
        float(icpt),
        r2,
        rmse,
        int(sum(Si.n for Si in per_axis.values())),
        alts,
    )


@dataclass
class PlantFit:
    """Both groups' fits, the model they make and what data went in."""

    horizontal: AxisFit
    vertical: AxisFit
    model: PlantModel
    n_windows: int
    fitted_s: float
    series: list[str]
    open_loop_s: float = 0.0  #: of ``fitted_s``: under piecewise-constant (scripted) setpoints
    selection: list[str] = field(default_factory=list)  #: what each loader selected

    def as_dict(self) -> dict[str, Any]:
        m = self.model
        model = {
            k: (list(getattr(m, k)) if isinstance(getattr(m, k), tuple) else getattr(m, k))
            for k in ("name", "delay_s", "jerk_mps3", "tau_s", "gain", "drag_per_s", "drag_quad_per_m", "bias_mps2")
        }
        model["jerk_mps3"] = [None if math.isinf(x) else x for x in m.jerk_mps3]
        return {
            "model": model,
            "fit": {"horizontal": self.horizontal.as_dict(), "vertical": self.vertical.as_dict()},
            "windows": self.n_windows,
            "fitted_s": round(self.fitted_s, 2),
            "series": self.series,
            "open_loop_s": round(self.open_loop_s, 2),
            "selection": self.selection,
        }


def _r(x: float, n: int = 4) -> float:
    return x if math.isinf(x) else round(x, n)


def to_model(h: AxisFit, z: AxisFit, name: str = "fitted") -> PlantModel:
    """The mission-frame plant (z up) of the two fits: the NED bias changes sign."""
    return PlantModel(
        name=name,
        delay_s=(h.delay_s, h.delay_s, z.delay_s),
        jerk_mps3=(h.jerk_mps3, h.jerk_mps3, z.jerk_mps3),
        tau_s=(h.tau_s, h.tau_s, z.tau_s),
        gain=(_r(h.gain), _r(h.gain), _r(z.gain)),
        drag_per_s=(max(_r(h.drag_per_s), 0.0),) * 2 + (max(_r(z.drag_per_s), 0.0),),
        drag_quad_per_m=(max(_r(h.drag_quad_per_m, 5), 0.0),) * 2 + (max(_r(z.drag_quad_per_m, 5), 0.0),),
        bias_mps2=(0.0, 0.0, _r(-z.intercept_mps2)),
    )


def fit_plant(
    series: Series | Sequence[Series],
    name: str = "fitted",
    max_gap_s: float = 0.5,
    burn_in_s: float = 0.5,
    min_fit_s: float = 1.0,
    **kw: Any,
) -> PlantFit:
    """Fit the plant to one or more flights (fitted jointly). ``kw`` goes to :func:`fit_group`."""
    if isinstance(series, Series):
        series = [series]
    wins: list[Window] = []
    names = []
    for s in series:
        for b in split_boots(s):
            names.append(b.name)
            wins += windows_of(b, max_gap_s=max_gap_s, burn_in_s=burn_in_s, min_fit_s=min_fit_s)
    if not wins:
        raise ValueError("no window of streamed acceleration setpoints with telemetry to fit")
    h = fit_group(wins, "horizontal", **kw)
    z = fit_group(wins, "vertical", **kw)
    return PlantFit(
        h,
        z,
        to_model(h, z, name),
        len(wins),
        sum((w.fit_to - w.fit_from) * DT_S for w in wins),
        names,
        sum(open_loop_s(w) for w in wins),
        [s.selection for s in series if s.selection],
    )


def open_loop_s(w: Window, hold_s: float = 0.5, level: float = 0.05) -> float:
    """Seconds of ``w``'s fitted stretch under scripted, open-loop excitation: the setpoint held
    unchanged for at least ``hold_s`` and either non-zero (beyond ``level``) or right after such
    a stretch (a step's return to zero). A closed loop (position hold, formation) moves its
    setpoint at every update and counts nowhere; hovering on zeros does not excite."""
    u = w.u[w.fit_from : w.fit_to]
    if len(u) < 2:
        return 0.0
    change = np.concatenate(([True], np.any(np.abs(np.diff(u, axis=0)) > 1e-9, axis=1)))
    starts = np.flatnonzero(change).tolist() + [len(u)]
    total, prev_hot = 0, False
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        hot = bool(np.abs(u[a]).max() > level)
        if (b - a) * DT_S >= hold_s - 1e-9 and (hot or prev_hot):
            total += b - a
        prev_hot = hot and (b - a) * DT_S >= hold_s - 1e-9
    return total * DT_S


# -- loaders -------------------------------------------------------------------------------------

#: runs of a recording folder the vehicle spends (partly) on the ground
GROUND_RUNS = ("takeoff", "land")


def _read_csv(path: str) -> dict[str, Array]:
    import csv
    import gzip
    import os

    if not os.path.exists(path) and os.path.exists(path + ".gz"):
        path += ".gz"
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rt", newline="") as f:
        r = csv.reader(f)
        head = next(r)
        rows = list(r)
    out: dict[str, Array] = {}
    for i, h in enumerate(head):
        try:
            out[h] = np.array([float(row[i]) for row in rows])
        except ValueError:
            out[h] = np.array([row[i] for row in rows], dtype=object)
    return out


#: runs of a recording folder that excite the plant open loop (scripted setpoints, no feedback)
EXCITATION_RUNS = ("step", "saturation")


def load_recording(
    folder: str, run_names: Sequence[str] | None = None, max_amplitude: float | None = 2.0, pad_s: float = 0.5
) -> Series:
    """A recording folder in the shared layout (``raw/setpoints.csv[.gz]``,
    ``raw/local_position_ned.csv[.gz]``, ``runs.json``). Setpoints there are all type_mask
    0x0C3F.

    The fit uses the runs named in ``run_names``; by default the open-loop excitation runs
    (:data:`EXCITATION_RUNS`) if there are any, else every run but take-off and landing
    (``["all"]`` asks for that too). Runs with an ``amplitude`` above ``max_amplitude`` are left
    out (``None``: none; the default 2 m/s² is sysid's ``amp_le_2``: larger steps reach limits
    the model does not have). A run with an ``axis`` is fitted on that axis only, from
    ``pad_s`` before its first setpoint to ``pad_s`` after its last segment (sysid's windows);
    the model is primed on the setpoints before that. Without runs.json: the whole flight."""
    import json
    import os

    sp = _read_csv(os.path.join(folder, "raw", "setpoints.csv"))
    lp = _read_csv(os.path.join(folder, "raw", "local_position_ned.csv"))
    active: list[tuple[float, float]] | None = None
    axes: list[tuple[int, ...]] | None = None
    selection = "the whole recording (no runs.json)"
    runs_path = os.path.join(folder, "runs.json")
    if os.path.exists(runs_path):
        with open(runs_path) as f:
            runs = [r for r in json.load(f) if "t_end" in r]
        names = {r["name"] for r in runs}
        if run_names and list(run_names) != ["all"]:
            want = set(run_names)
        elif not run_names and names & set(EXCITATION_RUNS):
            want = names & set(EXCITATION_RUNS)
        else:
            want = names - set(GROUND_RUNS)
        picked = [r for r in runs if r["name"] in want]
        chosen = [r for r in picked if max_amplitude is None or r.get("amplitude", 0.0) <= max_amplitude + 1e-9]
        active, axes = [], []
        for r in chosen:
            if "t_cmd0" in r and r.get("segments"):
                active.append((r["t_cmd0"] - pad_s, r["t_cmd0"] + r["segments"][-1][1] + pad_s))
            else:
                active.append((r["t_start"], r["t_end"]))
            axes.append(("NED".index(r["axis"]),) if r.get("axis") in ("N", "E", "D") else (0, 1, 2))
        n_open = sum(r["name"] in EXCITATION_RUNS for r in chosen)
        selection = (
            f"{len(chosen)} of {len(runs)} runs ({', '.join(sorted({r['name'] for r in chosen}))}"
            + (
                f"; amplitude ≤ {max_amplitude:g} m/s², {len(picked) - len(chosen)} larger left out"
                if len(picked) > len(chosen)
                else ""
            )
            + f"), {n_open} of them open-loop excitation"
        )
    mask = sp.get("type_mask")
    return Series(
        sp["t_s"],
        np.stack([sp["afx"], sp["afy"], sp["afz"]], 1),
        lp["t_s"],
        np.stack([lp[c] for c in "xyz"], 1),
        np.stack([lp["v" + c] for c in "xyz"], 1),
        lp.get("t_vehicle_s"),
        None if mask is None else accel_used(mask),
        active,
        os.path.basename(os.path.normpath(folder)),
        selection,
        axes,
    )


def load_tlog(path: str, sysid: int | None = None) -> Series:
    """A tlog (each frame after its big-endian µs UNIX timestamp, both directions): the
    SET_POSITION_TARGET_LOCAL_NED sent to the vehicle and the LOCAL_POSITION_NED it sent. The
    vehicle is ``sysid`` or the system that sent the most LOCAL_POSITION_NED. The fit keeps to
    the time the vehicle was armed (its HEARTBEATs) and, if it reports EXTENDED_SYS_STATE, in the
    air (landed_state 2)."""
    import os

    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(path, dialect="common")
    lp: dict[int, list[tuple]] = {}
    sps: list[tuple] = []
    hb: dict[int, list[tuple[float, bool]]] = {}
    ext: dict[int, list[tuple[float, bool]]] = {}
    types = ["LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT", "EXTENDED_SYS_STATE"]
    while True:
        m = conn.recv_match(type=types)
        if m is None:
            break
        t = float(m._timestamp)
        typ, src = m.get_type(), m.get_srcSystem()
        if typ == "LOCAL_POSITION_NED":
            lp.setdefault(src, []).append((t, m.time_boot_ms * 1e-3, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif typ == "SET_POSITION_TARGET_LOCAL_NED":
            sps.append((t, m.target_system, m.type_mask, m.coordinate_frame, m.afx, m.afy, m.afz))
        elif typ == "HEARTBEAT" and m.get_srcComponent() == 1 and m.type != 6:  # not a GCS
            hb.setdefault(src, []).append((t, bool(m.base_mode & 128)))
        elif typ == "EXTENDED_SYS_STATE":
            ext.setdefault(src, []).append((t, m.landed_state == 2))
    if not lp:
        raise ValueError(f"{path}: no LOCAL_POSITION_NED")
    vid = sysid if sysid is not None else max(lp, key=lambda k: len(lp[k]))
    L = np.array(lp.get(vid, []), float).reshape(-1, 8)
    S = np.array([s for s in sps if s[1] in (vid, 0)], float).reshape(-1, 7)

    def intervals(flags: list[tuple[float, bool]]) -> list[tuple[float, float]]:
        out, start = [], None
        for t, on in flags:
            if on and start is None:
                start = t
            elif not on and start is not None:
                out.append((start, t))
                start = None
        if start is not None:
            out.append((start, math.inf))
        return out

    active = intervals(hb[vid]) if vid in hb else None
    if vid in ext:
        air = intervals(ext[vid])
        active = (
            air
            if active is None
            else [(max(a0, b0), min(a1, b1)) for a0, a1 in active for b0, b1 in air if max(a0, b0) < min(a1, b1)]
        )
    return Series(
        S[:, 0],
        S[:, 4:7],
        L[:, 0],
        L[:, 2:5],
        L[:, 5:8],
        L[:, 1],
        accel_used(S[:, 2].astype(np.int64), S[:, 3].astype(np.int64)),
        active,
        os.path.basename(path),
    )
