"""The condition registry (led_ros.core.registry): every layer reads conditions from it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import tiny
from led_ros.config import load_run_config
from led_ros.core.conditions import Condition, make_condition
from led_ros.core.registry import CONDITION_NAMES, CONDITIONS, PAPER_CONDITIONS, condition_spec
from led_ros.errors import UsageError
from led_ros.reproduce import figures
from led_ros.tasks import TASK_NAMES, get_task, make_task

PACKAGE = Path(__file__).resolve().parents[1] / "led_ros"
# The files that still name conditions, as data about the paper's claims (each task's claims and D mode,
# the study's E&D comparisons), besides the registry and the configuration's default.
NAMING_CONDITIONS = {"core/registry.py", "config.py", "tasks/definition.py", "tasks/exploration/__init__.py",
                     "tasks/positioning/__init__.py", "tasks/avoidance/__init__.py", "reproduce/study.py"}


@pytest.mark.parametrize("name", CONDITION_NAMES)
def test_each_registered_condition_is_made_from_its_entry_point(name):
    config = load_run_config(None, tiny(condition=name))
    condition = make_condition(config, make_task(config))
    assert isinstance(condition, Condition)
    assert f"{type(condition).__module__}:{type(condition).__name__}" == condition_spec(name).entry_point


def test_an_unknown_condition_is_refused_in_one_line_never_defaulted():
    with pytest.raises(UsageError, match=r"^unknown condition 'bc'; valid choices: e, d-offline, d-online, ed, "
                                         r"d-then-e$"):
        load_run_config(None, tiny(condition="bc"))
    with pytest.raises(KeyError, match="valid conditions"):
        condition_spec("bc")


def test_the_paper_conditions_and_their_labels_come_from_the_registry():
    assert PAPER_CONDITIONS == ("e", "d-offline", "d-online", "ed")
    for name, spec in CONDITIONS.items():
        assert figures.LABELS[name] == spec.label and figures.COLOURS[name] == spec.colour
    assert len({spec.colour for spec in CONDITIONS.values()} | {figures.COLOURS["demonstrator"]}) == len(CONDITIONS) + 1


def test_min_iterations_is_read_from_the_registry():
    with pytest.raises(UsageError, match="condition d-then-e needs iterations >= 2, got 1"):
        load_run_config(None, tiny(condition="d-then-e", iterations=1))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_every_task_costs_every_condition_and_claims_only_registered_ones(task):
    definition = get_task(task)
    assert set(definition.campaign_cost) == set(CONDITION_NAMES)
    for claim in definition.report.claims:
        assert {claim.a, claim.b} <= set(CONDITION_NAMES) | {"demonstrator"}, claim


def test_no_other_module_tests_a_condition_name():
    """A string literal equal to a condition name appears only in the files that register or
    describe conditions (NAMING_CONDITIONS); docstrings and comments do not count."""
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        relative = path.relative_to(PACKAGE).as_posix()
        if relative in NAMING_CONDITIONS:
            continue
        tree = ast.parse(path.read_text())
        docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                      if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                      and node.body and isinstance(node.body[0], ast.Expr)}
        offenders += [f"{relative}:{node.lineno} {node.value!r}" for node in ast.walk(tree)
                      if isinstance(node, ast.Constant) and node.value in CONDITION_NAMES
                      and id(node) not in docstrings]
    assert not offenders
