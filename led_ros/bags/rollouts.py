"""Rollouts of the fast or pymunk engine written as recordings of the node graph, without DDS.

A recording made here holds what ``ros2 bag record`` (or the ``record`` node) captures from a
lockstep sim driven by the same controller on the same trials: the same topics and types, built by
the same functions (``led_ros.messages``), in the order the graph publishes them, stamped the
same way (step k of an episode at ``start + k * 50 ms``, the first episode starting at 0 and each
next one a control period after the previous episode's last step), with the same frames and
offered QoS.  Per episode of n steps:

* ``markers`` at step 0 (the arena, transient-local);
* for k = 0 .. n-1: ``ir`` (and, for positioning, ``camera/red`` and ``camera/blue``), ``/clock``,
  ``odom`` of state k, then ``cmd_vel`` (the controller's command) and ``teaching_input`` (the
  demonstrator's action at state k);
* after the last step: ``/clock`` and ``odom`` of state n, then ``episode/result``.

``log_time`` = ``publish_time`` = the message's sim time (its header stamp; for ``cmd_vel`` the
stamp of the observation it answers; for ``episode/result`` the time of the final state).

Positioning has no sim node yet; its recordings use the exploration graph's topics plus two camera
scans, as ``msg_docs/recording.md`` documents.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from led_ros.bags.writer import BagWriter, check_target, graph_offered_qos
from led_ros.config import PAIRINGS
from led_ros.core.network import NetworkShape, forward

__all__ = ["Demonstrations", "EpisodeRecord", "demonstration_pairs", "episodes_from_pymunk", "episodes_from_rollout",
           "topic_names", "write_episodes"]

@dataclass(frozen=True)
class EpisodeRecord:
    """One trial as the graph would have run it.

    inputs: (n, I) the network inputs at states 0 .. n-1; commands: (n, 2) the wheel speeds the
    controller commanded (m/s); speeds: (n, 2) the speeds applied (after clipping and motor noise);
    teaching: (n, 2) the demonstrator's speeds at each state; poses: (n + 1, 3); cylinders: the
    trial's cylinder centres; fitness; terminated (the task's terminal state, not the step limit).
    """

    trial: int
    inputs: np.ndarray
    commands: np.ndarray
    speeds: np.ndarray
    teaching: np.ndarray
    poses: np.ndarray
    cylinders: np.ndarray
    fitness: float
    terminated: bool

    @property
    def steps(self) -> int:
        return int(self.inputs.shape[0])


def _commands(inputs: np.ndarray, teaching: np.ndarray, params: np.ndarray | None, shape: NetworkShape | None,
              v_max: float) -> np.ndarray:
    """What the driver commanded: the demonstrator's action, or the network's (numpy reference)."""
    if params is None:
        return np.array(teaching, dtype=float)
    if len(inputs) == 0:
        return np.zeros((0, 2))
    if shape is None:
        raise ValueError("a network needs its NetworkShape")
    out = forward(shape, params, inputs)
    return (2.0 * out - 1.0) * v_max


def episodes_from_rollout(world: Any, trials: Any, rollout: Any, params: np.ndarray | None = None,
                          shape: NetworkShape | None = None, first: int = 0) -> list[EpisodeRecord]:
    """The episodes of a fast-engine ``Rollout`` (either task); ``params`` None: the demonstrator drove."""
    episodes = []
    steps = getattr(rollout, "steps", None)
    terminated = getattr(rollout, "terminated", None)
    for t in range(len(trials)):
        n = int(steps[t]) if steps is not None else rollout.ir.shape[1]
        inputs = rollout.ir[t, :n]
        episodes.append(EpisodeRecord(
            first + t, inputs, _commands(inputs, rollout.teaching[t, :n], params, shape, world.max_wheel_speed),
            rollout.speeds[t, :n], rollout.teaching[t, :n], rollout.poses[t, :n + 1],
            np.asarray(trials.cylinders[t], dtype=float), float(rollout.fitness[t]),
            bool(terminated[t]) if terminated is not None else False))
    return episodes


def episodes_from_pymunk(world: Any, trials: Any, episodes: Sequence[Any], params: np.ndarray | None = None,
                         shape: NetworkShape | None = None, first: int = 0) -> list[EpisodeRecord]:
    """The episodes of pymunk ``run_episode`` results (either task)."""
    out = []
    for t, e in enumerate(episodes):
        out.append(EpisodeRecord(
            first + t, e.ir, _commands(e.ir, e.teaching, params, shape, world.max_wheel_speed), e.speeds,
            e.teaching, e.poses, np.asarray(trials.cylinders[t], dtype=float), float(e.fitness),
            bool(getattr(e, "terminated", False))))
    return out


# --- Topics ---------------------------------------------------------------------------------

def _resolve(name: str, namespace: str) -> str:
    if name.startswith("/"):
        return name
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


def _layout(task: str, world: Any) -> Any:
    from led_ros.tasks import get_task

    return get_task(task).ros_layout(world)


def topic_names(scans: Sequence[str], namespace: str = "/", teaching: bool = True) -> dict[str, str]:
    """{graph name: recorded topic} of a recording whose observation is the LaserScans ``scans``
    (``ir`` -> ``/ir``, ``/clock`` stays)."""
    from led_ros import messages as m

    names = [m.TOPIC_MARKERS, *scans]
    names += [m.TOPIC_CLOCK, m.TOPIC_ODOM, m.TOPIC_CMD_VEL]
    if teaching:
        names.append(m.TOPIC_TEACHING)
    names.append(m.TOPIC_RESULT)
    return {name: _resolve(name, namespace) for name in names}


def _topic_types(scans: Sequence[str]) -> dict[str, tuple[str, Any]]:
    """{graph name: (type, QoS)} of a recording whose observation is the LaserScans ``scans``."""
    from led_ros import messages as m

    stream, latched, clock = m.QOS_STREAM, m.QOS_LATCHED, m.QOS_CLOCK
    return {
        m.TOPIC_MARKERS: ("visualization_msgs/msg/MarkerArray", latched),
        **{scan: ("sensor_msgs/msg/LaserScan", stream) for scan in scans},
        m.TOPIC_CLOCK: ("rosgraph_msgs/msg/Clock", clock),
        m.TOPIC_ODOM: ("nav_msgs/msg/Odometry", stream),
        m.TOPIC_CMD_VEL: ("geometry_msgs/msg/Twist", stream),
        m.TOPIC_TEACHING: ("geometry_msgs/msg/TwistStamped", stream),
        m.TOPIC_RESULT: ("diagnostic_msgs/msg/DiagnosticArray", stream),
    }


# --- Writing --------------------------------------------------------------------------------

def _pair(speeds: np.ndarray) -> tuple[float, float]:
    """A (2,) row of wheel speeds as the two numbers wheels_to_twist takes."""
    left, right = speeds
    return left, right


def write_episodes(target: Path | str, task: str, world: Any, episodes: Sequence[EpisodeRecord], *,
                   trial_seed: int, protocol: str = "random", namespace: str = "/", teaching: bool = True,
                   start_ns: int = 0, force: bool = False) -> Path:
    """Write ``episodes`` as one recording of the graph running them one after the other.

    Returns the bag directory.  UsageError if the target exists (unless ``force``).
    """
    from led_ros import messages as m

    check_target(target, force)
    layout = _layout(task, world)
    scan_topics = [topic for topic, _ in layout.scan_sizes()]
    names = topic_names(scan_topics, namespace, teaching)
    types = _topic_types(scan_topics)
    dt = m.dt_ns(world.dt)
    axle = float(world.axle)
    with BagWriter(target, force=force) as bag:
        for name, topic in names.items():
            type_name, qos = types[name]
            bag.add_topic(topic, type_name, [graph_offered_qos(qos)])
        start = int(start_ns)
        scans: dict[str, Any] = {}
        odom = None
        for episode in episodes:
            n = episode.steps
            bag.write(names[m.TOPIC_MARKERS], layout.markers(episode.cylinders, m.time_from_ns(start)), start)
            for k in range(n + 1):
                t = start + k * dt
                stamp = m.time_from_ns(t)
                if k < n:
                    ranges = layout.ranges(episode.inputs[k], episode.poses[k], episode.cylinders)
                    for (name, scan_layout, columns), beams in zip(layout.scans, ranges):
                        scans[name] = m.ir_scan(episode.inputs[k, columns], scan_layout, stamp, out=scans.get(name),
                                                ranges=beams)
                        bag.write(names[name], scans[name], t)
                bag.write(names[m.TOPIC_CLOCK], m.clock_msg(t), t)
                twist = (0.0, 0.0) if k == 0 else m.wheels_to_twist(*_pair(episode.speeds[k - 1]), axle)
                odom = m.odometry(episode.poses[k], twist[0], twist[1], stamp, out=odom)
                bag.write(names[m.TOPIC_ODOM], odom, t)
                if k < n:
                    command = m.twist_msg(*m.wheels_to_twist(*_pair(episode.commands[k]), axle))
                    bag.write(names[m.TOPIC_CMD_VEL], command, t)
                    if teaching:
                        v, w = m.wheels_to_twist(*_pair(episode.teaching[k]), axle)
                        bag.write(names[m.TOPIC_TEACHING], m.twist_stamped(v, w, stamp), t)
            end = start + n * dt
            result = m.result_fields(task=task, trial_seed=trial_seed, trial=episode.trial, fitness=episode.fitness,
                                     steps=n, reason="terminated" if episode.terminated else "truncated",
                                     start_ns=start)
            if protocol != "random":
                result["protocol"] = protocol
            bag.write(names[m.TOPIC_RESULT], m.result_msg(result, end), end)
            start = end + dt
    return bag.directory


# --- Recorded demonstrations -----------------------------------------------------------------

@dataclass(frozen=True)
class Demonstrations:
    """(network input, teaching target) pairs read from a recording, grouped by episode.

    inputs[e]: (n_e, I) float64; targets[e]: (n_e, 2), the commanded wheel speeds as teaching
    inputs in [0, 1] (``(v / v_max + 1) / 2``); notes: lines worth telling the user; warnings:
    lines the user must see, however quiet the log (a recording recovered from a cut-short file).
    """

    path: str
    inputs: tuple[np.ndarray, ...]
    targets: tuple[np.ndarray, ...]
    notes: tuple[str, ...]
    warnings: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return int(sum(len(x) for x in self.inputs))

    @property
    def all_inputs(self) -> np.ndarray:
        return np.concatenate(self.inputs)

    @property
    def all_targets(self) -> np.ndarray:
        return np.concatenate(self.targets)


# Fewer pairs than this share of a recording's observations is a recording the pairing cannot read
# (header stamps all 0, a teacher that answered a few states): refused unless the user allows it.
MIN_PAIRED_SHARE = 0.5


def demonstration_pairs(path: Path | str, task: str, world: Any, namespace: str | None = None,
                        pairing: str = "auto", allow_few_pairs: bool = False) -> Demonstrations:
    """The (sensors, teacher's action) pairs of a recording, as network inputs and wheel-speed targets.

    An observation is ``ir`` (for positioning with ``camera/red`` and ``camera/blue`` of the same
    stamp); a republished one (same stamp as the previous one) counts once.  ``pairing`` says what
    it is paired with:

    * ``teaching_input``: the teaching input with the observation's stamp, the teacher's answer to
      that state whoever drove (a learner driving while a teacher comments: DAgger's data);
      observations without one are left out;
    * ``cmd_vel``: the next command in publication order (``publish_time``; ties in file order),
      the driver being the teacher.  In a lockstep recording that is the command answering it; in
      a human teleop recording (realtime sim) the first command given after the robot sensed that
      state.  Observations after the last command are left out;
    * ``auto``: ``teaching_input`` if the recording holds any, else ``cmd_vel``.

    A new episode starts at each ``markers`` array (a reset).  A twist becomes wheel speeds with
    the world's axle, clipped to +-max_wheel_speed as the sim clips them, then teaching targets.
    The notes say which pairing was used; the warnings what was recovered of a file cut short.

    Pairs fewer than ``MIN_PAIRED_SHARE`` of the observations are a BagError saying why, unless
    ``allow_few_pairs`` (then a warning).  Reads no ROS: BagError for anything unusable.
    """
    from led_ros.bags.reader import BagError, open_bag, stamp_ns

    if pairing not in PAIRINGS:
        raise ValueError(f"unknown pairing {pairing!r}; valid: {', '.join(PAIRINGS)}")
    bag = open_bag(path)
    widths = dict(_layout(task, world).scan_sizes())
    scans = list(widths)
    needs = {name: ("sensor_msgs/msg/LaserScan",) for name in scans}
    needs["cmd_vel"] = ("geometry_msgs/msg/Twist",)
    needs["teaching_input"] = ("geometry_msgs/msg/TwistStamped",)
    needs["markers"] = ("visualization_msgs/msg/MarkerArray",)
    topics = bag.require(needs, namespace, optional={"markers", "cmd_vel", "teaching_input"} - {pairing})
    if pairing == "auto":
        taught = "teaching_input" in topics and bag.topics[topics["teaching_input"]].count > 0
        pairing = "teaching_input" if taught else "cmd_vel"
        if pairing == "cmd_vel" and "cmd_vel" not in topics:
            bag.require({"cmd_vel": needs["cmd_vel"]}, namespace)  # the BagError naming what is missing
    kinds = {topic: name for name, topic in topics.items()}
    axle, vmax = float(world.axle), float(world.max_wheel_speed)

    def target(v: float, w: float) -> np.ndarray | None:
        if not (math.isfinite(v) and math.isfinite(w)):
            return None
        half = w * axle / 2.0
        return 0.5 * (np.clip([v - half, v + half], -vmax, vmax) / vmax + 1.0)

    episodes: list[list[tuple[np.ndarray, np.ndarray]]] = [[]]
    partial: dict[int, dict[str, np.ndarray]] = {}
    pending: list[tuple[int, np.ndarray]] = []  # observations not yet paired (cmd_vel: with the next command)
    teaching: dict[int, np.ndarray] = {}  # teaching targets by stamp (the first of each stamp)
    last_stamp: int | None = None
    observations = repeated = 0  # complete observations; those left out for repeating the last stamp
    # Publication order: led_ros files stamp publish_time with sim time (ties in file order, which
    # is the graph's order); rosbag2 stores the DDS source time there, the order of publication
    # even where the recorder received a command before the observation it answers.
    for message, msg in sorted(bag.decoded(topics.values()), key=lambda pair: pair[0].publish_time):
        kind = kinds[message.topic]
        if kind == "markers":
            if pairing == "teaching_input":
                episodes[-1] += [(x, teaching[k]) for k, x in pending if k in teaching]
            if episodes[-1]:
                episodes.append([])
            pending, partial, last_stamp = [], {}, None
        elif kind == "cmd_vel":
            y = target(float(msg.linear.x), float(msg.angular.z)) if pairing == "cmd_vel" else None
            if y is not None:
                episodes[-1] += [(x, y) for _, x in pending]
                pending = []
        elif kind == "teaching_input":
            y = target(float(msg.twist.linear.x), float(msg.twist.angular.z))
            if y is not None:
                teaching.setdefault(stamp_ns(msg.header.stamp), y)
        else:
            values = np.asarray(msg.intensities, dtype=np.float32).astype(np.float64)
            if values.shape != (widths[kind],):
                raise BagError(f"{bag.path}: a {message.topic} scan holds {values.size} intensities; the {task} "
                               f"task's network reads {widths[kind]}")
            if not np.all((values >= 0.0) & (values <= 1.0)):
                continue  # as the graph's controllers drop it
            stamp = stamp_ns(msg.header.stamp)
            parts = partial.setdefault(stamp, {})
            parts[kind] = values
            if len(parts) == len(scans):
                del partial[stamp]
                observations += 1
                if stamp == last_stamp:
                    repeated += 1
                    continue  # a resend of the observation already taken
                last_stamp = stamp
                pending.append((stamp, np.concatenate([parts[name] for name in scans])))
    if pairing == "teaching_input":
        episodes[-1] += [(x, teaching[k]) for k, x in pending if k in teaching]
    episodes = [e for e in episodes if e]
    inputs = tuple(np.array([x for x, _ in e]) for e in episodes)
    targets = tuple(np.array([y for _, y in e]) for e in episodes)
    if not inputs:
        raise BagError(f"{bag.path} holds no ({', '.join(scans)}, {pairing}) pairs to learn from")
    pairs = sum(len(x) for x in inputs)
    warnings = tuple(bag.recovery_lines())
    if pairs < MIN_PAIRED_SHARE * observations:
        unpaired = ("have no teaching_input of their stamp" if pairing == "teaching_input"
                    else "have no cmd_vel after them in their episode")
        few = (f"{bag.path} yields only {pairs} (sensors, {pairing}) pairs from {observations} observations: "
               f"{repeated} repeat the stamp of the one before, {observations - repeated - pairs} {unpaired}")
        if not allow_few_pairs:
            raise BagError(f"{few}; to learn from them anyway, use --allow-few-pairs "
                           "(demonstration.allow_few_pairs)")
        warnings += (f"{few} (learning from them: demonstration.allow_few_pairs)",)
    how = ("each observation paired with the teaching_input of its stamp" if pairing == "teaching_input"
           else "each observation paired with the next cmd_vel")
    notes = ((f"learning from {pairs} recorded (sensors, {pairing}) pairs of {observations} observations in "
              f"{len(inputs)} episode{'s' if len(inputs) != 1 else ''} of {path} ({how})"),)
    return Demonstrations(str(path), inputs, targets, notes, warnings)
