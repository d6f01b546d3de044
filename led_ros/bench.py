"""``led-ros bench``: robot-steps per second of the fast and pymunk engines, measured in one run.

For each task the fast engine runs one xNES generation's worth of work on one core (exploration:
16 networks of 6-6-2 on 25 trials of 1500 steps; positioning: 20 networks of 32-6-2 on 9 trials of
up to 1000 steps, counting the steps actually run), repeated until ``seconds`` have passed, after
a warm-up call that compiles or loads the cached kernels.  The pymunk engine runs the same networks
episode by episode.  Networks are drawn from N(0, 1), as at the start of training, from a fixed seed.

The graph figures are lockstep exploration episodes (1500 steps) of the first of those networks
through the ROS graph, driven by ``led_ros.nodes.graph_episodes.EpisodeClient`` (each episode: a
``reset`` call, then one ``cmd_vel`` per ``ir`` observation until ``episode/result``):

* one process: a ``SimNode`` and the client node on one ``SingleThreadedExecutor``;
* across processes: the sim started as a subprocess through its installed entry point
  (``python -m led_ros.nodes.sim``), the client in this process.

Each runs one warm-up episode (JIT, discovery) and then whole episodes until ``seconds`` have
passed (at least one).  Discovery is kept on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE``
defaults to LOCALHOST, as for the nodes) on ``ROS_DOMAIN_ID`` (default 0), and the nodes live in a
namespace of their own (``/led_ros_bench_<pid>``), so the bench never talks to another graph.  The
subprocess gets the same environment and is stopped with SIGINT (killed after a bound).  Without
rclpy, or if the sim does not answer, a graph figure is reported as unavailable (None, with the
reason).
"""

from __future__ import annotations

import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from typing import Callable

import numpy as np

from led_ros.config import RunConfig
from led_ros.core.network import NetworkShape
from led_ros.engines.pymunk_exploration import NetworkPolicy
from led_ros.tasks import TASK_SPECS

__all__ = ["run_bench"]

GRAPH_TARGETS = {"one_process": 1500.0, "across_processes": 1000.0}  # steps/s (the targets)
SIM_START_TIMEOUT = 60.0  # s: the sim subprocess's start-up (imports, numba cache) and discovery
SIM_STOP_TIMEOUT = 5.0  # s after SIGINT before the subprocess is killed


def _rate(work: Callable[[], int], seconds: float) -> tuple[float, float]:
    """(steps per second, seconds per call) of ``work``, which returns the steps it simulated."""
    steps, calls = 0, 0
    start = time.perf_counter()
    while True:
        steps += work()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps / elapsed, elapsed / calls


def _task_figures(task: str, population_size: int, seconds: float) -> dict:
    spec = TASK_SPECS[task]
    world = RunConfig(task=task).world
    shape = NetworkShape(world.network_inputs, 6, 2)
    population = np.random.default_rng(0).standard_normal((population_size, shape.n_params))
    trials = spec.make_trials(world, 0, world.trials_per_evaluation)
    fast = spec.fast_engine(world, shape, threads=1)
    fast.evaluate(population, trials)  # compile, or load the cache
    fast_rate, generation_seconds = _rate(lambda: int(fast.evaluate_with_steps(population, trials)[1].sum()), seconds)
    slow = spec.pymunk_engine_class()(world)
    policy = NetworkPolicy(shape, population[0])
    slow_rate, _ = _rate(lambda: len(slow.run_episode(policy, trials, 0).speeds), seconds)
    return {"shape": str(shape), "population": population_size, "trials": len(trials),
            "fast_steps_per_s": fast_rate, "fast_generation_seconds": generation_seconds,
            "pymunk_steps_per_s": slow_rate, "fast_over_pymunk": fast_rate / slow_rate}


def _graph_figures(seconds: float) -> dict:
    """Lockstep episodes through the ROS graph, in one process and across processes (module docstring)."""
    figures: dict = {"one_process_steps_per_s": None, "across_processes_steps_per_s": None,
                     "target_one_process_steps_per_s": GRAPH_TARGETS["one_process"],
                     "target_across_processes_steps_per_s": GRAPH_TARGETS["across_processes"],
                     "episode_steps": None, "one_process_error": None, "across_processes_error": None}
    from led_ros.nodes._ros import apply_loopback_default

    apply_loopback_default()  # before rclpy.init: rcl reads it there
    # The project's own domain (as scripts/env.sh), not the ROS default 0 that other graphs use.
    os.environ.setdefault("ROS_DOMAIN_ID", "42")
    try:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.logging import LoggingSeverity
        from rclpy.parameter import Parameter

        from led_ros.nodes.graph_episodes import EpisodeClient, SimUnavailable
        from led_ros.nodes.sim import SIM_TASKS, SimNode
    except ImportError as exc:
        reason = f"rclpy not importable ({exc})"
        figures["one_process_error"] = figures["across_processes_error"] = reason
        return figures

    world = SIM_TASKS["exploration"].world()
    shape = NetworkShape(world.network_inputs, 6, 2)
    params = np.random.default_rng(0).standard_normal(shape.n_params)
    figures["episode_steps"] = int(world.trial_steps)
    namespace = f"/led_ros_bench_{os.getpid()}"

    def episode_rate(client) -> float:
        if not client.wait_for_sim(SIM_START_TIMEOUT):
            raise SimUnavailable(f"the sim was not discovered within {SIM_START_TIMEOUT:g} s")
        client.run(params, shape, world, 1, 0)  # warm-up: JIT, discovery, the parameter set
        return _rate(lambda: client.run(params, shape, world, 1, 0).steps, seconds)[0]

    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    try:
        # (a) sim + client in this process, on one executor.
        executor = SingleThreadedExecutor(context=context)
        sim = SimNode(namespace=f"{namespace}/one", context=context,
                      parameter_overrides=[Parameter("autostart", value=False)])
        sim.get_logger().set_level(LoggingSeverity.WARN)  # not a line per episode on stderr
        node = rclpy.create_node("bench_client", namespace=f"{namespace}/one", context=context,
                                 start_parameter_services=False)
        for n in (sim, node):
            executor.add_node(n)
        try:
            figures["one_process_steps_per_s"] = episode_rate(EpisodeClient(node, executor=executor))
        except (SimUnavailable, RuntimeError) as exc:
            figures["one_process_error"] = str(exc)
        finally:
            executor.shutdown()
            sim.destroy_node()
            node.destroy_node()

        # (b) the sim in a subprocess (the node as `led-ros node sim` runs it); the client here.
        log = tempfile.TemporaryFile()
        proc = subprocess.Popen([sys.executable, "-m", "led_ros.nodes.sim", "--ros-args", "-r", f"__ns:={namespace}/across",
                                 "-p", "autostart:=false", "--log-level", "warn"], env=dict(os.environ),
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log)
        executor = SingleThreadedExecutor(context=context)
        node = rclpy.create_node("bench_client", namespace=f"{namespace}/across", context=context,
                                 start_parameter_services=False)
        executor.add_node(node)
        try:
            figures["across_processes_steps_per_s"] = episode_rate(EpisodeClient(node, executor=executor))
        except (SimUnavailable, RuntimeError) as exc:
            status = proc.poll()
            if status is not None:
                log.seek(0)
                tail = log.read().decode(errors="replace").strip().splitlines()[-1:]
                exc = f"{exc} (the sim exited with status {status}{': ' + tail[0] if tail else ''})"
            figures["across_processes_error"] = str(exc)
        finally:
            executor.shutdown()
            node.destroy_node()
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(SIM_STOP_TIMEOUT)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            log.close()
    finally:
        rclpy.try_shutdown(context=context)
    return figures


def _graph_line(where: str, rate: float | None, target: float, error: str | None) -> str:
    head = f"graph lockstep, {where}:"
    if rate is None:
        return f"{head} unavailable ({error})"
    return f"{head} {rate:,.0f} steps/s (target {target:,.0f})"


def run_bench(seconds: float = 2.0) -> dict:
    """Measure both engines of both tasks; return figures and the printable lines."""
    exploration = _task_figures("exploration", 16, seconds)
    positioning = _task_figures("positioning", 20, seconds)
    world = RunConfig(task="exploration").world
    e_run_steps = (100 + 500 * 16) * world.trials_per_evaluation * world.trial_steps
    report = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "exploration": exploration,
        "positioning": positioning,
        "paper_e_run_steps": e_run_steps,
        "paper_e_run_seconds_estimate": e_run_steps / exploration["fast_steps_per_s"],
        "graph": _graph_figures(seconds),
    }
    lines = []
    for task, f in (("exploration", exploration), ("positioning", positioning)):
        lines += [
            f"{task}, fast engine, {f['shape']} network, 1 core: {f['fast_steps_per_s'] / 1e6:.2f} M robot-steps/s "
            f"({f['fast_generation_seconds'] * 1e3:.0f} ms per generation of {f['population']} x {f['trials']} trials)",
            f"{task}, pymunk engine, {f['shape']} network:       {f['pymunk_steps_per_s'] / 1e3:.1f} k robot-steps/s "
            f"(fast / pymunk: {f['fast_over_pymunk']:.0f}x)",
        ]
    lines.append(f"a paper-budget exploration E run ({e_run_steps / 1e6:.0f} M steps) needs about "
                 f"{report['paper_e_run_seconds_estimate']:.0f} s of fast-engine time")
    graph = report["graph"]
    for where, key in (("one process", "one_process"), ("across processes", "across_processes")):
        lines.append(_graph_line(where, graph[f"{key}_steps_per_s"], graph[f"target_{key}_steps_per_s"],
                                 graph[f"{key}_error"]))
    report["lines"] = lines
    return report
