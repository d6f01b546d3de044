"""The task interface that the learning conditions run on, and the registry of tasks.

A ``Task`` bundles a world configuration, the network shape it needs, its seeded trial generator
and its fast engine.  Conditions and tools only talk to this interface, so a new task is a world
module, a fast and a pymunk engine, and one ``TaskSpec`` in ``TASK_SPECS``.
"""

from __future__ import annotations

import contextlib
import contextvars
import importlib
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from led_ros.config import RunConfig
from led_ros.core.network import NetworkShape
from led_ros.engines.fast_exploration import FastExplorationEngine
from led_ros.engines.fast_positioning import FastPositioningEngine
from led_ros.worlds import exploration, positioning

__all__ = ["TASK_SPECS", "Task", "TaskSpec", "make_task", "tasks_wrapped"]


@dataclass(frozen=True)
class TaskSpec:
    """What a task is made of."""

    make_trials: Callable[..., Any]  # (world, key, n) -> trials; trial k from SeedSequence(key + [k])
    fast_engine: type
    pymunk_engine: str  # "module:Class", imported on demand: training never needs pymunk
    # The paper's post-evaluation protocol: (world, key) -> trials, or None for random trials.
    post_trials: Callable[..., Any] | None = None

    def pymunk_engine_class(self) -> type:
        module, name = self.pymunk_engine.split(":")
        return getattr(importlib.import_module(module), name)


TASK_SPECS: dict[str, TaskSpec] = {
    "exploration": TaskSpec(exploration.make_trials, FastExplorationEngine,
                            "led_ros.engines.pymunk_exploration:PymunkExplorationEngine"),
    "positioning": TaskSpec(positioning.make_trials, FastPositioningEngine,
                            "led_ros.engines.pymunk_positioning:PymunkPositioningEngine",
                            post_trials=positioning.make_post_trials),
}


@dataclass(frozen=True)
class Task:
    name: str
    world: Any  # the task's world configuration
    shape: NetworkShape
    engine: Any  # the task's fast engine
    spec: TaskSpec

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


def make_task(config: RunConfig) -> Task:
    """The task a run configuration names, with its fast engine (see ``tasks_wrapped``)."""
    spec = TASK_SPECS[config.task]
    shape = NetworkShape(config.world.network_inputs, config.hidden, 2)
    task = Task(config.task, config.world, shape, spec.fast_engine(config.world, shape, threads=config.threads), spec)
    wrap = _TASK_WRAPPER.get()
    return task if wrap is None else wrap(task)
