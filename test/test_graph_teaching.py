"""Learning over the node graph: both tasks through the learner, and teaching inputs from any teacher.

In this process: ``GraphEngine``'s demonstration learning (every pattern an (observation,
``teaching_input``) pair off the graph, the demonstrator node teaching) against the fast engine's
on the same trials.  As processes: the learner trains positioning with its visible episodes, and a
learner with ``backend:=graph`` learns from a scripted teacher node that is not the demonstrator.
Each graph runs on a ROS_DOMAIN_ID of its own (test/domains.py), on loopback.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import sys
import time

import numpy as np
import pytest
import yaml

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from deadlines import deadline
from domains import domain_id
from led_ros.config import load_run_config
from led_ros.core.controller import load_controller
from led_ros.core.network import NetworkShape, forward
from led_ros.core.patterns import Driver
from led_ros.nodes._ros import make_executor
from led_ros.nodes.demonstrator import DemonstratorNode
from led_ros.nodes.graph_episodes import EpisodeClient, GraphEngine, SimUnavailable
from led_ros.nodes.sim import SimNode
from led_ros.tasks import get_task
from led_ros.tasks.exploration.world import demonstrator_speeds
from test_learner import Process, final_visible_fitness, learner

STEPS = 60  # per trial: short episodes keep the graph tests fast


class InProcessGraph:
    """A sim, a demonstrator and a client node in one namespace, on one executor of this process."""

    def __init__(self, task: str, label: str, teacher: str = "teaching_input", demonstrator: bool = True,
                 timeout: float = 10.0) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id(label))
        overrides = {"context": self.context, "namespace": f"/teaching_{os.getpid()}"}
        self.sim = SimNode(**overrides, parameter_overrides=[Parameter("task", value=task),
                                                             Parameter("autostart", value=False)])
        self.sim.get_logger().set_level(rclpy.logging.LoggingSeverity.WARN)  # two lines per episode otherwise
        self.nodes = [self.sim]
        if demonstrator:
            self.nodes.append(DemonstratorNode(**overrides, parameter_overrides=[
                Parameter("task", value=task), Parameter("use_sim_time", value=False)]))
        self.node = rclpy.create_node("learner", **overrides)
        self.nodes.append(self.node)
        self.executor = make_executor(context=self.context)
        for n in self.nodes:
            self.executor.add_node(n)
        self.client = EpisodeClient(self.node, teacher=teacher, executor=self.executor, timeout=timeout)
        assert self.client.wait_for_sim()

    def close(self) -> None:
        for n in self.nodes:
            self.executor.remove_node(n)
            n.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def task_setup(task: str, hidden: int = 3):
    world = get_task(task).world()
    world = dataclasses.replace(world, trial_steps=STEPS)
    shape = NetworkShape(world.network_inputs, hidden, 2)
    spec = get_task(task)
    return world, shape, spec.fast_engine(world, shape), spec.make_trials(world, 5, 2)


@pytest.mark.parametrize("task", ["exploration", "positioning"])
@pytest.mark.parametrize("driver, online", [(Driver.NETWORK, True), (Driver.DEMONSTRATOR, True),
                                            (Driver.NETWORK, False)],
                         ids=["online", "offline", "online-batch"])
def test_graph_learning_equals_the_fast_engines(task, driver, online):
    """With the demonstrator node as teacher, learning over the graph gives the fast engine's result:
    the same patterns, in the same order, the network's action at each step coming from the network
    updated by every earlier pattern.  The graph carries the IR as float32, so the weights need not
    agree bit for bit (measured: within 5e-10)."""
    world, shape, fast, trials = task_setup(task)
    params = np.random.default_rng(3).normal(0.0, 1.0, shape.n_params)
    graph = InProcessGraph(task, f"teaching-parity-{task}")
    try:
        engine = GraphEngine(fast, graph.client, shape, world, task)
        learn = "train_online" if online else "batch_updates"
        started = time.perf_counter()
        got = getattr(engine, learn)(params, trials, 0.2, driver)
        seconds = time.perf_counter() - started
    finally:
        graph.close()
    want = getattr(fast, learn)(params, trials, 0.2, driver)
    assert engine.episodes == len(trials)
    assert not np.allclose(want.params, params if online else 0.0)  # something was learned
    np.testing.assert_allclose(got.params, want.params, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(got.steps, want.steps)
    np.testing.assert_allclose(got.fitness, want.fitness, rtol=0, atol=1e-6)
    assert got.mse == pytest.approx(want.mse, rel=1e-4)
    print(f"\n{task} {learn} driver {driver.name}: {int(got.steps.sum())} learning steps over the graph in "
          f"{seconds:.2f} s; max |graph - fast| weight {np.max(np.abs(got.params - want.params)):.2e}")


def test_a_missing_teacher_is_named_within_the_timeout():
    """No node publishes the teacher topic: the learning episode stops within the timeout, naming it."""
    world, shape, fast, trials = task_setup("exploration")
    graph = InProcessGraph("exploration", "teaching-missing", teacher="nobody_teaches", timeout=1.0)
    try:
        engine = GraphEngine(fast, graph.client, shape, world, "exploration")
        started = time.monotonic()
        with pytest.raises(SimUnavailable, match="no teacher publishes on /teaching_[0-9]+/nobody_teaches"):
            engine.train_online(np.zeros(shape.n_params), trials, 0.2, Driver.NETWORK)
        assert time.monotonic() - started < deadline(5.0)
    finally:
        graph.close()


# --- the learner as a process ------------------------------------------------------------------------

TINY_POSITIONING = {"task": "positioning", "iterations": 4, "xnes": {"initial_candidates": 8},
                    "selection": {"candidates": 2, "trials": 3},
                    "world": {"trial_steps": 200, "trials_per_evaluation": 3}}


def test_learner_trains_positioning_and_shows_its_episodes(tmp_path, processes):
    """`ros2 run led_ros learner --ros-args -p task:=positioning`: it trains, and each visible episode
    runs through the positioning sim (ir, camera/red and camera/blue in, cmd_vel out): the last one
    scores what the pymunk engine gives the chosen controller on trial 0 of the set (seed,)."""
    config = tmp_path / "positioning.yaml"
    config.write_text(yaml.safe_dump(TINY_POSITIONING))
    out = tmp_path / "run"
    proc = learner("task:=positioning", f"config:={config}", f"out:={out}", "show_every:=2", "exit_when_done:=true",
                   domain=domain_id("learner-positioning"), logs=tmp_path)
    processes.append(proc)
    assert proc.wait(120) == 0, proc.stderr()[-2000:]
    err = proc.stderr()
    assert "Traceback" not in err
    visible = [line for line in err.splitlines() if "visible episode" in line]
    assert len(visible) == 4 // 2 + 1, visible
    best = load_controller(out / "best.npz")
    assert best.task == "positioning"
    world = load_run_config(out / "config.yaml", {}).world
    engine = get_task("positioning").pymunk_engine_class()(world)
    trial = get_task("positioning").make_trials(world, 1, 1)
    assert final_visible_fitness(err) == pytest.approx(float(engine.evaluate(best.params, best.shape, trial)[0]),
                                                       abs=1e-6)


# A teacher that is not the demonstrator: it answers each ir observation with a fixed turn on the
# spot, left wheel back, right wheel forward at 0.04 m/s (exploration's top speed is 0.104 m/s).
SCRIPTED_TEACHER = """
import sys
import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan

V_LEFT, V_RIGHT, AXLE = -0.04, 0.04, 0.053
rclpy.init()
node = rclpy.create_node("scripted_teacher")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(TwistStamped, "scripted_teaching", qos)

def answer(scan):
    msg = TwistStamped()
    msg.header = scan.header
    msg.twist.linear.x = (V_LEFT + V_RIGHT) / 2
    msg.twist.angular.z = (V_RIGHT - V_LEFT) / AXLE
    pub.publish(msg)

node.create_subscription(LaserScan, "ir", answer, qos)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


def test_backend_graph_learns_from_a_scripted_teacher(tmp_path, processes):
    """A learner with backend:=graph and condition d-online learns from whoever publishes its teacher
    topic: here a scripted node that always turns on the spot.  The network's teaching error falls
    and its outputs move to that teacher's targets, far from the demonstrator's."""
    domain = domain_id("learner-scripted-teacher")
    world = get_task("exploration").world()
    assert world.axle == 0.053  # the scripted teacher's
    teacher = Process([sys.executable, "-c", SCRIPTED_TEACHER], domain, tmp_path, "teacher")
    processes.append(teacher)
    config = tmp_path / "d-online.yaml"
    config.write_text(yaml.safe_dump({"condition": "d-online", "iterations": 6, "selection": {"candidates": 1,
                                      "trials": 1}, "world": {"trial_steps": 100, "trials_per_evaluation": 2}}))
    out = tmp_path / "run"
    proc = learner(f"config:={config}", f"out:={out}", "backend:=graph", "teacher:=scripted_teaching",
                   "show_every:=0", "exit_when_done:=true", domain=domain, logs=tmp_path)
    processes.append(proc)
    assert proc.wait(120) == 0, proc.stderr()[-2000:]
    with open(out / "progress.csv") as f:
        mse = [float(row["demo_mse"]) for row in csv.DictReader(f)]
    assert len(mse) == 6 and mse[-1] < 0.2 * mse[0], mse
    # The network now answers as the scripted teacher does, not as the demonstrator would: on IR
    # readings near "nothing sensed", its targets are (v / v_max + 1) / 2 of each wheel, 0.31 and
    # 0.69, where the demonstrator's are those of full speed ahead.
    best = load_controller(out / "best.npz")
    inputs = np.random.default_rng(0).uniform(0.0, 0.1, (50, 6))
    outputs = forward(best.shape, best.params, inputs)
    scripted = np.array([(v / world.max_wheel_speed + 1) / 2 for v in (-0.04, 0.04)])
    demonstrated = np.array([[(v / world.max_wheel_speed + 1) / 2 for v in demonstrator_speeds(
        x, np.array(world.demonstrator_left_sensors), np.array(world.demonstrator_right_sensors),
        world.demonstrator_active_threshold, world.max_wheel_speed)] for x in inputs])
    error_to_scripted = float(np.mean((outputs - scripted) ** 2))
    error_to_demonstrator = float(np.mean((outputs - demonstrated) ** 2))
    assert error_to_scripted < 0.01 and error_to_scripted < 0.05 * error_to_demonstrator, \
        (error_to_scripted, error_to_demonstrator)
    print(f"\nteaching error {mse[0]:.4f} -> {mse[-1]:.4f}; squared error of the trained network to the scripted "
          f"teacher {error_to_scripted:.4f}, to the demonstrator {error_to_demonstrator:.4f}")
    assert "training done" in proc.stderr()
