"""The pymunk exploration engine: one Khepera in a pymunk space, stepped like a Gymnasium env.

This is the engine the ROS sim node sits on, so it is a plain stateful object: ``reset`` starts a
trial, ``step`` applies a pair of wheel speeds for one control period.  It runs the world defined
in ``led_ros.worlds.exploration`` with exactly the step semantics of the fast engine's episode
kernel; only the geometry comes from pymunk instead of closed forms:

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

Wheel speeds, sensor noise, motor noise and cell counting use the shared scalar rules of
``led_ros.worlds`` (``ir_contribution``, ``demonstrator_speeds``, ``noise_uniform``,
``cell_index``, ``body_velocity``, ``output_to_speed``), keyed exactly as in the fast engine, so a
noisy trial replays identically in both engines.  Networks run through the numpy reference
``led_ros.core.network.forward``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import pymunk

from led_ros.core.network import NetworkShape, forward
from led_ros.worlds.drive import body_velocity, output_to_speed
from led_ros.worlds.exploration import (
    CYLINDER,
    WALL,
    ExplorationConfig,
    Trials,
    cell_index,
    demonstrator_speeds,
    ir_contribution,
    noise_uniform,
)

__all__ = ["Episode", "NetworkPolicy", "PymunkExplorationEngine", "StepResult"]

# Collision categories: the robot only meets obstacles, and IR queries only see obstacles.
_ROBOT = 0b01
_OBSTACLE = 0b10
_ROBOT_FILTER = pymunk.ShapeFilter(categories=_ROBOT, mask=_OBSTACLE)
_OBSTACLE_FILTER = pymunk.ShapeFilter(categories=_OBSTACLE)
_SENSE_FILTER = pymunk.ShapeFilter(mask=_OBSTACLE)


class StepResult(NamedTuple):
    """What one ``step`` returns, in Gymnasium's order.

    observation: (S,) IR readings at the new pose; fitness: cells visited so far; terminated:
    always False (an exploration trial has no terminal state); truncated: True once the trial has
    run ``trial_steps`` steps; info: ``step`` (steps taken), ``pose`` (3,) x, y, heading,
    ``collided`` (the move was undone) and ``wheel_speeds`` (2,) the speeds applied, m/s, after
    clipping and motor noise.
    """

    observation: np.ndarray
    fitness: int
    terminated: bool
    truncated: bool
    info: dict[str, Any]


class Episode(NamedTuple):
    """A recorded trial of N steps, laid out like one trial of the fast engine's ``Rollout``.

    ir: (N, S) readings the driver saw; speeds: (N, 2) wheel speeds applied, m/s; teaching: (N, 2)
    the demonstrator's speeds at the same state, m/s; poses: (N + 1, 3) before each step and after
    the last; fitness: cells visited; collided: (N,) whether each step's move was undone.
    """

    ir: np.ndarray
    speeds: np.ndarray
    teaching: np.ndarray
    poses: np.ndarray
    fitness: float
    collided: np.ndarray


class NetworkPolicy:
    """A network controller: IR readings in, wheel speeds out, via the numpy reference forward."""

    def __init__(self, shape: NetworkShape, params: np.ndarray) -> None:
        if shape.n_outputs != 2:
            raise ValueError(f"a wheel controller needs 2 outputs, got network {shape}")
        params = np.asarray(params, dtype=float)
        if params.shape != (shape.n_params,):
            raise ValueError(f"params must have shape ({shape.n_params},) for network {shape}, got {params.shape}")
        if not np.all(np.isfinite(params)):
            raise ValueError("params contains non-finite values (NaN or inf)")
        self.shape = shape
        self.params = params

    def wheel_speeds(self, ir: np.ndarray, v_max: float) -> np.ndarray:
        """(2,) left and right wheel speeds, m/s, for readings ir (S,)."""
        out = forward(self.shape, self.params, ir[None, :])[0]
        return np.array([output_to_speed(out[0], v_max), output_to_speed(out[1], v_max)])


class _Arena:
    """One trial's pymunk space: the static walls and cylinders and the kinematic robot."""

    def __init__(self, config: ExplorationConfig, cylinders: np.ndarray, pose: np.ndarray) -> None:
        """cylinders (C, 2) centres, pose (3,) the robot's x, y, heading."""
        self.space = pymunk.Space()
        self.kinds: dict[pymunk.Shape, int] = {}
        size = float(config.arena_size)
        corners = [(0.0, 0.0), (size, 0.0), (size, size), (0.0, size)]
        static = self.space.static_body
        obstacles: list[pymunk.Shape] = []
        for a, b in zip(corners, corners[1:] + corners[:1]):
            obstacles.append(pymunk.Segment(static, a, b, 0.0))
            self.kinds[obstacles[-1]] = WALL
        for cx, cy in np.asarray(cylinders, dtype=float).reshape(-1, 2):
            obstacles.append(pymunk.Circle(static, float(config.cylinder_radius), (float(cx), float(cy))))
            self.kinds[obstacles[-1]] = CYLINDER
        for shape in obstacles:
            shape.filter = _OBSTACLE_FILTER
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.body.position = (float(pose[0]), float(pose[1]))
        self.body.angle = float(pose[2])
        self.robot = pymunk.Circle(self.body, float(config.robot_radius))
        self.robot.filter = _ROBOT_FILTER
        self.robot_radius = float(config.robot_radius)
        self.space.add(self.body, self.robot, *obstacles)

    def pose(self) -> tuple[float, float, float]:
        x, y = self.body.position
        return x, y, self.body.angle

    def nearby(self, reach: float) -> list[tuple[int, float, float, float]]:
        """(kind, body distance m, direction x, y) of the obstacles within ``reach`` of the body.

        The unit direction points from the robot's centre to the obstacle's nearest point.
        """
        x, y = self.body.position
        found = []
        for hit in self.space.point_query((x, y), reach + self.robot_radius, _SENSE_FILTER):
            dx, dy = hit.point.x - x, hit.point.y - y
            gap = math.hypot(dx, dy)
            found.append((self.kinds[hit.shape], hit.distance - self.robot_radius, dx / gap, dy / gap))
        return found

    def move(self, vx: float, vy: float, omega: float, dt: float) -> bool:
        """Integrate one step; undo the translation if it overlaps an obstacle.  True if undone."""
        before = self.body.position
        self.body.velocity = (vx, vy)
        self.body.angular_velocity = omega
        self.space.step(dt)
        if self.space.shape_query(self.robot):
            self.body.position = before
            self.space.reindex_shapes_for_body(self.body)
            return True
        return False


class PymunkExplorationEngine:
    """The exploration world in pymunk, one robot and one trial at a time.

    Gymnasium-style: ``reset(trials, index)`` starts a trial and returns the first observation,
    ``step(wheel_speeds)`` advances one control period.  ``run_episode`` and ``evaluate`` drive whole
    trials with the demonstrator or a network, for parity with ``FastExplorationEngine``.
    """

    def __init__(self, config: ExplorationConfig) -> None:
        config.validate()
        self.config = config
        ir = config.ir
        self._table = ir.strength_table()
        self._table_step = ir.table_step_mm / 1000.0
        self._range = {WALL: ir.range_m(WALL), CYLINDER: ir.range_m(CYLINDER)}
        self._exponent = {WALL: int(ir.wall_exponent), CYLINDER: int(ir.cylinder_exponent)}
        self._reach = max(self._range.values())
        self._offsets = [math.radians(a) for a in config.ir_angles_deg]
        self._demo_left = np.array(config.demonstrator_left_sensors, dtype=np.int64)
        self._demo_right = np.array(config.demonstrator_right_sensors, dtype=np.int64)
        self._arena: _Arena | None = None
        self._cylinders = np.zeros((0, 2))
        self._key = np.uint64(0)
        self._visited: set[int] = set()
        self._steps = 0
        self._observation = np.zeros(config.n_sensors)

    # --- Gymnasium-style interface ---------------------------------------------------------

    def reset(self, trials: Trials, index: int = 0) -> np.ndarray:
        """Start trial ``index`` of ``trials``; return the IR observation (S,) at its start pose."""
        if not 0 <= index < len(trials):
            raise IndexError(f"trial index {index} out of range for {len(trials)} trials")
        self._cylinders = np.array(trials.cylinders[index], dtype=float)
        self._arena = _Arena(self.config, self._cylinders, trials.start[index])
        self._key = np.uint64(trials.noise_key[index])
        x, y, _ = self._arena.pose()
        self._visited = {self._cell(x, y)}
        self._steps = 0
        self._observation = self._sense(self._arena, noisy=True)
        return self._observation.copy()

    def step(self, wheel_speeds: tuple[float, float] | np.ndarray) -> StepResult:
        """Apply (left, right) wheel speeds in m/s, clipped to +-max_wheel_speed, for one period."""
        arena = self._running()
        if self._steps >= self.config.trial_steps:
            raise RuntimeError("the trial is over (truncated); call reset() to start another")
        cfg = self.config
        speeds = np.asarray(wheel_speeds, dtype=float)
        if speeds.shape != (2,):
            raise ValueError(f"wheel_speeds must be (left, right), got shape {speeds.shape}")
        if not np.all(np.isfinite(speeds)):
            raise ValueError(f"wheel_speeds must be finite, got {speeds}")
        v_l, v_r = np.clip(speeds, -cfg.max_wheel_speed, cfg.max_wheel_speed).tolist()
        if cfg.motor_noise > 0.0:
            # Channels after the sensors' in the trial's noise stream, as in the fast engine.
            n = cfg.n_sensors
            v_l += cfg.motor_noise * cfg.max_wheel_speed * noise_uniform(self._key, self._steps, n)
            v_r += cfg.motor_noise * cfg.max_wheel_speed * noise_uniform(self._key, self._steps, n + 1)
        v, omega = body_velocity(v_l, v_r, cfg.axle)
        th = arena.body.angle
        collided = arena.move(v * math.cos(th), v * math.sin(th), omega, cfg.dt)
        x, y, th = arena.pose()
        self._visited.add(self._cell(x, y))
        self._steps += 1
        self._observation = self._sense(arena, noisy=True)
        info = {"step": self._steps, "pose": np.array([x, y, th]), "collided": collided,
                "wheel_speeds": np.array([v_l, v_r])}
        return StepResult(self._observation.copy(), len(self._visited), False,
                          self._steps >= cfg.trial_steps, info)

    @property
    def pose(self) -> np.ndarray:
        """(3,) the robot's x, y (m) and heading (rad, unwrapped)."""
        return np.array(self._running().pose())

    @property
    def observation(self) -> np.ndarray:
        """(S,) the IR readings at the current pose (with the trial's sensor noise)."""
        self._running()
        return self._observation.copy()

    @property
    def steps(self) -> int:
        """Steps taken in the current trial."""
        self._running()
        return self._steps

    @property
    def fitness(self) -> int:
        """Distinct grid cells visited so far, the start cell included."""
        self._running()
        return len(self._visited)

    @property
    def cylinders(self) -> np.ndarray:
        """(C, 2) cylinder centres of the current trial."""
        self._running()
        return self._cylinders.copy()

    def demonstrator_action(self) -> np.ndarray:
        """(2,) the wheel speeds (m/s) the demonstrator would apply at the current observation."""
        self._running()
        cfg = self.config
        left, right = demonstrator_speeds(self._observation, self._demo_left, self._demo_right,
                                          cfg.demonstrator_active_threshold, cfg.max_wheel_speed)
        return np.array([left, right])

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
        return np.array([self._sense(_Arena(self.config, cyl, pose), noisy=False)
                         for pose, cyl in zip(poses, cylinders)]).reshape(-1, self.config.n_sensors)

    def run_episode(self, policy: NetworkPolicy | None, trials: Trials, index: int = 0) -> Episode:
        """Run trial ``index`` to the end and record it; ``policy`` None means the demonstrator drives."""
        n, s = self.config.trial_steps, self.config.n_sensors
        if policy is not None and policy.shape.n_inputs != s:
            raise ValueError(f"exploration needs a {s}-H-2 network, got {policy.shape}")
        ir, speeds, teaching = np.empty((n, s)), np.empty((n, 2)), np.empty((n, 2))
        poses, collided = np.empty((n + 1, 3)), np.zeros(n, dtype=bool)
        obs = self.reset(trials, index)
        poses[0] = self.pose
        for t in range(n):
            ir[t] = obs
            teaching[t] = self.demonstrator_action()
            command = teaching[t] if policy is None else policy.wheel_speeds(obs, self.config.max_wheel_speed)
            obs, _, _, _, info = self.step(command)
            speeds[t], poses[t + 1], collided[t] = info["wheel_speeds"], info["pose"], info["collided"]
        return Episode(ir, speeds, teaching, poses, float(self.fitness), collided)

    def evaluate(self, params: np.ndarray | None, shape: NetworkShape | None, trials: Trials) -> np.ndarray:
        """(T,) fitness of each trial; ``params`` None means the demonstrator drives."""
        if params is not None and shape is None:
            raise ValueError("a network needs its NetworkShape")
        policy = None if params is None else NetworkPolicy(shape, params)
        return np.array([self.run_episode(policy, trials, k).fitness for k in range(len(trials))])

    # --- Internals ---------------------------------------------------------------------------

    def _running(self) -> _Arena:
        if self._arena is None:
            raise RuntimeError("no trial is running; call reset(trials, index) first")
        return self._arena

    def _cell(self, x: float, y: float) -> int:
        return cell_index(x, y, self.config.arena_size, self.config.grid_cells)

    def _sense(self, arena: _Arena, noisy: bool) -> np.ndarray:
        """(S,) readings at the arena's robot pose; noise keyed by (trial, step, sensor) if ``noisy``."""
        _, _, th = arena.pose()
        axes = [(math.cos(th + off), math.sin(th + off)) for off in self._offsets]
        ir = [0.0] * len(axes)
        for kind, gap, dx, dy in arena.nearby(self._reach):
            if gap >= self._range[kind]:
                continue
            for i, (ax, ay) in enumerate(axes):
                ir[i] += ir_contribution(self._table, self._table_step, kind, gap, ax * dx + ay * dy,
                                         self._exponent[kind])
        noise = self.config.sensor_noise if noisy else 0.0
        for i in range(len(ir)):
            if noise > 0.0:
                ir[i] += noise * noise_uniform(self._key, self._steps, i)
            ir[i] = min(max(ir[i], 0.0), 1.0)
        return np.array(ir)
