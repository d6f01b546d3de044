"""Robots of a fast engine stepped one control period at a time, their wheel speeds given from outside.

The fast engines run whole episodes inside one compiled call, the network included.  A step API
(the Gymnasium environments, ``led_ros.gym``) needs the same episode cut at every control period:
each engine compiles ``step_robots``, a kernel built from its episode kernel's own pieces (sensing,
the move, the fitness hooks, the demonstrator), and ``Robots`` holds the state that the episode
kernel keeps in local variables between steps.  One call steps every robot, so n robots cost one
call into compiled code, not n.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Robots"]


class Robots:
    """``n`` robots of a task's fast engine, each on a trial of its own.

    ``kernel`` is the engine's compiled ``step_robots(world, params, starting, speeds, cylinders,
    start, keys, pose, steps, fitness_state, inputs, fitness, demonstrator, touched)``;
    ``fitness_state`` (n, L) is the task's per-robot fitness state.  After every call, row j of
    ``inputs`` is robot j's network inputs, of ``demonstrator`` the demonstrator's wheel speeds
    (m/s) at its state, ``fitness[j]`` its trial's fitness so far, ``steps[j]`` the steps it ran
    and ``touched[j]`` whether it ended its trial by touching (positioning's red).
    """

    def __init__(self, kernel: Any, world: Any, params: Any, n: int, n_inputs: int, n_cylinders: int,
                 fitness_state: np.ndarray) -> None:
        if n < 1:
            raise ValueError(f"the number of robots must be >= 1, got {n}")
        self._kernel, self._world, self._params = kernel, world, params
        self.n = n
        self.trial_steps = int(world.steps)
        self.cylinders = np.zeros((n, n_cylinders, 2))
        self.start = np.zeros((n, 3))
        self.keys = np.zeros(n, dtype=np.uint64)
        self.pose = np.zeros((n, 3))
        self.steps = np.zeros(n, dtype=np.int64)
        self.fitness_state = fitness_state
        self.inputs = np.zeros((n, n_inputs))
        self.fitness = np.zeros(n)
        self.demonstrator = np.zeros((n, 2))
        self.touched = np.zeros(n, dtype=np.bool_)

    @property
    def done(self) -> np.ndarray:
        """(n,) whether each robot's trial is over: it touched, or ran its ``trial_steps``."""
        return self.touched | (self.steps >= self.trial_steps)

    def place(self, robots: np.ndarray, trials: Any) -> None:
        """Give robot ``robots[i]`` trial i of ``trials``; it begins it at the next ``advance``."""
        self.cylinders[robots] = trials.cylinders
        self.start[robots] = trials.start
        self.keys[robots] = trials.noise_key

    def advance(self, speeds: np.ndarray, starting: np.ndarray) -> None:
        """One control period: robots where ``starting`` (n,) begin their placed trial, the others
        move at ``speeds`` (n, 2), m/s (a robot whose trial is over must not move)."""
        self._kernel(self._world, self._params, starting, speeds, self.cylinders, self.start, self.keys, self.pose,
                     self.steps, self.fitness_state, self.inputs, self.fitness, self.demonstrator, self.touched)
