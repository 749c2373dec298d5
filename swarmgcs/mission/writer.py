"""A mission back to YAML: the file :func:`swarmgcs.mission.load_mission` loads into an equal mission.

Every key is written out (defaults included), so the file does not depend on the schema's
defaults of the day; floats are written as ``repr`` writes them, which reads back to the bit.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from swarmgcs.mission.schema import Mission, VehicleConfig


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value) if f.init}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def mission_yaml(mission: Mission, header: str = "") -> str:
    """The mission as YAML text; ``header`` (lines) is written first as ``#`` comments."""
    import yaml

    class _Dumper(yaml.SafeDumper):
        pass

    def flow_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
        # Vectors and vehicles on one line each, as the hand-written missions have them.
        flat = all(not isinstance(v, (list, dict)) for v in data)
        return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flat)

    _Dumper.add_representer(list, flow_list)
    data = _plain(mission)
    vehicles = data.pop("vehicles")
    body = yaml.dump(data, Dumper=_Dumper, sort_keys=False, width=120, default_flow_style=False)
    rows = "".join(f"  - {_vehicle(v)}\n" for v in vehicles)
    head = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    return f"{head}{body}vehicles:\n{rows}"


def _vehicle(v: dict[str, Any]) -> str:
    import yaml

    defaults = _plain(VehicleConfig(id=1))
    keep = {k: x for k, x in v.items() if k in ("id", "slot", "home_m", "staging_m") or x != defaults[k]}
    return yaml.safe_dump(keep, default_flow_style=True, sort_keys=False, width=10_000).strip()


def write_mission(mission: Mission, path: str | Path, header: str = "") -> Path:
    """Write ``mission`` to ``path`` (its folder created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(mission_yaml(mission, header), encoding="utf-8")
    return path
