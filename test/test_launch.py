"""The launch files, checked without launch (it is not on the package registries): each one's
generate_launch_description() runs against stand-ins for launch and launch_ros that record what it
builds, and every node, executable, argument and parameter it names must exist."""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((ROOT / "launch").glob("*.launch.py"))


class Recorded:
    """A stand-in for a launch class: keeps its arguments."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration(Recorded):
    @property
    def name(self) -> str:
        return self.args[0]


class ParameterValue(Recorded):
    pass


def stand_ins() -> dict[str, types.ModuleType]:
    names = {"launch": {"LaunchDescription": Recorded}, "launch.actions": {"DeclareLaunchArgument": Recorded},
             "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
             "launch.conditions": {"IfCondition": Recorded, "UnlessCondition": Recorded},
             "launch_ros": {}, "launch_ros.actions": {"Node": type("Node", (Recorded,), {})},
             "launch_ros.parameter_descriptions": {"ParameterValue": ParameterValue}}
    modules = {}
    for name, attributes in names.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        modules[name] = module
    return modules


def describe(path: Path) -> list[Recorded]:
    saved = {name: sys.modules.get(name) for name in stand_ins()}
    sys.modules.update(stand_ins())
    try:
        spec = importlib.util.spec_from_file_location(path.stem.replace(".", "_"), path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return list(module.generate_launch_description().args[0])
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


def node_parameters(executable: str) -> set[str]:
    module = importlib.import_module(f"led_ros.nodes.{executable}")
    return set(module.PARAMETERS) | {"use_sim_time"}


def test_the_common_set_ups_have_launch_files():
    assert [p.name for p in LAUNCH_FILES] == ["demonstrate.launch.py", "replay.launch.py", "train.launch.py",
                                              "watch.launch.py"]
    setup = (ROOT / "setup.py").read_text()
    assert '("share/" + package_name + "/launch", glob("launch/*.launch.py"))' in setup  # installed


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_every_node_and_parameter_a_launch_file_names_exists(path):
    from led_ros.cli import NODES

    entities = describe(path)
    declared = {e.args[0]: e.kwargs for e in entities if type(e).__name__ == "Recorded" and "description" in e.kwargs}
    nodes = [e for e in entities if type(e).__name__ == "Node"]
    assert nodes, path
    used: set[str] = set()
    for node in nodes:
        kwargs = node.kwargs
        assert kwargs["package"] == "led_ros" and kwargs["executable"] in NODES, kwargs
        # launch_ros turns name= into `-r __node:=NAME`, which renames every node of the process: the
        # learner's in-process sim and demonstrator would become "learner" too.
        assert not (kwargs["executable"] == "learner" and "name" in kwargs), path.name
        assert (ROOT / "lib_wrappers" / kwargs["executable"]).is_file()
        for parameters in kwargs.get("parameters", []):
            unknown = set(parameters) - node_parameters(kwargs["executable"])
            assert not unknown, (path.name, kwargs["executable"], unknown)
            for name, value in parameters.items():
                if isinstance(value, ParameterValue):
                    config = value.args[0]
                    used.add(config.name)
                    default = declared[config.name].get("default_value")
                    kind = value.kwargs["value_type"]
                    if default is not None:  # the default parses as the parameter's type
                        if kind is bool:
                            assert default in ("true", "false"), (name, default)
                        else:
                            kind(default)
                elif isinstance(value, LaunchConfiguration):
                    used.add(value.name)
        for argument in kwargs.get("arguments", []):
            if isinstance(argument, LaunchConfiguration):
                used.add(argument.name)
    assert used <= set(declared), (path.name, used - set(declared))
    assert set(declared) <= used, (path.name, "declared but unused", set(declared) - used)
