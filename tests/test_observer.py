"""The disturbance observer (issue 11): it finds a constant disturbance, stays at zero on an exact
nominal model, and, compensated, lets a PD hold a moving target on the PX4 SIH plant."""

import numpy as np
from numpy.testing import assert_allclose

from swarmgcs.core.dynamics import PlantModel, plant_init, plant_step
from swarmgcs.core.observer import ObserverParams, compensate, observer_init, observer_step
from swarmgcs.core.plant_models import PX4_SIH

DT = 0.02  # the control period
SUB = 2  # plant steps per control period


def params(delay=0.1, tau=0.08, bandwidth=2.0) -> ObserverParams:
    return ObserverParams(bandwidth, 1.0, delay, tau, 5.0, DT)


def run(model: PlantModel, obs: ObserverParams, seconds: float, command, compensated: bool, wind=0.0):
    """A vehicle on ``model`` commanded ``command(t, p, v)`` each control period."""
    body = plant_init(np.zeros((1, 3)), np.zeros((1, 3)), model, DT / SUB)
    state = observer_init((1,), obs)
    held = np.zeros((1, 3))
    out = []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        state = observer_step(state, body.v, held, obs)
        u = command(t, body.p, body.v)
        held = compensate(u, state.d_hat, 10.0) if compensated else u
        for _ in range(SUB):
            body, _ = plant_step(body, model, held, DT / SUB, wind)
        out.append((t, body.p[0].copy(), body.v[0].copy(), state.d_hat[0].copy()))
    return out


def test_constant_disturbance_is_found_without_steady_error():
    # a thrust bias (what a wrong hover-thrust estimate gives): nothing commanded, yet the vehicle
    # accelerates; the estimate converges to the bias (error dynamics ω = 2 rad/s, ζ = 1)
    model = PlantModel("bias", bias_mps2=(0.0, 0.8, -0.3))
    out = run(model, params(0.0, 0.0), 6.0, lambda t, p, v: np.zeros((1, 3)), False)
    assert_allclose(out[-1][3], [0.0, 0.8, -0.3], atol=0.01)
    early = next(o for o in out if o[0] >= 0.5)
    assert 0.1 < early[3][1] < 0.6  # still on its way after 0.5 s: no faster than its bandwidth


def test_exact_nominal_model_and_no_disturbance_leave_the_estimate_at_zero():
    model = PlantModel("nominal", delay_s=(0.1, 0.1, 0.1), tau_s=(0.0, 0.0, 0.0))
    out = run(model, params(0.1, 0.0), 4.0, lambda t, p, v: np.array([[np.sin(3 * t), 2.0 * np.cos(t), -1.0]]), False)
    assert max(np.abs(o[3]).max() for o in out) < 1e-9


def test_compensation_holds_a_cruise_on_px4_drag():
    # follow a target at 1.5 m/s with the PD of the tunnel mission: uncompensated, the 1 /s drag
    # leaves the vehicle ~0.5 m behind (1.5 m/s² / k_p); compensated, the lag vanishes.
    def law(t, p, v):
        target = np.array([[1.5 * t, 0.0, 0.0]])
        return 3.0 * (target - p) + 3.0 * (np.array([[1.5, 0.0, 0.0]]) - v)

    without = run(PX4_SIH, params(), 20.0, law, False)
    with_dob = run(PX4_SIH, params(), 20.0, law, True)
    lag_without = 1.5 * without[-1][0] - without[-1][1][0]
    lag_with = 1.5 * with_dob[-1][0] - with_dob[-1][1][0]
    assert lag_without > 0.4
    assert abs(lag_with) < 0.05
    assert_allclose(with_dob[-1][3][0], -1.5, atol=0.05)  # the estimate is the drag at 1.5 m/s


def test_vectorised_over_vehicles_equals_one_at_a_time():
    rng = np.random.default_rng(3)
    obs = params()
    v = rng.normal(size=(40, 4, 3))
    held = rng.normal(size=(40, 4, 3))
    batch = observer_init((4,), obs)
    singles = [observer_init((1,), obs) for _ in range(4)]
    for k in range(40):
        batch = observer_step(batch, v[k], held[k], obs)
        for j in range(4):
            singles[j] = observer_step(singles[j], v[k, j : j + 1], held[k, j : j + 1], obs)
    assert_allclose(batch.d_hat, np.concatenate([s.d_hat for s in singles]), rtol=0, atol=1e-12)
