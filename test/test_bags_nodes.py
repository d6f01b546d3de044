"""The record and replay nodes on a live graph (separate processes, DDS on loopback).

* The ``record`` node records a lockstep sim + demonstrator episode; the file holds what the engine
  serializer writes for the same trial (``led_ros.bags.rollouts``): same topics, types, counts,
  stamps and log times, frames, offered QoS, type hashes and definitions, values equal up to the
  float32 of the IR messages.  Both independent readers decode it.
* ``replay`` republishes a recording into a live subscriber: every message, in order, with the
  recorded timing (``--rate``), ``/clock`` from the bag, paused start and ``~/play_next``.
* A record node killed with SIGKILL mid-episode leaves a file whose completed chunks come back.

Every process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and this module's ROS_DOMAIN_ID (held by
this process alone, test/domains.py).  All waits are bounded polls.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import math
import os
import re
import signal
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the probe's own participant

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

import graph_processes
from deadlines import deadline
from domains import domain_id
from led_ros import messages as m
from led_ros.bags.reader import message_class, open_bag
from led_ros.core.network import NetworkShape
from led_ros.tasks.exploration.world import ExplorationConfig
from led_ros.worlds.arena import make_trials
from recordings import record_controller

DOMAIN_ID = domain_id("bags-nodes")
TRIAL = {"seed": 6, "index": 2, "steps": 200}
WORLD = dataclasses.replace(ExplorationConfig(), trial_steps=TRIAL["steps"])
TOPICS = ("/markers", "/ir", "/clock", "/odom", "/cmd_vel", "/teaching_input", "/episode/result")


def start(name: str, args: list[str], logs: Path, domain: int = DOMAIN_ID) -> subprocess.Popen:
    return graph_processes.start(name, args, logs, domain)


class Probe(graph_processes.Probe):
    def __init__(self, domain: int = DOMAIN_ID) -> None:
        super().__init__(domain, "bags_probe")
        self.domain = domain


@contextlib.contextmanager
def sim_graph(logs: Path, domain: int = DOMAIN_ID) -> Iterator[tuple[dict[str, subprocess.Popen], Probe, Path]]:
    """A lockstep sim (autostart off, no resend) driven by the demonstrator, and the test's probe."""
    procs = {
        "sim": start("sim", ["sim", "--ros-args", "-p", f"trial_seed:={TRIAL['seed']}", "-p",
                             f"trial_index:={TRIAL['index']}", "-p", f"trial_steps:={TRIAL['steps']}",
                             "-p", "autostart:=false",
                             # This module counts messages: no lockstep resend of a waiting step
                             # (a slow demonstrator under load would have it recorded twice).
                             "-p", "resend_period:=0.0"], logs, domain),
        "demonstrator": start("demonstrator", ["demonstrator", "--ros-args", "-p", "drive:=true"], logs, domain),
    }
    probe = Probe(domain)
    try:
        assert probe.spin_until(lambda: probe.subscribers_by("/ir", "demonstrator") == 1
                                and probe.subscribers_by("/cmd_vel", "sim") == 1, 60), \
            {n: (logs / f"{n}.err").read_text()[-2000:] for n in procs}
        yield procs, probe, logs
    finally:
        probe.close()
        for proc in procs.values():
            graph_processes.stop(proc)


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """The module's graph (sim_graph), shared by the tests that do not need its sim clock at 0."""
    with sim_graph(tmp_path_factory.mktemp("graph")) as g:
        yield g


@pytest.fixture
def fresh_graph(tmp_path):
    """A graph of its own, in a ROS domain of its own: its sim clock starts at 0, whatever episodes
    the module's graph has run before (test order is not fixed)."""
    logs = tmp_path / "graph"
    logs.mkdir()
    with sim_graph(logs, domain_id("bags-nodes-fresh")) as g:
        yield g


_RECORDER_NAMES = itertools.count()


@contextlib.contextmanager
def running_recorder(probe: Probe, logs: Path, target: Path, extra: Sequence[str] = (),
                     reset: bool = False) -> Iterator[subprocess.Popen]:
    """The record node, once it listens to every graph topic (and then the sim reset, if ``reset``);
    killed at the end if it still runs, so a failed test leaves no recorder behind.

    Each recorder has a node name of its own: a recorder killed by an earlier test keeps its
    subscriptions in the graph until its lease runs out, and a wait for any node called ``record``
    counted them and let an episode start before this one listened (its first 14 to 1370 steps
    of cmd_vel and teaching_input were not recorded)."""
    name = f"record_{next(_RECORDER_NAMES)}"
    recorder = start("record", ["record", str(target), *extra, "--ros-args", "-r", f"__node:={name}"], logs,
                     probe.domain)
    try:
        assert probe.spin_until(lambda: all(probe.subscribers_by(t, name) == 1 for t in TOPICS), 60), \
            (logs / "record.err").read_text()[-2000:] + (logs / "record.out").read_text()[-2000:]
        if reset:
            state = json.loads(probe.trigger("/reset").message)
            assert state["trial"] == TRIAL["index"]
        yield recorder
    finally:
        graph_processes.stop(recorder)


def wait_for_the_latched_arena(probe: Probe, logs: Path) -> None:
    """Until the recorder has the arena of an earlier reset: the old arena reaches a late subscriber on
    its own schedule, and a reset before then replaces it in the sim's keep-last-1 history."""
    assert probe.spin_until(lambda: "first message on /markers" in (logs / "record.err").read_text(), 30), \
        (logs / "record.err").read_text()[-2000:]


def decoded(bag, topic: str) -> list:
    decoder = bag.decoder(topic)
    return [(m.log_time, decoder(m.data)) for m in bag.messages([topic])]


def close_values(a, b, path: str = "") -> None:
    """Two decoded messages equal field by field, floats to 1e-6 (the graph's IR is float32)."""
    fields = getattr(type(a), "__slots__", None)  # a decoded message: compare its fields
    if fields and not isinstance(a, (str, bytes)):
        assert type(a).__name__ == type(b).__name__, path
        for name in fields:
            close_values(getattr(a, name), getattr(b, name), f"{path}.{name}")
    elif isinstance(a, (list, tuple, np.ndarray)) and not isinstance(a, (str, bytes)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            close_values(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=0, abs_tol=1e-6), (path, a, b)
    else:
        assert a == b, (path, a, b)


def test_record_and_replay_executables_resolve_like_ros2_run():
    for exe in ("record", "replay"):
        path = graph_processes.executable(exe)
        assert path.is_file() and os.access(path, os.X_OK), path
        done = subprocess.run([str(path), "--help"], env=graph_processes.node_env(DOMAIN_ID), capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 0 and "usage" in done.stdout.lower(), done.stderr


def test_record_node_writes_what_the_serializer_writes(fresh_graph, tmp_path):
    """A graph recording and the pymunk serializer's file of the same trial are the same recording
    (log times and stamps too: the serializer's clock starts at 0, so the sim is a fresh one)."""
    from test_bags import read_mcap_ros2, read_rosbags

    procs, probe, logs = fresh_graph
    with running_recorder(probe, logs, tmp_path / "live", ["--episodes", "1"], reset=True) as recorder:
        assert recorder.wait(timeout=deadline(60)) == 0, (logs / "record.err").read_text()[-3000:]
    live = open_bag(tmp_path / "live")
    assert not live.recovered
    made = open_bag(record_controller(
        tmp_path / "made", "exploration", WORLD, make_trials(WORLD, TRIAL["seed"], 1, TRIAL["index"]), None,
        NetworkShape(6, 6, 2), trial_seed=TRIAL["seed"], first=TRIAL["index"], engine="pymunk"))
    assert set(live.topics) == set(made.topics) == set(TOPICS)
    for topic in TOPICS:
        a, b = live.topics[topic], made.topics[topic]
        assert (a.type, a.count, a.qos, a.type_hash, a.definition, a.message_encoding) == \
            (b.type, b.count, b.qos, b.type_hash, b.definition, b.message_encoding), topic
        ours, theirs = decoded(live, topic), decoded(made, topic)
        assert [t for t, _ in ours] == [t for t, _ in theirs], topic  # every log time, cmd_vel's too
        for (_, x), (_, y) in zip(ours, theirs):
            if topic == "/episode/result":
                assert m.result_from_msg(x) == m.result_from_msg(y)
            else:
                close_values(x, y, topic)
    # The two independent readers decode the record node's file too.
    by_mcap, by_rosbags = read_mcap_ros2(tmp_path / "live"), read_rosbags(tmp_path / "live")
    assert {t: len(v) for t, v in by_mcap.items()} == {t: len(v) for t, v in by_rosbags.items()} == \
        {t: live.topics[t].count for t in TOPICS}
    assert [e[0] for e in by_mcap["/cmd_vel"]] == [e[0] for e in by_rosbags["/cmd_vel"]] == \
        [k * 50_000_000 for k in range(TRIAL["steps"])]


def run_unrecorded_episode(probe: Probe) -> dict:
    """One whole episode of the graph's sim with nobody recording; its reset state."""
    state = json.loads(probe.trigger("/reset").message)
    assert probe.spin_until(lambda: json.loads(probe.trigger("/episode_status").message)["reason"] != "running", 60)
    return state


@pytest.mark.parametrize("time_source", ["sim", "wall"])
def test_every_recorded_episode_is_whole_and_an_old_arena_is_logged_on_receipt(graph, tmp_path, time_source):
    """`record --episodes 2` in either time mode: both episodes whole (every step's ir, cmd_vel and
    teaching_input, up to its result).  The latched arena of a reset before the recording began
    arrives first; it is logged when received (sim time: the recording's first step), so the bag
    lasts as long as its two episodes, not from that old reset."""
    procs, probe, logs = graph
    steps = 1500  # full-length episodes: the recorder falls behind the lockstep loop, as in use
    assert probe.set_parameter("/sim", "trial_steps", steps)
    try:
        run_unrecorded_episode(probe)  # its arena stays latched
        with running_recorder(probe, logs, tmp_path / "two", ["--episodes", "2", "--time", time_source]) as recorder:
            wait_for_the_latched_arena(probe, logs)
            first = run_unrecorded_episode(probe)
            run_unrecorded_episode(probe)
            assert recorder.wait(timeout=deadline(30)) == 0, (logs / "record.err").read_text()[-3000:]
    finally:
        assert probe.set_parameter("/sim", "trial_steps", TRIAL["steps"])
    bag = open_bag(tmp_path / "two")
    counts = {t: bag.topics[t].count for t in TOPICS}
    ns = lambda t: t.sec * 10**9 + t.nanosec  # noqa: E731
    observed = [ns(d.header.stamp) for _, d in decoded(bag, "/ir")]
    taught = {ns(d.header.stamp) for _, d in decoded(bag, "/teaching_input")}
    # The steps that lost their pair, as runs [first, last]: a lost start (late discovery) tells from
    # a lost middle (a queue).
    untaught: list[list[int]] = []
    for k in (k for k, stamp in enumerate(observed) if stamp not in taught):
        if untaught and untaught[-1][1] == k - 1:
            untaught[-1][1] = k
        else:
            untaught.append([k, k])
    # /clock is best-effort (msg_docs/topics.md): what the transport could not hold while the recorder
    # was descheduled is gone, by design (a fresh-clone CI run kept 2,791 of 3,002).  The reliable
    # streams are whole.
    assert 0 < counts.pop("/clock") <= 2 * (steps + 1)
    assert counts == {"/markers": 3, "/ir": 2 * steps, "/cmd_vel": 2 * steps, "/teaching_input": 2 * steps,
                      "/odom": 2 * (steps + 1), "/episode/result": 2}, (counts, untaught)
    if time_source == "wall":
        # The log is in arrival order (each topic its own queue), so publication is compared: nothing
        # was published after the last result but the answer to its last step (the demonstrator
        # sends its teaching input just after the command that ended the episode).
        ended = [m.publish_time for m in bag.messages() if m.topic == "/episode/result"][-1]
        assert {m.topic for m in bag.messages() if m.publish_time > ended} <= {"/teaching_input"}
    else:  # nothing after the last result: its stamp (the final state's, as odom's and /clock's) is the last
        ended = [m.log_time for m in bag.messages() if m.topic == "/episode/result"][-1]
        assert bag.messages()[-1].log_time == ended
    if time_source == "sim":
        start_ns = int(first["start_stamp"]["sec"]) * 10**9 + int(first["start_stamp"]["nanosec"])
        times = [m.log_time for m in bag.messages()]
        assert min(times) == start_ns, (min(times), start_ns)
        assert max(times) - min(times) == (2 * steps + 1) * 50_000_000  # two episodes and nothing more


@contextlib.contextmanager
def one_recorded_episode(probe: Probe, logs: Path, target: Path,
                         steps: int) -> Iterator[tuple[subprocess.Popen, Callable[[], dict], dict[str, int]]]:
    """A recorder of one episode (``--episodes 1``) listening, then the sim reset for an episode of
    ``steps``: yields the recorder, the episode's status, and the messages each stream of the
    episode has (``/clock`` aside).  The recorder has ended, with status 0, when the block ends."""
    assert probe.set_parameter("/sim", "trial_steps", steps)
    # The arena of an earlier reset (by a test before this one) is latched: recorded too.
    old_arena = probe.trigger("/episode_status").success
    published = {"/markers": 1 + int(old_arena), "/ir": steps, "/cmd_vel": steps, "/teaching_input": steps,
                 "/odom": steps + 1, "/episode/result": 1}
    try:
        with running_recorder(probe, logs, target, ["--episodes", "1"]) as recorder:
            if old_arena:
                wait_for_the_latched_arena(probe, logs)
            probe.trigger("/reset")
            yield recorder, lambda: json.loads(probe.trigger("/episode_status").message), published
            assert recorder.wait(timeout=deadline(120)) == 0, (logs / "record.err").read_text()[-3000:]
    finally:
        assert probe.set_parameter("/sim", "trial_steps", TRIAL["steps"])


def recorded_or_lost(logs: Path, target: Path, steps: int) -> tuple[dict[str, int], dict[str, int]]:
    """Per topic of a one-episode recording: the messages recorded plus those the recorder reported
    lost; and those reported lost.  /clock is best-effort (the profile of rclpy's TimeSource): what
    the transport could not hold is gone, by design, so it is only bounded."""
    bag = open_bag(target)
    counts = {t: bag.topics[t].count for t in TOPICS if t != "/clock"}
    assert 0 < bag.topics["/clock"].count <= steps + 1
    lost = reported_losses(logs)
    return {t: counts[t] + lost.get(t, 0) for t in counts}, lost


@pytest.mark.parametrize("stall", ["mid-episode", "past-the-end", "past-the-writers"])
def test_a_recorder_that_stalls_loses_nothing(graph, tmp_path, stall):
    """A recorder that stops for a while (SIGSTOP: a descheduled process on a loaded machine) while the
    lockstep loop runs on keeps every message of the reliable streams: their writers keep the last
    1000 (keep-last 10 lost 99 of each here, the ones the transport could not hold).

    * ``mid-episode``: the stall covers 200 steps of a long episode, and the loop still runs at SIGCONT.
    * ``past-the-end``: the episode ends during the stall, so nothing new is published after it.  The
      missed messages come only when their writers resend them (on a heartbeat, seconds later); the
      recording waits for them (with a 1 s closing wait it ended with about a third of each stream).
    * ``past-the-writers``: the stall covers 1500 steps, more than the writers keep, so messages are
      lost; the recorder says how many of each stream, and the count is exact."""
    procs, probe, logs = graph
    stalled_steps = {"mid-episode": 200, "past-the-writers": 1500}.get(stall)
    # past-the-end: the stall covers 300 steps, under 1000; past-the-writers: 1500 from step 300
    steps = {"mid-episode": 3000, "past-the-end": 600, "past-the-writers": 2500}[stall]
    with one_recorded_episode(probe, logs, tmp_path / "stalled", steps) as (recorder, status, published):
        assert probe.spin_until(lambda: status()["steps"] >= (100 if stall == "mid-episode" else 300), 60)
        recorder.send_signal(signal.SIGSTOP)
        try:
            stopped_at = status()["steps"]
            if stalled_steps:  # the loop runs on for that many steps (each 7 messages)
                assert probe.spin_until(lambda: status()["steps"] >= stopped_at + stalled_steps, 60)
            else:
                assert probe.spin_until(lambda: status()["reason"] != "running", 60)
                probe.spin_until(lambda: False, 2.0)  # and 2 s more: the recorder heard nothing for that long
        finally:
            recorder.send_signal(signal.SIGCONT)
        resumed = status()
        assert (resumed["reason"] == "running") == (stall != "past-the-end"), (stopped_at, resumed)
    recorded, lost = recorded_or_lost(logs, tmp_path / "stalled", steps)
    if stall == "past-the-writers":
        assert set(lost) == {"/ir", "/cmd_vel", "/teaching_input", "/odom"}, lost
        assert all(n > 0 for n in lost.values()), lost
    else:
        assert lost == {}
    assert recorded == published, (stopped_at, resumed["steps"], lost)


def test_a_recorder_slower_than_the_loop_catches_up_from_its_queue(graph, tmp_path):
    """The recorder runs a quarter of the time through a long episode (SIGSTOP 30 ms, SIGCONT 10 ms:
    its share of a loaded machine), too slow to keep up with the lockstep loop.  What its callbacks
    have not yet taken waits in its subscriptions' queue (``record.QUEUE_DEPTH``), and the recording
    catches up after the episode.  Every message is recorded or counted as lost, exactly, and at most
    a tenth of a stream is lost: idle, none; in a CI run, 99 of /ir.  At depth 1000 it lost 1,094 to
    1,190 of each stream, and said so."""
    procs, probe, logs = graph
    steps = 3000
    with one_recorded_episode(probe, logs, tmp_path / "slow", steps) as (recorder, status, published):
        cycles = 0
        while status()["reason"] == "running":
            recorder.send_signal(signal.SIGSTOP)
            try:
                probe.spin_until(lambda: False, 0.03)
            finally:
                recorder.send_signal(signal.SIGCONT)
            probe.spin_until(lambda: False, 0.01)
            cycles += 1
    recorded, lost = recorded_or_lost(logs, tmp_path / "slow", steps)
    assert recorded == published, (cycles, lost)
    assert all(n <= steps // 10 for n in lost.values()), lost


def reported_losses(logs: Path) -> dict[str, int]:
    """The recorder's count of the messages it never received, per topic (its last such log line)."""
    reported = re.findall(r"the recording misses messages its publishers sent: (.*)", (logs / "record.err").read_text())
    return {topic: int(n) for n, topic in re.findall(r"(\d+) on (\S+?)(?:,|$)", reported[-1])} if reported else {}


def test_replay_into_a_live_subscriber(graph, tmp_path):
    """Paused start, ~/play_next, ~/resume; every message arrives in order, equal to the recorded
    one, with the recorded timing scaled by --rate; /clock is the bag's."""
    _, probe, logs = graph
    world = dataclasses.replace(ExplorationConfig(), trial_steps=60)
    bag_dir = record_controller(tmp_path / "short", "exploration", world, make_trials(world, 2, 2), None,
                                NetworkShape(6, 6, 2), trial_seed=2)
    bag = open_bag(bag_dir)
    # Namespaced, so the graph's own sim and demonstrator never hear it.
    remap = ["--ros-args"] + sum((["-r", f"{t}:=/replayed{t}"] for t in TOPICS), [])
    received: list[tuple[str, float, bytes]] = []
    for topic in TOPICS:
        info = bag.topics[topic]
        latched = info.qos[0].durability == "transient_local"
        best_effort = info.qos[0].reliability == "best_effort"
        qos = QoSProfile(depth=1000,
                         reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        probe.subscriptions.append(probe.node.create_subscription(
            message_class(info.type), f"/replayed{topic}",
            # The publication (source) time, stamped by the replay node: the schedule it keeps, not
            # this process's scheduling of the arrivals.
            lambda msg, info, topic=topic: received.append((topic, info["source_timestamp"] / 1e9,
                                                            serialize_message(msg))), qos))
    rate = 3.0
    player = start("replay", ["replay", str(bag_dir), "--rate", str(rate), "--start-paused", *remap], logs)
    try:
        # Until the replay node has matched the probe's subscriptions, what it plays is not delivered.
        def matched() -> bool:
            log = (logs / "replay.err").read_text()
            return all(f"/replayed{t}: 1 subscriber matched" in log for t in TOPICS)

        assert probe.spin_until(lambda: all(probe.node.count_publishers(f"/replayed{t}") == 1 for t in TOPICS)
                                and matched(), 60), (logs / "replay.err").read_text()[-2000:]
        probe.spin_until(lambda: False, 0.3)
        assert received == []  # paused
        for _ in range(3):
            assert probe.trigger("/replay/play_next").success
        assert probe.spin_until(lambda: len(received) == 3, 10)
        first = bag.messages()[:3]
        assert [r[0] for r in received] == [m.topic for m in first]
        assert probe.trigger("/replay/resume").message == "playing"
        assert probe.spin_until(lambda: player.poll() is not None, 60), (logs / "replay.err").read_text()[-2000:]
        assert player.returncode == 0
        probe.spin_until(lambda: False, 0.3)
    finally:
        graph_processes.stop(player)
        for sub in probe.subscriptions:
            probe.node.destroy_subscription(sub)
        probe.subscriptions = []
    expected = bag.messages()
    counts = {t: sum(1 for r in received if r[0] == t) for t in TOPICS}
    assert counts == {t: bag.topics[t].count for t in TOPICS}
    for topic in TOPICS:  # each topic in order, every message equal to the recorded one
        decoder = bag.decoder(topic)
        got = [repr(decoder(r[2])) for r in received if r[0] == topic]
        assert got == [repr(decoder(m.data)) for m in expected if m.topic == topic], topic
    clocks = [bag.decoder("/clock")(r[2]).clock for r in received if r[0] == "/clock"]
    assert [c.sec * 10**9 + c.nanosec for c in clocks] == [m.log_time for m in expected if m.topic == "/clock"]
    # Timing: after the three stepped messages, publications follow the log times divided by the
    # rate, on an absolute schedule: a late one (the machine busy) does not shift the rest.
    scans = [(t, m.log_time) for (topic, t, _), m in zip([r for r in received if r[0] == "/ir"],
                                                         [m for m in expected if m.topic == "/ir"])][5:]
    published = np.array([t for t, _ in scans]) - scans[0][0]
    planned = (np.array([lt for _, lt in scans]) - scans[0][1]) / 1e9 / rate
    assert np.all(np.diff(published) > 0)
    assert np.median(np.abs(published - planned)) < 0.02, np.abs(published - planned)
    assert abs(published[-1] - planned[-1]) < 0.05, (published[-1], planned[-1])


def test_replay_loops_until_interrupted(tmp_path):
    world = dataclasses.replace(ExplorationConfig(), trial_steps=10)
    bag_dir = record_controller(tmp_path / "tiny", "exploration", world, make_trials(world, 1, 1), None,
                                NetworkShape(6, 6, 2), trial_seed=1)
    probe = None
    logs = tmp_path
    # The recording as a parameter (a launch file's way), not the positional argument.
    player = start("loop", ["replay", "--loop", "--rate", "5", "--ros-args", "-p", f"bag:={bag_dir}",
                            "-r", "/ir:=/looped/ir",
                            "-r", "/clock:=/looped/clock", "-r", "/cmd_vel:=/looped/cmd_vel",
                            "-r", "/odom:=/looped/odom", "-r", "/teaching_input:=/looped/teaching_input",
                            "-r", "/markers:=/looped/markers", "-r", "/episode/result:=/looped/episode/result"], logs)
    try:
        probe = Probe()
        from sensor_msgs.msg import LaserScan

        got = []
        probe.node.create_subscription(LaserScan, "/looped/ir", got.append, QoSProfile(depth=100))
        assert probe.spin_until(lambda: len(got) >= 25, 30)  # 10 scans per pass: it went round twice
        stamps = [m.header.stamp.nanosec for m in got]
        assert min(stamps) == 0 and stamps.count(0) >= 2
        player.send_signal(signal.SIGINT)
        assert player.wait(timeout=deadline(5)) == 0
    finally:
        graph_processes.stop(player)
        if probe is not None:
            probe.close()


def test_replay_takes_the_recording_as_an_argument_or_a_parameter_not_two_different_ones(tmp_path):
    from rclpy.parameter import Parameter

    from led_ros.errors import UsageError
    from led_ros.nodes.replay import open_recording

    world = dataclasses.replace(ExplorationConfig(), trial_steps=5)
    bag_dir = record_controller(tmp_path / "b", "exploration", world, make_trials(world, 1, 1), None,
                                NetworkShape(6, 6, 2), trial_seed=1)
    by_parameter, topics = open_recording(None, None, {"bag": Parameter("bag", value=str(bag_dir)),
                                                       "topics": Parameter("topics", value=["ir"])})
    assert by_parameter.path == open_bag(bag_dir).path and topics == ["/ir"]
    assert open_recording(bag_dir, None, {"bag": Parameter("bag", value=str(bag_dir))})[0].path == by_parameter.path
    for path, overrides, needle in [(None, {}, "no recording given"),
                                    (bag_dir, {"bag": Parameter("bag", value="other.mcap")}, "bag is given twice"),
                                    (bag_dir, {"topics": Parameter("topics", value=["ir"])}, None)]:
        if needle is None:
            assert open_recording(path, ["odom"], {})[1] == ["/odom"]
            with pytest.raises(UsageError, match="topics is given twice"):
                open_recording(path, ["odom"], overrides)
            continue
        with pytest.raises(UsageError, match=needle) as caught:
            open_recording(path, None, overrides)
        assert "\n" not in str(caught.value)


def test_replay_state_is_parameters(tmp_path):
    """`ros2 param get/set /replay ...`: rate, loop and paused are the player's state, settable; the
    pause services keep `paused` in step; bag and topics are read-only."""
    world = dataclasses.replace(ExplorationConfig(), trial_steps=40)
    bag_dir = record_controller(tmp_path / "p", "exploration", world, make_trials(world, 1, 1), None,
                                NetworkShape(6, 6, 2), trial_seed=1)
    remap = ["--ros-args", "-r", "__node:=param_replay"] + sum(
        (["-r", f"{t}:=/param_replay{t}"] for t in open_bag(bag_dir).topics), [])
    player = start("params", ["replay", str(bag_dir), "--start-paused", "--rate", "0.5", *remap], tmp_path)
    probe = None
    try:
        probe = Probe()
        from sensor_msgs.msg import LaserScan

        got = []
        probe.node.create_subscription(LaserScan, "/param_replay/ir", got.append, QoSProfile(depth=100))
        node = "/param_replay"
        state = probe.get_parameters(node, ["rate", "loop", "paused", "bag", "topics"])
        assert state == {"rate": 0.5, "loop": False, "paused": True, "bag": str(bag_dir),
                         "topics": [t for t, info in open_bag(bag_dir).topics.items() if info.count > 0]}
        assert not probe.set_parameter(node, "rate", 0.0)  # out of range
        assert not probe.set_parameter(node, "bag", "other")  # read-only
        assert probe.trigger(f"{node}/resume").message == "playing"
        assert probe.get_parameters(node, ["paused"]) == {"paused": False}
        assert probe.set_parameter(node, "paused", True)
        probe.spin_until(lambda: False, 0.3)
        held = len(got)
        probe.spin_until(lambda: False, 0.5)
        assert len(got) == held  # paused by the parameter
        assert probe.set_parameter(node, "rate", 50.0) and probe.set_parameter(node, "paused", False)
        started = time.monotonic()
        # The rest (40 scans, 2 s at the recorded timing) at 50x: well under the 4 s it takes at 0.5x.
        assert probe.spin_until(lambda: player.poll() is not None, 30), (tmp_path / "params.err").read_text()[-2000:]
        assert time.monotonic() - started < deadline(2.0) and player.returncode == 0
        probe.spin_until(lambda: False, 0.2)
        assert len(got) == 40
    finally:
        graph_processes.stop(player)
        if probe is not None:
            probe.close()


def test_replay_with_exit_when_done_false_stays_up_and_answers_after_the_last_message(tmp_path):
    """-p exit_when_done:=false: after the last message the node stays, and ~/resume answers (a
    call to a node that had gone would wait for ever); set true, the node exits 0."""
    world = dataclasses.replace(ExplorationConfig(), trial_steps=5)
    bag_dir = record_controller(tmp_path / "s", "exploration", world, make_trials(world, 1, 1), None,
                                NetworkShape(6, 6, 2), trial_seed=1)
    remap = ["--ros-args", "-r", "__node:=stay_replay", "-p", "exit_when_done:=false"] + sum(
        (["-r", f"{t}:=/stay_replay{t}"] for t in open_bag(bag_dir).topics), [])
    player = start("stay", ["replay", str(bag_dir), "--rate", "10", *remap], tmp_path)
    probe = None
    try:
        probe = Probe()
        log = tmp_path / "stay.err"
        assert probe.spin_until(lambda: "staying up until Ctrl-C" in log.read_text(), 30), log.read_text()[-2000:]
        answer = probe.trigger("/stay_replay/resume")
        assert (answer.success, answer.message) == (False, "the replay is over: every message was published")
        assert player.poll() is None
        assert probe.set_parameter("/stay_replay", "exit_when_done", True)
        assert probe.spin_until(lambda: player.poll() is not None, 10) and player.returncode == 0
    finally:
        graph_processes.stop(player)
        if probe is not None:
            probe.close()


def test_killed_record_node_leaves_its_completed_chunks(graph, tmp_path):
    """SIGKILL the record node in the middle of an episode: the chunks it finished come back."""
    _, probe, logs = graph
    assert probe.set_parameter("/sim", "trial_steps", 1500)  # long enough to be killed in its middle
    target = tmp_path / "killed"
    path = target / "killed_0.mcap"
    with running_recorder(probe, logs, target, ["--chunk-size", "4096", "--flush-period", "0"], reset=True) as recorder:
        assert probe.spin_until(lambda: path.exists() and path.stat().st_size > 30_000, 30)
        running = json.loads(probe.trigger("/episode_status").message)
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=deadline(10))
    assert running["reason"] == "running", running  # killed mid-episode
    probe.trigger("/end_episode")
    bag = open_bag(target)
    assert bag.recovered and not (target / "metadata.yaml").exists()
    recovery = bag.recoveries[0]
    assert recovery.messages == bag.message_count > 0 and recovery.complete_chunks >= 3
    scans = [bag.decoder("/ir")(m.data) for m in bag.messages(["/ir"])]
    stamps = [s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in scans]
    assert stamps == [k * 50_000_000 + stamps[0] for k in range(len(stamps))]  # a gapless prefix
    assert all(len(s.intensities) == 6 for s in scans)


class _Writer:
    """What RecorderNode writes, in order: (topic, log time)."""

    def __init__(self) -> None:
        self.written: list[tuple[str, int]] = []

    @property
    def message_count(self) -> int:
        return len(self.written)

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int) -> None:
        self.written.append((topic, log_time))


def _stamped(cls: type, stamp_ns: int) -> bytes:
    """A message of ``cls`` stamped ``stamp_ns`` (its header's stamp, or a Clock's clock), serialized."""
    msg = cls()
    stamp = msg.clock if hasattr(msg, "clock") else msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(stamp_ns, 10**9)
    return serialize_message(msg)


class _NoGraph:
    """A node with no topics: the test hands the recorder's callbacks their messages itself."""

    def resolve_topic_name(self, name: str) -> str:  # in the root namespace
        return name if name.startswith("/") else "/" + name

    publishers: dict[str, int] = {}  # topic -> how many publishers the test says it has

    def get_topic_names_and_types(self) -> list:
        return []

    def count_publishers(self, topic: str) -> int:
        return self.publishers.get(topic, 0)

    def create_timer(self, period: float, callback) -> None:
        return None


def test_a_recorder_that_fell_behind_still_stamps_a_command_with_the_observation_it_answers():
    """The recorder takes its queued messages late (a loaded machine: their publication was 0.5 s
    ago), and the second command before the observation it answers: the command waits for its sim
    time from its own arrival, not its publication, so it is logged at that observation's 50 ms
    (the CI run of 2026-12-20 logged it at 0 ms)."""
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import LaserScan

    from led_ros.nodes.record import RecorderNode, stamp_offset

    writer = _Writer()
    recorder = RecorderNode(_NoGraph(), writer, [], False, "sim", {}, 0.0, log=lambda line: None)
    ir = recorder._callback("/ir", stamp_offset(LaserScan), False, False, True)
    cmd = recorder._callback("/cmd_vel", stamp_offset(Twist), False, False, True)

    published = time.time_ns() - 500_000_000  # the publisher's clock, half a second before now
    at = lambda ms: {"source_timestamp": published + ms * 1_000_000}  # noqa: E731
    ir(_stamped(LaserScan, 0), at(0))
    cmd(serialize_message(Twist()), at(1))
    cmd(serialize_message(Twist()), at(3))  # answers the 50 ms scan, published at 2 ms, not yet taken
    ir(_stamped(LaserScan, 50_000_000), at(2))
    ir(_stamped(LaserScan, 100_000_000), at(4))
    assert [t for topic, t in writer.written if topic == "/cmd_vel"] == [0, 50_000_000]


def test_a_gap_in_a_sole_publishers_sequence_is_counted_as_lost():
    """Each message's publication sequence number: a stream with one publisher that jumps from 2 to 5
    lost 3 and 4, said once while recording and counted at the end.  A new writer (its count starts
    again) loses nothing; a stream with two publishers (whose counts interleave) is not checked, and
    one whose publishers changed starts its count afresh."""
    from sensor_msgs.msg import LaserScan

    from led_ros.nodes.record import RecorderNode, stamp_offset

    graph, lines, warnings = _NoGraph(), [], []
    graph.publishers = {"/ir": 1, "/odom": 2}
    recorder = RecorderNode(graph, _Writer(), [], False, "wall", {}, 0.0, log=lines.append, warn=warnings.append)
    ir = recorder._callback("/ir", stamp_offset(LaserScan), False, False, True)
    odom = recorder._callback("/odom", stamp_offset(LaserScan), False, False, True)
    recorder.discover()  # the publisher counts of the streams now subscribed
    source = time.time_ns()
    for k, sequence in enumerate([1, 2, 5, 6, 1, 2, 9]):  # a new writer at the second 1: 2 -> 9 is a gap again
        ir(_stamped(LaserScan, k), {"source_timestamp": source + k, "publication_sequence_number": sequence})
        odom(_stamped(LaserScan, k), {"source_timestamp": source + k, "publication_sequence_number": 3 * sequence})
    assert recorder.lost == {"/ir": 2 + 6}
    assert len(warnings) == 1 and warnings[0].startswith("messages lost on /ir")
    # A second publisher comes and the first goes: the one left counts from where it is, not from 9.
    for publishers, sequence in [(2, 10), (2, 40), (1, 41)]:
        graph.publishers["/ir"] = publishers
        recorder.discover()
        ir(_stamped(LaserScan, 7), {"source_timestamp": source + 7, "publication_sequence_number": sequence})
    assert recorder.lost == {"/ir": 8}
    recorder.finish()
    assert warnings[-1] == "the recording misses messages its publishers sent: 8 on /ir"
    assert not any("lost" in line or "misses" in line for line in lines)


def test_a_late_teaching_input_does_not_hide_the_step_a_command_answers():
    """A demonstrator that took 2 s to answer step 0 (seen at the start of an episode under load):
    its teaching input for step 0 arrives after the sim's step-1 and step-2 observations, just
    before the command answering step 1.  That command is logged at step 1's 50 ms (an arrival-
    ordered look-back that stopped at the late teaching input gave 0)."""
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan

    from led_ros.nodes.record import RecorderNode, stamp_offset

    writer = _Writer()
    recorder = RecorderNode(_NoGraph(), writer, [], False, "sim", {}, 0.0, log=lambda line: None)
    types = {"/ir": LaserScan, "/clock": Clock, "/odom": Odometry, "/teaching_input": TwistStamped, "/cmd_vel": Twist}
    callbacks = {topic: recorder._callback(topic, stamp_offset(cls), False, False, True)
                 for topic, cls in types.items()}
    ms = 1_000_000
    t0 = time.time_ns() - 5000 * ms  # publication times (source), in the order the graph published
    arrivals = [("/ir", 0, 0), ("/odom", 0, 1), ("/clock", 0, 2),
                ("/ir", 50, 2001), ("/clock", 50, 2002), ("/odom", 50, 2003),  # after the 2 s answer
                ("/teaching_input", 0, 2000.5),  # published just after the command of step 0
                ("/cmd_vel", None, 2000),  # the command of step 0
                ("/odom", 100, 4003), ("/ir", 100, 4001),
                ("/cmd_vel", None, 4000),  # the command of step 1
                ("/teaching_input", 50, 4000.5), ("/clock", 100, 4002)]
    for topic, stamp_ms, published_ms in arrivals:
        data = serialize_message(Twist()) if stamp_ms is None else _stamped(types[topic], stamp_ms * ms)
        callbacks[topic](data, {"source_timestamp": t0 + int(published_ms * ms)})
    recorder.finish()
    assert [t for topic, t in writer.written if topic == "/cmd_vel"] == [0, 50 * ms]


def test_an_episodes_recording_ends_once_every_reliable_stream_delivered_the_episodes_end(monkeypatch):
    """``--episodes 1``: a 3-step episode whose tails arrive after its result (a stalled recorder gets
    them when the writers resend).  The recording ends only once ``ir`` has its last step, ``odom``
    the final state and ``cmd_vel`` the command answering the last step; the best-effort ``/clock``
    and a stream that took no part in the episode are not waited for.  A stream that never ends
    gives up after CLOSING_SECONDS, with a log line naming it."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan

    from led_ros.nodes import record
    from led_ros.nodes.record import RecorderNode, stamp_offset

    def recorder_and_callbacks():
        lines: list[str] = []
        recorder = RecorderNode(_NoGraph(), _Writer(), [], False, "sim", {"episodes": 1}, 0.0, log=lines.append)
        types = {"/ir": LaserScan, "/odom": Odometry, "/clock": Clock, "/cmd_vel": Twist, "/old": LaserScan}
        callbacks = {t: recorder._callback(t, stamp_offset(c), False, False, t != "/clock") for t, c in types.items()}
        callbacks["/episode/result"] = recorder._callback("/episode/result", (4, False), True, False, True)
        return recorder, callbacks, lines

    ms = 1_000_000
    start = 10_000 * ms
    result = serialize_message(m.result_msg(m.result_fields(task="exploration", trial_seed=0, trial=0, fitness=1.0,
                                                            steps=3, reason="truncated", start_ns=start),
                                            start + 150 * ms))
    t0 = time.time_ns() - 1000 * ms
    published = iter(range(t0, t0 + 100 * ms, ms))  # publication (source) times, in publication order
    order = [("/old", _stamped(LaserScan, start - 50 * ms))]  # of an earlier episode
    for k in range(3):
        order += [("/ir", _stamped(LaserScan, start + 50 * k * ms)), ("/clock", _stamped(Clock, start + 50 * k * ms)),
                  ("/odom", _stamped(Odometry, start + 50 * k * ms)), ("/cmd_vel", serialize_message(Twist()))]
    order += [("/clock", _stamped(Clock, start + 150 * ms)), ("/odom", _stamped(Odometry, start + 150 * ms)),
              ("/episode/result", result)]
    messages = [(topic, data, {"source_timestamp": next(published)}) for topic, data in order]
    tails = {"/ir": 9, "/cmd_vel": 12, "/odom": 14}  # ir of step 2, the command answering it, the final odom
    lost_clock = 13  # the final /clock: best-effort, so never resent

    recorder, callbacks, lines = recorder_and_callbacks()
    for i, (topic, data, info) in enumerate(messages):
        if i not in tails.values() and i != lost_clock:
            callbacks[topic](data, info)
    assert recorder.closing is not None and not recorder.done
    assert sorted(recorder.unfinished_streams()) == ["/cmd_vel", "/ir", "/odom"]
    for topic in ("/ir", "/odom", "/cmd_vel"):  # resent, in any order among the streams
        recorder.check_limits()
        assert not recorder.done, topic
        callbacks[topic](*messages[tails[topic]][1:])
    recorder.check_limits()
    assert recorder.done and recorder.unfinished_streams() == []
    assert not any(line.startswith("ending") for line in lines)

    # The same with the final odom never coming, and the ir of step 2 resent late: the recording
    # gives up CLOSING_SECONDS after the episode's last arrival, not after its result.
    class WallClock:  # the recorder's wall clock, moved by hand
        now = 0.0
        monotonic = staticmethod(lambda: WallClock.now)
        time_ns = staticmethod(time.time_ns)

    monkeypatch.setattr(record, "time", WallClock)
    recorder, callbacks, lines = recorder_and_callbacks()
    for i, (topic, data, info) in enumerate(messages):
        if i not in (tails["/odom"], tails["/ir"]):
            callbacks[topic](data, info)
    WallClock.now += 0.75 * record.CLOSING_SECONDS
    callbacks["/ir"](*messages[tails["/ir"]][1:])
    WallClock.now += 0.75 * record.CLOSING_SECONDS
    recorder.check_limits()
    assert not recorder.done
    WallClock.now += 0.5 * record.CLOSING_SECONDS
    recorder.check_limits()
    assert recorder.done and lines[-1] == ("ending the recording without the end of the last episode on /odom: "
                                           f"nothing of it arrived for {record.CLOSING_SECONDS:g} s")
