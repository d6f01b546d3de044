"""Gymnasium environments for every task of the registry, on the fast engine (docs/gym.md).

Importing this module registers ``led_ros/<Task>-v0`` for each task of ``led_ros.tasks.REGISTRY``
(``led_ros/Exploration-v0``, ...), with ``TaskEnv`` as its entry point and ``TaskVectorEnv`` as
its vector entry point.  Gymnasium 1.x loads no plugins, so ``gymnasium.make`` needs this module
imported, or names it: ``gymnasium.make("led_ros.gym:led_ros/Exploration-v0")``.

* Observation: the network's inputs (msg_docs/README.md), float64 in [0, 1].  Action: the left
  and right wheel speeds in m/s, clipped to the task's +-max_wheel_speed.
* Reward: the step's increment of the trial's fitness, so that an episode's return is the
  fitness ``evaluate`` gives that trial.  Each reward is the fitness so far minus the return so
  far, so the running sum lands on the fitness after every step (docs/gym.md says when the
  last bit can differ).
* ``terminated``: the trial ended before its time (positioning: the robot touched red);
  ``truncated``: its ``trial_steps`` ran out.
* Seeding follows the trial contract of ``make_trials``: ``reset(seed=s, options={"trial": k})``
  runs trial k of the set (s,), the trial ``led-ros evaluate --seed s`` scores k-th; a ``reset()``
  without a seed runs the set's next trial.
* ``info["demonstrator_action"]``: the demonstrator's wheel speeds at the current state, which
  ``demonstrator_action()`` also gives; ``info["fitness"]``, the fitness so far; ``info["trial"]``.

Behind both environments is the task's ``Robots`` (``led_ros.engines.robots``), the fast
engine's own episode cut into control periods.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from led_ros.tasks import DEFAULT_TASK, REGISTRY, get_task

__all__ = ["ENV_IDS", "TaskEnv", "TaskVectorEnv", "register_envs"]

# One environment id per task of the registry: led_ros/Exploration-v0, ...
ENV_IDS: dict[str, str] = {name: f"led_ros/{name.capitalize()}-v0" for name in REGISTRY}


class _Episodes:
    """What both environments keep: the task's robots, which trial comes next, and the returns."""

    def __init__(self, task: str, world: Any, n: int) -> None:
        self.spec = get_task(task)
        self.world = self.spec.world() if world is None else world
        self.robots = self.spec.fast_robots(self.world, n)
        self.vmax = vmax = float(self.world.max_wheel_speed)
        self.observation_space = spaces.Box(0.0, 1.0, (self.world.network_inputs,), np.float64)
        self.action_space = spaces.Box(-vmax, vmax, (2,), np.float64)
        self.trial_set: int | None = None
        self.next_trial = 0
        self.trials = np.zeros(n, dtype=np.int64)
        self.returns = np.zeros(n)

    def choose(self, seed: int | None, options: dict[str, Any] | None, rng: np.random.Generator) -> None:
        """Take the trial set and first trial that reset's ``seed`` and ``options`` name."""
        options = dict(options or {})
        trial = options.pop("trial", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; the one option is 'trial'")
        if trial is not None and (isinstance(trial, bool) or not isinstance(trial, (int, np.integer)) or trial < 0):
            raise ValueError(f"options['trial'] must be an int >= 0, got {trial!r}")
        if seed is not None:
            self.trial_set, self.next_trial = int(seed), 0
        elif self.trial_set is None:  # never seeded: a set of the environment's own generator
            self.trial_set = int(rng.integers(2**32))
        if trial is not None:
            self.next_trial = int(trial)

    def place(self, robots: np.ndarray) -> None:
        """Give the robots ``robots`` (indices) the set's next trials, in order; they begin them at the
        next ``advance``."""
        assert self.trial_set is not None
        trials = self.spec.make_trials(self.world, self.trial_set, len(robots), self.next_trial)
        self.robots.place(robots, trials)
        self.trials[robots] = np.arange(self.next_trial, self.next_trial + len(robots))
        self.next_trial += len(robots)

    def advance(self, actions: Any, starting: np.ndarray) -> np.ndarray:
        """Step the robots (``Robots.advance``) at ``actions`` clipped to the action space; the rewards."""
        speeds = np.asarray(actions, dtype=np.float64).reshape(self.robots.n, 2)
        if not np.all(np.isfinite(speeds)):
            raise ValueError(f"actions must be finite wheel speeds (m/s), got {speeds.tolist()}")
        self.robots.advance(np.clip(speeds, -self.vmax, self.vmax), starting)
        # Aimed at the fitness itself, not its increment: summed increments drift by the last bits.
        rewards = np.where(starting, 0.0, self.robots.fitness - self.returns)
        self.returns = np.where(starting, 0.0, self.returns + rewards)
        return rewards

    def ended(self) -> tuple[np.ndarray, np.ndarray]:
        """(terminated, truncated), each (n,)."""
        touched = self.robots.touched.copy()
        return touched, ~touched & (self.robots.steps >= self.robots.trial_steps)

    def info(self) -> dict[str, Any]:
        return {"demonstrator_action": self.robots.demonstrator.copy(), "fitness": self.robots.fitness.copy(),
                "trial": self.trials.copy()}


class TaskEnv(gym.Env):
    """One robot of a led_ros task (the module docstring says what it observes, does and earns).

    ``task`` names a task of the registry; ``world`` is its world configuration (default: the
    task's own, ``TaskDefinition.world()``).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, task: str = DEFAULT_TASK, world: Any = None) -> None:
        self._episodes = _Episodes(task, world, 1)
        self.task = task
        self.world = self._episodes.world
        self.observation_space = self._episodes.observation_space
        self.action_space = self._episodes.action_space

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        episodes = self._episodes
        episodes.choose(seed, options, self.np_random)
        episodes.place(np.zeros(1, dtype=np.int64))
        episodes.advance(np.zeros(2), np.ones(1, dtype=np.bool_))
        return episodes.robots.inputs[0].copy(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        episodes = self._episodes
        if episodes.trial_set is None or episodes.robots.done[0]:
            raise RuntimeError("no episode is running: call reset() before step()")
        reward = episodes.advance(action, np.zeros(1, dtype=np.bool_))
        terminated, truncated = episodes.ended()
        return (episodes.robots.inputs[0].copy(), float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                self._info())

    def demonstrator_action(self) -> np.ndarray:
        """The demonstrator's (left, right) wheel speeds, m/s, at the current state: the expert policy."""
        return self._episodes.robots.demonstrator[0].copy()

    def _info(self) -> dict[str, Any]:
        return {key: value[0] for key, value in self._episodes.info().items()}


class TaskVectorEnv(VectorEnv):
    """``num_envs`` robots of a led_ros task stepped together, one compiled call per step.

    Robot i runs trial k + i of the set that ``reset(seed=s, options={"trial": k})`` names; a robot
    whose trial ended is reset by its next step (Gymnasium's next-step autoreset: that step's action
    is ignored, its reward is 0 and its observation the new trial's first), on the set's next trial.
    ``info`` holds ``TaskEnv``'s keys as arrays over the robots.
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, task: str = DEFAULT_TASK, world: Any = None) -> None:
        self._episodes = _Episodes(task, world, num_envs)
        self.num_envs = num_envs
        self.task = task
        self.world = self._episodes.world
        self.single_observation_space = self._episodes.observation_space
        self.single_action_space = self._episodes.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        episodes = self._episodes
        episodes.choose(seed, options, self.np_random)
        everyone = np.ones(self.num_envs, dtype=np.bool_)
        episodes.place(np.arange(self.num_envs))
        episodes.advance(np.zeros((self.num_envs, 2)), everyone)
        self._autoreset[:] = False
        return episodes.robots.inputs.copy(), self._info()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        episodes = self._episodes
        starting = self._autoreset
        if starting.any():
            episodes.place(np.flatnonzero(starting))
        rewards = episodes.advance(actions, starting)
        terminated, truncated = episodes.ended()
        self._autoreset = terminated | truncated
        return episodes.robots.inputs.copy(), rewards, terminated, truncated, self._info()

    def demonstrator_actions(self) -> np.ndarray:
        """(num_envs, 2) the demonstrator's wheel speeds, m/s, at each robot's state."""
        return self._episodes.robots.demonstrator.copy()

    def _info(self) -> dict[str, Any]:
        info = self._episodes.info()
        info.update({"_" + key: np.ones(self.num_envs, dtype=np.bool_) for key in list(info)})
        return info


def register_envs() -> None:
    """Register ``ENV_IDS`` with Gymnasium (done on import; registering again changes nothing)."""
    for name, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"{__name__}:TaskEnv", vector_entry_point=f"{__name__}:TaskVectorEnv",
                         kwargs={"task": name})


register_envs()
