"""The marXbot "positioning with heading" world: one definition that every engine uses.

Pagliuca & Nolfi (2015), sections 4-5 (docs/choices.md, "Positioning world").  A marXbot must
reach the pose from which it could push a red cylinder straight onto a blue one: behind red (on
the side away from blue), touching it, facing blue.  Everything that decides what a trial *is*
lives here: the arena, the trial areas, the seeded trial generators (training and the paper's
180-trial post-evaluation), the IR and camera models, the touch and collision rules, the fitness
and the hand-designed demonstrator.  The scalar rules are compiled functions shared by every
engine, as in ``led_ros.tasks.exploration.world``.

Frame and units (REP-103): metres, radians, seconds; x right, y up, heading counter-clockwise from
+x.  The arena is the square [0, arena_size]^2 with walls.  Blue is "at the top" (large y) as in the
paper's Figure 4, red below it, the robot below red.

Choices the paper leaves open (every one is a named ``PositioningConfig`` value)
-------------------------------------------------------------------------------
Geometry.
  * Blue is fixed at ``blue_position`` = (2.5, 4.0): centred in x, 1 m from the top wall, so that
    the post-evaluation's farthest robot (3 m below blue) is still 1 m from the bottom wall.
  * The 3 red areas and the 3 robot areas are axis-aligned rectangles whose centres lie on rays
    from blue at the bearings ``red_area_bearings_deg`` / ``robot_area_bearings_deg`` = (-120, -90,
    -60) deg (down-left, straight down, down-right), at exactly ``red_distance`` = 0.75 m and
    ``robot_distance`` = 1.5 m: Figure 4's layout (blue on top, a row of three red rectangles in
    the middle, a row of three robot rectangles at the bottom) with every centre at the paper's
    "approximately 0.75 and 1.5 m".  Red areas are ``red_area_size`` = 0.25 x 0.15 m (w x h),
    robot areas ``robot_area_size`` = 0.5 x 0.25 m; neither row's rectangles overlap.  Area index
    0 is the left one (x smallest), 1 the centre, 2 the right.
  * An evaluation is 9 trials; trial k uses area pair p = k % 9: red area p // 3, robot area p % 3.
    Red and robot are uniform inside their rectangles, the heading uniform in [-pi, pi).
Robot.  marXbot: radius 85 mm, axle 104 mm, wheels in [-27, 27] cm/s, 50 ms steps, kinematic,
  forward Euler (``led_ros.worlds.drive``).  A trial lasts at most ``trial_steps`` = 1000 steps (50 s).
Touch and collisions.  A move that would overlap a wall or blue is undone, the turn kept (the
  exploration rule).  A move that would overlap red is a *touch*: the move is undone, the turn kept,
  and the trial ends there (terminated).  Its fitness is taken at that pose: the robot stops where it
  was when its next move would have touched red, at most one step (1.35 cm) short of contact.  A trial
  that never touches red ends after ``trial_steps`` (truncated), and fitness is taken at the last pose.
IR sensors.  24 sensors evenly spaced, sensor i on the body at ``ir_first_angle_deg`` + i * 15 deg
  (counter-clockwise from the heading; the default -15 deg makes group 0 = sensors 0, 1, 2 centred on
  the heading).  The response is the exploration model (``IRModel``: strength(d) * max(0, cos phi)^k,
  d the gap between the body and the object's surface, phi the angle between the sensor's axis and
  the direction to the object's centre or the wall's normal, summed over objects and clipped at 1)
  with every distance knot of the Khepera tables scaled by 2.5, so that the wall response reaches
  ``10 cm`` (the marXbot's range; the Khepera's is 4 cm) and the cylinder response 8.25 cm; the
  exponents (8 walls, 20 cylinders) are kept.  Both cylinders use the cylinder curve.  Inputs 0-7 are
  the means of the 8 groups of 3 adjacent sensors: group g = sensors 3g, 3g+1, 3g+2, centred at
  g * 45 deg (0 front, 2 left, 4 behind, 6 right).
Camera.  12 sectors of 30 deg; sector j covers relative bearings [30 j - 15, 30 j + 15) deg
  counter-clockwise from the heading (``camera_first_sector_centre_deg`` = 0: sector 0 is centred on
  the heading, 3 on the left, 6 behind, 9 on the right).  A cylinder of radius r whose centre is at
  distance D and relative bearing b occupies the angular interval [b - asin(r/D), b + asin(r/D)];
  where the two intervals overlap, the nearer cylinder (the one a ray through the middle of the
  overlap meets first) hides the farther, so the farther's visible part is its interval minus the
  nearer's (zero, one or two pieces).  A sector's value is the visible angular length of that colour
  inside it divided by 30 deg.  Walls and the robot itself are not coloured.  ``camera_range`` (m,
  centre distance) hides cylinders farther than it; 0 (default) means no limit.
Input order (32): 8 IR groups, then 12 red sectors (8-19), then 12 blue sectors (20-31).
Fitness.  Per trial (1 - dP)(1 - dO) at the final pose (first touch, or the end of the trial), mean
  over trials.  Target position: red + (robot_radius + red_radius) * unit(red - blue); target heading:
  the direction from red to blue.  dO = |wrapped heading error| / pi, in [0, 1].  dP, with
  ``position_norm``:
  * "fixed" (default): min(1, |p - target| / ``position_scale``) with a fixed scale in m, by default
    5 cm: the calibration's choice (docs/results/calibration), under which the demonstrator scores
    0.80 over 500 random trials against the paper's 0.79.  A robot 5 cm or more from the target
    scores 0, whatever its heading;
  * "initial": min(1, |p - target| / |p0 - target|), the distance left as a fraction of the
    distance at the start: a robot that does not move, or moves away, scores 0;
  * "arena": min(1, |p - target| / ``arena_size``), the offset in units of the arena's side.
Demonstrator (section 4).  The destination is red + K d_l unit(red - blue) (K = ``demonstrator_k`` =
  2.5, d_l the robot's distance from the line l through red and blue).  theta in [-180, 180] deg is the
  angle from the heading to the destination and the wheel speeds are the printed piecewise formulas
  with vmax = 0.27, vmin = -0.27 m/s.  Sign: the printed formulas slow the LEFT wheel for theta > 0
  (theta = 90: left 0, right vmax/2) and the right wheel for theta < 0, mirror-symmetrically (with
  vmin = -vmax the right-wheel formula for theta < 0 is exactly the left-wheel formula at -theta).
  Slowing the left wheel turns the robot left, so with the text's "theta positive when the
  destination is on the right" the controller would turn *away* from its destination and never
  arrive.  The formulas are consistent with each other; the slip is the sign convention of theta.
  ``demonstrator_theta`` = "left-positive" (default) measures theta counter-clockwise (positive
  when the destination is on the LEFT, the mathematical convention): theta = 0 drives straight at
  vmax/2, theta = +90 (left) gives (0, vmax/2), a left turn about the left wheel, -90 gives
  (vmax/2, 0), +-180 spins in place at (-+vmax/2, +-vmax/2).  "right-positive" is the literal text.
  The demonstrator sees the exact world state, not the sensors.  The other readings the text
  allows (``DemonstratorRule``; docs/choices.md quotes the sentences):
  * ``demonstrator_side``: "away-from-blue" (default) lays the destination out from red along
    unit(red - blue), on the target's side; "toward-blue" reads alpha, "the relative angle between
    the red and the blue cylinder", as the direction from red to blue (as the same words define the
    target heading), so the destination lies between red and blue;
  * ``demonstrator_alpha_frame``: "world" (default) takes alpha in the arena's frame; "robot" takes
    it relative to the robot's heading (alpha = the red-blue direction minus the heading) and lays
    the destination out from red in the arena's axes;
  * ``demonstrator_line``: "line" (default) measures d_l from the infinite line through red and
    blue; "segment" from the segment "connecting" them (beyond red, the distance to red itself);
  * ``demonstrator_vmin``: -0.27 (the motors' minimum, default) or any other value, e.g. 0.
Post-evaluation (section 5).  ``make_post_trials``: 180 trials, 20 robot-blue distances
  0.625, 0.75, ..., 3.0 m (``post_distances``: 0.125 m apart) x 9 (red area, robot direction) pairs.
  Trial k uses pair k % 9 (red area p // 3, robot direction p % 3) and distance index (k // 9) % 20.
  The robot is exactly at that distance from blue, at the bearing of its robot area's centre plus a
  uniform jitter of +- ``post_bearing_jitter_deg`` = 10 deg; red is uniform in its area; the heading is
  uniform.  Placements that leave less than ``post_min_gap`` = 5 cm between the robot's body and red
  (or overlap anything) are redrawn (red position and jitter together): at 0.625-0.875 m the robot is
  level with the red row and must not start on top of red.
Noise.  Off by default, as in the exploration world.  ``sensor_noise`` adds U(-a, a) to every IR
  sensor (before grouping) and every camera value, each then clipped to [0, 1]; ``motor_noise`` adds
  U(-a, a) * vmax to each wheel.  Noise channels of ``noise_uniform``: IR sensor i is i (0-23),
  camera value j is 24 + j (red sectors 24-35, blue 36-47), the wheels 48 and 49.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, cast

import numba
import numpy as np

from led_ros.core.vmath import asin, atan2
from led_ros.errors import shown
from led_ros.worlds.ir import IRModel
from led_ros.worlds.noise import noise_uniform

__all__ = [
    "BLUE",
    "CAMERA_NOISE_CHANNEL",
    "DemonstratorRule",
    "MOTOR_NOISE_CHANNEL",
    "N_IR_CHANNELS",
    "RED",
    "PositioningConfig",
    "Trials",
    "add_interval",
    "camera_view",
    "demonstrator_destination",
    "demonstrator_speeds",
    "make_post_trials",
    "make_trials",
    "marxbot_ir_model",
    "noise_uniform",
    "pose_offsets",
    "positioning_fitness",
    "target_pose",
    "turning_angle_deg",
    "wheel_speeds_from_theta",
    "wrap_angle",
]

RED = 0  # row of red in Trials.cylinders
BLUE = 1
N_IR_CHANNELS = 24
CAMERA_NOISE_CHANNEL = 24  # first noise channel of the camera values
MOTOR_NOISE_CHANNEL = 48  # left wheel; right is 49
_MAX_PLACEMENT_DRAWS = 10_000
THETA_CONVENTIONS = ("left-positive", "right-positive")
POSITION_NORMS = ("initial", "fixed", "arena")
DEMONSTRATOR_SIDES = ("away-from-blue", "toward-blue")
ALPHA_FRAMES = ("world", "robot")
DEMONSTRATOR_LINES = ("line", "segment")

# Khepera knots (IRModel defaults) with distances scaled by 2.5: walls reach 100 mm.
_IR_SCALE = 2.5


def marxbot_ir_model() -> IRModel:
    """The exploration IR model with every distance knot scaled by 2.5 (walls reach 10 cm)."""
    base = IRModel()

    def scale(knots: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
        return tuple((d * _IR_SCALE, s) for d, s in knots)

    return IRModel(wall_knots_mm=scale(base.wall_knots_mm), cylinder_knots_mm=scale(base.cylinder_knots_mm),
                   wall_exponent=base.wall_exponent, cylinder_exponent=base.cylinder_exponent,
                   table_step_mm=base.table_step_mm)


class DemonstratorRule(NamedTuple):
    """The demonstrator's readings (``PositioningConfig.demonstrator_rule``), compiled as one tuple.

    side: +1 lays the destination out from red away from blue, -1 toward blue; alpha_robot: alpha
    relative to the heading; segment: d_l from the segment red-blue rather than the line.
    """

    k: float
    vmax: float
    vmin: float
    left_positive: bool
    side: float
    alpha_robot: bool
    segment: bool


@dataclass(frozen=True)
class PositioningConfig:
    """Every number of the positioning world (see the module docstring for the reasons)."""

    arena_size: float = 5.0  # m, square, walled
    blue_position: tuple[float, float] = (2.5, 4.0)
    blue_radius: float = 0.085  # 17 cm diameter
    red_radius: float = 0.06  # 12 cm diameter
    red_distance: float = 0.75  # m from blue to each red area's centre
    robot_distance: float = 1.5  # m from blue to each robot area's centre
    red_area_bearings_deg: tuple[float, ...] = (-120.0, -90.0, -60.0)
    robot_area_bearings_deg: tuple[float, ...] = (-120.0, -90.0, -60.0)
    red_area_size: tuple[float, float] = (0.25, 0.15)  # width (x), height (y), m
    robot_area_size: tuple[float, float] = (0.5, 0.25)
    robot_radius: float = 0.085  # marXbot
    axle: float = 0.104
    max_wheel_speed: float = 0.27  # m/s
    dt: float = 0.05
    trial_steps: int = 1000  # 50 s
    trials_per_evaluation: int = 9
    n_ir: int = 24
    ir_group_size: int = 3
    ir_first_angle_deg: float = -15.0
    ir: IRModel = field(default_factory=marxbot_ir_model)
    camera_sectors: int = 12
    camera_first_sector_centre_deg: float = 0.0
    camera_range: float = 0.0  # m; 0: unlimited
    position_norm: str = "fixed"  # "fixed" | "initial" | "arena"; calibrated (docs/results/calibration)
    position_scale: float = 0.05  # m, used when position_norm == "fixed"
    demonstrator_k: float = 2.5
    demonstrator_vmax: float = 0.27  # m/s
    demonstrator_vmin: float = -0.27
    demonstrator_theta: str = "left-positive"  # "left-positive" | "right-positive" (literal text)
    demonstrator_side: str = "away-from-blue"  # "away-from-blue" | "toward-blue"
    demonstrator_alpha_frame: str = "world"  # "world" | "robot"
    demonstrator_line: str = "line"  # "line" | "segment"
    sensor_noise: float = 0.0
    motor_noise: float = 0.0
    # Post-evaluation (make_post_trials).
    post_distances: tuple[float, float, int] = (0.625, 3.0, 20)  # first, last (m), count
    post_bearing_jitter_deg: float = 10.0
    post_min_gap: float = 0.05  # m between the robot's body and red's surface at the start

    @property
    def n_groups(self) -> int:
        return self.n_ir // self.ir_group_size

    @property
    def network_inputs(self) -> int:
        return self.n_groups + 2 * self.camera_sectors

    @property
    def n_sensors(self) -> int:
        """Network inputs (the name the exploration world uses)."""
        return self.network_inputs

    @property
    def n_pairs(self) -> int:
        return len(self.red_area_bearings_deg) * len(self.robot_area_bearings_deg)

    @property
    def episode_seconds(self) -> float:
        return self.trial_steps * self.dt

    def _areas(self, bearings: tuple[float, ...], distance: float, size: tuple[float, float]) -> np.ndarray:
        bx, by = self.blue_position
        rows = []
        for b in bearings:
            cx = bx + distance * math.cos(math.radians(b))
            cy = by + distance * math.sin(math.radians(b))
            rows.append((cx - size[0] / 2, cy - size[1] / 2, cx + size[0] / 2, cy + size[1] / 2))
        return np.array(rows)

    @property
    def red_areas(self) -> np.ndarray:
        """(3, 4) rectangles (xmin, ymin, xmax, ymax) of red's centre, left to right."""
        return self._areas(self.red_area_bearings_deg, self.red_distance, self.red_area_size)

    @property
    def robot_areas(self) -> np.ndarray:
        """(3, 4) rectangles (xmin, ymin, xmax, ymax) of the robot's centre, left to right."""
        return self._areas(self.robot_area_bearings_deg, self.robot_distance, self.robot_area_size)

    @property
    def position_norm_scale(self) -> float:
        """The fixed scale of dP in m, or 0 when dP is normalised by each trial's starting distance."""
        return {"initial": 0.0, "fixed": self.position_scale, "arena": self.arena_size}[self.position_norm]

    @property
    def demonstrator_rule(self) -> DemonstratorRule:
        """The demonstrator's readings, as the compiled ``demonstrator_speeds`` takes them."""
        return DemonstratorRule(float(self.demonstrator_k), float(self.demonstrator_vmax),
                                float(self.demonstrator_vmin), self.demonstrator_theta == "left-positive",
                                1.0 if self.demonstrator_side == "away-from-blue" else -1.0,
                                self.demonstrator_alpha_frame == "robot", self.demonstrator_line == "segment")

    def post_distance_values(self) -> np.ndarray:
        first, last, count = self.post_distances
        return np.linspace(first, last, int(count))

    def validate(self) -> None:
        """Raise ValueError naming the first value that cannot describe a world."""
        positive = ("arena_size", "blue_radius", "red_radius", "red_distance", "robot_distance",
                    "robot_radius", "axle", "max_wheel_speed", "dt", "position_scale", "demonstrator_vmax")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {shown(getattr(self, name))}")
        for name in ("trial_steps", "trials_per_evaluation", "n_ir", "ir_group_size", "camera_sectors"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {shown(getattr(self, name))}")
        if self.n_ir % self.ir_group_size:
            raise ValueError(f"n_ir ({shown(self.n_ir)}) must be a multiple of ir_group_size "
                             f"({shown(self.ir_group_size)})")
        if self.n_ir != N_IR_CHANNELS or self.camera_sectors != 12:
            # The noise channel layout (module docstring) is fixed to 24 IR sensors and 12 sectors.
            raise ValueError("the positioning world has 24 IR sensors and 12 camera sectors")
        if not self.demonstrator_vmin < self.demonstrator_vmax:
            raise ValueError("demonstrator_vmin must be < demonstrator_vmax")
        if self.demonstrator_vmax > self.max_wheel_speed or self.demonstrator_vmin < -self.max_wheel_speed:
            raise ValueError("the demonstrator's speeds must lie within the wheels' range")
        if self.demonstrator_k < 0:
            raise ValueError(f"demonstrator_k must be >= 0, got {shown(self.demonstrator_k)}")
        if self.camera_range < 0:
            raise ValueError(f"camera_range must be >= 0 (0: unlimited), got {shown(self.camera_range)}")
        for name, choices in (("demonstrator_theta", THETA_CONVENTIONS), ("position_norm", POSITION_NORMS),
                              ("demonstrator_side", DEMONSTRATOR_SIDES), ("demonstrator_alpha_frame", ALPHA_FRAMES),
                              ("demonstrator_line", DEMONSTRATOR_LINES)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {shown(getattr(self, name))}")
        for name in ("sensor_noise", "motor_noise"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {shown(getattr(self, name))}")
        if not self.red_area_bearings_deg or not self.robot_area_bearings_deg:
            raise ValueError("there must be at least one red area and one robot area")
        for name in ("red_area_size", "robot_area_size"):
            if min(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0")
        bx, by = self.blue_position
        lo, hi = self.blue_radius, self.arena_size - self.blue_radius
        if not (lo <= bx <= hi and lo <= by <= hi):
            raise ValueError("blue must lie inside the arena")
        for name, areas, r in (("red", self.red_areas, self.red_radius),
                               ("robot", self.robot_areas, self.robot_radius)):
            if areas[:, :2].min() < r or areas[:, 2:].max() > self.arena_size - r:
                raise ValueError(f"the {name} areas must lie inside the arena")
        first, last, count = self.post_distances
        if not (0 < first <= last and int(count) >= 1):
            raise ValueError("post_distances must be (first > 0, last >= first, count >= 1)")
        if self.post_min_gap < 0 or self.post_bearing_jitter_deg < 0:
            raise ValueError("post_min_gap and post_bearing_jitter_deg must be >= 0")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Trials:
    """A set of positioning trials, the initial conditions any engine replays exactly.

    cylinders: (T, 2, 2) centres, row RED = 0 then BLUE = 1.  start: (T, 3) robot x, y, heading.
    noise_key: (T,) uint64.  seeds: (T, m + 1) the (set key..., index) that generated each trial.
    pair: (T,) the area pair p (red area p // 3, robot area or direction p % 3).
    """

    cylinders: np.ndarray
    start: np.ndarray
    noise_key: np.ndarray
    seeds: np.ndarray
    pair: np.ndarray

    def __len__(self) -> int:
        return self.start.shape[0]

    @property
    def red(self) -> np.ndarray:
        return self.cylinders[:, RED]

    @property
    def blue(self) -> np.ndarray:
        return self.cylinders[:, BLUE]

    @property
    def robot_blue_distance(self) -> np.ndarray:
        return np.hypot(*(self.start[:, :2] - self.blue).T)

    def subset(self, index: slice | np.ndarray) -> Trials:
        return Trials(self.cylinders[index], self.start[index], self.noise_key[index], self.seeds[index],
                      self.pair[index])


def _key(seed: int | Sequence[int]) -> list[int]:
    return [int(cast(int, seed))] if np.isscalar(seed) else [int(v) for v in cast(Sequence[int], seed)]


def _in_rect(rng: np.random.Generator, rect: np.ndarray) -> np.ndarray:
    return rng.uniform(rect[:2], rect[2:])


def _clear(config: PositioningConfig, p: np.ndarray, red: np.ndarray, gap: float) -> bool:
    """Whether a robot at p overlaps nothing and keeps ``gap`` from red's surface."""
    size, rr = config.arena_size, config.robot_radius
    blue = np.array(config.blue_position)
    if p.min() < rr or p.max() > size - rr:
        return False
    return (np.hypot(*(p - red)) >= rr + config.red_radius + gap
            and np.hypot(*(p - blue)) >= rr + config.blue_radius)


def make_trials(config: PositioningConfig, seed: int | Sequence[int], n: int, first: int = 0) -> Trials:
    """Trials ``first .. first + n - 1`` of the set named by ``seed`` (an int or a tuple of ints).

    Seeding contract (as the exploration world): trial k of set (s1, .., sm) is drawn from
    ``default_rng(SeedSequence([s1, .., sm, k]))`` alone, and uses area pair k % 9, so any 9
    consecutive trials cover all 9 pairs and sets of different sizes share their prefixes.  Draws,
    in order: red uniform in its area, the robot uniform in its area (redrawn if it would overlap
    anything), the heading uniform in [-pi, pi), a 64-bit noise key.
    """
    if n < 1:
        raise ValueError(f"number of trials must be >= 1, got {n}")
    key = _key(seed)
    red_areas, robot_areas = config.red_areas, config.robot_areas
    n_robot = len(robot_areas)

    def place(rng: np.random.Generator, k: int, pair: int) -> tuple[np.ndarray, np.ndarray]:
        red = _in_rect(rng, red_areas[pair // n_robot])
        for _ in range(_MAX_PLACEMENT_DRAWS):
            p = _in_rect(rng, robot_areas[pair % n_robot])
            if _clear(config, p, red, 0.0):
                return red, p
        raise ValueError(f"cannot place the robot clear of the cylinders (trial {k} of set {key})")

    return _build_trials(config, key, n, first, place)


def _build_trials(config: PositioningConfig, key: list[int], n: int, first: int,
                  place: Callable[[np.random.Generator, int, int], tuple[np.ndarray, np.ndarray]]) -> Trials:
    """Trials first .. first + n - 1 of set ``key``: ``place(rng, k, pair)`` draws (red, robot xy),
    then the heading and the noise key are drawn from the same generator, in that order."""
    cylinders = np.zeros((n, 2, 2))
    cylinders[:, BLUE] = config.blue_position
    start = np.zeros((n, 3))
    keys = np.zeros(n, dtype=np.uint64)
    pairs = np.zeros(n, dtype=np.int64)
    for row, k in enumerate(range(first, first + n)):
        rng = np.random.default_rng(np.random.SeedSequence(key + [k]))
        pair = k % config.n_pairs
        red, p = place(rng, k, pair)
        cylinders[row, RED] = red
        start[row] = (p[0], p[1], rng.uniform(-math.pi, math.pi))
        keys[row] = rng.integers(0, 2**63, dtype=np.uint64)
        pairs[row] = pair
    seeds = np.array([key + [k] for k in range(first, first + n)], dtype=np.int64)
    return Trials(cylinders, start, keys, seeds, pairs)


def make_post_trials(config: PositioningConfig, seed: int | Sequence[int], n: int | None = None,
                     first: int = 0) -> Trials:
    """The paper's systematic post-evaluation: by default 180 trials, 20 distances x 9 pairs.

    Trial k (drawn from ``SeedSequence(key + [k])``, the same contract as ``make_trials``) uses pair
    p = k % 9 and robot-blue distance ``post_distance_values()[(k // 9) % 20]``.  The robot is exactly
    at that distance from blue, in the direction of robot area p % 3's centre (as seen from blue)
    plus a uniform jitter of +- ``post_bearing_jitter_deg``; red is uniform in red area p // 3; the
    heading is uniform in [-pi, pi).  Red and the jitter are redrawn together until the robot is
    ``post_min_gap`` clear of red and overlaps nothing.
    """
    distances = config.post_distance_values()
    if n is None:
        n = config.n_pairs * len(distances)
    if n < 1:
        raise ValueError(f"number of trials must be >= 1, got {n}")
    key = _key(seed)
    red_areas = config.red_areas
    n_robot = len(config.robot_area_bearings_deg)
    bx, by = config.blue_position
    jitter = math.radians(config.post_bearing_jitter_deg)

    def place(rng: np.random.Generator, k: int, pair: int) -> tuple[np.ndarray, np.ndarray]:
        distance = distances[(k // config.n_pairs) % len(distances)]
        bearing = math.radians(config.robot_area_bearings_deg[pair % n_robot])
        for _ in range(_MAX_PLACEMENT_DRAWS):
            red = _in_rect(rng, red_areas[pair // n_robot])
            b = bearing + rng.uniform(-jitter, jitter)
            p = np.array([bx + distance * math.cos(b), by + distance * math.sin(b)])
            if _clear(config, p, red, config.post_min_gap):
                return red, p
        raise ValueError(f"cannot place the robot at {distance} m from blue (post trial {k} of set {key})")

    return _build_trials(config, key, n, first, place)


# --- Scalar rules shared by every engine (compiled; also callable from plain Python) ----------


@numba.njit(cache=True, inline="always")
def wrap_angle(a: float) -> float:
    """``a`` wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, inline="always")
def target_pose(rx: float, ry: float, bx: float, by: float, robot_r: float,
                red_r: float) -> tuple[float, float, float]:
    """(x, y, heading) the robot must reach: behind red, touching it, facing blue."""
    ux, uy = rx - bx, ry - by
    norm = math.sqrt(ux * ux + uy * uy)
    ux /= norm
    uy /= norm
    reach = robot_r + red_r
    return rx + reach * ux, ry + reach * uy, math.atan2(-uy, -ux)


@numba.njit(cache=True, inline="always")
def pose_offsets(x: float, y: float, th: float, x0: float, y0: float, rx: float, ry: float, bx: float,
                 by: float, robot_r: float, red_r: float, norm_fixed: bool,
                 scale: float) -> tuple[float, float]:
    """(dP, dO), both in [0, 1], of the pose (x, y, th) for a robot that started at (x0, y0).

    dP = min(1, |p - target| / s), s the start's distance to the target (``norm_fixed`` False) or
    ``scale``; dO = |heading error| / pi.
    """
    tx, ty, tth = target_pose(rx, ry, bx, by, robot_r, red_r)
    dist = math.sqrt((x - tx) ** 2 + (y - ty) ** 2)
    if norm_fixed:
        s = scale
    else:
        s = math.sqrt((x0 - tx) ** 2 + (y0 - ty) ** 2)
    if s <= 0.0:
        d_p = 0.0 if dist <= 0.0 else 1.0
    else:
        d_p = min(1.0, dist / s)
    d_o = abs(wrap_angle(th - tth)) / math.pi
    return d_p, min(d_o, 1.0)


@numba.njit(cache=True, inline="always")
def positioning_fitness(x: float, y: float, th: float, x0: float, y0: float, rx: float, ry: float,
                        bx: float, by: float, robot_r: float, red_r: float, norm_fixed: bool,
                        scale: float) -> float:
    """One trial's fitness (1 - dP)(1 - dO), see ``pose_offsets``."""
    d_p, d_o = pose_offsets(x, y, th, x0, y0, rx, ry, bx, by, robot_r, red_r, norm_fixed, scale)
    return (1.0 - d_p) * (1.0 - d_o)


@numba.njit(cache=True, inline="always")
def demonstrator_destination(x: float, y: float, th: float, rx: float, ry: float, bx: float, by: float,
                             rule: DemonstratorRule) -> tuple[float, float]:
    """red + side K d_l u, d_l the distance of (x, y) from the line (or segment) through red and blue.

    u is unit(red - blue), or with ``rule.alpha_robot`` the direction at the angle of unit(red -
    blue) minus the heading ``th``.
    """
    ux, uy = rx - bx, ry - by
    norm = math.sqrt(ux * ux + uy * uy)
    ux /= norm
    uy /= norm
    if rule.segment:
        # Projection of the robot onto blue -> red, clipped to the segment.
        t = min(max(1.0 + (ux * (x - rx) + uy * (y - ry)) / norm, 0.0), 1.0)
        px, py = bx + t * (rx - bx) - x, by + t * (ry - by) - y
        d_l = math.sqrt(px * px + py * py)
    else:
        d_l = abs(ux * (y - ry) - uy * (x - rx))
    if rule.alpha_robot:
        alpha = math.atan2(uy, ux) - th
        ux, uy = math.cos(alpha), math.sin(alpha)
    reach = rule.k * d_l * rule.side
    return rx + reach * ux, ry + reach * uy


@numba.njit(cache=True, inline="always")
def turning_angle_deg(x: float, y: float, th: float, dx: float, dy: float, left_positive: bool) -> float:
    """Angle in [-180, 180) deg from the heading to the point (dx, dy).

    Counter-clockwise positive (destination on the left) if ``left_positive``, else clockwise.
    At the point itself it is 0.
    """
    ex, ey = dx - x, dy - y
    if ex == 0.0 and ey == 0.0:
        return 0.0
    theta = math.degrees(wrap_angle(math.atan2(ey, ex) - th))
    return theta if left_positive else -theta


@numba.njit(cache=True, inline="always")
def wheel_speeds_from_theta(theta: float, vmax: float, vmin: float) -> tuple[float, float]:
    """The paper's printed formulas: (left, right) wheel speeds for the turning angle theta (deg)."""
    q = theta / 180.0
    if theta <= 0.0:
        left = vmax / 2.0
    else:
        left = vmin / 2.0 * q + vmax / 2.0 * (1.0 - q)
    if theta < 0.0:
        right = vmax / 2.0 * q - vmin / 2.0 * (1.0 + q)
    else:
        right = vmax / 2.0
    return left, right


@numba.njit(cache=True, inline="always")
def demonstrator_speeds(x: float, y: float, th: float, rx: float, ry: float, bx: float, by: float,
                        rule: DemonstratorRule) -> tuple[float, float]:
    """The hand-designed demonstrator: (left, right) wheel speeds in m/s from the exact state."""
    dx, dy = demonstrator_destination(x, y, th, rx, ry, bx, by, rule)
    theta = turning_angle_deg(x, y, th, dx, dy, rule.left_positive)
    return wheel_speeds_from_theta(theta, rule.vmax, rule.vmin)


@numba.njit(cache=True, inline="always")
def add_interval(out: np.ndarray, first: int, lo: float, hi: float, n_sectors: int) -> None:
    """Add the angular interval [lo, hi] (in sector units, any real numbers, hi - lo < n_sectors).

    Sector j is [j, j + 1) modulo n_sectors; it receives the interval's length inside it, so a
    value is a fraction of the sector.  Adds to out[first + j].
    """
    if hi <= lo:
        return
    length = hi - lo
    a = lo
    while a < 0.0:
        a += n_sectors
    while a >= n_sectors:
        a -= n_sectors
    b = a + length
    j = int(a)
    while j < b:
        part = min(b, j + 1.0) - max(a, float(j))
        if part > 0.0:
            # j < 2 n_sectors since a < n_sectors and length < n_sectors.
            out[first + (j if j < n_sectors else j - n_sectors)] += part
        j += 1


@numba.njit(cache=True, inline="always")
def _ray_hit(dist: float, rel: float, r: float) -> float:
    """Distance along a ray at angle ``rel`` from the direction of a circle's centre (at ``dist``)."""
    s = dist * math.sin(rel)
    inside = r * r - s * s
    return dist * math.cos(rel) - math.sqrt(max(inside, 0.0))


@numba.njit(cache=True, inline="always")
def camera_view(x: float, y: float, c: float, s: float, rx: float, ry: float, bx: float, by: float,
                red_r: float, blue_r: float, n_sectors: int, first_centre: float, camera_range: float,
                out: np.ndarray, first: int) -> None:
    """Write the 2 x n_sectors camera values (red sectors, then blue) into out[first:].

    ``c``, ``s`` are the cosine and sine of the heading.  Bearings are relative to the heading
    (counter-clockwise); sector j is centred at ``first_centre`` + j * 2 pi / n_sectors (radians).
    Exact occlusion between the two cylinders.
    """
    width = 2.0 * math.pi / n_sectors
    for j in range(2 * n_sectors):
        out[first + j] = 0.0
    # Centre bearing, half-width and distance of red (index 0) and blue (1).
    ex0, ey0 = rx - x, ry - y
    ex1, ey1 = bx - x, by - y
    d0 = math.sqrt(ex0 * ex0 + ey0 * ey0)
    d1 = math.sqrt(ex1 * ex1 + ey1 * ey1)
    vis0 = d0 > red_r and (camera_range <= 0.0 or d0 <= camera_range)
    vis1 = d1 > blue_r and (camera_range <= 0.0 or d1 <= camera_range)
    # Relative bearings in [-pi, pi]: atan2 of the direction in the robot's frame.
    b0 = atan2(c * ey0 - s * ex0, c * ex0 + s * ey0)
    b1 = atan2(c * ey1 - s * ex1, c * ex1 + s * ey1)
    h0 = asin(red_r / d0) if vis0 else 0.0
    h1 = asin(blue_r / d1) if vis1 else 0.0
    # Sector coordinates: u = (bearing - first_centre) / width + 1/2, sector j = [j, j + 1).
    shift = 0.5 - first_centre / width
    # Blue's centre bearing unwrapped next to red's, so the two intervals compare directly.
    b1u = b0 + wrap_angle(b1 - b0)
    lo0, hi0 = b0 - h0, b0 + h0
    lo1, hi1 = b1u - h1, b1u + h1
    overlap_lo = max(lo0, lo1)
    overlap_hi = min(hi0, hi1)
    if vis0 and vis1 and overlap_hi > overlap_lo:
        mid = 0.5 * (overlap_lo + overlap_hi)
        red_front = _ray_hit(d0, mid - b0, red_r) <= _ray_hit(d1, mid - b1u, blue_r)
        if red_front:
            add_interval(out, first, lo0 / width + shift, hi0 / width + shift, n_sectors)
            base = first + n_sectors
            add_interval(out, base, lo1 / width + shift, min(hi1, lo0) / width + shift, n_sectors)
            add_interval(out, base, max(lo1, hi0) / width + shift, hi1 / width + shift, n_sectors)
        else:
            add_interval(out, first + n_sectors, lo1 / width + shift, hi1 / width + shift, n_sectors)
            add_interval(out, first, lo0 / width + shift, min(hi0, lo1) / width + shift, n_sectors)
            add_interval(out, first, max(lo0, hi1) / width + shift, hi0 / width + shift, n_sectors)
    else:
        if vis0:
            add_interval(out, first, lo0 / width + shift, hi0 / width + shift, n_sectors)
        if vis1:
            add_interval(out, first + n_sectors, lo1 / width + shift, hi1 / width + shift, n_sectors)
    for j in range(2 * n_sectors):
        out[first + j] = min(out[first + j], 1.0)
