"""One swarm tick (core/swarm.py): what the simulator and the live ground station both call."""

from dataclasses import replace

import numpy as np

from swarmgcs.core.dynamics import point_mass_step
from swarmgcs.core.swarm import SwarmPlan, swarm_init, swarm_step


def _fly(mission, t0_s, ticks):
    """``ticks`` steps of the bare core from the staging positions, the clock starting at ``t0_s``."""
    m = replace(mission, avoidance=replace(mission.avoidance, enabled=False))
    world = m.build_world(42)
    p = np.array([v.staging_m for v in m.vehicles], dtype=float)
    v = np.zeros_like(p)
    plan = SwarmPlan.build(m, world, p[m.leader_index])
    state = swarm_init(len(p), plan)
    sent, go_at = [], None
    for k in range(ticks):
        state, tick = swarm_step(state, plan, p, v, t0_s + k * m.dt_s)
        sent.append(tick.sent.copy())
        if go_at is None and state.go:
            go_at = k
        p, v = point_mass_step(p, v, tick.held_mps2, m.dt_s, m.limits.v_max_mps, m.limits.a_max_mps2)
    return np.array(sent), p, go_at, state


def test_the_traverse_clock_starts_at_the_first_step(mission):
    """The live ground station reaches the formation phase with its mission clock already past
    take-off and staging (30-60 s): the progress factor, the form-up timeout and the avoidance
    progress must count from the first step, as in the simulator, or form-up is skipped."""
    ticks = int(mission.formation.formup_timeout_s / mission.dt_s) + 100
    sent0, p0, go0, st0 = _fly(mission, 0.0, ticks)
    sent1, p1, go1, st1 = _fly(mission, 1000.0, ticks)
    assert go0 is not None and go0 > 10  # the cross formed up first, it did not go at once
    # Clock rounding (1000 + k·dt) can move a trigger's cooldown end, so form-up by a tick.
    assert abs(go1 - go0) <= 1
    assert abs(st1.formup_time_s - st0.formup_time_s) <= mission.dt_s + 1e-9  # from the first step
    # The same flight: clock rounding may move a keep-alive by a tick, nothing more.
    assert abs(sent1.sum() - sent0.sum()) <= 0.02 * sent0.sum()
    # a form-up one tick apart shifts the cruise by one tick: 1.5 m/s · 20 ms = 3 cm
    np.testing.assert_allclose(p1, p0, rtol=0, atol=0.01 + mission.leader.cruise_speed_mps * mission.dt_s)


def test_the_step_with_avoidance_is_pure(mission):
    """Avoidance's memory (issue 14) is part of the state: stepping the same state twice gives
    the same tick and state, and the state passed in is left as it was."""
    world = mission.build_world(2)  # seed 2: obstacles in the followers' lanes
    p = np.array([v.staging_m for v in mission.vehicles], dtype=float)
    v = np.zeros_like(p)
    plan = SwarmPlan.build(mission, world, p[mission.leader_index])
    assert plan.avoidance is not None
    state = swarm_init(len(p), plan)
    for k in range(40):
        state, tick = swarm_step(state, plan, p, v, k * mission.dt_s)
        p, v = point_mass_step(p, v, tick.held_mps2, mission.dt_s, mission.limits.v_max_mps, mission.limits.a_max_mps2)
    r_nb = state.avoidance.r_nb.copy()
    a_state, a_tick = swarm_step(state, plan, p, v, 40 * mission.dt_s)
    b_state, b_tick = swarm_step(state, plan, p, v, 40 * mission.dt_s)
    np.testing.assert_array_equal(a_tick.command_mps2, b_tick.command_mps2)
    np.testing.assert_array_equal(a_tick.avoidance.rho_avoid, b_tick.avoidance.rho_avoid)
    assert a_state.avoidance.to_frame == b_state.avoidance.to_frame
    np.testing.assert_array_equal(a_state.avoidance.r_nb, b_state.avoidance.r_nb)
    np.testing.assert_array_equal(state.avoidance.r_nb, r_nb)


def _coast(mission, compensate: str, rho_form: float) -> float:
    """Speed after 6 s of a vehicle on PX4 SIH that cruised at 4 m/s for 10 s (the observer has
    learnt the drag) and is then given a blended command of zero, the observer's compensation as
    ``compensate`` with the blend's formation weight ``rho_form``."""
    from swarmgcs.core.dynamics import plant_init, plant_step
    from swarmgcs.core.plant_models import PX4_SIH
    from swarmgcs.core.swarm import shape_command

    m = replace(
        mission,
        observer=replace(mission.observer, compensate=compensate),
        transmission=replace(mission.transmission, lead_s=0.0),
    )
    world = m.build_world(42)
    p = np.array([v.staging_m for v in m.vehicles], dtype=float)
    plan = SwarmPlan.build(m, world, p[m.leader_index])
    state = swarm_init(len(p), plan)
    obs, tx = state.observer, state.transmission
    sub = int(round(m.dt_s / m.plant.step_s))
    body = plant_init(p, np.tile([4.0, 0.0, 0.0], (len(p), 1)), PX4_SIH, m.plant.step_s)
    fired = np.zeros(len(p), dtype=bool)
    cruise = np.tile([4.0, 0.0, 0.0], (len(p), 1))
    for k in range(int(round(16.0 / m.dt_s))):
        coasting = k * m.dt_s >= 10.0
        blended = np.zeros_like(p) if coasting else 3.0 * (cruise - body.v)
        rho = np.full(len(p), rho_form if coasting else 1.0)
        obs, tx, command = shape_command(plan, obs, tx, body.v, blended, fired, k * m.dt_s, None, rho)
        tx = tx._replace(held_mps2=command)
        for _ in range(sub):
            body, _ = plant_step(body, PX4_SIH, command, m.plant.step_s)
    return float(np.linalg.norm(body.v, axis=1).max())


def test_where_avoidance_dominates_the_drag_is_left_to_damp(mission):
    """Issue 12 (family ``narrow``): with avoidance at 0.9 of the blend, compensating PX4's drag in
    full left a vehicle undamped, coasting on at 4 m/s (it overshot its slot by 22 m); with only
    the formation's share compensated the drag brakes it. Where the formation has all the weight
    both compensate in full, so the vehicle holds its speed (what issue 11's cruise needs)."""
    full = _coast(mission, "full", 0.1)
    shared = _coast(mission, "formation", 0.1)
    assert full > 3.5  # the observer learns the drag and cancels it: the vehicle coasts
    assert shared < 1.0  # 90 % of the drag left: it slows as the plant's own drag would slow it
    # the formation at full weight: the same setpoint to the bit as full compensation
    from swarmgcs.core.swarm import shape_command

    world = mission.build_world(42)
    p = np.array([v.staging_m for v in mission.vehicles], dtype=float)
    outs = []
    for compensate in ("full", "formation"):
        m = replace(mission, observer=replace(mission.observer, compensate=compensate))
        plan = SwarmPlan.build(m, world, p[m.leader_index])
        state = swarm_init(len(p), plan)
        obs = state.observer._replace(d_hat=np.random.default_rng(1).normal(0.0, 2.0, p.shape))
        v = np.full(p.shape, 2.0)
        fired = np.zeros(len(p), dtype=bool)
        outs.append(
            shape_command(plan, obs, state.transmission, v, np.ones(p.shape), fired, 0.0, None, np.ones(len(p)))[2]
        )
    assert np.array_equal(outs[0], outs[1]) and not np.array_equal(outs[0], np.ones(p.shape))
