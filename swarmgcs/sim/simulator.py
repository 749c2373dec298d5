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

from swarmgcs.core.apf_astar import ApfPlan, apf_init, apf_step
from swarmgcs.core.comm import CommPlan, comm_summary
from swarmgcs.core.dynamics import PlantModel, plant_init, plant_step
from swarmgcs.core.plant_models import by_name
from swarmgcs.core.swarm import SwarmPlan, swarm_init, swarm_step
from swarmgcs.mission.schema import Mission
from swarmgcs.record.safety import SafetyCount
from swarmgcs.record.trajectory import Trajectory
from swarmgcs.sim.avoidance_record import AvoidanceRecord
from swarmgcs.sim.metrics import flight_metrics
from swarmgcs.world.world import World

Array = NDArray[np.float64]
Policy = Literal["event", "periodic"]


@dataclass
class SimResult:
    metrics: dict[str, Any]
    trajectory: Trajectory
    world: World
    formup_time_s: float | None
    avoidance: AvoidanceRecord | None = None  #: issue 3: ρ_avoid history, close-pass map


def simulate(
    mission: Mission,
    seed: int | None = None,
    policy: Policy | None = None,
    progress: Callable[[float, float], None] | None = None,
    plant: str | None = None,
) -> SimResult:
    """Fly ``mission`` with obstacles placed by ``seed``; returns metrics and the trajectory.

    ``policy`` overrides the mission's transmission policy; ``plant`` the mission's plant
    (``ideal``, ``px4_sih``, ``ardupilot``, ``ardupilot_guided``). ``progress(t_s,
    time_limit_s)`` is called about once per simulated second.
    """
    wall_start = time.perf_counter()
    m = mission if policy is None else replace(mission, transmission=replace(mission.transmission, policy=policy))
    world = m.build_world(seed)
    p = np.array([v.staging_m for v in m.vehicles], dtype=float)
    v = np.zeros_like(p)
    model = mission_plant(m, plant)
    m = m.for_autopilot(plant_autopilot(model.name))  # the vehicles' own command limit (issue 11)
    step_s = m.dt_s / m.physics_steps
    wind = np.asarray(m.plant.wind_mps, dtype=float)
    body = plant_init(p, v, model, step_s)
    plan = SwarmPlan.build(m, world, p[m.leader_index], model)
    if m.gains.k_c > 0.0 and m.consensus.comm_model:  # issue 13: consensus hears the §3.3.2 radio
        plan = replace(plan, comm=CommPlan.from_mission(m, m.seed if seed is None else seed))
    max_ticks = int(np.ceil(m.control.time_limit_s / m.dt_s)) + 1
    tr = Trajectory(tuple(v_.id for v_ in m.vehicles), plan.leader, max_ticks)
    state = swarm_init(len(p), plan)
    baseline = ApfPlan.build(plan, p) if m.control.method == "apf_astar" else None  # issue 13
    apf = apf_init(len(p), baseline) if baseline is not None else None
    avoid = AvoidanceRecord(world, len(p), max_ticks, m.perception_frame_ticks) if plan.avoidance is not None else None
    reached = False
    next_progress = 1.0
    safety = SafetyCount(len(p))
    for k in range(max_ticks):
        t = k * m.dt_s
        if baseline is not None and apf is not None:
            apf, tick = apf_step(apf, baseline, p, v, t)
            state = apf.swarm
        else:
            state, tick = swarm_step(state, plan, p, v, t)
        if tick.safety is not None:
            safety.record(tick.safety.acted, tick.safety.unsafe_held)
        if avoid is not None and tick.avoidance is not None:
            avoid.record(p, tick.avoidance)
        tr.record(t, p, v, tick.p_d, tick.v_d, tick.held_mps2, tick.threshold_m, tick.fired, tick.sent, tick.closest.t)
        if tick.reached:
            reached = True
            break
        # The vehicles fly what they hold, through the plant (§2.1 for the ideal one).
        for _ in range(m.physics_steps):
            body, _acc = plant_step(body, model, tick.held_mps2, step_s, wind)
        p, v = body.p, body.v
        if progress is not None and t >= next_progress:
            progress(t, m.control.time_limit_s)
            next_progress += 1.0
    mission_time = tr.t[tr.length - 1] + m.dt_s if tr.length else 0.0
    metrics = flight_metrics(tr, world, reached, mission_time, 0.0)
    metrics["formup_time_s"] = state.formup_time_s
    if avoid is not None:
        metrics.update(avoid.metrics(m.dt_s))
    if state.comm is not None:  # issue 13: what the consensus radio did
        metrics["consensus_comm"] = comm_summary(state.comm)
    if plan.safety is not None and baseline is None:  # the APF-A* baseline flies no filter
        metrics["safety"] = safety.metrics()
    metrics["wall_time_s"] = time.perf_counter() - wall_start
    return SimResult(metrics, tr.view(), world, state.formup_time_s, avoid)


def plant_autopilot(plant: str) -> str | None:
    """The autopilot a fitted plant is of (None for the ideal point mass)."""
    return None if plant == "ideal" else ("px4" if plant.startswith("px4") else "ardupilot")


def mission_plant(m: Mission, name: str | None = None) -> PlantModel:
    """The plant a mission flies: ``name``, else the mission's (``plant.model``, ``auto`` by the
    autopilot); the ideal one takes the mission's limits."""
    return by_name(name or m.plant_name(), m.limits.v_max_mps, m.limits.a_max_mps2)
