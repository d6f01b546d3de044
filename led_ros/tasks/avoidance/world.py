"""The Khepera obstacle-avoidance world (Floreano & Mondada 1994), in the exploration arena.

The arena, the robot, its IR ring, the trials and the noise are the shared Khepera arena's
(``led_ros.worlds.arena``), with the exploration task's numbers.  What makes the task is here:

* **Fitness**, Floreano & Mondada's: per step, V (1 - sqrt(dv)) (1 - i), averaged over the
  trial's steps.  V is the mean wheel speed over the top speed, dv the absolute difference of the
  wheel speeds over twice the top speed (so it lies in [0, 1]), and i the highest IR reading.  A robot
  scores by running fast (V), straight (dv) and away from obstacles (i); a trial's fitness lies in
  [-1, 1].  ``fitness_speed`` reads V as signed (backing away scores below zero) or as the mean of
  the absolute speeds (docs/choices.md).
* **Demonstrator**, a Braitenberg vehicle in the style of the paper's exploration demonstrator:
  both wheels at top speed, each slowed by ``demonstrator_gain`` times the mean reading of the
  sensors on the opposite side, down to full speed backwards at most; when both sides are active
  it turns left, the left wheel slowed by the stronger side.

Both are compiled scalar rules that both engines call, so parity between engines reduces to the
geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from led_ros.errors import shown
from led_ros.worlds.arena import KheperaArenaConfig

__all__ = ["FITNESS_SPEEDS", "AvoidanceConfig", "demonstrator_speeds", "step_fitness"]

FITNESS_SPEEDS = ("signed", "absolute")  # the readings of V


@dataclass(frozen=True)
class AvoidanceConfig(KheperaArenaConfig):
    """Every number of the avoidance world: the exploration arena's, then the task's (docs/choices.md)."""

    # V: the signed mean of the wheel speeds, or the mean of their absolute values.
    fitness_speed: str = "signed"
    # Demonstrator: each side's sensors (left side then right side of the ring), the slowing per
    # unit of mean reading of the opposite side, and the level above which a side is "active".
    demonstrator_left_sensors: tuple[int, ...] = (0, 1, 2)
    demonstrator_right_sensors: tuple[int, ...] = (3, 4, 5)
    demonstrator_gain: float = 1.0
    demonstrator_active_threshold: float = 0.1

    def validate(self) -> None:
        """Raise ValueError naming the first value that cannot describe a world."""
        super().validate()
        if self.fitness_speed not in FITNESS_SPEEDS:
            raise ValueError(f"fitness_speed must be one of {', '.join(FITNESS_SPEEDS)}, "
                             f"got {shown(self.fitness_speed)}")
        for name in ("demonstrator_left_sensors", "demonstrator_right_sensors"):
            if not getattr(self, name):
                raise ValueError(f"{name} must name at least one IR sensor")
        self.check_sensor_indices("demonstrator_left_sensors", "demonstrator_right_sensors")
        if not 0.0 < self.demonstrator_gain <= 2.0:
            raise ValueError(f"demonstrator_gain must be in (0, 2], got {shown(self.demonstrator_gain)}")

    @property
    def signed_speed(self) -> bool:
        return self.fitness_speed == "signed"


@numba.njit(cache=True, inline="always")
def step_fitness(v_l: float, v_r: float, ir_max: float, vmax: float, signed: bool) -> float:
    """Floreano & Mondada's V (1 - sqrt(dv)) (1 - i) of one step: wheel speeds in m/s, i the
    highest IR reading."""
    if signed:
        speed = (v_l + v_r) / (2.0 * vmax)
    else:
        speed = (abs(v_l) + abs(v_r)) / (2.0 * vmax)
    difference = abs(v_l - v_r) / (2.0 * vmax)
    return speed * (1.0 - math.sqrt(difference)) * (1.0 - ir_max)


@numba.njit(cache=True, inline="always")
def demonstrator_speeds(ir: np.ndarray, left: np.ndarray, right: np.ndarray, gain: float, threshold: float,
                        vmax: float) -> tuple[float, float]:
    """The Braitenberg avoider: (left, right) wheel speeds in m/s from IR readings (module docstring)."""
    a_left = 0.0
    for k in range(left.shape[0]):
        a_left += ir[left[k]]
    a_left /= left.shape[0]
    a_right = 0.0
    for k in range(right.shape[0]):
        a_right += ir[right[k]]
    a_right /= right.shape[0]
    if a_left > threshold and a_right > threshold:
        return vmax * max(1.0 - gain * max(a_left, a_right), -1.0), vmax
    return vmax * max(1.0 - gain * a_right, -1.0), vmax * max(1.0 - gain * a_left, -1.0)
