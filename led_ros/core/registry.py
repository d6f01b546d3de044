"""The registry of learning conditions: what every layer knows of a condition, in one place.

Each condition is registered once, as a ``ConditionSpec``: its name, what the reports call it and
colour it, the class that runs it (an entry point, as Gymnasium registers an environment), and what
of a run configuration it reads.  Configuration checks, the campaign, the figures, the learner node
and the tests read this table; nothing else tests a condition's name.  The module imports nothing
of led_ros, so the configuration, the layer below the core, can check names against it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any

__all__ = ["CONDITIONS", "CONDITION_NAMES", "PAPER_CONDITIONS", "ConditionSpec", "condition_spec"]


@dataclass(frozen=True)
class ConditionSpec:
    """One learning condition.

    ``entry_point``: ``"module:Class"`` of its ``led_ros.core.conditions.Condition``, made with
    ``(config, task, **kwargs)``.  ``reads``: the optional parts of a run configuration it reads
    (``"search"``: the optimizer and its section); the others cannot change its results.
    ``in_paper``: one of Pagliuca & Nolfi's four conditions (what ``led-ros reproduce`` runs).
    ``starts_from_candidates``: it begins with the best of ``xnes.initial_candidates`` random vectors.
    ``min_iterations``: the fewest iterations it can run.  ``learns_from_recording``: it can learn from
    a recording's pairs (``demonstration.recording``) in place of the built-in demonstrator.
    """

    name: str
    label: str
    colour: str
    entry_point: str
    reads: tuple[str, ...]
    in_paper: bool = True
    kwargs: dict[str, Any] = field(default_factory=dict)
    starts_from_candidates: bool = False
    min_iterations: int = 1
    learns_from_recording: bool = False

    def make(self, config: Any, task: Any) -> Any:
        """The condition, ready to ``start``, for a run configuration and its task."""
        module, name = self.entry_point.split(":")
        return getattr(importlib.import_module(module), name)(config, task, **self.kwargs)


_CONDITIONS = "led_ros.core.conditions"
# The paper's four conditions, then the sequential baseline its introduction argues against; the
# reports list conditions in this order.
CONDITIONS: dict[str, ConditionSpec] = {spec.name: spec for spec in (
    ConditionSpec("e", "E", "tab:orange", f"{_CONDITIONS}:Experience", ("search", "xnes"),
                  starts_from_candidates=True),
    ConditionSpec("d-offline", "D offline", "tab:green", f"{_CONDITIONS}:Demonstration", ("demonstration",),
                  kwargs={"online": False}, learns_from_recording=True),
    ConditionSpec("d-online", "D online", "tab:olive", f"{_CONDITIONS}:Demonstration", ("demonstration",),
                  kwargs={"online": True}),
    ConditionSpec("ed", "E&D", "tab:blue", f"{_CONDITIONS}:ExperienceAndDemonstration",
                  ("search", "xnes", "demonstration", "ed"), starts_from_candidates=True,
                  learns_from_recording=True),
    ConditionSpec("d-then-e", "D then E", "tab:purple", f"{_CONDITIONS}:DemonstrationThenExperience",
                  ("search", "demonstration", "d_then_e"), in_paper=False, min_iterations=2),
)}
CONDITION_NAMES = tuple(CONDITIONS)
PAPER_CONDITIONS = tuple(name for name, spec in CONDITIONS.items() if spec.in_paper)


def condition_spec(name: str) -> ConditionSpec:
    """The registered condition ``name``; KeyError naming the conditions for an unknown one."""
    if name not in CONDITIONS:
        raise KeyError(f"unknown condition {name!r}; valid conditions: {', '.join(CONDITION_NAMES)}")
    return CONDITIONS[name]
