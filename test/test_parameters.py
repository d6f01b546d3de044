"""Every node's parameters as `ros2 param dump` and `ros2 param describe` see them.

`ros2 param dump NODE` calls the node's ``list_parameters`` service, then ``get_parameters`` with
every name listed; a parameter declared without a value makes rclpy answer that request with an
empty list, and the dump prints ``ros__parameters: {}``.  So each node is built here in one process
and asked over its own services, as the CLI does: every parameter of the node's table is listed,
has a typed value (its default), and is described with the read-only flag and range the table
states.  An override the node does not declare is refused in one line.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
from rclpy.parameter import Parameter, parameter_value_to_python

from domains import domain_id
from led_ros.config import MAX_COUNT, MAX_SEED, RunConfig
from led_ros.core.controller import Controller, save_controller
from led_ros.core.network import NetworkShape
from led_ros.errors import UsageError
from led_ros.nodes import demonstrator, learner, policy, record, replay, sim
from led_ros.nodes._ros import make_executor

SAMPLE = Path(__file__).resolve().parents[1] / "bags" / "sample_exploration_demonstrator"


@pytest.fixture(scope="module")
def context():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id("parameters"))
    yield context
    rclpy.shutdown(context=context)


def controller_file(tmp_path: Path) -> str:
    shape = NetworkShape(6, 6, 2)
    path = tmp_path / "net.npz"
    params = np.random.default_rng(0).standard_normal(shape.n_params)
    save_controller(path, Controller(params, shape, "exploration", "e", 1, 0.0, RunConfig().resolved()))
    return str(path)


def ask(context: Any, node: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """({name: value}, {name: descriptor}) of ``node``, through its parameter services, as the CLI asks."""
    probe = rclpy.create_node("param_probe", namespace=node.get_namespace(), context=context,
                              start_parameter_services=False)
    executor = make_executor(context=context)
    executor.add_node(node)
    executor.add_node(probe)

    def call(kind: type, service: str, request: Any) -> Any:
        client = probe.create_client(kind, f"{node.get_fully_qualified_name()}/{service}")
        assert client.wait_for_service(timeout_sec=10.0), service
        future = client.call_async(request)
        while not future.done():
            executor.spin_once(timeout_sec=0.05)
        return future.result()

    try:
        names = list(call(ListParameters, "list_parameters", ListParameters.Request()).result.names)
        values = call(GetParameters, "get_parameters", GetParameters.Request(names=names)).values
        assert len(values) == len(names), "get_parameters answered nothing: some parameter is unset"
        assert all(v.type != ParameterType.PARAMETER_NOT_SET for v in values)
        descriptors = call(DescribeParameters, "describe_parameters", DescribeParameters.Request(names=names))
        return ({n: parameter_value_to_python(v) for n, v in zip(names, values)},
                {d.name: d for d in descriptors.descriptors})
    finally:
        executor.remove_node(node)
        probe.destroy_node()
        executor.shutdown()


def range_of(descriptor: Any) -> tuple[float, float] | None:
    bounds = list(descriptor.integer_range) + list(descriptor.floating_point_range)
    return (bounds[0].from_value, bounds[0].to_value) if bounds else None


def check_table(values: dict, descriptors: dict, table: dict[str, Any], read_only: set[str],
                ranges: dict[str, tuple[float, float]]) -> None:
    for name, default in table.items():
        assert name in values, f"{name} is not listed"
        assert values[name] == default, (name, values[name], default)
        assert descriptors[name].read_only == (name in read_only), name
        assert descriptors[name].description, name
        assert range_of(descriptors[name]) == ranges.get(name), name
    assert "use_sim_time" in values and descriptors["use_sim_time"].description  # rclpy's own, described too


def test_sim_dumps_every_parameter_with_its_ranges(context):
    node = sim.SimNode(context=context, namespace="/params_sim",
                       parameter_overrides=[Parameter("autostart", value=False)])
    try:
        values, descriptors = ask(context, node)
        table = {name: default for name, (default, _) in sim.PARAMETERS.items()} | {"autostart": False}
        check_table(values, descriptors, table, set(), {
            "trial_seed": (0, MAX_SEED), "trial_index": (0, MAX_COUNT), "trial_steps": (0, MAX_COUNT),
            "resend_period": (0.0, math.inf)})
        # rclpy enforces the ranges on a set, naming the parameter.
        outcome = node.set_parameters([Parameter("trial_seed", value=-1)])[0]
        assert not outcome.successful and "trial_seed" in outcome.reason
    finally:
        node.destroy_node()


def test_demonstrator_and_policy_dump_every_parameter(context, tmp_path):
    node = demonstrator.DemonstratorNode(context=context, namespace="/params_demo")
    try:
        values, descriptors = ask(context, node)
        check_table(values, descriptors, {n: d for n, (d, _) in demonstrator.PARAMETERS.items()}, set(), {})
        assert values["use_sim_time"] is True  # the demonstrator's own default
    finally:
        node.destroy_node()
    path = controller_file(tmp_path)
    node = policy.PolicyNode(context=context, namespace="/params_policy",
                             parameter_overrides=[Parameter("controller", value=path)])
    try:
        values, descriptors = ask(context, node)
        check_table(values, descriptors, {"controller": path}, set(), {})
    finally:
        node.destroy_node()


def test_learner_dumps_every_parameter_read_only(context, tmp_path):
    node = learner.LearnerNode(context=context, namespace="/params_learner", parameter_overrides=[
        Parameter("out", value=str(tmp_path / "run")), Parameter("use_external_sim", value=True)])
    try:
        values, descriptors = ask(context, node)
        table = {n: d for n, (d, _) in learner.PARAMETERS.items()} | {"out": str(tmp_path / "run"),
                                                                      "use_external_sim": True}
        check_table(values, descriptors, table, set(learner.PARAMETERS), {
            "seed": (-1, MAX_SEED), "iterations": (-1, MAX_COUNT), "threads": (-1, 1024),
            "show_every": (0, MAX_COUNT), "interrupt_status": (0, 255)})
    finally:
        node.destroy_node()


def test_replay_dumps_its_state_and_the_bag_read_only(context):
    from led_ros.bags.reader import open_bag

    bag = open_bag(SAMPLE)
    topics = sorted(bag.topics)
    node = rclpy.create_node("replay", namespace="/params_replay", context=context,
                             parameter_overrides=[Parameter("rate", value=2.5)])
    try:
        player = replay.Player(node, bag, topics, 1.0, False, True, False, 0.0)
        player.declare_parameters(str(bag.path), topics)
        assert player.rate == 2.5  # the override wins over the flag
        values, descriptors = ask(context, node)
        check_table(values, descriptors, {"bag": str(bag.path), "topics": topics, "rate": 2.5, "loop": False,
                                          "paused": True, "exit_when_done": True}, {"bag", "topics"},
                    {"rate": (replay.MIN_RATE, replay.MAX_RATE)})
    finally:
        node.destroy_node()


def test_record_dumps_its_options_read_only(context, tmp_path):
    """`ros2 param list /record` answers (the node has parameter services): its options, read-only,
    with the values of its arguments; a -p for one of them is refused in one line."""
    options = record._parser().parse_args([str(tmp_path / "rec"), "--topics", "ir", "odom", "--episodes", "2"])
    node = rclpy.create_node("record", namespace="/params_record", context=context)
    try:
        record.declare_options(node, options)
        values, descriptors = ask(context, node)
        check_table(values, descriptors, {
            "output": str(tmp_path / "rec"), "topics": ["ir", "odom"], "all": False, "force": False, "time": "sim",
            "duration": 0.0, "messages": 0, "episodes": 2, "chunk_size": 256 * 1024, "compression": "zstd",
            "flush_period": 2.0}, set(record.PARAMETERS), {})
        assert set(values) == set(record.PARAMETERS) | {"use_sim_time", "start_type_description_service"}
    finally:
        node.destroy_node()
    node = rclpy.create_node("record", namespace="/params_record", context=context,
                             parameter_overrides=[Parameter("duration", value=5.0)])
    try:
        with pytest.raises(UsageError, match=r"record takes its options as arguments \(--duration") as caught:
            record.declare_options(node, options)
        assert "\n" not in str(caught.value)
    finally:
        node.destroy_node()


@pytest.mark.parametrize("make", [
    lambda c, _: sim.SimNode(context=c, namespace="/typo", parameter_overrides=[Parameter("trial_sead", value=3)]),
    lambda c, _: demonstrator.DemonstratorNode(context=c, namespace="/typo",
                                               parameter_overrides=[Parameter("drives", value=True)]),
    lambda c, tmp: policy.PolicyNode(context=c, namespace="/typo", parameter_overrides=[
        Parameter("controller", value=controller_file(tmp)), Parameter("controler", value="x")]),
], ids=["sim", "demonstrator", "policy"])
def test_an_undeclared_override_is_refused_in_one_line(context, tmp_path, make):
    refusal = r"unknown parameter '(trial_sead|drives|controler)'; the \w+ node's"
    with pytest.raises(UsageError, match=refusal) as caught:
        make(context, tmp_path)
    assert "\n" not in str(caught.value)


def test_an_invalid_start_up_value_is_one_line(context):
    """As the learner does (issue 28): the sim does not run on with a task it cannot simulate."""
    refusal = r"invalid parameters: unknown task 'nope'; valid tasks: exploration"
    with pytest.raises(UsageError, match=refusal) as caught:
        sim.SimNode(context=context, namespace="/bad", parameter_overrides=[Parameter("task", value="nope")])
    assert "\n" not in str(caught.value)


def test_an_override_out_of_range_is_one_line(context):
    with pytest.raises(UsageError, match="trial_index out of range") as caught:
        sim.SimNode(context=context, namespace="/range", parameter_overrides=[Parameter("trial_index", value=-2)])
    assert "\n" not in str(caught.value)
