"""Avoidance in the simulator (issue 3): a whole mission with obstacles in the formation's path."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from .conftest import simulated

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def flights(mission):
    # The bare core: no avoidance field and no safety filter (issue 12), which alone keeps it clear.
    off = replace(
        mission, avoidance=replace(mission.avoidance, enabled=False), safety=replace(mission.safety, enabled=False)
    )
    return {
        "event": simulated(mission, 42, "event"),  # the same flights as tests/test_sim.py's: shared
        "periodic": simulated(mission, 42, "periodic"),
        "off": simulated(off, 2, "event"),
        "on": simulated(mission, 2, "event"),
    }


def test_without_avoidance_the_cross_hits_obstacles_and_with_it_does_not(flights):
    # Seed 2 puts obstacles in the followers' lanes: the bare core flies into them.
    assert flights["off"].metrics["collisions"]["obstacle"] > 0
    on = flights["on"].metrics
    assert on["collisions"]["total"] == 0
    assert on["min_obstacle_clearance_m"] >= 0.2  # centre distance ≥ d_safe = 1.7 m
    assert on["reached_goal"]


def test_avoidance_weight_rises_only_near_obstacles(flights):
    r = flights["event"]
    tr, av = r.trajectory, r.avoidance
    rho = av.rho[: tr.length]
    d = r.world.obstacles.centre_distances(tr.p).min(axis=-1)
    assert np.all((rho >= 0.05 - 1e-12) & (rho <= 1.0))
    assert (d < 3.0).any() and rho[d < 3.0].min() > 0.25  # near an obstacle avoidance has a large share
    assert np.median(rho[d > 12.0]) < 0.1  # far from all of them formation dominates
    assert av.metrics(0.02)["near_miss_time_s"] >= 0.0


def test_event_policy_with_avoidance_keeps_rate_and_accuracy(flights):
    ev, per = flights["event"].metrics, flights["periodic"].metrics
    assert ev["setpoint_rate_hz"] <= 10.0
    assert ev["formation_error_p50_m"] <= 1.0 and ev["formation_error_p90_m"] <= 2.5
    # The event/periodic accuracy bound lives in tests/test_sim.py.
    assert ev["collisions"]["total"] == 0 and per["collisions"]["total"] == 0


def test_close_pass_map_lands_where_the_vehicles_passed(flights, tmp_path, mission):
    from swarmgcs.sim.avoidance_plots import risk_grid, write_avoidance_plots, write_bench_plots
    from swarmgcs.sim.avoidance_record import NEAR_MISS_M, RISK_CELL_M, RISK_X_M, RISK_Y_M

    r = flights["event"]
    m = r.metrics
    grid, used = risk_grid([m, m], 0.02)
    assert used == 2
    np.testing.assert_allclose(grid.sum(), m["near_miss_time_s"])  # mean over the two copies
    # Every counted cell holds a vehicle position within NEAR_MISS_M + 1.5 m of an obstacle centre.
    tr = r.trajectory
    d = r.world.obstacles.centre_distances(tr.p).min(axis=-1)
    close = tr.p[d - 1.5 < NEAR_MISS_M]
    cells = {(int((x - RISK_X_M[0]) // RISK_CELL_M), int((y - RISK_Y_M[0]) // RISK_CELL_M)) for x, y in close[:, :2]}
    assert {(ix, iy) for ix, iy, _ in m["near_miss_cells"]} <= cells
    assert write_avoidance_plots(r, mission, tmp_path) == ["avoidance_topdown.png"]
    assert write_bench_plots([m, m], mission, tmp_path) == ["collision_risk.png", "formation_error_cdf.png"]
    assert all((tmp_path / f).stat().st_size > 10_000 for f in ("avoidance_topdown.png", "collision_risk.png"))


def test_perception_frames_are_held_between_ticks(mission, monkeypatch):
    """At perception.rate_hz 25 (control 50 Hz) the step perceives on every second tick; between
    frames the fresh tracking command is blended with the last frame's F_OF and weights."""
    import swarmgcs.core.avoidance_loop as loop
    from swarmgcs.core.blending import blend

    assert mission.perception.rate_hz == 25.0 and mission.perception_frame_ticks == 2
    world = mission.build_world(42)
    plan = loop.AvoidancePlan.build(mission, world)
    init = loop.avoidance_init(5)
    state = init
    calls = []
    real = loop.avoidance_command
    monkeypatch.setattr(loop, "avoidance_command", lambda *a, **k: calls.append(1) or real(*a, **k))
    p = world.obstacles.centres_m[:5] + [[0.0, 2.5, 0.0]]  # beside five obstacles: avoidance has a say
    v = np.tile([1.0, 0.0, 0.0], (5, 1))
    closest = world.tunnel.closest(p)
    held = np.zeros((5, 3))
    outs = []
    for k in range(4):
        u_track = np.full((5, 3), 0.1 * k)
        before = state
        state, tick = loop.avoidance_step(state, plan, p, v, u_track, closest, 0.3, 1.0, held)
        outs.append(tick.command_mps2)
        assert tick.rho_avoid.shape == (5,)  # ρ_avoid for the caller to record on every tick
        if k % 2 == 0:
            frame = tick.perceived
            assert frame is not None and state.frame is frame and np.allclose(outs[-1], frame.u)
            assert state.r_nb is frame.field.r and state.t_nb is frame.field.t  # broadcast for the next frame
        else:  # not perceived again: the last frame's field with this tick's tracking command
            assert tick.perceived is None and state.frame is before.frame
            np.testing.assert_allclose(
                outs[-1], blend(u_track, frame.f_of, frame.rho_form, frame.rho_avoid, mission.limits.a_max_mps2)
            )
    assert len(calls) == 2
    assert not np.allclose(outs[0], outs[1])  # the tracking command still moves every tick
    assert init.frame is None and init.to_frame == 0 and not init.r_nb.any()  # pure: the first state is untouched


def test_a_vehicle_on_a_slot_near_the_wall_feels_the_wall_from_its_slot(mission):
    """Issue 12: a slot the fit puts 2.5 m from the wall. On it, the wall field and the blend's
    avoidance weight are those of a wall ``slot_wall_m`` (5 m) away, so the vehicle is not pushed
    off its slot; at the wall itself the field is the article's (a stretched zero is zero)."""
    import swarmgcs.core.avoidance_loop as loop
    from swarmgcs.world.obstacles import Obstacles

    world = replace(mission.build_world(42), obstacles=Obstacles(np.zeros((0, 3)), np.zeros(0)))
    plan = loop.AvoidancePlan.build(mission, world)
    assert plan.slot_wall_m == 5.0
    t = 0.5
    axis = world.tunnel.centreline(t)
    radius = float(world.tunnel.radius(t))
    up = np.array([0.0, 0.0, 1.0])
    slot = axis + (radius - 2.5) * up  # 2.5 m from the wall, straight up
    for d_wall, stretched in ((2.5, True), (0.05, False)):
        p = (axis + (radius - d_wall) * up)[None, :]
        v = np.array([[1.0, 0.0, 0.0]])
        closest = world.tunnel.closest(p)
        u = np.zeros((1, 3))
        _, plain = loop.avoidance_step(loop.avoidance_init(1), plan, p, v, u, closest, 0.3, 1.0, u)
        _, felt = loop.avoidance_step(loop.avoidance_init(1), plan, p, v, u, closest, 0.3, 1.0, u, slot[None, :])
        w_plain, w_felt = (float(np.linalg.norm(x.perceived.field.w)) for x in (plain, felt))
        if stretched:
            # about φ(5 m) = 1 − exp(−4/25) = 0.15 (the bore bends: the slot's own wall distance
            # is measured at its closest axis point), against φ(2.5 m) = 0.47 unstretched
            assert felt.rho_avoid[0] < 0.2 and plain.rho_avoid[0] > 0.4
            assert w_felt < 0.5 * w_plain
        else:
            assert felt.rho_avoid[0] > 0.99 and w_felt == pytest.approx(w_plain, rel=0.05)
