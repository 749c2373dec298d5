from __future__ import annotations

from pathlib import Path

import pytest

from swarmgcs.mission import Mission, load_mission

ROOT = Path(__file__).resolve().parents[1]
TUNNEL_YAML = ROOT / "missions" / "tunnel.yaml"


@pytest.fixture(scope="session")
def mission() -> Mission:
    return load_mission(TUNNEL_YAML)


@pytest.fixture(scope="session")
def world(mission):
    return mission.build_world(42)
