"""The layers, as imports: what may import what, and a core that runs without ROS.

* Every module but the nodes imports with rclpy made unimportable: the learning core, the
  engines, the tasks, the message layer, recording and the reports need no ROS client library
  (the message layer needs only the ROS message packages).
* ``bags/`` and ``messages`` never import ``nodes/``; ``core/`` never imports ``nodes/``,
  ``engines/``, the shared world pieces of ``worlds/`` or any task (it reads a task only through
  the registry and ``TaskDefinition``); no task imports another task.  ``led_ros.gym`` (the
  Gymnasium environments) sits above the tasks and engines: neither they, the worlds nor the core
  import it.  Imports inside functions count too.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "led_ros"

BLOCKED_IMPORT = r"""
import importlib, pkgutil, sys

class Blocked:
    def find_spec(self, name, path=None, target=None):
        if name == "rclpy" or name.startswith("rclpy."):
            raise ImportError(f"{name} is unimportable in this test")

sys.meta_path.insert(0, Blocked())
import led_ros
failed = []
for info in pkgutil.walk_packages(led_ros.__path__, "led_ros."):
    if info.name.startswith("led_ros.nodes") or info.name == "led_ros.__main__":
        continue
    try:
        importlib.import_module(info.name)
    except Exception as exc:
        failed.append(f"{info.name}: {exc!r}")
print("\n".join(failed))
sys.exit(1 if failed or "rclpy" in sys.modules else 0)
"""


def test_every_module_but_the_nodes_imports_without_rclpy():
    done = subprocess.run([sys.executable, "-c", BLOCKED_IMPORT], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr[-2000:]


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth of its code (relative imports resolved)."""
    here = module_name(path).split(".")
    if path.name != "__init__.py":
        here = here[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(here[: len(here) - node.level + 1]) if node.level else ""
            module = ".".join(p for p in (base, node.module or "") if p)
            out.add(module)
            out.update(f"{module}.{alias.name}" for alias in node.names)
    return out


MODULES = {module_name(p): imports_of(p) for p in PACKAGE.rglob("*.py")}


def importers(prefix: str) -> dict[str, set[str]]:
    return {name: found for name, found in MODULES.items() if name == prefix or name.startswith(prefix + ".")}


def reaching(found: set[str], prefix: str) -> set[str]:
    return {m for m in found if m == prefix or m.startswith(prefix + ".")}


@pytest.mark.parametrize("layer,forbidden", [
    ("led_ros.bags", "led_ros.nodes"),
    ("led_ros.messages", "led_ros.nodes"),
    ("led_ros.messages", "led_ros.bags"),
    ("led_ros.core", "led_ros.nodes"),
    ("led_ros.core", "led_ros.engines"),
    ("led_ros.core", "led_ros.worlds"),
    ("led_ros.core", "led_ros.gym"),
    ("led_ros.tasks", "led_ros.gym"),
    ("led_ros.engines", "led_ros.gym"),
    ("led_ros.worlds", "led_ros.gym"),
])
def test_a_layer_never_imports_the_one_above(layer, forbidden):
    offenders = {name: reaching(found, forbidden) for name, found in importers(layer).items()}
    assert not {k: v for k, v in offenders.items() if v}


def test_the_core_reaches_no_task_folder():
    from led_ros.tasks import REGISTRY

    for module, found in importers("led_ros.core").items():
        assert not [m for package in REGISTRY.values() for m in reaching(found, package)], module


def test_no_task_imports_another():
    from led_ros.tasks import REGISTRY

    for name, package in REGISTRY.items():
        others = [p for n, p in REGISTRY.items() if n != name]
        for module, found in importers(package).items():
            assert not [m for other in others for m in reaching(found, other)], module


def test_the_rules_see_imports_inside_functions(tmp_path):
    """The checker itself: a function-level import is found (so the rules above can fail)."""
    source = tmp_path / "led_ros" / "bags" / "x.py"
    source.parent.mkdir(parents=True)
    source.write_text("def f():\n    from led_ros.nodes import sim\n    from .. import messages\n")
    global PACKAGE
    saved, PACKAGE = PACKAGE, tmp_path / "led_ros"
    try:
        assert {"led_ros.nodes.sim", "led_ros.messages"} <= imports_of(source)
    finally:
        PACKAGE = saved
