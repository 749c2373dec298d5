"""Point-to-point flight cannot oscillate (issue 11, item 5): the fly-to law of the runner
(:func:`swarmgcs.core.fly_to.fly_to_step`, what ``FlightRunner._fly_to`` calls) against the
identified plants, and the old step law on the same plant for comparison.

On real ArduPilot SITL (GUID_OPTIONS 48) the step law swung ±11 m about the landing points with a
growing speed amplitude until the timeout; the fitted plant ``ARDUPILOT`` reproduces that.
"""

import numpy as np
import pytest

from swarmgcs.core.aetipc import AetipcParams, aetipc_step, controller_init
from swarmgcs.core.dynamics import plant_init, plant_step
from swarmgcs.core.fly_to import fly_to_init, fly_to_step
from swarmgcs.core.plant_models import ARDUPILOT, ARDUPILOT_GUIDED, PX4_SIH
from swarmgcs.core.reference import segment_duration_s
from swarmgcs.core.transmission import transmission_init, transmission_step

PHYSICS_STEPS = 2  # 100 Hz plant under 50 Hz control, as the emulator
KEEPALIVE_S = 0.4
TOL_M, TOL_MPS = 1.0, 0.5  # the runner's arrival: within 1 m and under 0.5 m/s


def _fly(mission, model, p0, targets, seconds, new=True, lag_ticks=0):
    """Fly the law for ``seconds``; returns per-tick arrays and when the runner would have
    called it arrived (None: never)."""
    params = AetipcParams.from_mission(mission)
    dt = mission.dt_s
    h = dt / PHYSICS_STEPS
    n = len(p0)
    plant = plant_init(p0, np.zeros((n, 3)), model, h)
    if new:
        st = fly_to_init(p0, targets, mission.fly_to, params)
        direction = st.plan.direction
    else:
        ctrl, tx = controller_init((n,), params), transmission_init((n,))
        d = targets - p0
        direction = d / np.linalg.norm(d, axis=1, keepdims=True)
    seen = [(plant.p.copy(), plant.v.copy())] * (lag_ticks + 1)  # telemetry lag_ticks old
    arrived_s = None
    past, err, speed, held_norm, sent = [], [], [], [], 0
    for k in range(int(round(seconds / dt))):
        t = k * dt
        p, v = seen[-1 - lag_ticks]
        if new:
            st, tick = fly_to_step(st, p, v, t, t, params, mission.transmission, KEEPALIVE_S)
            held, ref_done, fired_sent = tick.held_mps2, tick.reference_arrived, tick.sent
        else:
            ctrl, out = aetipc_step(ctrl, targets - p, -v, v, np.full(n, np.inf), t, 0.0, params)
            tx, fired_sent = transmission_step(tx, out.command_mps2, out.fired, t, mission.transmission, KEEPALIVE_S)
            held, ref_done = tx.held_mps2, True
        sent += int(fired_sent.sum())
        e = np.linalg.norm(targets - p, axis=1)
        if arrived_s is None and ref_done and (e < TOL_M).all() and (np.linalg.norm(v, axis=1) < TOL_MPS).all():
            arrived_s = t
        past.append(np.einsum("ni,ni->n", plant.p - targets, direction))  # > 0: beyond the target
        err.append(np.linalg.norm(plant.p - targets, axis=1))
        speed.append(np.linalg.norm(plant.v, axis=1))
        held_norm.append(np.linalg.norm(held, axis=1))
        for _ in range(PHYSICS_STEPS):
            plant, _ = plant_step(plant, model, held, h)
        seen = seen[-lag_ticks - 1 :] + [(plant.p.copy(), plant.v.copy())]
    t = np.arange(len(err)) * dt
    return dict(
        t=t,
        past=np.array(past),
        err=np.array(err),
        speed=np.array(speed),
        held=np.array(held_norm),
        arrived_s=arrived_s,
        rate_hz=sent / n / seconds,
        duration_s=segment_duration_s(st.plan, dt) if new else None,
    )


P0 = np.array([[0.0, 0.0, 20.0]])
TARGET = np.array([[20.0, 0.0, 20.0]])  # the finish's ~20 m leg to a landing point


def test_the_finish_on_the_ardupilot_plant_arrives_without_overshoot(mission):
    r = _fly(mission, ARDUPILOT, P0, TARGET, 60.0)
    # Measured: the reference takes 16.4 s (20 m at 1.5 m/s, 3 s of ramps); the vehicle is within
    # 1 m and 0.5 m/s when it ends (16.3 s), 0.18 m past the target at most, then settles.
    assert r["duration_s"] == pytest.approx(16.4, abs=0.1)
    assert r["arrived_s"] is not None and r["arrived_s"] <= r["duration_s"] + 1.0
    assert r["past"].max() <= 0.5  # the bound: half the arrival tolerance (measured 0.18 m)
    after = r["t"] >= r["arrived_s"]
    assert r["err"][after].max() < TOL_M and r["speed"][after].max() < TOL_MPS  # it stays arrived
    assert r["err"][-250:].max() < 0.05 and r["speed"][-250:].max() < 0.02  # settled: no limit cycle
    # never faster than the reference's speed by much, no sustained large commands (one impulse
    # tick of 3.25 m/s² at 3.5 s; real SITL under the step law saw 5-8 m/s² for a minute)
    assert r["speed"].max() < 1.5 + 0.3
    assert r["held"].max() < 4.0 and np.median(r["held"]) < 0.2
    assert r["rate_hz"] < 10.0  # still event-triggered (measured ~3 Hz)


def test_the_old_step_law_on_the_same_plant_swings_about_the_target(mission):
    # the step law as it flew the real finish: Table 1's gains, no clipped error (issue 11)
    from dataclasses import replace

    as_flown = replace(mission, gains=replace(mission.gains, k_p=2.0, k_d=1.5, e_max_m=0.0))
    old = _fly(as_flown, ARDUPILOT, P0, TARGET, 60.0, new=False)
    new = _fly(mission, ARDUPILOT, P0, TARGET, 60.0)
    # Measured (the step law): 13.6 m past the target, never arrives in 60 s, still swinging
    # ±12.6 m at up to 8 m/s over the last 30 s, commands saturated at a_max 10 m/s².
    assert old["arrived_s"] is None
    assert old["past"].max() > 5.0
    last = old["t"] >= 30.0
    assert old["err"][last].max() > 5.0 and old["speed"][last].max() > 3.0
    assert old["held"].max() > 5.0
    assert new["past"].max() * 20 < old["past"].max()


@pytest.mark.parametrize("model", [ARDUPILOT, PX4_SIH, ARDUPILOT_GUIDED], ids=lambda m: m.name)
@pytest.mark.parametrize("lag_ticks", [0, 3])
def test_several_vehicles_in_3d_with_stale_telemetry_arrive_together_on_every_plant(mission, model, lag_ticks):
    rng = np.random.default_rng(lag_ticks)
    p0 = rng.uniform(-10.0, 10.0, (5, 3)) + [0.0, 0.0, 20.0]
    targets = p0 + rng.normal(size=(5, 3)) * [15.0, 15.0, 3.0]
    r_s = 45.0
    r = _fly(mission, model, p0, targets, r_s, lag_ticks=lag_ticks)
    # Measured: arrival within 0.15 s of the reference's end, at most 0.22 m past a target
    # (ardupilot_guided), telemetry 60 ms old or not.
    assert r["arrived_s"] is not None and r["arrived_s"] <= r["duration_s"] + 1.0 < r_s
    assert r["past"].max() <= 0.5
    assert r["err"][-50:].max() < 0.1
