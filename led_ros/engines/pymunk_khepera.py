"""The pymunk engine of a Khepera in a walled square arena with cylinders, for any such task.

This is the engine the ROS sim node sits on, so it is a plain stateful object: ``reset`` starts a
trial, ``step`` applies a pair of wheel speeds for one control period.  It runs a task's world
(``led_ros.worlds.arena`` and the task's fitness and demonstrator) with exactly the step semantics
of the fast engine's episode kernel (``led_ros.engines.khepera``); only the geometry comes from
pymunk instead of closed forms:

* The arena is a ``pymunk.Space`` per trial: four static segments of radius 0 on the border of
  [0, L]^2, a static circle per cylinder, and the robot as a KINEMATIC circle.  Shape filters put
  the robot and the obstacles in different categories, so no query ever sees the robot's own shape.
* Motion: the body velocity (v cos th, v sin th) and yaw rate omega are set and the space is stepped
  by dt.  pymunk moves a kinematic body by forward Euler, position += velocity * dt and then
  angle += omega * dt, with the same floating-point operations in the same order as the fast
  engine: for the same wheel speeds the poses agree bit for bit.  What remains is ~1e-16 rounding
  in the IR sums (pymunk lists obstacles in its own order) and in the numpy network; the parity
  tests hold poses to 1e-9 m and measure ~1e-14.
* Collisions: after the step a ``shape_query`` of the robot's circle lists the walls and cylinders
  it overlaps; if there is any, the position is restored (the heading is kept) and the body is
  reindexed.  pymunk reports a circle-circle or circle-segment contact only when the squared
  distance to the cylinder centre or nearest wall point is strictly below the squared radius sum,
  so touching is not a collision, as in the fast engine's strict ``<`` rule.  For cylinders the
  comparison is the fast engine's own, bit for bit; for walls (x^2 < r^2 against x < r) it is
  equivalent, except that the fast engine's bound L - r is rounded, so the two may disagree within
  an ulp (~1e-16 m) of the right and top walls.  Every reported contact counts, whatever its
  rounded depth: a contact whose depth rounds to 0 is still a strict overlap.
* IR: a ``point_query`` at the robot's centre returns, for each obstacle within range, its nearest
  surface point and the distance to it.  That is all the sensor model needs: the authors sampled
  the real robot's response as a function of the distance to an object and of the object's bearing
  relative to the sensor's axis, and ``ir_contribution`` turns (body distance, cos of bearing) into
  an activation.  Body distance is the query distance minus the robot radius; the bearing is that
  of the nearest point seen from the centre.  A ray cast per sensor would measure something else.

The arena, the IR ring, the wheel command, ``NetworkPolicy``, ``StepResult`` and the reset/step
shell are ``led_ros.engines.pymunk_common``'s, shared with the positioning engine.  A task
subclasses ``PymunkKheperaEngine`` with its fitness (``_fitness_reset``, ``_fitness_update``,
``fitness``) and its demonstrator (``_demonstrate``), calling the same compiled rules as its fast
engine's hooks.

Wheel speeds, sensor noise and motor noise use the shared scalar rules of ``led_ros.worlds``
(``ir_contribution``, ``noise_uniform``, ``body_velocity``, ``output_to_speed``), keyed exactly as
in the fast engine, so a noisy trial replays identically in both engines.  Networks run through the
reference network's one-pattern form, ``led_ros.core.network.SinglePattern``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from led_ros.core.network import NetworkShape
from led_ros.engines.pymunk_common import (
    Arena,
    IRRing,
    NetworkPolicy,
    PymunkEngine,
    StepResult,
    make_policy,
)
from led_ros.worlds.arena import KheperaArenaConfig, Trials

__all__ = ["Episode", "PymunkKheperaEngine"]

# Every cylinder's collision category: nothing needs to tell them apart.
_CYLINDER_CATEGORY = 0b100


class Episode(NamedTuple):
    """A recorded trial of N steps, laid out like one trial of the fast engine's ``Rollout``.

    ir: (N, S) readings the driver saw; speeds: (N, 2) wheel speeds applied, m/s; teaching: (N, 2)
    the demonstrator's speeds at the same state, m/s; poses: (N + 1, 3) before each step and after
    the last; fitness: the trial's; collided: (N,) whether each step's move was undone.
    """

    ir: np.ndarray
    speeds: np.ndarray
    teaching: np.ndarray
    poses: np.ndarray
    fitness: float
    collided: np.ndarray


class PymunkKheperaEngine(PymunkEngine):
    """A Khepera arena task's world in pymunk, one robot and one trial at a time.

    Gymnasium-style: ``reset(trials, index)`` starts a trial and returns the first observation (the
    S IR readings), ``step(wheel_speeds)`` advances one control period.  ``run_episode`` and
    ``evaluate`` drive whole trials with the demonstrator or a network, for parity with the task's
    fast engine.  ``task_name`` names the task in errors.
    """

    task_name: str

    def __init__(self, config: KheperaArenaConfig) -> None:
        config.validate()
        super().__init__(config.n_sensors)
        self.config = config
        self._ir = IRRing(config.ir, [math.radians(a) for a in config.ir_angles_deg])
        self._cylinders = np.zeros((0, 2))

    # --- What the task supplies --------------------------------------------------------------

    def _fitness_reset(self, x: float, y: float) -> None:
        """Start the trial's fitness at the start position."""
        raise NotImplementedError

    def _fitness_update(self, ir: np.ndarray, v_l: float, v_r: float, x: float, y: float) -> None:
        """Add a step: the readings the robot acted on, the speeds applied (m/s), the new position."""
        raise NotImplementedError

    @property
    def fitness(self) -> float:
        """The trial's fitness so far."""
        raise NotImplementedError

    def _demonstrate(self, ir: np.ndarray) -> tuple[float, float]:
        """The demonstrator's (left, right) wheel speeds (m/s) at IR readings ``ir``."""
        raise NotImplementedError

    # --- Gymnasium-style interface ---------------------------------------------------------

    def reset(self, trials: Trials, index: int = 0) -> np.ndarray:
        """Start trial ``index`` of ``trials``; return the IR observation (S,) at its start pose."""
        arena = self._begin(trials, index)
        x, y, _ = arena.pose()
        self._fitness_reset(x, y)
        self._observation = self._sense(arena, noisy=True)
        return self._observation.copy()

    def step(self, wheel_speeds: tuple[float, float] | np.ndarray) -> StepResult:
        """Apply (left, right) wheel speeds in m/s, clipped to +-max_wheel_speed, for one period.

        Returns observation: (S,) IR readings at the new pose; fitness: the trial's so far;
        terminated: always False (a Khepera arena trial has no terminal state); truncated:
        True once the trial has run ``trial_steps`` steps; info: ``step`` (steps taken), ``pose``
        (3,) x, y, heading, ``collided`` (the move was undone) and ``wheel_speeds`` (2,) the speeds
        applied, m/s, after clipping and motor noise.
        """
        arena = self._running()
        if self._steps >= self.config.trial_steps:
            raise RuntimeError("the trial is over (truncated); call reset() to start another")
        # Motor noise on the channels after the sensors' in the trial's noise stream, as in the fast engine.
        v_l, v_r, hits = self._drive(arena, wheel_speeds, self.config.n_sensors)
        x, y, th = arena.pose()
        self._fitness_update(self._observation, v_l, v_r, x, y)
        self._steps += 1
        self._observation = self._sense(arena, noisy=True)
        info = {"step": self._steps, "pose": np.array([x, y, th]), "collided": bool(hits),
                "wheel_speeds": np.array([v_l, v_r])}
        return StepResult(self._observation.copy(), self.fitness, False, self._steps >= self.config.trial_steps, info)

    @property
    def cylinders(self) -> np.ndarray:
        """(C, 2) cylinder centres of the current trial."""
        self._running()
        return self._cylinders.copy()

    def demonstrator_action(self) -> np.ndarray:
        """(2,) the wheel speeds (m/s) the demonstrator would apply at the current observation."""
        self._running()
        return np.array(self._demonstrate(self._observation))

    # --- Whole trials and parity helpers ---------------------------------------------------

    def ir_readings(self, poses: np.ndarray, cylinders: np.ndarray) -> np.ndarray:
        """Noise-free IR readings (N, S) of robots at poses (N, 3) among cylinders (N, C, 2).

        The placements should be valid (the robot overlapping nothing): with the centre inside a
        cylinder the nearest surface point lies behind it and the bearing is meaningless.
        """
        poses = np.asarray(poses, dtype=float)
        cylinders = np.asarray(cylinders, dtype=float)
        if poses.ndim != 2 or poses.shape[1] != 3 or cylinders.ndim != 3 or cylinders.shape[0] != poses.shape[0]:
            raise ValueError(f"need poses (N, 3) and cylinders (N, C, 2), got {poses.shape} and {cylinders.shape}")
        return np.array([self._sense(self._arena_for(cyl, pose), noisy=False)
                         for pose, cyl in zip(poses, cylinders)]).reshape(-1, self.config.n_sensors)

    def run_episode(self, policy: NetworkPolicy | None, trials: Trials, index: int = 0) -> Episode:
        """Run trial ``index`` to the end and record it; ``policy`` None means the demonstrator drives."""
        r = self._record(policy, trials, index, self.config.n_sensors, self.task_name)
        return Episode(r.ir, r.speeds, r.teaching, r.poses, float(self.fitness), r.collided)

    def evaluate(self, params: np.ndarray | None, shape: NetworkShape | None, trials: Trials) -> np.ndarray:
        """(T,) fitness of each trial; ``params`` None means the demonstrator drives."""
        policy = make_policy(params, shape)
        return np.array([self.run_episode(policy, trials, k).fitness for k in range(len(trials))])

    # --- Internals ---------------------------------------------------------------------------

    def _arena_for(self, cylinders: np.ndarray, pose: np.ndarray) -> Arena:
        """An arena with cylinders (C, 2) centres and the robot at pose (3,)."""
        cfg = self.config
        circles = [(centre, cfg.cylinder_radius, _CYLINDER_CATEGORY)
                   for centre in np.asarray(cylinders, dtype=float).reshape(-1, 2)]
        return Arena(cfg.arena_size, circles, pose, cfg.robot_radius)

    def _sense(self, arena: Arena, noisy: bool) -> np.ndarray:
        """(S,) readings at the arena's robot pose; noise keyed by (trial, step, sensor) if ``noisy``."""
        return self._ir.read(arena, self.config.sensor_noise if noisy else 0.0, self._key, self._steps)
