"""The demonstrator node: the paper's hand-designed controller as a teacher (msg_docs/topics.md).

``ros2 run led_ros demonstrator [--ros-args -p drive:=true]``

For every observation of the robot it publishes the demonstrator's action at that state on
``teaching_input`` (geometry_msgs/TwistStamped, stamped like the observation).  With ``drive`` true
it also publishes the action on ``cmd_vel``, so a lockstep sim and this node run a demonstration.

For exploration the demonstrator is a function of the IR readings alone (the world's
``demonstrator_speeds``), so the node subscribes to ``ir`` only.

For positioning the paper's demonstrator steers from the exact state, not from sensors: the robot's
pose comes from ``odom`` and the centres of red and blue from ``markers`` (transient-local, so a
demonstrator started late still gets them; namespace ``cylinders``, id 0 red, id 1 blue, stamped
with the episode's step 0).  The markers are used rather than the ``reset`` response because the
demonstrator is not the node that calls ``reset``.  An observation of stamp t is answered once its
``ir`` (which the sim publishes for every state an action is taken in, never for the final one) and
its ``odom`` have both arrived, with the cylinders of the latest markers stamped at or before t.
``episode/result`` marks the last step of an episode, so that an observation of the next episode
whose markers have not arrived yet waits for them instead of using the previous trial's.

Each observation stamp is answered once: a republished observation (the lockstep sim's resend)
gets no second answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan
from visualization_msgs.msg import Marker, MarkerArray

from led_ros import messages as m
from led_ros.errors import UsageError, shown
from led_ros.nodes import qos
from led_ros.nodes._ros import declare_parameters, run
from led_ros.tasks import DEFAULT_TASK, TASK_NAMES, get_task

__all__ = ["DemonstratorNode", "main"]


_MAX_PENDING = 64  # observations of the exact-state demonstrator waiting for their other half


def cylinders_from_markers(msg: MarkerArray) -> np.ndarray | None:
    """(2, 2) centres of cylinders 0 (red) and 1 (blue) of the sim's markers; None if absent."""
    found = {mk.id: (mk.pose.position.x, mk.pose.position.y) for mk in msg.markers
             if mk.ns == "cylinders" and mk.action == Marker.ADD}
    if 0 not in found or 1 not in found:
        return None
    out = np.array([found[0], found[1]], dtype=float)
    return out if np.all(np.isfinite(out)) else None


PARAMETERS: dict[str, tuple[Any, str]] = {
    "task": (DEFAULT_TASK, "the task whose demonstrator runs: " + ", ".join(TASK_NAMES)),
    "drive": (False, "bool: also publish the action on cmd_vel (the demonstrator drives)"),
}


class DemonstratorNode(Node):
    """Observations in (IR; for positioning the exact state); the demonstrator's action out on
    teaching_input (and cmd_vel if driving)."""

    def __init__(self, refuse_unknown_parameters: bool = True, **kwargs: Any) -> None:
        super().__init__("demonstrator", **kwargs)
        # use_sim_time defaults to true here: log times then read in sim time.  The command line,
        # a params file or the constructor's parameter_overrides (all in _parameter_overrides) win.
        if "use_sim_time" not in self._parameter_overrides:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        declare_parameters(self, PARAMETERS, refuse_unknown=refuse_unknown_parameters,
                           use_sim_time="bool, true by default here: log times in sim time (/clock); teaching "
                                        "inputs carry the observation's stamp either way; false is faster")
        task = self.get_parameter("task").value
        if task not in TASK_NAMES:
            raise UsageError(f"unknown task {shown(task)}; valid tasks: {', '.join(TASK_NAMES)}")
        self._configure(task)
        self._drive = bool(self.get_parameter("drive").value)
        self.add_on_set_parameters_callback(self.parameters_callback)
        self._taught: tuple[int, int] | None = None  # stamp of the last teaching input
        self._commanded: tuple[int, int] | None = None  # stamp of the last command

        self._teaching_pub = self.create_publisher(TwistStamped, m.TOPIC_TEACHING, qos.STREAM,
                                                  event_callbacks=qos.fast_publisher_events())
        self._cmd_pub = self.create_publisher(Twist, m.TOPIC_CMD_VEL, qos.STREAM,
                                             event_callbacks=qos.fast_publisher_events())
        self._cmd_msg = Twist()  # rewritten for every command (``messages.twist_msg``)
        self.create_subscription(LaserScan, m.TOPIC_IR, self.ir_callback, qos.STREAM,
                                 event_callbacks=qos.fast_subscription_events())
        self._state_subscribed = False
        self._subscribe_state()

    def _configure(self, task: str) -> None:
        definition = get_task(task)
        world = definition.world()
        self._n, self._axle = world.n_sensors, float(world.axle)
        self._policy = definition.demonstrator_policy(world)
        self._state = definition.demonstrator_reads_state
        self._dt_ns = m.dt_ns(world.dt)
        # Exact-state demonstrator: markers by episode start (ns), the last step of ended episodes,
        # and observations waiting for their ir or odom: stamp ns -> [ir seen, pose or None, stamp].
        self._episodes: dict[int, np.ndarray] = {}
        self._ended: dict[int, int] = {}
        self._pending: dict[int, list] = {}
        if getattr(self, "_state_subscribed", None) is False:
            self._subscribe_state()

    def _subscribe_state(self) -> None:
        """odom, markers and episode/result, created once a task needs the exact state."""
        if not self._state or self._state_subscribed:
            return
        self._state_subscribed = True
        self.create_subscription(Odometry, m.TOPIC_ODOM, self.odom_callback, qos.STREAM,
                                 event_callbacks=qos.fast_subscription_events())
        self.create_subscription(MarkerArray, m.TOPIC_MARKERS, self.markers_callback, qos.LATCHED)
        self.create_subscription(DiagnosticArray, m.TOPIC_RESULT, self.result_callback, qos.STREAM)

    def parameters_callback(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "task" and p.value not in TASK_NAMES:
                return SetParametersResult(successful=False, reason=f"unknown task {shown(p.value)}; valid tasks: "
                                           + ", ".join(TASK_NAMES))
        for p in params:
            if p.name == "task":
                self._configure(p.value)
            elif p.name == "drive":
                self._drive = bool(p.value)
        return SetParametersResult(successful=True)

    def ir_callback(self, msg: LaserScan) -> None:
        if self._state:
            self._observed(msg.header.stamp, ir=True)
            return
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        teach = stamp != self._taught
        command = self._drive and stamp != self._commanded
        if not (teach or command):
            return  # a republished observation, already answered
        try:
            ir = m.ir_from_scan(msg, self._n)
        except m.MalformedMessage as exc:
            self.get_logger().warn(f"dropped ir: {exc}", throttle_duration_sec=2.0)
            return
        self._answer(stamp, msg.header.stamp, teach, command, self._policy(ir))

    def _answer(self, key, stamp, teach: bool, command: bool, wheels: tuple[float, float]) -> None:
        v_left, v_right = wheels
        v, w = m.wheels_to_twist(v_left, v_right, self._axle)
        # The command goes first, so that a lockstep sim steps while the teaching input is sent.
        # It is only sent, and the stamp only counted as answered, once cmd_vel has a subscriber:
        # sent earlier (the sim's subscription still being discovered) it would be lost, and the
        # sim's resend of this observation must then get an answer.
        if command and self._cmd_pub.get_subscription_count() > 0:
            self._commanded = key
            self._cmd_pub.publish(m.twist_msg(v, w, out=self._cmd_msg))
        if teach:
            self._taught = key
            self._teaching_pub.publish(m.twist_stamped(v, w, stamp))

    # --- the exact-state demonstrator (positioning) ------------------------------------------

    def odom_callback(self, msg: Odometry) -> None:
        if not self._state:
            return
        try:
            pose = m.pose_from_odometry(msg)
        except m.MalformedMessage as exc:
            self.get_logger().warn(f"dropped odom: {exc}", throttle_duration_sec=2.0)
            return
        self._observed(msg.header.stamp, pose=pose)

    def markers_callback(self, msg: MarkerArray) -> None:
        if not self._state or not msg.markers:
            return
        cylinders = cylinders_from_markers(msg)
        if cylinders is None:
            self.get_logger().warn("dropped markers: no cylinders 0 (red) and 1 (blue)", throttle_duration_sec=2.0)
            return
        start = m.ns_from_time(msg.markers[0].header.stamp)
        self._episodes[start] = cylinders
        for old in sorted(self._episodes)[:-4]:  # a few episodes back are plenty
            del self._episodes[old]
        for t in sorted(self._pending):
            self._try_answer(t)

    def result_callback(self, msg: DiagnosticArray) -> None:
        if not self._state:
            return
        try:
            result = m.result_from_msg(msg)
        except m.MalformedMessage:
            return
        start = m.result_start_ns(result)
        self._ended[start] = start + result["steps"] * self._dt_ns
        for old in sorted(self._ended)[:-4]:
            del self._ended[old]

    def _observed(self, stamp, ir: bool = False, pose: np.ndarray | None = None) -> None:
        t = m.ns_from_time(stamp)
        key = (stamp.sec, stamp.nanosec)
        if key == self._taught and (not self._drive or key == self._commanded):
            return  # a republished observation, already answered
        entry = self._pending.setdefault(t, [False, None, stamp])
        entry[0] = entry[0] or ir
        if pose is not None:
            entry[1] = pose
        while len(self._pending) > _MAX_PENDING:  # final states (odom, no ir) and stale halves
            del self._pending[min(self._pending)]
        self._try_answer(t)

    def _cylinders_at(self, t: int) -> np.ndarray | None:
        """The cylinders of the episode holding stamp ``t``, or None if its markers are not known."""
        starts = [s for s in self._episodes if s <= t]
        if not starts:
            return None
        start = max(starts)
        if start in self._ended and t > self._ended[start]:
            return None  # a later episode's observation: wait for its markers
        return self._episodes[start]

    def _try_answer(self, t: int) -> None:
        entry = self._pending.get(t)
        if entry is None or not entry[0] or entry[1] is None:
            return
        cylinders = self._cylinders_at(t)
        if cylinders is None:
            return
        stamp = entry[2]
        key = (stamp.sec, stamp.nanosec)
        teach = key != self._taught
        command = self._drive and key != self._commanded
        if teach or command:
            self._answer(key, stamp, teach, command, self._policy(entry[1], cylinders))
        if not self._drive or self._commanded == key:
            del self._pending[t]

HELP_PARAMETERS = "parameters:\n" + "\n".join(
    f"  {name} (default {default!r}): {text}" for name, (default, text) in PARAMETERS.items()) + (
    "\n  use_sim_time (default True here): log times in sim time; teaching inputs carry the "
    "observation's stamp either way")


def main(args=None):
    return run(DemonstratorNode, args, prog="demonstrator", description=__doc__.split("\n\n")[0],
               parameters=HELP_PARAMETERS)


if __name__ == "__main__":
    raise SystemExit(main())
