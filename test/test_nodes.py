"""The node graph in one process: message conversions, lockstep parity with the engine, bad input.

Every node here runs in this process on one executor (``_ros.make_executor``), in an rclpy Context
of its own on a ROS_DOMAIN_ID this process holds alone (test/domains.py), with discovery kept on
this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
Each test puts its nodes in a namespace of its own, so tests never hear each other's topics.
Waits are bounded polls of the executor, never fixed sleeps.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # before rclpy.init (rcl reads it there)

import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan
from visualization_msgs.msg import Marker, MarkerArray

from domains import domain_id
from led_ros import messages as m
from led_ros.config import RunConfig
from led_ros.core.controller import Controller, save_controller
from led_ros.core.network import NetworkShape
from led_ros.engines.pymunk_common import NetworkPolicy
from led_ros.messages import ir_ring_scan_layout
from led_ros.nodes import qos
from led_ros.nodes.demonstrator import DemonstratorNode
from led_ros.nodes.policy import PolicyNode
from led_ros.nodes.sim import SimNode
from led_ros.tasks.exploration.pymunk_engine import PymunkExplorationEngine
from led_ros.tasks.exploration.world import ExplorationConfig, demonstrator_speeds
from led_ros.worlds.arena import make_trials
from ros_graph import Graph

DOMAIN_ID = domain_id("nodes")
WORLD = ExplorationConfig()
SHAPE = NetworkShape(6, 6, 2)


# --- message conversions (no ROS graph) ---------------------------------------------------------


def test_twist_wheels_round_trip_and_clipping():
    axle, vmax = WORLD.axle, WORLD.max_wheel_speed
    for v_l, v_r in [(0.1, 0.1), (-0.05, 0.08), (0.104, -0.104), (0.0, 0.0), (0.02, 0.03)]:
        v, w = m.wheels_to_twist(v_l, v_r, axle)
        assert v == pytest.approx((v_l + v_r) / 2) and w == pytest.approx((v_r - v_l) / axle)
        back = m.twist_to_wheels(v, w, axle, vmax)
        assert back == pytest.approx((v_l, v_r), abs=1e-15)
    # v_l = v - w * axle / 2, v_r = v + w * axle / 2, each clipped to +-v_max.
    assert m.twist_to_wheels(0.05, 1.0, axle, vmax) == pytest.approx((0.05 - 0.0265, 0.05 + 0.0265))
    assert m.twist_to_wheels(1.0, 0.0, axle, vmax) == (vmax, vmax)
    assert m.twist_to_wheels(0.0, 100.0, axle, vmax) == (-vmax, vmax)
    assert m.twist_to_wheels(-0.1, -10.0, axle, vmax) == (vmax, -vmax)
    for bad in [(math.nan, 0.0), (0.0, math.inf)]:
        with pytest.raises(m.MalformedMessage):
            m.twist_to_wheels(*bad, axle, vmax)
    msg = m.twist_msg(0.01, -0.5)
    assert (msg.linear.x, msg.angular.z) == (0.01, -0.5)
    assert m.twist_from_msg(msg) == (0.01, -0.5)
    msg.linear.y = math.nan
    with pytest.raises(m.MalformedMessage):
        m.twist_from_msg(msg)


def test_laserscan_layout():
    layout = ir_ring_scan_layout(WORLD)
    ir = np.array([0.0, 0.1, 0.25, 1.0, 0.333333333333, 0.7])
    msg = m.ir_scan(ir, layout, m.time_from_ns(1_250_000_000))
    assert msg.header.frame_id == "base_link"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 250_000_000)
    assert msg.angle_min == pytest.approx(math.radians(60), abs=1e-6)
    assert msg.angle_increment == pytest.approx(math.radians(-24), abs=1e-6)
    assert msg.angle_max == pytest.approx(math.radians(-60), abs=1e-6)
    # Beam i is at angle_min + i * angle_increment: sensor i of the world.
    for i, angle in enumerate(WORLD.ir_angles_deg):
        assert msg.angle_min + i * msg.angle_increment == pytest.approx(math.radians(angle), abs=1e-6)
    assert len(msg.ranges) == 6 and all(math.isnan(r) for r in msg.ranges)  # no ranges given: not measured
    beams = np.array([0.03, np.inf, 0.05, 0.0275, np.inf, 0.0601])
    ranged = m.ir_scan(ir, layout, m.time_from_ns(0), ranges=beams)
    np.testing.assert_array_equal(np.asarray(ranged.ranges), beams.astype(np.float32))
    again = m.ir_scan(ir, layout, m.time_from_ns(5), out=msg, ranges=beams)  # the sim's reused message
    assert again is msg and np.array_equal(np.asarray(msg.ranges), beams.astype(np.float32))
    assert msg.range_min == 0.0
    assert msg.range_max == pytest.approx(WORLD.robot_radius + 0.040, abs=1e-7)
    assert msg.scan_time == pytest.approx(0.05) and msg.time_increment == 0.0
    assert np.array_equal(np.asarray(msg.intensities), ir.astype(np.float32))
    back = m.ir_from_scan(msg, 6)
    assert back.dtype == np.float64 and np.array_equal(back, ir.astype(np.float32).astype(np.float64))


@pytest.mark.parametrize("intensities, why", [
    ([0.1] * 5, "5 intensities"), ([0.1] * 7, "7 intensities"), ([0.1, math.nan, 0, 0, 0, 0], "NaN"),
    ([0.1, math.inf, 0, 0, 0, 0], "infinite"), ([0.1, 1.5, 0, 0, 0, 0], "[0, 1]"), ([-0.2] + [0] * 5, "[0, 1]"),
])
def test_malformed_scans_are_rejected(intensities, why):
    msg = LaserScan()
    msg.intensities = [float(v) for v in intensities]
    with pytest.raises(m.MalformedMessage):
        m.ir_from_scan(msg, 6)


def test_episode_result_message_round_trips_and_rejects_others():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import deserialize_message, serialize_message

    fields = m.result_fields(task="positioning", trial_seed=2**63 - 1, trial=3, fitness=0.1 + 0.2, steps=17,
                             reason="terminated", start_ns=12_050_000_000)
    fields["protocol"] = "systematic"
    sent = m.result_msg(fields, 12_900_000_000)
    msg = deserialize_message(serialize_message(sent), DiagnosticArray)
    assert m.ns_from_time(msg.header.stamp) == 12_900_000_000
    (status,) = msg.status
    assert (status.level, status.name, status.message, status.hardware_id) == \
        (DiagnosticStatus.OK, "episode result", "terminated", "positioning")
    assert {kv.key: kv.value for kv in status.values} == {
        "task": "positioning", "trial_seed": str(2**63 - 1), "trial": "3", "fitness": "0.30000000000000004",
        "steps": "17", "reason": "terminated", "protocol": "systematic", "start_sec": "12",
        "start_nanosec": "50000000"}
    assert m.result_from_msg(msg) == fields  # exactly: the float64 fitness and the 64-bit seed
    assert m.result_start_ns(fields) == 12_050_000_000

    def without(key: str) -> DiagnosticArray:
        broken = deserialize_message(serialize_message(sent), DiagnosticArray)
        broken.status[0].values = [kv for kv in broken.status[0].values if kv.key != key]
        return broken

    with pytest.raises(m.MalformedMessage, match="start_nanosec"):
        m.result_from_msg(without("start_nanosec"))
    bad = without("steps")
    bad.status[0].values.append(KeyValue(key="steps", value="many"))
    with pytest.raises(m.MalformedMessage, match="bad value"):
        m.result_from_msg(bad)
    with pytest.raises(m.MalformedMessage, match="one status"):
        m.result_from_msg(DiagnosticArray(status=[status, status]))
    with pytest.raises(m.MalformedMessage, match="one status"):
        m.result_from_msg(DiagnosticArray())


def test_odometry_quaternion_and_frames():
    for yaw in [0.0, 0.3, -1.2, math.pi / 2, 3.0, -3.0, 7.0, -20.0]:
        msg = m.odometry((0.25, 0.75, yaw), 0.05, -0.4, m.time_from_ns(50_000_000))
        q = msg.pose.pose.orientation
        assert (q.x, q.y) == (0.0, 0.0)
        assert q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2 == pytest.approx(1.0)
        wrapped = math.remainder(yaw, 2 * math.pi)
        assert (q.z, q.w) == pytest.approx((math.sin(wrapped / 2), math.cos(wrapped / 2)))
        assert q.w >= 0.0
        assert m.yaw_from_quaternion(q) == pytest.approx(wrapped, abs=1e-12)
        assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
        assert (msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z) == (0.25, 0.75, 0.0)
        assert (msg.twist.twist.linear.x, msg.twist.twist.angular.z) == (0.05, -0.4)
        assert m.pose_from_odometry(msg) == pytest.approx([0.25, 0.75, wrapped], abs=1e-12)
        # Small diagonal covariances (x, y, z, roll, pitch, yaw): 1e-6 in the plane, 1e-9 off it.
        for covariance in (msg.pose.covariance, msg.twist.covariance):
            matrix = np.asarray(covariance).reshape(6, 6)
            assert np.array_equal(matrix, np.diag([1e-6, 1e-6, 1e-9, 1e-9, 1e-9, 1e-6]))


def test_odom_transform_is_odometrys_pose_and_is_rewritten_in_place():
    """tf's odom -> base_link carries odom's pose and stamp; a reused transform gets the new ones."""
    first = m.odom_transform((0.25, 0.75, 0.3), m.time_from_ns(50_000_000))
    for yaw in [0.0, -1.2, 3.0, -20.0]:
        stamp = m.time_from_ns(100_000_000)
        odom = m.odometry((0.5, 0.125, yaw), 0.0, 0.0, stamp)
        t = m.odom_transform((0.5, 0.125, yaw), stamp, out=first)
        assert t is first
        assert (t.header.frame_id, t.child_frame_id) == ("odom", "base_link") and t.header.stamp == stamp
        p, q = odom.pose.pose.position, odom.pose.pose.orientation
        tr, rot = t.transform.translation, t.transform.rotation
        assert (tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w) == (p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def test_stamps_recover_the_step():
    dt = WORLD.dt
    assert m.dt_ns(dt) == 50_000_000
    start = 75_050_000_000  # an episode starting 75.05 s into the sim clock
    for k in [0, 1, 2, 19, 20, 1499, 1500, 123_456]:
        stamp = m.stamp_for_step(start, k, dt)
        assert m.ns_from_time(stamp) == start + k * 50_000_000
        assert m.step_from_stamp(stamp, m.time_from_ns(start), dt) == k
        assert m.step_from_stamp(m.ns_from_time(stamp), start, dt) == k
    with pytest.raises(ValueError):
        m.step_from_stamp(start + 1, start, dt)
    with pytest.raises(ValueError):
        m.step_from_stamp(start - 50_000_000, start, dt)


def test_markers():
    cylinders = np.array([[0.2, 0.3], [0.5, 0.5], [0.9, 0.1]])
    out = m.arena_markers(1.0, cylinders, 0.0125, m.time_from_ns(0))
    assert [mk.action for mk in out.markers] == [Marker.DELETEALL] + [Marker.ADD] * 4
    walls = out.markers[1]
    assert walls.type == Marker.LINE_STRIP and walls.ns == "walls"
    assert [(p.x, p.y) for p in walls.points] == [(0, 0), (1, 0), (1, 1), (0, 1), (0, 0)]
    for i, mk in enumerate(out.markers[2:]):
        assert mk.type == Marker.CYLINDER and (mk.ns, mk.id) == ("cylinders", i)
        assert (mk.pose.position.x, mk.pose.position.y) == tuple(cylinders[i])
        assert mk.scale.x == mk.scale.y == pytest.approx(0.025)
    assert all(mk.header.frame_id == "odom" for mk in out.markers)


# --- the graph in one process -------------------------------------------------------------------


@pytest.fixture(scope="module")
def context():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def graph(context):
    g = Graph(context, "test_nodes")
    yield g
    g.close()


def reference_episode(trials, index: int, command: Callable[[np.ndarray], tuple[float, float]],
                      config: ExplorationConfig = WORLD) -> tuple[np.ndarray, np.ndarray, float]:
    """The engine driven exactly as the graph drives it: IR rounded to float32 (LaserScan
    intensities), wheels -> Twist -> wheels.  (poses (N + 1, 3), twists sent (N, 2), fitness)."""
    engine = PymunkExplorationEngine(config)
    obs = engine.reset(trials, index)
    poses, twists = [engine.pose], []
    for _ in range(config.trial_steps):
        v_l, v_r = command(obs.astype(np.float32).astype(np.float64))
        v, w = m.wheels_to_twist(v_l, v_r, config.axle)
        twists.append((v, w))
        obs, _, _, _, info = engine.step(m.twist_to_wheels(v, w, config.axle, config.max_wheel_speed))
        poses.append(info["pose"])
    return np.array(poses), np.array(twists), float(engine.fitness)


def demonstrator_command(ir: np.ndarray) -> tuple[float, float]:
    return demonstrator_speeds(ir, np.array(WORLD.demonstrator_left_sensors),
                               np.array(WORLD.demonstrator_right_sensors),
                               WORLD.demonstrator_active_threshold, WORLD.max_wheel_speed)


def test_lockstep_demonstration_matches_the_engine(graph):
    """sim (lockstep) + demonstrator (drive): the engine's own run_episode fitness, and the poses
    of the engine driven through the same conversions, bit for bit."""
    seed, index = 5, 3
    sim = graph.add(SimNode, trial_seed=seed, trial_index=index, autostart=False, resend_period=0.0)
    graph.add(DemonstratorNode, drive=True)
    odom = graph.record(Odometry, m.TOPIC_ODOM)
    teaching = graph.record(TwistStamped, m.TOPIC_TEACHING)
    graph.connected(sim)
    state, result, _ = graph.episode()
    trials = make_trials(WORLD, seed, 1, index)
    engine = PymunkExplorationEngine(WORLD)
    expected = engine.run_episode(None, make_trials(WORLD, seed, index + 1), index)
    assert result == {"task": "exploration", "trial_seed": seed, "trial": index, "fitness": expected.fitness,
                      "steps": 1500, "reason": "truncated", "start_stamp": {"sec": 0, "nanosec": 0}}
    assert state["pose"] == expected.poses[0].tolist()
    assert state["cylinders"] == trials.cylinders[0].tolist()
    # N + 1 poses; N observations answered (states 0 .. N-1: no ir for the final state).
    assert graph.spin_until(lambda: len(odom) == 1501 and len(teaching) == 1500)
    poses = np.array([[o.pose.pose.position.x, o.pose.pose.position.y] for o in odom])
    ref_poses, ref_twists, ref_fitness = reference_episode(trials, 0, demonstrator_command)
    assert ref_fitness == expected.fitness
    assert np.array_equal(poses, ref_poses[:, :2])
    assert np.allclose(poses, expected.poses[:, :2], atol=1e-6)
    # Stamps: step k at k * 50 ms; the step is recovered from the stamp; teaching inputs share them.
    start = m.time_from_ns(0)
    assert [m.step_from_stamp(o.header.stamp, start, WORLD.dt) for o in odom] == list(range(1501))
    assert [m.ns_from_time(t.header.stamp) for t in teaching] == [m.ns_from_time(o.header.stamp) for o in odom[:-1]]
    # The teaching inputs are the demonstrator's actions at those states, bit for bit.
    assert np.array_equal([[t.twist.linear.x, t.twist.angular.z] for t in teaching], ref_twists)
    assert all(t.header.frame_id == "base_link" for t in teaching[:5])


def random_controller(path: Path, seed: int = 0) -> np.ndarray:
    params = np.random.default_rng(seed).uniform(-1.0, 1.0, SHAPE.n_params)
    params[-2:] += 1.0  # forward-biased outputs, so it roams and bumps into things
    save_controller(path, Controller(params, SHAPE, "exploration", "e", seed, 0.0, RunConfig().resolved()))
    return params


def test_lockstep_policy_matches_the_engine_and_clock_is_monotonic(graph, tmp_path):
    """sim + policy driving + demonstrator teaching, two episodes in a row: the engine's fitness
    per episode, one teaching input per observation, and a sim clock that never goes back."""
    params = random_controller(tmp_path / "net.npz")
    seed, steps = 7, 400
    world = dataclasses.replace(WORLD, trial_steps=steps)
    sim = graph.add(SimNode, trial_seed=seed, trial_index=0, trial_steps=steps, autostart=False, resend_period=0.0)
    graph.add(PolicyNode, controller=str(tmp_path / "net.npz"))
    graph.add(DemonstratorNode, drive=False)
    ir = graph.record(LaserScan, m.TOPIC_IR)
    teaching = graph.record(TwistStamped, m.TOPIC_TEACHING)
    graph.connected(sim, drivers=2)
    engine = PymunkExplorationEngine(world)
    network = NetworkPolicy(SHAPE, params)
    starts = []
    for index in (0, 1):
        assert sim.set_parameters([Parameter("trial_index", value=index)])[0].successful
        state, result, _ = graph.episode()
        expected = engine.evaluate(params, SHAPE, make_trials(world, seed, index + 1))[index]
        assert (result["fitness"], result["steps"], result["trial"]) == (expected, steps, index)
        _, _, ref_fitness = reference_episode(make_trials(world, seed, 1, index), 0,
                                           lambda x: tuple(network.wheel_speeds(x, world.max_wheel_speed)), world)
        assert ref_fitness == expected
        starts.append(state["start_stamp"]["sec"] * 10**9 + state["start_stamp"]["nanosec"])
    assert graph.spin_until(lambda: len(teaching) == len(ir) == 2 * steps)
    stamps = [m.ns_from_time(s.header.stamp) for s in ir]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "the sim clock went back or stood still"
    # The second episode starts one period after the first one's last step.
    assert starts == [0, steps * 50_000_000 + 50_000_000]
    assert [m.ns_from_time(t.header.stamp) for t in teaching] == stamps
    left, right = np.array(WORLD.demonstrator_left_sensors), np.array(WORLD.demonstrator_right_sensors)
    for scan, teach in zip(ir[:50], teaching[:50]):
        x = np.asarray(scan.intensities, dtype=np.float64)
        v, w = m.wheels_to_twist(*demonstrator_speeds(x, left, right, WORLD.demonstrator_active_threshold,
                                                      WORLD.max_wheel_speed), WORLD.axle)
        assert (teach.twist.linear.x, teach.twist.angular.z) == (v, w)


def test_services_and_parameters(graph):
    sim = graph.add(SimNode, autostart=False)
    assert not graph.call(m.SERVICE_STATUS).success  # no episode yet
    assert not graph.call(m.SERVICE_END).success
    assert sim.set_parameters([Parameter("trial_index", value=1)])[0].successful
    assert graph.call(m.SERVICE_RESET).success
    # Invalid values are refused at set time, with the reason; the settings stay as they were.
    for name, value, needle in [("task", "bogus", "unknown task"), ("mode", "fast", "unknown mode"),
                                ("trial_index", -1, "trial_index"), ("trial_seed", -3, "trial_seed"),
                                ("resend_period", -1.0, "resend_period")]:
        outcome = sim.set_parameters([Parameter(name, value=value)])[0]
        assert not outcome.successful and needle in outcome.reason, (name, outcome.reason)
    assert not sim.set_parameters([Parameter("trial_index", value="two")])[0].successful
    assert not sim.set_parameters([Parameter("use_sim_time", value=True)])[0].successful
    assert sim.get_parameter("mode").value == "lockstep"
    assert sim.set_parameters([Parameter("trial_index", value=4), Parameter("trial_steps", value=30)])[0].successful
    response = graph.call(m.SERVICE_RESET)
    assert response.success, response.message
    state = json.loads(response.message)
    trials = make_trials(WORLD, 0, 1, 4)
    assert (state["task"], state["trial"], state["trial_seed"], state["trial_steps"]) == ("exploration", 4, 0, 30)
    assert state["pose"] == trials.start[0].tolist() and len(state["observation"]) == 6
    status = json.loads(graph.call(m.SERVICE_STATUS).message)
    assert (status["reason"], status["steps"], status["trial"]) == ("running", 0, 4)
    before = len(graph.results)
    ended = graph.call(m.SERVICE_END)
    assert ended.success and json.loads(ended.message)["reason"] == "ended"
    assert graph.spin_until(lambda: len(graph.results) > before)
    assert graph.results[-1] == json.loads(ended.message)
    assert json.loads(graph.call(m.SERVICE_STATUS).message) == json.loads(ended.message)


def test_bad_messages_are_dropped_and_nodes_keep_running(graph, capfd):
    sim = graph.add(SimNode, trial_steps=50, autostart=False, resend_period=0.0)
    demo = graph.add(DemonstratorNode, drive=False)
    teaching = graph.record(TwistStamped, m.TOPIC_TEACHING)
    scan_pub = graph.probe.create_publisher(LaserScan, m.TOPIC_IR, qos.STREAM)
    cmd_pub = graph.probe.create_publisher(Twist, m.TOPIC_CMD_VEL, qos.STREAM)
    assert graph.spin_until(lambda: demo.count_publishers(m.TOPIC_IR) >= 2
                            and sim.count_publishers(m.TOPIC_CMD_VEL) >= 1)
    assert graph.call(m.SERVICE_RESET).success
    assert graph.spin_until(lambda: len(teaching) == 1)  # the step-0 observation
    layout = ir_ring_scan_layout(WORLD)
    for k, bad in enumerate([[0.1] * 5, [math.nan] * 6, [0.2] * 7, [2.0] * 6]):
        scan_pub.publish(m.ir_scan(np.array(bad), dataclasses.replace(layout, n=len(bad)), m.time_from_ns(10**9 + k)))
    bad_twist = m.twist_msg(math.nan, 0.0)
    for _ in range(3):
        cmd_pub.publish(bad_twist)
    scan_pub.publish(m.ir_scan(np.full(6, 0.5), layout, m.time_from_ns(2 * 10**9)))  # a good one
    assert graph.spin_until(lambda: len(teaching) == 2)
    assert m.ns_from_time(teaching[-1].header.stamp) == 2 * 10**9
    captured: list[str] = []

    def warned(kind: str) -> bool:
        captured.append(capfd.readouterr().err)
        return f"dropped {kind}" in "".join(captured)

    # The NaN twists arrived (the sim said it dropped them), and the sim did not step on them.
    assert graph.spin_until(lambda: warned("cmd_vel"))
    assert json.loads(graph.call(m.SERVICE_STATUS).message)["steps"] == 0
    cmd_pub.publish(m.twist_msg(0.05, 0.0))  # the sim still steps on a good command
    assert graph.spin_until(lambda: json.loads(graph.call(m.SERVICE_STATUS).message)["steps"] == 1)
    err = "".join(captured) + capfd.readouterr().err
    # Throttled: one warning per kind for the burst, not one per message.
    assert err.count("dropped ir") == 1, err
    assert err.count("dropped cmd_vel") == 1, err


def test_policy_drops_bad_scans_and_answers_good_ones(graph, tmp_path, capfd):
    params = random_controller(tmp_path / "net.npz", seed=4)
    policy = graph.add(PolicyNode, controller=str(tmp_path / "net.npz"))
    commands = graph.record(Twist, m.TOPIC_CMD_VEL)
    scan_pub = graph.probe.create_publisher(LaserScan, m.TOPIC_IR, qos.STREAM)
    assert graph.spin_until(lambda: policy.count_publishers(m.TOPIC_IR) >= 1
                            and policy.count_subscribers(m.TOPIC_CMD_VEL) >= 1)
    layout = ir_ring_scan_layout(WORLD)
    for k, bad in enumerate([[0.3] * 4, [0.1, 0.2, math.nan, 0.0, 0.0, 0.0], [1.0] * 8]):
        scan_pub.publish(m.ir_scan(np.array(bad), dataclasses.replace(layout, n=len(bad)), m.time_from_ns(k)))
    good = np.array([0.0, 0.2, 0.9, 0.4, 0.0, 0.05])
    scan_pub.publish(m.ir_scan(good, layout, m.time_from_ns(10**9)))
    scan_pub.publish(m.ir_scan(good, layout, m.time_from_ns(10**9)))  # a resend: not answered again
    assert graph.spin_until(lambda: len(commands) == 1)
    v_l, v_r = NetworkPolicy(SHAPE, params).wheel_speeds(good.astype(np.float32).astype(np.float64),
                                                        WORLD.max_wheel_speed)
    assert (commands[0].linear.x, commands[0].angular.z) == m.wheels_to_twist(v_l, v_r, WORLD.axle)
    other = np.array([0.5, 0.0, 0.0, 0.0, 0.3, 0.7])
    scan_pub.publish(m.ir_scan(other, layout, m.time_from_ns(2 * 10**9)))
    assert graph.spin_until(lambda: len(commands) == 2)
    v_l, v_r = NetworkPolicy(SHAPE, params).wheel_speeds(other.astype(np.float32).astype(np.float64),
                                                        WORLD.max_wheel_speed)
    # The second command answers the new stamp, not the repeated one.
    assert (commands[1].linear.x, commands[1].angular.z) == m.wheels_to_twist(v_l, v_r, WORLD.axle)
    assert capfd.readouterr().err.count("dropped ir") == 1


def test_realtime_mode_steps_on_a_timer_and_markers_are_latched(graph):
    steps = 12
    # A timeout longer than the episode: the one command holds to the end.
    sim = graph.add(SimNode, mode="realtime", trial_steps=steps, trial_seed=2, autostart=False, cmd_vel_timeout=60.0)
    cmd_pub = graph.probe.create_publisher(Twist, m.TOPIC_CMD_VEL, qos.STREAM)
    odom = graph.record(Odometry, m.TOPIC_ODOM)
    assert graph.spin_until(lambda: sim.count_publishers(m.TOPIC_CMD_VEL) >= 1
                            and graph.probe.count_publishers(m.TOPIC_RESULT) >= 1)
    cmd_pub.publish(m.twist_msg(0.05, 0.0))  # before the reset: no episode, ignored
    before = len(graph.results)
    state = json.loads(graph.call(m.SERVICE_RESET).message)
    cmd_pub.publish(m.twist_msg(0.05, 0.0))  # held until the next command
    assert graph.spin_until(lambda: len(graph.results) > before)
    assert (graph.results[-1]["steps"], graph.results[-1]["reason"]) == (steps, "truncated")
    assert graph.spin_until(lambda: len(odom) == steps + 1)
    assert odom[0].twist.twist.linear.x == 0.0  # step 0: not moving yet
    assert odom[-1].twist.twist.linear.x == pytest.approx(0.05)
    # A subscriber that joins after the reset still gets the arena (transient-local).
    markers = graph.record(MarkerArray, m.TOPIC_MARKERS, qos.LATCHED)
    assert graph.spin_until(lambda: len(markers) == 1)
    cylinders = [[mk.pose.position.x, mk.pose.position.y] for mk in markers[0].markers if mk.ns == "cylinders"]
    assert cylinders == state["cylinders"]
    # So does a volatile one (RViz2's default), within MARKERS_CHECK s: the sim resends the arena.
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from led_ros.nodes.sim import MARKERS_CHECK

    volatile = graph.record(MarkerArray, m.TOPIC_MARKERS, QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
    assert graph.spin_until(lambda: len(volatile) == 1, timeout=MARKERS_CHECK + 5.0)
    assert volatile[0] == markers[0]  # the same arena, the same stamp
    graph.spin_until(lambda: False, timeout=2 * MARKERS_CHECK + 0.2)
    assert len(volatile) == 1  # once per new subscriber, not at every check
    # Switched to lockstep at run time, each command is one step.
    assert sim.set_parameters([Parameter("mode", value="lockstep")])[0].successful
    assert graph.call(m.SERVICE_RESET).success
    for k in range(1, 4):
        cmd_pub.publish(m.twist_msg(0.05, 0.0))
        assert graph.spin_until(lambda k=k: json.loads(graph.call(m.SERVICE_STATUS).message)["steps"] == k)


def test_realtime_wheels_stop_when_commands_stop(graph):
    """cmd_vel_timeout: one reverse command, then silence; the robot backs off, then stands still."""
    steps = 24  # 1.2 s at 20 Hz, against a 0.3 s timeout
    sim = graph.add(SimNode, mode="realtime", trial_steps=steps, trial_seed=2, autostart=False, cmd_vel_timeout=0.3)
    cmd_pub = graph.probe.create_publisher(Twist, m.TOPIC_CMD_VEL, qos.STREAM)
    odom = graph.record(Odometry, m.TOPIC_ODOM)
    assert graph.spin_until(lambda: sim.count_publishers(m.TOPIC_CMD_VEL) >= 1)
    before = len(graph.results)
    assert graph.call(m.SERVICE_RESET).success
    cmd_pub.publish(m.twist_msg(-0.05, 0.0))
    assert graph.spin_until(lambda: len(graph.results) > before, 10)
    assert graph.spin_until(lambda: len(odom) == steps + 1)
    speeds = [o.twist.twist.linear.x for o in odom]
    assert any(v == pytest.approx(-0.05) for v in speeds[:8])  # it obeyed the command ...
    assert speeds[-6:] == [0.0] * 6  # ... and stopped once no command came for 0.3 s
    bad = [Parameter("cmd_vel_timeout", value=0.0), Parameter("cmd_vel_timeout", value=math.inf)]
    assert not any(r.successful for r in (sim.set_parameters([b])[0] for b in bad))


def test_lockstep_resends_the_waiting_observation_to_a_late_controller(graph):
    graph.add(SimNode, trial_steps=20, resend_period=0.2)  # autostart: nobody listens yet
    assert graph.spin_until(lambda: graph.probe.count_publishers(m.TOPIC_RESULT) >= 1)
    graph.add(DemonstratorNode, drive=True)
    assert graph.spin_until(lambda: len(graph.results) == 1, timeout=10.0)
    assert (graph.results[0]["steps"], graph.results[0]["reason"]) == (20, "truncated")


def test_lockstep_resends_at_its_period(graph):
    """A waiting observation is republished every resend_period s of wall time, not a check period
    later (the check runs every RESEND_CHECK s)."""
    import time

    from led_ros.nodes.sim import RESEND_CHECK

    arrivals: list[float] = []
    stamps: set[int] = set()

    def arrived(msg: LaserScan) -> None:
        arrivals.append(time.monotonic())
        stamps.add(m.ns_from_time(msg.header.stamp))

    graph.probe.create_subscription(LaserScan, m.TOPIC_IR, arrived, qos.STREAM)
    graph.add(SimNode, trial_steps=20, resend_period=0.25)  # autostart; nobody answers: step 0 waits
    assert graph.spin_until(lambda: len(arrivals) >= 8, timeout=10.0)
    intervals = np.diff(arrivals[1:])  # the first may come before the probe matched
    assert np.median(intervals) == pytest.approx(0.25 + RESEND_CHECK / 2, abs=RESEND_CHECK), intervals
    # A resend is the same measurement: it keeps the stamp of the step it was taken at (step 0: 0 s).
    assert stamps == {0}


def test_lockstep_sim_says_at_start_that_it_waits_for_commands(graph, capfd):
    """One line at start-up: a lockstep sim waits for cmd_vel (or reset), and -p mode:=realtime runs a
    20 Hz clock."""
    graph.add(SimNode, trial_steps=20, autostart=False)
    graph.spin_until(lambda: False, timeout=0.2)
    lines = [line for line in capfd.readouterr().err.splitlines() if "lockstep mode" in line]
    assert len(lines) == 1, lines
    for needle in ("waits for commands", "cmd_vel", "reset service", "-p mode:=realtime"):
        assert needle in lines[0], lines[0]


def test_policy_refuses_a_bad_controller(context, tmp_path):
    from led_ros.errors import UsageError

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    for value, needle in [("", "required"), (str(tmp_path / "missing.npz"), "does not exist"),
                          (str(bad), "is not an .npz file")]:
        with pytest.raises(UsageError, match=needle):
            PolicyNode(context=context, namespace="/bad_policy",
                       parameter_overrides=[Parameter("controller", value=value)])


def test_every_node_spins_the_executor_led_ros_executor_names(context, monkeypatch):
    from rclpy.executors import SingleThreadedExecutor

    from led_ros.errors import UsageError
    from led_ros.nodes._ros import make_executor

    monkeypatch.delenv("LED_ROS_EXECUTOR", raising=False)
    assert type(make_executor(context=context)).__name__ == "EventsExecutor"
    monkeypatch.setenv("LED_ROS_EXECUTOR", "single-threaded")
    assert type(make_executor(context=context)) is SingleThreadedExecutor
    monkeypatch.setenv("LED_ROS_EXECUTOR", "multi")
    with pytest.raises(UsageError, match="LED_ROS_EXECUTOR='multi' is not an executor; valid: events, single-threaded"):
        make_executor(context=context)
