"""The learner node: a training with the node graph up, as a process and in this one.

The processes are started through the installed executable, ``<prefix>/lib/led_ros/learner``, what
``ros2 run led_ros learner`` runs, each test on a ROS_DOMAIN_ID of its own (test/domains.py) with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.  The graph is inspected with rclpy's graph API (the calls
the ros2 CLI makes).  Every wait is a bounded poll; there is no fixed sleep.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the probes' own DDS participants

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from deadlines import deadline
from domains import domain_id
from led_ros.cli import main as cli_main
from led_ros.config import load_run_config
from led_ros.core.network import NetworkShape
from led_ros.nodes._ros import make_executor
from led_ros.nodes.demonstrator import DemonstratorNode
from led_ros.nodes.graph_episodes import EpisodeClient, graph_trial_seed
from led_ros.nodes.learner import PARAMETERS, PROGRESS_FIELDS, Reporter, train_with_graph
from led_ros.nodes.sim import SimNode
from led_ros.tasks.exploration.pymunk_engine import PymunkExplorationEngine

AMENT_PREFIX_PATH = os.pathsep.join(dict.fromkeys(
    [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]))
ROOT = Path(__file__).resolve().parents[1]

# 60-step trials, small enough for a run to take well under a second in the fast engine.
TINY = {"xnes": {"initial_candidates": 8}, "selection": {"candidates": 3, "trials": 4},
        "world": {"trial_steps": 60, "trials_per_evaluation": 3}}


def learner_executable() -> Path:
    from ament_index_python.packages import get_package_prefix

    saved = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = AMENT_PREFIX_PATH
    try:
        return Path(get_package_prefix("led_ros")) / "lib" / "led_ros" / "learner"
    finally:
        if saved is None:
            del os.environ["AMENT_PREFIX_PATH"]
        else:
            os.environ["AMENT_PREFIX_PATH"] = saved


def node_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               AMENT_PREFIX_PATH=AMENT_PREFIX_PATH, PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


class Process:
    """A node process (the learner, or a sim), its output in files."""

    def __init__(self, argv: list[str], domain: int, logs: Path, name: str, cwd: Path | None = None) -> None:
        self.out, self.err = logs / f"{name}.out", logs / f"{name}.err"
        with open(self.out, "wb") as out, open(self.err, "wb") as err:
            self.popen = subprocess.Popen(argv, env=node_env(domain), stdout=out, stderr=err,
                                          stdin=subprocess.DEVNULL, cwd=cwd)

    def stderr(self) -> str:
        return self.err.read_text(errors="replace")

    def wait(self, timeout: float) -> int | None:
        try:
            return self.popen.wait(timeout=deadline(timeout))
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(timeout=deadline(10))


def learner(*parameters: str, domain: int, logs: Path, name: str = "learner", params_file: Path | None = None,
            cwd: Path | None = None) -> Process:
    args = [str(learner_executable()), "--ros-args"]
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for p in parameters:
        args += ["-p", p]
    return Process(args, domain, logs, name, cwd)


def wait_until(done: Callable[[], bool], timeout: float, step: Callable[[], None] | None = None) -> bool:
    """Poll ``done`` until true or ``deadline(timeout)`` s; ``step`` between polls (spin a probe), else a short wait."""
    end = time.monotonic() + deadline(timeout)
    while not done():
        if time.monotonic() > end:
            return False
        if step is not None:
            step()
        else:
            time.sleep(0.02)  # a poll interval, not a fixed wait for something to happen
    return True


def progress_rows(out: Path) -> int:
    try:
        return max(0, len((out / "progress.csv").read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


def write_config(path: Path, **top) -> Path:
    data = {**TINY, **top}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def assert_same_results(a: Path, b: Path) -> None:
    """progress.csv and config.yaml byte for byte, every array of best.npz bit for bit."""
    assert (a / "progress.csv").read_bytes() == (b / "progress.csv").read_bytes()
    assert (a / "config.yaml").read_bytes() == (b / "config.yaml").read_bytes()
    best_a, best_b = load_npz(a / "best.npz"), load_npz(b / "best.npz")
    assert best_a.keys() == best_b.keys()
    for key in best_a:
        assert best_a[key].dtype == best_b[key].dtype and best_a[key].tobytes() == best_b[key].tobytes(), key


def reference_run(config: Path, out: Path, seed: int = 1) -> list[str]:
    """``led-ros train`` (in this process) with ``config`` and ``seed``; its progress lines."""
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert cli_main(["train", "--config", str(config), "--seed", str(seed), "--out", str(out)]) == 0
    return buffer.getvalue().splitlines()


def iteration_lines(text: str) -> list[str]:
    """The per-iteration progress lines, without the logger's prefix and the ETA (wall time)."""
    lines = [re.sub(r"^\[[A-Z]+\] \[[0-9.]+\] \[learner\]: ", "", line) for line in text.splitlines()]
    return [re.sub(r"  eta \S+$", "", line) for line in lines if re.search(r"\] iter +\d+/", line)]


class Probe:
    """The test's node, on its own rclpy Context and executor."""

    def __init__(self, domain: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("learner_probe", context=self.context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)  # a probe: rclpy's plain executor
        self.executor.add_node(self.node)

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.05)

    def until(self, done: Callable[[], bool], timeout: float) -> bool:
        return wait_until(done, timeout, self.spin)

    def trigger(self, name: str, timeout: float = 10.0) -> Trigger.Response:
        client = self.node.create_client(Trigger, name)
        assert self.until(client.service_is_ready, timeout), f"no service {name}"
        future = client.call_async(Trigger.Request())
        assert self.until(future.done, timeout), f"{name} did not answer"
        return future.result()

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def same(a: float, b: float) -> bool:
    """Equal float64 values, NaN equal to NaN (a value the condition does not have)."""
    return a == b or (a != a and b != b)


class Plotter:
    """What rqt_plot, PlotJuggler and Foxglove do with a topic: discover it and its type on the graph,
    subscribe, and plot each numeric field as a series named ``<topic>/<field>``.  Here: every
    std_msgs/msg/Float64 topic under /training, its series ``<topic>/data``."""

    def __init__(self, probe: Probe) -> None:
        self.probe = probe
        self.series: dict[str, list[float]] = {}
        self.subscribed: set[str] = set()
        latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._qos = latched
        probe.node.create_timer(0.05, self.discover)

    def discover(self) -> None:
        for topic, types in self.probe.node.get_topic_names_and_types():
            if topic.startswith("/training/") and types == ["std_msgs/msg/Float64"] and topic not in self.subscribed:
                self.subscribed.add(topic)
                self.probe.node.create_subscription(
                    Float64, topic, lambda msg, name=f"{topic}/data": self.series.setdefault(name, []).append(msg.data),
                    self._qos)


@pytest.fixture
def probe_factory():
    probes: list[Probe] = []

    def make(domain: int) -> Probe:
        probes.append(Probe(domain))
        return probes[-1]

    yield make
    for probe in probes:
        probe.close()


# --- the learner as a process -------------------------------------------------------------------------------


def test_learner_process_graph_progress_and_bit_identical_results(tmp_path, probe_factory, processes):
    """Started as `ros2 run led_ros learner` would: its nodes, topics and services on the graph,
    progress on training/progress, and results bit-identical to `led-ros train`."""
    domain = domain_id("learner-211")
    config = write_config(tmp_path / "tiny.yaml", iterations=30)
    out = tmp_path / "graph-run"
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"learner": {"ros__parameters": {
        "config": str(config), "out": str(out), "show_every": 5, "condition": "ed", "exit_when_done": False}}}))
    probe = probe_factory(domain)
    progress: list[dict] = []
    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def on_progress(msg: Float64MultiArray) -> None:
        assert [(d.label, d.size) for d in msg.layout.dim] == [(" ".join(PROGRESS_FIELDS), len(PROGRESS_FIELDS))]
        progress.append(dict(zip(PROGRESS_FIELDS, msg.data)))

    probe.node.create_subscription(Float64MultiArray, "/training/progress", on_progress, latched)
    plotter = Plotter(probe)
    proc = learner("seed:=2", domain=domain, logs=tmp_path, params_file=params)
    processes.append(proc)
    lines = reference_run(config, tmp_path / "reference", seed=2)  # meanwhile, in this process

    nodes = {("learner", "/"), ("sim", "/"), ("demonstrator", "/")}
    assert probe.until(lambda: nodes <= set(probe.node.get_node_names_and_namespaces()), 30), proc.stderr()[-2000:]
    topics = {"/ir": "sensor_msgs/msg/LaserScan", "/odom": "nav_msgs/msg/Odometry",
              "/cmd_vel": "geometry_msgs/msg/Twist", "/teaching_input": "geometry_msgs/msg/TwistStamped",
              "/episode/result": "diagnostic_msgs/msg/DiagnosticArray",
              "/markers": "visualization_msgs/msg/MarkerArray",
              "/clock": "rosgraph_msgs/msg/Clock", "/training/progress": "std_msgs/msg/Float64MultiArray"}
    assert probe.until(lambda: topics.keys() <= dict(probe.node.get_topic_names_and_types()).keys(), 20)
    seen = dict(probe.node.get_topic_names_and_types())
    assert {t: seen[t] for t in topics} == {t: [type_name] for t, type_name in topics.items()}
    services = {"/reset": "std_srvs/srv/Trigger", "/end_episode": "std_srvs/srv/Trigger",
                "/episode_status": "std_srvs/srv/Trigger",
                "/sim/set_parameters_atomically": "rcl_interfaces/srv/SetParametersAtomically",
                "/learner/set_parameters": "rcl_interfaces/srv/SetParameters"}
    assert probe.until(lambda: services.keys() <= dict(probe.node.get_service_names_and_types()).keys(), 20)
    seen = dict(probe.node.get_service_names_and_types())
    assert {s: seen[s] for s in services} == {s: [type_name] for s, type_name in services.items()}
    # Who does what (ros2 node info): the learner drives the sim and publishes the progress.  Each
    # node's endpoints are discovered on their own, after its topics appear: wait for them too.
    def endpoints(kind: str, node: str) -> set[str]:
        return set(dict(getattr(probe.node, f"get_{kind}_names_and_types_by_node")(node, "/")))

    assert probe.until(lambda: {"/training/progress", "/cmd_vel"} <= endpoints("publisher", "learner"), 20)
    assert probe.until(lambda: {"/ir", "/episode/result"} <= endpoints("subscriber", "learner"), 20)
    assert probe.until(lambda: "/teaching_input" in endpoints("publisher", "demonstrator"), 20), \
        endpoints("publisher", "demonstrator")
    info = probe.node.get_publishers_info_by_topic("/training/progress")
    assert [(i.qos_profile.reliability, i.qos_profile.durability) for i in info] == \
        [(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)]

    assert probe.until(lambda: "training done" in proc.stderr(), 30), proc.stderr()[-2000:]
    assert (out / "summary.json").exists()
    assert probe.until(lambda: progress and progress[-1]["iteration"] == 30, 10), progress
    # The messages are the rows of progress.csv, float64 for float64 (NaN where a value is absent).
    rows = (out / "progress.csv").read_text().splitlines()
    assert rows[0].split(",") == list(PROGRESS_FIELDS)
    for message in progress:
        row = [float(v) for v in rows[int(message["iteration"])].split(",")]
        np.testing.assert_array_equal(row, list(message.values()))
    # What a plotting tool shows: every value as a series named by its topic and field, with the
    # values of the progress.csv column of that name, in order, up to the last iteration's.
    table = [[float(v) for v in row.split(",")] for row in rows[1:]]
    names = [f"/training/{name}/data" for name in PROGRESS_FIELDS]

    def plotted() -> bool:
        return sorted(plotter.series) == sorted(names) and all(
            same(plotter.series[name][-1], table[-1][column]) for column, name in enumerate(names))

    assert probe.until(plotted, 10), (plotter.series, table[-1])
    for column, name in enumerate(names):
        values, wanted = plotter.series[name], iter([row[column] for row in table])
        assert all(any(same(value, row) for row in wanted) for value in values), (name, values)
    assert len(plotter.series["/training/iteration/data"]) >= 2  # a series, not just the latched last value
    # The run's sim is still up (exit_when_done false): its last episode is the chosen controller's.
    status = probe.trigger("/episode_status")
    assert status.success and json.loads(status.message)["reason"] == "truncated"
    assert json.loads(status.message)["trial_seed"] == 2

    assert proc.popen.poll() is None, proc.stderr()[-2000:]
    proc.popen.send_signal(signal.SIGINT)
    sent = time.monotonic()
    assert proc.wait(2.0) == 0, proc.stderr()[-2000:]
    print(f"\nlearner stopped {time.monotonic() - sent:.2f} s after SIGINT")
    err = proc.stderr()
    assert "Traceback" not in err and "rosout" not in err, err[-2000:]
    assert_same_results(out, tmp_path / "reference")
    # One log line per iteration, the line `led-ros train` prints (but for the ETA, a wall time).
    assert iteration_lines(err) == iteration_lines("\n".join(lines)) and len(iteration_lines(err)) == 30
    visible = [line for line in err.splitlines() if "visible episode" in line]
    assert len(visible) == 30 // 5 + 1, visible  # every 5 iterations, and the chosen controller at the end
    assert final_visible_fitness(err) == engine_fitness(out, 2)
    rates = [float(re.search(r"\(([0-9.]+) steps/s\)", line).group(1)) for line in visible]
    print(f"visible episodes (60 steps, in one process): {', '.join(f'{r:.0f}' for r in rates)} steps/s")


def final_visible_fitness(err: str) -> float:
    line = [line for line in err.splitlines() if "visible episode after the training" in line][-1]
    return float(re.search(r": fitness ([0-9.]+) on trial 0", line).group(1))


def engine_fitness(out: Path, seed: int) -> float:
    """The pymunk engine's fitness of the run's best.npz on trial 0 of the set (seed,)."""
    from led_ros.core.controller import load_controller
    from led_ros.worlds.arena import make_trials

    best = load_controller(out / "best.npz")
    world = load_run_config(out / "config.yaml", {}).world
    return float(PymunkExplorationEngine(world).evaluate(best.params, best.shape, make_trials(world, seed, 1))[0])


def test_two_learners_side_by_side_in_namespaces(tmp_path, probe_factory, processes):
    """`-r __ns:=/robotN -r /clock:=/robotN/clock` moves a learner's whole graph (its in-process sim and
    demonstrator too): two runs in one ROS domain, each driving only its own sim."""
    domain = domain_id("learner-216")
    config = write_config(tmp_path / "tiny.yaml", iterations=20)
    procs = {}
    for r in (1, 2):
        args = [str(learner_executable()), "--ros-args", "-r", f"__ns:=/robot{r}", "-r", f"/clock:=/robot{r}/clock",
                "-p", f"seed:={r}", "-p", f"config:={config}", "-p", f"out:={tmp_path / f'run{r}'}",
                "-p", "show_every:=1"]
        procs[r] = Process(args, domain, tmp_path, f"robot{r}")
        processes.append(procs[r])
    probe = probe_factory(domain)
    nodes = {(n, f"/robot{r}") for n in ("learner", "sim", "demonstrator") for r in (1, 2)}
    assert probe.until(lambda: nodes <= set(probe.node.get_node_names_and_namespaces()), 30), \
        {r: p.stderr()[-1500:] for r, p in procs.items()}
    assert probe.until(lambda: all("training done" in p.stderr() for p in procs.values()), 30), \
        {r: p.stderr()[-1500:] for r, p in procs.items()}
    for r in (1, 2):
        clock = probe.node.get_publishers_info_by_topic(f"/robot{r}/clock")
        assert [(i.node_name, i.node_namespace) for i in clock] == [("sim", f"/robot{r}")]
        assert [i.node_namespace for i in probe.node.get_publishers_info_by_topic(f"/robot{r}/training/progress")] \
            == [f"/robot{r}"]
        assert [i.node_namespace for i in probe.node.get_subscriptions_info_by_topic(f"/robot{r}/cmd_vel")] \
            == [f"/robot{r}"]
    assert probe.node.get_publishers_info_by_topic("/clock") == []
    for proc in procs.values():
        proc.popen.send_signal(signal.SIGINT)
    for r, proc in procs.items():
        assert proc.wait(5.0) == 0, proc.stderr()[-2000:]
        err = proc.stderr()
        assert len([line for line in err.splitlines() if "visible episode" in line]) == 21
        # No cross-talk: the last visible episode is the pymunk engine's run of this run's controller.
        assert final_visible_fitness(err) == engine_fitness(tmp_path / f"run{r}", r)


def test_sigint_mid_iteration_stops_at_once_and_the_run_resumes(tmp_path, processes):
    """SIGINT while an iteration runs: exit 0 (a ROS node's Ctrl-C, so ros2 launch reports no error;
    interrupt_status:=130, train.sh's, is test_scripts') within 2 s, a valid checkpoint, and the same
    command resumes and ends bit-identical to `led-ros train`."""
    domain = domain_id("learner-213")
    # Full-length trials: ~0.1 s per iteration, so the signal lands inside one.
    config = tmp_path / "mid.yaml"
    config.write_text(yaml.safe_dump({"iterations": 12, "xnes": {"initial_candidates": 8},
                                      "selection": {"candidates": 3, "trials": 10}}))
    out = tmp_path / "run"
    args = (f"config:={config}", f"out:={out}", "show_every:=0", "exit_when_done:=true")
    proc = learner(*args, domain=domain, logs=tmp_path)
    processes.append(proc)
    assert wait_until(lambda: progress_rows(out) >= 2 or proc.popen.poll() is not None, 30), proc.stderr()[-2000:]
    assert proc.popen.poll() is None, proc.stderr()[-2000:]
    proc.popen.send_signal(signal.SIGINT)
    sent = time.monotonic()
    code = proc.wait(2.0)
    assert code == 0, (code, proc.stderr()[-2000:])
    print(f"\nlearner stopped {time.monotonic() - sent:.2f} s after SIGINT mid-training")
    err = proc.stderr()
    assert "Traceback" not in err and "rosout" not in err, err[-2000:]
    stopped = [line for line in err.splitlines() if "interrupted while" in line]
    assert len(stopped) == 1 and "is kept in" in stopped[0], err[-2000:]
    state = load_npz(out / "checkpoint.npz")  # whole, whatever the moment
    done = state["rows"].shape[0]
    assert 2 <= done < 12 and not (out / "summary.json").exists()
    assert f"the checkpoint after iteration {done} of 12" in stopped[0] or \
        f"the checkpoint after iteration {done - 1} of 12" in stopped[0]

    again = learner(*args[:2], "show_every:=0", "exit_when_done:=true", domain=domain, logs=tmp_path, name="resumed")
    processes.append(again)
    reference_run(config, tmp_path / "reference")
    assert again.wait(60) == 0, again.stderr()[-2000:]
    assert f"resuming after iteration {done} of 12" in again.stderr()
    assert_same_results(out, tmp_path / "reference")


def test_external_sim_that_disappears(tmp_path, probe_factory, processes):
    """use_external_sim: the learner drives a sim process; once that is killed, the learner says so in
    one line and exits 1 within sim_timeout, and its checkpoint resumes to the `led-ros train` result."""
    domain = domain_id("learner-212")
    sim = Process([str(learner_executable().with_name("sim"))], domain, tmp_path, "sim")  # autostart on
    processes.append(sim)
    probe = probe_factory(domain)
    assert probe.until(lambda: ("sim", "/") in probe.node.get_node_names_and_namespaces(), 30), sim.stderr()
    config = write_config(tmp_path / "long.yaml", iterations=200)
    out = tmp_path / "run"
    proc = learner(f"config:={config}", f"out:={out}", "use_external_sim:=true", "sim_timeout:=2.0",
                   "show_every:=1", "exit_when_done:=true", domain=domain, logs=tmp_path)
    processes.append(proc)
    assert wait_until(lambda: progress_rows(out) >= 3 or proc.popen.poll() is not None, 30), proc.stderr()[-2000:]
    assert proc.popen.poll() is None, proc.stderr()[-2000:]
    # The learner's episodes ran on the external sim.
    assert ("sim", "/") in probe.node.get_node_names_and_namespaces()
    assert ("demonstrator", "/") not in probe.node.get_node_names_and_namespaces()
    sim.popen.kill()
    killed = time.monotonic()
    code = proc.wait(10.0)
    assert code == 1, (code, proc.stderr()[-2000:])
    print(f"\nlearner exited {time.monotonic() - killed:.2f} s after its sim was killed (sim_timeout 2 s)")
    err = proc.stderr()
    errors = [line for line in err.splitlines() if line.startswith("[ERROR]")]
    assert len(errors) == 1 and "the sim stopped answering" in errors[0], err[-2000:]
    assert "Traceback" not in err
    state = load_npz(out / "checkpoint.npz")
    done = state["rows"].shape[0]
    assert f"the checkpoint after iteration {done} of 200 is kept" in errors[0]
    assert progress_rows(out) == done and not (out / "summary.json").exists()

    again = learner(f"config:={config}", f"out:={out}", "show_every:=0", "exit_when_done:=true", domain=domain,
                    logs=tmp_path, name="resumed")
    processes.append(again)
    reference_run(config, tmp_path / "reference")
    assert again.wait(60) == 0, again.stderr()[-2000:]
    assert f"resuming after iteration {done} of 200" in again.stderr()
    assert_same_results(out, tmp_path / "reference")


def test_bad_parameters_exit_2_with_one_line(tmp_path):
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("world: [unclosed\n")
    out = tmp_path / "never"
    runs = {
        "unknown task": (["task:=juggling"], "unknown task 'juggling'"),
        "unknown condition": (["condition:=x"], "unknown condition 'x'"),
        "zero iterations": (["iterations:=0"], "iterations must be a positive integer"),
        "missing config": ([f"config:={tmp_path / 'none.yaml'}"], "cannot read config"),
        "bad config": ([f"config:={bad_yaml}"], "is not valid YAML"),
        "wrong type": (["seed:=abc"], "seed"),
        "unknown backend": (["backend:=warp"], "unknown backend 'warp'"),
        "bad teacher": (["teacher:=no spaces"], "teacher must be a topic name"),
    }
    procs = {key: learner(*params, f"out:={out}", domain=domain_id("learner-214"), logs=tmp_path,
                          name=key.replace(" ", "-"))
             for key, (params, _) in runs.items()}
    for key, proc in procs.items():
        code = proc.wait(60)
        err = proc.stderr()
        assert code == 2, (key, code, err)
        assert len(err.strip().splitlines()) == 1 and runs[key][1] in err and "Traceback" not in err, (key, err)
    assert not out.exists()
    # --help lists every parameter.
    shown = subprocess.run([str(learner_executable()), "--help"], capture_output=True, text=True, timeout=60,
                           env=node_env(domain_id("learner-214")))
    assert shown.returncode == 0 and all(f"  {name} (" in shown.stdout for name in PARAMETERS)


def test_params_file_in_config_is_the_main_job():
    """config/learner.yaml is a ROS parameter file of the learner's parameters: scripts/train.sh's run."""
    data = yaml.safe_load((ROOT / "config" / "learner.yaml").read_text())
    params = data["learner"]["ros__parameters"]
    assert set(params) <= set(PARAMETERS)
    # The task, condition and seed are the config file's, so `train.sh --config F` trains F's task.
    assert not {"task", "condition", "seed", "iterations", "threads"} & set(params)
    config = load_run_config(ROOT / params["config"], {})
    assert (config.task, config.condition, config.seed) == ("exploration", "ed", 1)


# --- backend:=graph in this process ---------------------------------------------------------------


def test_backend_graph_fitness_is_the_pymunk_engines(tmp_path):
    """Every fitness evaluation of a backend:=graph training, episode by episode through the sim, equals
    PymunkExplorationEngine.evaluate on the same trials (the graph's float32 intensities change no
    cell count here; test_nodes holds the lockstep loop to the engine bit for bit)."""
    config = load_run_config(None, {"iterations": 2})
    config = dataclasses.replace(
        config, xnes=dataclasses.replace(config.xnes, initial_candidates=3),
        selection=dataclasses.replace(config.selection, candidates=2, trials=2),
        world=dataclasses.replace(config.world, trial_steps=40, trials_per_evaluation=2))
    context = Context()
    rclpy.init(context=context, domain_id=domain_id("learner-graph-backend"))
    namespace = f"/graph_backend_{os.getpid()}"
    overrides = {"context": context, "namespace": namespace}
    sim = SimNode(**overrides, parameter_overrides=[Parameter("autostart", value=False)])
    sim.get_logger().set_level(rclpy.logging.LoggingSeverity.WARN)  # two lines per episode otherwise
    demo = DemonstratorNode(**overrides, parameter_overrides=[Parameter("use_sim_time", value=False)])
    node = rclpy.create_node("learner", **overrides)
    executor = make_executor(context=context)
    for n in (sim, demo, node):
        executor.add_node(n)
    try:
        client = EpisodeClient(node, executor=executor, timeout=10.0)
        assert client.wait_for_sim()
        evaluations: list = []
        said: list[str] = []
        statuses: list = []
        reporter = Reporter(config, "graph", said.append, statuses.append)
        started = time.perf_counter()
        summary = train_with_graph(
            config, tmp_path / "run", backend="graph", client=client, log=lambda _l: None, warn=lambda _l: None,
            on_evaluate=lambda p, trials, f: evaluations.append((p.copy(), trials, f.copy())),
            on_iteration=lambda record, _best: reporter.iteration_done(record), reporter=reporter)
        seconds = time.perf_counter() - started
    finally:
        for n in (sim, demo, node):
            executor.remove_node(n)
            n.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    shape = NetworkShape(6, config.hidden, 2)
    engine = PymunkExplorationEngine(config.world)
    episodes = 0
    for params, trials, fitness in evaluations:
        assert all(len(row) == 2 for row in trials.seeds)  # sim sets: (trial_seed, trial_index)
        for p in range(params.shape[0]):
            np.testing.assert_array_equal(fitness[p], engine.evaluate(params[p], shape, trials))
        episodes += fitness.size
    # 3 initial candidates, 2 iterations of 16 + S_d, 2 candidates + the centre: all on 2 trials.
    assert [f.shape for _, _, f in evaluations] == [(3, 2), (17, 2), (17, 2), (3, 2)]
    assert evaluations[1][1].seeds[0].tolist() == [graph_trial_seed((config.seed, 1, 1)), 0]
    assert (tmp_path / "run" / "backend-graph").exists() and summary["iterations"] == 2
    # The reporter said each phase as it began, then its first episode, with the measured rate.
    assert said[0] == ("choosing the initial individual: the best of 3 random candidates on 2 trials (6 episodes "
                       "through the sim; the time it takes follows from the first episode's)"), said
    assert re.fullmatch(r"choosing the initial individual: 1 of 6 episodes, [0-9.]+ episodes/s, "
                        r"about [0-9.]+ (s|min) left", said[1]), said
    # Iteration 1's episodes: 2 of demonstration learning, then 17 samples on 2 trials.
    firsts = [line for line in said if line.startswith("iteration 1 of 2: ") and "through the sim, about" in line]
    assert firsts and "17 samples on 2 trials (34 episodes" in " ".join(firsts), said
    assert any(re.match(r"expected: [0-9.]+ (s|min) more for the 1 iteration left \(36 episodes each, as iteration 1\) "
                        r"and the choice of the controller, at the measured [0-9.]+ episodes/s", line)
               for line in said), said
    assert any(line.startswith("choosing the controller: 3 networks on 2 held-out trials (6 episodes") for line in said)
    status = {kv.key: kv.value for kv in statuses[1].status[0].values}  # after the first episode
    assert statuses[1].status[0].message == said[1]
    assert {k: status[k] for k in ("phase", "iteration", "iterations", "backend", "phase_episodes_done",
                                   "phase_episodes")} == {"phase": "initial", "iteration": "0", "iterations": "2",
                                                          "backend": "graph", "phase_episodes_done": "1",
                                                          "phase_episodes": "6"}
    assert float(status["episodes_per_second"]) > 0 and float(status["phase_seconds_left"]) >= 0
    print("\n" + "\n".join(said))
    print(f"\nbackend graph: {episodes} episodes of 40 steps in {seconds:.2f} s "
          f"({episodes * 40 / seconds:.0f} steps/s including resets)")


def test_every_parameter_has_a_value_so_param_dump_shows_it(tmp_path):
    """`ros2 param dump /learner` lists and gets every parameter: none may be unset (rclpy then answers
    the whole request with nothing).  Read-only, with ranges where they apply."""
    from led_ros.config import MAX_SEED
    from led_ros.nodes.learner import LearnerNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id("learner-parameters"))
    node = LearnerNode(context=context, parameter_overrides=[Parameter("out", value=str(tmp_path / "run")),
                                                             Parameter("use_external_sim", value=True)])
    try:
        values = node.get_parameters(list(PARAMETERS))
        assert all(p.type_ != Parameter.Type.NOT_SET for p in values)
        assert {p.name: p.value for p in values}["seed"] == -1  # the config file's seed
        assert node.settings.config.seed == 1 and node.settings.config.condition == "ed"
        descriptors = {d.name: d for d in node.describe_parameters(list(PARAMETERS))}
        assert all(d.read_only for d in descriptors.values())
        seed_range = descriptors["seed"].integer_range[0]
        assert (seed_range.from_value, seed_range.to_value) == (-1, MAX_SEED)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
