"""The whole swarm's bus in one process, one call per control tick (the simulator and the ground
station of single-process mode).

:class:`SwarmBus` holds one endpoint per vehicle (in-memory or Zenoh, all on one session) and
the :class:`~swarmgcs.bus.topology.TopologyManager`. Each tick, :meth:`SwarmBus.step` re-evaluates
the topology when its period is up (and applies it to every endpoint, and publishes it where the
endpoints can), has every vehicle publish its state, and returns what each vehicle holds about
the others as the arrays :func:`swarmgcs.core.consensus.formation_consensus_received` takes;
:meth:`SwarmBus.consensus` is that call.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmgcs.bus.channel import Channel, DelayModel, WallDistance
from swarmgcs.bus.endpoint import BusEndpoint
from swarmgcs.bus.memory import InMemoryNetwork
from swarmgcs.bus.topology import Topology, TopologyManager, full_topology
from swarmgcs.core.consensus import formation_consensus_received
from swarmgcs.errors import BusError
from swarmgcs.mission.schema import Mission

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BusTick:
    """What the bus gave this tick. Row i: what vehicle i holds (mission order)."""

    received_p_m: Array  #: (N, N, 3) positions as last received
    received_v_mps: Array  #: (N, N, 3) velocities as last received
    received_r_mps2: Array  #: (N, N, 3) neighbours' R (§2.4.2 cooperative avoidance)
    received_t_mps2: Array  #: (N, N, 3) neighbours' T
    valid: NDArray[np.bool_]  #: (N, N) fresh (not stale, not own, heard at all)
    age_s: Array  #: (N, N) age of each held sample (NaN: never heard)
    topology: Topology  #: the graph in use
    topology_changed: bool  #: re-evaluated this tick


class SwarmBus:
    """Every vehicle's endpoint plus the topology manager (None: everyone hears everyone)."""

    def __init__(self, endpoints: Sequence[BusEndpoint], manager: TopologyManager | None) -> None:
        self.endpoints = list(endpoints)
        self.ids = tuple(int(e.vehicle_id) for e in self.endpoints if e.vehicle_id is not None)
        if len(self.ids) != len(self.endpoints):
            raise BusError("every endpoint of a SwarmBus must belong to a vehicle")
        self.manager = manager
        self.topology = full_topology(len(self.ids))

    @classmethod
    def in_memory(
        cls, mission: Mission, rng: np.random.Generator, wall_distance: WallDistance | None = None
    ) -> SwarmBus:
        """The simulator's bus: Table 1 loss, the §3.3.2 delay model, range topology, all from
        the mission's ``communication`` and ``bus`` sections, seeded by ``rng``."""
        c = mission.communication
        net = InMemoryNetwork(
            mission.bus.swarm,
            [v.id for v in mission.vehicles],
            mission.bus.stale_s,
            c.loss,
            DelayModel.from_config(c),
            rng,
            wall_distance,
        )
        return cls(
            [net.endpoint(v.id) for v in mission.vehicles],
            TopologyManager(c.range_m, c.topology_period_s, c.keep_connected),
        )

    @classmethod
    def zenoh(
        cls,
        mission: Mission,
        session: object,
        clock: Callable[[], float],
        channel: Channel | None = None,
        wall_distance: WallDistance | None = None,
    ) -> SwarmBus:
        """The ground station's bus: every vehicle's endpoint on one Zenoh ``session`` (from
        :func:`~swarmgcs.bus.zenoh_bus.open_session`), ``clock`` the mission time. The radio is
        real in the field (``channel`` None); a ``channel`` emulates it on receipt."""
        from swarmgcs.bus.zenoh_bus import ZenohBus

        c = mission.communication
        ids = [v.id for v in mission.vehicles]
        eps = [
            ZenohBus(
                session,  # type: ignore[arg-type]
                mission.bus.swarm,
                vid,
                ids,
                clock,
                mission.bus.stale_s,
                channel,
                wall_distance,
            )
            for vid in ids
        ]
        return cls(eps, TopologyManager(c.range_m, c.topology_period_s, c.keep_connected))

    def step(
        self,
        t_s: float,
        p_m: ArrayLike,
        v_mps: ArrayLike,
        leader_index: int | None = None,
        r_mps2: ArrayLike | None = None,
        t_mps2: ArrayLike | None = None,
    ) -> BusTick:
        """One tick at mission time ``t_s``: topology, publish row k of ``p_m``/``v_mps``/… ``(N, 3)``
        for vehicle k, read every vehicle's table."""
        p = np.asarray(p_m, float)
        v = np.asarray(v_mps, float)
        zeros = np.zeros_like(p)
        r = zeros if r_mps2 is None else np.asarray(r_mps2, float)
        t = zeros if t_mps2 is None else np.asarray(t_mps2, float)
        changed = False
        if self.manager is not None:
            new = self.manager.update(t_s, p)
            if new is not None:
                self.topology, changed = new, True
                for e in self.endpoints:
                    e.set_topology(new)
                publish = getattr(self.endpoints[0], "publish_topology", None)
                if publish is not None:
                    publish(new)
        for k, e in enumerate(self.endpoints):
            e.publish_now(t_s, p[k], v[k], r[k], t[k], leader_index == k)
        tabs = [e.neighbours(t_s) for e in self.endpoints]
        return BusTick(
            np.stack([x.p_m for x in tabs]),
            np.stack([x.v_mps for x in tabs]),
            np.stack([x.r_mps2 for x in tabs]),
            np.stack([x.t_mps2 for x in tabs]),
            np.stack([x.valid for x in tabs]),
            np.stack([x.age_s for x in tabs]),
            self.topology,
            changed,
        )

    @staticmethod
    def consensus(
        tick: BusTick,
        p_m: ArrayLike,
        v_mps: ArrayLike,
        offsets_m: ArrayLike,
        w1: float,
        w2: float,
        leader_index: int | None = None,
    ) -> Array:
        """``F_consensus`` ``(N, 3)`` (§2.3.8) over the topology in use, from what was received.

        ``offsets_m`` ``(N, 3)``: each vehicle's desired offset from the leader (leader row 0).
        ``leader_index``: the leader does not listen (its row is zero), so consensus never drags
        the leader off its reference; None lets every vehicle listen.
        """
        a = tick.topology.adjacency.copy()
        if leader_index is not None:
            a[leader_index] = False
        return formation_consensus_received(
            p_m, v_mps, offsets_m, tick.received_p_m, tick.received_v_mps, tick.valid, a, w1, w2
        )

    def close(self) -> None:
        for e in self.endpoints:
            e.close()
