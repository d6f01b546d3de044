"""The replay node: a recording republished on its topics with the original timing.

``ros2 run led_ros replay BAG [--rate R] [--loop] [--start-paused] [--topics ...]``, or
``ros2 run led_ros replay --ros-args -p bag:=BAG``

It reads any recording ``led_ros.bags.reader`` reads (led_ros's own, ``ros2 bag record -s mcap``,
the ``record`` node; cut-short files too, with a warning saying what was recovered) and publishes
every message's recorded bytes on its recorded topic, in log-time order, spaced in wall time as the
log times are (divided by ``--rate``).

* **Clock.**  ``/clock`` comes from the bag: a recorded ``/clock`` topic is replayed like any other
  (a graph recording has one: the sim's); when none is replayed (none recorded, or left out of
  ``--topics``), a ``/clock`` message is published at each new log time, so nodes with
  ``use_sim_time`` follow the replay.  ``--no-clock`` turns that off.
* **QoS.**  Each topic is offered with the reliability and durability its recorded publishers
  offered (``markers`` stays transient-local, ``/clock`` best-effort).
* **Control.**  ``--start-paused`` waits for ``~/resume`` (``std_srvs/srv/Trigger``); ``~/pause``,
  ``~/resume``, ``~/toggle_paused`` and ``~/play_next`` (one message, while paused) work at any
  time.  ``--loop`` starts again from the first message after the last.  ``--delay S`` waits S
  seconds first (for subscribers to be discovered).
* **Parameters.**  The node has the standard parameter services: ``rate`` (double > 0), ``loop``,
  ``paused`` and ``exit_when_done`` (bool) are the player's state, and setting them
  (``ros2 param set /replay rate 2.0``) changes it at once, the timing going on from the current
  message; the services above keep ``paused`` up to date.  ``bag`` and ``topics`` are read-only:
  what is replayed.  They may be given as parameters instead of ``BAG`` and ``--topics``
  (``-p bag:=BAG``, a launch file's ``parameters``); given both ways, they must agree.
* **Subscribers.**  Each subscriber matched to a topic is logged (``/ir: 1 subscriber matched``): a
  message played before that is not delivered to it.
* **Exit.**  After the last message (without ``--loop``) the node keeps its publishers for 0.3 s (and
  with ``--wait-for-all-acked S`` until reliable subscribers acknowledged everything, at most S s)
  and exits 0, as ``ros2 bag play``; meanwhile its services answer that the replay is over, and they
  are withdrawn 0.2 s before the node goes, so a later ``ros2 service call`` waits for the service
  instead of hanging on a request nobody answers.  With ``-p exit_when_done:=false`` the node stays
  up after the last message, its services answering, until Ctrl-C (for driving it by services).
  Ctrl-C exits 0 at once.  A path that is not
  an MCAP recording, ``--topics`` the recording lacks, and message types that are not installed are
  one line on stderr and exit status 2, before anything is published.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

from led_ros.nodes._ros import (
    apply_loopback_default,
    declare_parameters,
    finish,
    init,
    make_executor,
    non_ros_args,
    spin_until,
    tear_down,
)

__all__ = ["Player", "main", "open_recording"]

MIN_RATE, MAX_RATE = 1e-3, 1e3  # the replay's speed factors
ANNOUNCE_PERIOD = 0.1  # s between counts of each topic's subscribers (Player.announce_subscribers)

PARAMETERS = {  # name: description; the defaults are the flags' (see Player.declare_parameters)
    "bag": "the recording replayed (read-only)",
    "topics": "the topics replayed (read-only)",
    "rate": "speed factor (1: the recorded timing)",
    "loop": "start again from the first message after the last",
    "paused": "hold the replay (~/play_next publishes one message)",
    "exit_when_done": "exit after the last message (without loop), as ros2 bag play; false: stay up, answering "
                      "the services, until Ctrl-C",
}

def _parser() -> argparse.ArgumentParser:
    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> NoReturn:
            self.exit(2, f"replay: error: {message}\n")

    parser = Parser(prog="replay", description=__doc__.split("\n\n")[0],
                    formatter_class=argparse.RawDescriptionHelpFormatter,
                    usage="replay [-h] [BAG] [options] [--ros-args [-p bag:=BAG] ...]")
    parser.add_argument("bag", type=Path, nargs="?", help="a bag directory or .mcap file (or -p bag:=BAG)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1: the original timing)")
    parser.add_argument("--loop", action="store_true", help="start again after the last message")
    parser.add_argument("--start-paused", action="store_true", help="wait for ~/resume before publishing")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these recorded topics")
    parser.add_argument("--no-clock", action="store_true",
                        help="publish no /clock of our own for a recording without one")
    parser.add_argument("--delay", type=float, default=0.0, metavar="S", help="wait S seconds before starting")
    parser.add_argument("--wait-for-all-acked", type=float, default=0.0, metavar="S",
                        help="at the end, wait up to S seconds until reliable subscribers acknowledged "
                             "every message (DDS acknowledges on its heartbeat, which can take seconds)")
    return parser


class Player:
    """Publishes a recording's messages on time from a thread; paused and resumed by services."""

    def __init__(self, node: Any, bag: Any, topics: list[str], rate: float, loop: bool, paused: bool,
                 own_clock: bool, delay: float) -> None:
        from rclpy.event_handler import PublisherEventCallbacks
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_srvs.srv import Trigger

        from led_ros.bags.reader import message_class

        self.node = node
        self.messages = bag.messages(topics)
        self.rate = rate
        self.loop = loop
        self.publishers: dict[str, Any] = {}
        self.reliable: list[Any] = []
        for topic in topics:
            info = bag.topics[topic]
            cls = message_class(info.type)
            offers = info.qos
            reliable = not offers or all(q.reliability != "best_effort" for q in offers)
            latched = bool(offers) and all(q.durability == "transient_local" for q in offers)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched or not reliable else 1000,
                             reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            self.publishers[topic] = node.create_publisher(
                cls, topic, qos, event_callbacks=PublisherEventCallbacks(matched=self._matched_callback(topic)))
            if reliable:
                self.reliable.append(self.publishers[topic])
        self._announced = dict.fromkeys(topics, 0)
        node.create_timer(ANNOUNCE_PERIOD, self._announce_all)
        self.clock = None
        if own_clock:
            self.clock = node.create_publisher(Clock, "/clock", QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._clock_cls = Clock
        self._lock = threading.Condition()
        self.paused = paused
        self._step = 0  # messages to publish at once while paused (play_next)
        self._last_clock: int | None = None  # the log time of the last /clock published (_run resets it)
        self._retime = False  # the rate changed: the timing goes on from the current message
        self.index = 0
        self.finished = threading.Event()
        self.exit_when_done = True
        self.stopping = False
        self.delay = delay
        self.services = [node.create_service(Trigger, name, handler) for name, handler in (
            ("~/pause", self._pause), ("~/resume", self._resume), ("~/toggle_paused", self._toggle),
            ("~/play_next", self._play_next))]
        self.thread = threading.Thread(target=self._run, name="replay", daemon=True)

    def _matched_callback(self, topic: str) -> Any:
        return lambda _info: self.announce_subscribers(topic)

    def _announce_all(self) -> None:
        for topic in self.publishers:
            self.announce_subscribers(topic)

    def announce_subscribers(self, topic: str) -> None:
        """Log each subscriber of ``topic`` as it is matched: who will receive what is played (a
        message published before a subscriber matched is not delivered to it).

        Called on the publisher's matched event and by a timer that counts the subscribers: the
        EventsExecutor can miss a match made while the node is being added to it (seen under load:
        the first subscriber never logged, the second did), and the count is what matters.
        """
        count = self.publishers[topic].get_subscription_count()
        if count > self._announced[topic]:
            self.node.get_logger().info(f"{self.publishers[topic].topic_name}: {count} "
                                        f"subscriber{'s' if count != 1 else ''} matched")
        self._announced[topic] = count

    # --- parameters -----------------------------------------------------------------------------

    def declare_parameters(self, bag_path: str, topics: list[str]) -> None:
        """``rate``, ``loop`` and ``paused`` (settable, the player's state), ``bag`` and ``topics``.

        The defaults are the flags; ``-p rate:=2.0`` (a params file, a launch file) overrides them,
        and the player takes the values.  UsageError for an override out of range or of a wrong type.
        """
        from rcl_interfaces.msg import FloatingPointRange

        node = self.node
        values = {"bag": bag_path, "topics": topics, "rate": float(self.rate), "loop": bool(self.loop),
                  "paused": bool(self.paused), "exit_when_done": bool(self.exit_when_done)}
        declare_parameters(node, {name: (values[name], text) for name, text in PARAMETERS.items()},
                           read_only=("bag", "topics"),
                           ranges={"rate": FloatingPointRange(from_value=MIN_RATE, to_value=MAX_RATE, step=0.0)})
        self.rate = float(node.get_parameter("rate").value)
        self.loop = bool(node.get_parameter("loop").value)
        self.paused = bool(node.get_parameter("paused").value)
        self.exit_when_done = bool(node.get_parameter("exit_when_done").value)
        node.add_post_set_parameters_callback(self._parameters_set)

    def _parameters_set(self, params: list[Any]) -> None:
        with self._lock:
            for p in params:
                if p.name == "rate":
                    self.rate, self._retime = float(p.value), True
                elif p.name == "loop":
                    self.loop = bool(p.value)
                elif p.name == "paused":
                    self.paused = bool(p.value)
                elif p.name == "exit_when_done":
                    self.exit_when_done = bool(p.value)
            self._lock.notify_all()

    def _set_paused(self, paused: bool) -> None:
        """Pause or resume from a service, keeping the ``paused`` parameter in step."""
        from rclpy.parameter import Parameter

        self.node.set_parameters([Parameter("paused", value=paused)])

    # --- services -------------------------------------------------------------------------------

    def _answer(self, response: Any, ok: bool, text: str) -> Any:
        response.success, response.message = ok, text
        return response

    def _over(self, response: Any) -> Any | None:
        """The answer of every service once the last message is out (without loop), else None."""
        if not self.finished.is_set():
            return None
        return self._answer(response, False, "the replay is over: every message was published"
                            + ("; exiting" if self.exit_when_done else ""))

    def _pause(self, request: Any, response: Any) -> Any:
        if self._over(response):
            return response
        self._set_paused(True)
        return self._answer(response, True, "paused")

    def _resume(self, request: Any, response: Any) -> Any:
        if self._over(response):
            return response
        self._set_paused(False)
        return self._answer(response, True, "playing")

    def _toggle(self, request: Any, response: Any) -> Any:
        if self._over(response):
            return response
        with self._lock:
            paused = not self.paused
        self._set_paused(paused)
        return self._answer(response, True, "paused" if paused else "playing")

    def _play_next(self, request: Any, response: Any) -> Any:
        if self._over(response):
            return response
        with self._lock:
            if not self.paused:
                return self._answer(response, False, "not paused")
            if self.index >= len(self.messages) and not self.loop:
                return self._answer(response, False, "no message left")
            self._step += 1
            self._lock.notify_all()
        return self._answer(response, True, "published the next message")

    # --- playing ----------------------------------------------------------------------------------

    def _publish(self, message: Any) -> None:
        self.publishers[message.topic].publish(message.data)
        if self.clock is not None and message.log_time != self._last_clock:
            from led_ros.messages import clock_msg

            self._last_clock = message.log_time
            self.clock.publish(clock_msg(message.log_time))

    def _run(self) -> None:
        self._last_clock = None
        if self.delay > 0:
            time.sleep(self.delay)
        first = self.messages[0].log_time if self.messages else 0
        origin = None  # the monotonic wall time that log time `first` maps to
        while True:
            with self._lock:
                while self.paused and not self._step and not self.stopping:
                    origin = None  # timing starts again from the message after the pause
                    self._lock.wait(0.1)
                if self.stopping:
                    break
                if self._retime:
                    origin, self._retime = None, False
                if self.index >= len(self.messages):
                    if not self.loop or not self.messages:
                        break
                    self.index, origin = 0, None
                message = self.messages[self.index]
                if self.paused:  # play_next
                    self._step -= 1
                else:
                    offset = (message.log_time - first) / 1e9 / self.rate
                    now = time.monotonic()
                    if origin is None:
                        origin = now - offset
                    remaining = origin + offset - now
                    if remaining > 0:
                        self._lock.wait(remaining)  # woken early by the services: look again
                        continue
                self.index += 1
            self._publish(message)
        self.finished.set()

    def stop(self) -> None:
        with self._lock:
            self.stopping = True
            self._lock.notify_all()


def given_once(name: str, flag: Any, overrides: Mapping[str, Any]) -> Any:
    """A value given by its flag or by ``-p NAME:=...`` (a launch file's parameters), or None."""
    from led_ros.errors import UsageError, shown

    if name not in overrides:
        return flag
    value = overrides[name].value
    if flag is not None and value != flag:
        raise UsageError(f"{name} is given twice, as an argument and as -p {name}:={shown(value)}: give it once")
    return value


def open_recording(path: Path | None, topic_names: list[str] | None,
                   overrides: Mapping[str, Any]) -> tuple[Any, list[str]]:
    """The recording and the topics to replay (``BAG`` or ``-p bag:=BAG``, ``--topics`` or
    ``-p topics:=[...]``); UsageError, one line, for anything that cannot be replayed."""
    from led_ros.bags.reader import message_class, open_bag
    from led_ros.errors import UsageError

    bag_value = given_once("bag", None if path is None else str(path), overrides)
    if bag_value is None or not str(bag_value):
        raise UsageError("no recording given: replay BAG, or --ros-args -p bag:=BAG")
    names = given_once("topics", topic_names, overrides)
    bag = open_bag(Path(str(bag_value)))
    if names:
        topics = []
        for name in names:
            found = bag.find_topic(name)
            if found is None:
                raise UsageError(f"{bag.path} lacks the topic {name} (recorded: {', '.join(bag.topics) or 'none'})")
            topics.append(found)
    else:
        topics = [t for t, info in bag.topics.items() if info.count > 0]
    if not topics:
        raise UsageError(f"{bag.path} holds no messages to replay")
    for topic in topics:
        message_class(bag.topics[topic].type)
    return bag, topics


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    apply_loopback_default()

    options = _parser().parse_args(non_ros_args(argv, "replay")[1:])
    if not (MIN_RATE <= options.rate <= MAX_RATE and options.delay >= 0 and options.wait_for_all_acked >= 0):
        print(f"replay: error: --rate must be in [{MIN_RATE:g}, {MAX_RATE:g}], --delay and --wait-for-all-acked >= 0",
              file=sys.stderr)
        return finish(2, args)
    import rclpy

    from led_ros.errors import UsageError

    stop = init(argv)
    node = rclpy.create_node("replay")
    player = executor = None
    status = 0
    try:
        bag, topics = open_recording(options.bag, options.topics, node._parameter_overrides)
        for line in bag.recovery_lines():
            print(f"replay: warning: {line}", file=sys.stderr)
        # A replayed clock topic (the sim's /clock, or a namespaced one) is the clock; without one,
        # /clock is published from the log times.
        own_clock = not options.no_clock and not any(t == "/clock" or t.endswith("/clock") for t in topics)
        executor = make_executor()
        player = Player(node, bag, topics, options.rate, options.loop, options.start_paused, own_clock,
                        options.delay)
        player.declare_parameters(str(bag.path), topics)
        count = len(player.messages)
        node.get_logger().info(f"replaying {count} messages on {len(topics)} topics from {bag.path}"
                               + (" (paused: call ~/resume)" if options.start_paused else ""))
        player.thread.start()
        executor.add_node(node)
        spin_until(executor, stop, player.finished.is_set, period=0.05)
        if player.finished.is_set() and not stop.requested:
            # Let the last messages reach their subscribers before the publishers go away; the
            # services answer meanwhile ("the replay is over").
            linger = time.monotonic() + 0.3
            spin_until(executor, stop, lambda: time.monotonic() >= linger, period=0.05)
            if options.wait_for_all_acked > 0:
                deadline = time.monotonic() + options.wait_for_all_acked
                for publisher in player.reliable:
                    publisher.wait_for_all_acked(
                        rclpy.duration.Duration(seconds=max(0.0, deadline - time.monotonic())))
            node.get_logger().info(f"replayed {player.index} messages" + (
                "" if player.exit_when_done else "; staying up until Ctrl-C (exit_when_done false)"))
            # exit_when_done false: up until Ctrl-C, every service answering (a ros2 service call
            # sent to a node that has gone would wait for ever).
            spin_until(executor, stop, lambda: player.exit_when_done, period=0.05)
            # The services go first, and a moment passes before the node goes: a call made
            # from now on waits for the service instead of being taken and never answered.
            for service in player.services:
                node.destroy_service(service)
            gone = time.monotonic() + 0.2
            spin_until(executor, stop, lambda: time.monotonic() >= gone, period=0.05)
    except UsageError as exc:  # the recording, or a -p override out of range or of the wrong type
        print(f"replay: error: {exc}", file=sys.stderr)
        status = 2
    finally:
        if player is not None:
            player.stop()
    return finish(status, args, tear_down([node], status, executor))



if __name__ == "__main__":
    raise SystemExit(main())
