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
    try:  # the obstacle layout must be placeable: fail at load time, not mid-flight
        mission.build_world()
    except ValueError as exc:
        from swarmgcs.errors import MissionError

        _, lines = read_yaml(path)
        raise MissionError(str(path), "obstacles.bands", str(exc), lines.get("obstacles.bands")) from None
    return mission
