"""Node processes and the test's probe node, for the tests that run the graph across processes.

Executables are found as ``ros2 run`` finds them: the ament index over ``AMENT_PREFIX_PATH``
(this interpreter's prefix first: the venv that pip installed led_ros into, as scripts/env.sh
does; then the caller's, a sourced colcon workspace), then ``<prefix>/lib/led_ros/<exe>``.  So
the same tests run under the README's test command and under ``colcon test``.

Each process runs on the loopback interface in the caller's ``ROS_DOMAIN_ID`` (``domains.domain_id``),
which no other suite on this machine holds at the same time.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import Trigger

from deadlines import deadline

AMENT_PREFIX_PATH = os.pathsep.join(dict.fromkeys(
    [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]))


def _package_prefix() -> Path:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    saved = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = AMENT_PREFIX_PATH
    try:
        return Path(get_package_prefix("led_ros"))
    except PackageNotFoundError:
        return Path(sys.prefix)  # test_executables_resolve_under_the_prefix reports it
    finally:
        if saved is None:
            del os.environ["AMENT_PREFIX_PATH"]
        else:
            os.environ["AMENT_PREFIX_PATH"] = saved


PREFIX = _package_prefix()
LIB = PREFIX / "lib" / "led_ros"

# led_ros installed into this interpreter's own prefix (pip, as scripts/env.sh does), as opposed to
# a sourced colcon workspace (install/led_ros).  scripts/*.sh are that layout's commands: env.sh
# (re)installs led_ros into LED_ROS_VENV, which the tests set to this interpreter's prefix, so under
# colcon test they would pip-install led_ros into the environment colcon runs in.
PIP_LAYOUT = (Path(sys.prefix) / "share" / "ament_index" / "resource_index" / "packages" / "led_ros").is_file()
SCRIPTS_NEED_PIP_LAYOUT = ("scripts/*.sh run the pip layout (env.sh installs led_ros into LED_ROS_VENV, "
                           "this interpreter's prefix); led_ros here is a colcon workspace's")


def executable(name: str) -> Path:
    """``<prefix>/lib/led_ros/<name>``, what ``ros2 run led_ros <name>`` runs."""
    return LIB / name


def node_env(domain: int, **extra: str) -> dict[str, str]:
    """The environment of a node process: loopback discovery in ``domain``, unbuffered output."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               AMENT_PREFIX_PATH=AMENT_PREFIX_PATH, PYTHONUNBUFFERED="1", **extra)
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def spin_until(executor: Any, done: Callable[[], bool], timeout: float, period: float) -> bool:
    """Spin ``executor`` until ``done()`` (True) or ``deadline(timeout)`` s have passed (False)."""
    end = time.monotonic() + deadline(timeout)
    while not done():
        if time.monotonic() > end:
            return False
        executor.spin_once(timeout_sec=period)
    return True


class NodeProcess:
    """One executable of the package (``argv[0]``, as ``ros2 run`` names it), its output in files."""

    def __init__(self, name: str, argv: list[str], logs: Path, domain: int, cwd: Path | None = None) -> None:
        self.name = name
        self.out, self.err = logs / f"{name}.out", logs / f"{name}.err"
        with open(self.out, "wb") as out, open(self.err, "wb") as err:
            self.popen = subprocess.Popen([str(executable(argv[0])), *argv[1:]], env=node_env(domain),
                                          stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=cwd)

    def stderr(self) -> str:
        return self.err.read_text(errors="replace")

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout=deadline(timeout))

    def stop(self) -> None:
        stop(self.popen)


def start(name: str, argv: list[str], logs: Path, domain: int, cwd: Path | None = None) -> subprocess.Popen:
    """``NodeProcess(...)``'s process, for a test that signals and polls it itself."""
    return NodeProcess(name, argv, logs, domain, cwd).popen


def stop(popen: subprocess.Popen) -> None:
    """Kill a process still running (a test's clean-up; the tests that check stopping signal it)."""
    if popen.poll() is None:
        popen.kill()
        popen.wait(timeout=deadline(10))


class Probe:
    """The test's own node, on its own rclpy Context and executor."""

    def __init__(self, domain: int, name: str = "probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        # One client per service, kept: a new client per call (a test polling /episode_status) is a
        # DDS endpoint made, discovered and removed each time, churn that later graphs then wait on.
        self.clients: dict[str, Any] = {}
        self.subscriptions: list = []

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        return spin_until(self.executor, done, timeout, period=0.02)

    def record(self, msg_type: type, topic: str, profile: Any = None) -> list:
        """Every message received on ``topic`` from now on (default QoS: the graph's streams)."""
        from led_ros.nodes import qos

        out: list = []
        self.subscriptions.append(self.node.create_subscription(msg_type, topic, out.append,
                                                                profile if profile is not None else qos.STREAM))
        return out

    def forget(self) -> None:
        """Drop every recording subscription (a recording probe slows the loop it listens to)."""
        for sub in self.subscriptions:
            self.node.destroy_subscription(sub)
        self.subscriptions = []

    def call(self, srv_type: type, name: str, request: Any = None, timeout: float = 10.0) -> Any:
        client = self.clients.get(name)
        if client is None:
            client = self.clients[name] = self.node.create_client(srv_type, name)
        assert self.spin_until(client.service_is_ready, timeout), f"no service {name}"
        future = client.call_async(request if request is not None else srv_type.Request())
        assert self.spin_until(future.done, timeout), f"{name} did not answer"
        return future.result()

    def trigger(self, name: str, timeout: float = 10.0) -> Trigger.Response:
        return self.call(Trigger, name, timeout=timeout)

    def set_parameter(self, node: str, name: str, value: Any) -> bool:
        """Set one parameter through ``node``'s set_parameters service; whether it was accepted."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self.call(SetParameters, f"{node}/set_parameters", request).results[0].successful

    def get_parameters(self, node: str, names: list[str]) -> dict:
        """The values of ``names`` through ``node``'s get_parameters service (what ros2 param get asks)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        values = self.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names)).values
        return dict(zip(names, (parameter_value_to_python(v) for v in values)))

    def subscribers_by(self, topic: str, node_name: str) -> int:
        return sum(1 for i in self.node.get_subscriptions_info_by_topic(topic) if i.node_name == node_name)

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)
