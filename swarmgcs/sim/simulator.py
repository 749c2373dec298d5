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

from swarmgcs.core.apf_astar import ApfPlan, ApfState, apf_init, apf_step
from swarmgcs.core.avoidance import nearest_distance
from swarmgcs.core.comm import CommPlan, comm_summary
from swarmgcs.core.dynamics import PlantModel, PlantState, plant_init, plant_step
from swarmgcs.core.plant_models import by_name
from swarmgcs.core.swarm import (
    LawInput,
    SwarmPlan,
    SwarmState,
    SwarmTick,
    law_input,
    swarm_init,
    swarm_step,
)
from swarmgcs.mission.schema import Mission
from swarmgcs.record.safety import SafetyCount
from swarmgcs.record.trajectory import Trajectory
from swarmgcs.sim.avoidance_record import AvoidanceRecord, dwell_frames, off_target
from swarmgcs.sim.metrics import flight_metrics
from swarmgcs.world.tunnel import Closest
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
    flight, body = start_flight(mission, seed, policy, plant)
    m = flight.mission
    next_progress = 1.0
    for k in range(flight.max_ticks):
        t = k * m.dt_s
        held = flight.control(body.p, body.v, t)
        if flight.reached:
            break
        # The vehicles fly what they hold, through the plant (§2.1 for the ideal one).
        body = flight.fly(body, held)
        if progress is not None and t >= next_progress:
            progress(t, m.control.time_limit_s)
            next_progress += 1.0
    result = flight.result()
    result.metrics["wall_time_s"] = time.perf_counter() - wall_start
    return result


@dataclass
class Flight:
    """One seed's flight in progress (the simulator's and the batched simulator's, issue 13):
    its world and plan, the control core's state, and what is recorded tick by tick. The
    vehicles' plant state is kept apart (``PlantState``) so that a batch of flights can step
    theirs as one set of arrays."""

    mission: Mission  #: as flown: the policy applied, the autopilot's command limit
    world: World
    model: PlantModel
    plan: SwarmPlan
    state: SwarmState
    baseline: ApfPlan | None  #: the APF-A* baseline's plan (issue 13), None: AETIPC
    apf: ApfState | None
    tr: Trajectory
    avoid: AvoidanceRecord | None
    safety: SafetyCount
    max_ticks: int
    reached: bool = False

    @property
    def step_s(self) -> float:
        return self.mission.dt_s / self.mission.physics_steps

    @property
    def wind_mps(self) -> Array:
        return np.asarray(self.mission.plant.wind_mps, dtype=float)

    def control(self, p: Array, v: Array, t: float) -> Array:
        """One control tick of vehicles at ``p, v`` ``(N, 3)`` at time ``t`` s: the control core's
        step, recorded; returns what each vehicle holds ``(N, 3)``. Sets :attr:`reached`."""
        if self.baseline is not None and self.apf is not None:
            self.apf, tick = apf_step(self.apf, self.baseline, p, v, t)
            self.state = self.apf.swarm
            if self.avoid is not None and self.tr.length % self.mission.perception_frame_ticks == 0:
                # on AETIPC's frame ticks (issue 13 part 2)
                d_obs = nearest_distance(p, self.world.obstacles.centres_m)
                self.avoid.record_frame(p, d_obs, self.apf.trapped, self._off_target(tick))
        else:
            self.state, tick = swarm_step(self.state, self.plan, p, v, t)
        return self.record(p, v, t, tick)

    def law_input(self, p: Array, v: Array, t: float, closest: Closest | None = None) -> LawInput:
        """The first half of an AETIPC control tick (:func:`~swarmgcs.core.swarm.law_input`):
        the batched simulator steps the law of every seed at once between the two halves."""
        return law_input(self.state, self.plan, p, v, t, closest)

    def record(self, p: Array, v: Array, t: float, tick: SwarmTick) -> Array:
        """Record a tick of vehicles at ``p, v`` and its output; returns what is held (N, 3)."""
        if tick.safety is not None:
            self.safety.record(tick.safety.acted, tick.safety.unsafe_held)
        if self.avoid is not None and tick.avoidance is not None:
            self.avoid.record(p, tick.avoidance, self._off_target(tick))
        self.tr.record(
            t, p, v, tick.p_d, tick.v_d, tick.held_mps2, tick.threshold_m, tick.fired, tick.sent, tick.closest.t
        )
        self.reached = bool(tick.reached)
        return tick.held_mps2

    def _off_target(self, tick: SwarmTick) -> NDArray[np.bool_]:
        """Who may be in a local-minimum event this tick (:func:`~swarmgcs.sim.avoidance_record.off_target`)."""
        return off_target(tick.closest.in_section, tick.error_m, self.mission.control.goal_tolerance_m)

    def fly(self, body: PlantState, held: Array) -> PlantState:
        """The plant over one control tick under ``held`` (any leading batch axes)."""
        step_s, wind = self.step_s, self.wind_mps
        for _ in range(self.mission.physics_steps):
            body, _acc = plant_step(body, self.model, held, step_s, wind)
        return body

    def result(self) -> SimResult:
        """The flight's metrics (all but ``wall_time_s``, left 0) and its trajectory."""
        m, tr = self.mission, self.tr
        mission_time = tr.t[tr.length - 1] + m.dt_s if tr.length else 0.0
        metrics = flight_metrics(tr, self.world, self.reached, mission_time, 0.0)
        metrics["formup_time_s"] = self.state.formup_time_s
        if self.avoid is not None:
            metrics.update(self.avoid.metrics(m.dt_s, weights=self.baseline is None))
        if self.state.comm is not None:  # issue 13: what the consensus radio did
            metrics["consensus_comm"] = comm_summary(self.state.comm)
        if self.plan.safety is not None and self.baseline is None:  # the APF-A* baseline flies no filter
            metrics["safety"] = self.safety.metrics()
        return SimResult(metrics, tr.view(), self.world, self.state.formup_time_s, self.avoid)


def start_flight(
    mission: Mission, seed: int | None = None, policy: Policy | None = None, plant: str | None = None
) -> tuple[Flight, PlantState]:
    """A flight of ``mission`` in the world of ``seed`` at its first tick, and its plant's state
    (the vehicles airborne at rest at their staging points); arguments as :func:`simulate`'s."""
    m = mission if policy is None else replace(mission, transmission=replace(mission.transmission, policy=policy))
    world = m.build_world(seed)
    p = np.array([v.staging_m for v in m.vehicles], dtype=float)
    v = np.zeros_like(p)
    model = mission_plant(m, plant)
    m = m.for_autopilot(plant_autopilot(model.name))  # the vehicles' own command limit (issue 11)
    body = plant_init(p, v, model, m.dt_s / m.physics_steps)
    plan = SwarmPlan.build(m, world, p[m.leader_index], model)
    if m.gains.k_c > 0.0 and m.consensus.comm_model:  # issue 13: consensus hears the §3.3.2 radio
        plan = replace(plan, comm=CommPlan.from_mission(m, m.seed if seed is None else seed))
    max_ticks = int(np.ceil(m.control.time_limit_s / m.dt_s)) + 1
    tr = Trajectory(tuple(v_.id for v_ in m.vehicles), plan.leader, max_ticks)
    state = swarm_init(len(p), plan)
    baseline = ApfPlan.build(plan, p) if m.control.method == "apf_astar" else None  # issue 13
    apf = apf_init(len(p), baseline) if baseline is not None else None
    # The baseline's record has no ρ_avoid; its frames come from apf_step (issue 13 part 2).
    recorded = plan.avoidance is not None or baseline is not None
    frames = m.perception_frame_ticks
    avoid = AvoidanceRecord(world, len(p), max_ticks, frames, dwell_frames(m.dt_s, frames)) if recorded else None
    flight = Flight(m, world, model, plan, state, baseline, apf, tr, avoid, SafetyCount(len(p)), max_ticks)
    return flight, body


def plant_autopilot(plant: str) -> str | None:
    """The autopilot a fitted plant is of (None for the ideal point mass)."""
    return None if plant == "ideal" else ("px4" if plant.startswith("px4") else "ardupilot")


def mission_plant(m: Mission, name: str | None = None) -> PlantModel:
    """The plant a mission flies: ``name``, else the mission's (``plant.model``, ``auto`` by the
    autopilot); the ideal one takes the mission's limits."""
    return by_name(name or m.plant_name(), m.limits.v_max_mps, m.limits.a_max_mps2)
