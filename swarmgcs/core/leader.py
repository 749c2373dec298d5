"""Leader loss (issue 6 part 5): who leads, from what every agent holds, and the re-plan.

The article has one fixed leader (§2.5); the issue asks for a rule every agent computes
identically from the bus when the leader's samples stop. Pure functions: no clock, no I/O.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.formation import (
    ReferencePath,
    ReferenceState,
    elastic_factor,
    heading_from_tangent,
    slot_offsets,
)
from swarmgcs.core.swarm import SwarmPlan

Array = NDArray[np.float64]

#: Arc length (m) ahead of the new leader's closest centreline point where its new reference
#: joins the slot curve: a few metres, so the reference starts ahead of it and never behind.
_JOIN_AHEAD_M = 2.0
_SAMPLES = 400


def elect_leader(ids: Sequence[int], live: Sequence[bool] | NDArray[np.bool_], mission_leader_id: int) -> int | None:
    """The leader: the mission's leader while it is live, else the lowest live id; None if no
    vehicle is live. ``live[k]``: vehicle ``ids[k]`` was heard within the bus staleness limit
    (an agent counts itself live). Every agent holding the same ``live`` elects the same vehicle.
    """
    alive = [int(i) for i, ok in zip(ids, live, strict=True) if ok]
    if not alive:
        return None
    return mission_leader_id if mission_leader_id in alive else min(alive)


def slot_path(start_m: Array, slot: Array, plan: SwarmPlan, t_from: float) -> ReferencePath:
    """A reference parallel to the centreline through slot ``slot`` (spacings, leader frame):
    ``C(t) + R_z(θ(t))·σ(t)·slot·spacing`` for t from ``t_from`` on, entered straight from
    ``start_m``. σ is the elastic factor at cruise speed (§2.5.1), so the curve is where that
    slot lies when the formation centre follows the centreline (the §2.5 Choice)."""
    m = plan.mission
    tunnel = plan.world.tunnel
    s0 = float(tunnel.arc_length(t_from))
    t_join = float(tunnel.param_at(min(s0 + _JOIN_AHEAD_M, tunnel.length_m)))
    ts = np.linspace(t_join, 1.0, _SAMPLES)
    sigma = elastic_factor(tunnel.radius(ts), m.leader.cruise_speed_mps, m.formation, m.limits.v_max_mps)
    heading = np.array([tunnel.heading(float(t)) for t in ts])
    off = np.stack(
        [slot_offsets(slot[None, :], m.formation.spacing_m, h, s)[0] for h, s in zip(heading, sigma, strict=True)]
    )
    curve = tunnel.centreline(ts) + off
    pts = np.concatenate([np.asarray(start_m, float)[None, :], curve])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    pts = pts[np.concatenate([[True], seg > 1e-9])]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    tan = np.gradient(pts, s, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    return ReferencePath(s, pts, tan)


def replan(
    base: SwarmPlan,
    current: SwarmPlan,
    leader: int,
    live: NDArray[np.bool_],
    p: Array,
    v: Array,
    reference: ReferenceState,
) -> tuple[SwarmPlan, ReferenceState]:
    """The plan after a leader or follower loss (``base``: the mission's own plan, ``current``
    the one in use, ``reference`` its leader's reference state).

    ``leader``: index of the (new) leader; ``live`` ``(N,)``: vehicles still flying under
    control (the rest are left out of the formation and goal tests but stay in the arrays, so
    avoidance still sees them). Every vehicle keeps its mission slot: the new leader tracks a
    reference through its *own* slot (:func:`slot_path`) from where it is, and the followers'
    slots are re-expressed relative to it, so no vehicle is sent into the vacated slot, where the
    lost vehicle hovers (PX4 holds, ArduPilot brakes, after the setpoint timeout). The reference
    starts at the new leader's along-path speed (clipped to cruise), so the swarm does not stop.
    With the same leader, only the followers change (and the reference goes on).
    """
    followers = np.array([i for i in range(len(live)) if live[i] and i != leader], dtype=np.int64)
    if leader == current.leader:
        return dataclasses.replace(current, followers=followers), reference
    m = base.mission
    slots = base.slots - base.slots[leader]  # relative to the new leader
    t_from = float(base.world.tunnel.closest(p[leader]).t)
    path = slot_path(p[leader], base.slots[leader] - base.slots[base.leader], base, t_from)
    end_point, end_tangent = path.at(path.length_m)
    goal = end_point + slot_offsets(slots, m.formation.spacing_m, heading_from_tangent(end_tangent))
    _, tangent = path.at(0.0)
    speed = float(np.clip(v[leader] @ tangent, 0.0, m.leader.cruise_speed_mps))
    plan = dataclasses.replace(
        base, slots=slots, leader=int(leader), followers=followers, path=path, goal_m=goal, end_m=end_point
    )
    return plan, ReferenceState(0.0, speed)
