"""What a task is: the one definition that every layer of led_ros reads.

A task is a folder, ``led_ros/tasks/<name>/``, whose ``__init__`` defines ``TASK``, a
``TaskDefinition``.  Config, training and evaluation take the world, the trials and the fast
engine from it; the sim and the recordings its pymunk engine and its ROS layout; the demonstrator
node its policy.  Engines and ROS pieces are named as ``"module:attribute"`` and imported on first
use, so that training never imports pymunk or a ROS message package, and reading a definition
imports only the task's world.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["ClaimTest", "TaskDefinition", "TaskReport", "load"]


def load(reference: str) -> Any:
    """The attribute a ``"package.module:attribute"`` reference names."""
    module, _, attribute = reference.partition(":")
    return getattr(importlib.import_module(module), attribute)


@dataclass(frozen=True)
class ClaimTest:
    """One Mann-Whitney test of one of the paper's claims, on one task's results.

    ``claim`` is numbered by ``order`` among the paper's claims; tests of several tasks may share a
    claim (same order, same text), which reproduces when every one of its tests does.  The test
    compares ``measure`` of condition ``a``'s replications with condition ``b``'s, or with
    ``"demonstrator"``: the demonstrator post-evaluated once per replication of ``a``, each time on
    trials of its own (``led_ros.reproduce.postevaluation.demonstrator_replications``).  Measures:
    a post-evaluation key (``mean``, ``lateralisation``, ``action_difference``) or ``final``, the
    score at the end of training (the held-out selection score of the run's best controller).
    The paper's side is ``a_greater`` (None: the two merely differ, in either direction), at
    ``level``; ``paper_level`` says whether the level is the paper's or ours, where the paper
    tests nothing (Table 1's turns, Figure 6).
    """

    order: int
    claim: str
    label: str
    measure: str
    a: str
    b: str
    a_greater: bool | None
    level: float
    paper_level: bool = True


@dataclass(frozen=True)
class TaskReport:
    """What the reports and figures show of a task.

    ``title``: its section of REPORT.md.  ``fitness_label``: the axis label of its fitness; ``digits``:
    the decimals it is printed with.
    ``cylinders``: (colour, world attribute of its radius) for cylinder 0, 1, ...; the last entry
    repeats for the rest.  ``zoom_on_scene``: trajectory panels zoom on the robot's path and the
    cylinders instead of showing the whole arena.  ``same_trial_for_all``: the typical-trial
    figure shows every robot on the trial where the demonstrator is closest to its mean (the
    paper's Figure 7), else each robot on its own typical trial (Figure 3).
    ``lateralisation``: post-evaluation also measures the turn bias of the paper's Table 1.
    ``reference_d``: the D mode the claims and the study's figures compare with (the paper's
    better mode where it has the task).  ``claims``: the paper's claims this task's results test.
    ``paper_columns``: (heading, {condition or "demonstrator": the paper's value}) columns put
    beside ours.  ``post_protocol``: how the post-evaluation trials are chosen, when not at random.
    ``note``: printed under the task's table.  A replication *fails* when its best robot's
    post-evaluated score is below ``failure_below``, or below ``failure_below_demonstrator`` times the
    demonstrator's post-evaluated score (the report gives each condition's failure rate).
    """

    title: str
    fitness_label: str
    digits: int
    cylinders: tuple[tuple[str, str], ...]
    zoom_on_scene: bool = False
    same_trial_for_all: bool = False
    lateralisation: bool = False
    reference_d: str = "d-offline"
    claims: tuple[ClaimTest, ...] = ()
    paper_columns: tuple[tuple[str, dict[str, str]], ...] = ()
    post_protocol: str | None = None
    note: str = ""
    failure_below: float | None = None
    failure_below_demonstrator: float | None = None

    def failure_threshold(self, demonstrator_score: float) -> float | None:
        """The post-evaluated score below which a replication fails, or None if the task has none."""
        if self.failure_below is not None:
            return self.failure_below
        if self.failure_below_demonstrator is not None:
            return self.failure_below_demonstrator * demonstrator_score
        return None

    def cylinder_styles(self, world: Any, n: int) -> list[tuple[str, float]]:
        """(colour, radius) of each of ``n`` cylinders of ``world``."""
        styles = [self.cylinders[min(k, len(self.cylinders) - 1)] for k in range(n)]
        return [(colour, float(getattr(world, radius))) for colour, radius in styles]


@dataclass(frozen=True)
class TaskDefinition:
    """A task, as every layer sees it.

    ``world``: the world configuration class; ``world()`` is the task's world (a frozen dataclass
    with ``validate()``, ``network_inputs``, ``trials_per_evaluation``, ``trial_steps``, ``dt``,
    ``axle``, ``max_wheel_speed``, ``arena_size``).
    ``make_trials``: ``(world, key, n, first=0) -> Trials``, trial k seeded by SeedSequence(key + [k]).
    ``fast_engine_ref`` and ``pymunk_engine_ref``: references to the engine classes, built by
    ``fast_engine(world, shape, threads)`` and ``pymunk_engine_class()(world)``; the fast engine's
    class also steps robots one control period at a time (``fast_robots``).
    ``post_trials``: the paper's post-evaluation protocol, ``(world, key) -> Trials``, or None for
    random trials.
    ``ros_layout_ref``: a reference to a class whose ``cls(world)`` has the observation's LaserScans
    (``scans``: [(topic, ScanLayout, columns)] in input order), each scan's true ``ranges`` and the
    arena ``markers`` (a ``led_ros.messages.ObservationLayout``).
    ``demonstrator_ref``: a reference to ``(world) -> policy`` for the demonstrator node; the policy
    maps the IR readings to wheel speeds, or, if ``demonstrator_reads_state``, the pose and the
    cylinders' centres.
    ``report``: what reports and figures show of it (``TaskReport``).
    ``in_paper``: one of Pagliuca & Nolfi's (2015) tasks, which ``led-ros reproduce`` and the
    study run by default.  ``campaign_cost``: each condition's relative cost of one paper-budget
    run (measured), which orders a campaign's jobs and its time estimates.
    """

    name: str
    world: Callable[[], Any]
    make_trials: Callable[..., Any]
    fast_engine_ref: str
    pymunk_engine_ref: str
    ros_layout_ref: str
    demonstrator_ref: str
    report: TaskReport
    campaign_cost: dict[str, float]
    in_paper: bool = False
    demonstrator_reads_state: bool = False
    post_trials: Callable[..., Any] | None = None

    def fast_engine(self, world: Any, shape: Any, threads: int = 1) -> Any:
        """The task's fast engine for ``world`` and a network of ``shape``."""
        return load(self.fast_engine_ref)(world, shape, threads=threads)

    def fast_robots(self, world: Any, n: int) -> Any:
        """``n`` robots of the task's fast engine in ``world``, stepped one control period per call
        with their wheel speeds given (a ``led_ros.engines.robots.Robots``)."""
        return load(self.fast_engine_ref).robots(world, n)

    def pymunk_engine_class(self) -> type:
        return load(self.pymunk_engine_ref)

    def ros_layout(self, world: Any) -> Any:
        """How an observation of ``world`` and its arena become messages (a ``messages.ObservationLayout``)."""
        return load(self.ros_layout_ref)(world)

    def demonstrator_policy(self, world: Any) -> Callable[..., tuple[float, float]]:
        return load(self.demonstrator_ref)(world)
