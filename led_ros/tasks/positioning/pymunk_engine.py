"""The pymunk positioning engine: one marXbot in a pymunk space, stepped like a Gymnasium env.

The engine the ROS sim node sits on for the "positioning with heading" task.  It runs the world of
``led_ros.tasks.positioning.world`` with exactly the step semantics of the fast engine's episode kernel
(``led_ros.tasks.positioning.fast_engine._episode``); only the geometry comes from pymunk instead of
closed forms.  The design is that of ``led_ros.tasks.exploration.pymunk_engine``, on the same arena, IR
ring, wheel command and reset/step shell (``led_ros.engines.pymunk_common``):

* A ``pymunk.Space`` per trial: four static segments of radius 0 on the border of [0, L]^2, a
  static circle for red and one for blue (each in its own collision category), and the robot as a
  KINEMATIC circle of radius ``robot_radius`` whose filter only meets obstacles, so no query ever
  sees the robot's own shape.
* Motion: the body velocity (v cos th, v sin th) and yaw rate omega are set and the space is stepped
  by dt.  pymunk moves a kinematic body by forward Euler, position += velocity * dt and then
  angle += omega * dt, the same floating-point operations in the same order as the fast engine.
* Collisions, in the fast engine's order: after the step a ``shape_query`` of the robot's circle
  lists what it overlaps.  Anything at all: the position is restored (the turn is kept).  If red is
  among the shapes the move was a *touch* and the trial ends (``terminated``); its fitness is taken
  at that restored pose with the new heading, as the fast engine does.  pymunk reports a
  circle-circle contact only when the squared centre distance is strictly below the squared radius
  sum, the fast engine's own comparison bit for bit, so touching is neither a collision nor a
  touch; for walls the test is equivalent to its ``x < r`` (see ``led_ros.tasks.exploration.pymunk_engine``).
* A trial that never touches red is truncated after ``trial_steps`` steps, fitness at the last
  pose.  Gymnasium semantics: ``terminated`` is True on the step that touched red; ``truncated`` is
  True on step ``trial_steps`` (also when that step touched red, as Gymnasium's ``TimeLimit``
  wrapper reports it), and either ends the trial.
* IR: one ``point_query`` at the robot's centre returns each obstacle within range with its nearest
  surface point and distance: the body distance (query distance minus the robot radius) and the
  bearing of the nearest point are exactly what the shared ``ir_contribution`` rule takes.  24
  sensors, clipped to [0, 1], then the mean of each group of 3 (the world's inputs 0-7).
* Camera: pymunk supplies the cylinders (centre and radius read from the shapes) and decides
  occlusion by ray casts.  Each cylinder in view (centre farther than its radius and, with a
  ``camera_range``, no farther than it) spans the bearings [b - asin(r/D), b + asin(r/D)] relative
  to the heading.  The endpoints of all those intervals cut the circle of bearings into pieces on
  each of which what the camera sees cannot change; a ``segment_query_first`` from the robot's
  centre through the middle of each piece (its filter admits the walls and the cylinders in view)
  returns the first shape along the ray, and the piece's angular length goes to that shape's
  colour (nothing if it is a wall or no shape).  So where the two intervals overlap, the nearer
  cylinder along the ray through the overlap takes it and the farther keeps its interval minus the
  nearer's: the fast engine's exact rule (``camera_view``), reached by geometry queries rather than
  by comparing closed-form ray distances.  Pieces are binned into the 12 sectors by the world's
  ``add_interval`` and each sector is clipped at 1.  The piece lengths are differences of asin/atan2
  endpoints like the fast engine's (the math library's here, ``led_ros.core.vmath``'s there, within
  an ulp of each other), so the values agree to rounding (~1e-15).

Wheel speeds, the demonstrator, sensor and motor noise and the fitness use the shared scalar rules
of ``led_ros.worlds`` (``ir_contribution``, ``add_interval``, ``demonstrator_speeds``,
``noise_uniform``, ``positioning_fitness``, ``body_velocity``, ``output_to_speed``), with the noise
keyed by (trial key, step, channel) exactly as in the fast engine (IR sensor i: channel i, camera
value j: 24 + j, wheels: 48, 49), so a noisy trial replays identically in both engines.  Networks
run through the reference network's one-pattern form, ``led_ros.core.network.SinglePattern``
(``NetworkPolicy``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from led_ros.core.network import NetworkShape
from led_ros.engines.pymunk_common import (
    WALL_CATEGORY,
    Arena,
    IRRing,
    NetworkPolicy,
    PymunkEngine,
    StepResult,
    make_policy,
)
from led_ros.tasks.positioning.world import (
    BLUE,
    CAMERA_NOISE_CHANNEL,
    MOTOR_NOISE_CHANNEL,
    RED,
    PositioningConfig,
    Trials,
    add_interval,
    demonstrator_speeds,
    positioning_fitness,
    target_pose,
    wrap_angle,
)
from led_ros.worlds.noise import noise_uniform

__all__ = ["Episode", "PymunkPositioningEngine"]

# Each cylinder has its own collision category, so that a camera ray can be told which cylinders
# it may see (those in view) with one mask.
_CYLINDER_CATEGORY = {RED: 0b0100, BLUE: 0b1000}
_TWO_PI = 2.0 * math.pi


class Episode(NamedTuple):
    """A recorded trial of its n real steps (n = ``steps``), like one trial of ``Rollout`` cut to n.

    ir: (n, 32) the network inputs the driver saw; speeds: (n, 2) wheel speeds applied, m/s (after
    clipping and motor noise); teaching: (n, 2) the demonstrator's speeds at the same state, m/s;
    poses: (n + 1, 3) before each step and after the last; fitness: the trial's (1 - dP)(1 - dO);
    collided: (n,) whether each step's move was undone (a wall, blue, or the final touch of red);
    steps: n; terminated: it ended by touching red.
    """

    ir: np.ndarray
    speeds: np.ndarray
    teaching: np.ndarray
    poses: np.ndarray
    fitness: float
    collided: np.ndarray
    steps: int
    terminated: bool


class PymunkPositioningEngine(PymunkEngine):
    """The positioning world in pymunk, one robot and one trial at a time.

    Gymnasium-style: ``reset(trials, index)`` starts a trial and returns the first observation (32
    network inputs), ``step(wheel_speeds)`` advances one control period and returns a
    ``StepResult`` whose fitness is (1 - dP)(1 - dO) at the new pose (the trial's fitness once it
    has ended).  ``run_episode``, ``evaluate`` and ``evaluate_with_steps`` drive whole trials with
    the demonstrator or a network, for parity with ``FastPositioningEngine``.
    """

    def __init__(self, config: PositioningConfig) -> None:
        config.validate()
        super().__init__(config.network_inputs)
        self.config = config
        self._ir = IRRing(config.ir, [math.radians(config.ir_first_angle_deg + i * 360.0 / config.n_ir)
                                      for i in range(config.n_ir)])
        self._n_groups = config.n_groups
        self._sector_width = _TWO_PI / config.camera_sectors
        self._sector_shift = 0.5 - math.radians(config.camera_first_sector_centre_deg) / self._sector_width
        self._ray_length = 2.0 * math.sqrt(2.0) * config.arena_size  # beyond every wall
        self._norm_scale = config.position_norm_scale
        self._demonstrator = config.demonstrator_rule
        self._cylinders = np.zeros((2, 2))
        self._start = np.zeros(3)
        self._terminated = False

    # --- Gymnasium-style interface ---------------------------------------------------------

    def reset(self, trials: Trials, index: int = 0) -> np.ndarray:
        """Start trial ``index`` of ``trials``; return the observation (32,) at its start pose."""
        arena = self._begin(trials, index)
        self._start = np.array(trials.start[index], dtype=float)
        self._terminated = False
        self._observation = self._sense(arena, noisy=True)[0]
        return self._observation.copy()

    def step(self, wheel_speeds: tuple[float, float] | np.ndarray) -> StepResult:
        """Apply (left, right) wheel speeds in m/s, clipped to +-max_wheel_speed, for one period.

        Returns observation: the (32,) network inputs at the new pose; fitness: (1 - dP)(1 - dO) at
        the new pose; terminated: the step touched red; truncated: the trial has run
        ``trial_steps`` steps; info: ``step`` (steps taken), ``pose`` (3,), ``collided`` (the move
        was undone: a wall, blue or red), ``touched_red`` and ``wheel_speeds`` (2,) applied, after
        clipping and noise.
        """
        arena = self._running()
        if self._terminated:
            raise RuntimeError("the trial is over (terminated: the robot touched red); call reset() to start another")
        if self._steps >= self.config.trial_steps:
            raise RuntimeError("the trial is over (truncated); call reset() to start another")
        v_l, v_r, hits = self._drive(arena, wheel_speeds, MOTOR_NOISE_CHANNEL)
        collided = bool(hits)
        touched = any(shape is arena.circles[RED] for shape in hits)
        self._steps += 1
        self._terminated = touched
        x, y, th = arena.pose()
        self._observation = self._sense(arena, noisy=True)[0]
        info = {"step": self._steps, "pose": np.array([x, y, th]), "collided": collided,
                "touched_red": touched, "wheel_speeds": np.array([v_l, v_r])}
        return StepResult(self._observation.copy(), self._fitness(x, y, th), touched,
                          self._steps >= self.config.trial_steps, info)

    @property
    def fitness(self) -> float:
        """(1 - dP)(1 - dO) at the current pose: the trial's fitness once it has ended."""
        x, y, th = self._running().pose()
        return self._fitness(x, y, th)

    @property
    def terminated(self) -> bool:
        """Whether the current trial ended by touching red."""
        self._running()
        return self._terminated

    @property
    def done(self) -> bool:
        """Whether the current trial is over (touched red or ran ``trial_steps`` steps)."""
        self._running()
        return self._terminated or self._steps >= self.config.trial_steps

    @property
    def cylinders(self) -> np.ndarray:
        """(2, 2) centres of red (row 0) and blue (row 1) in the current trial."""
        self._running()
        return self._cylinders.copy()

    @property
    def target(self) -> np.ndarray:
        """(3,) the pose to reach: behind red, touching it, facing blue."""
        self._running()
        cfg, (red, blue) = self.config, self._cylinders
        return np.array(target_pose(red[0], red[1], blue[0], blue[1], cfg.robot_radius, cfg.red_radius))

    def demonstrator_action(self) -> np.ndarray:
        """(2,) the wheel speeds (m/s) the demonstrator would apply from the exact current state."""
        x, y, th = self._running().pose()
        red, blue = self._cylinders
        left, right = demonstrator_speeds(x, y, th, red[0], red[1], blue[0], blue[1], self._demonstrator)
        return np.array([left, right])

    # --- Whole trials and parity helpers ---------------------------------------------------

    def ir_readings(self, poses: np.ndarray, cylinders: np.ndarray) -> np.ndarray:
        """Noise-free network inputs (N, 32) of robots at poses (N, 3) with cylinders (N, 2, 2) or (2, 2)."""
        return self.sensor_readings(poses, cylinders)[0]

    def sensor_readings(self, poses: np.ndarray, cylinders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(network inputs (N, 32), the 24 individual IR sensors clipped to [0, 1] (N, 24)), no noise.

        The placements should be valid (the robot overlapping nothing): with the centre inside a
        cylinder the nearest surface point lies behind it and the bearing is meaningless.
        """
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must have shape (N, 3), got {poses.shape}")
        try:
            cylinders = np.broadcast_to(np.asarray(cylinders, dtype=float), (poses.shape[0], 2, 2))
        except ValueError:
            raise ValueError(f"cylinders must have shape (N, 2, 2) or (2, 2), got {np.shape(cylinders)}") from None
        inputs = np.empty((poses.shape[0], self.config.network_inputs))
        raw = np.empty((poses.shape[0], self.config.n_ir))
        for k, (pose, cyl) in enumerate(zip(poses, cylinders)):
            inputs[k], raw[k] = self._sense(self._arena_for(cyl, pose), noisy=False)
        return inputs, raw

    def run_episode(self, policy: NetworkPolicy | None, trials: Trials, index: int = 0) -> Episode:
        """Run trial ``index`` to its end and record it; ``policy`` None means the demonstrator drives."""
        r = self._record(policy, trials, index, self.config.network_inputs, "positioning")
        return Episode(r.ir, r.speeds, r.teaching, r.poses, self.fitness, r.collided, r.steps, r.terminated)

    def evaluate_with_steps(self, params: np.ndarray | None, shape: NetworkShape | None,
                            trials: Trials) -> tuple[np.ndarray, np.ndarray]:
        """(fitness (T,), steps simulated (T,) int64); ``params`` None means the demonstrator drives."""
        policy = make_policy(params, shape)
        episodes = [self.run_episode(policy, trials, k) for k in range(len(trials))]
        return (np.array([e.fitness for e in episodes]),
                np.array([e.steps for e in episodes], dtype=np.int64))

    def evaluate(self, params: np.ndarray | None, shape: NetworkShape | None, trials: Trials) -> np.ndarray:
        """(T,) fitness of each trial; ``params`` None means the demonstrator drives."""
        return self.evaluate_with_steps(params, shape, trials)[0]

    # --- Internals ---------------------------------------------------------------------------

    def _arena_for(self, cylinders: np.ndarray, pose: np.ndarray) -> Arena:
        """An arena with cylinders (2, 2) centres [red, blue] and the robot at pose (3,).

        The arena's circles are in row order, so a circle's index is its colour (RED or BLUE).
        """
        cfg = self.config
        radius = {RED: cfg.red_radius, BLUE: cfg.blue_radius}
        circles = [(centre, radius[colour], _CYLINDER_CATEGORY[colour])
                   for colour, centre in enumerate(np.asarray(cylinders, dtype=float).reshape(2, 2))]
        return Arena(cfg.arena_size, circles, pose, cfg.robot_radius)

    def _fitness(self, x: float, y: float, th: float) -> float:
        cfg, (red, blue) = self.config, self._cylinders
        return float(positioning_fitness(x, y, th, self._start[0], self._start[1], red[0], red[1], blue[0],
                                         blue[1], cfg.robot_radius, cfg.red_radius, self._norm_scale > 0.0,
                                         self._norm_scale or cfg.position_scale))

    def _sense(self, arena: Arena, noisy: bool) -> tuple[np.ndarray, np.ndarray]:
        """(network inputs (32,), clipped sensors (24,)) at the arena's robot pose.

        Noise keyed by (trial, step, channel) if ``noisy`` and the config has sensor noise.
        """
        cfg = self.config
        noise = cfg.sensor_noise if noisy else 0.0
        x, y, th = arena.pose()
        raw = self._ir.read(arena, noise, self._key, self._steps)
        inputs = np.empty(cfg.network_inputs)
        inputs[:self._n_groups] = raw.reshape(self._n_groups, cfg.ir_group_size).sum(axis=1) / cfg.ir_group_size
        self._camera(arena, x, y, th, inputs, self._n_groups)
        if noise > 0.0:
            for j in range(2 * cfg.camera_sectors):
                v = inputs[self._n_groups + j] + noise * noise_uniform(self._key, self._steps, CAMERA_NOISE_CHANNEL + j)
                inputs[self._n_groups + j] = min(max(v, 0.0), 1.0)
        return inputs, raw

    def _camera(self, arena: Arena, x: float, y: float, th: float, out: np.ndarray, first: int) -> None:
        """Write the red then blue sector values into out[first:first + 2 * sectors] (module docstring)."""
        cfg = self.config
        n = cfg.camera_sectors
        out[first:first + 2 * n] = 0.0
        c, s = math.cos(th), math.sin(th)
        cuts: list[float] = []  # interval endpoints, relative bearings wrapped to [-pi, pi)
        mask = WALL_CATEGORY
        for shape in arena.circles:
            assert shape.body is not None  # every circle is attached to the arena's static body
            cx, cy = shape.body.local_to_world(shape.offset)
            r = shape.radius
            ex, ey = cx - x, cy - y
            d = math.sqrt(ex * ex + ey * ey)
            if d <= r or (cfg.camera_range > 0.0 and d > cfg.camera_range):
                continue  # the camera is inside it, or it is out of range: not seen, hides nothing
            b = math.atan2(c * ey - s * ex, c * ex + s * ey)
            h = math.asin(r / d)
            cuts += [wrap_angle(b - h), wrap_angle(b + h)]
            mask |= shape.filter.categories
        if not cuts:
            return
        cuts.sort()
        width, shift = self._sector_width, self._sector_shift
        for k, lo in enumerate(cuts):
            hi = cuts[k + 1] if k + 1 < len(cuts) else cuts[0] + _TWO_PI
            if hi <= lo:
                continue
            seen = arena.first_hit(x, y, th + 0.5 * (lo + hi), self._ray_length, mask)
            colour = None if seen is None else arena.circle_index.get(seen)  # None: a wall or nothing
            if colour is not None:
                add_interval(out, first + colour * n, lo / width + shift, hi / width + shift, n)
        np.minimum(out[first:first + 2 * n], 1.0, out=out[first:first + 2 * n])
