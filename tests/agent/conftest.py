"""Mission files for the multi-process tests of issue 6."""

from __future__ import annotations

from pathlib import Path

import pytest

from ..mission_text import clear, hovering, short, tolerant, write_variant


@pytest.fixture(scope="session")
def tunnel_yaml(tmp_path_factory) -> Path:
    """The first half of the tunnel, its five obstacles, holding at the goal (tests/mission_text.py)."""
    return write_variant(tmp_path_factory.mktemp("missions"), "short.yaml", tolerant, short, hovering)


@pytest.fixture(scope="session")
def clear_tolerant_yaml(tmp_path_factory) -> Path:
    return write_variant(tmp_path_factory.mktemp("missions"), "clear.yaml", clear, tolerant)
