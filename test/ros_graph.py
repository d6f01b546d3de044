"""A node graph in one process for tests: nodes in one namespace on one executor, and a probe.

Shared by the in-process node tests of both tasks.  Import it after the tests have set the
loopback discovery default (rcl reads it in rclpy.init).
"""

from __future__ import annotations

import itertools
import json
import os
import time
from collections.abc import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

import graph_processes
from led_ros import messages as m
from led_ros.nodes import qos
from led_ros.nodes._ros import make_executor
from led_ros.nodes.sim import SimNode

_namespaces = itertools.count()


class Graph:
    """Nodes in one namespace on one executor, and a probe node that records what they publish."""

    def __init__(self, context: Context, prefix: str) -> None:
        self.context = context
        self.namespace = f"/{prefix}_{os.getpid()}_{next(_namespaces)}"
        self.executor = make_executor(context=context)
        self.nodes: list = []
        self.probe = rclpy.create_node("probe", namespace=self.namespace, context=context,
                                       start_parameter_services=False)
        self.executor.add_node(self.probe)
        self.results: list[dict] = []
        self.probe.create_subscription(DiagnosticArray, m.TOPIC_RESULT,
                                       lambda msg: self.results.append(m.result_from_msg(msg)), qos.STREAM)
        self.clients = {name: self.probe.create_client(Trigger, name)
                        for name in (m.SERVICE_RESET, m.SERVICE_END, m.SERVICE_STATUS)}

    def add(self, cls, **parameters):
        node = cls(namespace=self.namespace, context=self.context,
                   parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()])
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def record(self, msg_type, topic: str, profile=qos.STREAM) -> list:
        out: list = []
        self.probe.create_subscription(msg_type, topic, out.append, profile)
        return out

    def spin_until(self, done: Callable[[], bool], timeout: float = 10.0) -> bool:
        return graph_processes.spin_until(self.executor, done, timeout, period=0.05)

    def call(self, service: str, timeout: float = 10.0) -> Trigger.Response:
        client = self.clients[service]
        assert self.spin_until(client.service_is_ready, timeout), f"service {service} never appeared"
        future = client.call_async(Trigger.Request())
        assert self.spin_until(future.done, timeout), f"service {service} did not answer"
        return future.result()

    def connected(self, sim: SimNode, drivers: int = 1, topics: tuple[str, ...] = (m.TOPIC_IR,)) -> None:
        """Wait until the sim sees its controllers on ``topics`` and the probe sees its result topic."""
        assert self.spin_until(lambda: all(sim.count_subscribers(t) >= drivers for t in topics)
                               and sim.count_publishers(m.TOPIC_CMD_VEL) >= 1
                               and self.probe.count_publishers(m.TOPIC_RESULT) >= 1)

    def episode(self, timeout: float = 60.0) -> tuple[dict, dict, float]:
        """Reset, run the episode to its end; (reset state, result, wall seconds)."""
        before = len(self.results)
        start = time.perf_counter()
        response = self.call(m.SERVICE_RESET)
        assert response.success, response.message
        assert self.spin_until(lambda: len(self.results) > before, timeout), "the episode never ended"
        return json.loads(response.message), self.results[-1], time.perf_counter() - start

    def close(self) -> None:
        for node in self.nodes + [self.probe]:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
