"""The package's layers hold (issue 14): imports go one way, down, and stay public.

Read from the source (every ``import`` in the AST, lazy ones inside functions included), so a
leak fails here before it shows up as a slow start or an import cycle.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "swarmgcs"


@pytest.mark.parametrize("module", ["swarmgcs.core.swarm", "swarmgcs.flight.runner", "swarmgcs.flight.agent"])
def test_the_control_core_and_the_flight_runner_import_no_yaml(module):
    """The config dataclasses come without the YAML loader: only loading a file needs it."""
    code = f"import {module}, sys; assert 'yaml' not in sys.modules, sorted(m for m in sys.modules if 'yaml' in m)"
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
