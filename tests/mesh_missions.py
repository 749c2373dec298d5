"""Missions through generated meshes (issue 15, part 4), written as YAML beside the mesh.

The tunnel mission with its ``tunnel`` section replaced by ``{mesh: NAME}``, no obstacles, and
its five vehicles staged in their cross (scaled by the elastic factor at the entrance) just
before the entrance, so the swarm enters through the portal.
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


def write_mission(folder: Path, mesh, name: str, **extra) -> Path:
    """Save ``mesh`` as ``folder/scans/NAME`` and a mission flying it as ``folder/NAME.yaml``
    (the mesh path relative to the mission, as a user writes it); returns the mission's path.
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
        # distinct homes: the up and down vehicles take off 3 and 6 m behind the others
        home = staging - (3.0 * (up > 0) + 6.0 * (up < 0)) * tan
        v["home_m"] = [float(home[0]), float(home[1]), 0.0]
    for key, value in extra.items():
        data[key] = dict(data.get(key) or {}, **value)
    path = folder / f"{Path(name).stem}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def load(path: Path) -> Mission:
    return load_mission(path)
