"""The safety filter (issue 12 part 2): the projection against a plain per-vehicle QP, and the
hand-built worst cases flown in closed loop on every plant, each keeping its margin.

The closed loop here is the filter alone between a nominal command that aims at the hazard and
the plant: the vehicle holds its setpoint, and a new one is sent only every ``HOLD_TICKS``
(an event trigger at its sparsest) or when the filter says the held one is no longer safe.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import LinearConstraint, NonlinearConstraint, minimize

from swarmgcs.core.dynamics import plant_init, plant_step
from swarmgcs.core.plant_models import by_name
from swarmgcs.core.safety import (
    Constraints,
    SafetyParams,
    SafetyPlan,
    constraints,
    plant_lag_s,
    project,
    safety_filter,
    safety_init,
    violation,
)
from swarmgcs.world.tunnel import Tunnel

DT_S = 0.02  #: the control period of the article's missions (50 Hz)
STEP_S = 0.01  #: the plant's physics step (the emulator's 100 Hz)
HOLD_TICKS = 50  #: the nominal command is resent once a second: the hold is long
R_UAV_M = 0.5
MARGIN_M = 0.5
TOLERANCE_M = 0.05  #: what the sampled, predicted barrier may lose of its margin (one tick's travel at 2.5 m/s)
PLANTS = ("ideal", "px4_sih", "ardupilot")
#: The command limit per plant: the mission's a_max capped at 0.9 g tan(tilt) (Mission.for_autopilot).
A_MAX = {
    "ideal": 10.0,
    "px4_sih": 0.9 * 9.80665 * math.tan(math.radians(45.0)),
    "ardupilot": 0.9 * 9.80665 * math.tan(math.radians(30.0)),
}


def params(plant: str, **over: float) -> SafetyParams:
    model = by_name(plant, 12.0, 10.0)
    a_max = A_MAX[plant]
    brake = 0.5 * a_max
    values = dict(
        r_uav_m=R_UAV_M,
        margin_m=MARGIN_M,
        brake_mps2=brake,
        gamma_per_s=2.0,
        lag_s=plant_lag_s(model, brake) + DT_S,
        dt_s=DT_S,
        a_max_mps2=a_max,
        max_constraints=4,
        sweeps=12,
        hold_tolerance_mps2=0.05,
        mouth_m=5.0,
    )
    values.update(over)
    return SafetyParams(**values)  # type: ignore[arg-type]


def straight_tunnel(radius_m: float, length_m: float = 200.0) -> Tunnel:
    return Tunnel((0.0, 0.0, 20.0), (length_m, 0.0, 20.0), 0.0, radius_m, 0.0, radius_m)


def fly(plan: SafetyPlan, plant: str, p0, v0, nominal, seconds: float):
    """Fly the filtered nominal command; returns the positions ``(T, N, 3)`` and the forced sends."""
    model = by_name(plant, 12.0, 10.0)
    p, v = np.array(p0, float), np.array(v0, float)
    body = plant_init(p, v, model, STEP_S)
    held = np.zeros_like(p)
    state = safety_init(p)
    out, forced = [p.copy()], 0
    for k in range(int(seconds / DT_S)):
        state, safe = safety_filter(plan, state, p, v, nominal(p, v), held)
        send = safe.unsafe_held | (k % HOLD_TICKS == 0)
        forced += int(np.count_nonzero(safe.unsafe_held & (k % HOLD_TICKS != 0)))
        held = np.where(send[:, None], safe.command_mps2, held)
        for _ in range(round(DT_S / STEP_S)):
            body, _ = plant_step(body, model, held, STEP_S)
        p, v = body.p, body.v
        out.append(p.copy())
    return np.array(out), forced


def toward(target, gain: float = 3.0, a_max: float = 10.0):
    """A nominal law that drives at ``target`` and does not care what is in the way."""
    target = np.asarray(target, float)

    def law(p, v):
        u = gain * (target - p) - 1.0 * v
        norm = np.linalg.norm(u, axis=-1, keepdims=True)
        return u * np.minimum(1.0, a_max / np.maximum(norm, 1e-9))

    return law


def stop_distance(speed: float, p: SafetyParams, brake: float) -> float:
    return speed * p.lag_s + speed * speed / (2.0 * brake)


@pytest.mark.parametrize("plant", PLANTS)
def test_head_on_pair_at_v_max_keeps_its_separation(plant):
    q = params(plant)
    plan = SafetyPlan.build(q, None, np.zeros((0, 3)), np.zeros(0))
    v_max = 12.0
    gap = 2.0 * stop_distance(v_max, q, q.brake_mps2) + 2.0 * R_UAV_M + MARGIN_M + 2.0
    p0 = [[0.0, 0.0, 20.0], [gap, 0.0, 20.0]]
    v0 = [[v_max, 0.0, 0.0], [-v_max, 0.0, 0.0]]
    # Each aims at where the other started: straight through it.
    targets = np.array([[gap, 0.0, 20.0], [0.0, 0.0, 20.0]])
    track, forced = fly(plan, plant, p0, v0, toward(targets, a_max=q.a_max_mps2), 8.0)
    sep = np.linalg.norm(track[:, 0] - track[:, 1], axis=-1)
    assert sep.min() >= 2.0 * R_UAV_M + MARGIN_M - TOLERANCE_M
    assert forced > 0  # the held setpoint (full speed ahead) was overridden between the rare sends


@pytest.mark.parametrize("plant", PLANTS)
def test_vehicle_aimed_at_the_wall_at_v_max_keeps_its_clearance(plant):
    q = params(plant)
    radius = 20.0
    plan = SafetyPlan.build(q, straight_tunnel(radius), np.zeros((0, 3)), np.zeros(0))
    # At v_max along the bore, drifting into the wall as fast as it can still stop from the axis.
    room = radius - R_UAV_M - MARGIN_M
    v_radial = 0.0
    while stop_distance(v_radial + 0.1, q, q.brake_mps2) < room - 1.0:
        v_radial += 0.1
    v_axial = math.sqrt(max(12.0**2 - v_radial**2, 0.0))
    p0 = [[20.0, 0.0, 20.0]]
    v0 = [[v_axial, v_radial, 0.0]]
    target = np.array([[180.0, 2.0 * radius, 20.0]])  # beyond the wall
    track, _ = fly(plan, plant, p0, v0, toward(target, a_max=q.a_max_mps2), 6.0)
    lateral = np.linalg.norm(track[:, 0, 1:] - np.array([0.0, 20.0]), axis=-1)
    clearance = radius - lateral - R_UAV_M
    assert clearance.min() >= MARGIN_M - TOLERANCE_M
    assert v_radial >= 4.0  # the case is a hard one: metres per second into the wall


@pytest.mark.parametrize("plant", PLANTS)
def test_obstacle_dead_ahead_at_the_blind_zone_edge(plant):
    q = params(plant)
    r_o = 1.0
    blind = 3.0  # Table 1 r_blind: first seen with its surface 3 m ahead
    plan = SafetyPlan.build(q, straight_tunnel(20.0), np.array([[20.0 + r_o + blind, 0.0, 20.0]]), np.array([r_o]))
    speed = 1.5  # the leader's cruise
    track, _ = fly(plan, plant, [[20.0, 0.0, 20.0]], [[speed, 0.0, 0.0]], toward([[60.0, 0.0, 20.0]]), 8.0)
    gap = np.linalg.norm(track[:, 0] - np.array([20.0 + r_o + blind, 0.0, 20.0]), axis=-1) - r_o - R_UAV_M
    assert gap.min() >= MARGIN_M - TOLERANCE_M


@pytest.mark.parametrize("plant", PLANTS)
def test_two_vehicles_squeezed_between_an_obstacle_and_the_wall(plant):
    q = params(plant)
    radius, r_o = 10.0, 1.0
    # The obstacle leaves a 3.4 m gap to the wall: room for one vehicle and its margins at a time.
    centre = np.array([40.0, radius - 3.4 - r_o, 20.0])
    plan = SafetyPlan.build(q, straight_tunnel(radius), centre[None], np.array([r_o]))
    # Side by side, 2 m apart, 0.7 m off the wall: the inner one is aimed at the obstacle's edge.
    p0 = [[25.0, radius - 3.2, 20.0], [25.0, radius - 1.2, 20.0]]
    v0 = [[2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]
    targets = np.array([[70.0, radius - 3.2, 20.0], [70.0, radius - 1.2, 20.0]])
    track, _ = fly(plan, plant, p0, v0, toward(targets, gain=1.0), 25.0)
    wall = radius - np.linalg.norm(track[..., 1:] - np.array([0.0, 20.0]), axis=-1) - R_UAV_M
    obstacle = np.linalg.norm(track - centre, axis=-1) - r_o - R_UAV_M
    pair = np.linalg.norm(track[:, 0] - track[:, 1], axis=-1) - 2.0 * R_UAV_M
    assert wall.min() >= MARGIN_M - TOLERANCE_M
    assert obstacle.min() >= MARGIN_M - TOLERANCE_M
    assert pair.min() >= MARGIN_M - TOLERANCE_M


def test_projection_equals_a_plain_qp_per_vehicle():
    """Dykstra's projection, vectorised over vehicles, against SLSQP one vehicle at a time."""
    rng = np.random.default_rng(7)
    n, k, a_max = 40, 4, 5.0
    normal = rng.normal(size=(n, k, 3))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    # Feasible by construction: a point inside the ball satisfies every constraint with slack.
    inner = rng.normal(size=(n, 3))
    inner *= (0.5 * a_max / np.linalg.norm(inner, axis=-1))[:, None]
    bound = np.einsum("nki,ni->nk", normal, inner) - rng.uniform(0.0, 1.0, size=(n, k))
    u0 = rng.normal(scale=4.0, size=(n, 3))
    cons = Constraints(normal, bound)
    fast = project(u0, cons, np.zeros((n, 3)), a_max, k, 400)
    assert violation(fast, cons, np.zeros((n, 3))).max() <= 1e-6
    assert (np.linalg.norm(fast, axis=-1) <= a_max + 1e-9).all()
    ball = NonlinearConstraint(
        lambda u: u @ u, -np.inf, a_max**2, jac=lambda u: 2.0 * u, hess=lambda u, lam: 2.0 * lam[0] * np.eye(3)
    )
    for i in range(n):
        res = minimize(
            lambda u, i=i: float(((u - u0[i]) ** 2).sum()),
            inner[i],
            jac=lambda u, i=i: 2.0 * (u - u0[i]),
            hess=lambda u: 2.0 * np.eye(3),
            constraints=[LinearConstraint(normal[i], bound[i], np.inf), ball],
            method="trust-constr",
            options={"gtol": 1e-10, "xtol": 1e-12, "maxiter": 5000},
        )
        # The projection is unique: the reference's point, and never a worse one.
        assert float(((fast[i] - u0[i]) ** 2).sum()) <= res.fun + 1e-6
        np.testing.assert_allclose(fast[i], res.x, atol=1e-3)


def test_filter_leaves_a_safe_command_untouched_to_the_bit():
    q = params("px4_sih")
    plan = SafetyPlan.build(q, straight_tunnel(20.0), np.array([[60.0, 5.0, 20.0]]), np.array([1.0]))
    p = np.array([[20.0, 0.0, 20.0], [20.0, 8.0, 20.0]])
    v = np.array([[1.5, 0.0, 0.0], [1.5, 0.0, 0.0]])
    u = np.array([[0.3, -0.2, 0.1], [0.0, 0.4, -0.3]])
    _, out = safety_filter(plan, safety_init(p, u), p, v, u, u)
    assert out.command_mps2 is u or np.array_equal(out.command_mps2, u)
    assert not out.acted.any() and not out.unsafe_held.any()


def test_a_pair_shares_its_constraint_half_and_half():
    q = params("ideal")
    plan = SafetyPlan.build(q, None, np.zeros((0, 3)), np.zeros(0))
    p = np.array([[0.0, 0.0, 20.0], [4.0, 0.0, 20.0]])
    v = np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    cons = constraints(plan, p, v, np.zeros((2, 3)))
    # Vehicle 0's constraint on vehicle 1 and vehicle 1's on vehicle 0: opposite normals, equal bounds.
    np.testing.assert_allclose(cons.normal[0, 1], -cons.normal[1, 0])
    assert cons.bound[0, 1] == pytest.approx(cons.bound[1, 0])
    assert cons.bound[0, 0] == -np.inf  # a vehicle and itself
    _, out = safety_filter(plan, safety_init(p), p, v, np.zeros((2, 3)), np.zeros((2, 3)))
    assert out.acted.all()
    # Both brake: 0 pushed back along −x, 1 along +x, by the same amount.
    assert out.command_mps2[0, 0] < 0.0 < out.command_mps2[1, 0]
    assert out.command_mps2[0, 0] == pytest.approx(-out.command_mps2[1, 0])
    assert violation(out.command_mps2, cons, np.zeros((2, 3))).max() <= 1e-6


def test_the_filter_alone_keeps_the_bare_core_out_of_the_obstacles():
    """The article's mission without avoidance flies through obstacles (4 contacts, seed 42, PX4
    SIH); with only the safety filter, none, and the margin is kept."""
    from dataclasses import replace

    from swarmgcs.mission import load_mission
    from swarmgcs.sim.simulator import simulate

    m = load_mission(Path(__file__).resolve().parents[1] / "missions" / "tunnel.yaml")
    bare = replace(m, avoidance=replace(m.avoidance, enabled=False))
    metrics = simulate(bare, 42, plant="px4_sih").metrics
    assert metrics["reached_goal"]
    assert metrics["collisions"]["total"] == 0
    assert metrics["min_obstacle_clearance_m"] >= m.safety.margin_m - TOLERANCE_M
    assert metrics["safety"]["vehicles_acted_on"] >= 1 and metrics["safety"]["forced_sends"] >= 1


def test_a_vehicle_falling_back_into_the_exit_from_outside_the_bore_stops_at_the_face():
    # Past the exit plane, outside the bore's disc, backing at 4 m/s toward the exit face (the rock
    # round the opening): the face is a wall within mouth_m of the plane (mixed seed 19 came
    # within 0.14 m of the rim).
    q = params("px4_sih")
    radius, length = 6.0, 100.0
    plan = SafetyPlan.build(q, straight_tunnel(radius, length), np.zeros((0, 3)), np.zeros(0))
    p0 = [[length + 4.0, radius + 1.0, 20.0]]
    v0 = [[-4.0, 0.0, 0.0]]
    track, _ = fly(plan, "px4_sih", p0, v0, toward(np.array([[length - 20.0, radius + 1.0, 20.0]])), 4.0)
    gap = track[:, 0, 0] - length - R_UAV_M  # the hull's distance to the exit face
    assert gap.min() >= MARGIN_M - TOLERANCE_M
    assert track[-1, 0, 0] < length + 2.0  # it came close: the face, not a far-off rule, stopped it
