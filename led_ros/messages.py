"""Conversions between the core's numpy arrays and the ROS messages of the node graph.

The message layer: below both ``led_ros.nodes`` (which publish these messages) and
``led_ros.bags`` (which records and reads them), so recording never imports a node module.
Nothing here creates a node or touches the ROS graph, and no function has side effects beyond
rewriting a message passed as ``out=``; all are tested on their own (``test/test_nodes.py``).  The
layouts, units, frames, topic names and QoS are those documented in ``msg_docs/topics.md``; this
module is their single implementation.

Conventions (REP-103): metres, radians, seconds; heading counter-clockwise from +x.

* Time.  The sim keeps its clock in integer nanoseconds.  Step ``k`` of an episode is stamped
  ``start + k * dt`` where ``start`` is the stamp of the episode's step-0 observation, so
  ``k = (stamp - start) / dt`` exactly (``step_from_stamp``).
* Wheels and twists.  ``v = (v_l + v_r) / 2``, ``w = (v_r - v_l) / axle``; the inverse is
  ``v_l = v - w * axle / 2``, ``v_r = v + w * axle / 2``, each clipped to +-max_wheel_speed.
* IR as ``sensor_msgs/LaserScan``.  The network's IR inputs in [0, 1] are the ``intensities``,
  beam i = sensor i of the world; ``ranges`` are the true distance from the robot's centre along
  each beam to the first surface, +Inf where that is beyond ``range_max`` (REP-117's "no return").
  ``intensities`` is float32 on the wire, so a reading crosses the graph rounded to float32
  (relative error <= 6e-8).
"""

from __future__ import annotations

import array
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Quaternion, TransformStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

__all__ = [
    "BASE_FRAME",
    "ODOM_FRAME",
    "IRRingLayout",
    "MalformedMessage",
    "ObservationAssembler",
    "ObservationLayout",
    "QOS_CLOCK",
    "QOS_LATCHED",
    "QOS_STREAM",
    "QOS_TF",
    "RESULT_STATUS_NAME",
    "SERVICE_END",
    "SERVICE_RESET",
    "SERVICE_STATUS",
    "TOPIC_CLOCK",
    "TOPIC_CMD_VEL",
    "TOPIC_IR",
    "TOPIC_MARKERS",
    "TOPIC_ODOM",
    "TOPIC_RESULT",
    "TOPIC_TEACHING",
    "TOPIC_TF",
    "TopicQos",
    "ScanLayout",
    "arena_markers",
    "clock_msg",
    "dt_ns",
    "ir_from_scan",
    "ir_ring_scan_layout",
    "ir_scan",
    "ns_from_time",
    "odom_transform",
    "odometry",
    "pose_from_odometry",
    "result_fields",
    "result_from_msg",
    "result_json",
    "result_msg",
    "result_start_ns",
    "scan_layout",
    "step_from_stamp",
    "stamp_for_step",
    "time_from_ns",
    "twist_from_msg",
    "twist_msg",
    "twist_stamped",
    "twist_to_wheels",
    "wheels_to_twist",
    "yaw_from_quaternion",
]

BASE_FRAME = "base_link"
ODOM_FRAME = "odom"
_NS = 1_000_000_000


class MalformedMessage(ValueError):
    """A received message that cannot be used: wrong size, NaN or out-of-range values."""


# --- Time ------------------------------------------------------------------------------------


def dt_ns(dt: float) -> int:
    """A control period (s) in integer nanoseconds (0.05 s -> 50_000_000)."""
    ns = round(dt * _NS)
    if ns <= 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    return ns


def time_from_ns(ns: int) -> Time:
    """builtin_interfaces/Time of a non-negative time in nanoseconds."""
    if ns < 0:
        raise ValueError(f"time must be >= 0 ns, got {ns}")
    sec, nanosec = divmod(int(ns), _NS)
    return Time(sec=sec, nanosec=nanosec)


def ns_from_time(stamp: Time) -> int:
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def stamp_for_step(start_ns: int, step: int, dt: float) -> Time:
    """The stamp of step ``step`` of an episode whose step 0 is stamped ``start_ns``."""
    return time_from_ns(start_ns + step * dt_ns(dt))


def step_from_stamp(stamp: Time | int, start: Time | int, dt: float) -> int:
    """The step index of a message stamped ``stamp`` in the episode whose step 0 is ``start``.

    ``start`` is the stamp of the episode's first observation (also ``start_stamp`` in the reset
    response and in the episode result).  Raises ValueError for a stamp off the episode's grid.
    """
    t = stamp if isinstance(stamp, int) else ns_from_time(stamp)
    t0 = start if isinstance(start, int) else ns_from_time(start)
    step, rest = divmod(t - t0, dt_ns(dt))
    if rest or step < 0:
        raise ValueError(f"stamp {t} ns is not a step of the episode starting at {t0} ns")
    return step


def clock_msg(ns: int) -> Clock:
    return Clock(clock=time_from_ns(ns))


# --- Wheels and twists -----------------------------------------------------------------------


def twist_to_wheels(linear_x: float, angular_z: float, axle: float, max_wheel_speed: float) -> tuple[float, float]:
    """(left, right) wheel speeds (m/s) of a body twist, each clipped to +-max_wheel_speed.

    ``v_l = v - w * axle / 2``, ``v_r = v + w * axle / 2``; raises MalformedMessage for a
    non-finite input.
    """
    v, w = float(linear_x), float(angular_z)
    if not (math.isfinite(v) and math.isfinite(w)):
        raise MalformedMessage(f"twist has non-finite values (linear.x={v}, angular.z={w})")
    half = w * axle / 2.0
    return (min(max(v - half, -max_wheel_speed), max_wheel_speed),
            min(max(v + half, -max_wheel_speed), max_wheel_speed))


def wheels_to_twist(v_left: float, v_right: float, axle: float) -> tuple[float, float]:
    """(linear.x m/s, angular.z rad/s) of wheel speeds; the rule of ``led_ros.worlds.drive``."""
    v_left, v_right = float(v_left), float(v_right)
    return 0.5 * (v_left + v_right), (v_right - v_left) / axle


def twist_msg(linear_x: float, angular_z: float, out: Twist | None = None) -> Twist:
    """A Twist of the forward and yaw speeds; with ``out``, a Twist this function made earlier,
    only its two speeds are rewritten (a lockstep controller reuses one message: a new Twist and
    its two Vector3s cost more than the publish)."""
    msg = Twist() if out is None else out
    msg.linear.x = float(linear_x)
    msg.angular.z = float(angular_z)
    return msg


def twist_stamped(linear_x: float, angular_z: float, stamp: Time, frame_id: str = BASE_FRAME) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.twist.linear.x = float(linear_x)
    msg.twist.angular.z = float(angular_z)
    return msg


def twist_from_msg(msg: Twist) -> tuple[float, float]:
    """(linear.x, angular.z) of a Twist; MalformedMessage if any field is NaN or infinite.

    A differential drive cannot follow the other four components; they are ignored.
    """
    values = (msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z)
    if not all(math.isfinite(v) for v in values):
        raise MalformedMessage(f"twist has non-finite values {values}")
    return float(msg.linear.x), float(msg.angular.z)


# --- IR as LaserScan --------------------------------------------------------------------------


@dataclass(frozen=True)
class ScanLayout:
    """How a task's IR sensors map onto a LaserScan: beam i is sensor i.

    Angles in rad in ``base_link``; ``range_max`` (m, from base_link's origin) is how far from the
    robot's centre an object can still be sensed; ``scan_time`` is the control period.
    """

    n: int
    angle_min: float
    angle_increment: float
    angle_max: float
    range_max: float
    scan_time: float


def scan_layout(angles_deg: Sequence[float], range_max: float, scan_time: float) -> ScanLayout:
    """The layout of sensors at evenly spaced ``angles_deg`` (listed in sensor order)."""
    angles = [math.radians(a) for a in angles_deg]
    if not angles:
        raise ValueError("a scan needs at least one sensor")
    step = angles[1] - angles[0] if len(angles) > 1 else 0.0
    if any(abs(b - a - step) > 1e-9 for a, b in zip(angles, angles[1:])):
        raise ValueError(f"sensor angles {tuple(angles_deg)} are not evenly spaced: not a LaserScan")
    return ScanLayout(len(angles), angles[0], step, angles[-1], float(range_max), float(scan_time))


def ir_scan(ir: np.ndarray, layout: ScanLayout, stamp: Time, frame_id: str = BASE_FRAME,
            out: LaserScan | None = None, ranges: np.ndarray | None = None) -> LaserScan:
    """A LaserScan carrying the readings ``ir`` (n,) in [0, 1] as intensities.

    ``ranges`` (n,): the true distance (m) from the frame's origin along each beam, +Inf for no
    return within ``range_max`` (REP-117); None: NaN, not measured.  With ``out``, a scan this
    function made earlier for the same layout and frame, only its stamp, ranges and intensities are
    rewritten and ``out`` is returned (the sim reuses one message per topic: building a message
    field by field costs more than publishing it).
    """
    beams = array.array("f", [math.nan] * layout.n) if ranges is None else array.array(
        "f", np.asarray(ranges, dtype=np.float64).tolist())
    if out is not None:
        out.header.stamp = stamp
        out.ranges = beams
        out.intensities = array.array("f", np.asarray(ir, dtype=np.float64).tolist())
        return out
    msg = LaserScan()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.angle_min = layout.angle_min
    msg.angle_max = layout.angle_max
    msg.angle_increment = layout.angle_increment
    msg.time_increment = 0.0
    msg.scan_time = layout.scan_time
    msg.range_min = 0.0
    msg.range_max = layout.range_max
    msg.ranges = beams
    msg.intensities = array.array("f", np.asarray(ir, dtype=np.float64).tolist())
    return msg


def ir_from_scan(msg: LaserScan, n: int) -> np.ndarray:
    """(n,) float64 readings from a LaserScan's intensities; MalformedMessage if unusable.

    Unusable: not exactly ``n`` intensities, or any of them NaN, infinite or outside [0, 1].
    """
    raw = msg.intensities
    values = (np.frombuffer(raw, dtype=np.float32) if isinstance(raw, array.array) and raw.typecode == "f"
              else np.asarray(raw, dtype=np.float32)).astype(np.float64)
    if values.shape != (n,):
        raise MalformedMessage(f"scan has {values.size} intensities, expected {n}")
    if not ((values >= 0.0) & (values <= 1.0)).all():  # NaN fails both comparisons
        if not np.all(np.isfinite(values)):
            raise MalformedMessage("scan intensities contain NaN or infinite values")
        raise MalformedMessage("scan intensities must lie in [0, 1]")
    return values


class ObservationAssembler:
    """Joins the scans of one stamp into a network's input vector.

    ``scans``: (topic, size) of each LaserScan the inputs arrive on, in input order (one scan,
    ``ir``, for exploration; ``ir``, ``camera/red`` and ``camera/blue`` for positioning).  ``add``
    returns (stamp ns, inputs) once every scan of that stamp has arrived, else None; at most
    ``max_pending`` incomplete stamps are kept (the oldest go first).
    """

    def __init__(self, scans: Sequence[tuple[str, int]], max_pending: int = 32) -> None:
        self.scans = tuple((str(topic), int(size)) for topic, size in scans)
        self.topics = tuple(topic for topic, _ in self.scans)
        self._sizes = dict(self.scans)
        self._max_pending = int(max_pending)
        self._pending: dict[int, dict[str, np.ndarray]] = {}

    def add(self, topic: str, msg: LaserScan) -> tuple[int, np.ndarray] | None:
        """The complete observation this scan finishes, if any; MalformedMessage for an unusable scan."""
        values = ir_from_scan(msg, self._sizes[topic])
        stamp = ns_from_time(msg.header.stamp)
        if len(self.scans) == 1:
            return stamp, values
        parts = self._pending.setdefault(stamp, {})
        parts[topic] = values
        while len(self._pending) > self._max_pending:
            del self._pending[min(self._pending)]
        if len(parts) < len(self.scans):
            return None
        del self._pending[stamp]
        return stamp, np.concatenate([parts[t] for t in self.topics])

    def forget_until(self, stamp: int) -> None:
        """Drop the incomplete observations stamped ``stamp`` ns or earlier (answered or stale)."""
        for old in [k for k in self._pending if k <= stamp]:
            del self._pending[old]


# --- Odometry ---------------------------------------------------------------------------------


def yaw_from_quaternion(q: Quaternion) -> float:
    """Yaw in (-pi, pi] of a quaternion (any rotation; roll and pitch are ignored)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


# Covariances of odom, row-major 6 x 6 over (x, y, z, roll, pitch, yaw): small, for an exact
# simulator (robot_localization and nav2 reject zeros).  Std 1 mm and 1 mrad in the plane; the
# planar z, roll and pitch are known to far better.
PLANAR_VARIANCE = 1e-6
OFF_PLANE_VARIANCE = 1e-9
ODOM_COVARIANCE = tuple(
    (PLANAR_VARIANCE if i in (0, 1, 5) else OFF_PLANE_VARIANCE) if i == j else 0.0 for i in range(6) for j in range(6))


def odometry(pose: Sequence[float], linear_x: float, angular_z: float, stamp: Time,
             out: Odometry | None = None) -> Odometry:
    """Odometry of the robot at ``pose`` (x, y, heading) moving with the given body twist.

    With ``out``, an Odometry this function made earlier, its fields are rewritten in place and
    ``out`` is returned.
    """
    msg = out
    if msg is None:
        msg = Odometry()
        msg.header.frame_id = ODOM_FRAME
        msg.child_frame_id = BASE_FRAME
        msg.pose.covariance = list(ODOM_COVARIANCE)
        msg.twist.covariance = list(ODOM_COVARIANCE)
    msg.header.stamp = stamp
    p = msg.pose.pose
    p.position.x = float(pose[0])
    p.position.y = float(pose[1])
    _set_yaw(p.orientation, pose[2])
    msg.twist.twist.linear.x = float(linear_x)
    msg.twist.twist.angular.z = float(angular_z)
    return msg


def odom_transform(pose: Sequence[float], stamp: Time, out: TransformStamped | None = None) -> TransformStamped:
    """The transform ``odom`` -> ``base_link`` (REP-105) of the robot at ``pose`` (x, y, heading):
    the pose ``odometry`` gives, as the sim broadcasts it on ``tf``.  A point p of base_link is
    R(heading) p + (x, y, 0) in odom.  With ``out``, a transform this function made earlier, its
    stamp and pose are rewritten in place and ``out`` is returned.
    """
    msg = out
    if msg is None:
        msg = TransformStamped()
        msg.header.frame_id = ODOM_FRAME
        msg.child_frame_id = BASE_FRAME
    msg.header.stamp = stamp
    msg.transform.translation.x = float(pose[0])
    msg.transform.translation.y = float(pose[1])
    _set_yaw(msg.transform.rotation, pose[2])
    return msg


def _set_yaw(q: Quaternion, yaw: float) -> None:
    """Make ``q`` the rotation by ``yaw`` about z: (0, 0, sin(yaw/2), cos(yaw/2)), the yaw wrapped to
    [-pi, pi] so that w >= 0 (one quaternion per heading, on odom and tf alike)."""
    half = 0.5 * math.remainder(float(yaw), 2.0 * math.pi)
    q.z = math.sin(half)
    q.w = math.cos(half)


def pose_from_odometry(msg: Odometry) -> np.ndarray:
    """(3,) x, y (m) and yaw in (-pi, pi] of an Odometry; MalformedMessage if non-finite."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    values = (p.x, p.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise MalformedMessage("odometry pose contains NaN or infinite values")
    return np.array([p.x, p.y, yaw_from_quaternion(q)])


# --- Markers ----------------------------------------------------------------------------------

_WALL_COLOUR = ColorRGBA(r=0.6, g=0.6, b=0.6, a=1.0)
_CYLINDER_COLOUR = ColorRGBA(r=0.8, g=0.5, b=0.2, a=1.0)


def arena_markers(arena_size: float, cylinders: np.ndarray, cylinder_radius: float, stamp: Time,
                  cylinder_height: float = 0.05, wall_width: float = 0.005) -> MarkerArray:
    """The arena in ``odom``: a DELETEALL, then the walls and one CYLINDER per cylinder.

    Namespace ``walls`` id 0: a closed LINE_STRIP on the border of [0, arena_size]^2.  Namespace
    ``cylinders`` id i: cylinder i, centred at its (x, y) and half its height above z = 0.
    """
    out = MarkerArray()
    clear = Marker()
    clear.header.stamp = stamp
    clear.header.frame_id = ODOM_FRAME
    clear.action = Marker.DELETEALL
    out.markers.append(clear)
    walls = Marker()
    walls.header.stamp = stamp
    walls.header.frame_id = ODOM_FRAME
    walls.ns, walls.id = "walls", 0
    walls.type, walls.action = Marker.LINE_STRIP, Marker.ADD
    walls.pose.orientation.w = 1.0
    walls.scale.x = wall_width
    walls.color = _WALL_COLOUR
    s = float(arena_size)
    walls.points = [Point(x=x, y=y, z=0.0) for x, y in ((0.0, 0.0), (s, 0.0), (s, s), (0.0, s), (0.0, 0.0))]
    out.markers.append(walls)
    for i, (cx, cy) in enumerate(np.asarray(cylinders, dtype=float).reshape(-1, 2)):
        m = Marker()
        m.header.stamp = stamp
        m.header.frame_id = ODOM_FRAME
        m.ns, m.id = "cylinders", i
        m.type, m.action = Marker.CYLINDER, Marker.ADD
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(cx), float(cy), cylinder_height / 2
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = 2.0 * float(cylinder_radius)
        m.scale.z = cylinder_height
        m.color = _CYLINDER_COLOUR
        out.markers.append(m)
    return out


# --- A task's observation layout -----------------------------------------------------------------


class ObservationLayout:
    """How a task's observations and arena become messages: the sim node's and the recordings'.

    A task's ``ros_layout`` (``led_ros.tasks.definition``) subclasses it and sets ``scans``: the
    LaserScans an observation is published as, in input order, as (topic, ScanLayout, columns of
    the observation).  The ``ir`` scan's ranges are the true distance along each beam to the first
    wall or cylinder (+Inf beyond ``range_max``); other scans get theirs from ``scan_ranges``.
    """

    scans: list[tuple[str, ScanLayout, slice]]

    def __init__(self, world: Any) -> None:
        self.world = world

    def cylinder_radii(self, cylinders: np.ndarray) -> list[float]:
        return [float(self.world.cylinder_radius)] * len(cylinders)

    def scan_ranges(self, topic: str, inputs: np.ndarray, x: float, y: float, cylinders: np.ndarray,
                    radii: list[float]) -> np.ndarray:
        raise ValueError(f"{type(self).__name__} has no ranges for its scan {topic!r}")

    def ranges(self, observation: np.ndarray, pose: np.ndarray, cylinders: np.ndarray) -> list[np.ndarray]:
        """Each scan's ``ranges`` (in ``scans`` order) for the robot at ``pose`` among ``cylinders``."""
        from led_ros.worlds.rays import ray_distances

        x, y, heading = (float(v) for v in pose)
        radii = self.cylinder_radii(cylinders)
        out = []
        for topic, layout, columns in self.scans:
            if topic == TOPIC_IR:
                angles = heading + layout.angle_min + layout.angle_increment * np.arange(layout.n)
                d = ray_distances(x, y, angles, self.world.arena_size, cylinders, radii)
                out.append(np.where(d <= layout.range_max, d, np.inf))
            else:
                out.append(self.scan_ranges(topic, np.asarray(observation[columns]), x, y, cylinders, radii))
        return out

    def markers(self, cylinders: np.ndarray, stamp: Time) -> MarkerArray:
        return arena_markers(self.world.arena_size, cylinders, self.world.cylinder_radius, stamp)

    def scan_sizes(self) -> list[tuple[str, int]]:
        """(topic, size) of each scan, in input order."""
        return [(topic, columns.stop - columns.start) for topic, _layout, columns in self.scans]


class IRRingLayout(ObservationLayout):
    """A Khepera arena task's observation: one LaserScan, ``ir``, of the robot's IR ring
    (``led_ros.worlds.arena.KheperaArenaConfig``)."""

    def __init__(self, world: Any) -> None:
        super().__init__(world)
        self.scans = [(TOPIC_IR, ir_ring_scan_layout(world), slice(0, world.n_sensors))]


def ir_ring_scan_layout(world: Any) -> ScanLayout:
    """The IR ring's beams at ``world.ir_angles_deg`` (the Khepera's: +60 deg down to -60 deg).

    ``range_max`` is the robot radius plus the IR model's longest reach (walls, 40 mm from the
    body), since LaserScan ranges are measured from the frame's origin, the robot's centre.
    """
    reach = max(world.ir.range_m(0), world.ir.range_m(1))
    return scan_layout(world.ir_angles_deg, world.robot_radius + reach, world.dt)


# --- Episode results --------------------------------------------------------------------------


def result_fields(*, task: str, trial_seed: int, trial: int, fitness: float, steps: int, reason: str,
                  start_ns: int) -> dict[str, Any]:
    """An episode's result as a dict (see msg_docs/topics.md, ``episode/result``): what the result
    message carries, and the JSON of the sim's Trigger responses."""
    return {"task": task, "trial_seed": int(trial_seed), "trial": int(trial), "fitness": float(fitness),
            "steps": int(steps), "reason": reason,
            "start_stamp": {"sec": int(start_ns // _NS), "nanosec": int(start_ns % _NS)}}


def result_json(result: dict[str, Any]) -> str:
    return json.dumps(result)


# The typed keys of a result; any other key (a recording's ``protocol``) is carried as a string.
_RESULT_KEYS: dict[str, type] = {"task": str, "trial_seed": int, "trial": int, "fitness": float, "steps": int,
                                 "reason": str}
RESULT_STATUS_NAME = "episode result"


def result_msg(result: dict[str, Any], end_ns: int) -> DiagnosticArray:
    """``episode/result``: a DiagnosticArray stamped ``end_ns`` (the episode's last state) with one
    status whose key-values are the result's fields, ``start_stamp`` as ``start_sec`` and
    ``start_nanosec``.  Numbers are written so they read back exactly (``repr`` of a float)."""
    values = [KeyValue(key=key, value=repr(value) if isinstance(value, float) else str(value))
              for key, value in result.items() if key != "start_stamp"]
    start = result["start_stamp"]
    values += [KeyValue(key="start_sec", value=str(start["sec"])),
               KeyValue(key="start_nanosec", value=str(start["nanosec"]))]
    status = DiagnosticStatus(level=DiagnosticStatus.OK, name=RESULT_STATUS_NAME, message=str(result["reason"]),
                              hardware_id=str(result["task"]), values=values)
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = time_from_ns(end_ns)
    return msg


def result_from_msg(msg: DiagnosticArray) -> dict[str, Any]:
    """The result dict of an ``episode/result`` message (as ``result_fields`` makes it, plus any other
    key as a string); MalformedMessage if it is not one."""
    statuses = [s for s in msg.status if s.name == RESULT_STATUS_NAME]
    if len(statuses) != 1:
        raise MalformedMessage(f"an episode result has one status named {RESULT_STATUS_NAME!r}, "
                               f"got {[s.name for s in msg.status]}")
    raw = {kv.key: kv.value for kv in statuses[0].values}
    try:
        result: dict[str, Any] = {key: kind(raw[key]) for key, kind in _RESULT_KEYS.items()}
        result["start_stamp"] = {"sec": int(raw["start_sec"]), "nanosec": int(raw["start_nanosec"])}
    except KeyError as missing:
        raise MalformedMessage(f"an episode result without its {missing} value") from None
    except ValueError as error:
        raise MalformedMessage(f"an episode result with a bad value: {error}") from None
    result.update({k: v for k, v in raw.items() if k not in result and k not in ("start_sec", "start_nanosec")})
    return result


def result_start_ns(result: dict[str, Any]) -> int:
    """The stamp (ns) of the episode's step 0, by which a result is matched to its episode."""
    return result["start_stamp"]["sec"] * _NS + result["start_stamp"]["nanosec"]


# --- Topic names and QoS ------------------------------------------------------------------------
# Relative names (a namespace moves the whole graph), except /clock.

TOPIC_IR = "ir"
TOPIC_ODOM = "odom"
TOPIC_CMD_VEL = "cmd_vel"
TOPIC_MARKERS = "markers"
TOPIC_CLOCK = "/clock"
TOPIC_TEACHING = "teaching_input"
TOPIC_RESULT = "episode/result"
# odom -> base_link, stamped like odom.  Relative, as every topic here: "/tf" in the root namespace,
# where tf2 listens, and a graph of its own in a namespace (msg_docs/topics.md, TF).
TOPIC_TF = "tf"
# The topics the sim publishes for an episode's final state too (it has no observation to answer):
# the rest end one step earlier, at the episode's last step.
FINAL_STATE_TOPICS = (TOPIC_CLOCK, TOPIC_ODOM, TOPIC_TF)
SERVICE_RESET = "reset"
SERVICE_END = "end_episode"
SERVICE_STATUS = "episode_status"

@dataclass(frozen=True)
class TopicQos:
    """A topic's QoS, keep-last ``depth``: what nodes build their rclpy profiles from
    (``led_ros.nodes.qos``) and recordings store as the publishers' offered QoS."""

    reliable: bool
    transient_local: bool
    depth: int


# Sensors, odometry, commands, teaching inputs and results: reliable, volatile, keep-last 1000.  The
# depth is the writers' too: a subscriber that falls behind (a recorder descheduled on a loaded
# machine) gets what it missed resent, up to 1000 messages, where keep-last 10 lost them.
QOS_STREAM = TopicQos(reliable=True, transient_local=False, depth=1000)
# Markers: reliable, transient-local, keep-last 1, so a late subscriber still gets the arena.
QOS_LATCHED = TopicQos(reliable=True, transient_local=True, depth=1)
# /clock: the profile rclpy's TimeSource subscribes with (best-effort, keep-last 1).
QOS_CLOCK = TopicQos(reliable=False, transient_local=False, depth=1)
# tf: the profile of tf2_ros's TransformBroadcaster (DynamicBroadcasterQoS: reliable, volatile, keep-last 100).
QOS_TF = TopicQos(reliable=True, transient_local=False, depth=100)
