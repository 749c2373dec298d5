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
