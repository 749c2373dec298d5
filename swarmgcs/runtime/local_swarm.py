"""A whole distributed swarm on one machine: one emulator process and one ``swarmgcs agent``
process per vehicle, on loopback (the tests and ``tools/fly_agents.py``). A full Zenoh mesh: each
agent listens on its own free 127.0.0.1 port and connects to every other's; scouting stays off."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
#: Ports other tools of this project, PX4/ArduPilot SITL and Zenoh's default use.
_AVOID = [(14540, 14600), (5760, 6100), (18570, 18600), (7447, 7447)]


def free_port() -> int:
    """A free TCP port on 127.0.0.1 outside the ranges SITL and Zenoh use."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if not any(lo <= port <= hi for lo, hi in _AVOID):
            return port


class LocalSwarm:
    """Start the emulator and one agent per id in ``ids`` (PX4 personality: the agents share its
    simulated clock); :meth:`wait` for their results, :meth:`close` to end what is left."""

    def __init__(self, mission: Path, ids: list[int], speedup: float, offset: int, out: Path, seed: int = 42) -> None:
        self.ids = ids
        self.out = out
        self.ports = {vid: free_port() for vid in ids}
        self.emulator = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sitl_bridge",
                "--mission",
                str(mission),
                "--personality",
                "px4",
                "--speedup",
                repr(speedup),
                "--port-offset",
                str(offset),
                "--seed",
                str(seed),
                "--lockstep",  # issue 14: time advances as every agent grants it
                "--lockstep-clients",
                str(len(ids)),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=ENV,
        )
        self.agents: dict[int, subprocess.Popen] = {}
        for vid in ids:
            args = [
                sys.executable,
                "-m",
                "swarmgcs",
                "agent",
                str(mission),
                "--id",
                str(vid),
                "--speedup",
                repr(speedup),
                "--port-offset",
                str(offset),
                "--seed",
                str(seed),
                "--json",
                "--quiet",
                "--out",
                str(out / f"uav{vid}"),
                "--personality",
                "px4",
                "--lockstep",
                "--zenoh-listen",
                f"tcp/127.0.0.1:{self.ports[vid]}",
            ]
            for other in ids:
                if other != vid:
                    args += ["--zenoh-connect", f"tcp/127.0.0.1:{self.ports[other]}"]
            self.agents[vid] = subprocess.Popen(
                args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV
            )

    def endpoints(self) -> list[str]:
        return [f"tcp/127.0.0.1:{p}" for p in self.ports.values()]

    def wait(self, timeout_s: float) -> dict[int, tuple[int, dict | None, str]]:
        """Each agent's (exit status, metrics, stderr)."""
        res = {}
        for vid, p in self.agents.items():
            try:
                out, err = p.communicate(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                out, err = p.communicate()
            m = json.loads(out.strip().splitlines()[-1]) if out.strip() else None
            res[vid] = (p.returncode, m, err)
        return res

    def close(self) -> None:
        for p in self.agents.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
        self.emulator.terminate()
        try:
            self.emulator.wait(10)
        except subprocess.TimeoutExpired:
            self.emulator.kill()


class BusListener:
    """An independent Zenoh session (peer, scouting off, loopback) that decodes every state
    sample of swarm ``swarm`` it hears from ``connect``: a test's or a tool's view of the bus."""

    def __init__(self, connect: list[str], swarm: str = "tunnel") -> None:
        from swarmgcs.bus.codec import state_key_all, swarm_id, topology_key
        from swarmgcs.bus.zenoh_bus import ZenohConfig, open_session

        self.config = ZenohConfig(listen_endpoints=(f"tcp/127.0.0.1:{free_port()}",), connect_endpoints=tuple(connect))
        self.session = open_session(self.config)
        self._lock = threading.Lock()
        self._samples: list[Any] = []
        self._sid = swarm_id(swarm)
        self.topologies: list[Any] = []  #: every topology message heard (decoded)
        self._sub = self.session.declare_subscriber(state_key_all(swarm), self._on)
        self._topo_sub = self.session.declare_subscriber(topology_key(swarm), self._on_topology)

    def _on_topology(self, sample: Any) -> None:
        from swarmgcs.bus.codec import decode_topology

        self._keep(sample, decode_topology, self.topologies)

    def _on(self, sample: Any) -> None:
        from swarmgcs.bus.codec import decode_state

        self._keep(sample, decode_state, self._samples)

    def _keep(self, sample: Any, decode: Any, into: list[Any]) -> None:
        """Zenoh's thread: decode ``sample`` and append it to ``into`` under the lock; a sample
        that does not decode (another swarm, a foreign payload) is dropped."""
        from swarmgcs.bus.codec import DecodeError

        try:
            msg = decode(sample.payload.to_bytes(), self._sid)
        except DecodeError:
            return
        with self._lock:
            into.append(msg)

    def snapshot(self) -> list[Any]:
        with self._lock:
            return list(self._samples)

    def close(self) -> None:
        self._sub.undeclare()
        self._topo_sub.undeclare()
        self.session.close()


def pooled_follower_errors(
    mission: Any, world: Any, out: Path, skip: tuple[int, ...] = (), progress_max: float = 1.0
) -> np.ndarray:
    """Each follower's own formation error (its agent's own row of ``out/uav<id>/trajectory.npz``:
    its telemetry, its target) on the ticks inside the tunnel, pooled as the single-process
    metrics pool every follower's; with ``progress_max`` < 1 only while the follower is within
    that fraction of the tunnel (:func:`tunnel_errors`)."""
    errs = []
    for k, v in enumerate(mission.vehicles):
        if k == mission.leader_index or v.id in skip:
            continue
        z = np.load(out / f"uav{v.id}" / "trajectory.npz")
        errs.append(tunnel_errors(world, z["p"][:, k], z["p_d"][:, k], progress_max))
    return np.concatenate(errs)


def tunnel_errors(world: Any, p: np.ndarray, p_d: np.ndarray, progress_max: float = 1.0) -> np.ndarray:
    """``|p_d − p|`` of the samples ``(..., 3)`` inside the tunnel and at most ``progress_max`` of
    its length along (the ticks the metrics pool, cut where a test changed the flight)."""
    c = world.tunnel.closest(p)
    inside = c.in_section & (c.d_wall > 0.0) & (c.t <= progress_max)
    return np.linalg.norm(p_d - p, axis=-1)[inside]


def election_latency_s(samples: list[Any], lost_id: int) -> tuple[int, float] | None:
    """From the bus: (new leader id, mission s from ``lost_id``'s last sample to the first sample
    another vehicle published with the leader flag), or None if nobody took the lead."""
    last = max((s.t_s for s in samples if s.vehicle_id == lost_id), default=None)
    flagged = sorted((s.t_s, s.vehicle_id) for s in samples if s.leader and s.vehicle_id != lost_id)
    if last is None or not flagged:
        return None
    return flagged[0][1], flagged[0][0] - last
