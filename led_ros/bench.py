"""``led-ros bench``: robot-steps per second of the fast and pymunk engines, measured in one run.

For each task the fast engine runs one xNES generation's worth of work on one core (exploration:
16 networks of 6-6-2 on 25 trials of 1500 steps; positioning: 20 networks of 32-6-2 on 9 trials of
up to 1000 steps, counting the steps actually run), after a warm-up call that compiles or loads the
cached kernels.  A figure is the median of ``REPEATS`` timings of ``seconds / REPEATS`` each (whole
generations, at least one), printed with the smallest and largest, on two populations:

* N(0, 1): networks drawn from a fixed seed, as at the start of training;
* trained: the population that generation ``TRAINED_GENERATIONS`` of a seeded xNES run on the fast
  engine asks for (``trained_population``).  Trained robots drive with purpose and spend more time
  near walls and objects, where the engines do the most work; in positioning they also end
  episodes by touching red.  The run is deterministic on a machine (the linear algebra of xNES may
  differ in the last bits between BLAS builds).

The pymunk engine runs the first N(0, 1) network episode by episode.  The Gymnasium vector
environment (``led_ros.gym.TaskVectorEnv``, the fast engine one control period per call) runs
``VECTOR_ROBOTS`` robots at the demonstrator's actions, timed as the fast figures are, and is
reported as unavailable without gymnasium (the ``gym`` extra).  The CPU model is recorded.
A speed claim between two versions is a ratio measured side by side: ``python -m led_ros.bench
--compare REV`` (``scripts/bench_compare.sh``) checks REV out in a temporary git worktree and runs
the figures of both trees in two worker processes, repeat by repeat in alternating order, and
prints each ratio with its spread: the fast engines on the same populations, and the graph
lockstep (each tree's own ``_graph_figures``, for trees that have it).

The campaign estimate (``campaign_estimate``) is the wall time of ``led-ros reproduce --jobs 2``
at the full budget, from a short run of each (task, condition) of the paper: the campaign's own job
(training, then post-evaluation) for ``CAMPAIGN_ITERATIONS`` iterations, whose median iteration
and fixed rest are scaled to the paper's 500 iterations, and the 80 jobs scheduled on two workers
as the campaign's pool takes them.

The graph figures are lockstep exploration episodes (1500 steps) of the first of those networks
through the ROS graph, driven by ``led_ros.nodes.graph_episodes.EpisodeClient`` (each episode: a
``reset`` call, then one ``cmd_vel`` per ``ir`` observation until ``episode/result``):

* one process: a ``SimNode`` and the client node on one executor (``led_ros.nodes._ros.make_executor``,
  the one every led_ros process spins; its kind is reported);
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

import functools
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

import led_ros
from led_ros.config import PAPER_CONDITIONS, RunConfig
from led_ros.core.network import NetworkShape
from led_ros.core.xnes import XNES, XNESParams, default_popsize
from led_ros.engines.pymunk_common import NetworkPolicy
from led_ros.errors import die_with_parent
from led_ros.tasks import DEFAULT_TASK, TASK_NAMES, get_task, paper_tasks

__all__ = ["campaign_estimate", "compare_bench", "cpu_model", "fast_populations", "run_bench", "schedule_seconds",
           "trained_population"]

REPEATS = 5  # timings per fast-engine figure: the median is reported, with the range
CAMPAIGN_ITERATIONS = 12  # iterations of each short run that the campaign estimate times
TRAINED_GENERATIONS = 30
VECTOR_ROBOTS = 64  # robots of the vector environment's figure

GRAPH_TARGETS = {"one_process": 3000.0, "across_processes": 2000.0}  # steps/s (issue 13's targets)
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


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def vector_gathers() -> str:
    """Whether the kernels are compiled with vector gathers (``led_ros._compile_without_gathers``)."""
    features = os.environ.get("NUMBA_CPU_FEATURES")
    if features is None:
        return "numba's default"
    return "off (prefer-no-gather)" if "+prefer-no-gather" in features.split(",") else "as NUMBA_CPU_FEATURES says"


def _task_setup(task: str):
    world = RunConfig(task=task).world
    shape = NetworkShape(world.network_inputs, 6, 2)
    return get_task(task), world, shape


def trained_population(task: str, generations: int = TRAINED_GENERATIONS, seed: int = 0) -> np.ndarray:
    """The population that generation ``generations`` of a seeded xNES run asks for (module docstring).

    xNES with the paper's defaults from an N(0, 1) start, each generation on its own seeded trials,
    the fitness being the mean over trials of the fast engine (one thread).
    """
    spec, world, shape = _task_setup(task)
    engine = spec.fast_engine(world, shape, threads=1)
    rng = np.random.default_rng(seed)
    search = XNES(rng.standard_normal(shape.n_params), XNESParams.default(shape.n_params), rng)
    for generation in range(generations):
        samples = search.ask()
        trials = spec.make_trials(world, (seed, 1, generation), world.trials_per_evaluation)
        search.tell(engine.evaluate(samples, trials).mean(axis=1))
    return search.ask()


def fast_populations(task: str) -> dict[str, np.ndarray]:
    """The bench's two populations of a task: "n01" and "trained" (module docstring)."""
    shape = _task_setup(task)[2]
    n01 = np.random.default_rng(0).standard_normal((default_popsize(shape.n_params), shape.n_params))
    # One BLAS thread for xNES's linear algebra, as training has it: idle BLAS threads spin after
    # each call and, on two cores, took the core from the timings that follow (N(0, 1) figures of
    # 0.3 instead of 6 M/s on a loaded machine).
    with threadpool_limits(limits=1, user_api="blas"):
        return {"n01": n01, "trained": trained_population(task)}


def _summary(rates: list[float]) -> dict:
    return {"median": float(np.median(rates)), "min": float(min(rates)), "max": float(max(rates)),
            "repeats": [float(r) for r in rates]}


def _fast_figures(task: str, populations: dict[str, np.ndarray], seconds: float) -> dict:
    """Each population's fast-engine rate: median and range of REPEATS timings, one core."""
    spec, world, shape = _task_setup(task)
    trials = spec.make_trials(world, 0, world.trials_per_evaluation)
    fast = spec.fast_engine(world, shape, threads=1)
    figures = {}
    for name, population in populations.items():
        fast.evaluate(population, trials)  # compile, or load the cache

        def work(population: np.ndarray = population) -> int:
            return int(fast.evaluate_with_steps(population, trials)[1].sum())

        runs = [_rate(work, seconds / REPEATS) for _ in range(REPEATS)]
        figures[name] = _summary([rate for rate, _ in runs])
        figures[name]["generation_seconds"] = float(np.median([per_call for _, per_call in runs]))
    return figures


def _vector_env_figures(task: str, seconds: float) -> dict:
    """Robot-steps per second of ``VECTOR_ROBOTS`` robots of the task's vector environment, each
    step at the demonstrator's actions: median and range of REPEATS timings (module docstring)."""
    try:
        from led_ros.gym import TaskVectorEnv
    except ImportError as exc:
        return {"robots": VECTOR_ROBOTS, "median": None, "error": f"gymnasium not importable ({exc})"}
    env = TaskVectorEnv(VECTOR_ROBOTS, task)
    env.reset(seed=0)

    def work() -> int:
        env.step(env.demonstrator_actions())
        return VECTOR_ROBOTS

    work()  # compile, or load the cache
    return {"robots": VECTOR_ROBOTS, **_summary([_rate(work, seconds / REPEATS)[0] for _ in range(REPEATS)]),
            "error": None}


def _vector_env_line(task: str, figure: dict) -> str:
    head = f"{task}, Gymnasium vector env, {figure['robots']} robots at the demonstrator's actions:"
    if figure["median"] is None:
        return f"{head} unavailable ({figure['error']})"
    return f"{head} {_range(figure, 1e3, 0)} k robot-steps/s"


def _task_figures(task: str, seconds: float) -> dict:
    spec, world, shape = _task_setup(task)
    populations = fast_populations(task)
    fast = _fast_figures(task, populations, seconds)
    trials = spec.make_trials(world, 0, world.trials_per_evaluation)
    slow = spec.pymunk_engine_class()(world)
    policy = NetworkPolicy(shape, populations["n01"][0])
    slow_rate, _ = _rate(lambda: len(slow.run_episode(policy, trials, 0).speeds), seconds)
    n01 = fast["n01"]
    return {"shape": str(shape), "population": default_popsize(shape.n_params), "trials": len(trials),
            "fast_steps_per_s": n01["median"], "fast_generation_seconds": n01["generation_seconds"],
            "fast": fast, "pymunk_steps_per_s": slow_rate, "fast_over_pymunk": n01["median"] / slow_rate,
            "vector_env": _vector_env_figures(task, seconds)}


def _graph_figures(seconds: float) -> dict:
    """Lockstep episodes through the ROS graph, in one process and across processes (module docstring)."""
    figures: dict = {"one_process_steps_per_s": None, "across_processes_steps_per_s": None,
                     "target_one_process_steps_per_s": GRAPH_TARGETS["one_process"],
                     "target_across_processes_steps_per_s": GRAPH_TARGETS["across_processes"],
                     "episode_steps": None, "one_process_error": None, "across_processes_error": None}
    from led_ros.nodes._ros import apply_loopback_default, executor_kind

    figures["executor"] = executor_kind()
    apply_loopback_default()  # before rclpy.init: rcl reads it there
    # The project's own domain (as scripts/env.sh), not the ROS default 0 that other graphs use.
    os.environ["ROS_DOMAIN_ID"] = os.environ.get("ROS_DOMAIN_ID") or "42"  # empty is unset, to rcl
    try:
        import rclpy
        from rclpy.context import Context
        from rclpy.logging import LoggingSeverity
        from rclpy.parameter import Parameter

        from led_ros.nodes._ros import make_executor
        from led_ros.nodes.graph_episodes import EpisodeClient, SimUnavailable
        from led_ros.nodes.sim import SimNode
    except ImportError as exc:
        reason = f"rclpy not importable ({exc})"
        figures["one_process_error"] = figures["across_processes_error"] = reason
        return figures

    world = get_task(DEFAULT_TASK).world()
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
        executor = make_executor(context=context)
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
        proc = subprocess.Popen([sys.executable, "-m", "led_ros.nodes.sim", "--ros-args",
                                 "-r", f"__ns:={namespace}/across", "-p", "autostart:=false", "--log-level", "warn"],
                                env=dict(os.environ), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log,
                                preexec_fn=die_with_parent)  # no sim left spinning after a kill -9
        executor = make_executor(context=context)
        node = rclpy.create_node("bench_client", namespace=f"{namespace}/across", context=context,
                                 start_parameter_services=False)
        executor.add_node(node)
        try:
            figures["across_processes_steps_per_s"] = episode_rate(EpisodeClient(node, executor=executor))
        except (SimUnavailable, RuntimeError) as exc:
            error = str(exc)
            status = proc.poll()
            if status is not None:
                log.seek(0)
                tail = log.read().decode(errors="replace").strip().splitlines()[-1:]
                error = f"{exc} (the sim exited with status {status}{': ' + tail[0] if tail else ''})"
            figures["across_processes_error"] = error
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


def _graph_line(where: str, executor: str, rate: float | None, target: float, error: str | None) -> str:
    head = f"graph lockstep, {where} ({executor} executor):"
    if rate is None:
        return f"{head} unavailable ({error})"
    return f"{head} {rate:,.0f} steps/s (target {target:,.0f})"


def _range(figure: dict, scale: float, digits: int = 2) -> str:
    median, low, high = (figure[key] / scale for key in ("median", "min", "max"))
    return f"{median:.{digits}f} [{low:.{digits}f}-{high:.{digits}f}]"


def paper_e_run_steps(task: str) -> int:
    """Robot-steps of a default-budget E run of ``task``: the initial candidates, then every
    generation's samples on every trial, at full length (an upper bound where episodes can end early;
    selection's re-evaluation left out)."""
    config = RunConfig(task=task)
    shape = NetworkShape(config.world.network_inputs, config.hidden, 2)
    samples = config.xnes.initial_candidates + config.iterations * default_popsize(shape.n_params)
    return samples * config.world.trials_per_evaluation * config.world.trial_steps


def _job_timing(job, iterations: int) -> tuple[float, float]:
    """(seconds per iteration, seconds of the rest) of the campaign's job (``run_job``: training,
    then post-evaluation) at ``iterations``.  An iteration's cost is the median of the gaps between
    iterations' ends; the rest is everything else (initial candidates, selection, post-evaluation)."""
    from led_ros.reproduce.campaign import FULL, Budget, run_job

    budget = Budget(replications=1, iterations=iterations, random_post_trials=FULL.random_post_trials)
    ends: list[float] = []
    with tempfile.TemporaryDirectory(prefix="led_ros_bench_") as root:
        start = time.perf_counter()
        run_job(job, budget, root, on_iteration=lambda _record, _best: ends.append(time.perf_counter()))
        total = time.perf_counter() - start
    per_iteration = float(np.median(np.diff(ends)))
    return per_iteration, max(total - iterations * per_iteration, 0.0)


def schedule_seconds(durations: list[float], workers: int) -> float:
    """The end of jobs run in this order by ``workers`` workers, each job to the first one free
    (as the campaign's process pool takes them)."""
    free = [0.0] * workers
    for duration in durations:
        free[free.index(min(free))] += duration
    return max(free)


def campaign_estimate(workers: int = 2, tasks: Sequence[str] | None = None) -> dict:
    """The wall time of ``led-ros reproduce --jobs workers`` (the full budget) from measured short runs.

    Each (task, condition) runs the campaign's job (training with its shipped config, then
    post-evaluation) for ``CAMPAIGN_ITERATIONS`` iterations, after one unmeasured run that loads its
    kernels (``_job_timing``).  A paper job is that run's fixed rest plus its own iterations at the
    measured cost of one, and the jobs are scheduled as the pool runs them.  The short runs are early
    iterations: where trained robots cost more per step (the bench's trained figures), the full run
    is slower than estimated.  So is a worker beside another, which shares the machine's memory and
    caches.
    """
    from led_ros.reproduce.campaign import FULL, Job, job_config, plan

    tasks = paper_tasks() if tasks is None else tuple(tasks)
    per_kind = {}
    for task in tasks:
        for condition in PAPER_CONDITIONS:
            job = Job(task, condition, 1)
            _job_timing(job, 2)  # loads the kernels, as a worker's first job does
            per_iteration, fixed = _job_timing(job, CAMPAIGN_ITERATIONS)
            iterations = job_config(job, FULL).iterations
            per_kind[f"{task}/{condition}"] = {"iteration_seconds": per_iteration, "fixed_seconds": fixed,
                                               "job_seconds": fixed + iterations * per_iteration}
    jobs = plan(FULL, tasks)
    durations = [per_kind[f"{job.task}/{job.condition}"]["job_seconds"] for job in jobs]
    return {"tasks": list(tasks), "runs": len(jobs), "workers": workers, "iterations_measured": CAMPAIGN_ITERATIONS,
            "per_kind": per_kind, "process_seconds": float(sum(durations)),
            "wall_seconds": schedule_seconds(durations, workers)}


def run_bench(seconds: float = 2.0) -> dict:
    """Measure both engines of every task; return figures and the printable lines.

    UsageError, before any timing, for a ROS_DOMAIN_ID the graph figures could not run on.
    """
    from led_ros.nodes._ros import check_domain_id

    check_domain_id()
    per_task = {task: _task_figures(task, seconds) for task in TASK_NAMES}
    e_runs = {task: paper_e_run_steps(task) for task in TASK_NAMES}
    cpu = cpu_model()
    report: dict[str, Any] = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpu": cpu,
        "vector_gathers": vector_gathers(),
        "repeats": REPEATS,
        "trained_generations": TRAINED_GENERATIONS,
        **per_task,
        "paper_e_run_steps": e_runs,
        "paper_e_run_seconds_estimate": {task: steps / per_task[task]["fast_steps_per_s"]
                                         for task, steps in e_runs.items()},
        "campaign": campaign_estimate(),
        "graph": _graph_figures(seconds),
    }
    lines = []
    for k, (task, f) in enumerate(per_task.items()):
        where = f"1 core of {cpu}, vector gathers {report['vector_gathers']}" if k == 0 else "1 core"
        lines += [
            (f"{task}, fast engine, {f['shape']} network, {where}: M robot-steps/s, median [range] of "
             f"{REPEATS}: N(0, 1) {_range(f['fast']['n01'], 1e6)}, trained {_range(f['fast']['trained'], 1e6)} "
             f"({f['fast_generation_seconds'] * 1e3:.0f} ms per N(0, 1) generation of {f['population']} x "
             f"{f['trials']} trials)"),
            (f"{task}, pymunk engine, {f['shape']} network:       {f['pymunk_steps_per_s'] / 1e3:.1f} k robot-steps/s "
             f"(fast / pymunk: {f['fast_over_pymunk']:.0f}x)"),
            _vector_env_line(task, f["vector_env"]),
        ]
    for task, steps in e_runs.items():
        lines.append(f"a paper-budget {task} E run ({steps / 1e6:.0f} M steps) needs about "
                     f"{report['paper_e_run_seconds_estimate'][task]:.0f} s of fast-engine time")
    campaign = report["campaign"]
    lines.append(f"the paper's campaign ({campaign['runs']} runs, led-ros reproduce --jobs {campaign['workers']}): "
                 f"about {campaign['wall_seconds'] / 60:.1f} min of wall time, {campaign['process_seconds'] / 60:.1f} "
                 f"min of process time (from runs of {CAMPAIGN_ITERATIONS} iterations)")
    graph = report["graph"]
    for where, key in (("one process", "one_process"), ("across processes", "across_processes")):
        lines.append(_graph_line(where, graph["executor"], graph[f"{key}_steps_per_s"],
                                 graph[f"target_{key}_steps_per_s"], graph[f"{key}_error"]))
    report["lines"] = lines
    return report


# The worker of ``compare_bench``: run with PYTHONPATH at one source tree, it times that tree's fast
# engines on the populations in DATA, one request ("task population seconds") per stdin line, and
# its graph lockstep ("graph - seconds": the two rates as JSON).  It uses only what every version
# of the engines has (the task registry, RunConfig, evaluate_with_steps; trees before the task
# folders have TASK_SPECS instead of get_task); a tree without the graph figures says so.
_WORKER = r"""
import json, sys, time
import numpy as np
tree, data = sys.argv[1], sys.argv[2]
import led_ros
if not led_ros.__file__.startswith(tree):
    sys.exit(f"bench worker: led_ros imported from {led_ros.__file__}, not from {tree}")
from led_ros.config import RunConfig
from led_ros.core.network import NetworkShape
try:
    from led_ros.tasks import get_task
except ImportError:
    from led_ros.tasks import TASK_SPECS
    get_task = TASK_SPECS.__getitem__
pops = np.load(data)
setups = {}
for task in sorted({key.split("/")[0] for key in pops.files}):
    try:
        spec = get_task(task)
    except KeyError:  # a task this tree does not have
        continue
    world = RunConfig(task=task).world
    engine = spec.fast_engine(world, NetworkShape(world.network_inputs, 6, 2), threads=1)
    trials = spec.make_trials(world, 0, world.trials_per_evaluation)
    for name in ("n01", "trained"):
        engine.evaluate_with_steps(pops[f"{task}/{name}"], trials)  # compile, or load the cache
    setups[task] = (engine, trials)
try:
    from led_ros.bench import _graph_figures
except ImportError:
    _graph_figures = None
print("ready", *setups, *(["graph"] if _graph_figures else []), flush=True)
for line in sys.stdin:
    task, name, seconds = line.split()
    if task == "graph":
        figures = _graph_figures(float(seconds))
        print(json.dumps([figures.get(f"{key}_steps_per_s") for key in ("one_process", "across_processes")]),
              flush=True)
        continue
    engine, trials = setups[task]
    population = pops[f"{task}/{name}"]
    steps, start = 0, time.perf_counter()
    while True:
        steps += int(engine.evaluate_with_steps(population, trials)[1].sum())
        elapsed = time.perf_counter() - start
        if elapsed >= float(seconds):
            break
    print(json.dumps(steps / elapsed), flush=True)
"""


def worker_environment(tree: Path) -> dict[str, str]:
    """The environment of a worker timing ``tree``: one thread everywhere (the figures are one
    core's, and idle BLAS threads must not spin), and none of the numba settings led_ros chose in
    this process (``led_ros.NUMBA_ENVIRONMENT_SET``), so that each tree chooses its own."""
    env = {k: v for k, v in os.environ.items() if k not in led_ros.NUMBA_ENVIRONMENT_SET}
    env.update(PYTHONPATH=str(tree), NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    return env


class _Worker:
    """A worker process timing one source tree (see ``_WORKER``)."""

    def __init__(self, tree: Path, data: Path, cwd: Path) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER, str(tree), str(data)], cwd=cwd,
                                     env=worker_environment(tree),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdin is not None and self.proc.stdout is not None  # both are pipes
        self._stdin, self._stdout = self.proc.stdin, self.proc.stdout

    def wait_ready(self) -> list[str]:
        """The tasks the tree has, once the worker has compiled their engines."""
        words = self._stdout.readline().split()
        if not words or words[0] != "ready":
            raise RuntimeError(f"the bench worker exited with status {self.proc.wait()}")
        return words[1:]

    def ask(self, task: str, name: str, seconds: float) -> float | list[float | None]:
        """One timing: a fast-engine rate (task, population), or the graph's two rates ("graph", "-")."""
        self._stdin.write(f"{task} {name} {seconds}\n")
        self._stdin.flush()
        line = self._stdout.readline()
        if not line:
            raise RuntimeError(f"the bench worker exited with status {self.proc.wait()}")
        return json.loads(line)

    def close(self) -> None:
        self._stdin.close()
        self.proc.wait()


def _interleaved(workers: list[_Worker], repeats: int, turn: Callable[[_Worker], Any]) -> list[list[Any]]:
    """``repeats`` turns of each worker, in alternating order: per worker, what each turn returned."""
    rates: list[list[Any]] = [[], []]
    for repeat in range(repeats):
        for k in ((0, 1) if repeat % 2 == 0 else (1, 0)):
            rates[k].append(turn(workers[k]))
    return rates


def compare_bench(rev: str, seconds: float = 2.0, repeats: int = REPEATS, tree: Path | None = None) -> dict:
    """The figures of git revision ``rev`` and of ``tree`` (default: this checkout), side by side.

    ``rev`` (a revision of ``tree``'s repository) is checked out in a temporary worktree; each tree
    runs in its own worker process.  For each fast-engine figure, on the same populations
    (``fast_populations``, made here), the two workers take ``repeats`` turns of ``seconds /
    repeats``, in alternating order, and each turn's ratio (``tree`` over ``rev``) is kept.  The graph
    lockstep, when both trees have it, takes ``repeats`` turns of ``seconds`` per figure the same
    way.  Returns figures and the printable lines.
    """
    here = Path(__file__).resolve().parents[1] if tree is None else Path(tree).resolve()
    top = subprocess.run(["git", "-C", str(here), "rev-parse", "--show-toplevel"], capture_output=True, text=True)
    if top.returncode != 0 or Path(top.stdout.strip()).resolve() != here:
        raise RuntimeError(f"--compare needs led_ros to run from a git checkout ({here} is not one)")
    commit = subprocess.run(["git", "-C", str(here), "rev-parse", "--verify", f"{rev}^{{commit}}"],
                            capture_output=True, text=True)
    if commit.returncode != 0:
        raise RuntimeError(f"--compare: {rev!r} is not a revision of {here}")
    sha = commit.stdout.strip()
    tmp = Path(tempfile.mkdtemp(prefix="led_ros_bench_"))
    base = tmp / "tree"
    workers: list[_Worker] = []
    try:
        subprocess.run(["git", "-C", str(here), "worktree", "add", "--detach", str(base), sha],
                       check=True, capture_output=True)
        data = tmp / "populations.npz"
        np.savez(data, allow_pickle=False, **{f"{task}/{name}": pop for task in TASK_NAMES
                                              for name, pop in fast_populations(task).items()})
        workers = [_Worker(base, data, tmp), _Worker(here, data, tmp)]
        known = [set(worker.wait_ready()) for worker in workers]
        tasks = [task for task in TASK_NAMES if all(task in k for k in known)]  # tasks both trees have
        figures, lines = {}, [(f"1 core of {cpu_model()}: {rev} ({sha[:10]}) against this tree "
                               f"({here}), median [range] of {repeats} interleaved repeats")]

        def add(key: str, label: str, rates: list[list[float]], scale: float, unit: str, digits: int) -> None:
            ratios = [new / old for old, new in zip(*rates)]
            figure = {"base": _summary(rates[0]), "this": _summary(rates[1]), "ratio": _summary(ratios)}
            figures[key] = figure
            lines.append(f"{label}: {rev} {_range(figure['base'], scale, digits)} {unit}, this tree "
                         f"{_range(figure['this'], scale, digits)} {unit}, ratio {_range(figure['ratio'], 1.0)}")

        for task in tasks:
            for name in ("n01", "trained"):
                rates = _interleaved(workers, repeats, functools.partial(_Worker.ask, task=task, name=name,
                                                                         seconds=seconds / repeats))
                add(f"{task}/{name}", f"{task}, fast engine, {'N(0, 1)' if name == 'n01' else 'trained'}",
                    rates, 1e6, "M robot-steps/s", 2)
        if all("graph" in k for k in known):
            rates = _interleaved(workers, repeats, lambda w: w.ask("graph", "-", seconds))
            places = (("one_process", "one process"), ("across_processes", "across processes"))
            for i, (key, where) in enumerate(places):
                pairs = [(old[i], new[i]) for old, new in zip(*rates) if old[i] and new[i]]  # None: unavailable
                if pairs:
                    add(f"graph/{key}", f"graph lockstep, {where}", [list(t) for t in zip(*pairs)], 1.0, "steps/s", 0)
                else:
                    lines.append(f"graph lockstep, {where}: unavailable in a tree")
        return {"cpu": cpu_model(), "rev": rev, "commit": sha, "repeats": repeats, "figures": figures,
                "lines": lines}
    finally:
        for worker in workers:
            worker.close()
        subprocess.run(["git", "-C", str(here), "worktree", "remove", "--force", str(base)], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    """``python -m led_ros.bench [options]``: ``led-ros bench [options]``."""
    from led_ros.cli import main as cli_main

    return cli_main(["bench", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
