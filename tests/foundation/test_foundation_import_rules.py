"""The import rules of docs/architecture.md, checked on the source (ast, not grep).

- ``robot`` imports nothing of the project but itself;
- ``schemas`` imports only ``schemas`` and ``robot``;
- a service package imports ``schemas``, ``robot``, the shared libraries under ``services``
  (``bus``, ``recording``) and itself, never ``sim`` (the simulator service excepted), another
  service, or ``tools``; a shared library imports only ``schemas``, ``robot`` and itself;
- ``sim`` imports ``sim``, ``robot`` and ``schemas``.

Dynamic imports (``importlib.import_module("...")``, ``__import__("...")``) with a literal
module name count too: they hid perception's reach into ``sim.tasks`` before.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROJECT = {"robot", "schemas", "services", "sim", "tools"}
SHARED_LIBRARIES = {"bus", "recording"}


def imported_modules(path: Path, text: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``path`` (or in ``text``, as if it were
    that file), dynamic literal ones included."""
    tree = ast.parse(path.read_text() if text is None else text, filename=str(path))
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((node.lineno, module))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
            if name in ("import_module", "__import__"):
                out.append((node.lineno, node.args[0].value))
    return out


def allowed(source: tuple[str, ...], target: str) -> bool:
    """May the module at ``source`` (path parts) import ``target``?"""
    top = target.split(".")[0]
    if top not in PROJECT:
        return True  # the standard library and third-party packages
    owner = source[0]
    if owner == "robot":
        return top == "robot"
    if owner == "schemas":
        return top in ("schemas", "robot")
    if owner == "sim":
        return top in ("sim", "robot", "schemas")
    if owner == "services":
        service = source[1]
        if top in ("schemas", "robot"):
            return True
        if top == "sim":
            return service == "simulator"
        if top == "services":
            parts = target.split(".")
            if service in SHARED_LIBRARIES:  # a shared library imports only schemas, robot and itself
                return len(parts) > 1 and parts[1] == service
            return len(parts) == 1 or parts[1] in SHARED_LIBRARIES or parts[1] == service
        return False
    return True  # tools and tests may import anything


def violations() -> list[str]:
    found = []
    for top in ("robot", "schemas", "services", "sim"):
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = path.relative_to(ROOT).parts
            for line, module in imported_modules(path):
                if not allowed(parts, module):
                    found.append(f"{'/'.join(parts)}:{line} imports {module}")
    return found


def test_every_package_imports_only_what_the_architecture_allows():
    assert violations() == []


@pytest.mark.parametrize(
    ("source", "target", "ok"),
    [
        (("services", "executor", "skill.py"), "sim.world", False),
        (("services", "perception", "config.py"), "sim.tasks", False),
        (("services", "planner", "core.py"), "services.segmenter.pipeline", False),
        (("services", "planner", "core.py"), "services.bus.node", True),
        (("services", "simulator", "runner.py"), "sim.world", True),
        (("services", "recording", "reader.py"), "services.bus.node", False),
        (("services", "recorder", "service.py"), "services.recording.writer", True),
        (("robot", "kinematics.py"), "schemas.messages", False),
        (("schemas", "messages.py"), "robot.model", True),
        (("sim", "world.py"), "services.bus", False),
        (("tools", "cli.py"), "sim.world", True),
    ],
)
def test_the_rule_itself(source, target, ok):
    assert allowed(source, target) is ok


def test_dynamic_and_relative_imports_are_seen():
    probe = ROOT / "services" / "perception" / "probe.py"
    text = "import importlib\nfrom .config import X\nfrom . import fuse\nimportlib.import_module('sim.tasks')\n"
    modules = [name for _line, name in imported_modules(probe, text)]
    assert modules == ["importlib", "services.perception.config", "services.perception", "sim.tasks"]
