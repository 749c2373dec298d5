"""One vehicle's mission on its own companion computer (issue 6 part 4), sans-IO.

:class:`AgentRunner` is the :class:`~swarmgcs.flight.runner.FlightRunner` for one vehicle of the
mission: its own MAVLink link, and the bus (any :class:`~swarmgcs.bus.endpoint.BusEndpoint`:
Zenoh in the field, in memory in tests) for everyone else. The phases are the ground station's:

- connect, preflight, configure, launch, staging: this vehicle alone, as the ground station does
  for each (nothing in them depends on the other vehicles);
- then it holds at its staging point until the bus shows every vehicle at its own (the swarm's
  "everyone staged" decided by every agent from the same samples);
- formation: each control tick assembles the ``(N, 3)`` positions and velocities from this
  vehicle's telemetry and the latest bus sample of every other (carried forward by its age at
  constant velocity), calls the same :func:`~swarmgcs.core.swarm.swarm_step` as the simulator and
  the ground station, and sends only this vehicle's setpoint. The leader is elected every tick
  (:func:`~swarmgcs.core.leader.elect_leader`); a change re-plans (:func:`~swarmgcs.core.leader.replan`);
- finish: to this vehicle's landing point, land.

Every control tick publishes this vehicle's state (leader flag from the election).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from swarmgcs.bus.endpoint import BusEndpoint
from swarmgcs.bus.topology import TopologyManager
from swarmgcs.core.comm import Received
from swarmgcs.core.leader import elect_leader, replan
from swarmgcs.core.safety import SafetyOut
from swarmgcs.core.swarm import SwarmPlan, swarm_init, swarm_step
from swarmgcs.flight.phases import AGENT_SEQUENCE, Phase
from swarmgcs.flight.runner import (
    STAGING_SPEED_MPS,
    STAGING_TOLERANCE_M,
    Array,
    EventSink,
    FlightRunner,
    Steps,
    landing_points,
)
from swarmgcs.flight.status import Role
from swarmgcs.mavlink.router import LinkPlan
from swarmgcs.mavlink.signing import SigningConfig
from swarmgcs.mission.schema import Mission
from swarmgcs.record.trajectory import Trajectory
from swarmgcs.world.world import World

#: After its own goal test passes, an agent holds the goal this long (mission s) before it
#: leaves for its landing point: the others decide the same goal from bus samples up to a tick
#: or two later, and must still see it in its slot when they do.
GOAL_LINGER_S = 1.0
#: A neighbour's sample is carried forward at most this long (the bus staleness limit is 0.5 s).
_MAX_CARRY_S = 0.5
#: A vehicle is lost (out of the election and of the formation) when nothing was heard from it
#: for this long (mission s). Longer than the bus staleness limit (0.5 s), so one late burst on a
#: loaded host does not flap the leadership; short enough that the election (next tick) and the
#: new leader's first sample land within the issue's 1 s, with ~0.2 s for clock skew and delay.
LOST_S = 0.7


def one_vehicle_mission(mission: Mission, vehicle_id: int) -> Mission:
    """``mission`` with only vehicle ``vehicle_id`` (leading itself): what the per-vehicle phases fly."""
    ids = [v.id for v in mission.vehicles]
    if vehicle_id not in ids:
        raise ValueError(f"vehicle {vehicle_id} is not in the mission (ids {ids})")
    v = dataclasses.replace(mission.vehicles[ids.index(vehicle_id)], slot=(0.0, 0.0, 0.0))  # a formation of one
    return dataclasses.replace(
        mission, vehicles=(v,), formation=dataclasses.replace(mission.formation, leader_id=vehicle_id)
    )


class AgentRunner(FlightRunner):
    """Flies vehicle ``vehicle_id`` of ``mission`` over the link ``name``; the others via ``bus``."""

    def __init__(
        self,
        mission: Mission,
        world: World,
        name: str,
        vehicle_id: int,
        bus: BusEndpoint,
        events: EventSink | None = None,
        stall_budget_s: float = 0.0,
        signing: SigningConfig | None = None,
    ) -> None:
        # The signing link id is the vehicle's mission index: agents that share a radio send
        # one stream each, not one stream with interleaved timestamps (the spec's link ids).
        ids = [v.id for v in mission.vehicles]
        index = ids.index(vehicle_id) if vehicle_id in ids else 0  # not in: one_vehicle_mission raises
        own = one_vehicle_mission(mission, vehicle_id)
        # Its own system id only: on a link several vehicles share it picks itself out (issue 15).
        plan = LinkPlan.one_per_vehicle([name], [own.vehicles[0].system_id])
        super().__init__(own, world, plan, events, stall_budget_s, signing=signing, link_id_base=index)
        self.full = mission
        self.ids = tuple(v.id for v in mission.vehicles)
        self.k = self.ids.index(vehicle_id)
        self.vehicle_id = vehicle_id
        self.bus = bus
        self.leader_id: int = mission.formation.leader_id  #: the leader this agent follows now
        self.elections: list[tuple[float, int]] = []  #: (mission s, new leader id) on every change
        self.own_error_m: list[tuple[float, float]] = []  #: (mission s, this vehicle's formation error)
        self.tick_observer = self._publish
        c = mission.communication
        #: The leader's agent evaluates the communication topology (range, relays, λ₂) every
        #: period from its bus view and publishes it, as the ground station does in ``fly``.
        #: It gates nothing: between agents the radio is real.
        self.topology = TopologyManager(c.range_m, c.topology_period_s, c.keep_connected)

    # --- the bus ----------------------------------------------------------------------------
    def _publish(self, t_s: float, p: Array, v: Array) -> None:
        av = self.avoidance
        zero = (0.0, 0.0, 0.0)
        self.bus.publish_now(
            t_s,
            p[0],
            v[0],
            zero if av is None else av.r_nb[self.k],
            zero if av is None else av.t_nb[self.k],
            self.leader_id == self.vehicle_id,
        )

    def swarm_states(self, t_s: float, p_own: Array, v_own: Array) -> tuple[Array, Array, np.ndarray, Any]:
        """``(P, V, live, table)``: every vehicle's position and velocity (N, 3) now, this one
        from telemetry, the others from their latest bus sample carried forward by its age; a
        vehicle not heard for :data:`LOST_S` is not ``live`` and stays where it was last heard, at
        rest (avoidance keeps clear of it)."""
        table = self.bus.neighbours(t_s)
        live = table.valid | (np.nan_to_num(table.age_s, nan=np.inf) < LOST_S)  # stale but not yet lost
        live[self.k] = True
        age = np.clip(np.nan_to_num(table.age_s, nan=0.0), 0.0, _MAX_CARRY_S)
        P = table.p_m + np.where(live[:, None], table.v_mps * age[:, None], 0.0)
        V = np.where(live[:, None], table.v_mps, 0.0)
        P[self.k], V[self.k] = p_own[0], v_own[0]
        return P, V, live, table

    def status(self) -> Any:
        """The live view's status of this vehicle, its role from the election."""
        st = super().status()
        role: Role = "leader" if self.leader_id == self.vehicle_id else "follower"
        return dataclasses.replace(st, vehicles=tuple(dataclasses.replace(r, role=role) for r in st.vehicles))

    # --- phases -----------------------------------------------------------------------------
    SEQUENCE = AGENT_SEQUENCE

    def _phase_bodies(self) -> dict[Phase, Callable[[], Steps]]:
        return {**super()._phase_bodies(), Phase.STAGED: self._staged}

    def _landing_targets(self) -> Array:
        return landing_points(self.full, self.world.tunnel)[self.k : self.k + 1]

    def _staging(self) -> Steps:
        """This vehicle alone to its staging point."""
        staging = np.array([v.staging_m for v in self.full.vehicles], dtype=float)
        own = staging[self.k : self.k + 1]

        # The others judge this vehicle staged from the bus by position and speed alone; it must
        # judge itself by the same rule (not also by its fly-to reference's arrival, as the
        # runner does), or they may see it staged, start the formation and leave it waiting.
        def staged(t: float, p: Array, v: Array) -> bool:
            return bool(
                (np.linalg.norm(p - own, axis=1) < STAGING_TOLERANCE_M).all()
                and (np.linalg.norm(v, axis=1) < STAGING_SPEED_MPS).all()
            )

        yield from self._fly_to(own, self.mission.autopilot.takeoff_timeout_s, "the staging position", until=staged)

    def _staged(self) -> Steps:
        """Hold at the staging point until the bus shows every vehicle at its own."""
        staging = np.array([v.staging_m for v in self.full.vehicles], dtype=float)

        def everyone_staged(t: float, p: Array, v: Array) -> bool:
            P, V, live, _ = self.swarm_states(t, p, v)
            return bool(
                live.all()
                and (np.linalg.norm(P - staging, axis=1) < STAGING_TOLERANCE_M).all()
                and (np.linalg.norm(V, axis=1) < STAGING_SPEED_MPS).all()
            )

        yield from self._fly_to(
            staging[self.k : self.k + 1],
            self.mission.autopilot.takeoff_timeout_s,
            "every vehicle at its staging point (from the bus)",
            until=everyone_staged,
        )

    def _count_safety(self, out: SafetyOut | None) -> None:
        """What the safety filter did to this vehicle's command (issue 12)."""
        if out is not None:
            self.safety.record(out.acted[self.k : self.k + 1], out.unsafe_held[self.k : self.k + 1])

    def _formation(self) -> Steps:
        """The swarm step over all N vehicles, from telemetry (this one) and the bus (the others)."""
        self.full = self.full.for_autopilot(self._strategy(0).name, self.tilt_deg)  # its command limit
        m = self.full
        n = len(self.ids)
        k = self.k
        staging = np.array([v.staging_m for v in m.vehicles], dtype=float)
        base = SwarmPlan.build(m, self.world, staging[m.leader_index], self.plant())  # the same in every agent
        plan = base
        state = swarm_init(n, plan)
        held = np.zeros((n, 3))
        held[k] = self._held[0]
        t_sent = np.full(n, -math.inf)
        t_sent[k] = self._last_sent_s[0]
        state = state._replace(transmission=state.transmission._replace(held_mps2=held, t_sent_s=t_sent))
        keep = self._keepalive_s()
        tr = self._begin_record(m, self.ids, plan.leader)
        self.avoidance = state.avoidance
        live_prev = np.ones(n, dtype=bool)
        reached_at: float | None = None
        for now in self._formation_ticks(self.now_s):
            if now is None:
                yield
                continue
            t, tm, p_own, v_own = now
            P, V, live, table = self.swarm_states(t, p_own, v_own)
            leader = elect_leader(self.ids, live, m.formation.leader_id)
            assert leader is not None  # this vehicle is live
            if leader != self.ids[plan.leader] or not np.array_equal(live, live_prev):
                li = self.ids.index(leader)
                plan, ref = replan(base, plan, li, live, P, V, state.reference)
                state = state._replace(reference=ref, offsets_prev=None, goal_since_s=None)
                if leader != self.leader_id:
                    self.leader_id = leader
                    self.elections.append((t, leader))
                    self._event("leader", leader=leader, lost=[self.ids[i] for i in range(n) if not live[i]])
                else:
                    self._event("replan", lost=[self.ids[i] for i in range(n) if not live[i]])
                live_prev = live
            if self.leader_id == self.vehicle_id:
                new_topology = self.topology.update(t, P)
                publish = getattr(self.bus, "publish_topology", None)
                if new_topology is not None and publish is not None:
                    publish(new_topology)
            state, tick = swarm_step(state, plan, P, V, t, keep, heard=heard_over_bus(P, V, table.valid))
            self.avoidance = state.avoidance
            self._count_safety(tick.safety)
            if tick.sent[k]:
                self._send_setpoint(0, tick.held_mps2[k])
                self._event(
                    "setpoint",
                    vehicle=self.vehicle_id,
                    accel_m=tick.held_mps2[k].round(4).tolist(),
                    trigger=bool(tick.fired[k]),
                )
            self.triggers[0] += int(tick.fired[k])
            self._error_m = tick.error_m[k : k + 1]
            self.own_error_m.append((tm, float(tick.error_m[k])))
            self._progress = float(state.reference.s_m / plan.path.length_m)
            if tr.length < tr.capacity:
                tr.record(
                    tm,
                    P,
                    V,
                    tick.p_d,
                    tick.v_d,
                    tick.held_mps2,
                    tick.threshold_m,
                    tick.fired,
                    tick.sent,
                    tick.closest.t,
                )
            self.formation_time_s = tm
            if tick.reached and reached_at is None:
                reached_at = t
                self.reached_goal = True
                self._event("goal", mission_time_s=tm)
            if reached_at is not None and t - reached_at >= GOAL_LINGER_S:
                return
            yield


def own_formation_errors(tr: Trajectory, k: int, world: World) -> Array:
    """Vehicle ``k``'s formation error ``‖p^d − p‖`` on the ticks it spends inside the tunnel, from
    its own agent's trajectory (its own row: its telemetry and its own target), the per-vehicle
    part of :func:`~swarmgcs.sim.metrics.flight_metrics`'s pooled follower percentiles."""
    tr = tr.view() if tr.length != tr.capacity else tr
    p = tr.p[:, k]
    c = world.tunnel.closest(p, t_guess=np.where(np.isfinite(tr.t_star[:, k]), tr.t_star[:, k], 0.5))
    inside = np.logical_and(c.in_section, c.d_wall > 0.0)
    return np.linalg.norm(tr.p_d[:, k] - p, axis=-1)[inside]


def heard_over_bus(p: Array, v: Array, valid: np.ndarray) -> Received:
    """The consensus table (issue 13) of an agent: the others' states ``(N, 3)`` as received over
    Zenoh, carried forward from when they were measured (:meth:`AgentRunner.swarm_states`), used where
    the bus sample is fresh (``valid`` ``(N,)``, ``bus.stale_s``); every row the same, as an agent
    uses only its own."""
    n = len(p)
    return Received(np.broadcast_to(p, (n, n, 3)), np.broadcast_to(v, (n, n, 3)), np.broadcast_to(valid, (n, n)))
