"""Five ``swarmgcs agent`` processes and one emulator process on loopback (the distributed mode as
a user runs it on one machine): a full Zenoh mesh, each agent listening on its own 127.0.0.1 port
and connecting to every other's."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from ..bus.helpers import free_port
from ..conftest import ROOT

ENV = dict(os.environ, PYTHONPATH=str(ROOT))


class LocalSwarm:
    def __init__(self, mission: Path, ids: list[int], speedup: float, offset: int, out: Path, seed: int = 42) -> None:
        self.ids = ids
        self.out = out
        self.ports = {vid: free_port() for vid in ids}
        self.emulator = subprocess.Popen(
            [sys.executable, "-m", "sitl_bridge", "--mission", str(mission), "--personality", "px4",
             "--speedup", repr(speedup), "--port-offset", str(offset), "--seed", str(seed)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=ENV)
        self.agents: dict[int, subprocess.Popen] = {}
        for vid in ids:
            args = [sys.executable, "-m", "swarmgcs", "agent", str(mission), "--id", str(vid), "--speedup", repr(speedup),
                    "--port-offset", str(offset), "--seed", str(seed), "--json", "--quiet", "--out", str(out / f"uav{vid}"),
                    "--personality", "px4", "--zenoh-listen", f"tcp/127.0.0.1:{self.ports[vid]}"]
            for other in ids:
                if other != vid:
                    args += ["--zenoh-connect", f"tcp/127.0.0.1:{self.ports[other]}"]
            self.agents[vid] = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)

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
