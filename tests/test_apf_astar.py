"""The APF-A* baseline flown in the simulator (issue 13 part 1): its grid, its plans, its tick."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from swarmgcs.core.apf_astar import ApfPlan, apf_init, apf_step, plan_path
from swarmgcs.core.swarm import SwarmPlan
from swarmgcs.mission import load_mission
from swarmgcs.sim.simulator import simulate

from .conftest import TUNNEL_YAML
from .mission_text import short, write_variant


@pytest.fixture(scope="module")
def planned() -> tuple[ApfPlan, np.ndarray]:
    """The baseline's plan of the article's mission, seed 42 (its grid is built once here)."""
    m = load_mission(TUNNEL_YAML)
    world = m.build_world(42)
    staging = np.array([v.staging_m for v in m.vehicles], dtype=float)
    swarm = SwarmPlan.build(m, world, staging[m.leader_index])
    return ApfPlan.build(swarm, staging), staging


def test_the_grid_blocks_the_rock_and_the_inflated_obstacles_and_frees_the_bore(planned):
    plan, staging = planned
    world = plan.swarm.world
    free, origin = plan.free, plan.origin_m
    cell = plan.cell_m

    def at(point) -> bool:
        return bool(free[tuple(np.rint((np.asarray(point) - origin) / cell).astype(int))])

    mid = world.tunnel.centreline(0.5)
    assert at(world.tunnel.centreline(0.05))  # on the axis near the entrance: free
    assert not at(mid + np.array([0.0, 0.0, world.tunnel.radius(0.5) + 3.0]))  # the rock above
    for centre in world.obstacles.centres_m:
        assert not at(centre)  # every obstacle's own cell is blocked
    assert all(at(s) for s in staging)  # the staging points, before the entrance, in the open


def test_a_planned_path_runs_from_the_vehicle_to_its_goal_through_free_cells(planned):
    plan, staging = planned
    sp = plan.swarm
    path = plan_path(plan, 0, staging[0])
    np.testing.assert_allclose(path[0], staging[0])
    np.testing.assert_allclose(path[-1], sp.goal_m[0])
    c = sp.world.tunnel.closest(path)
    inside = c.in_section
    assert (c.d_wall[inside] > 0.0).all()  # never through the rock
    gap = sp.world.obstacles.centre_distances(path) - sp.world.obstacles.radii_m
    assert gap.min() > 0.0  # nor through an obstacle


def test_the_baseline_sends_its_command_every_tick_and_is_measured_like_aetipc(planned):
    plan, staging = planned
    state = apf_init(len(staging), plan)
    p, v = staging.copy(), np.zeros_like(staging)
    state, tick = apf_step(state, plan, p, v, 0.0)
    assert tick.sent.all() and not tick.fired.any()
    np.testing.assert_array_equal(tick.held_mps2, tick.command_mps2)
    assert (np.linalg.norm(tick.command_mps2, axis=-1) <= plan.swarm.mission.limits.a_max_mps2 + 1e-9).all()
    assert len(state.paths) == len(staging) and state.next_plan_s == plan.replan_s
    # Its targets are the formation's, as AETIPC's are: the leader's on its reference.
    np.testing.assert_allclose(tick.p_d[plan.swarm.leader], plan.swarm.path.at(0.0)[0])


def test_sim_flies_the_baseline_with_method_apf_astar(tmp_path):
    m = load_mission(write_variant(tmp_path, "short", short))
    m = replace(m, control=replace(m.control, method="apf_astar", time_limit_s=12.0))
    r = simulate(m, 42)
    assert r.metrics["setpoint_rate_hz"] == pytest.approx(50.0)  # every tick, every vehicle
    assert r.metrics["triggers"] == 0
    assert r.trajectory.p[-1, m.leader_index, 0] > r.trajectory.p[0, m.leader_index, 0] + 3.0  # it flew on
