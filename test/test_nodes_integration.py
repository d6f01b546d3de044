"""The node graph as separate processes, started through the installed executables.

What ``ros2 run led_ros <exe>`` would start: ``<prefix>/lib/led_ros/<exe>`` under the venv's prefix
(AMENT_PREFIX_PATH=<venv>).  Every process gets this module's ROS_DOMAIN_ID (test/domains.py) and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, whatever the caller's shell says.  The graph is inspected
with rclpy's graph API, the calls the ros2 CLI makes (node, topic and service names and types).

Two namespaced graphs run side by side:

* ``/robot1``: sim (lockstep, 1500-step episodes, autostart off) + demonstrator driving;
* ``/robot2``: sim (lockstep, 300-step episodes, autostart on) + policy driving + demonstrator
  teaching, with ``/clock`` remapped to ``/robot2/clock`` so the two sim clocks stay apart.

All waits are bounded polls; there is no fixed sleep.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the probe's own DDS participant

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan

import graph_processes
from deadlines import deadline
from domains import domain_id
from led_ros import messages as m
from led_ros.config import RunConfig
from led_ros.core.controller import Controller, save_controller
from led_ros.core.network import NetworkShape
from led_ros.nodes import qos
from led_ros.tasks.exploration.pymunk_engine import PymunkExplorationEngine
from led_ros.tasks.exploration.world import ExplorationConfig
from led_ros.worlds.arena import make_trials

DOMAIN_ID = domain_id("nodes-integration")
AMENT_PREFIX_PATH, PREFIX = graph_processes.AMENT_PREFIX_PATH, graph_processes.PREFIX
EXECUTABLES = ("sim", "demonstrator", "policy")
SHAPE = NetworkShape(6, 6, 2)
WORLD = ExplorationConfig()
ROBOT1 = {"seed": 11, "index": 2, "steps": 1500}
ROBOT2 = {"seed": 12, "index": 0, "steps": 300}


def node_env() -> dict[str, str]:
    return graph_processes.node_env(DOMAIN_ID)


executable = graph_processes.executable


class Process(graph_processes.NodeProcess):
    def __init__(self, name: str, args: list[str], logs: Path, domain: int = DOMAIN_ID) -> None:
        super().__init__(name, args, logs, domain)


def random_controller(path: Path, seed: int = 3) -> np.ndarray:
    params = np.random.default_rng(seed).uniform(-1.0, 1.0, SHAPE.n_params)
    params[-2:] += 1.0
    save_controller(path, Controller(params, SHAPE, "exploration", "e", seed, 0.0, RunConfig().resolved()))
    return params


class Probe(graph_processes.Probe):
    def __init__(self, domain: int = DOMAIN_ID) -> None:
        super().__init__(domain, "integration_probe")


def start_graph(root: Path, domain: int = DOMAIN_ID) -> tuple[dict[str, Process], np.ndarray]:
    """The two namespaced graphs' processes in ``domain``, started at once; and the policy's params."""
    params = random_controller(root / "net.npz")
    clock2 = ["-r", "/clock:=/robot2/clock"]
    specs = {
        "sim1": ["sim", "--ros-args", "-r", "__ns:=/robot1", "-p", f"trial_seed:={ROBOT1['seed']}",
                 "-p", f"trial_index:={ROBOT1['index']}", "-p", "autostart:=false"],
        "demo1": ["demonstrator", "--ros-args", "-r", "__ns:=/robot1", "-p", "drive:=true"],
        "sim2": ["sim", "--ros-args", "-r", "__ns:=/robot2", *clock2, "-p", f"trial_seed:={ROBOT2['seed']}",
                 "-p", f"trial_steps:={ROBOT2['steps']}", "-p", "resend_period:=0.3"],
        "policy2": ["policy", "--ros-args", "-r", "__ns:=/robot2", *clock2, "-p", f"controller:={root / 'net.npz'}"],
        "demo2": ["demonstrator", "--ros-args", "-r", "__ns:=/robot2", *clock2],
    }
    return {name: Process(name, args, root, domain) for name, args in specs.items()}, params


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """The two namespaced graphs, started at once; yields (processes, probe, controller params)."""
    procs, params = start_graph(tmp_path_factory.mktemp("graph"))
    probe = Probe()
    try:
        yield procs, probe, params
    finally:
        probe.close()
        for proc in procs.values():
            proc.stop()


def expected_nodes(probe: Probe) -> set[tuple[str, str]]:
    return set(probe.node.get_node_names_and_namespaces())


GRAPH_NODES = {("sim", "/robot1"), ("demonstrator", "/robot1"), ("sim", "/robot2"), ("policy", "/robot2"),
               ("demonstrator", "/robot2")}


def test_executables_resolve_under_the_prefix(monkeypatch):
    """`ros2 run led_ros <exe>` resolution: ament index -> <prefix>/lib/led_ros/<exe>, runnable."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    monkeypatch.setenv("AMENT_PREFIX_PATH", AMENT_PREFIX_PATH)
    prefix = Path(get_package_prefix("led_ros"))
    if (Path(sys.prefix) / "share" / "ament_index" / "resource_index" / "packages" / "led_ros").exists():
        assert prefix == Path(sys.prefix)  # pip-installed here: led_ros resolves under this interpreter's prefix
    assert prefix == PREFIX
    share = Path(get_package_share_directory("led_ros"))
    assert share == PREFIX / "share" / "led_ros" and (share / "package.xml").is_file()
    # ros2run lists the executable files of <prefix>/lib/<package> (ros2pkg.api.get_executable_paths).
    lib = Path(get_package_prefix("led_ros")) / "lib" / "led_ros"
    found = {p.name for p in lib.iterdir() if p.is_file() and os.access(p, os.X_OK)}
    assert set(EXECUTABLES) | {"led-ros"} <= found
    helps = {exe: subprocess.Popen([str(lib / exe), "--help"], env=node_env(), stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True) for exe in (*EXECUTABLES, "led-ros")}
    for exe, proc in helps.items():
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, (exe, err)
        assert "usage" in out.lower(), (exe, out)
        if exe != "led-ros":
            assert "parameters:" in out and "--ros-args" in out, (exe, out)


def test_only_led_ros_is_on_path_and_led_ros_node_runs_every_node():
    """A pip install puts one command on PATH, led-ros; `led-ros node NAME` is each node (what the
    lib/led_ros wrappers run), with the node's own name and help."""
    from led_ros.cli import NODES

    bin_dir = Path(sys.prefix) / "bin"
    if PREFIX == Path(sys.prefix) and sys.prefix != sys.base_prefix:
        # pip into a venv: its bin holds only what this package installed there
        assert not [exe for exe in NODES if (bin_dir / exe).exists()]
        assert (bin_dir / "led-ros").is_file()
    led_ros = executable("led-ros")  # where both layouts put it (colcon puts no script in bin)
    wrappers = Path(__file__).resolve().parents[1] / "lib_wrappers"
    assert sorted(p.name for p in wrappers.iterdir()) == sorted([*NODES, "led-ros"])
    helps = {exe: subprocess.Popen([str(led_ros), "node", exe, "--help"], env=node_env(),
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for exe in NODES}
    for exe, proc in helps.items():
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0 and out.startswith(f"usage: {exe} "), (exe, out, err)
    bad = subprocess.run([str(led_ros), "node", "simulator"], env=node_env(), capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "invalid choice: 'simulator'" in bad.stderr and bad.stderr.count("\n") == 1


def test_graph_names_and_types(graph):
    procs, probe, _ = graph
    assert probe.spin_until(lambda: GRAPH_NODES <= expected_nodes(probe), 60), \
        (expected_nodes(probe), {n: p.stderr()[-2000:] for n, p in procs.items()})
    topics = {
        "/robot1/ir": "sensor_msgs/msg/LaserScan", "/robot1/odom": "nav_msgs/msg/Odometry",
        "/robot1/cmd_vel": "geometry_msgs/msg/Twist", "/robot1/markers": "visualization_msgs/msg/MarkerArray",
        "/robot1/teaching_input": "geometry_msgs/msg/TwistStamped",
        "/robot1/episode/result": "diagnostic_msgs/msg/DiagnosticArray",
        "/robot2/ir": "sensor_msgs/msg/LaserScan", "/robot2/cmd_vel": "geometry_msgs/msg/Twist",
        "/robot2/teaching_input": "geometry_msgs/msg/TwistStamped",
        "/clock": "rosgraph_msgs/msg/Clock", "/robot2/clock": "rosgraph_msgs/msg/Clock",
    }

    def topic_types() -> dict[str, list[str]]:
        return dict(probe.node.get_topic_names_and_types())

    assert probe.spin_until(lambda: all(t in topic_types() for t in topics), 20), topic_types()
    seen = topic_types()
    for topic, type_name in topics.items():
        assert seen[topic] == [type_name], (topic, seen[topic])
    services = {f"/robot{r}/{s}": "std_srvs/srv/Trigger"
                for r in (1, 2) for s in ("reset", "end_episode", "episode_status")}
    services["/robot1/sim/set_parameters"] = "rcl_interfaces/srv/SetParameters"

    def service_types() -> dict[str, list[str]]:
        return dict(probe.node.get_service_names_and_types())

    assert probe.spin_until(lambda: all(s in service_types() for s in services), 20), service_types()
    for service, type_name in services.items():
        assert service_types()[service] == [type_name]
    # Who publishes and subscribes what, node by node (ros2 node info).
    sim_pubs = dict(probe.node.get_publisher_names_and_types_by_node("sim", "/robot1"))
    assert {"/robot1/ir", "/robot1/odom", "/robot1/markers", "/robot1/episode/result", "/clock"} <= set(sim_pubs)
    assert "/robot1/cmd_vel" in dict(probe.node.get_subscriber_names_and_types_by_node("sim", "/robot1"))
    demo_pubs = dict(probe.node.get_publisher_names_and_types_by_node("demonstrator", "/robot1"))
    assert {"/robot1/cmd_vel", "/robot1/teaching_input"} <= set(demo_pubs)
    assert "/robot2/clock" in dict(probe.node.get_subscriber_names_and_types_by_node("demonstrator", "/robot2"))
    # QoS as documented (ros2 topic info -v).
    markers = probe.node.get_publishers_info_by_topic("/robot1/markers")
    assert [i.qos_profile.durability for i in markers] == [DurabilityPolicy.TRANSIENT_LOCAL]
    ir = probe.node.get_publishers_info_by_topic("/robot1/ir")
    assert [i.qos_profile.reliability for i in ir] == [ReliabilityPolicy.RELIABLE]
    clock = probe.node.get_publishers_info_by_topic("/clock")
    assert [(i.node_name, i.node_namespace, i.qos_profile.reliability) for i in clock] == \
        [("sim", "/robot1", ReliabilityPolicy.BEST_EFFORT)]
    assert [i.node_namespace for i in probe.node.get_publishers_info_by_topic("/robot2/clock")] == ["/robot2"]


def test_autostarted_episode_runs_once_its_controller_is_up(graph):
    """robot2's sim started an episode at start-up; its lockstep resend reached the policy."""
    procs, probe, params = graph
    expected = PymunkExplorationEngine(dataclasses.replace(WORLD, trial_steps=ROBOT2["steps"])).evaluate(
        params, SHAPE, make_trials(WORLD, ROBOT2["seed"], 1))[0]

    def status() -> dict:
        response = probe.trigger("/robot2/episode_status")
        return json.loads(response.message) if response.success else {}

    assert probe.spin_until(lambda: status().get("reason") == "truncated", 60), procs["sim2"].stderr()[-2000:]
    assert (status()["fitness"], status()["steps"], status()["trial"]) == (expected, ROBOT2["steps"], 0)


def test_data_flows_in_both_graphs_without_cross_talk(graph):
    procs, probe, params = graph

    def autostarted_episode_over() -> bool:  # else its result would land among this test's
        response = probe.trigger("/robot2/episode_status")
        return response.success and json.loads(response.message)["reason"] != "running"

    assert probe.spin_until(autostarted_episode_over, 60), procs["sim2"].stderr()[-2000:]
    results = {r: probe.record(DiagnosticArray, f"/robot{r}/episode/result") for r in (1, 2)}
    deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    scans = {r: probe.record(LaserScan, f"/robot{r}/ir", deep) for r in (1, 2)}
    clocks = {"/clock": probe.record(Clock, "/clock", qos.CLOCK),
              "/robot2/clock": probe.record(Clock, "/robot2/clock", qos.CLOCK)}
    assert probe.spin_until(lambda: all(probe.node.count_publishers(f"/robot{r}/episode/result") == 1
                                        and probe.node.count_publishers(f"/robot{r}/ir") == 1 for r in (1, 2)), 20)
    states = {r: json.loads(probe.trigger(f"/robot{r}/reset").message) for r in (1, 2)}
    assert probe.spin_until(lambda: results[1] and results[2], 60), {n: p.stderr()[-1500:] for n, p in procs.items()}
    r1, r2 = (m.result_from_msg(results[r][-1]) for r in (1, 2))
    demo_fitness = PymunkExplorationEngine(WORLD).run_episode(
        None, make_trials(WORLD, ROBOT1["seed"], 1, ROBOT1["index"]), 0).fitness
    policy_fitness = PymunkExplorationEngine(dataclasses.replace(WORLD, trial_steps=ROBOT2["steps"])).evaluate(
        params, SHAPE, make_trials(WORLD, ROBOT2["seed"], 1))[0]
    assert (r1["trial_seed"], r1["trial"], r1["steps"], r1["reason"], r1["fitness"]) == \
        (ROBOT1["seed"], ROBOT1["index"], ROBOT1["steps"], "truncated", demo_fitness)
    assert (r2["trial_seed"], r2["steps"], r2["reason"], r2["fitness"]) == \
        (ROBOT2["seed"], ROBOT2["steps"], "truncated", policy_fitness)
    # No cross-talk: each graph hears only its own sim.  The probe is a slow reader (keep-last
    # writers may skip samples for it), but every stamp it gets must be a step of its own robot's
    # episode, in order (the two sim clocks run at different values), ending with the last state
    # acted on (step N - 1: the final state gets no ir).
    assert [len(results[1]), len(results[2])] == [1, 1]
    for r, robot in ((1, ROBOT1), (2, ROBOT2)):
        start = states[r]["start_stamp"]["sec"] * 10**9 + states[r]["start_stamp"]["nanosec"]
        last = start + (robot["steps"] - 1) * m.dt_ns(WORLD.dt)
        def reached(r: int = r, last: int = last) -> bool:
            return bool(scans[r]) and m.ns_from_time(scans[r][-1].header.stamp) == last

        assert probe.spin_until(reached, 10)
        stamps = [m.ns_from_time(s.header.stamp) for s in scans[r] if m.ns_from_time(s.header.stamp) >= start]
        # Non-decreasing: the lockstep resend (resend_period, 1 s without a command) legitimately
        # publishes a step's scan again, with the same stamp.
        assert all(b >= a for a, b in zip(stamps, stamps[1:])), f"robot{r} heard another clock"
        assert all(0 <= m.step_from_stamp(t, start, WORLD.dt) < robot["steps"] for t in stamps)
    assert clocks["/clock"] and clocks["/robot2/clock"]
    assert (r1["start_stamp"], r2["start_stamp"]) == (states[1]["start_stamp"], states[2]["start_stamp"])
    # robot2's sim clock went on from its autostarted episode instead of starting again at 0.
    assert r2["start_stamp"]["sec"] > 0


def test_service_round_trip_and_parameters_over_the_graph(graph):
    _, probe, _ = graph
    assert not probe.set_parameter("/robot1/sim", "mode", "warp")
    assert probe.set_parameter("/robot1/sim", "mode", "realtime")  # 20 Hz: slow enough to catch running
    taught = probe.record(TwistStamped, "/robot1/teaching_input")
    assert probe.spin_until(lambda: probe.subscriptions[-1].get_publisher_count() == 1, 20)
    try:
        state = json.loads(probe.trigger("/robot1/reset").message)
        status = json.loads(probe.trigger("/robot1/episode_status").message)
        assert (status["reason"], status["trial"], status["start_stamp"]) == ("running", ROBOT1["index"],
                                                                           state["start_stamp"])
        ended = probe.trigger("/robot1/end_episode")
        result = json.loads(ended.message)
        assert ended.success and result["reason"] == "ended" and result["steps"] < ROBOT1["steps"]
        assert json.loads(probe.trigger("/robot1/episode_status").message) == result
        assert json.loads(probe.trigger("/robot1/end_episode").message) == result  # already over: same result
        # Cut short, the episode left its last observation unanswered (msg_docs/topics.md, "Resetting
        # mid-episode"): until the demonstrator has answered it, its command may still step the next
        # test's episode (seen under load: a lagging demonstrator turned robot1's 16 into 50).
        last = m.result_start_ns(result) + result["steps"] * m.dt_ns(WORLD.dt)
        assert probe.spin_until(lambda: any(m.ns_from_time(t.header.stamp) == last for t in taught), 30)
    finally:
        assert probe.set_parameter("/robot1/sim", "mode", "lockstep")


def test_bad_arguments_exit_2_with_one_line(tmp_path):
    runs = {
        "missing controller": (["policy", "--ros-args", "-p", f"controller:={tmp_path / 'none.npz'}"],
                               "does not exist"),
        "no controller": (["policy"], "required"),
        "wrong type": (["sim", "--ros-args", "-p", "trial_index:=abc"], "trial_index"),
        "unknown argument": (["demonstrator", "--bogus"], "unrecognized arguments"),
        "unknown parameter": (["sim", "--ros-args", "-p", "trial_sead:=3"], "unknown parameter 'trial_sead'"),
        "out of range": (["sim", "--ros-args", "-p", "trial_index:=-2"], "trial_index out of range"),
        "misspelt parameter": (["demonstrator", "--ros-args", "-p", "drives:=true"], "unknown parameter 'drives'"),
    }
    procs = {k: subprocess.Popen([str(executable(a[0])), *a[1:]], env=node_env(), stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for k, (a, _) in runs.items()}
    procs["unknown executor"] = subprocess.Popen([str(executable("sim"))],
                                                 env={**node_env(), "LED_ROS_EXECUTOR": "fast"},
                                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runs["unknown executor"] = (None, "LED_ROS_EXECUTOR='fast' is not an executor")
    for key, proc in procs.items():
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 2, (key, err)
        assert "Traceback" not in err and runs[key][1] in err, (key, err)
        if key != "unknown argument":  # argparse prints its usage line too
            assert len(err.strip().splitlines()) == 1, (key, err)


def test_sigint_stops_every_node_cleanly_within_2s(tmp_path):
    """The same two graphs, up, then SIGINT to every node.  A graph of its own, in a ROS domain of its
    own: the module's graph stays up for the tests that use it, in whatever order they run."""
    domain = domain_id("nodes-integration-sigint")
    procs, _ = start_graph(tmp_path, domain)
    probe = Probe(domain)
    try:
        assert probe.spin_until(lambda: GRAPH_NODES <= expected_nodes(probe), 60), \
            (expected_nodes(probe), {n: p.stderr()[-2000:] for n, p in procs.items()})
        assert all(p.popen.poll() is None for p in procs.values()), {n: p.stderr()[-1500:] for n, p in procs.items()}
        for proc in procs.values():
            proc.popen.send_signal(signal.SIGINT)
        sent = time.monotonic()
        for name, proc in procs.items():
            remaining = max(0.0, sent + deadline(2.0) - time.monotonic())
            try:
                code = proc.popen.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                pytest.fail(f"{name} still running {deadline(2.0):g} s after SIGINT")
            assert code == 0, (name, code, proc.stderr()[-2000:])
            assert "Traceback" not in proc.stderr(), (name, proc.stderr()[-2000:])
    finally:
        probe.close()
        for proc in procs.values():
            proc.stop()
