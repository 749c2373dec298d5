"""No function in the flight runner's package or in the asyncio runtime is longer than 80 lines
(issue 14): a phase or a loop that grows past that is split into the steps it is made of."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 80


@pytest.mark.parametrize("package", ["flight", "runtime"])
def test_no_function_is_longer_than_80_lines(package):
    long = []
    for path in sorted((ROOT / "swarmgcs" / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > MAX_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {lines} lines")
    assert not long, "\n".join(long)
