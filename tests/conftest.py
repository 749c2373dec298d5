from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import pytest

from swarmgcs.mission import Mission, load_mission

ROOT = Path(__file__).resolve().parents[1]
TUNNEL_YAML = ROOT / "missions" / "tunnel.yaml"
#: The environment for the subprocesses tests start: this checkout's code, not an installed one.
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


@pytest.fixture(scope="session")
def mission() -> Mission:
    return load_mission(TUNNEL_YAML)


@pytest.fixture(scope="session")
def world(mission):
    return mission.build_world(42)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (pyproject's ``-n 2``) the tests that open loopback sockets or start
    flights in other processes (marker ``network``) form one group, run by one worker in order:
    no two of them share a port range or the CPU at once, as when the suite ran in one process."""
    for item in items:
        if item.get_closest_marker("network"):
            item.add_marker(pytest.mark.xdist_group("loopback"))


_SIMULATED: dict = {}


def simulated(
    mission: Mission, seed: int | None, policy: Literal["event", "periodic"] | None = None, plant: str | None = None
):
    """``simulate(mission, seed, policy, plant=plant)``, run once per session for each distinct
    flight: the simulator is deterministic (``test_same_seed_same_numbers_to_the_bit`` checks that
    with two separate runs), so the tests that look at the same flight share it. ``policy`` and
    ``plant`` None mean the mission's own, as in :func:`simulate`. Read the result; do not change it.
    """
    from swarmgcs.sim.simulator import simulate

    chosen = policy or mission.transmission.policy
    key = (mission, seed, chosen, plant or mission.plant_name())
    if key not in _SIMULATED:
        _SIMULATED[key] = simulate(mission, seed, chosen, plant=key[3])
    return _SIMULATED[key]
