"""The task interface that the learning conditions run on, and the registry of tasks.

A ``Task`` bundles a world configuration, the network shape it needs, its seeded trial generator and
its fast engine.  Conditions only talk to this interface, so a new task is a new world module, a
new engine and one entry in ``make_task``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from led_ros.config import RunConfig
from led_ros.core.network import NetworkShape
from led_ros.engines.fast_exploration import FastExplorationEngine
from led_ros.worlds.exploration import ExplorationConfig, Trials, make_trials

__all__ = ["Task", "make_task"]


@dataclass(frozen=True)
class Task:
    name: str
    world: ExplorationConfig
    shape: NetworkShape
    engine: FastExplorationEngine

    @property
    def trials_per_evaluation(self) -> int:
        return self.world.trials_per_evaluation

    def trials(self, key: int | Sequence[int], n: int) -> Trials:
        """The first ``n`` trials of the set ``key`` (see the world's seeding contract)."""
        return make_trials(self.world, key, n)


def make_task(config: RunConfig) -> Task:
    """The task a run configuration names, with its fast engine."""
    shape = NetworkShape(config.world.network_inputs, config.hidden, 2)
    engine = FastExplorationEngine(config.world, shape, threads=config.threads)
    return Task(config.task, config.world, shape, engine)
