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
from typing import Any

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

#: ArduCopter's vertical axis, GUID_OPTIONS 0 and 48 alike (always the position controller
#: tracking the integrated, jerk-limited target). Source: both ArduPilot folders' D steps (all
#: amplitudes and repeats, 12 runs), fitted on the replay's velocity error by
#: tests/bridge/fit_replay.py vertical: the jerk limit is PSC_JERK_Z 5 m/s³ (meta.json), raised
#: ×2|v|/limit above WPNAV_SPEED_UP 2.5 / WPNAV_SPEED_DN 1.5 m/s (defaults; AC_PosControl's
#: overspeed gain): that is what leaves −A²/J after +A/−A at 0.5–1 m/s² and +0.2 / +1.7 m/s
#: (sinking) after 2 / 4 m/s², which sysid's jerk 25 m/s³ + τ 0.22 s + drag 0.18 /s stand-in
#: swung the wrong way. After the limit: delay 0.02 s, a second-order response ωₙ 20 rad/s,
#: ζ 0.5 (16 % overshoot of the acceleration), gain 1.03, no drag. ζ from the acceleration fit
#: (R² 0.981 vs 0.972 first-order), inside the velocity fit's flat valley: worst replay ratio
#: 0.44 (velocity optimum ζ 0.135, ratio 0.38, rings 65 %; sysid's model 2.25). τ = 2ζ/ωₙ, the
#: equivalent first-order lag, for the users of a latency.
_AP_VERTICAL = {
    "delay_s": 0.02,
    "jerk_mps3": 5.0,
    "wn_rad_s": 20.0,
    "zeta": 0.5,
    "tau_s": 0.05,
    "gain": 1.03,
    "jerk_overspeed_up_mps": 2.5,
    "jerk_overspeed_down_mps": 1.5,
}


def _ardupilot(name: str, delay_xy_s: float, tau_xy_s: float, gain_xy: float, **horizontal: Any) -> PlantModel:
    """An ArduCopter plant: the horizontal fit given (delay, lag, gain, and ``horizontal``'s drag
    fields), the horizontal jerk limit PSC_JERK_XY 5 m/s³ (both folders' fits), the vertical
    loop of :data:`_AP_VERTICAL`, and the tilt limit ANGLE_MAX 3000 (30°, meta.json)."""
    v = _AP_VERTICAL
    return PlantModel(
        name=name,
        delay_s=(delay_xy_s, delay_xy_s, v["delay_s"]),
        jerk_mps3=(5.0, 5.0, v["jerk_mps3"]),
        tau_s=(tau_xy_s, tau_xy_s, v["tau_s"]),
        gain=(gain_xy, gain_xy, v["gain"]),
        wn_rad_s=(0.0, 0.0, v["wn_rad_s"]),
        zeta=(1.0, 1.0, v["zeta"]),
        jerk_overspeed_up_mps=v["jerk_overspeed_up_mps"],
        jerk_overspeed_down_mps=v["jerk_overspeed_down_mps"],
        tilt_max_deg=30.0,
        **horizontal,
    )


#: ArduCopter 4.7.0-dev SITL "+" in GUIDED with GUID_OPTIONS 48 (what swarmgcs sets: bits 4, 5,
#: no horizontal position/velocity stabilisation, so the acceleration is flown open loop).
ARDUPILOT = _ardupilot(
    "ardupilot",
    # Source: arducopter-4.7-dev-guid-options-48/summary.json axis_fit N amp_le_2: delay 0.03 s,
    # jerk 5 m/s³ (= PSC_JERK_XY), τ 0.12 s, gain 0.988, R² 0.999. D: see _AP_VERTICAL.
    delay_xy_s=0.03,
    tau_xy_s=0.12,
    gain_xy=0.99,
    # Source: the same folder's cruise fit, a = 0.237·v + 0.0333·v|v| (1.5–6 m/s), the SITL
    # frame's drag seen through the open loop. Vertical: none (the loop is closed, _AP_VERTICAL).
    # The 4 m/s² steps at ~6 m/s hit the 30° tilt limit.
    drag_per_s=(0.237, 0.237, 0.0),
    drag_quad_per_m=(0.0333, 0.0333, 0.0),
)

#: ArduCopter 4.7.0-dev with the default GUID_OPTIONS 0: GUIDED integrates the acceleration into
#: a kinematic target and its PIDs track it, so drag is hidden (a jerk-limited point mass).
ARDUPILOT_GUIDED = _ardupilot(
    "ardupilot_guided",
    # Source: arducopter-4.7-dev/summary.json axis_fit N amp_le_2: delay 0.08 s, jerk 5 m/s³,
    # τ 0.04 s, gain 1.014, drag 0.046 /s (cruise: 0.002 /s, so 0: the velocity loop cancels it).
    # D: the same loop as with GUID_OPTIONS 48 (_AP_VERTICAL).
    delay_xy_s=0.08,
    tau_xy_s=0.04,
    gain_xy=1.01,
    # Source: arducopter-4.7-dev-guid-options-48 cruise fit a = 0.237·v + 0.0333·v|v| (the same
    # airframe, its drag seen open loop), hidden here: the PIDs cancel it (pitch 2.5° / 6° / 15° at
    # 1.5 / 3 / 6 m/s in arducopter-4.7-dev's README) but spend tilt on it, within the 30° limit.
    # Replay of arducopter-4.7-dev cruise 6 (tests/bridge/fit_replay.py hidden): RMS 0.70 → 0.17
    # m/s with it (× 0.8: 0.32, × 1.2: 0.16 but step N 4 0.28 → 0.54), so the measured value as it is.
    hidden_drag_per_s=(0.237, 0.237, 0.0),
    hidden_drag_quad_per_m=(0.0333, 0.0333, 0.0),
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
