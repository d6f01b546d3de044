"""The record node: chosen topics of a live graph into an MCAP recording, for users without rosbag2.

``ros2 run led_ros record OUTPUT [--topics ir odom ...] [--episodes N] [--ros-args -r __ns:=/robot1]``

It writes what ``ros2 bag record -s mcap --use-sim-time`` would (``led_ros.bags.writer``: the rosbag2
bag-directory layout, one schema per type, the publishers' offered QoS and type hash on each
channel), so ``ros2 bag`` tools, rosbags, mcap-ros2-support and led_ros's own tools read it, and
``led-ros train --demonstrations OUTPUT`` learns from it (a human driving a realtime sim with teleop,
say).

* **Topics.**  By default the graph's: ``ir``, ``odom``, ``cmd_vel``, ``teaching_input``,
  ``markers``, ``/clock``, ``episode/result`` (and ``camera/red``, ``camera/blue`` if published).
  Relative names resolve in the node's namespace.  A topic is subscribed once a publisher of it
  appears, with its type from the graph; until then it is waited for.  ``--all`` records every
  topic that appears.  Each topic's first message is logged (``first message on /markers``), so a
  script can wait until a latched message has arrived.
* **QoS.**  Like rosbag2: reliable if every publisher is, transient-local if every publisher is (so
  the latched ``markers`` arena is recorded even when the recording starts later), keep-last with
  a deep queue (``QUEUE_DEPTH``) so that a recorder slower than the lockstep loop catches up later.
* **Losses are said.**  A reliable stream with one publisher is checked by its publication sequence
  numbers: a gap (the recorder fell further behind than the writers and its queue hold) is logged
  as a warning when it happens, and the count of each stream's missing messages at the end.
* **Time.**  ``--time sim`` (default): a message's log time is its sim time, the stamp it carries
  (the header stamp, the ``/clock`` value, the first marker's stamp) or, for a message without one
  (``cmd_vel``), the latest sim time seen; so a lockstep command gets the stamp
  of the observation it answers.  A latched message (``markers``) is logged when it is received,
  as rosbag2 logs it: at the later of its stamp and the sim time then (an arena published before
  the recording started gets the time of the recording's first step, not its old reset's).
  ``--time wall``: the wall-clock time of arrival, as plain
  ``ros2 bag record``.  The publish time is the log time.
* **Ending.**  Ctrl-C (SIGINT), ``--duration`` seconds, ``--messages`` messages or ``--episodes``
  episode results, whichever comes first; the file is then finished (summary, metadata.yaml).  With
  ``--episodes`` every episode is whole, in either time mode: the recording ends once every
  reliable stream of the last episode has delivered its last step (the result gives the episode's
  start, end and step count) or a message published after the result.  A recorder that was
  descheduled across the episode's end (a loaded machine) gets what it missed only when the writers
  resend it, on their heartbeat, seconds later: it waits for that, and gives up on a stream
  ``CLOSING_SECONDS`` after the episode's last arrival (logging which).  After the result only the
  answers to that episode's steps are kept (the demonstrator's last teaching input, sent just
  after the command that ended the episode), nothing of the next.  A
  killed recorder leaves every completed chunk readable; ``--flush-period`` bounds what a kill loses.
* **Safety.**  An existing recording is never overwritten without ``--force``.  Bad arguments and
  an existing output are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import bisect
import math
import struct
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from led_ros import messages
from led_ros.nodes._ros import apply_loopback_default, finish, init, non_ros_args, spin_until, tear_down

__all__ = ["RecorderNode", "default_topics", "main", "stamp_offset"]

GRAPH_TOPICS = ("odom", "cmd_vel", "teaching_input", "markers", "/clock", "episode/result")


def default_topics() -> list[str]:
    """The graph's topics: every registered task's observation scans, then the rest."""
    from led_ros.tasks import TASK_NAMES, get_task

    scans = [topic for name in TASK_NAMES
             for topic, _ in get_task(name).ros_layout(get_task(name).world()).scan_sizes()]
    return list(dict.fromkeys(scans)) + list(GRAPH_TOPICS)

HIDDEN = ("/rosout", "/parameter_events")
# Wall time, after the last arrival of a message of the last episode, that the recording waits for
# the rest of it: longer than a writer's heartbeat period (Fast DDS: 3 s), which paces the resend of
# what a stalled recorder missed.  Only a stream that never ends with the episode waits this long.
CLOSING_SECONDS = 10.0
UNSTAMPED_WAIT_NS = 200_000_000  # wall time after its arrival that an unstamped message waits for its sim time
# Keep-last depth of the recorder's own subscriptions.  While the Python callbacks fall behind (a
# loaded machine, a loop faster than the recording), the DDS threads keep accepting into this queue.
# At depth 1000, a recorder under cProfile lost a fifth of every stream of a 6000-step lockstep
# episode, silently: the writers' 1000 and the readers' 1000 both overran.  Memory grows only with
# what is queued: the same peak RSS at depth 100000 as at 1000 (158 and 163 MB on that episode).
# It is not unbounded: a recorder running a quarter of the time still lost 1,526 to 1,669 of each
# 9000-step stream (2,290 and more at depth 5000), and says so (below).
QUEUE_DEPTH = 100_000


def stamp_offset(msg_class: Any) -> tuple[int, bool] | None:
    """Where a message's sim time sits in its CDR bytes: (offset, in a sequence?) or None.

    Offset 4 (after the encapsulation header) for a message starting with a ``std_msgs/Header`` or
    a ``builtin_interfaces/Time`` (LaserScan, Odometry, TwistStamped, Clock); offset 8 for a
    sequence of such messages (MarkerArray: the first marker's stamp, after the length).
    """
    fields = list(msg_class.get_fields_and_field_types().items())
    if not fields:
        return None
    _, first = fields[0]
    if first in ("std_msgs/Header", "builtin_interfaces/Time"):
        return 4, False
    if first.startswith("sequence<") and len(fields) == 1:
        inner = first[len("sequence<"):-1]
        if "/" in inner:
            import importlib

            package, name = inner.split("/")
            try:
                element = getattr(importlib.import_module(f"{package}.msg"), name)
            except (ImportError, AttributeError):
                return None
            if stamp_offset(element) == (4, False):
                return 8, True
    return None


def _stamp_of(data: bytes, offset: tuple[int, bool] | None) -> int | None:
    """The sim time (ns) in a message's CDR bytes at ``offset`` (``stamp_offset``), or None."""
    if offset is None or len(data) < offset[0] + 8:
        return None
    little = data[1] == 1
    if offset[1] and struct.unpack_from("<I" if little else ">I", data, 4)[0] == 0:
        return None  # an empty sequence (a MarkerArray without markers)
    sec, nanosec = struct.unpack_from("<iI" if little else ">iI", data, offset[0])
    return max(sec, 0) * 1_000_000_000 + nanosec


class RecorderNode:
    """The recording logic around an rclpy node: discovery, subscriptions, sim time, limits."""

    def __init__(self, node: Any, writer: Any, topics: Sequence[str], record_all: bool, time_source: str,
                 limits: dict[str, float], flush_period: float, log: Callable[[str], None],
                 warn: Callable[[str], None] | None = None) -> None:
        from rclpy.qos import QoSProfile

        self.node = node
        self.writer = writer
        self.wanted = [self._resolve(t) for t in topics]
        self.record_all = record_all
        self.time_source = time_source
        self.limits = limits
        self.log = log
        self.warn = warn or log
        self.subscriptions: dict[str, Any] = {}
        self.sim_ns = 0
        # Unstamped messages awaiting their sim time: (source time, arrival time, topic, data, is_result).
        self.pending: list[tuple[int, int, str, bytes, bool]] = []
        self.latched_waiting: list[tuple[str, bytes, int, bool]] = []  # latched ones awaiting the first sim time
        # Per stamped topic, (source time, sim stamp) of its recent messages, in publication order.
        self.published: dict[str, list[tuple[int, int]]] = {}
        self.last_source: dict[str, int] = {}  # stamped topic -> source time of its newest message
        self.last_arrival: dict[str, int] = {}  # stamped topic -> when its newest message arrived
        # Every per-step stream (not latched) -> (source time, stamp or None, arrival time) of its newest
        # message, those dropped after the last result included: how far each has delivered.
        self.newest: dict[str, tuple[int, int | None, int]] = {}
        self.reliable: set[str] = set()  # the streams whose missed messages are resent
        self.heard: set[str] = set()  # topics a message has arrived on (each is logged once)
        # Loss accounting, by each writer's publication sequence numbers.  rmw gives no writer id with a
        # message, so only a reliable stream with exactly one publisher is checked.
        self.sole_publisher: set[str] = set()
        self.last_sequence: dict[str, int] = {}
        self.lost: dict[str, int] = {}
        self.results = 0
        self.closing: int | None = None  # source time of the last episode's result
        self.closing_stamp = 0  # the latest step of the last episode (its stamp)
        # The last episode's (start, last step, final state) stamps, from its result; None for a result
        # of another kind.
        self.closing_steps: tuple[int, int, int] | None = None
        self.final_state_topics = {self._resolve(t) for t in messages.FINAL_STATE_TOPICS}
        self._closing_deadline = 0.0
        self.started = time.monotonic()
        self.done = False
        self._qos_class = QoSProfile
        self._last_flush = time.monotonic()
        self.flush_period = flush_period
        self.discover()
        node.create_timer(0.1, self.discover)
        node.create_timer(0.05, self.check_limits)

    def _resolve(self, name: str) -> str:
        return self.node.resolve_topic_name(name)

    def discover(self) -> None:
        """Subscribe to every wanted topic that now has a publisher (stamped topics first: when several
        messages are ready at once, the executor takes them in subscription order)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

        from led_ros.bags.reader import BagError, message_class
        from led_ros.bags.writer import qos_from_rclpy

        self._count_publishers()
        found = []
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions:
                continue
            if topic not in self.wanted and not (self.record_all and topic not in HIDDEN):
                continue
            if len(types) != 1:
                self.log(f"not recording {topic}: its publishers disagree on the type ({', '.join(types)})")
                self.subscriptions[topic] = None
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            try:
                cls = message_class(types[0])
            except BagError as exc:  # the type is not installed
                self.log(f"not recording {topic}: {exc}")
                self.subscriptions[topic] = None
                continue
            found.append((stamp_offset(cls) is None, topic, types[0], cls, infos))
        for _, topic, type_name, cls, infos in sorted(found, key=lambda f: (f[0], f[1])):
            profiles = [i.qos_profile for i in infos]
            self.writer.add_topic(topic, type_name, [qos_from_rclpy(p) for p in profiles],
                                  str(infos[0].topic_type_hash))
            reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
            latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
            qos = self._qos_class(history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
                                  reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            self.subscriptions[topic] = self.node.create_subscription(
                cls, topic, self._callback(topic, stamp_offset(cls), topic.endswith("/episode/result"), latched,
                                           reliable), qos, raw=True)
            self.log(f"recording {topic} ({type_name})")

    def _count_publishers(self) -> None:
        """Which reliable streams have one publisher; a stream whose publishers changed starts its
        sequence afresh (a new writer counts from 1)."""
        sole = {topic for topic in self.reliable if self.node.count_publishers(topic) == 1}
        for topic in sole ^ self.sole_publisher:
            self.last_sequence.pop(topic, None)
        self.sole_publisher = sole

    def _count_lost(self, topic: str, sequence: int | None) -> None:
        """Count the messages a gap in ``topic``'s publication sequence says never arrived (only
        ``sole_publisher`` streams: reliable, not latched, one publisher)."""
        if sequence is None or topic not in self.sole_publisher:
            return
        last = self.last_sequence.get(topic)
        self.last_sequence[topic] = sequence
        if last is not None and sequence > last + 1:
            if topic not in self.lost:
                self.warn(f"messages lost on {topic}: the recorder fell further behind its publishers than "
                          "they and its queue hold (the count comes at the end)")
            self.lost[topic] = self.lost.get(topic, 0) + sequence - last - 1

    def _callback(self, topic: str, offset: tuple[int, bool] | None, is_result: bool,
                  latched: bool, reliable: bool) -> Callable[[bytes, dict], None]:
        if reliable and not latched:
            self.reliable.add(topic)

        def callback(data: bytes, info: dict) -> None:
            if self.done:
                return
            if topic not in self.heard:
                self.heard.add(topic)
                self.log(f"first message on {topic}")
            self._count_lost(topic, info.get("publication_sequence_number"))
            source = int(info.get("source_timestamp") or time.time_ns())
            stamp = _stamp_of(data, offset)
            if not latched and source >= self.newest.get(topic, (0, None, 0))[0]:
                self.newest[topic] = (source, stamp, time.time_ns())
            if self.closing is not None:
                if source <= self.closing:  # published before the last result: its episode's
                    self._closing_deadline = time.monotonic() + CLOSING_SECONDS
                    if stamp is not None:
                        self.closing_stamp = max(self.closing_stamp, stamp)
                elif stamp is None or stamp > self.closing_stamp:
                    self._check_done()
                    return  # published after it, and not an answer to one of its steps
            if self.time_source == "wall":
                if stamp is not None and not latched:
                    self.sim_ns = max(self.sim_ns, stamp)
                    self._published(topic, source, stamp)
                if not latched:
                    self._heard_stream(topic, source)
                self._write(topic, data, time.time_ns(), source, is_result, source)
                return
            if stamp is None:
                # No stamp: its sim time is that of the latest stamped message published before it,
                # known once every active stamped topic has delivered a message published after it
                # (each publisher's messages arrive in order), or 0.2 s after it arrived.  So a lockstep
                # command gets the stamp of the observation it answers, even when it arrives first.
                self.pending.append((source, time.time_ns(), topic, data, is_result))
                self._resolve_ready()
                return
            if latched:
                # A latched message (the arena) may be an old one, re-sent to the late subscriber:
                # as rosbag2 does, it is logged when it is received, here in sim time.  Before any
                # per-step message that time is not known yet: it waits for the first one.
                if not self.last_source:
                    self.latched_waiting.append((topic, data, stamp, is_result))
                    return
                stamp = max(stamp, self.sim_ns)
            else:  # the per-step streams gate the unstamped messages (not the arena)
                self._heard_stream(topic, source)
                self._write_latched(stamp)
            self._published(topic, source, stamp)
            self.sim_ns = max(self.sim_ns, stamp)
            self._write(topic, data, stamp, stamp, is_result, source)
            if self.pending:
                self._resolve_ready()

        return callback

    def _published(self, topic: str, source: int, stamp: int) -> None:
        """Keep a stamped message's (source time, stamp), by which ``_sim_time_at`` stamps the rest."""
        entries = self.published.setdefault(topic, [])
        bisect.insort(entries, (source, stamp))
        if len(entries) > 20000:
            del entries[:-10000]

    def _heard_stream(self, topic: str, source: int) -> None:
        self.last_source[topic] = max(self.last_source.get(topic, 0), source)
        self.last_arrival[topic] = time.time_ns()

    def _active_sources(self, now: int) -> list[int]:
        """The newest source time of each stamped stream heard within the last second (by arrival,
        so that a recorder which fell behind still counts the streams whose messages it is taking)."""
        return [self.last_source[t] for t, arrived in self.last_arrival.items() if now - arrived < 1_000_000_000]

    def _write_latched(self, now: int | None) -> None:
        """The latched messages that waited for the recording's first sim time ``now`` (None: their own)."""
        for topic, data, stamp, is_result in self.latched_waiting:
            t = stamp if now is None else max(stamp, now)
            self.sim_ns = max(self.sim_ns, t)
            self._write(topic, data, t, t, is_result)
        self.latched_waiting = []

    def _sim_time_at(self, source: int) -> int:
        """The latest sim stamp among stamped messages published at or before ``source``.

        Each topic's list is in publication order and its stamps grow with it, so each topic's
        latest message published by then is found by bisection.  (Topics arrive in any order
        among themselves: a slow demonstrator's teaching input can come after the sim's next step.)
        """
        latest = [entries[i - 1][1] for entries in self.published.values()
                  if (i := bisect.bisect_right(entries, (source, math.inf))) > 0]
        if latest:
            return max(latest)
        firsts = [entries[0][1] for entries in self.published.values() if entries]
        # Published before every stamped message kept: the earliest known time.
        return min(firsts) if firsts else self.sim_ns

    def _resolve_ready(self, everything: bool = False) -> None:
        """Write, in order, the unstamped messages whose sim time is known (all if ``everything``)."""
        now = time.time_ns()
        active = self._active_sources(now)
        while self.pending:
            source, arrived, topic, data, is_result = self.pending[0]
            # The wait runs from the arrival, not the publication: a recorder that fell behind (a
            # loaded machine) first takes the stamped messages queued behind this one.
            if not everything and (not any(self.published.values())  # no sim time known yet: wait for one
                                   or not (now - arrived > UNSTAMPED_WAIT_NS
                                           or (active and all(t > source for t in active)))):
                break
            self.pending.pop(0)
            t = self._sim_time_at(source)
            self._write(topic, data, t, t, is_result, source)

    def _write(self, topic: str, data: bytes, log_time: int, publish_time: int, is_result: bool,
               source: int = 0) -> None:
        """Write one message; ``source``: its publication (source) time, for a result."""
        self.writer.write(topic, data, log_time, publish_time)
        if is_result:
            self.results += 1
            if self.limits.get("episodes") and self.results >= self.limits["episodes"]:
                # The result can arrive before the last messages of its episode (each topic is its
                # own queue): the recording ends once every stream has delivered them.
                self.closing, self._closing_deadline = source, time.monotonic() + CLOSING_SECONDS
                self.closing_stamp = self.sim_ns
                self.closing_steps = _episode_steps(data)
        self._check_done()

    def finish(self) -> None:
        """Write what is still pending (at the end of the recording)."""
        self._write_latched(None)
        self._resolve_ready(everything=True)
        if self.lost:
            self.warn("the recording misses messages its publishers sent: "
                     + ", ".join(f"{n} on {topic}" for topic, n in sorted(self.lost.items())))

    def unfinished_streams(self) -> list[str]:
        """The reliable streams that have not yet delivered the last episode's end (``--episodes``).

        A stream is done once its newest message was published after the result, or is the
        episode's last step or later (the final state for ``odom`` and ``/clock``; for an unstamped
        stream, such as a command: the step of the latest stamped message published before it, the
        observation it answers).  A stream whose newest message is older than the episode's start
        took no part in it.  For a result of another kind (no start or step count), every stream
        heard in the last second must have published after the result."""
        assert self.closing is not None
        now = time.time_ns()
        unfinished = []
        for topic, (source, stamp, arrived) in self.newest.items():
            if topic not in self.reliable or source > self.closing:
                continue
            if self.closing_steps is None:
                if now - arrived < 1_000_000_000:
                    unfinished.append(topic)
                continue
            start, last_step, final_state = self.closing_steps
            step = self._sim_time_at(source) if stamp is None else stamp
            if start <= step < (final_state if topic in self.final_state_topics else last_step):
                unfinished.append(topic)
        return unfinished

    def _check_done(self) -> None:
        limits = self.limits
        episodes_done = False
        if self.closing is not None:
            unfinished = self.unfinished_streams()
            if not unfinished:
                episodes_done = True
            elif time.monotonic() > self._closing_deadline:
                self.log(f"ending the recording without the end of the last episode on {', '.join(unfinished)}: "
                         f"nothing of it arrived for {CLOSING_SECONDS:g} s")
                episodes_done = True
        if ((limits.get("messages") and self.writer.message_count >= limits["messages"]) or episodes_done
                or (limits.get("duration") and time.monotonic() - self.started >= limits["duration"])):
            self.done = True

    def check_limits(self) -> None:
        """The periodic checks: late unstamped messages, the limits, the flush period."""
        if self.done:
            return
        if self.pending:
            self._resolve_ready()
        self._check_done()
        if self.done:
            return
        if self.flush_period > 0 and time.monotonic() - self._last_flush >= self.flush_period:
            self.writer.flush()
            self._last_flush = time.monotonic()


def _episode_steps(data: bytes) -> tuple[int, int, int] | None:
    """The (start, last step, final state) stamps (ns) of an ``episode/result`` (its stamp is the
    final state's, one step after the last step); None if the message is not one."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    try:
        msg = deserialize_message(data, DiagnosticArray)
        result = messages.result_from_msg(msg)
    except Exception:  # noqa: BLE001 (another type on an episode/result topic, or a malformed result)
        return None
    start, steps = messages.result_start_ns(result), result["steps"]
    end = messages.ns_from_time(msg.header.stamp)
    return start, (end - (end - start) // steps if steps > 0 else end), end


def _parser() -> argparse.ArgumentParser:
    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> NoReturn:  # one line, exit 2
            self.exit(2, f"record: error: {message}\n")

    parser = Parser(prog="record", description=__doc__.split("\n\n")[0],
                    formatter_class=argparse.RawDescriptionHelpFormatter,
                    usage="record [-h] OUTPUT [options] [--ros-args ...]")
    parser.add_argument("output", type=Path, help="bag directory to create (or a path ending in .mcap)")
    topics = default_topics()
    parser.add_argument("--topics", nargs="+", default=topics, metavar="TOPIC",
                        help="topics to record (relative names resolve in the node's namespace); "
                             "default: " + " ".join(topics))
    parser.add_argument("--all", action="store_true", help="record every topic that appears (not /rosout, "
                                                          "/parameter_events)")
    parser.add_argument("--force", action="store_true", help="overwrite an existing recording")
    parser.add_argument("--time", choices=("sim", "wall"), default="sim", help="log times: sim time (default) "
                                                                               "or wall-clock arrival")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of wall time")
    parser.add_argument("--messages", type=int, metavar="N", help="stop after N messages")
    parser.add_argument("--episodes", type=int, metavar="N", help="stop after N episode/result messages")
    parser.add_argument("--chunk-size", type=int, default=256 * 1024, metavar="BYTES",
                        help="MCAP chunk size (default 262144)")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    parser.add_argument("--flush-period", type=float, default=2.0, metavar="S",
                        help="end the current chunk at least every S s of wall time (0: only when full)")
    return parser


# The options, as read-only parameters (``ros2 param list /record``, ``ros2 param get /record
# duration``): name: (option attribute, description).  An unset limit is 0.
PARAMETERS: dict[str, tuple[str, str]] = {
    "output": ("output", "the recording being written (OUTPUT)"),
    "topics": ("topics", "the topics recorded, as given (--topics; relative names in the node's namespace)"),
    "all": ("all", "bool: every topic that appears is recorded (--all)"),
    "force": ("force", "bool: an existing recording was overwritten (--force)"),
    "time": ("time", "log times: sim (the messages' stamps) or wall (arrival) (--time)"),
    "duration": ("duration", "s of wall time after which the recording ends; 0 = no limit (--duration)"),
    "messages": ("messages", "messages after which the recording ends; 0 = no limit (--messages)"),
    "episodes": ("episodes", "episode results after which the recording ends; 0 = no limit (--episodes)"),
    "chunk_size": ("chunk_size", "bytes: MCAP chunk size (--chunk-size)"),
    "compression": ("compression", "zstd, lz4 or none (--compression)"),
    "flush_period": ("flush_period", "s of wall time: the longest a chunk stays open; 0 = until full (--flush-period)"),
}


def declare_options(node: Any, options: argparse.Namespace) -> None:
    """Declare the recorder's options as read-only parameters, with the values of its arguments.

    They are set by the arguments only: a ``-p`` for one of them would show a value the recording
    does not use, so it is refused (UsageError, one line), as is a parameter the node does not have.
    """
    from led_ros.errors import UsageError
    from led_ros.nodes._ros import declare_parameters

    given = sorted(set(node._parameter_overrides) & set(PARAMETERS))
    if given:
        flag = given[0].replace("_", "-")
        raise UsageError(f"record takes its options as arguments (--{flag} ...), not as -p {given[0]}:=")
    values = {}
    for name, (attribute, text) in PARAMETERS.items():
        value = getattr(options, attribute)
        if name == "output":
            value = str(value)
        elif name == "topics":
            value = [str(t) for t in value]
        elif name in ("duration", "flush_period"):
            value = float(value or 0.0)
        elif name in ("messages", "episodes", "chunk_size"):
            value = int(value or 0)
        values[name] = (value, text)
    declare_parameters(node, values, read_only=PARAMETERS)


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    apply_loopback_default()

    options = _parser().parse_args(non_ros_args(argv, "record")[1:])
    for name in ("duration", "messages", "episodes"):
        value = getattr(options, name)
        if value is not None and not value > 0:
            print(f"record: error: --{name} must be > 0, got {value}", file=sys.stderr)
            return finish(2, args)
    if options.chunk_size < 1 or options.flush_period < 0:
        print("record: error: --chunk-size must be >= 1 and --flush-period >= 0", file=sys.stderr)
        return finish(2, args)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from led_ros.bags.writer import BagWriter
    from led_ros.errors import UsageError

    stop = init(argv)
    node = rclpy.create_node("record")
    try:
        declare_options(node, options)
        writer = BagWriter(options.output, force=options.force, chunk_size=options.chunk_size,
                           compression=options.compression)
    except UsageError as exc:
        print(f"record: error: {exc}", file=sys.stderr)
        return finish(2, args, tear_down([node], 2))
    log = node.get_logger().info
    recorder = executor = None
    try:
        recorder = RecorderNode(node, writer, options.topics, options.all, options.time,
                                {"duration": options.duration, "messages": options.messages,
                                 "episodes": options.episodes}, options.flush_period, log,
                                node.get_logger().warning)
        # Not make_executor's EventsExecutor: Jazzy's (rclpy 7.1) cannot take the raw (serialized)
        # messages recorded here ("SystemError: null argument to internal routine").
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin_until(executor, stop, lambda: recorder.done, period=0.05)
    finally:
        if recorder is not None:
            recorder.finish()
        writer.close()
        node.get_logger().info(f"recorded {writer.message_count} messages on {len(writer.topics)} topics "
                               f"into {writer.directory}")
    return finish(0, args, tear_down([node], executor=executor))



if __name__ == "__main__":
    raise SystemExit(main())
