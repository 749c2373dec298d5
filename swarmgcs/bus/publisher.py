"""The ground station's side of the bus in single-process mode (issue 6 part 1, step 1 of the
wiring): every vehicle's state and the topology in use, published on one Zenoh session.

In single-process mode the ground station knows every vehicle's state from telemetry, so it only
*publishes* (for monitors, loggers and agents on other machines); it does not subscribe to its
own traffic. Receiving is :class:`~swarmgcs.bus.swarm_bus.SwarmBus` / :class:`ZenohBus`'s job.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from swarmgcs.bus.codec import (
    FLAG_LEADER,
    KIND_STATE,
    MAGIC,
    STATE_STRUCT,
    VERSION,
    TopologyMessage,
    encode_topology,
    state_key,
    swarm_id,
    topology_key,
)
from swarmgcs.bus.topology import Topology, TopologyManager


class SwarmPublisher:
    """One publisher per vehicle (``swarmgcs/<swarm>/uav/<id>/state``) plus the topology
    (``swarmgcs/<swarm>/topology``) on ``session``; the :class:`TopologyManager` applies the
    mission's ``communication`` section (range, period, connectivity)."""

    def __init__(
        self, session: Any, swarm_name: str, ids: tuple[int, ...] | list[int], manager: TopologyManager | None
    ) -> None:
        self.swarm_name = swarm_name
        self.swarm = swarm_id(swarm_name)
        self.ids = tuple(int(i) for i in ids)
        self.manager = manager
        self.topology: Topology | None = None
        self.published = 0
        self._seq = np.zeros(len(self.ids), dtype=np.int64)
        # Not express: Zenoh batches what queues while its TX thread waits (see zenoh_bus.py);
        # congestion control "drop": a publisher never blocks the control loop.
        self._pubs = [session.declare_publisher(state_key(swarm_name, i), express=False) for i in self.ids]
        self._topo = session.declare_publisher(topology_key(swarm_name), express=False)

    @classmethod
    def for_mission(cls, session: Any, mission: Any) -> SwarmPublisher:
        c = mission.communication
        return cls(
            session,
            mission.bus.swarm,
            [v.id for v in mission.vehicles],
            TopologyManager(c.range_m, c.topology_period_s, c.keep_connected),
        )

    def step(
        self,
        t_s: float,
        p_m: ArrayLike,
        v_mps: ArrayLike,
        leader_index: int | None = None,
        r_mps2: ArrayLike | None = None,
        t_mps2: ArrayLike | None = None,
    ) -> None:
        """Publish row k of ``p_m``/``v_mps`` (N, 3) as vehicle k's state at mission time ``t_s``,
        and the topology when the manager re-evaluates it."""
        p = np.asarray(p_m, float)
        v = np.asarray(v_mps, float)
        if self.manager is not None:
            new = self.manager.update(t_s, p)
            if new is not None:
                self.topology = new
                self._topo.put(
                    encode_topology(
                        self.swarm, TopologyMessage(new.seq, new.t_s, new.lambda2, self.ids, new.adjacency, new.relayed)
                    )
                )
        n = len(self.ids)
        zero = np.zeros((n, 3))
        rows = np.concatenate(
            [
                p,
                v,
                zero if r_mps2 is None else np.asarray(r_mps2, float),
                zero if t_mps2 is None else np.asarray(t_mps2, float),
            ],
            axis=1,
        ).tolist()
        t = float(t_s)
        seq = self._seq.tolist()
        for k, vid in enumerate(self.ids):  # encode_state's layout, without building a VehicleState
            self._pubs[k].put(
                STATE_STRUCT.pack(
                    MAGIC,
                    VERSION,
                    KIND_STATE,
                    self.swarm,
                    vid,
                    FLAG_LEADER if leader_index == k else 0,
                    seq[k],
                    t,
                    *rows[k],
                )
            )
        self._seq += 1
        self.published += n

    def close(self) -> None:
        for p in (*self._pubs, self._topo):
            try:
                p.undeclare()
            except Exception:  # the session may already be closed
                pass
        self._pubs = []
