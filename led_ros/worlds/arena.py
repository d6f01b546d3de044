"""A Khepera in a walled square arena with round cylinders: what every such task shares.

``KheperaArenaConfig`` holds the numbers of the arena, the robot, its IR ring and the noise; a task
subclasses it with its fitness and demonstrator (``led_ros.tasks.exploration``, ``...avoidance``).
``make_trials`` draws a task's trials: cylinders and a start pose, seeded trial by trial.  The
defaults are the paper's exploration world (Pagliuca & Nolfi 2015, section 2; docs/choices.md).

Frame and units (REP-103): metres, radians, seconds; x right, y up, heading counter-clockwise from
+x.  The arena is the square [0, arena_size]^2.  Sensor index 0 is the leftmost (+60 deg).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from led_ros.errors import shown
from led_ros.worlds.ir import IRModel

__all__ = ["KheperaArenaConfig", "Trials", "make_trials"]

# Rejection sampling gives up after this many draws per object: the world is too crowded.
_MAX_PLACEMENT_DRAWS = 10_000


@dataclass(frozen=True)
class KheperaArenaConfig:
    """The arena, robot, IR ring and noise of a Khepera task (docs/choices.md)."""

    arena_size: float = 1.0  # m, square, walled
    n_cylinders: int = 5
    cylinder_radius: float = 0.0125  # 2.5 cm diameter
    robot_radius: float = 0.0275  # Khepera body 55 mm
    axle: float = 0.053  # wheel separation, m
    max_wheel_speed: float = 0.104  # m/s (10.4 cm/s)
    dt: float = 0.05  # s per step
    trial_steps: int = 1500  # 75 s
    trials_per_evaluation: int = 25
    ir_angles_deg: tuple[float, ...] = (60.0, 36.0, 12.0, -12.0, -36.0, -60.0)
    ir: IRModel = field(default_factory=IRModel)
    # Noise is off by default: the paper reports none.  Sensor noise adds U(-a, a) to every IR
    # reading (then clipped to [0, 1]); motor noise adds U(-a, a) * max_wheel_speed to each wheel.
    sensor_noise: float = 0.0
    motor_noise: float = 0.0

    @property
    def n_sensors(self) -> int:
        return len(self.ir_angles_deg)

    @property
    def network_inputs(self) -> int:
        return self.n_sensors

    @property
    def episode_seconds(self) -> float:
        return self.trial_steps * self.dt

    def validate(self) -> None:
        """Raise ValueError naming the first value that cannot describe a world."""
        positive = ("arena_size", "cylinder_radius", "robot_radius", "axle", "max_wheel_speed", "dt")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {shown(getattr(self, name))}")
        for name in ("trial_steps", "trials_per_evaluation"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {shown(getattr(self, name))}")
        if self.n_cylinders < 0:
            raise ValueError(f"n_cylinders must be >= 0, got {shown(self.n_cylinders)}")
        for name in ("sensor_noise", "motor_noise"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {shown(getattr(self, name))}")
        if 2 * max(self.robot_radius, self.cylinder_radius) >= self.arena_size:
            raise ValueError("the arena is too small for the robot and cylinders")

    def check_sensor_indices(self, *names: str) -> None:
        """ValueError unless every index in the fields ``names`` is one of the IR sensors."""
        for name in names:
            if any(not 0 <= i < self.n_sensors for i in getattr(self, name)):
                raise ValueError(f"{name} must index the {self.n_sensors} IR sensors")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Trials:
    """A set of trials, the initial conditions any engine replays exactly.

    cylinders: (T, C, 2) centres in m.  start: (T, 3) robot x, y, heading.  noise_key: (T,) uint64,
    the key of the trial's sensor/motor noise stream (see ``noise_uniform``).  seeds: (T, 2) the
    (set seed, index) pair that generated each trial.
    """

    cylinders: np.ndarray
    start: np.ndarray
    noise_key: np.ndarray
    seeds: np.ndarray

    def __len__(self) -> int:
        return self.start.shape[0]

    def subset(self, index: slice | np.ndarray) -> Trials:
        return Trials(self.cylinders[index], self.start[index], self.noise_key[index], self.seeds[index])


def make_trials(config: KheperaArenaConfig, seed: int | Sequence[int], n: int, first: int = 0) -> Trials:
    """Trials ``first .. first + n - 1`` of the set named by ``seed`` (an int or a tuple of ints).

    Seeding contract: trial k of set (s1, .., sm) is drawn from
    ``default_rng(SeedSequence([s1, .., sm, k]))`` alone, so any trial can be regenerated on its own
    and sets of different sizes share their prefixes.  ``led-ros evaluate --seed S`` uses the set (S,);
    training uses sets keyed by (run seed, purpose, iteration), which never collide with those.
    Cylinders are uniform in the arena, not touching the walls or each other; the robot is uniform
    where it overlaps nothing, with a uniform heading in [-pi, pi).
    """
    if n < 1:
        raise ValueError(f"number of trials must be >= 1, got {n}")
    key = [int(cast(int, seed))] if np.isscalar(seed) else [int(v) for v in cast(Sequence[int], seed)]
    size, rc, rr = config.arena_size, config.cylinder_radius, config.robot_radius
    cylinders = np.zeros((n, config.n_cylinders, 2))
    start = np.zeros((n, 3))
    keys = np.zeros(n, dtype=np.uint64)
    for row, k in enumerate(range(first, first + n)):
        rng = np.random.default_rng(np.random.SeedSequence(key + [k]))
        # Python floats and math.hypot: the same comparisons as numpy's in a fraction of the time
        # (a 2-element array per distance was half of a training iteration's set-up).
        placed: list[tuple[float, float]] = []
        for _ in range(_MAX_PLACEMENT_DRAWS):
            if len(placed) == config.n_cylinders:
                break
            cx, cy = rng.uniform(rc, size - rc, 2).tolist()
            if all(math.hypot(cx - qx, cy - qy) >= 2 * rc for qx, qy in placed):
                placed.append((cx, cy))
        for _ in range(_MAX_PLACEMENT_DRAWS):
            p = rng.uniform(rr, size - rr, 2).tolist()
            if len(placed) == config.n_cylinders and all(math.hypot(p[0] - qx, p[1] - qy) >= rr + rc
                                                         for qx, qy in placed):
                break
        else:
            raise ValueError(f"cannot place {config.n_cylinders} cylinders and the robot in a "
                             f"{size} m arena (trial {k} of set {key})")
        start[row] = (p[0], p[1], rng.uniform(-math.pi, math.pi))
        if placed:
            cylinders[row] = np.array(placed)
        keys[row] = rng.integers(0, 2**63, dtype=np.uint64)
    seeds = np.array([key + [k] for k in range(first, first + n)], dtype=np.int64)
    return Trials(cylinders, start, keys, seeds)
