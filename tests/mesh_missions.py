"""Missions through generated meshes (issue 15, part 4), written as YAML beside the mesh.

The tunnel mission with its ``tunnel`` section replaced by ``{mesh: NAME}``, no obstacles, and
its five vehicles staged in their cross (scaled by the elastic factor at the entrance) just
before the entrance, so the swarm enters through the portal, their homes in a line across it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from swarmgcs.mission import Mission, load_mission
from swarmgcs.world.mesh_tunnel import tunnel_from_mesh

from .conftest import TUNNEL_YAML

#: Reason: the staging lies this far before the entrance, on its axis, so the swarm enters through
#: the portal; before the entrance C(0) is the nearest centreline point, so a vehicle farther
#: than R(0) from it is "outside the wall" to the wall field, which would throw it forward.
_STAGING_BACK_M = 3.0


def write_mission(folder: Path, mesh, name: str, abreast: bool = False, **extra) -> Path:
    """Save ``mesh`` as ``folder/scans/NAME`` and a mission flying it as ``folder/NAME.yaml``
    (the mesh path relative to the mission, as a user writes it); returns the mission's path.
    ``abreast``: only the leader and the two side vehicles (ids 1-3, leader 2), a cheaper flight.
    ``extra``: sections to merge over the tunnel mission's."""
    (folder / "scans").mkdir(parents=True, exist_ok=True)
    mesh.export(folder / "scans" / name)
    data = yaml.safe_load(TUNNEL_YAML.read_text(encoding="utf-8"))
    data["name"] = Path(name).stem
    data["tunnel"] = {"mesh": f"scans/{name}"}
    data["obstacles"]["bands"] = []
    tunnel = tunnel_from_mesh(str(folder / "scans" / name), data["limits"]["uav_radius_m"])
    entry, tan = tunnel.centreline(0.0), tunnel.tangent(0.0)
    heading = math.atan2(tan[1], tan[0])
    f = data["formation"]
    sigma = f["sigma_base"] * min(1.0, float(tunnel.radius(0.0)) / f["ref_radius_m"])
    lead = entry - _STAGING_BACK_M * tan
    for v in data["vehicles"]:
        fwd, left, up = (sigma * f["spacing_m"] * c for c in v["slot"])
        staging = lead + fwd * tan + left * np.array([-math.sin(heading), math.cos(heading), 0.0]) + [0, 0, up]
        v["staging_m"] = [float(c) for c in staging]
        # distinct homes in a line across the axis (right, down, leader, up, left), so the
        # landing points (the homes' pattern carried past the exit) lie outside the tunnel too
        across = left if left else (up / 2.0)
        home = lead + across * np.array([-math.sin(heading), math.cos(heading), 0.0])
        v["home_m"] = [float(home[0]), float(home[1]), 0.0]
    if abreast:
        three = [v for v in data["vehicles"] if v["slot"][2] == 0.0]
        leader = [v["id"] for v in three].index(f["leader_id"])
        data["vehicles"] = [dict(v, id=i + 1) for i, v in enumerate(three)]
        data["formation"] = dict(f, leader_id=leader + 1)
    for key, value in extra.items():
        data[key] = dict(data.get(key) or {}, **value)
    path = folder / f"{Path(name).stem}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def load(path: Path) -> Mission:
    return load_mission(path)
