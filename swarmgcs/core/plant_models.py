"""The plants identified from real SITL (issue 11), one per autopilot configuration.

Every value comes from ``../shared/reference/real-sitl/`` (``summary.json`` of the folder named
in each ``Source:``; the model is the one ``sysid.py`` fits: delay → rate limit → lag → gain,
minus drag, plus bias). Horizontal values are the N axis's fit (the cleaner axis: R² 0.97 vs E's
0.80 on PX4; N and E agree on ArduPilot), so the plant is isotropic in the horizontal plane.
Mission frame: z up, so a NED "sinks" bias is negative here. ``tools/fit_plant.py`` re-fits
these from a recording folder or a ``.tlog``.
"""

from __future__ import annotations

import math

from swarmgcs.core.dynamics import PlantModel

#: PX4 v1.16.0 SIH quadrotor, acceleration-only OFFBOARD setpoints (type_mask 0x0C3F).
PX4_SIH = PlantModel(
    name="px4_sih",
    # Source: px4-sih-1.16/summary.json axis_fit N amp_le_2 (delay 0.13 s, τ 0.06 s, gain 1.035,
    # drag 1.08 /s, R² 0.97) and D amp_le_2 (0.04 s, 0.04 s, 0.984, 1.07 /s). Drag: the cruise fit
    # (0.99 /s, no quadratic part, 1.5–6 m/s) and SIH_KDV 1.0 N/(m/s) on SIH_MASS 1 kg, all axes.
    delay_s=(0.13, 0.13, 0.04),
    tau_s=(0.06, 0.06, 0.04),
    gain=(1.03, 1.03, 0.98),
    drag_per_s=(1.0, 1.0, 1.0),
    # Source: px4-sih-1.16 README, vertical bias +0.019 m/s² NED (sinks) with afz = 0 for 10 s.
    bias_mps2=(0.0, 0.0, -0.019),
    # Source: meta.json MPC_TILTMAX_AIR 45°; the 8 m/s² probe reached 7.5 m/s² at 44° (no limit
    # below it). Vertical: SIH_T_MAX 5 N × 4 on 1 kg leaves ~10 m/s² above hover; down is free.
    tilt_max_deg=45.0,
    a_up_max_mps2=10.0,
)

#: ArduCopter 4.7.0-dev SITL "+" in GUIDED with GUID_OPTIONS 48 (what swarmgcs sets: bits 4, 5,
#: no horizontal position/velocity stabilisation, so the acceleration is flown open loop).
ARDUPILOT = PlantModel(
    name="ardupilot",
    # Source: arducopter-4.7-dev-guid-options-48/summary.json axis_fit N amp_le_2: delay 0.03 s,
    # jerk 5 m/s³ (= PSC_JERK_XY), τ 0.12 s, gain 0.988, R² 0.999. D (always closed loop):
    # delay 0.08 s, jerk 25 m/s³, τ 0.22 s, gain 1.087, drag 0.18 /s (the fit's stand-in for the
    # 10 % overshoot of the vertical loop).
    delay_s=(0.03, 0.03, 0.08),
    jerk_mps3=(5.0, 5.0, 25.0),
    tau_s=(0.12, 0.12, 0.22),
    gain=(0.99, 0.99, 1.09),
    # Source: the same folder's cruise fit, a = 0.237·v + 0.0333·v|v| (1.5–6 m/s), the SITL
    # frame's drag seen through the open loop; vertical from the D step fit above.
    drag_per_s=(0.237, 0.237, 0.18),
    drag_quad_per_m=(0.0333, 0.0333, 0.0),
    # Source: ANGLE_MAX 3000 (30°) in meta.json; the 4 m/s² steps at ~6 m/s hit it.
    tilt_max_deg=30.0,
)

#: ArduCopter 4.7.0-dev with the default GUID_OPTIONS 0: GUIDED integrates the acceleration into
#: a kinematic target and its PIDs track it, so drag is hidden (a jerk-limited point mass).
ARDUPILOT_GUIDED = PlantModel(
    name="ardupilot_guided",
    # Source: arducopter-4.7-dev/summary.json axis_fit N amp_le_2: delay 0.08 s, jerk 5 m/s³,
    # τ 0.04 s, gain 1.014, drag 0.046 /s (cruise: 0.002 /s, so 0: the velocity loop cancels it).
    # D as with GUID_OPTIONS 48 (delay 0.08 s, jerk 25, τ 0.22 s, gain 1.10, drag 0.19 /s).
    delay_s=(0.08, 0.08, 0.08),
    jerk_mps3=(5.0, 5.0, 25.0),
    tau_s=(0.04, 0.04, 0.22),
    gain=(1.01, 1.01, 1.10),
    drag_per_s=(0.0, 0.0, 0.19),
    # Source: ANGLE_MAX 30°, which here includes the hidden drag compensation.
    tilt_max_deg=30.0,
)

#: The fitted plants by name (``plant.model`` in a mission; ``ideal`` is built from the limits).
FITTED: dict[str, PlantModel] = {m.name: m for m in (PX4_SIH, ARDUPILOT, ARDUPILOT_GUIDED)}


def ideal(v_max_mps: float, a_max_mps2: float) -> PlantModel:
    """The article's point mass (§2.1) with the mission's limits."""
    return PlantModel(name="ideal", v_max_mps=v_max_mps, a_max_mps2=a_max_mps2)


def by_name(name: str, v_max_mps: float = math.inf, a_max_mps2: float = math.inf) -> PlantModel:
    """A plant by name: ``ideal`` (with the given limits) or one of :data:`FITTED`."""
    if name == "ideal":
        return ideal(v_max_mps, a_max_mps2)
    try:
        return FITTED[name]
    except KeyError:
        raise ValueError(f"unknown plant {name!r} (ideal, {', '.join(FITTED)})") from None
