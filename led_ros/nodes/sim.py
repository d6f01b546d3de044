"""The simulator node: a pymunk engine behind ROS topics and services (msg_docs/topics.md).

``ros2 run led_ros sim [--ros-args -p mode:=realtime ...]``

The node wraps one robot of a task's pymunk engine (``reset`` / ``step``).  It publishes the robot's
observations (``ir``, ``odom``, ``/clock``), its pose as the transform ``odom`` -> ``base_link`` on
``tf`` (for RViz), the arena (``markers``) and the result of each episode
(``episode/result``), takes wheel commands on ``cmd_vel``, and starts and ends episodes through the
``reset``, ``end_episode`` and ``episode_status`` services.  For positioning (``task:=positioning``)
the observation is split over three LaserScans, ``ir`` (the 8 IR groups), ``camera/red`` and
``camera/blue`` (the 12 camera sectors each), laid out as in the recordings
(``msg_docs/recording.md``, built by ``led_ros.bags.rollouts``' layout), and an episode ends early
(``terminated``) when the robot touches red.

Two modes:

* ``lockstep``: each ``cmd_vel`` advances exactly one control period (50 ms of sim time) and then the
  new observations are published, so a controller in the loop alternates with the sim.  After a
  reset the step-0 observations are published so that the controller can answer.  While the sim
  waits for a command it republishes the current observations (same stamps) every
  ``resend_period`` s of wall time, so a controller that started late, or a lost message, does not
  stall the loop; the led_ros controllers answer each stamp once.
* ``realtime``: a 20 Hz wall-clock timer advances one step with the latest command (zero until one
  arrives; a command holds until the next), so ``ros2 topic pub`` or a teleop node can drive it.

At the end of an episode (truncated or terminated) the sim publishes the result and stops stepping
until the next ``reset``; commands that arrive meanwhile are ignored.  It never resets by itself,
except once at start-up when ``autostart`` is true.

Any task of the registry runs (``led_ros.tasks``): its definition gives the pymunk engine, the
world, the trials and the ROS layout, whose messages are the recordings'.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import LaserScan
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

try:
    from tf2_msgs.msg import TFMessage
except ImportError:  # a venv where tf2_msgs could not be built (scripts/build_tf2_msgs.sh said why)
    TFMessage = None

from led_ros import messages as m
from led_ros.config import MAX_COUNT, MAX_SEED
from led_ros.errors import UsageError
from led_ros.nodes import qos
from led_ros.nodes._ros import declare_parameters, run
from led_ros.tasks import DEFAULT_TASK, TASK_NAMES, get_task

__all__ = ["SimNode", "SimSettings", "check_parameter", "main", "settings_from_parameters"]


MODES = ("lockstep", "realtime")
REALTIME_PERIOD = 0.05  # s of wall time per step in realtime mode (20 Hz)
RESEND_CHECK = 0.01  # s: how often lockstep looks whether the waiting observation is due again
MARKERS_CHECK = 1.0  # s of wall time: how often the sim looks for new volatile subscribers of markers

# name: (default, description).  Types follow the defaults.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "task": (DEFAULT_TASK, "the task to simulate: " + ", ".join(TASK_NAMES)),
    "mode": ("lockstep", "lockstep (one step per cmd_vel) or realtime (20 Hz wall-clock timer)"),
    "trial_seed": (0, "int >= 0: the trial set (S,), as led-ros evaluate --seed S"),
    "trial_index": (0, "int >= 0: the trial of that set the next reset starts"),
    "trial_steps": (0, "int >= 0: steps per episode; 0 = the task's own (1500 for exploration, 1000 for positioning)"),
    "resend_period": (1.0, "s >= 0 of wall time: lockstep republishes the waiting observation; 0 = never"),
    "cmd_vel_timeout": (0.5, "s > 0 of wall time: in realtime mode the wheels stop when no cmd_vel came for so long"),
    "autostart": (True, "bool: start an episode on the configured trial at start-up"),
}

# The bounds a range can state (rclpy enforces them on every set); the rest is check_parameter's.
PARAMETER_RANGES = {
    "trial_seed": IntegerRange(from_value=0, to_value=MAX_SEED, step=1),
    "trial_index": IntegerRange(from_value=0, to_value=MAX_COUNT, step=1),
    "trial_steps": IntegerRange(from_value=0, to_value=MAX_COUNT, step=1),
    "resend_period": FloatingPointRange(from_value=0.0, to_value=math.inf, step=0.0),
}


@dataclass(frozen=True)
class SimSettings:
    """The sim's parameters, checked and converted once into the core's terms."""

    task: str
    mode: str
    trial_seed: int
    trial_index: int
    trial_steps: int
    resend_period: float
    cmd_vel_timeout: float
    autostart: bool
    world: Any


def check_parameter(name: str, value: Any) -> None:
    """ValueError if ``value`` is not a valid value of the sim's parameter ``name``."""
    if name == "task" and value not in TASK_NAMES:
        raise ValueError(f"unknown task {value!r}; valid tasks: {', '.join(TASK_NAMES)}")
    if name == "mode" and value not in MODES:
        raise ValueError(f"unknown mode {value!r}; valid modes: {', '.join(MODES)}")
    if name in ("trial_seed", "trial_index", "trial_steps") and value < 0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    if name == "resend_period" and not value >= 0.0:
        raise ValueError(f"resend_period must be >= 0 s, got {value}")
    if name == "cmd_vel_timeout" and not 0.0 < value < float("inf"):
        raise ValueError(f"cmd_vel_timeout must be a positive number of seconds, got {value}")


def settings_from_parameters(values: dict[str, Any]) -> SimSettings:
    """SimSettings from parameter values; ValueError naming the first invalid one."""
    for name in PARAMETERS:
        check_parameter(name, values[name])
    world = get_task(values["task"]).world()
    if values["trial_steps"]:
        world = dataclasses.replace(world, trial_steps=int(values["trial_steps"]))
    world.validate()
    return SimSettings(values["task"], values["mode"], int(values["trial_seed"]), int(values["trial_index"]),
                       int(values["trial_steps"]), float(values["resend_period"]),
                       float(values["cmd_vel_timeout"]), bool(values["autostart"]), world)


class SimNode(Node):
    """One simulated robot: observations out, wheel commands in, episodes through services."""

    def __init__(self, refuse_unknown_parameters: bool = True, announce: bool = True, **kwargs: Any) -> None:
        """``announce``: log, at start-up in lockstep mode, that the sim waits for commands (the
        learner, which drives its own sim, passes False)."""
        super().__init__("sim", **kwargs)
        declare_parameters(self, PARAMETERS, ranges=PARAMETER_RANGES, refuse_unknown=refuse_unknown_parameters,
                           use_sim_time="bool: must stay false: the sim is the clock source (/clock); its stamps "
                                        "come from its step counter and its timers run on the steady clock")
        # Invalid at start-up is bad input, as for the learner (one line, exit 2); later sets are
        # refused by parameters_callback.
        try:
            self._settings: SimSettings | None = settings_from_parameters(self._parameter_values())
        except ValueError as exc:
            self.destroy_node()
            raise UsageError(f"invalid parameters: {exc}") from None
        self._settings_error = ""
        if self.get_parameter("use_sim_time").value:
            self.get_logger().warn("use_sim_time is true, but the sim is the clock source: it has no effect on "
                                   "stepping or stamps")
        self._pending: tuple[SimSettings | None, str] | None = None
        self.add_on_set_parameters_callback(self.parameters_callback)
        self.add_post_set_parameters_callback(self.parameters_set_callback)

        stream = qos.STREAM
        fast = qos.fast_publisher_events()
        # One publisher per scan topic; ir at once, the others (camera/*) once a task needs them.
        self._scan_pubs: dict[str, Any] = {
            m.TOPIC_IR: self.create_publisher(LaserScan, m.TOPIC_IR, stream, event_callbacks=fast)}
        self._odom_pub = self.create_publisher(Odometry, m.TOPIC_ODOM, stream, event_callbacks=fast)
        self._tf_pub = (None if TFMessage is None
                        else self.create_publisher(TFMessage, m.TOPIC_TF, qos.TF, event_callbacks=fast))
        if self._tf_pub is None:
            self.get_logger().warn("no tf2_msgs in this environment: the sim publishes no tf (odom has the pose)")
        self._clock_pub = self.create_publisher(ClockMsg, m.TOPIC_CLOCK, qos.CLOCK, event_callbacks=fast)
        self._markers_pub = self.create_publisher(MarkerArray, m.TOPIC_MARKERS, qos.LATCHED)
        self._result_pub = self.create_publisher(DiagnosticArray, m.TOPIC_RESULT, stream)
        self.create_subscription(Twist, m.TOPIC_CMD_VEL, self.cmd_vel_callback, stream,
                                 event_callbacks=qos.fast_subscription_events())
        self.create_service(Trigger, m.SERVICE_RESET, self.reset_callback)
        self.create_service(Trigger, m.SERVICE_END, self.end_episode_callback)
        self.create_service(Trigger, m.SERVICE_STATUS, self.episode_status_callback)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._realtime_timer = self.create_timer(REALTIME_PERIOD, self.realtime_callback, clock=steady,
                                                 autostart=False)
        self._resend_timer = self.create_timer(RESEND_CHECK, self.resend_callback, clock=steady, autostart=False)
        # markers is transient-local, but RViz2's marker display subscribes volatile by default and
        # would see an arena only at the next reset: a new volatile subscriber gets it resent.
        self._markers_msg: MarkerArray | None = None
        self._markers_served: set[bytes] = set()  # the volatile subscribers (gids) that had the arena
        self.create_timer(MARKERS_CHECK, self.markers_callback, clock=steady)
        self._mode, self._resend_period = "lockstep", 0.0  # set from valid settings by _apply_settings

        # Episode state.
        self._engine: Any = None
        self._engine_world: Any = None
        self._episode: SimSettings | None = None  # the settings the current episode started with
        self._layout: m.ObservationLayout | None = None  # the running episode's messages
        self._running = False
        self._result: str | None = None
        self._start_ns = 0
        self._stamp_ns = 0  # stamp of the latest observation
        self._next_start_ns = 0
        self._command = (0.0, 0.0)  # wheels, m/s (realtime mode)
        self._command_time = 0.0  # time.monotonic() of the latest command (realtime mode)
        self._twist = (0.0, 0.0)  # body twist of the last applied step
        self._last_publish = 0.0  # time.monotonic() of the last observation set
        # One message per per-step topic, rewritten every step (see messages.ir_scan).
        self._clock_msg = ClockMsg()
        self._odom_msg: Odometry | None = None
        self._tf_msg: Any = None  # a TFMessage of one odom -> base_link transform
        self._scan_msgs: dict[str, LaserScan] = {}

        self._apply_settings()
        if announce and self._settings is not None and self._settings.mode == "lockstep":
            self.get_logger().info(self.lockstep_note())
        if self._settings is not None and self._settings.autostart:
            ok, text = self.start_episode()
            if not ok:
                self.get_logger().error(f"autostart failed: {text}")

    def lockstep_note(self) -> str:
        """The start-up line of a lockstep sim: why nothing moves yet, and how to get realtime."""
        settings = self._settings
        assert settings is not None  # logged only for valid start-up settings
        resend = (f"; meanwhile it resends the waiting observation every {settings.resend_period:g} s with its "
                  f"original stamp" if settings.resend_period > 0 else "")
        return (f"lockstep mode: the sim waits for commands, one {settings.world.dt * 1000:g} ms step per cmd_vel "
                f"(a controller answering each {m.TOPIC_IR}), and starts an episode on the {m.SERVICE_RESET} service"
                f"{' (one is started now)' if settings.autostart else ''}{resend}. "
                f"For a 20 Hz wall clock (teleop), run with -p mode:=realtime")

    # --- parameters ---------------------------------------------------------------------------

    def _parameter_values(self, changes: Sequence[Parameter] = ()) -> dict[str, Any]:
        values = {name: self.get_parameter(name).value for name in PARAMETERS}
        values.update({p.name: p.value for p in changes if p.name in PARAMETERS})
        return values

    def parameters_callback(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse an invalid value, with the reason; convert a valid set once into SimSettings.

        Each changed value is checked on its own; the settings are rebuilt from the whole set, and a
        set whose values are valid alone but not together leaves reset failing until it is fixed.
        """
        for p in params:
            if p.name == "use_sim_time" and p.value:
                return SetParametersResult(successful=False,
                                           reason="the sim is the clock source; use_sim_time must stay false")
            if p.name in PARAMETERS:
                try:
                    check_parameter(p.name, p.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        try:
            self._pending = (settings_from_parameters(self._parameter_values(params)), "")
        except ValueError as exc:  # another parameter is still invalid
            self._pending = (None, str(exc))
        return SetParametersResult(successful=True)

    def parameters_set_callback(self, params: list[Parameter]) -> None:
        if self._pending is not None:
            (self._settings, self._settings_error), self._pending = self._pending, None
            self._apply_settings()

    def _apply_settings(self) -> None:
        """Make valid settings take effect (at once, mid-episode too): the publishers of the task's
        scans (so a controller can match them before the first reset), and the timers of the mode
        and resend period."""
        settings = self._settings
        if settings is None:
            return
        for topic, _, _ in get_task(settings.task).ros_layout(settings.world).scans:
            if topic not in self._scan_pubs:
                self._scan_pubs[topic] = self.create_publisher(LaserScan, topic, qos.STREAM,
                                                               event_callbacks=qos.fast_publisher_events())
        self._mode, self._resend_period = settings.mode, settings.resend_period
        if self._mode == "realtime":
            self._resend_timer.cancel()
            if self._realtime_timer.is_canceled():
                self._realtime_timer.reset()
        else:
            self._realtime_timer.cancel()
            if self._resend_period > 0:
                if self._resend_timer.is_canceled():
                    self._resend_timer.reset()
            else:
                self._resend_timer.cancel()

    # --- episodes -----------------------------------------------------------------------------

    def start_episode(self) -> tuple[bool, str]:
        """Start an episode on the configured trial: (success, initial state JSON or the reason)."""
        if self._running:
            self.finish_episode("ended")
        settings = self._settings
        if settings is None:
            return False, self._settings_error
        task = get_task(settings.task)
        try:
            trials = task.make_trials(settings.world, settings.trial_seed, 1, settings.trial_index)
            if self._engine is None or self._engine_world != settings.world:
                self._engine, self._engine_world = task.pymunk_engine_class()(settings.world), settings.world
            observation = self._engine.reset(trials, 0)
            layout = task.ros_layout(settings.world)
        except (ValueError, IndexError, OverflowError) as exc:
            return False, f"cannot start trial {settings.trial_index} of set ({settings.trial_seed},): {exc}"
        if self._layout is None or layout.scans != self._layout.scans:
            self._scan_msgs = {}
        self._episode, self._layout = settings, layout
        self._running, self._result = True, None
        self._start_ns = self._stamp_ns = self._next_start_ns
        self._twist = (0.0, 0.0)
        self._command = (0.0, 0.0)
        stamp = m.time_from_ns(self._start_ns)
        self._markers_msg = layout.markers(self._engine.cylinders, stamp)
        self._markers_pub.publish(self._markers_msg)
        self._markers_served = self._volatile_marker_readers()
        self.publish_observation()
        state = {
            "task": settings.task, "trial_seed": settings.trial_seed, "trial": settings.trial_index,
            "trial_steps": settings.world.trial_steps, "dt": settings.world.dt, "mode": settings.mode,
            "start_stamp": {"sec": stamp.sec, "nanosec": stamp.nanosec},
            "pose": [float(v) for v in self._engine.pose],
            "cylinders": self._engine.cylinders.tolist(),
            "observation": [float(v) for v in observation],
        }
        self.get_logger().info(f"episode started: task {settings.task}, trial {settings.trial_index} of set "
                               f"({settings.trial_seed},), {settings.world.trial_steps} steps, {settings.mode}")
        return True, json.dumps(state)

    def _episode_settings(self) -> SimSettings:
        """The settings the current (or last) episode started with."""
        if self._episode is None:
            raise RuntimeError("no episode has started")
        return self._episode

    def finish_episode(self, reason: str) -> None:
        """End the running episode with ``reason`` and publish its result."""
        self._running = False
        result = self.result(reason)
        self._result = m.result_json(result)
        self._next_start_ns = self._stamp_ns + m.dt_ns(self._episode_settings().world.dt)
        self._result_pub.publish(m.result_msg(result, self._stamp_ns))
        self.get_logger().info(f"episode {reason}: {self._result}")

    def result(self, reason: str) -> dict:
        ep = self._episode_settings()
        return m.result_fields(task=ep.task, trial_seed=ep.trial_seed, trial=ep.trial_index,
                               fitness=self._engine.fitness, steps=self._engine.steps, reason=reason,
                               start_ns=self._start_ns)

    def advance(self, wheels: tuple[float, float]) -> None:
        """One step of the running episode with wheel speeds (m/s), then the new observations."""
        outcome = self._engine.step(wheels)
        applied = outcome.info["wheel_speeds"]
        world = self._episode_settings().world
        self._twist = m.wheels_to_twist(applied[0], applied[1], world.axle)
        self._stamp_ns = self._start_ns + outcome.info["step"] * m.dt_ns(world.dt)
        over = outcome.terminated or outcome.truncated
        self.publish_observation(sensors=not over)
        if over:
            self.finish_episode("terminated" if outcome.terminated else "truncated")

    def publish_observation(self, sensors: bool = True) -> None:
        """The observation set of the current step: the scans first (ir, then for positioning
        camera/red and camera/blue; the lockstep controller answers them while the sim publishes
        the rest), then /clock, odom and tf.

        The final state of an episode gets no ``ir`` (``sensors`` False): no action is taken
        there, so controllers are not asked for one.  A controller thus sends exactly one command
        per step, and none is left in flight to act on the next episode's first step.
        """
        stamp = m.time_from_ns(self._stamp_ns)
        if sensors:
            assert self._layout is not None  # set with the episode's settings
            observation = self._engine.observation
            ranges = self._layout.ranges(observation, self._engine.pose, self._engine.cylinders)
            for (topic, layout, columns), beams in zip(self._layout.scans, ranges):
                msg = m.ir_scan(observation[columns], layout, stamp, out=self._scan_msgs.get(topic), ranges=beams)
                self._scan_msgs[topic] = msg
                self._scan_pubs[topic].publish(msg)
        # /clock, odom and tf are volatile: a message no reader has matched reaches nobody, now or
        # later, so it is not built and serialized at all (in a lockstep episode driven by a
        # controller alone, half of the sim's publishing).
        if self._clock_pub.get_subscription_count():
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)
        if self._odom_pub.get_subscription_count():
            self._odom_msg = m.odometry(self._engine.pose, self._twist[0], self._twist[1], stamp, out=self._odom_msg)
            self._odom_pub.publish(self._odom_msg)
        if self._tf_pub is not None and self._tf_pub.get_subscription_count():
            if self._tf_msg is None:
                self._tf_msg = TFMessage(transforms=[m.odom_transform(self._engine.pose, stamp)])
            else:
                m.odom_transform(self._engine.pose, stamp, out=self._tf_msg.transforms[0])
            self._tf_pub.publish(self._tf_msg)
        self._last_publish = time.monotonic()

    # --- callbacks ----------------------------------------------------------------------------

    def cmd_vel_callback(self, msg: Twist) -> None:
        try:
            v, w = m.twist_from_msg(msg)
        except m.MalformedMessage as exc:
            self.get_logger().warn(f"dropped cmd_vel: {exc}", throttle_duration_sec=2.0)
            return
        if not self._running:
            self.get_logger().debug("cmd_vel ignored: no episode running")
            return
        world = self._episode_settings().world
        wheels = m.twist_to_wheels(v, w, world.axle, world.max_wheel_speed)
        if self._mode == "lockstep":
            self.advance(wheels)
        else:
            self._command, self._command_time = wheels, time.monotonic()

    def realtime_callback(self) -> None:
        if self._running and self._mode == "realtime":
            # As diff_drive_controller's cmd_vel_timeout: a robot whose commands stopped stops.
            if time.monotonic() - self._command_time > self._episode_settings().cmd_vel_timeout:
                self._command = (0.0, 0.0)
            self.advance(self._command)

    def resend_callback(self) -> None:
        if (self._running and self._mode == "lockstep"
                and time.monotonic() - self._last_publish >= self._resend_period):
            self.publish_observation()

    def _volatile_marker_readers(self) -> set[bytes]:
        from rclpy.qos import DurabilityPolicy

        return {bytes(info.endpoint_gid) for info in self.get_subscriptions_info_by_topic(self._markers_pub.topic_name)
                if info.qos_profile.durability == DurabilityPolicy.VOLATILE}

    def markers_callback(self) -> None:
        """Resend the current arena once a volatile subscriber has appeared since it was last sent
        (transient-local subscribers have it already: they get it again then, same stamp)."""
        if self._markers_msg is None:
            return
        readers = self._volatile_marker_readers()
        if readers - self._markers_served:
            self._markers_pub.publish(self._markers_msg)
        self._markers_served = readers

    def reset_callback(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.start_episode()
        return response

    def end_episode_callback(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._running:
            self.finish_episode("ended")
        if self._result is None:
            response.success, response.message = False, "no episode has been started"
        else:
            response.success, response.message = True, self._result
        return response

    def episode_status_callback(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._running:
            response.success, response.message = True, m.result_json(self.result("running"))
        elif self._result is not None:
            response.success, response.message = True, self._result
        else:
            response.success, response.message = False, "no episode has been started"
        return response


HELP_PARAMETERS = "parameters:\n" + "\n".join(
    f"  {name} (default {default!r}): {text}" for name, (default, text) in PARAMETERS.items())


def main(args=None):
    return run(SimNode, args, prog="sim", description=__doc__.split("\n\n")[0], parameters=HELP_PARAMETERS)


if __name__ == "__main__":
    raise SystemExit(main())
