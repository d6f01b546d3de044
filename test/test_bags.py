"""MCAP recordings without DDS (led_ros.bags): format, two independent readers, recovery, errors.

Every kind of file led_ros writes (the writer on its own, the engine serializer for both tasks and
both engines, training's bags/best, ``evaluate --record``, the tracked sample) is decoded with
mcap-ros2-support and with rosbags, and what they decode is compared with what was sent.  The
live-graph files (the ``record`` node) and replay are in test_bags_nodes.py.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from deadlines import deadline
from domains import domain_id
from graph_processes import executable
from led_ros.bags import reader as bag_reader
from led_ros.bags.reader import BagError, open_bag
from led_ros.bags.rollouts import (
    demonstration_pairs,
    episodes_from_pymunk,
    episodes_from_rollout,
    write_episodes,
)
from led_ros.bags.schemas import DELIMITER, message_definition, type_hash
from led_ros.bags.writer import BagWriter, QosSpec, dump_qos, graph_offered_qos
from led_ros.cli import main
from led_ros.core.controller import load_controller
from led_ros.core.network import NetworkShape
from led_ros.errors import UsageError
from led_ros.messages import ir_ring_scan_layout
from led_ros.tasks import get_task
from led_ros.tasks.exploration.world import ExplorationConfig
from led_ros.tasks.positioning.world import PositioningConfig, make_post_trials
from led_ros.worlds.arena import make_trials as exploration_trials
from recordings import rerecord

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "bags" / "sample_exploration_demonstrator"
DT = 50_000_000
SHAPE6 = NetworkShape(6, 6, 2)
SHAPE32 = NetworkShape(32, 6, 2)
TYPES = ("sensor_msgs/msg/LaserScan", "nav_msgs/msg/Odometry", "rosgraph_msgs/msg/Clock",
         "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped", "visualization_msgs/msg/MarkerArray",
         "diagnostic_msgs/msg/DiagnosticArray")
GRAPH_TOPICS = {"/markers": "visualization_msgs/msg/MarkerArray", "/ir": "sensor_msgs/msg/LaserScan",
                "/clock": "rosgraph_msgs/msg/Clock", "/odom": "nav_msgs/msg/Odometry",
                "/cmd_vel": "geometry_msgs/msg/Twist", "/teaching_input": "geometry_msgs/msg/TwistStamped",
                "/episode/result": "diagnostic_msgs/msg/DiagnosticArray"}


def result_values(msg: Any) -> dict[str, str]:
    """The key-values of a decoded episode/result, read by hand (any reader's message object)."""
    (status,) = msg.status
    return {kv.key: kv.value for kv in status.values}


def env() -> dict[str, str]:
    """Subprocess environment: DDS on this machine, in a domain of this module's own (151-170)."""
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONDONTWRITEBYTECODE="1",
                ROS_DOMAIN_ID=str(domain_id("bags")))


def mcap_file(bag_dir: Path) -> Path:
    return next(Path(bag_dir).glob("*.mcap"))


# --- the two independent readers ------------------------------------------------------------

def read_mcap_ros2(bag_dir: Path) -> dict[str, list[tuple[int, int, str, object]]]:
    """{topic: [(log_time, publish_time, schema name, message)]} decoded by mcap-ros2-support."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(mcap_file(bag_dir), "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, schema.name, decoded))
    return out


def read_rosbags(bag_dir: Path) -> dict[str, list[tuple[int, str, object]]]:
    """{topic: [(log_time, type, message)]} decoded by rosbags (metadata.yaml, its own MCAP reader)."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([Path(bag_dir)]) as bag:
        for connection, timestamp, raw in bag.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, connection.msgtype, bag.deserialize(raw, connection.msgtype)))
    return out


def yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def check_episodes(decoded: dict[str, list], episodes, task: str, world, by: str, trial_seed: int) -> None:
    """What a reader decoded equals what the serializer was given, message by message."""
    scans = {"/ir": slice(0, world.n_sensors)} if task == "exploration" else {
        "/ir": slice(0, 8), "/camera/red": slice(8, 20), "/camera/blue": slice(20, 32)}
    expected_topics = dict(GRAPH_TOPICS)
    if task == "positioning":
        expected_topics.update({"/camera/red": "sensor_msgs/msg/LaserScan",
                                "/camera/blue": "sensor_msgs/msg/LaserScan"})
    assert set(decoded) == set(expected_topics), by
    for topic, entries in decoded.items():
        types = {e[-2] if by == "mcap_ros2" else e[1] for e in entries}
        assert types == {expected_topics[topic]}, (by, topic, types)
    steps = [e.steps for e in episodes]
    counts = {t: len(v) for t, v in decoded.items()}
    n = sum(steps)
    assert counts == {**{t: n for t in scans}, "/markers": len(episodes), "/clock": n + len(episodes),
                      "/odom": n + len(episodes), "/cmd_vel": n, "/teaching_input": n,
                      "/episode/result": len(episodes)}, by
    axle = world.axle
    layout = get_task(task).ros_layout(world)  # the beams' true ranges (test_rays.py holds its geometry)
    names = list(scans)
    cursor = {t: 0 for t in decoded}
    start = 0
    for e in episodes:
        markers = decoded["/markers"][cursor["/markers"]]
        cursor["/markers"] += 1
        assert markers[0] == start
        cylinders = [m for m in markers[-1].markers if m.ns == "cylinders"]
        np.testing.assert_array_equal([[m.pose.position.x, m.pose.position.y] for m in cylinders],
                                      np.asarray(e.cylinders).reshape(-1, 2))
        for k in range(e.steps + 1):
            t = start + k * DT
            clock = decoded["/clock"][cursor["/clock"]]
            odom = decoded["/odom"][cursor["/odom"]]
            cursor["/clock"] += 1
            cursor["/odom"] += 1
            assert clock[0] == t and ns(clock[-1].clock) == t
            o = odom[-1]
            assert odom[0] == t and ns(o.header.stamp) == t
            assert (o.header.frame_id, o.child_frame_id) == ("odom", "base_link")
            p = o.pose.pose
            assert (p.position.x, p.position.y) == (e.poses[k, 0], e.poses[k, 1])
            assert math.isclose(yaw(p.orientation), math.remainder(e.poses[k, 2], 2 * math.pi), abs_tol=1e-12)
            v = 0.0 if k == 0 else 0.5 * (e.speeds[k - 1, 0] + e.speeds[k - 1, 1])
            assert math.isclose(o.twist.twist.linear.x, v, abs_tol=1e-15)
            if k == e.steps:
                break
            for topic, columns in scans.items():
                scan = decoded[topic][cursor[topic]]
                cursor[topic] += 1
                assert scan[0] == t and ns(scan[-1].header.stamp) == t and scan[-1].header.frame_id == "base_link"
                np.testing.assert_array_equal(np.asarray(scan[-1].intensities, dtype=np.float32),
                                              e.inputs[k, columns].astype(np.float32))
                want = layout.ranges(e.inputs[k], e.poses[k], e.cylinders)[names.index(topic)]
                np.testing.assert_array_equal(np.asarray(scan[-1].ranges, dtype=np.float32), want.astype(np.float32))
            cmd = decoded["/cmd_vel"][cursor["/cmd_vel"]]
            teach = decoded["/teaching_input"][cursor["/teaching_input"]]
            cursor["/cmd_vel"] += 1
            cursor["/teaching_input"] += 1
            left, right = e.commands[k]
            assert cmd[0] == t
            assert math.isclose(cmd[-1].linear.x, 0.5 * (left + right), abs_tol=1e-15)
            assert math.isclose(cmd[-1].angular.z, (right - left) / axle, abs_tol=1e-12)
            lt, rt = e.teaching[k]
            assert teach[0] == t and ns(teach[-1].header.stamp) == t and teach[-1].header.frame_id == "base_link"
            assert math.isclose(teach[-1].twist.angular.z, (rt - lt) / axle, abs_tol=1e-12)
        end = start + e.steps * DT
        result = decoded["/episode/result"][cursor["/episode/result"]]
        cursor["/episode/result"] += 1
        data = result_values(result[-1])
        assert result[0] == end and ns(result[-1].header.stamp) == end
        (status,) = result[-1].status
        assert (status.level, status.name, status.message, status.hardware_id) == \
            (0, "episode result", data["reason"], task)
        assert (data["task"], int(data["trial_seed"]), int(data["trial"]), int(data["steps"])) == \
            (task, trial_seed, e.trial, e.steps)
        assert float(data["fitness"]) == e.fitness
        assert data["reason"] == ("terminated" if e.terminated else "truncated")
        assert (int(data["start_sec"]), int(data["start_nanosec"])) == (start // 10**9, start % 10**9)
        start = end + DT


def check_both_readers(bag_dir: Path, episodes, task: str, world, trial_seed: int) -> None:
    by_mcap = read_mcap_ros2(bag_dir)
    for topic, entries in by_mcap.items():
        assert all(log == pub for log, pub, _, _ in entries), topic  # log_time == publish_time == sim time
    check_episodes({t: [(e[0], e[2], e[3]) for e in v] for t, v in by_mcap.items()}, episodes, task, world,
                   "mcap_ros2", trial_seed)
    check_episodes(read_rosbags(bag_dir), episodes, task, world, "rosbags", trial_seed)


# --- fixtures ---------------------------------------------------------------------------------

EXPLORATION = dataclasses.replace(ExplorationConfig(), trial_steps=120)
POSITIONING = dataclasses.replace(PositioningConfig(), trial_steps=150)


def network(shape: NetworkShape, seed: int = 3) -> np.ndarray:
    params = np.random.default_rng(seed).uniform(-1.0, 1.0, shape.n_params)
    params[-2:] += 1.0
    return params


@pytest.fixture(scope="module")
def serialized(tmp_path_factory):
    """Recordings of every serializer path: {name: (bag directory, episodes, task, world, seed)}."""
    root = tmp_path_factory.mktemp("serialized")
    out = {}
    trials = exploration_trials(EXPLORATION, 5, 2)
    fast = get_task("exploration").fast_engine(EXPLORATION, SHAPE6)
    for name, params in (("exploration-demonstrator-fast", None), ("exploration-network-fast", network(SHAPE6))):
        episodes = episodes_from_rollout(EXPLORATION, trials, fast.rollout(params, trials), params, SHAPE6)
        out[name] = (write_episodes(root / name, "exploration", EXPLORATION, episodes, trial_seed=5), episodes,
                     "exploration", EXPLORATION, 5)
    slow = get_task("exploration").pymunk_engine_class()(EXPLORATION)
    runs = [slow.run_episode(None, trials, k) for k in range(len(trials))]
    episodes = episodes_from_pymunk(EXPLORATION, trials, runs)
    out["exploration-demonstrator-pymunk"] = (
        write_episodes(root / "pymunk", "exploration", EXPLORATION, episodes, trial_seed=5), episodes,
        "exploration", EXPLORATION, 5)
    post = make_post_trials(POSITIONING, 2, 3)
    pfast = get_task("positioning").fast_engine(POSITIONING, SHAPE32)
    for name, params in (("positioning-demonstrator-fast", None), ("positioning-network-fast", network(SHAPE32))):
        episodes = episodes_from_rollout(POSITIONING, post, pfast.rollout(params, post), params, SHAPE32)
        out[name] = (write_episodes(root / name, "positioning", POSITIONING, episodes, trial_seed=2,
                                    protocol="systematic"), episodes, "positioning", POSITIONING, 2)
    return out


# --- schemas and the file format ---------------------------------------------------------------

def test_definitions_follow_rosbag2_and_parse_with_both_readers():
    """The .msg text, then each dependency once, depth first in sorted order, as rosbag2 writes it;
    both readers parse it into the definitions rosbags ships for Jazzy, and the RIHS01 hashes equal
    the ones rosbags computes itself from those definitions."""
    from mcap_ros2._dynamic import generate_dynamic
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    share = Path(sys.prefix) / "share"
    header = (share / "std_msgs/msg/Header.msg").read_text()
    time_msg = (share / "builtin_interfaces/msg/Time.msg").read_text()
    scan = (share / "sensor_msgs/msg/LaserScan.msg").read_text()
    assert message_definition("sensor_msgs/msg/LaserScan") == (
        scan + "\n" + DELIMITER + "MSG: std_msgs/Header\n" + header + "\n" + DELIMITER
        + "MSG: builtin_interfaces/Time\n" + time_msg)
    odom = message_definition("nav_msgs/msg/Odometry")
    parts = [line for line in odom.splitlines() if line.startswith("MSG: ")]
    assert parts == ["MSG: geometry_msgs/PoseWithCovariance", "MSG: geometry_msgs/Pose", "MSG: geometry_msgs/Point",
                     "MSG: geometry_msgs/Quaternion", "MSG: geometry_msgs/TwistWithCovariance",
                     "MSG: geometry_msgs/Twist", "MSG: geometry_msgs/Vector3", "MSG: std_msgs/Header",
                     "MSG: builtin_interfaces/Time"]
    assert odom.count("=" * 80 + "\n") == len(parts)
    store = get_typestore(Stores.ROS2_JAZZY)
    for name in TYPES:
        text = message_definition(name)
        assert name in generate_dynamic(name, text)
        parsed = get_types_from_msg(text, name)
        for sub, fields in parsed.items():
            assert fields[1] == store.fielddefs[sub][1], (name, sub)
        assert type_hash(name) == store.hash_rihs01(name)
        assert type_hash(name).startswith("RIHS01_") and len(type_hash(name)) == 7 + 64


def test_file_layout_is_rosbag2s(serialized):
    """Profile, schemas, channels and their metadata, chunks, indexes, statistics, the rosbag2
    metadata record and metadata.yaml, checked with mcap's own reader and rosbags."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    bag_dir, episodes, *_ = serialized["exploration-demonstrator-fast"]
    assert sorted(p.name for p in bag_dir.iterdir()) == ["exploration-demonstrator-fast_0.mcap", "metadata.yaml"]
    with open(mcap_file(bag_dir), "rb") as handle:
        mcap = make_reader(handle)
        assert mcap.get_header().profile == "ros2"
        summary = mcap.get_summary()
        metadata = list(mcap.iter_metadata())
    assert {s.name: s.encoding for s in summary.schemas.values()} == {t: "ros2msg" for t in GRAPH_TOPICS.values()}
    for schema in summary.schemas.values():
        assert schema.data.decode() == message_definition(schema.name)
    channels = {c.topic: c for c in summary.channels.values()}
    assert list(channels) == list(GRAPH_TOPICS)
    for topic, channel in channels.items():
        assert channel.message_encoding == "cdr"
        assert summary.schemas[channel.schema_id].name == GRAPH_TOPICS[topic]
        assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert channel.metadata["topic_type_hash"] == type_hash(GRAPH_TOPICS[topic])
        offered = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert len(offered) == 1 and offered[0]["history"] == "unknown" and offered[0]["depth"] == 0
        assert offered[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    qos = {t: yaml.safe_load(c.metadata["offered_qos_profiles"])[0] for t, c in channels.items()}
    assert (qos["/clock"]["reliability"], qos["/markers"]["durability"], qos["/ir"]["reliability"],
            qos["/ir"]["durability"]) == ("best_effort", "transient_local", "reliable", "volatile")
    stats = summary.statistics
    n = sum(e.steps for e in episodes)
    assert stats.message_count == 5 * n + 4 * len(episodes)  # per episode: markers, final clock, odom, result
    assert stats.chunk_count == len(summary.chunk_indexes) >= 1
    assert all(ci.compression == "zstd" and ci.message_index_length > 0 for ci in summary.chunk_indexes)
    assert stats.message_start_time == 0
    assert stats.message_end_time == sum(e.steps + 1 for e in episodes) * DT - DT
    [record] = [m for m in metadata if m.name == "rosbag2"]
    described = yaml.safe_load(record.metadata["serialized_metadata"])
    on_disk = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert described == on_disk
    assert (on_disk["version"], on_disk["storage_identifier"], on_disk["ros_distro"]) == (9, "mcap", "jazzy")
    assert on_disk["message_count"] == stats.message_count
    assert on_disk["relative_file_paths"] == [mcap_file(bag_dir).name]
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in on_disk["topics_with_message_count"]} == \
        {channels[t].topic: stats.channel_message_counts[channels[t].id] for t in channels}
    with Reader(bag_dir) as bag:  # rosbags' rosbag2 reader: metadata.yaml, QoS and hashes
        assert bag.message_count == stats.message_count
        assert {c.topic: c.digest for c in bag.connections} == {t: type_hash(v) for t, v in GRAPH_TOPICS.items()}
        clock = next(c for c in bag.connections if c.topic == "/clock")
        assert [q.reliability.name for q in clock.ext.offered_qos_profiles] == ["BEST_EFFORT"]


def test_offered_qos_yaml_is_rosbag2s_serialisation():
    """serialize_rclcpp_qos_vector (version 9): a yaml-cpp block list, no trailing newline."""
    from led_ros import messages as m

    text = dump_qos([graph_offered_qos(m.QOS_LATCHED)])
    assert text == ("- history: unknown\n  depth: 0\n  reliability: reliable\n  durability: transient_local\n"
                    "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n"
                    "    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n"
                    "    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false")
    assert dump_qos([]) == "[]"
    assert bag_reader.parse_qos(text) == (graph_offered_qos(m.QOS_LATCHED),)
    v8 = text.replace("unknown", "3").replace("reliable", "1").replace("transient_local", "1").replace("automatic", "1")
    assert bag_reader.parse_qos(v8) == (graph_offered_qos(m.QOS_LATCHED),)


# --- every kind of file, both readers -----------------------------------------------------------

@pytest.mark.parametrize("name", ["exploration-demonstrator-fast", "exploration-network-fast",
                                  "exploration-demonstrator-pymunk", "positioning-demonstrator-fast",
                                  "positioning-network-fast"])
def test_serialized_rollouts_decode_with_both_readers(serialized, name):
    bag_dir, episodes, task, world, seed = serialized[name]
    check_both_readers(bag_dir, episodes, task, world, seed)
    if task == "positioning":  # variable-length episodes that end by touching red
        assert any(e.terminated for e in episodes) and len({e.steps for e in episodes}) > 1


def test_plain_writer_file_decodes_with_both_readers(tmp_path):
    """BagWriter on its own: raw CDR bytes and ROS messages, any times, several chunks."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    sent = [f"message {i} " + "x" * (i % 50) for i in range(3000)]
    with BagWriter(tmp_path / "plain", chunk_size=8192, compression="lz4") as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String", [QosSpec()])
        bag.add_topic("/raw", "std_msgs/msg/String", [QosSpec(reliability="best_effort")])
        for i, text in enumerate(sent):
            if i % 3:
                bag.write("/chatter", String(data=text), 1_000 + i * 7)
            else:
                bag.write("/raw", serialize_message(String(data=text)), 1_000 + i * 7, publish_time_ns=5)
    by_mcap, by_rosbags = read_mcap_ros2(tmp_path / "plain"), read_rosbags(tmp_path / "plain")
    for topic, keep in (("/chatter", lambda i: i % 3), ("/raw", lambda i: not i % 3)):
        expected = [(1_000 + i * 7, text) for i, text in enumerate(sent) if keep(i)]
        assert [(e[0], e[3].data) for e in by_mcap[topic]] == expected
        assert [(e[0], e[2].data) for e in by_rosbags[topic]] == expected
    assert {e[1] for e in by_mcap["/raw"]} == {5}
    assert len(open_bag(tmp_path / "plain").messages()) == 3000


def test_training_records_the_best_controller_as_evaluate_record_does(trained_run, tmp_path):
    """bags/best: the first 3 evaluation trials of the run's seed, fast engine; `evaluate --record`
    of best.npz on those trials writes the same messages."""
    from led_ros.config import load_run_config

    best = trained_run / "bags" / "best"
    assert (best / "metadata.yaml").is_file()
    assert main(["evaluate", "--controller", str(trained_run / "best.npz"), "--seed", "1", "--trials", "3",
                 "--record", str(tmp_path / "again")]) == 0
    ours, theirs = open_bag(best), open_bag(tmp_path / "again")
    assert list(ours.topics) == list(theirs.topics)
    assert [(m.topic, m.log_time, repr(ours.decoder(m.topic)(m.data))) for m in ours.messages()] == \
        [(m.topic, m.log_time, repr(theirs.decoder(m.topic)(m.data))) for m in theirs.messages()]
    config = load_run_config(trained_run / "config.yaml", {})
    loaded = load_controller(trained_run / "best.npz")
    trials = exploration_trials(config.world, 1, 3)
    rollout = get_task("exploration").fast_engine(config.world, loaded.shape).rollout(loaded.params, trials)
    check_both_readers(best, episodes_from_rollout(config.world, trials, rollout, loaded.params, loaded.shape),
                       "exploration", config.world, 1)


def test_evaluate_record_pymunk_and_positioning(tmp_path):
    """`evaluate --record` with the pymunk engine, and for positioning's systematic protocol."""
    assert main(["evaluate", "--controller", "demonstrator", "--seed", "3", "--trials", "1", "--engine", "pymunk",
                 "--record", str(tmp_path / "slow")]) == 0
    world = ExplorationConfig()
    trials = exploration_trials(world, 3, 1)
    run = get_task("exploration").pymunk_engine_class()(world).run_episode(None, trials, 0)
    check_both_readers(tmp_path / "slow", episodes_from_pymunk(world, trials, [run]), "exploration", world, 3)
    assert main(["evaluate", "--task", "positioning", "--controller", "demonstrator", "--protocol", "systematic",
                 "--seed", "4", "--trials", "2", "--record", str(tmp_path / "pos")]) == 0
    pworld = PositioningConfig()
    post = make_post_trials(pworld, 4, 2)
    rollout = get_task("positioning").fast_engine(pworld, SHAPE32).rollout(None, post)
    check_both_readers(tmp_path / "pos", episodes_from_rollout(pworld, post, rollout), "positioning", pworld, 4)
    results = [result_values(e[-1]) for e in read_mcap_ros2(tmp_path / "pos")["/episode/result"]]
    assert [r["protocol"] for r in results] == ["systematic", "systematic"]


def test_the_tracked_sample_is_the_demonstrator_on_trial_0(tmp_path):
    """bags/sample_exploration_demonstrator is `led-ros evaluate --controller demonstrator --seed 0
    --trials 1 --record ...`: small, and both readers decode exactly that episode."""
    assert sum(p.stat().st_size for p in SAMPLE.iterdir()) < 400_000
    world = ExplorationConfig()
    trials = exploration_trials(world, 0, 1)
    rollout = get_task("exploration").fast_engine(world, SHAPE6).rollout(None, trials)
    check_both_readers(SAMPLE, episodes_from_rollout(world, trials, rollout), "exploration", world, 0)


# --- reading other writers' files -----------------------------------------------------------------

def rosbag2_style_file(path: Path, *, version: int = 9, start_wall: int = 1_700_000_000_000_000_000) -> Path:
    """A bag laid out as Jazzy's `ros2 bag record -s mcap` writes one (rosbag2_storage_mcap): no
    chunk CRC, no compression, a 'rosbag2' metadata record at the start and at the end, wall-clock
    log times and later publish times, /rosout and /parameter_events besides a realtime sim's topics
    driven by teleop (commands at their own times, not one per step)."""
    from mcap.writer import CompressionType, Writer
    from rcl_interfaces.msg import Log
    from rclpy.serialization import serialize_message

    from led_ros import messages as m

    path.mkdir()
    world = ExplorationConfig()
    layout = ir_ring_scan_layout(world)
    writer = Writer(str(path / f"{path.name}_0.mcap"), chunk_size=768 * 1024, compression=CompressionType.NONE,
                    enable_crcs=False)
    writer.start(profile="ros2", library="libmcap 1.2.1")

    def qos(reliability: str, durability: str) -> str:
        spec = QosSpec(reliability=reliability, durability=durability)
        text = dump_qos([spec])
        if version < 9:
            text = (text.replace("unknown", "3").replace("best_effort", "2").replace("reliable", "1")
                    .replace("transient_local", "1").replace("volatile", "2").replace("automatic", "1"))
        return text

    topics = {"/rosout": ("rcl_interfaces/msg/Log", qos("reliable", "transient_local")),
              "/parameter_events": ("rcl_interfaces/msg/ParameterEvent", qos("reliable", "volatile")),
              "/ir": ("sensor_msgs/msg/LaserScan", qos("reliable", "volatile")),
              "/odom": ("nav_msgs/msg/Odometry", qos("reliable", "volatile")),
              "/cmd_vel": ("geometry_msgs/msg/Twist", qos("reliable", "volatile")),
              "/markers": ("visualization_msgs/msg/MarkerArray", qos("reliable", "transient_local"))}
    meta = {"version": version, "storage_identifier": "mcap", "ros_distro": "jazzy"}
    writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump({**meta, "message_count": 0})})
    channels = {}
    for topic, (type_name, offered) in topics.items():
        schema = writer.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
        channels[topic] = writer.register_channel(topic, "cdr", schema, {
            "offered_qos_profiles": offered, "topic_type_hash": type_hash(type_name)})
    trials = exploration_trials(world, 9, 1)
    rollout = get_task("exploration").fast_engine(world, SHAPE6).rollout(None, trials)
    wall = start_wall
    writer.add_message(channels["/markers"], wall, serialize_message(
        m.arena_markers(world.arena_size, trials.cylinders[0], world.cylinder_radius, m.time_from_ns(0))), wall + 9)
    writer.add_message(channels["/rosout"], wall, serialize_message(Log(msg="hello")), wall + 9)
    sent = []
    n_cmd = 0
    for k in range(200):
        wall = start_wall + k * 50_000_000 + 123
        stamp = m.time_from_ns(k * DT)
        writer.add_message(channels["/ir"], wall, serialize_message(m.ir_scan(rollout.ir[0, k], layout, stamp)),
                           wall + 1)
        writer.add_message(channels["/odom"], wall + 5, serialize_message(
            m.odometry(rollout.poses[0, k], 0.0, 0.0, stamp)), wall + 6)
        if k % 3 == 0:  # a teleop sending a command every third step, 20 ms after the scan
            v, w = 0.05 + 0.0001 * k, 0.5 - 0.01 * k
            writer.add_message(channels["/cmd_vel"], wall + 20_000_000,
                               serialize_message(m.twist_msg(v, w)), wall + 20_000_001)
            sent.append((v, w))
            n_cmd += 1
    description = {**meta, "message_count": 2 + 200 * 2 + n_cmd}
    writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(description)})
    writer.finish()
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
        **description, "relative_file_paths": [f"{path.name}_0.mcap"]}}))
    return path, rollout, sent


@pytest.mark.parametrize("version", [8, 9])
def test_reads_rosbag2_style_recordings_and_pairs_teleop_commands(tmp_path, version):
    """A `ros2 bag record` file of a human driving a realtime sim: read, QoS of either metadata
    version, and each ir paired with the next cmd_vel for demonstration learning."""
    path, rollout, sent = rosbag2_style_file(tmp_path / "teleop", version=version)
    bag = open_bag(path)
    assert not bag.recovered and bag.message_count == 2 + 400 + len(sent)
    assert bag.topics["/ir"].qos == (QosSpec(),)
    assert bag.topics["/markers"].qos[0].durability == "transient_local"
    assert bag.topics["/cmd_vel"].type_hash == type_hash("geometry_msgs/msg/Twist")
    world = ExplorationConfig()
    pairs = demonstration_pairs(path, "exploration", world)
    assert len(pairs.inputs) == 1
    # ir k (k = 0..198) goes with the first command after it: the one sent at step 3 * ceil(k / 3).
    # The scans after the last command (k = 199) have no pair.
    ks = [k for k in range(200) if 3 * math.ceil(k / 3) < 200]
    np.testing.assert_array_equal(pairs.inputs[0], rollout.ir[0, ks].astype(np.float32).astype(np.float64))
    commands = np.array([sent[math.ceil(k / 3)] for k in ks])
    half = commands[:, 1] * world.axle / 2
    wheels = np.clip(np.stack([commands[:, 0] - half, commands[:, 0] + half], axis=1), -world.max_wheel_speed,
                     world.max_wheel_speed)
    np.testing.assert_allclose(pairs.targets[0], 0.5 * (wheels / world.max_wheel_speed + 1), rtol=0, atol=1e-15)


def test_reads_a_rosbags_written_mcap_bag(tmp_path):
    """Another independent writer: rosbags' rosbag2 writer with MCAP storage."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    Odometry = store.types["nav_msgs/msg/Odometry"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    Pose, Point, Quaternion = (store.types[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))
    PoseCov = store.types["geometry_msgs/msg/PoseWithCovariance"]
    TwistCov = store.types["geometry_msgs/msg/TwistWithCovariance"]
    Twist, Vector3 = store.types["geometry_msgs/msg/Twist"], store.types["geometry_msgs/msg/Vector3"]
    with Writer(tmp_path / "theirs", version=9, storage_plugin=StoragePlugin.MCAP) as bag:
        connection = bag.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        for k in range(50):
            msg = Odometry(header=Header(stamp=Time(sec=k * DT // 10**9, nanosec=k * DT % 10**9), frame_id="odom"),
                           child_frame_id="base_link",
                           pose=PoseCov(pose=Pose(position=Point(x=0.1 + 0.01 * k, y=0.5, z=0.0),
                                                  orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                                        covariance=np.zeros(36)),
                           twist=TwistCov(twist=Twist(linear=Vector3(x=0.0, y=0.0, z=0.0),
                                                      angular=Vector3(x=0.0, y=0.0, z=0.0)), covariance=np.zeros(36)))
            bag.write(connection, k * DT, store.serialize_cdr(msg, "nav_msgs/msg/Odometry"))
    ours = open_bag(tmp_path / "theirs")
    decoded = [ours.decoder("/odom")(m.data) for m in ours.messages()]
    assert [d.pose.pose.position.x for d in decoded] == [0.1 + 0.01 * k for k in range(50)]
    from led_ros.bags.plot import plot_bag

    png = plot_bag(tmp_path / "theirs", tmp_path / "theirs.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- recovery of files cut short --------------------------------------------------------------------

def chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end offset of each chunk record, messages in the chunks up to it), from the intact file's
    chunk indexes (mcap's seeking reader) and mcap's own chunk decoding."""
    import io

    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    data = path.read_bytes()
    with open(path, "rb") as handle:
        indexes = sorted(make_reader(handle).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    out, total = [], 0
    for ci in indexes:
        body = data[ci.chunk_start_offset + 9:ci.chunk_start_offset + ci.chunk_length]
        total += sum(isinstance(r, Message) for r in breakup_chunk(Chunk.read(ReadDataStream(io.BytesIO(body)))))
        out.append((ci.chunk_start_offset + ci.chunk_length, total))
    return out


def test_a_file_cut_anywhere_keeps_every_completed_chunk(tmp_path):
    """Cut an intact recording at many offsets: exactly the chunks that end before the cut come back."""
    source = tmp_path / "small"
    with BagWriter(source, chunk_size=4096) as bag:
        bag.add_topic("/n", "std_msgs/msg/String", [QosSpec()])
        from std_msgs.msg import String

        for i in range(2000):
            bag.write("/n", String(data=f"{i:06d}"), i)
    path = mcap_file(source)
    ends = chunk_ends(path)
    assert len(ends) >= 8
    data = path.read_bytes()
    cuts = sorted({e for e, _ in ends} | {e + 1 for e, _ in ends} | {e - 1 for e, _ in ends}
                  | set(range(30, len(data), 997)))
    for cut in cuts:
        if cut >= len(data) - 1:
            continue
        cut_file = tmp_path / "cut.mcap"
        cut_file.write_bytes(data[:cut])
        expected = max([n for end, n in ends if end <= cut], default=0)
        try:
            bag = open_bag(cut_file)
        except BagError as exc:  # cut inside the header: nothing to recover, one line says so
            assert expected == 0 and "not a readable MCAP file" in str(exc), cut
            continue
        got = [bag.decoder("/n")(m.data).data for m in bag.messages()] if bag.topics else []
        assert got == [f"{i:06d}" for i in range(expected)], cut
        if cut < ends[-1][0]:
            assert bag.recovered and bag.recoveries[0].messages == expected and "cut short" in bag.recovery_lines()[0]


WRITER_SCRIPT = textwrap.dedent("""
    import sys, time
    from std_msgs.msg import String
    from led_ros.bags.writer import BagWriter, QosSpec
    target, mode = sys.argv[1], sys.argv[2]
    bag = BagWriter(target, chunk_size=2048)
    bag.add_topic("/count", "std_msgs/msg/String", [QosSpec()])
    position, i = bag._stream.tell(), 0
    while True:
        bag.write("/count", String(data=f"{i:07d}"), i * 1000)
        i += 1
        if bag._stream.tell() != position:  # a chunk went to the OS: messages 0 .. i-1 are in chunks
            position = bag._stream.tell()
            print(position, i, flush=True)
            if mode == "pause" and i > 300:
                for j in range(5):  # into the next chunk, which the kill will cut off
                    bag.write("/count", String(data=f"{i + j:07d}"), (i + j) * 1000)
                print("ready", flush=True)
                time.sleep(60)
""")


@pytest.mark.parametrize("mode", ["pause", "running"])
def test_killed_writer_keeps_every_completed_chunk(tmp_path, mode):
    """A writer process SIGKILLed mid-write: every chunk it completed is recovered, in order, and the
    reader says how many messages came back.  'pause': killed with a chunk half filled; 'running':
    killed at a random moment of a tight write loop."""
    target = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", WRITER_SCRIPT, str(target), mode], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env())
    reports = []
    try:
        for line in proc.stdout:
            if line.strip() == "ready":
                break
            position, count = map(int, line.split())
            reports.append((position, count))  # before the check below: a report read is never dropped
            if mode == "running" and len(reports) >= 40:
                break
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=deadline(30))
    rest = proc.stdout.read()  # what it printed before it died (a last line may be cut)
    reports += [tuple(map(int, line.split())) for line in rest.splitlines()
                if len(line.split()) == 2 and all(w.isdigit() for w in line.split())]
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()
    assert not (target / "metadata.yaml").exists()  # it never finished
    path = mcap_file(target)
    size = path.stat().st_size
    bag = open_bag(target)
    assert bag.recovered
    recovered = [bag.decoder("/count")(m.data).data for m in bag.messages()]
    # The exact prefix of what was written ...
    assert recovered == [f"{i:07d}" for i in range(len(recovered))]
    # ... holding every chunk the writer reported complete and on disk (one more may have been
    # completed after its last report, before the kill).
    on_disk = [count for position, count in reports if position <= size]
    assert len(recovered) >= on_disk[-1]
    if mode == "pause":
        assert len(recovered) == reports[-1][1]
    recovery = bag.recoveries[0]
    assert recovery.messages == len(recovered)
    reported = len([p for p, _ in reports if p <= size])
    if mode == "pause":
        assert recovery.complete_chunks == reported
    else:  # killed at a random moment: one chunk may have been completed after the last report
        assert recovery.complete_chunks in (reported, reported + 1)
    assert f"recovered {len(recovered)} messages" in str(recovery)


@pytest.mark.parametrize("ending", ["with block", "close"])
def test_a_writer_interrupted_inside_a_chunk_write_is_never_finished(tmp_path, ending):
    """KeyboardInterrupt just after a chunk reached the file, before the MCAP writer indexed it (the
    moment a signal's random timing hits in test_a_signal_during_...): leaving the with block, or
    close() after the error (the record node's finally), writes no summary and no metadata.yaml, and
    the reader recovers exactly the chunks on disk, each once."""
    from std_msgs.msg import String

    target = tmp_path / ending.replace(" ", "_")
    bag = BagWriter(target, chunk_size=2048)
    bag.add_topic("/n", "std_msgs/msg/String", [QosSpec()])
    stream_write = bag._stream.write
    chunks = []

    def write_then_interrupt(data: bytes) -> int:
        stream_write(data)
        if data[:1] == b"\x06":  # a Chunk record
            chunks.append(data)
            if len(chunks) == 3:
                raise KeyboardInterrupt
        return len(data)

    bag._stream.write = write_then_interrupt
    with pytest.raises(KeyboardInterrupt):
        if ending == "with block":
            with bag:
                for i in range(5000):
                    bag.write("/n", String(data=f"{i:06d}"), i)
        else:
            try:
                for i in range(5000):
                    bag.write("/n", String(data=f"{i:06d}"), i)
            finally:
                bag.close()
    assert not (target / "metadata.yaml").exists()
    recovered = open_bag(target)
    got = [recovered.decoder("/n")(m.data).data for m in recovered.messages()]
    assert recovered.recovered and recovered.recoveries[0].complete_chunks == 3
    assert got == [f"{i:06d}" for i in range(len(got))] and len(got) > 0


SIGNAL_RUNS = 50
# Runs `led-ros evaluate --record` in forked children of one process that has loaded the engine's
# kernels, so a run takes half a second instead of three: the command's own code (its signal
# handling included) in a process of its own, signalled by os.kill once its file has appeared.
SIGNALLED_EVALUATE = textwrap.dedent("""
    import json, os, random, signal, sys, time, traceback
    from pathlib import Path
    from led_ros.cli import main
    root, runs, seed = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    EVALUATE = ["evaluate", "--task", "exploration", "--controller", "demonstrator", "--seed", "0", "--trials", "1"]

    def start(name):
        pid = os.fork()
        if pid == 0:
            for fd, suffix in ((1, "out"), (2, "err")):
                os.dup2(os.open(root / f"{name}.{suffix}", os.O_WRONLY | os.O_CREAT, 0o644), fd)
            status = None
            try:
                signal.signal(signal.SIGTERM, signal.SIG_IGN)  # outside the command's own handler
                status = main(EVALUATE + ["--record", str(root / name)])
            except BaseException:
                if status is None:  # escaped the command (not a signal landing after it returned)
                    traceback.print_exc()
                    status = 1
            finally:
                os._exit(status)
        return pid

    def recording_started(name, pid):
        path = root / name / f"{name}_0.mcap"
        while not path.exists():
            if os.waitpid(pid, os.WNOHANG)[0]:
                raise SystemExit(f"{name} ended before it recorded")
            time.sleep(0.0005)
        return time.monotonic()

    def exit_status(pid):
        return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])

    sys.stdout, stdout = sys.stderr, sys.stdout  # the warm-up's lines are not reports
    main(EVALUATE)  # the engine's kernels loaded before the children fork
    sys.stdout = stdout
    pid = start("whole")
    began = recording_started("whole", pid)
    status = exit_status(pid)
    span = time.monotonic() - began  # from the file's creation to the process's end
    print(json.dumps({"name": "whole", "status": status, "span": span}), flush=True)
    rng = random.Random(seed)
    for k in range(runs):
        name, signum, delay = f"run{k:02d}", rng.choice((signal.SIGINT, signal.SIGTERM)), rng.uniform(0.0, span)
        pid = start(name)
        recording_started(name, pid)
        time.sleep(delay)
        os.kill(pid, signum)
        print(json.dumps({"name": name, "signal": signal.Signals(signum).name, "delay": round(delay, 4),
                          "status": exit_status(pid)}), flush=True)
""")


def timeline(bag: bag_reader.Bag) -> list[tuple[str, int]]:
    """(topic, log time) of every message: which messages a recording holds, in order.  (Not the
    bytes: CDR's padding bytes are whatever the serializer's buffer held.)"""
    return [(m.topic, m.log_time) for m in bag.messages()]


def claimed_whole_verdict(bag_dir: Path, whole: list[tuple[str, int]]) -> str:
    """'' if a recording with a metadata.yaml holds what it claims, by rosbags, mcap's indexed reader
    and led_ros's; else what is wrong."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    claimed = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in claimed["topics_with_message_count"]}
    try:
        with AnyReader([bag_dir]) as bag:
            by_rosbags = [connection.topic for connection, _, _ in bag.messages()]
        with open(mcap_file(bag_dir), "rb") as handle:
            reader = make_reader(handle)
            by_mcap = [channel.topic for _, channel, _ in reader.iter_messages()]
            statistics = reader.get_summary().statistics.message_count
    except Exception as exc:  # noqa: BLE001 (whatever either reader raises on a damaged file)
        return f"claims {claimed['message_count']} messages but is unreadable: {type(exc).__name__}: {exc}"
    ours = open_bag(bag_dir)
    read = {"rosbags": len(by_rosbags), "mcap": len(by_mcap), "mcap statistics": statistics,
            "led_ros": ours.message_count}
    if set(read.values()) != {claimed["message_count"]} or ours.recovered:
        return f"claims {claimed['message_count']} messages; read {read}{' (recovered)' * ours.recovered}"
    if {t: by_rosbags.count(t) for t in counts} != counts:
        return f"claims {counts} per topic; rosbags read {dict((t, by_rosbags.count(t)) for t in counts)}"
    if timeline(ours) != whole[:ours.message_count]:
        return "its messages are not those of the whole recording"
    return ""


def unfinished_verdict(bag_dir: Path, whole: list[tuple[str, int]]) -> str:
    """'' if a recording without metadata.yaml is recovered with a warning (or, complete, read as
    it is) and holds a prefix of the whole recording, or holds no file (stopped as it started);
    else what is wrong."""
    if not any(bag_dir.iterdir()):
        return ""
    try:
        bag = open_bag(bag_dir)
    except BagError as exc:
        return f"unreadable: {exc}"
    messages = timeline(bag)
    if messages != whole[:len(messages)]:
        return f"its {len(messages)} messages are not the first of the whole recording"
    if bag.recovered:
        return "" if "cut short" in bag.recovery_lines()[0] else f"no warning: {bag.recovery_lines()}"
    return "" if len(messages) == len(whole) else f"complete, but only {len(messages)} of {len(whole)} messages"


def test_a_signal_during_evaluate_record_leaves_a_whole_bag_or_none_claiming_to_be(tmp_path):
    """SIGINT or SIGTERM at 50 random moments of `evaluate --record`: every recording with a
    metadata.yaml is whole (rosbags, mcap's indexed reader and led_ros's read every message it
    counts), and every one without is recovered with a warning, holding the first messages of the
    uninterrupted recording.  The command exits 130 with one line."""
    seed = int.from_bytes(os.urandom(4), "little")
    proc = subprocess.run([sys.executable, "-c", SIGNALLED_EVALUATE, str(tmp_path), str(SIGNAL_RUNS), str(seed)],
                          capture_output=True, text=True, env=env(), timeout=deadline(180))
    assert proc.returncode == 0, proc.stderr[-3000:]
    reports = [json.loads(line) for line in proc.stdout.splitlines()]
    assert reports[0]["status"] == 0 and len(reports) == SIGNAL_RUNS + 1, proc.stdout[-3000:]
    whole = timeline(open_bag(tmp_path / "whole"))
    assert claimed_whole_verdict(tmp_path / "whole", whole) == "" and len(whole) > 1000
    wrong, unfinished = [], 0
    for report in reports[1:]:
        name = report["name"]
        bag_dir = tmp_path / name
        if (bag_dir / "metadata.yaml").exists():
            verdict = claimed_whole_verdict(bag_dir, whole)
        else:
            verdict = unfinished_verdict(bag_dir, whole)
            unfinished += 1
        stderr = (tmp_path / f"{name}.err").read_text()
        if report["status"] != 130 and not (report["status"] == 0 and (bag_dir / "metadata.yaml").exists()):
            verdict += f" exit status {report['status']}"
        elif report["status"] == 130 and stderr != "led-ros: interrupted\n":
            verdict += f" stderr {stderr[-300:]!r}"
        if verdict:
            wrong.append(f"{name} ({report['signal']} after {report['delay']} s): {verdict}")
    assert not wrong, f"{len(wrong)} of {SIGNAL_RUNS} (seed {seed}):\n" + "\n".join(wrong)
    # Most signals landed while the file was written, not after (the test is not vacuous).
    assert unfinished >= SIGNAL_RUNS // 4, unfinished


# --- errors and overwriting -----------------------------------------------------------------------

def bad_recordings(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """{case: (path, expected text of the one-line error)}"""
    from nav_msgs.msg import Odometry

    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("this is not an MCAP file\n")
    no_odom = tmp_path / "no_odom"
    with BagWriter(no_odom) as bag:
        bag.add_topic("/clock", "rosgraph_msgs/msg/Clock", [QosSpec()])
        from rosgraph_msgs.msg import Clock

        bag.write("/clock", Clock(), 0)
    unknown = tmp_path / "unknown_type"
    with BagWriter(unknown) as bag:
        bag.add_topic("/odom", "foo_msgs/msg/Pose2D", [QosSpec()], "RIHS01_" + "0" * 64,
                      definition="float64 x\nfloat64 y\n")
        bag.write("/odom", b"\x00\x01\x00\x00" + bytes(16), 0)
    undecodable = tmp_path / "idl_only.mcap"  # a schema in an encoding no reader here decodes
    from mcap.writer import Writer
    from rclpy.serialization import serialize_message

    writer = Writer(str(undecodable))
    writer.start(profile="ros2")
    schema = writer.register_schema("nav_msgs/msg/Odometry", "ros2idl", b"module nav_msgs { };")
    channel = writer.register_channel("/odom", "cdr", schema)
    writer.add_message(channel, 0, serialize_message(Odometry()), 0)
    writer.finish()
    return {"not mcap": (not_mcap, "is not an MCAP file"), "missing topic": (no_odom, "lacks the topic"),
            "unknown type": (unknown, "foo_msgs/msg/Pose2D"), "undecodable": (undecodable, "unknown message type"),
            "no such file": (tmp_path / "nothing_here", "does not exist")}


def run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, env=env(), timeout=60)


def test_plot_bag_and_replay_reject_bad_recordings_with_one_line(tmp_path):
    cases = bad_recordings(tmp_path)
    replay = executable("replay")
    procs = {}
    for case, (path, _) in cases.items():
        procs[("plot-bag", case)] = subprocess.Popen(
            [sys.executable, "-m", "led_ros", "plot-bag", str(path), "--out", str(tmp_path / f"{case}.png")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
        if case not in ("missing topic", "undecodable"):  # replay republishes bytes, needs no decoding
            procs[("replay", case)] = subprocess.Popen([str(replay), str(path)], stdout=subprocess.PIPE,
                                                       stderr=subprocess.PIPE, text=True, env=env())
    procs[("replay", "missing topic")] = subprocess.Popen(
        [str(replay), str(cases["missing topic"][0]), "--topics", "ir"], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env=env())
    for (tool, case), proc in procs.items():
        out, err = proc.communicate(timeout=60)
        expected = cases[case][1] if not (tool == "replay" and case == "unknown type") else "unknown message type"
        assert proc.returncode == 2, (tool, case, out, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (tool, case, err)
        assert expected in err, (tool, case, err)
        assert not (tmp_path / f"{case}.png").exists()


def test_plot_bag_writes_pngs(tmp_path, serialized):
    for name in ("exploration-network-fast", "positioning-demonstrator-fast"):
        bag_dir = serialized[name][0]
        assert main(["plot-bag", str(bag_dir), "--out", str(tmp_path / f"{name}.png")]) == 0
        png = (tmp_path / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_a_recording_is_never_overwritten_without_force(tmp_path, capsys):
    target = tmp_path / "rec"
    assert main(["evaluate", "--controller", "demonstrator", "--trials", "1", "--record", str(target)]) == 0
    before = {p.name: p.read_bytes() for p in target.iterdir()}
    with pytest.raises(UsageError, match="already exists"):
        BagWriter(target)
    with pytest.raises(UsageError, match="already exists"):
        BagWriter(target / "rec_0.mcap")
    capsys.readouterr()
    assert main(["evaluate", "--controller", "demonstrator", "--seed", "7", "--trials", "1", "--record",
                 str(target)]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert {p.name: p.read_bytes() for p in target.iterdir()} == before
    recorder = run([str(executable("record")), str(target)])
    assert recorder.returncode == 2 and "already exists" in recorder.stderr
    assert len(recorder.stderr.strip().splitlines()) == 1
    assert {p.name: p.read_bytes() for p in target.iterdir()} == before
    assert main(["evaluate", "--controller", "demonstrator", "--seed", "7", "--trials", "1", "--record",
                 str(target), "--force"]) == 0
    assert result_values(open_bag(target).decoder("/episode/result")(
        open_bag(target).messages(["/episode/result"])[0].data))["trial_seed"] == "7"
    assert main(["evaluate", "--controller", "demonstrator", "--trials", "1", "--force"]) == 2  # --force alone


# --- learning from recordings ------------------------------------------------------------------------

def tiny_run(tmp_path: Path, condition: str, recording: Path | None, **extra) -> Path:
    config = tmp_path / f"{condition}.yaml"
    config.write_text(yaml.safe_dump({"iterations": 2, "xnes": {"initial_candidates": 8},
                                      "selection": {"candidates": 2, "trials": 2},
                                      "world": {"trial_steps": 60, "trials_per_evaluation": 3}, **extra}))
    out = tmp_path / f"{condition}-{'rec' if recording else 'builtin'}"
    args = ["train", "--condition", condition, "--seed", "4", "--config", str(config), "--out", str(out), "--quiet"]
    if recording is not None:
        args += ["--demonstrations", str(recording)]
    assert main(args) == 0
    return out


def test_demonstrations_from_a_recording_match_the_builtin_demonstrator(tmp_path):
    """A recording of the demonstrator on exactly the trials of d-offline's first iteration teaches
    what the built-in demonstrator teaches on them (up to the float32 of the IR messages), and E&D's
    special sample from it is the engine's batch weight change."""
    from led_ros.config import load_run_config
    from led_ros.core.conditions import TRAIN_STREAM, make_condition
    from led_ros.tasks import make_task

    config = load_run_config(None, {"condition": "d-offline", "seed": 4, "iterations": 1})
    config = dataclasses.replace(config, world=dataclasses.replace(config.world, trial_steps=80,
                                                                   trials_per_evaluation=3))
    task = make_task(config)
    trials = task.trials((4, TRAIN_STREAM, 1), 3)
    rollout = task.engine.rollout(None, trials)
    recording = write_episodes(tmp_path / "demo", "exploration", config.world,
                               episodes_from_rollout(config.world, trials, rollout), trial_seed=0)
    pairs = demonstration_pairs(recording, "exploration", config.world)
    assert [len(x) for x in pairs.inputs] == [80, 80, 80]
    np.testing.assert_allclose(pairs.all_inputs, rollout.ir.reshape(-1, 6), rtol=0, atol=6e-8)
    np.testing.assert_allclose(pairs.all_targets, 0.5 * (rollout.teaching.reshape(-1, 2) / 0.104 + 1),
                               rtol=0, atol=1e-12)

    builtin = make_condition(config, task)
    builtin.start()
    from_recording = make_condition(dataclasses.replace(
        config, demonstration=dataclasses.replace(config.demonstration, recording=str(recording))), task)
    from_recording.start()
    (a, pa), (b, pb) = builtin.iterate(1), from_recording.iterate(1)
    np.testing.assert_allclose(pb, pa, rtol=0, atol=1e-5)
    assert a.demo_steps == b.demo_steps == 240 and math.isclose(a.demo_mse, b.demo_mse, rel_tol=1e-4)

    ed = dataclasses.replace(config, condition="ed")
    engine_ed, recorded_ed = make_condition(ed, task), make_condition(dataclasses.replace(
        ed, demonstration=dataclasses.replace(ed.demonstration, recording=str(recording))), task)
    engine_ed.start()
    recorded_ed.start()
    sa, ma = engine_ed.special_sample(trials)
    sb, mb = recorded_ed.special_sample(trials)
    np.testing.assert_allclose(sb, sa, rtol=0, atol=1e-6)
    assert math.isclose(ma, mb, rel_tol=1e-4)


def test_train_with_demonstrations(tmp_path):
    """`train --demonstrations` for d-offline and ed: recorded in the config, different from the
    built-in run, deterministic; wrong conditions and bad recordings are one-line errors."""
    recording = SAMPLE
    runs = {c: tiny_run(tmp_path, c, recording) for c in ("d-offline", "ed")}
    for condition, out in runs.items():
        config = yaml.safe_load((out / "config.yaml").read_text())
        assert config["demonstration"]["recording"] == str(recording)
        rows = (out / "progress.csv").read_text().splitlines()[1:]
        assert [int(r.split(",")[-1]) for r in rows] == [1500, 3000]  # one pass over the 1500 pairs
        (tmp_path / "builtin").mkdir(exist_ok=True)
        (tmp_path / "again").mkdir(exist_ok=True)
        builtin = tiny_run(tmp_path / "builtin", condition, None)
        assert (out / "progress.csv").read_text() != (builtin / "progress.csv").read_text()
        again = tiny_run(tmp_path / "again", condition, recording)
        assert (out / "progress.csv").read_bytes() == (again / "progress.csv").read_bytes()
    out = tmp_path / "bad"
    for args, text in ((["--condition", "e", "--demonstrations", str(recording)], "applies to d-offline"),
                       (["--condition", "d-offline", "--demonstrations", str(tmp_path / "none")], "does not exist"),
                       (["--condition", "d-offline", "--demonstrations",
                         str(mcap_file(SAMPLE).parent / "metadata.yaml")], "not an MCAP file")):
        proc = run([sys.executable, "-m", "led_ros", "train", "--out", str(out), "--iterations", "1", *args])
        assert proc.returncode == 2 and text in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert not out.exists()


def test_a_recording_where_the_learner_drove_teaches_the_teachers_answers(tmp_path):
    """DAgger's data: a network drove while the demonstrator answered each state on teaching_input.
    `train --demonstrations` learns the teaching inputs (pairing auto), says so, and learns exactly
    what the same pairs given directly teach; pairing cmd_vel would learn the driver's commands, and
    pairing teaching_input on a recording without them is a one-line error."""
    from led_ros.config import load_run_config
    from led_ros.core.conditions import TRAIN_STREAM, make_condition
    from led_ros.core.patterns import train_patterns
    from led_ros.tasks import make_task

    config = load_run_config(None, {"condition": "d-offline", "seed": 4})
    config = dataclasses.replace(config, world=dataclasses.replace(config.world, trial_steps=60,
                                                                   trials_per_evaluation=2))
    task = make_task(config)
    trials = task.trials((4, TRAIN_STREAM, 1), 2)
    driver = np.random.default_rng(1).normal(0.0, 1.0, SHAPE6.n_params)
    rollout = task.engine.rollout(driver, trials)
    episodes = episodes_from_rollout(config.world, trials, rollout, driver, SHAPE6)
    recording = write_episodes(tmp_path / "dagger", "exploration", config.world, episodes, trial_seed=0)
    teacher = 0.5 * (rollout.teaching.reshape(-1, 2) / config.world.max_wheel_speed + 1)
    commands = 0.5 * (np.concatenate([e.commands for e in episodes]) / config.world.max_wheel_speed + 1)
    assert not np.allclose(teacher, commands)
    pairs = demonstration_pairs(recording, "exploration", config.world)
    np.testing.assert_allclose(pairs.all_targets, teacher, rtol=0, atol=1e-12)
    np.testing.assert_allclose(demonstration_pairs(recording, "exploration", config.world,
                                                   pairing="cmd_vel").all_targets, commands, rtol=0, atol=1e-12)

    # d-offline from this recording: one pass over the teacher's pairs per iteration.
    condition = make_condition(dataclasses.replace(
        config, demonstration=dataclasses.replace(config.demonstration, recording=str(recording))), task)
    condition.start()
    before = condition.params.copy()
    _record, learned = condition.iterate(1)
    want, _ = train_patterns(before, pairs.all_inputs, teacher, 0.2, SHAPE6)
    np.testing.assert_allclose(learned, want, rtol=0, atol=1e-12)
    assert condition.notes[-1].endswith("(each observation paired with the teaching_input of its stamp)")
    proc = run([sys.executable, "-m", "led_ros", "train", "--condition", "d-offline", "--seed", "4",
                "--iterations", "1", "--demonstrations", str(recording), "--out", str(tmp_path / "said")])
    assert proc.returncode == 0, proc.stderr
    assert "(each observation paired with the teaching_input of its stamp)" in proc.stdout + proc.stderr

    bare = write_episodes(tmp_path / "bare", "exploration", config.world, episodes, trial_seed=0, teaching=False)
    strict = tmp_path / "strict.yaml"
    strict.write_text(yaml.safe_dump({"demonstration": {"pairing": "teaching_input"}}))
    proc = run([sys.executable, "-m", "led_ros", "train", "--condition", "d-offline", "--config", str(strict),
                "--demonstrations", str(bare), "--out", str(tmp_path / "never")])
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "lacks the topic teaching_input" in proc.stderr and not (tmp_path / "never").exists()
    # With pairing auto the same bare recording falls back to the driver's commands.
    assert demonstration_pairs(bare, "exploration", config.world).notes[-1].endswith("paired with the next cmd_vel)")


def test_default_runs_do_not_read_recordings(tmp_path, monkeypatch):
    """Without --demonstrations the conditions never touch led_ros.bags (the paper's conditions run
    exactly as before: the existing determinism tests hold them)."""
    import led_ros.bags.rollouts as rollouts

    reads: list[tuple] = []
    monkeypatch.setattr(rollouts, "demonstration_pairs", lambda *args, **_kwargs: reads.append(args))
    for condition in ("d-offline", "ed"):
        out = tiny_run(tmp_path, condition, None)
        assert (out / "summary.json").is_file()
    assert reads == []


def test_pairs_a_rosbag2_lockstep_recording_in_publication_order(tmp_path):
    """`ros2 bag record --use-sim-time` of a lockstep graph: log time = the recorder's clock (which
    lags behind the sim), publish time = the DDS source time, and the command often arrives before
    the observation it answers.  Pairing in publication order still gives ir k -> cmd_vel k."""
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import serialize_message

    from led_ros import messages as m

    world = ExplorationConfig()
    trials = exploration_trials(world, 8, 1)
    rollout = get_task("exploration").fast_engine(world, SHAPE6).rollout(None, trials)
    bag_dir = tmp_path / "lockstep"
    bag_dir.mkdir()
    writer = Writer(str(bag_dir / "lockstep_0.mcap"), compression=CompressionType.NONE, enable_crcs=False)
    writer.start(profile="ros2", library="libmcap 1.2.1")
    channels = {}
    for topic, type_name in (("/ir", "sensor_msgs/msg/LaserScan"), ("/cmd_vel", "geometry_msgs/msg/Twist")):
        schema = writer.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
        channels[topic] = writer.register_channel(topic, "cdr", schema, {"offered_qos_profiles": dump_qos([QosSpec()]),
                                                                         "topic_type_hash": type_hash(type_name)})
    layout = ir_ring_scan_layout(world)
    wall = 1_700_000_000_000_000_000
    for k in range(300):
        published_ir, published_cmd = wall + k * 1_000_000, wall + k * 1_000_000 + 400_000
        clock = max(0, k - 1) * DT  # the recorder's sim clock is a step behind
        left, right = rollout.teaching[0, k]
        cmd = serialize_message(m.twist_msg(*m.wheels_to_twist(left, right, world.axle)))
        scan = serialize_message(m.ir_scan(rollout.ir[0, k], layout, m.time_from_ns(k * DT)))
        records = [("/cmd_vel", cmd, published_cmd), ("/ir", scan, published_ir)]  # the command arrived first
        for topic, data, published in (records if k % 2 else records[::-1]):
            writer.add_message(channels[topic], clock, data, published)
    writer.finish()
    pairs = demonstration_pairs(bag_dir, "exploration", world)
    np.testing.assert_array_equal(pairs.all_inputs, rollout.ir[0, :300].astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(pairs.all_targets, 0.5 * (rollout.teaching[0, :300] / world.max_wheel_speed + 1),
                               rtol=0, atol=1e-12)


def test_positioning_pairs_join_the_three_scans(serialized):
    """Positioning: ir, camera/red and camera/blue of a stamp make the 32 inputs, per episode.  A
    network drove this recording while the demonstrator answered each state on teaching_input: by
    default (auto) the pairs are the teacher's (DAgger's data), with pairing cmd_vel the driver's."""
    bag_dir, episodes, _, world, _ = serialized["positioning-network-fast"]
    for pairing, answer in (("auto", "teaching"), ("teaching_input", "teaching"), ("cmd_vel", "commands")):
        pairs = demonstration_pairs(bag_dir, "positioning", world, pairing=pairing)
        assert [len(x) for x in pairs.inputs] == [e.steps for e in episodes]
        for x, y, e in zip(pairs.inputs, pairs.targets, episodes):
            np.testing.assert_array_equal(x, e.inputs.astype(np.float32).astype(np.float64))
            np.testing.assert_allclose(y, 0.5 * (getattr(e, answer) / world.max_wheel_speed + 1), rtol=0, atol=1e-12)
        paired_with = "the teaching_input of its stamp" if answer == "teaching" else "the next cmd_vel"
        assert pairs.notes[-1].endswith(f"(each observation paired with {paired_with})"), pairs.notes
    assert not np.allclose(episodes[0].teaching, episodes[0].commands)  # the two pairings differ here
    with pytest.raises(BagError, match="network reads 6"):
        demonstration_pairs(bag_dir, "exploration", ExplorationConfig())


def test_a_pairing_that_yields_few_pairs_is_refused_unless_allowed(serialized, tmp_path):
    """Header stamps all 0 (a driver that stamps nothing): every observation after an episode's
    first repeats its stamp, so either pairing keeps one pair an episode.  That is a BagError
    saying why, unless allow_few_pairs (then a warning, never a quiet note).  A recovered
    recording's "cut short" line is a warning too; the whole recording has none."""
    bag_dir, episodes, _, world, _ = serialized["exploration-demonstrator-fast"]
    steps = sum(e.steps for e in episodes)
    whole = demonstration_pairs(bag_dir, "exploration", world)
    assert whole.n == steps and whole.warnings == ()
    assert f"pairs of {steps} observations in {len(episodes)} episodes" in whole.notes[-1]
    unstamped = rerecord(bag_dir, tmp_path / "unstamped", zero_stamps=True)
    for pairing, unpaired in (("auto", "have no teaching_input of their stamp"),
                              ("cmd_vel", "have no cmd_vel after them in their episode")):
        with pytest.raises(BagError) as refused:
            demonstration_pairs(unstamped, "exploration", world, pairing=pairing)
        shown = "teaching_input" if pairing == "auto" else pairing
        assert str(refused.value) == (
            f"{unstamped} yields only {len(episodes)} (sensors, {shown}) pairs from {steps} observations: "
            f"{steps - len(episodes)} repeat the stamp of the one before, 0 {unpaired}; to learn from them "
            "anyway, use --allow-few-pairs (demonstration.allow_few_pairs)")
        allowed = demonstration_pairs(unstamped, "exploration", world, pairing=pairing, allow_few_pairs=True)
        assert allowed.n == len(episodes)
        assert allowed.warnings == ((f"{str(refused.value).split(';')[0]} (learning from them: "
                                     "demonstration.allow_few_pairs)"),)
    cut = rerecord(bag_dir, tmp_path / "cut", finished=False)
    recovered = demonstration_pairs(cut, "exploration", world)
    assert recovered.n == steps and len(recovered.warnings) == 1 and "was cut short" in recovered.warnings[0]
    assert not any("cut short" in note for note in recovered.notes)


def test_plot_bag_output_names_and_namespaces(tmp_path):
    """--out is a PNG (checked before any work; a name without suffix gets .png, and that is what is
    printed), and a namespace that holds nothing names the topic it looked for."""
    from led_ros.bags.plot import plot_bag
    from led_ros.errors import UsageError

    with pytest.raises(UsageError, match=r"plot-bag writes PNG files \(.png\), not .txt"):
        plot_bag(SAMPLE, tmp_path / "x.txt")
    assert not (tmp_path / "x.txt").exists()
    written = plot_bag(SAMPLE, tmp_path / "plain")
    assert written == tmp_path / "plain.png" and written.is_file()
    with pytest.raises(Exception, match=r"lacks the topic /robot9/odom \(recorded: "):
        plot_bag(SAMPLE, tmp_path / "a.png", namespace="/robot9")
