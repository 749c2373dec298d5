"""Mission files for the multi-process tests of issue 6."""

from __future__ import annotations

from pathlib import Path

import pytest

from ..conftest import TUNNEL_YAML

#: The shared 2-core box stalls whole processes: in one full-suite run the leader's agent went
#: 0.5 s of wall time without sending (1 s of mission time at speedup 2) and PX4's offboard-loss
#: failsafe took its vehicle (docs/decisions.md). The multi-process tests therefore give the
#: vehicles a 2 s setpoint timeout (COM_OF_LOSS_T, set and read back before flight); nothing
#: else about the mission changes.
SETPOINT_TIMEOUT_S = 2.0


def tolerant(text: str) -> str:
    head = "autopilot:\n  personality: px4"
    assert head in text
    return text.replace(head, head + f"\n  setpoint_timeout_s: {SETPOINT_TIMEOUT_S}", 1)


def clear(text: str) -> str:
    """No obstacles (the tests about links, monitoring and shutdown)."""
    return text[: text.index("  bands:")] + "  bands: []\n" + text[text.index("  radial_fraction_max") :]


@pytest.fixture(scope="session")
def tunnel_yaml(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("missions") / "tunnel.yaml"
    path.write_text(tolerant(TUNNEL_YAML.read_text()))
    return path


@pytest.fixture(scope="session")
def clear_tolerant_yaml(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("missions") / "clear.yaml"
    path.write_text(clear(tolerant(TUNNEL_YAML.read_text())))
    return path
