"""Typed, immutable missions loaded from YAML (design rule 4).

The config dataclasses (:mod:`swarmgcs.mission.schema`) import no YAML: the loader is imported
only when a file is loaded, so the control core can use the config without it (issue 14).
"""

from __future__ import annotations

from pathlib import Path

from swarmgcs.mission.schema import Mission, VehicleConfig

__all__ = ["Mission", "VehicleConfig", "load_mission"]


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission file; raises :class:`swarmgcs.errors.MissionError`."""
    from swarmgcs.mission.loader import load_dataclass, read_yaml

    mission = load_dataclass(Mission, path)
    mesh = mission.tunnel.mesh
    if mesh is not None:  # relative to the mission file; absolute from here on (any process)
        import dataclasses

        mesh = str((Path(path).parent / mesh).resolve())
        mission = dataclasses.replace(mission, tunnel=dataclasses.replace(mission.tunnel, mesh=mesh))
    try:  # the mesh must be flyable and the obstacle layout placeable: fail at load time
        mission.build_world()
    except ValueError as exc:
        from swarmgcs.errors import MissionError
        from swarmgcs.world.mesh_tunnel import MeshTunnelError

        key = "tunnel.mesh" if isinstance(exc, MeshTunnelError) else "obstacles.bands"
        _, lines = read_yaml(path)
        raise MissionError(str(path), key, str(exc), lines.get(key)) from None
    return mission
