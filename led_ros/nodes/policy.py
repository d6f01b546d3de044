"""The policy node: a trained controller file driving the robot (msg_docs/topics.md).

``ros2 run led_ros policy --ros-args -p controller:=runs/exploration-ed-seed1/best.npz``

It loads a controller written by ``led-ros train`` (``led_ros.core.controller``: pickle-free), reads
the robot's ``ir`` readings, runs the reference network (``SinglePattern``) and publishes the wheel
speeds it commands on ``cmd_vel``.  The world's wheel limits and axle come from the controller's own
configuration, the world it was trained in.  For positioning the 32 inputs are the ``ir`` (8 IR
groups), ``camera/red`` and ``camera/blue`` (12 sectors each) scans of one stamp, in that order; the
node answers a stamp once all three have arrived.  A missing or invalid controller file is logged as one
line and the process exits with status 2.  Each observation stamp is answered once.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from geometry_msgs.msg import Twist
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan

from led_ros import messages as m
from led_ros.config import RunConfig, from_dict
from led_ros.core.controller import load_controller
from led_ros.engines.pymunk_common import NetworkPolicy
from led_ros.errors import UsageError, shown
from led_ros.nodes import qos
from led_ros.nodes._ros import declare_parameters, run
from led_ros.tasks import TASK_NAMES, get_task

__all__ = ["LoadedPolicy", "PolicyNode", "load_policy", "main"]

PARAMETERS: dict[str, tuple[Any, str]] = {
    "controller": ("", "path of a controller .npz written by led-ros train (required)"),
}


class LoadedPolicy:
    """A controller file turned into what the node runs: inputs (n,) -> (left, right) m/s."""

    def __init__(self, path: str) -> None:
        if not path:
            raise UsageError("parameter 'controller' is required: the path of a .npz from led-ros train")
        loaded = load_controller(Path(path))
        if loaded.task not in TASK_NAMES:
            raise UsageError(f"controller file {path} is for task {shown(loaded.task)}; the policy node runs "
                             f"{', '.join(TASK_NAMES)}")
        try:
            run_config = from_dict(RunConfig, loaded.config)
            run_config.validate()
        except UsageError as exc:
            raise UsageError(f"controller file {path}: its config is invalid: {exc}") from None
        world = run_config.world
        if loaded.shape.n_inputs != world.network_inputs or loaded.shape.n_outputs != 2:
            raise UsageError(f"controller file {path} holds a {loaded.shape} network; the {loaded.task} task "
                             f"needs {world.network_inputs}-H-2")
        self.path, self.task, self.world = path, loaded.task, world
        self.n_inputs = world.network_inputs
        self.scans = get_task(loaded.task).ros_layout(world).scan_sizes()  # (topic, size), in input order
        self.network = NetworkPolicy(loaded.shape, loaded.params)

    def wheel_speeds(self, inputs) -> tuple[float, float]:
        left, right = self.network.wheel_speeds(inputs, self.world.max_wheel_speed)
        return float(left), float(right)


def load_policy(path: str) -> LoadedPolicy:
    return LoadedPolicy(path)


class PolicyNode(Node):
    """IR readings (for positioning also the camera scans) in, the network's wheel command out on cmd_vel."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("policy", **kwargs)
        declare_parameters(self, PARAMETERS)
        self._policy = load_policy(self.get_parameter("controller").value)
        self.get_logger().info(f"controller {self._policy.path}: {self._policy.network.shape} network, "
                               f"task {self._policy.task}")
        self.add_on_set_parameters_callback(self.parameters_callback)
        self._commanded = -1  # stamp (ns) of the last command
        self._cmd_pub = self.create_publisher(Twist, m.TOPIC_CMD_VEL, qos.STREAM,
                                             event_callbacks=qos.fast_publisher_events())
        self._cmd_msg = Twist()  # rewritten for every command (``messages.twist_msg``)
        self._observations = m.ObservationAssembler(self._policy.scans)
        self._subscribed: set[str] = set()
        self._subscribe()

    def _subscribe(self) -> None:
        """A subscription per scan topic the controller's task reads (kept if the task changes)."""
        for topic in self._observations.topics:
            if topic not in self._subscribed:
                self._subscribed.add(topic)
                self.create_subscription(LaserScan, topic, functools.partial(self.scan_callback, topic),
                                         qos.STREAM, event_callbacks=qos.fast_subscription_events())

    def parameters_callback(self, params: list[Parameter]) -> SetParametersResult:
        """A new ``controller`` is loaded and checked before it replaces the running one."""
        for p in params:
            if p.name == "controller":
                try:
                    self._policy = load_policy(p.value)
                except UsageError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                self._observations = m.ObservationAssembler(self._policy.scans)
                self._subscribe()
        return SetParametersResult(successful=True)

    def scan_callback(self, topic: str, msg: LaserScan) -> None:
        observations = self._observations
        if topic not in observations.topics or m.ns_from_time(msg.header.stamp) == self._commanded:
            return  # another task's scan, or a republished observation already answered
        try:
            complete = observations.add(topic, msg)
        except m.MalformedMessage as exc:
            self.get_logger().warn(f"dropped {topic}: {exc}", throttle_duration_sec=2.0)
            return
        if complete is None:
            return  # wait for the other scans of this stamp
        stamp, inputs = complete
        # Until cmd_vel has a subscriber a command would be lost; the stamp is then not counted as
        # answered, so the lockstep sim's resend of this observation gets an answer.
        if self._cmd_pub.get_subscription_count() == 0:
            return
        v_left, v_right = self._policy.wheel_speeds(inputs)
        v, w = m.wheels_to_twist(v_left, v_right, self._policy.world.axle)
        self._commanded = stamp
        observations.forget_until(stamp)
        self._cmd_pub.publish(m.twist_msg(v, w, out=self._cmd_msg))


HELP_PARAMETERS = "parameters:\n" + "\n".join(
    f"  {name} (default {default!r}): {text}" for name, (default, text) in PARAMETERS.items())


def main(args=None):
    return run(PolicyNode, args, prog="policy", description=__doc__.split("\n\n")[0],
               parameters=HELP_PARAMETERS)


if __name__ == "__main__":
    raise SystemExit(main())
