"""What the pymunk engines share: the arena, the IR ring, the wheel command and the engine shell.

``led_ros.tasks.exploration.pymunk_engine`` and ``led_ros.tasks.positioning.pymunk_engine`` run different
worlds on the same machinery, which lives here:

* ``Arena``: one trial's ``pymunk.Space``.  Four static segments of radius 0 on the border of
  [0, L]^2 (category ``WALL_CATEGORY``), a static circle per cylinder in the category its caller
  gives it, and the robot as a KINEMATIC circle in ``ROBOT_CATEGORY`` whose filter meets every
  other category, so no query ever sees the robot's own shape.  ``move`` is forward Euler as pymunk
  integrates a kinematic body (position += velocity * dt, then angle += omega * dt: the fast
  engines' operations in their order), followed by a ``shape_query`` of the robot's circle; if it
  overlaps anything the position is restored (the heading is kept) and the shapes overlapped are
  returned.  pymunk reports a circle-circle or circle-segment contact only when the squared
  distance is strictly below the squared radius sum, so touching is not a collision (see
  ``led_ros.tasks.exploration.pymunk_engine`` for how that matches the fast engines' strict ``<`` rule).  ``nearby`` is
  one ``point_query`` at the robot's centre: each obstacle in range with its body distance and the
  direction of its nearest surface point.  ``first_hit`` is a ray cast.
* ``IRRing``: the sensors' shared response ``ir_contribution`` summed over ``nearby`` obstacles,
  plus the trial's sensor noise, clipped to [0, 1].
* ``wheel_command``: (left, right) speeds validated, clipped and given the trial's motor noise.
* ``NetworkPolicy``: a network controller through the reference network's ``SinglePattern``.
* ``StepResult``: what ``step`` returns, in Gymnasium's order.
* ``PymunkEngine``: the Gymnasium-style shell (state of the running trial, ``pose``,
  ``observation``, ``steps`` and the recording loop of ``run_episode``) both engines build on.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np
import pymunk

from led_ros.core.network import NetworkShape, SinglePattern
from led_ros.worlds.drive import body_velocity, output_to_speed
from led_ros.worlds.ir import CYLINDER, WALL, IRModel, ir_contribution
from led_ros.worlds.noise import noise_uniform

__all__ = [
    "ROBOT_CATEGORY",
    "WALL_CATEGORY",
    "Arena",
    "IRRing",
    "NetworkPolicy",
    "PymunkEngine",
    "Recording",
    "StepResult",
    "make_policy",
    "wheel_command",
]

# Collision categories.  Cylinders take any other bit (their engine's choice); the robot meets, and
# the IR sees, every category but the robot's.
ROBOT_CATEGORY = 0b01
WALL_CATEGORY = 0b10
_NOT_ROBOT = pymunk.ShapeFilter.ALL_MASKS() ^ ROBOT_CATEGORY
_ROBOT_FILTER = pymunk.ShapeFilter(categories=ROBOT_CATEGORY, mask=_NOT_ROBOT)
_WALL_FILTER = pymunk.ShapeFilter(categories=WALL_CATEGORY)
_SENSE_FILTER = pymunk.ShapeFilter(mask=_NOT_ROBOT)


class StepResult(NamedTuple):
    """What one ``step`` returns, in Gymnasium's order.

    observation: the observation at the new pose; fitness: the task's fitness at the new pose (the
    trial's fitness once it has ended); terminated: the step reached a terminal state of the task;
    truncated: the trial has run its step limit (also when that step terminated, as Gymnasium's
    ``TimeLimit`` reports it); either ends the trial.  info: a dict of diagnostics, at least
    ``step`` (steps taken), ``pose`` (3,) x, y, heading, ``collided`` (the move was undone) and
    ``wheel_speeds`` (2,) the speeds applied, m/s, after clipping and motor noise.  Each engine's
    ``step`` says what these mean in its task.
    """

    observation: np.ndarray
    fitness: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]


class Recording(NamedTuple):
    """A trial as ``PymunkEngine._record`` drove it, cut to its n real steps.

    ir: (n, inputs) observations the driver saw; speeds: (n, 2) wheel speeds applied, m/s;
    teaching: (n, 2) the demonstrator's speeds at the same state, m/s; poses: (n + 1, 3) before each
    step and after the last; collided: (n,) whether each step's move was undone; steps: n;
    terminated: the last step reached a terminal state.
    """

    ir: np.ndarray
    speeds: np.ndarray
    teaching: np.ndarray
    poses: np.ndarray
    collided: np.ndarray
    steps: int
    terminated: bool


class NetworkPolicy:
    """A network controller: observations in, wheel speeds out, via the reference network's
    one-pattern form (``led_ros.core.network.SinglePattern``), independent of the compiled kernels."""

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

    @property
    def params(self) -> np.ndarray:
        """(n_params,) the weights it runs.  Assign to change them: an update in place is not seen."""
        return self._params

    @params.setter
    def params(self, params: np.ndarray) -> None:
        self._params = params
        self._network = SinglePattern(self.shape, params)

    def wheel_speeds(self, ir: np.ndarray, v_max: float) -> np.ndarray:
        """(2,) left and right wheel speeds, m/s, for the observation ir (inputs,).

        Python floats into the compiled ``output_to_speed``: a numpy scalar costs its dispatcher
        7 us to type, a float 0.2 us (a lockstep step is 400 us in all).
        """
        if np.shape(ir) != (self.shape.n_inputs,):
            raise ValueError(f"an observation of network {self.shape} has shape ({self.shape.n_inputs},), "
                             f"got {np.shape(ir)}")
        out = self._network.outputs(np.asarray(ir, dtype=float).tolist())
        return np.array([output_to_speed(out[0], v_max), output_to_speed(out[1], v_max)])


def make_policy(params: np.ndarray | None, shape: NetworkShape | None) -> NetworkPolicy | None:
    """The network ``params`` of ``shape`` as a policy; ``params`` None means the demonstrator (None)."""
    if params is None:
        return None
    if shape is None:
        raise ValueError("a network needs its NetworkShape")
    return NetworkPolicy(shape, params)


def wheel_command(wheel_speeds: tuple[float, float] | np.ndarray, max_speed: float, motor_noise: float,
                  key: np.uint64, step: int, channel: int) -> tuple[float, float]:
    """(left, right) m/s to apply: ``wheel_speeds`` checked, clipped to +-max_speed, plus motor noise.

    The noise is ``motor_noise * max_speed`` times the trial's uniform noise at (key, step) on
    ``channel`` (left) and ``channel + 1`` (right), as in the fast engines.
    """
    # Python floats, not a numpy array of two: a lockstep step calls this once (25 us in numpy).
    if np.shape(wheel_speeds) != (2,):
        raise ValueError(f"wheel_speeds must be (left, right), got shape {np.shape(wheel_speeds)}")
    v_l, v_r = (float(v) for v in wheel_speeds)
    if not (math.isfinite(v_l) and math.isfinite(v_r)):
        raise ValueError(f"wheel_speeds must be finite, got {(v_l, v_r)}")
    v_l, v_r = min(max(v_l, -max_speed), max_speed), min(max(v_r, -max_speed), max_speed)  # np.clip's values
    if motor_noise > 0.0:
        scale = motor_noise * max_speed
        v_l += scale * noise_uniform(key, step, channel)
        v_r += scale * noise_uniform(key, step, channel + 1)
    return v_l, v_r


class Arena:
    """One trial's pymunk space: the static walls and cylinders and the kinematic robot."""

    def __init__(self, arena_size: float, circles: Iterable[tuple[Sequence[float] | np.ndarray, float, int]],
                 pose: Sequence[float] | np.ndarray, robot_radius: float) -> None:
        """Walls around [0, arena_size]^2; circles: (centre (x, y), radius, collision category) of each
        cylinder, kept in order in ``self.circles``; pose: the robot's x, y, heading."""
        self.space = pymunk.Space()
        self.kinds: dict[pymunk.Shape, int] = {}  # shape -> WALL or CYLINDER, for the IR
        size = float(arena_size)
        corners = [(0.0, 0.0), (size, 0.0), (size, size), (0.0, size)]
        static = self.space.static_body
        obstacles: list[pymunk.Shape] = []
        for a, b in zip(corners, corners[1:] + corners[:1]):
            wall = pymunk.Segment(static, a, b, 0.0)
            wall.filter = _WALL_FILTER
            self.kinds[wall] = WALL
            obstacles.append(wall)
        self.circles: list[pymunk.Circle] = []
        self.circle_index: dict[pymunk.Shape, int] = {}  # cylinder shape -> its place in circles
        for (cx, cy), radius, category in circles:
            circle = pymunk.Circle(static, float(radius), (float(cx), float(cy)))
            circle.filter = pymunk.ShapeFilter(categories=category)
            self.kinds[circle] = CYLINDER
            self.circle_index[circle] = len(self.circles)
            self.circles.append(circle)
            obstacles.append(circle)
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.body.position = (float(pose[0]), float(pose[1]))
        self.body.angle = float(pose[2])
        self.robot = pymunk.Circle(self.body, float(robot_radius))
        self.robot.filter = _ROBOT_FILTER
        self.robot_radius = float(robot_radius)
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

    def move(self, v_left: float, v_right: float, axle: float, dt: float) -> list[pymunk.Shape]:
        """Drive the wheels at (v_left, v_right) m/s for dt; undo the translation if it overlaps anything.

        Returns the shapes the moved robot overlapped: empty if the move stands, else it was undone.
        """
        v, omega = body_velocity(v_left, v_right, axle)
        th = self.body.angle
        before = self.body.position
        self.body.velocity = (v * math.cos(th), v * math.sin(th))
        self.body.angular_velocity = omega
        self.space.step(dt)
        hits = self.space.shape_query(self.robot)
        if hits:
            self.body.position = before
            self.space.reindex_shapes_for_body(self.body)
        return [hit.shape for hit in hits]

    def first_hit(self, x: float, y: float, angle: float, length: float, mask: int) -> pymunk.Shape | None:
        """The first shape (admitted by ``mask``) met by a ray from (x, y) at world ``angle``."""
        end = (x + length * math.cos(angle), y + length * math.sin(angle))
        hit = self.space.segment_query_first((x, y), end, 0.0, pymunk.ShapeFilter(mask=mask))
        return None if hit is None else hit.shape


class IRRing:
    """IR sensors at fixed angles on the robot, responding by the shared ``ir_contribution`` rule.

    Each obstacle within range adds ``ir_contribution`` (body distance, cos of the bearing of its
    nearest point from the sensor's axis) to every sensor.  That is the sensor model itself: the
    authors sampled the real robot's response by distance and bearing, so no ray cast per sensor.
    """

    def __init__(self, model: IRModel, offsets: Sequence[float]) -> None:
        """offsets: each sensor's angle from the heading, rad, counter-clockwise."""
        self._table = model.strength_table()
        self._table_step = model.table_step_mm / 1000.0
        self._range = {WALL: model.range_m(WALL), CYLINDER: model.range_m(CYLINDER)}
        self._exponent = {WALL: int(model.wall_exponent), CYLINDER: int(model.cylinder_exponent)}
        self._reach = max(self._range.values())
        self.offsets = list(offsets)

    def read(self, arena: Arena, noise: float, key: np.uint64, step: int) -> np.ndarray:
        """(n,) readings in [0, 1] at the arena's robot pose; sensor i gets ``noise`` times the
        trial's uniform noise at (key, step, channel i) if ``noise`` > 0."""
        _, _, th = arena.pose()
        axes = [(math.cos(th + off), math.sin(th + off)) for off in self.offsets]
        ir = [0.0] * len(axes)
        # The rule's own Python source, run by the interpreter: the same float operations, so the
        # same bits, without the compiled dispatcher's 6 us of typing per call (its table argument).
        contribution = ir_contribution.py_func
        for kind, gap, dx, dy in arena.nearby(self._reach):
            if gap >= self._range[kind]:
                continue
            for i, (ax, ay) in enumerate(axes):
                ir[i] += contribution(self._table, self._table_step, kind, gap, ax * dx + ay * dy,
                                      self._exponent[kind])
        for i in range(len(ir)):
            if noise > 0.0:
                ir[i] += noise * noise_uniform(key, step, i)
            ir[i] = min(max(ir[i], 0.0), 1.0)
        return np.array(ir)


class PymunkEngine:
    """The Gymnasium-style shell of a pymunk engine: one robot, one trial at a time.

    A subclass sets ``config`` (with ``trial_steps``, ``max_wheel_speed``, ``motor_noise``, ``axle``,
    ``dt``), builds its arenas in ``_arena_for``, and supplies ``reset`` (starting with ``_begin``),
    ``step`` (moving with ``_drive``), ``demonstrator_action`` and ``fitness``.
    """

    config: Any

    def __init__(self, n_inputs: int) -> None:
        self._arena: Arena | None = None
        self._key = np.uint64(0)
        self._steps = 0
        self._observation = np.zeros(n_inputs)

    @property
    def pose(self) -> np.ndarray:
        """(3,) the robot's x, y (m) and heading (rad, unwrapped)."""
        return np.array(self._running().pose())

    @property
    def observation(self) -> np.ndarray:
        """The observation at the current pose (with the trial's sensor noise), as ``step`` returns it."""
        self._running()
        return self._observation.copy()

    @property
    def steps(self) -> int:
        """Steps taken in the current trial."""
        self._running()
        return self._steps

    def _arena_for(self, cylinders: np.ndarray, pose: np.ndarray) -> Arena:
        raise NotImplementedError

    def _running(self) -> Arena:
        if self._arena is None:
            raise RuntimeError("no trial is running; call reset(trials, index) first")
        return self._arena

    def _begin(self, trials: Any, index: int) -> Arena:
        """The start of ``reset``: the trial's cylinders, arena and noise key, no steps taken."""
        if not 0 <= index < len(trials):
            raise IndexError(f"trial index {index} out of range for {len(trials)} trials")
        self._cylinders = np.array(trials.cylinders[index], dtype=float)
        self._arena = self._arena_for(self._cylinders, trials.start[index])
        self._key = np.uint64(trials.noise_key[index])
        self._steps = 0
        return self._arena

    def _drive(self, arena: Arena, wheel_speeds: tuple[float, float] | np.ndarray,
               noise_channel: int) -> tuple[float, float, list[pymunk.Shape]]:
        """Move one period at ``wheel_command``'s speeds: (left, right applied, shapes overlapped)."""
        cfg = self.config
        v_l, v_r = wheel_command(wheel_speeds, cfg.max_wheel_speed, cfg.motor_noise, self._key, self._steps,
                                 noise_channel)
        return v_l, v_r, arena.move(v_l, v_r, cfg.axle, cfg.dt)

    def _record(self, policy: NetworkPolicy | None, trials: Any, index: int, n_inputs: int,
                task: str) -> Recording:
        """Run trial ``index`` until it ends (terminated or truncated), the demonstrator driving if
        ``policy`` is None, and record what the driver saw and did."""
        n = self.config.trial_steps
        if policy is not None and policy.shape.n_inputs != n_inputs:
            raise ValueError(f"{task} needs a {n_inputs}-H-2 network, got {policy.shape}")
        ir, speeds, teaching = np.empty((n, n_inputs)), np.empty((n, 2)), np.empty((n, 2))
        poses, collided = np.empty((n + 1, 3)), np.zeros(n, dtype=bool)
        obs = self.reset(trials, index)
        poses[0] = self.pose
        steps, terminated = n, False
        for t in range(n):
            ir[t] = obs
            teaching[t] = self.demonstrator_action()
            command = teaching[t] if policy is None else policy.wheel_speeds(obs, self.config.max_wheel_speed)
            obs, _, terminated, truncated, info = self.step(command)
            speeds[t], poses[t + 1], collided[t] = info["wheel_speeds"], info["pose"], info["collided"]
            if terminated or truncated:
                steps = t + 1
                break
        return Recording(ir[:steps], speeds[:steps], teaching[:steps], poses[:steps + 1], collided[:steps],
                         steps, bool(terminated))

    # Supplied by the subclass.
    def reset(self, trials: Any, index: int = 0) -> np.ndarray:
        raise NotImplementedError

    def step(self, wheel_speeds: tuple[float, float] | np.ndarray) -> StepResult:
        raise NotImplementedError

    def demonstrator_action(self) -> np.ndarray:
        raise NotImplementedError
