"""The demonstrator node: the paper's hand-designed controller as a teacher (msg_docs/topics.md).

``ros2 run led_ros demonstrator [--ros-args -p drive:=true]``

For every observation of the robot it publishes the demonstrator's action at that state on
``teaching_input`` (geometry_msgs/TwistStamped, stamped like the observation).  With ``drive`` true
it also publishes the action on ``cmd_vel``, so a lockstep sim and this node run a demonstration.

For exploration the demonstrator is a function of the IR readings alone (the world's
``demonstrator_speeds``), so the node subscribes to ``ir`` only.  Each observation stamp is
answered once: a republished observation (the lockstep sim's resend) gets no second answer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan

from led_ros.errors import UsageError
from led_ros.nodes import messages as m
from led_ros.nodes._ros import run
from led_ros.worlds import exploration

__all__ = ["DEMONSTRATORS", "DemonstratorNode", "DemonstratorTask", "main"]


@dataclass(frozen=True)
class DemonstratorTask:
    """A task's demonstrator: its world and a function (world) -> (IR readings -> wheel speeds)."""

    world: Callable[[], Any]
    make_policy: Callable[[Any], Callable[[np.ndarray], tuple[float, float]]]


def _exploration_policy(world: exploration.ExplorationConfig) -> Callable[[np.ndarray], tuple[float, float]]:
    left = np.array(world.demonstrator_left_sensors, dtype=np.int64)
    right = np.array(world.demonstrator_right_sensors, dtype=np.int64)
    threshold, vmax = float(world.demonstrator_active_threshold), float(world.max_wheel_speed)

    def policy(ir: np.ndarray) -> tuple[float, float]:
        return exploration.demonstrator_speeds(ir, left, right, threshold, vmax)

    return policy


DEMONSTRATORS: dict[str, DemonstratorTask] = {
    "exploration": DemonstratorTask(exploration.ExplorationConfig, _exploration_policy),
}

PARAMETERS: dict[str, tuple[Any, str]] = {
    "task": ("exploration", "the task whose demonstrator runs: " + ", ".join(DEMONSTRATORS)),
    "drive": (False, "bool: also publish the action on cmd_vel (the demonstrator drives)"),
}


class DemonstratorNode(Node):
    """IR readings in; the demonstrator's action out on teaching_input (and cmd_vel if driving)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("demonstrator", **kwargs)
        # use_sim_time defaults to true here: log times then read in sim time.  The command line,
        # a params file or the constructor's parameter_overrides (all in _parameter_overrides) win.
        if "use_sim_time" not in self._parameter_overrides:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        try:
            for name, (default, text) in PARAMETERS.items():
                self.declare_parameter(name, default, ParameterDescriptor(description=text))
        except InvalidParameterTypeException as exc:
            raise UsageError(str(exc)) from None
        task = self.get_parameter("task").value
        if task not in DEMONSTRATORS:
            raise UsageError(f"unknown task {task!r}; valid tasks: {', '.join(DEMONSTRATORS)}")
        self._configure(task)
        self._drive = bool(self.get_parameter("drive").value)
        self.add_on_set_parameters_callback(self.parameters_callback)
        self._taught: tuple[int, int] | None = None  # stamp of the last teaching input
        self._commanded: tuple[int, int] | None = None  # stamp of the last command

        self._teaching_pub = self.create_publisher(TwistStamped, m.TOPIC_TEACHING, m.QOS_STREAM,
                                                  event_callbacks=m.fast_publisher_events())
        self._cmd_pub = self.create_publisher(Twist, m.TOPIC_CMD_VEL, m.QOS_STREAM,
                                             event_callbacks=m.fast_publisher_events())
        self.create_subscription(LaserScan, m.TOPIC_IR, self.ir_callback, m.QOS_STREAM,
                                 event_callbacks=m.fast_subscription_events())

    def _configure(self, task: str) -> None:
        world = DEMONSTRATORS[task].world()
        self._n, self._axle = world.n_sensors, float(world.axle)
        self._policy = DEMONSTRATORS[task].make_policy(world)

    def parameters_callback(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "task" and p.value not in DEMONSTRATORS:
                return SetParametersResult(successful=False, reason=f"unknown task {p.value!r}; valid tasks: "
                                           + ", ".join(DEMONSTRATORS))
        for p in params:
            if p.name == "task":
                self._configure(p.value)
            elif p.name == "drive":
                self._drive = bool(p.value)
        return SetParametersResult(successful=True)

    def ir_callback(self, msg: LaserScan) -> None:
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
        v_left, v_right = self._policy(ir)
        v, w = m.wheels_to_twist(v_left, v_right, self._axle)
        # The command goes first, so that a lockstep sim steps while the teaching input is sent.
        # It is only sent, and the stamp only counted as answered, once cmd_vel has a subscriber:
        # sent earlier (the sim's subscription still being discovered) it would be lost, and the
        # sim's resend of this observation must then get an answer.
        if command and self._cmd_pub.get_subscription_count() > 0:
            self._commanded = stamp
            self._cmd_pub.publish(m.twist_msg(v, w))
        if teach:
            self._taught = stamp
            self._teaching_pub.publish(m.twist_stamped(v, w, msg.header.stamp))


HELP_PARAMETERS = "parameters:\n" + "\n".join(
    f"  {name} (default {default!r}): {text}" for name, (default, text) in PARAMETERS.items()) + (
    "\n  use_sim_time (default True here): log times in sim time; teaching inputs carry the "
    "observation's stamp either way")


def main(args=None):
    return run(DemonstratorNode, args, prog="demonstrator", description=__doc__.split("\n\n")[0],
               parameters=HELP_PARAMETERS)


if __name__ == "__main__":
    raise SystemExit(main())
