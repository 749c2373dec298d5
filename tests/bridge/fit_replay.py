"""Fit the plant extensions of issue 11 on the replay metric itself (not a test; run by hand).

``PYTHONPATH=. python3 tests/bridge/fit_replay.py [vertical|hidden]``

* ``vertical``: ArduPilot's vertical loop (both ArduPilot folders' D steps, every amplitude and
  repeat): delay, jerk limit, second-order ωₙ and ζ, gain and drag of the vertical axis, by
  Nelder–Mead on the summed squared RMS velocity error of ``plant_step`` flown open loop on the
  recorded setpoints (mapped onto the vehicle clock as the replay test does), from the recorded
  start velocity. The same plant the emulator flies; the replay test then checks it through the
  whole emulator.
* ``hidden``: ArduCopter GUID_OPTIONS 0 cruise runs with the GUID_OPTIONS 48 airframe drag as the
  hidden drag: prints the RMS for a few scalings of it (1.0 = the 48 folder's cruise fit).
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
from scipy.optimize import minimize

from swarmgcs.core.dynamics import PlantModel, plant_init, plant_step
from swarmgcs.core.plant_models import ARDUPILOT_GUIDED
from tests.bridge.test_replay_real_sitl import FLOOR_MPS, REL_TOL, STEP_S, manoeuvres, recording

AP = ("arducopter-4.7-dev", "arducopter-4.7-dev-guid-options-48")


def runs_of(folder: str, pick) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """(tag, grid, u on the grid (NED), recorded v on the grid (NED)) of the runs ``pick`` keeps."""
    lp, sp, _, to_vehicle = recording(folder)
    sp_t = to_vehicle(sp["t_s"])
    sp_u = np.stack([sp["afx"], sp["afy"], sp["afz"]], axis=1)
    v_all = np.stack([lp["vx"], lp["vy"], lp["vz"]], axis=1)
    out = []
    for tag, run in manoeuvres(folder):
        if not pick(tag):
            continue
        t0, t1 = to_vehicle(run["t_start"]), to_vehicle(run["t_end"])
        grid = t0 + STEP_S * np.arange(int(round((t1 - t0) / STEP_S)))
        v = np.stack([np.interp(grid, lp["t_vehicle_s"], v_all[:, k]) for k in range(3)], axis=1)
        # The setpoint held at each grid time (the replay sends each one at the first step at or
        # after its mapped time; the one before t0 is held from the start).
        idx = np.searchsorted(sp_t, grid + 1e-9, side="right") - 1
        u = np.where((idx >= 0)[:, None], sp_u[np.maximum(idx, 0)], 0.0)
        out.append((f"{folder} {tag}", grid, u, v))
    return out


#: NED → the plant's frame (z up; the horizontal handedness does not matter, it is isotropic).
FLIP = np.array([1.0, 1.0, -1.0])


def fly(model: PlantModel, runs) -> list[np.ndarray]:
    """Each run flown open loop through ``model``, batched; velocities per run (NED)."""
    n = max(len(g) for _, g, _, _ in runs)
    u = np.zeros((n, len(runs), 3))
    for j, (_, g, uj, _) in enumerate(runs):
        u[: len(g), j] = uj * FLIP
        u[len(g) :, j] = uj[-1] * FLIP
    v0 = np.array([r[3][0] for r in runs]) * FLIP
    s = plant_init(np.zeros_like(v0), v0, model, STEP_S, u0=u[0])
    vs = np.empty_like(u)
    for k in range(n):
        vs[k] = s.v
        s, _ = plant_step(s, model, u[k], STEP_S)
    return [vs[: len(g), j] * FLIP for j, (_, g, _, _) in enumerate(runs)]


def rms(model, runs, axis) -> np.ndarray:
    return np.array(
        [np.sqrt(np.mean((ve[:, axis] - r[3][:, axis]) ** 2)) for ve, r in zip(fly(model, runs), runs, strict=True)]
    )


def limit(v: np.ndarray, axis: int) -> float:
    """The replay test's tolerance for an ArduPilot run (10 % of peak, floor 0.08 m/s)."""
    return max(REL_TOL * float(np.abs(v[:, axis]).max()), FLOOR_MPS["ardupilot"])


def vertical() -> None:
    runs = [r for f in AP for r in runs_of(f, lambda t: t.startswith("step D"))]
    lims = np.array([limit(r[3], 2) for r in runs])
    # PSC_JERK_Z 5 m/s³ and WPNAV_SPEED_UP / _DN 2.5 / 1.5 m/s (defaults, meta.json), fixed; the
    # horizontal axes stay as fitted (the D steps do not move them).
    base = replace(
        ARDUPILOT_GUIDED,
        tilt_max_deg=90.0,
        jerk_mps3=(5.0, 5.0, 5.0),
        jerk_overspeed_up_mps=2.5,
        jerk_overspeed_down_mps=1.5,
        drag_per_s=(0.0, 0.0, 0.0),
    )

    def model(x) -> PlantModel:
        d, wn, z, g = x
        return replace(
            base,
            delay_s=(0.08, 0.08, min(max(round(d, 2), 0.0), 0.3)),
            wn_rad_s=(0.0, 0.0, max(wn, 1.0)),
            zeta=(1.0, 1.0, min(max(z, 0.1), 2.0)),
            gain=(1.01, 1.01, g),
        )

    def cost(x) -> float:
        return float(np.sum((rms(model(x), runs, 2) / lims) ** 2))

    print("first-order plant_models ratio:", np.round(rms(ARDUPILOT_GUIDED, runs, 2) / lims, 2))
    best = None
    for x0 in ([0.04, 8.0, 0.5, 1.0], [0.06, 12.0, 0.7, 1.0], [0.02, 15.0, 0.4, 1.03]):
        r = minimize(cost, x0, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-4, "maxiter": 300})
        print("start", x0, "->", np.round(r.x, 3), "cost", round(r.fun, 4))
        if best is None or r.fun < best.fun:
            best = r
    assert best is not None
    m = model(best.x)
    wn, z = m.wn_rad_s[2], m.zeta[2]
    print(
        f"best: delay {m.delay_s[2]} wn {wn:.2f} zeta {z:.3f} gain {m.gain[2]:.3f}; overshoot "
        f"{np.exp(-z * np.pi / np.sqrt(1 - z * z)) if z < 1 else 0.0:.3f}, equivalent lag 2ζ/ωn {2 * z / wn:.3f} s"
    )
    for (tag, _, _, _), e, lim in zip(runs, rms(m, runs, 2), lims, strict=True):
        print(f"  {tag:58s} rms {e:.3f}  limit {lim:.3f}  ratio {e / lim:.2f}")


def hidden() -> None:
    runs = runs_of(
        "arducopter-4.7-dev", lambda t: t.startswith("cruise") or t.startswith("step N 4") or t.startswith("saturation")
    )
    print("plant_models:", np.round(rms(ARDUPILOT_GUIDED, runs, 0), 3), [r[0] for r in runs])
    for k in (0.5, 0.8, 1.0, 1.2, 1.5):
        m = replace(
            ARDUPILOT_GUIDED,
            hidden_drag_per_s=(0.237 * k, 0.237 * k, 0.0),
            hidden_drag_quad_per_m=(0.0333 * k, 0.0333 * k, 0.0),
        )
        print(f"hidden × {k}:", np.round(rms(m, runs, 0), 3))


if __name__ == "__main__":
    {"vertical": vertical, "hidden": hidden}[sys.argv[1] if len(sys.argv) > 1 else "vertical"]()
