"""Shutdown that never fails: one signal to a group of hot nodes, and a teardown that stalls.

Rounds: a sim in lockstep with the demonstrator driving it (hot: thousands of steps/s) and a policy
node answering the same observations, all three in one process group, get one SIGINT (as a
terminal's Ctrl-C sends it to the group) or one SIGTERM each.  Every process must be gone within
3 s, with exit status 0 and no traceback.  The suite runs LED_ROS_SHUTDOWN_ROUNDS rounds of each
(default 3); the issue's check is 50 of each:

    LED_ROS_SHUTDOWN_ROUNDS=50 bash scripts/test.sh test/test_shutdown.py -s
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import graph_processes
from deadlines import deadline
from domains import domain_id

LIB = graph_processes.LIB  # what ros2 run runs, in either install layout
ROUNDS = int(os.environ.get("LED_ROS_SHUTDOWN_ROUNDS", "3"))
STOP_SECONDS = deadline(3.0)


def env(label: str) -> dict[str, str]:
    return {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id(label)),
            "PYTHONUNBUFFERED": "1"}


def hot_group(controller: Path, label: str) -> list[subprocess.Popen]:
    argvs = [[str(LIB / "sim"), "--ros-args", "-p", "trial_steps:=1000000"],
             [str(LIB / "demonstrator"), "--ros-args", "-p", "drive:=true"],
             [str(LIB / "policy"), "--ros-args", "-p", f"controller:={controller}", "-r", "cmd_vel:=unused"]]
    procs: list[subprocess.Popen] = []
    for argv in argvs:
        procs.append(subprocess.Popen(argv, env=env(label), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                      stdin=subprocess.DEVNULL, text=True,
                                      process_group=0 if not procs else procs[0].pid))
    return procs


def sim_is_hot(procs: list[subprocess.Popen], label: str, timeout: float = 30.0) -> bool:
    """The lockstep loop runs: /clock moves (the sim steps only when the demonstrator answers)."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id(label))
    node = rclpy.create_node("shutdown_probe", context=context, start_parameter_services=False)
    ticks: list[int] = []
    node.create_subscription(Clock, "/clock", lambda msg: ticks.append(msg.clock.sec * 10**9 + msg.clock.nanosec),
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        until = time.monotonic() + deadline(timeout)
        while time.monotonic() < until and all(p.poll() is None for p in procs):
            executor.spin_once(timeout_sec=0.05)
            if len(ticks) > 200 and ticks[-1] - ticks[0] > 5 * 10**9:  # > 100 steps of 50 ms
                return True
        return False
    finally:
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)


@pytest.fixture(scope="module")
def controller(tmp_path_factory) -> Path:
    import numpy as np

    from led_ros.config import load_run_config
    from led_ros.core.controller import Controller, save_controller
    from led_ros.core.network import NetworkShape

    config = load_run_config(None, {})
    shape = NetworkShape(6, config.hidden, 2)
    path = tmp_path_factory.mktemp("controller") / "best.npz"
    params = np.random.default_rng(0).normal(0.0, 1.0, shape.n_params)
    save_controller(path, Controller(params, shape, "exploration", "e", 1, 0.0, config.resolved()))
    return path


@pytest.mark.parametrize("how", ["sigint-to-group", "sigterm-to-each"])
def test_one_signal_stops_a_hot_group_every_time(controller, how):
    label = f"shutdown-{how}"
    slowest = 0.0
    for round_ in range(ROUNDS):
        procs = hot_group(controller, label)
        try:
            assert sim_is_hot(procs, label), [p.stderr.read()[-1500:] for p in procs if p.poll() is not None]
            sent = time.monotonic()
            if how == "sigint-to-group":
                os.killpg(procs[0].pid, signal.SIGINT)
            else:
                for p in procs:
                    p.send_signal(signal.SIGTERM)
            codes = []
            for p in procs:
                try:
                    codes.append(p.wait(timeout=max(0.05, sent + STOP_SECONDS - time.monotonic())))
                except subprocess.TimeoutExpired:
                    codes.append(None)
            slowest = max(slowest, time.monotonic() - sent)
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
        errors = [p.stderr.read() for p in procs]
        assert codes == [0, 0, 0], (round_, codes, [e[-1500:] for e in errors])
        assert not any("Traceback" in e or "RCLError" in e for e in errors), (round_, errors)
    print(f"\n{ROUNDS} rounds of {how}: every process gone with status 0; slowest {slowest:.2f} s")


STALL = """
import sys, time
import rclpy
from led_ros.nodes import _ros

rclpy.init()
node = rclpy.create_node("stalling")
if sys.argv[1] == "sleeps":
    rclpy.try_shutdown = lambda: time.sleep(60)  # DDS teardown stuck, the GIL free
else:
    import ctypes

    rclpy.try_shutdown = lambda: ctypes.PyDLL(None).sleep(60)  # stuck in C, holding the GIL (PyDLL keeps it)
status = int(sys.argv[2])
torn_down = _ros.tear_down([node], status)
print("torn down" if torn_down else "teardown stalled", flush=True)
_ros.finish(status, None, torn_down)
"""


@pytest.mark.parametrize("stall", ["sleeps", "holds-the-gil"])
@pytest.mark.parametrize("status", [0, 2])
def test_a_stalled_teardown_ends_the_process_anyway_with_its_status(stall, status):
    """The teardown watchdog: a stall that frees the GIL ends the process after TEARDOWN_SECONDS; one
    that holds it is ended by a C timer a second later, after the stacks are logged.  Either way with
    the status the process was ending with (a node stopped by Ctrl-C: 0), never a hang."""
    from led_ros.nodes._ros import TEARDOWN_SECONDS

    started = time.monotonic()
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(STALL), stall, str(status)],
                          env=env("shutdown-stall"), capture_output=True, text=True, timeout=30)
    elapsed = time.monotonic() - started
    assert done.returncode == status, done.stderr[-2000:]
    assert elapsed < TEARDOWN_SECONDS + deadline(1.0 + 3.0)  # + the interpreter's start
    if stall == "sleeps":
        assert done.stdout.strip() == "teardown stalled"
    else:  # Python never ran again; faulthandler's C thread logged where it was stuck
        assert done.stdout == "" and "in <lambda>" in done.stderr, done.stderr[-2000:]


SAMPLE_BAG = Path(__file__).resolve().parents[1] / "bags" / "sample_exploration_demonstrator"


@pytest.mark.parametrize("name, args", [("sim", []), ("demonstrator", []),
                                        ("replay", [str(SAMPLE_BAG), "--start-paused"])],
                         ids=["sim", "demonstrator", "replay"])
def test_a_node_that_exits_leaves_the_graph_at_once(tmp_path, name, args):
    """After a clean Ctrl-C the node is gone from `ros2 node list` within 2 s (issue 29: a node on the
    events executor, torn down without the executor's shutdown, stayed listed for 10 to 18 s)."""
    domain = domain_id(f"leave-{name}")
    probe = graph_processes.Probe(domain, "leave_probe")
    node = graph_processes.start(name, [name, *args], tmp_path, domain)
    try:
        listed = lambda: any(n == name for n, _ in probe.node.get_node_names_and_namespaces())  # noqa: E731
        assert probe.spin_until(listed, deadline(30)), (tmp_path / f"{name}.err").read_text()[-1500:]
        node.send_signal(signal.SIGINT)
        assert node.wait(timeout=deadline(5)) == 0
        assert probe.spin_until(lambda: not listed(), 2.0), f"/{name} still listed 2 s after it exited"
    finally:
        graph_processes.stop(node)
        probe.close()
