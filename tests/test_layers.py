"""The package's layers hold (issue 14): imports go one way, down, and stay public.

Read from the source (every ``import`` in the AST, lazy ones inside functions included), so a
leak fails here before it shows up as a slow start or an import cycle.
"""

from __future__ import annotations

import ast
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


#: What each part of the package may import of the others: world and the config at the bottom,
#: then the control core, the wire protocol, the autopilot strategies, the bus, the simulator
#: and the flight runner (side by side), the runtime, the CLI. Anything not listed is a leak.
ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "world": {"errors"},
    "mission": {"errors", "world"},
    "record": {"errors"},
    "core": {"errors", "world", "mission"},
    "mavlink": {"errors", "world"},
    "autopilots": {"errors", "mavlink", "mission"},
    "bus": {"errors", "world", "mission", "core"},
    "sim": {"errors", "world", "mission", "record", "core"},
    "flight": {"errors", "world", "mission", "record", "core", "mavlink", "autopilots", "bus"},
    "runtime": {"errors", "world", "mission", "record", "core", "mavlink", "autopilots", "bus", "sim", "flight"},
    "cli": {"errors", "world", "mission", "record", "core", "mavlink", "autopilots", "bus", "sim", "flight", "runtime"},
    "__main__": {"cli"},
    "__init__": set(),
}
#: Modules only the top (and the mission package's own lazy loader) may import: the YAML loader.
TOP_ONLY = {"swarmgcs.mission.loader": {"mission", "runtime", "cli"}}


def _modules() -> list[tuple[str, str, ast.Module]]:
    """``(part, module name, tree)`` of every module under ``swarmgcs/``."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts)  # a package's own module keeps its ``.__init__``: relative imports resolve from it
        part = rel.parts[1] if len(rel.parts) > 2 else rel.parts[1].removesuffix(".py")
        out.append((part, name, ast.parse(path.read_text(encoding="utf-8"), str(path))))
    return out


def _imports(tree: ast.Module, module: str) -> list[tuple[int, str, list[str]]]:
    """``(line, imported module, names)`` of every import, at any depth (lazy ones included);
    relative imports resolved against ``module``."""
    out: list[tuple[int, str, list[str]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name, []) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(module.split(".")[: -node.level] + ([base] if base else []))
            out.append((node.lineno, base, [a.name for a in node.names]))
    return out


def test_every_part_of_the_package_is_in_the_layer_table():
    assert {part for part, _, _ in _modules()} <= set(ALLOWED)


def test_imports_go_down_the_layers():
    leaks = []
    for part, name, tree in _modules():
        for line, target, _ in _imports(tree, name):
            if not target.startswith("swarmgcs.") and target != "swarmgcs":
                continue
            pieces = target.split(".")
            other = pieces[1] if len(pieces) > 1 else "__init__"
            if other != part and other not in ALLOWED[part]:
                leaks.append(f"{name}:{line} imports {target} ({part} may not import {other})")
            for top, allowed in TOP_ONLY.items():
                if (target == top or target.startswith(top + ".")) and part not in allowed:
                    leaks.append(f"{name}:{line} imports {target} (only {sorted(allowed)} may)")
    assert not leaks, "\n".join(leaks)


#: Packages exempt from the rule (none: the runtime's refactor made its shared names public).
PRIVATE_EXEMPT: set[str] = set()


def test_no_private_name_is_imported_from_another_module():
    """``from swarmgcs.x import _name`` couples a module to another's internals: make it public."""
    found = []
    for part, name, tree in _modules():
        if part in PRIVATE_EXEMPT:
            continue
        for line, target, names in _imports(tree, name):
            if target.startswith("swarmgcs"):
                found += [f"{name}:{line} imports {n} from {target}" for n in names if n.startswith("_")]
    assert not found, "\n".join(found)


def test_the_layer_check_sees_lazy_and_relative_imports():
    tree = ast.parse("def f():\n    from swarmgcs.sim.simulator import simulate\nfrom .status import _X\n")
    got = _imports(tree, "swarmgcs.flight.runner")
    assert (2, "swarmgcs.sim.simulator", ["simulate"]) in got and (3, "swarmgcs.flight.status", ["_X"]) in got
    assert _imports(ast.parse("from . import runner"), "swarmgcs.flight.__init__") == [
        (1, "swarmgcs.flight", ["runner"])
    ]
