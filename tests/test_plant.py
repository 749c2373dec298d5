"""The identified plant (issue 11): each embellishment on hand-worked cases, the ideal plant is
the article's point mass, and the fitted models keep what the recordings showed."""

import math

import numpy as np
from numpy.testing import assert_allclose

from swarmgcs.core.dynamics import PlantModel, plant_init, plant_step, point_mass_step
from swarmgcs.core.plant_models import ARDUPILOT, PX4_SIH, ideal

DT = 0.01


def fly(model: PlantModel, u_of_t, seconds: float, v0=(0.0, 0.0, 0.0), wind=0.0):
    """One vehicle under ``u_of_t(t)``; returns times, velocities and accelerations."""
    s = plant_init(np.zeros((1, 3)), np.array([v0], float), model, DT)
    ts, vs, accs = [], [], []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        s, acc = plant_step(s, model, np.array([u_of_t(t)], float), DT, wind)
        ts.append(t + DT)
        vs.append(s.v[0].copy())
        accs.append(acc[0].copy())
    return np.array(ts), np.array(vs), np.array(accs)


def test_ideal_plant_is_the_articles_point_mass():
    model = ideal(12.0, 10.0)
    assert model.is_ideal
    rng = np.random.default_rng(0)
    p = rng.normal(size=(4, 3))
    v = rng.normal(size=(4, 3))
    s = plant_init(p, v, model, DT)
    for _ in range(50):
        u = rng.normal(scale=8.0, size=(4, 3))
        s, _ = plant_step(s, model, u, DT)
        p, v = point_mass_step(p, v, u, DT, 12.0, 10.0)
    assert_allclose(s.p, p, rtol=0, atol=1e-12)
    assert_allclose(s.v, v, rtol=0, atol=1e-12)


def test_delay_holds_the_old_command_for_whole_steps():
    model = PlantModel("d", delay_s=(0.05, 0.05, 0.0))
    _, _, acc = fly(model, lambda t: (1.0, 1.0, 1.0), 0.1)
    assert_allclose(acc[:5, 0], 0.0)  # 5 steps of 10 ms: the command has not arrived
    assert_allclose(acc[5:, 0], 1.0)
    assert_allclose(acc[:, 2], 1.0)  # no vertical delay


def test_jerk_limit_ramps_then_lag_follows():
    model = PlantModel("j", jerk_mps3=(5.0, 5.0, math.inf))
    _, _, acc = fly(model, lambda t: (2.0, 0.0, 0.0), 0.6)
    assert_allclose(acc[:40, 0], 5.0 * DT * np.arange(1, 41), atol=1e-12)  # 5 m/s³ to 2 m/s² in 0.4 s
    assert_allclose(acc[40:, 0], 2.0)
    lagged = PlantModel("l", tau_s=(0.1, 0.1, 0.1))
    _, _, acc = fly(lagged, lambda t: (1.0, 0.0, 0.0), 0.1)
    assert math.isclose(acc[-1, 0], 1.0 - math.exp(-1.0), rel_tol=1e-9)  # one τ: 63 %


def test_linear_drag_gives_the_terminal_speed_and_wind_moves_the_air():
    model = PlantModel("drag", drag_per_s=(1.0, 1.0, 1.0))
    _, v, _ = fly(model, lambda t: (1.5, 0.0, 0.0), 10.0)
    assert abs(v[-1, 0] - 1.5) < 1e-3  # a = u − k·v: 1.5 m/s²/(1 /s)
    _, v, _ = fly(model, lambda t: (0.0, 0.0, 0.0), 10.0, wind=np.array([0.0, 3.0, 0.0]))
    assert abs(v[-1, 1] - 3.0) < 1e-3  # carried along with the wind


def test_tilt_limit_caps_horizontal_thrust_only():
    model = PlantModel("tilt", tilt_max_deg=30.0)
    _, _, acc = fly(model, lambda t: (8.0, 0.0, 3.0), 0.05)
    assert_allclose(acc[-1], [9.80665 * math.tan(math.radians(30.0)), 0.0, 3.0])


def test_vectorised_over_a_batch_equals_one_at_a_time():
    rng = np.random.default_rng(1)
    u = rng.normal(scale=3.0, size=(30, 2, 3, 3))
    batch = plant_init(np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), ARDUPILOT, DT)
    singles = [plant_init(np.zeros((1, 3)), np.zeros((1, 3)), ARDUPILOT, DT) for _ in range(6)]
    for k in range(30):
        batch, _ = plant_step(batch, ARDUPILOT, u[k], DT)
        for j in range(6):
            singles[j], _ = plant_step(singles[j], ARDUPILOT, u[k].reshape(6, 1, 3)[j], DT)
    assert_allclose(batch.v.reshape(6, 3), np.concatenate([s.v for s in singles]), rtol=0, atol=1e-12)


def test_px4_sih_keeps_what_the_recording_showed():
    # px4-sih-1.16 README: P-only cruise loop afx = 2 (v_ref − v) settles at v = 2 v_ref / 3 (drag 1 /s),
    # and the step profile +A 2 s, −A 2 s ends near −0.7·A before drag brings it back to rest.
    _, v, _ = fly(PX4_SIH, lambda t: (0.0, 0.0, 0.0), 0.01)
    s = plant_init(np.zeros((1, 3)), np.zeros((1, 3)), PX4_SIH, DT)
    for _ in range(1000):
        s, _ = plant_step(s, PX4_SIH, np.array([[2.0 * (3.0 - s.v[0, 0]), 0.0, 0.0]]), DT)
    assert abs(s.v[0, 0] - 2.0 * 3.0 * 1.03 / (2.0 * 1.03 + 1.0)) < 0.01
    a = 2.0
    _, v, _ = fly(PX4_SIH, lambda t: (a if t < 2 else -a if t < 4 else 0.0, 0.0, 0.0), 8.0)
    assert -0.8 * a < v[399, 0] < -0.5 * a
    assert abs(v[-1, 0]) < 0.3


def test_ardupilot_tilt_limit_includes_the_drag_it_fights():
    # GUID_OPTIONS 48 README: cruise 6 m/s needs 2.61 m/s² (0.24 v + 0.033 v|v|); the 30° limit
    # leaves 5.66 m/s² in all.
    _, v, _ = fly(ARDUPILOT, lambda t: (2.61, 0.0, 0.0), 40.0)
    assert abs(v[-1, 0] - 6.0) < 0.1
    _, _, acc = fly(ARDUPILOT, lambda t: (8.0, 0.0, 0.0), 3.0)
    assert acc[:, 0].max() <= 9.80665 * math.tan(math.radians(30.0)) + 1e-9


def test_second_order_response_overshoots_and_settles_as_its_damping_says():
    # ÿ + 2ζωₙẏ + ωₙ²y = ωₙ²r: step overshoot exp(−ζπ/√(1−ζ²)) at t = π/(ωₙ√(1−ζ²)), 2 % settling
    # within ~4/(ζωₙ); exact discretisation, so 10 ms steps hit the continuous response.
    wn, z = 10.0, 0.3
    model = PlantModel("2nd", wn_rad_s=(wn, wn, 0.0), zeta=(z, z, 1.0))
    t, _, acc = fly(model, lambda t: (1.0, 0.0, 0.0), 2.0)
    wd = wn * math.sqrt(1.0 - z * z)
    want = 1.0 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1.0 - z * z) * np.sin(wd * t))
    assert_allclose(acc[:, 0], want, atol=1e-9)
    assert math.isclose(acc[:, 0].max(), 1.0 + math.exp(-z * math.pi / math.sqrt(1.0 - z * z)), abs_tol=2e-3)
    assert abs(t[acc[:, 0].argmax()] - math.pi / wd) <= DT
    settle = t[np.nonzero(np.abs(acc[:, 0] - 1.0) > 0.02)[0][-1]]
    assert settle < 4.0 / (z * wn)
    assert_allclose(acc[:, 2], 0.0)  # the z axis (no command) untouched
    # Critically and over-damped: no overshoot, unit DC gain.
    for zz in (1.0, 2.0):
        _, _, a2 = fly(PlantModel("2nd", wn_rad_s=(wn, wn, wn), zeta=(zz, zz, zz)), lambda t: (1.0, 1.0, 1.0), 3.0)
        assert a2.max() <= 1.0 + 1e-12 and abs(a2[-1, 0] - 1.0) < 1e-3  # slow pole of ζ 2: 2.7 /s


def test_second_order_batch_and_pipeline_state():
    # Vectorised like the rest of the plant; the derivative is part of the state (plant_init: 0).
    model = PlantModel("2nd", wn_rad_s=(0.0, 0.0, 15.0), zeta=(1.0, 1.0, 0.5), tau_s=(0.05, 0.05, 0.0))
    rng = np.random.default_rng(2)
    u = rng.normal(size=(40, 4, 3))
    batch = plant_init(np.zeros((4, 3)), np.zeros((4, 3)), model, DT)
    assert batch.lagged_rate is not None and not batch.lagged_rate.any()
    singles = [plant_init(np.zeros((1, 3)), np.zeros((1, 3)), model, DT) for _ in range(4)]
    for k in range(40):
        batch, _ = plant_step(batch, model, u[k], DT)
        for j in range(4):
            singles[j], _ = plant_step(singles[j], model, u[k, j : j + 1], DT)
    assert_allclose(batch.v, np.concatenate([s.v for s in singles]), rtol=0, atol=1e-12)


def test_hidden_drag_is_not_seen_but_uses_up_the_tilt_limit():
    limit = 9.80665 * math.tan(math.radians(30.0))
    hidden = PlantModel(
        "h", hidden_drag_per_s=(0.237, 0.237, 0.0), hidden_drag_quad_per_m=(0.0333, 0.0333, 0.0), tilt_max_deg=30.0
    )
    # Below the limit it is invisible: the command is the acceleration, at any speed.
    _, _, acc = fly(hidden, lambda t: (2.0, 0.0, 0.0), 0.5, v0=(6.0, 0.0, 0.0))
    assert_allclose(acc[:, 0], 2.0, atol=1e-12)
    # At 6 m/s the drag fought is 0.237·6 + 0.0333·36 = 2.62 m/s² (15° of pitch): of the 30° only
    # 5.66 − 2.62 m/s² is left for the command; at rest all of it.
    _, _, acc = fly(hidden, lambda t: (5.0, 0.0, 0.0), 0.01, v0=(6.0, 0.0, 0.0))
    assert math.isclose(acc[0, 0], limit - (0.237 * 6.0 + 0.0333 * 36.0), rel_tol=1e-9)
    _, _, acc = fly(hidden, lambda t: (5.0, 0.0, 0.0), 0.01)
    assert math.isclose(acc[0, 0], 5.0, rel_tol=1e-12)
    # It acts on the air-relative velocity: flying with a 6 m/s tailwind leaves the whole limit.
    _, _, acc = fly(hidden, lambda t: (8.0, 0.0, 0.0), 0.01, v0=(6.0, 0.0, 0.0), wind=np.array([6.0, 0.0, 0.0]))
    assert math.isclose(acc[0, 0], limit, rel_tol=1e-9)


def test_vertical_jerk_rises_with_speed_above_the_overspeed_limits():
    # ArduPilot's overspeed gain: ×2|v|/limit above WPNAV_SPEED_UP 2.5 / _DN 1.5 m/s.
    model = PlantModel("j", jerk_mps3=(5.0, 5.0, 5.0), jerk_overspeed_up_mps=2.5, jerk_overspeed_down_mps=1.5)
    for vz, gain in ((1.0, 1.0), (2.4, 1.0), (5.0, 4.0), (-1.4, 1.0), (-3.0, 4.0)):
        s = plant_init(np.zeros((1, 3)), np.array([[0.0, 0.0, vz]]), model, DT)
        s, acc = plant_step(s, model, np.array([[1.0, 0.0, 1.0]]), DT)
        assert math.isclose(acc[0, 0], 5.0 * DT) and math.isclose(acc[0, 2], 5.0 * DT * gain), (vz, acc)


def test_ardupilot_vertical_keeps_what_the_recording_showed():
    # arducopter-4.7-dev README: after afz −A 2 s, +A 2 s, 0 (up first) the vehicle keeps a
    # velocity: −A²/J (climbing) at 1 m/s² (recorded −0.21 m/s), sinking +0.2 / +1.7 m/s after
    # 2 / 4 m/s² (the jerk limit rises above 2.5 m/s of climb); mission frame z up.
    from swarmgcs.core.plant_models import ARDUPILOT_GUIDED

    for a, want in ((1.0, 0.21), (2.0, -0.22), (4.0, -1.65)):
        _, v, _ = fly(ARDUPILOT_GUIDED, lambda t, a=a: (0.0, 0.0, a if t < 2 else -a if t < 4 else 0.0), 8.0)
        assert abs(v[-1, 2] - want) < 0.1 + 0.05 * a, (a, v[-1, 2])
