"""Avoidance in the simulator (issue 3): a whole mission with obstacles in the formation's path."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from swarmgcs.sim.simulator import simulate

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def flights(mission):
    off = replace(mission, avoidance=replace(mission.avoidance, enabled=False))
    return {
        "event": simulate(mission, 42, "event"),
        "periodic": simulate(mission, 42, "periodic"),
        "off": simulate(off, 2, "event"),
        "on": simulate(mission, 2, "event"),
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
    # Holding avoidance commands between transmissions costs accuracy; measured 1.37x on seed 42.
    assert ev["formation_error_p50_m"] <= 1.5 * per["formation_error_p50_m"]
    assert ev["collisions"]["total"] == 0 and per["collisions"]["total"] == 0
