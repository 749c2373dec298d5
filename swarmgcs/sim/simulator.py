"""The deterministic in-process simulator (issue 2 §6): the control core flying the mission.

Same mission, seed and policy give the same numbers to the bit: nothing here reads a clock
except ``wall_time_s``, and every random draw comes from generators seeded by the run's seed.
The vehicles start airborne at their staging positions, form up, and fly the tunnel; each holds
the last acceleration setpoint it was sent, exactly as PX4 offboard or ArduPilot GUIDED would.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.aetipc import AetipcParams, aetipc_step, controller_init
from swarmgcs.core.dynamics import point_mass_step
from swarmgcs.core.formation import (
    ReferencePath,
    ReferenceState,
    elastic_factor,
    follower_offsets,
    heading_from_tangent,
    leader_reference_step,
    leader_slowdown,
    slot_offsets,
    stretch_factor,
)
from swarmgcs.core.transmission import transmission_init, transmission_step
from swarmgcs.core.trigger import progress_factor
from swarmgcs.mission.schema import Mission
from swarmgcs.sim.avoidance_layer import AvoidanceLayer
from swarmgcs.sim.metrics import flight_metrics
from swarmgcs.sim.trajectory import Trajectory
from swarmgcs.world.world import World

Array = NDArray[np.float64]
Policy = Literal["event", "periodic"]


@dataclass
class SimResult:
    metrics: dict[str, Any]
    trajectory: Trajectory
    world: World
    formup_time_s: float | None
    avoidance: AvoidanceLayer | None = None  #: issue 3: ρ_avoid history, near-miss map


class FormationGeometry:
    """Per-mission constants of the formation: slots, goal slots, the leader's path."""

    def __init__(self, mission: Mission, world: World, leader_start_m: Array) -> None:
        m = mission
        self.slots = np.array([v.slot for v in m.vehicles], dtype=float)
        self.leader = m.leader_index
        self.followers = np.array([i for i in range(len(m.vehicles)) if i != self.leader])
        self.path = ReferencePath.through_tunnel(leader_start_m, world.tunnel)
        end_point, end_tangent = self.path.at(self.path.length_m)
        #: Each vehicle's standard slot at the goal (the recovery target of §3.1.4).
        self.goal_m = end_point + slot_offsets(self.slots, m.formation.spacing_m, heading_from_tangent(end_tangent))
        self.end_m = end_point
        #: T_total of §2.3.6: the nominal traverse time at cruise speed.
        self.t_total_s = self.path.length_m / m.leader.cruise_speed_mps


def simulate(
    mission: Mission,
    seed: int | None = None,
    policy: Policy | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> SimResult:
    """Fly ``mission`` with obstacles placed by ``seed``; returns metrics and the trajectory.

    ``policy`` overrides the mission's transmission policy. ``progress(t_s, time_limit_s)`` is
    called about once per simulated second.
    """
    wall_start = time.perf_counter()
    m = mission if policy is None else replace(mission, transmission=replace(mission.transmission, policy=policy))
    world = m.build_world(seed)
    tunnel = world.tunnel
    dt = m.dt_s
    n = len(m.vehicles)
    params = AetipcParams.from_mission(m)
    lim = m.limits
    fc = m.formation

    p = np.array([v.staging_m for v in m.vehicles], dtype=float)
    v = np.zeros_like(p)
    geo = FormationGeometry(m, world, p[m.leader_index])
    li, fol = geo.leader, geo.followers
    max_ticks = int(np.ceil(m.control.time_limit_s / dt)) + 1
    tr = Trajectory(tuple(v_.id for v_ in m.vehicles), li, max_ticks)
    avoid = AvoidanceLayer(m, world, max_ticks) if m.avoidance.enabled else None

    ctrl = controller_init((n,), params)
    tx = transmission_init((n,))
    ref = ReferenceState(0.0, 0.0)
    t_guess = None
    offsets_prev: Array | None = None
    go = False
    formup_time: float | None = None
    goal_since: float | None = None
    reached = False
    radii = world.obstacles.radii_m
    next_progress = 1.0

    for k in range(max_ticks):
        t = k * dt
        # --- targets: the leader's reference, the followers' slots (§2.5, §3.1.4) -------------
        closest = tunnel.closest(p, t_guess)
        t_guess = closest.t
        p_l, v_l = p[li], v[li]
        speed_l = float(np.sqrt(v_l @ v_l))
        heading = heading_from_tangent(tunnel.tangent(closest.t[li]))
        sigma = elastic_factor(closest.radius[li], speed_l, fc, lim.v_max_mps)
        offsets = follower_offsets(geo.slots, fc, heading, sigma, stretch_factor(speed_l, fc), p, geo.goal_m)
        if offsets_prev is None:
            offsets_prev = offsets
        p_d = p_l + offsets
        v_d = v_l + (offsets - offsets_prev) / dt
        offsets_prev = offsets
        ref_point, ref_tangent = geo.path.at(ref.s_m)
        p_d[li] = ref_point
        v_d[li] = ref.speed_mps * ref_tangent

        # --- control core ----------------------------------------------------------------------
        e = p_d - p
        ev = v_d - v
        if len(radii):
            diff = p[:, None, :] - world.obstacles.centres_m
            d_obs = (np.sqrt(np.einsum("nmi,nmi->nm", diff, diff)) - radii).min(axis=1)
        else:
            d_obs = np.full(n, np.inf)
        xi = progress_factor(t, geo.t_total_s, m.trigger)
        ctrl, out = aetipc_step(ctrl, e, ev, v, d_obs, t, xi, params)
        command, urgent = out.command_mps2, None
        if avoid is not None:  # §2.5.2: blend in avoidance after the composite law (issue 3)
            command, urgent = avoid.step(p, v, command, closest, t / geo.t_total_s, float(sigma), tx.held_mps2)
        tx, sent = transmission_step(tx, command, out.fired, t, m.transmission, urgent=urgent)
        tr.record(t, p, v, p_d, v_d, tx.held_mps2, out.threshold_m, out.fired, sent)

        # --- goal: leader within tolerance of P_e, followers of their slots, held -----------
        follower_err = out.error_m[fol]
        at_goal = (
            ref.s_m >= geo.path.length_m
            and float(np.linalg.norm(p_l - geo.end_m)) < m.control.goal_tolerance_m
            and bool((follower_err < m.control.goal_tolerance_m).all())
        )
        if at_goal:
            goal_since = t if goal_since is None else goal_since
            if t - goal_since >= m.control.goal_hold_s:
                reached = True
                break
        else:
            goal_since = None

        # --- vehicles fly what they hold (§2.1) ---------------------------------------------
        p, v = point_mass_step(p, v, tx.held_mps2, dt, lim.v_max_mps, lim.a_max_mps2)

        # --- the leader's reference: form up, then traverse with slowdown (§3.1.4) -----------
        if not go and (bool((follower_err < fc.formup_tolerance_m).all()) or t >= fc.formup_timeout_s):
            go, formup_time = True, t
        eta = float(leader_slowdown(follower_err, fc)) if len(fol) else 1.0
        ref = leader_reference_step(ref, go, eta, m.leader.cruise_speed_mps, m.leader.accel_mps2, geo.path.length_m, dt)

        if progress is not None and t >= next_progress:
            progress(t, m.control.time_limit_s)
            next_progress += 1.0

    mission_time = tr.t[tr.length - 1] + dt if tr.length else 0.0
    wall = time.perf_counter() - wall_start
    metrics = flight_metrics(tr, world, reached, mission_time, wall)
    metrics["formup_time_s"] = formup_time
    if avoid is not None:
        metrics.update(avoid.metrics(dt))
    metrics["wall_time_s"] = time.perf_counter() - wall_start
    return SimResult(metrics, tr.view(), world, formup_time, avoid)
