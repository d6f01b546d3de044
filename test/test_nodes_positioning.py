"""The positioning task through the node graph, in one process: sim (task:=positioning) with the
exact-state demonstrator and with a policy, against the pymunk positioning engine.

As in test/test_nodes.py: one executor (``_ros.make_executor``), an rclpy Context of its own on a ROS_DOMAIN_ID
of its own (test/domains.py) with discovery kept on this machine, a namespace per test, bounded polls instead of sleeps.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # before rclpy.init (rcl reads it there)

import rclpy
from geometry_msgs.msg import TwistStamped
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
from led_ros.nodes import qos
from led_ros.nodes.demonstrator import DemonstratorNode
from led_ros.nodes.policy import PolicyNode
from led_ros.nodes.sim import SimNode
from led_ros.tasks import get_task
from led_ros.tasks.positioning import world as positioning
from led_ros.tasks.positioning.pymunk_engine import PymunkPositioningEngine
from led_ros.tasks.positioning.ros import TOPIC_CAMERA_BLUE, TOPIC_CAMERA_RED
from led_ros.tasks.positioning.world import PositioningConfig, make_trials
from ros_graph import Graph

DOMAIN_ID = domain_id("nodes-positioning")
WORLD = PositioningConfig()
SHAPE = NetworkShape(32, 6, 2)


@pytest.fixture(scope="module")
def context():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def graph(context):
    g = Graph(context, "test_positioning")
    yield g
    g.close()


def reference_episode(world: PositioningConfig, trials, command) -> tuple[np.ndarray, float, int, bool]:
    """The engine driven exactly as the graph drives it: wheels -> Twist -> wheels, and
    ``command(engine, observation rounded to float32)`` for the wheel speeds.
    (poses (n + 1, 3), fitness, steps, terminated)."""
    engine = PymunkPositioningEngine(world)
    obs = engine.reset(trials, 0)
    poses = [engine.pose]
    for _ in range(world.trial_steps):
        v, w = m.wheels_to_twist(*command(engine, obs.astype(np.float32).astype(np.float64)), world.axle)
        obs, _, terminated, truncated, info = engine.step(m.twist_to_wheels(v, w, world.axle, world.max_wheel_speed))
        poses.append(info["pose"])
        if terminated or truncated:
            break
    return np.array(poses), float(engine.fitness), engine.steps, bool(engine.terminated)


def graph_demonstrator(engine: PymunkPositioningEngine, _obs) -> tuple[float, float]:
    """The demonstrator as the node computes it: the pose after its Odometry round trip."""
    pose = m.pose_from_odometry(m.odometry(engine.pose, 0.0, 0.0, m.time_from_ns(0)))
    (rx, ry), (bx, by) = engine.cylinders
    return positioning.demonstrator_speeds(pose[0], pose[1], pose[2], rx, ry, bx, by, WORLD.demonstrator_rule)


def test_positioning_demonstration_matches_the_engine(graph):
    """sim (task:=positioning, lockstep) + demonstrator (drive): run_episode's fitness and steps,
    the camera scans in the recordings' layout, and the red/blue markers."""
    seed, index = 3, 1
    sim = graph.add(SimNode, task="positioning", trial_seed=seed, trial_index=index, autostart=False,
                    resend_period=0.0)
    graph.add(DemonstratorNode, task="positioning", drive=True)
    scans = {t: graph.record(LaserScan, t) for t in (m.TOPIC_IR, TOPIC_CAMERA_RED, TOPIC_CAMERA_BLUE)}
    odom = graph.record(Odometry, m.TOPIC_ODOM)
    teaching = graph.record(TwistStamped, m.TOPIC_TEACHING)
    markers = graph.record(MarkerArray, m.TOPIC_MARKERS, qos.LATCHED)
    graph.connected(sim, topics=(m.TOPIC_IR, m.TOPIC_ODOM))
    state, result, _ = graph.episode()

    expected = PymunkPositioningEngine(WORLD).run_episode(None, make_trials(WORLD, seed, index + 1), index)
    assert expected.terminated and expected.steps < WORLD.trial_steps
    n = expected.steps
    assert (result["task"], result["trial"], result["steps"], result["reason"]) == ("positioning", index, n,
                                                                                    "terminated")
    # The demonstrator reads the pose from odom (yaw through a quaternion): the fitness agrees with
    # the engine's own run to rounding, and bit for bit with the engine driven through the same
    # conversions.
    assert result["fitness"] == pytest.approx(expected.fitness, rel=1e-9, abs=1e-12)
    trials = make_trials(WORLD, seed, 1, index)
    ref_poses, ref_fitness, ref_steps, ref_terminated = reference_episode(WORLD, trials, graph_demonstrator)
    assert (result["fitness"], result["steps"], True) == (ref_fitness, ref_steps, ref_terminated)
    assert state["cylinders"] == trials.cylinders[0].tolist() and state["task"] == "positioning"

    # n observations (states 0 .. n-1) on each scan topic, n + 1 odom, n teaching inputs, same stamps.
    assert graph.spin_until(lambda: len(odom) == n + 1 and len(teaching) == n
                            and all(len(s) == n for s in scans.values()))
    poses = np.array([[o.pose.pose.position.x, o.pose.pose.position.y] for o in odom])
    assert np.array_equal(poses, ref_poses[:, :2])
    stamps = [m.ns_from_time(o.header.stamp) for o in odom[:-1]]
    assert stamps == [k * 50_000_000 for k in range(n)]
    assert [m.ns_from_time(t.header.stamp) for t in teaching] == stamps
    for topic, s in scans.items():
        assert [m.ns_from_time(x.header.stamp) for x in s] == stamps, topic

    # The layout of msg_docs/recording.md: 8 IR groups at g x 45 deg, 12 sectors at j x 30 deg.
    ir, red, blue = (scans[t][0] for t in (m.TOPIC_IR, TOPIC_CAMERA_RED, TOPIC_CAMERA_BLUE))
    assert len(ir.intensities) == 8 and len(ir.ranges) == 8
    # Ranges: the true distances of the recordings' layout at the start pose (test_rays.py: geometry).
    want = get_task("positioning").ros_layout(WORLD).ranges(np.array(state["observation"]), np.array(state["pose"]),
                                                           np.array(state["cylinders"]))
    for scan, beams in zip((ir, red, blue), want):
        np.testing.assert_array_equal(np.asarray(scan.ranges), beams.astype(np.float32))
    assert np.isfinite(np.asarray(red.ranges)).any() or np.isfinite(np.asarray(blue.ranges)).any()
    assert ir.angle_min == pytest.approx(0.0) and ir.angle_increment == pytest.approx(math.radians(45), abs=1e-6)
    assert ir.range_max == pytest.approx(WORLD.robot_radius + 0.10, abs=1e-6)
    for cam in (red, blue):
        assert len(cam.intensities) == 12 and cam.header.frame_id == "base_link"
        assert cam.angle_min == pytest.approx(0.0)
        assert cam.angle_increment == pytest.approx(math.radians(30), abs=1e-6)
        assert cam.angle_max == pytest.approx(math.radians(330), abs=1e-6)
        assert math.isinf(cam.range_max) and cam.scan_time == pytest.approx(0.05)
    obs0 = np.array(state["observation"])
    got0 = np.concatenate([np.asarray(x.intensities, dtype=np.float64) for x in (ir, red, blue)])
    assert np.array_equal(got0, obs0.astype(np.float32).astype(np.float64))
    assert np.array_equal(got0, expected.ir[0].astype(np.float32).astype(np.float64))
    assert got0[8:].sum() > 0  # the camera sees something at the start

    # Markers: DELETEALL, walls, red (id 0) and blue (id 1) with their own radii and colours.
    assert graph.spin_until(lambda: len(markers) >= 1)
    arena = markers[-1].markers
    assert [mk.action for mk in arena] == [Marker.DELETEALL] + [Marker.ADD] * 3
    red_mk, blue_mk = arena[2], arena[3]
    assert (red_mk.ns, red_mk.id, blue_mk.ns, blue_mk.id) == ("cylinders", 0, "cylinders", 1)
    assert (red_mk.pose.position.x, red_mk.pose.position.y) == tuple(trials.cylinders[0][0])
    assert (blue_mk.pose.position.x, blue_mk.pose.position.y) == tuple(trials.cylinders[0][1])
    assert red_mk.scale.x == pytest.approx(2 * WORLD.red_radius)
    assert blue_mk.scale.x == pytest.approx(2 * WORLD.blue_radius)
    assert red_mk.color.r > 0.5 > red_mk.color.b and blue_mk.color.b > 0.5 > blue_mk.color.r


def test_positioning_policy_matches_the_engine(graph, tmp_path):
    """sim + policy (a random 32-6-2 network, inputs = ir + camera/red + camera/blue of one stamp),
    two trials in a row: the fitness and steps of the engine driven through the same float32
    round trip, and the engine's own evaluation to rounding."""
    params = np.random.default_rng(4).uniform(-1.0, 1.0, SHAPE.n_params)
    params[-2:] += 0.8  # forward-biased, so it moves about
    path = tmp_path / "net.npz"
    save_controller(path, Controller(params, SHAPE, "positioning", "e", 0, 0.0,
                                     RunConfig(task="positioning").resolved()))
    seed, steps = 2, 150
    world = PositioningConfig(trial_steps=steps)
    sim = graph.add(SimNode, task="positioning", trial_seed=seed, trial_index=0, trial_steps=steps,
                    autostart=False, resend_period=0.0)
    graph.add(PolicyNode, controller=str(path))
    graph.connected(sim, topics=(m.TOPIC_IR, TOPIC_CAMERA_RED, TOPIC_CAMERA_BLUE))
    network = NetworkPolicy(SHAPE, params)
    engine = PymunkPositioningEngine(world)
    for index in (0, 1):
        assert sim.set_parameters([Parameter("trial_index", value=index)])[0].successful
        _, result, _ = graph.episode()
        _, ref_fitness, ref_steps, ref_terminated = reference_episode(
            world, make_trials(world, seed, 1, index),
            lambda _e, x: tuple(network.wheel_speeds(x, world.max_wheel_speed)))
        assert (result["fitness"], result["steps"]) == (ref_fitness, ref_steps)
        assert result["reason"] == ("terminated" if ref_terminated else "truncated")
        own = engine.evaluate_with_steps(params, SHAPE, make_trials(world, seed, index + 1))
        assert result["fitness"] == pytest.approx(own[0][index], rel=1e-6, abs=1e-9)


def test_the_task_can_be_changed_at_run_time_and_an_unknown_one_is_refused(graph):
    sim = graph.add(SimNode, autostart=False)
    refused = sim.set_parameters([Parameter("task", value="no-such-task")])[0]
    assert not refused.successful and "no-such-task" in refused.reason and "positioning" in refused.reason
    # Set at run time, the positioning task starts.
    assert sim.set_parameters([Parameter("task", value="positioning")])[0].successful
    response = graph.call(m.SERVICE_RESET)
    assert response.success, response.message
    state = json.loads(response.message)
    assert state["task"] == "positioning" and len(state["observation"]) == 32
    assert state["trial_steps"] == WORLD.trial_steps
