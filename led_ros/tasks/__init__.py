"""The registry of tasks, and the task instance that the learning conditions run on.

Each task is a folder, ``led_ros/tasks/<name>/``, whose ``TASK`` is its ``TaskDefinition``
(``led_ros.tasks.definition``); ``REGISTRY`` lists them, one line each.  ``get_task(name)``
imports a task's folder on first use.

``make_task(config)`` is what a training runs on: the task's world, the network shape it needs,
its trials and its fast engine, as a ``Task``.
"""

from __future__ import annotations

import contextlib
import contextvars
import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from led_ros.core.network import NetworkShape
from led_ros.tasks.definition import TaskDefinition

__all__ = ["DEFAULT_TASK", "REGISTRY", "TASK_NAMES", "Task", "TaskDefinition", "get_task", "make_task", "paper_tasks",
           "tasks_wrapped"]

# name: the package whose TASK defines it.  A new task is a folder and one line here.
REGISTRY: dict[str, str] = {
    "exploration": "led_ros.tasks.exploration",
    "positioning": "led_ros.tasks.positioning",
    "avoidance": "led_ros.tasks.avoidance",
}
TASK_NAMES = tuple(REGISTRY)
DEFAULT_TASK = "exploration"  # what a command or node runs when not told


def get_task(name: str) -> TaskDefinition:
    """The definition of the task ``name``; KeyError naming the tasks for an unknown one."""
    if name not in REGISTRY:
        raise KeyError(f"unknown task {name!r}; valid tasks: {', '.join(TASK_NAMES)}")
    return importlib.import_module(REGISTRY[name]).TASK


def paper_tasks() -> tuple[str, ...]:
    """The tasks of Pagliuca & Nolfi (2015), in registry order: what ``reproduce`` runs by default."""
    return tuple(name for name in TASK_NAMES if get_task(name).in_paper)


@dataclass(frozen=True)
class Task:
    """A task set up for one run: its world, network shape and fast engine."""

    name: str
    world: Any  # the task's world configuration
    shape: NetworkShape
    engine: Any  # the task's fast engine
    spec: TaskDefinition

    @property
    def trials_per_evaluation(self) -> int:
        return self.world.trials_per_evaluation

    def trials(self, key: int | Sequence[int], n: int) -> Any:
        """The first ``n`` trials of the set ``key`` (see the world's seeding contract)."""
        return self.spec.make_trials(self.world, key, n)


# The hook of ``tasks_wrapped``: a function every Task that make_task builds goes through.
_TASK_WRAPPER: contextvars.ContextVar[Callable[[Task], Task] | None] = contextvars.ContextVar(
    "led_ros_task_wrapper", default=None)


@contextlib.contextmanager
def tasks_wrapped(wrap: Callable[[Task], Task]):
    """Within the block, in this thread only, ``make_task`` returns ``wrap(task)``.

    This is how the learner node's ``backend:=graph`` puts its graph engine under ``train``, which
    builds its task itself (``led_ros.nodes.graph_episodes.graph_task``).
    """
    token = _TASK_WRAPPER.set(wrap)
    try:
        yield
    finally:
        _TASK_WRAPPER.reset(token)


def make_task(config: Any) -> Task:
    """The task a run configuration (``led_ros.config.RunConfig``) names, with its fast engine
    (see ``tasks_wrapped``)."""
    spec = get_task(config.task)
    shape = NetworkShape(config.world.network_inputs, config.hidden, 2)
    engine = spec.fast_engine(config.world, shape, threads=config.threads)
    task = Task(config.task, config.world, shape, engine, spec)
    wrap = _TASK_WRAPPER.get()
    return task if wrap is None else wrap(task)
