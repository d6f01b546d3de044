"""The learner node: a training run of ``led-ros train`` with the node graph up (msg_docs/topics.md).

``ros2 run led_ros learner [--ros-args -p condition:=ed -p seed:=1 -p config:=config/exploration.yaml ...]``

It runs the same core as ``led-ros train`` (``led_ros.core.training.train``): the same config, seed
and out directory give the same progress.csv and best.npz, bit for bit, and a run killed at any
moment resumes from its checkpoint.  Around the training it keeps the node graph up:

* **The graph.**  With ``use_external_sim`` false (the default) it starts the sim and the
  demonstrator nodes itself, in this process and on the same executor, so their topics and services
  can be inspected while it trains.  With ``use_external_sim`` true it uses the sim already on the
  graph (in its namespace) and waits for its ``reset`` service, at most ``sim_timeout`` s (and at
  least ``STARTUP_WAIT``).
* **Visible episodes.**  Every ``show_every`` iterations the best network so far (highest training
  fitness, the earliest on ties) runs one lockstep episode on the sim, trial 0 of the set
  (``seed``,), through the sim's ``reset`` service and its observation (``ir``; for positioning
  also ``camera/red`` and ``camera/blue``) and ``cmd_vel`` topics
  (``led_ros.nodes.graph_episodes``); when the training is done, the chosen controller (best.npz)
  runs one more.  The heavy evaluation stays in the fast engine.  Both tasks run: exploration and
  positioning.
* **backend:=graph.**  Every fitness evaluation and every demonstration-learning episode runs
  through the graph instead, episode by episode (slow: for checking the graph, for another
  simulator behind the same interfaces, or for learning from a live teacher).  The sim names a
  trial by one set seed and an index, so the training's trial sets become sim sets
  (``graph_episodes.graph_trial_seed``); the fitnesses are the pymunk engine's on those trials.
  D and E&D learn from the teaching inputs on the ``teacher`` topic (default ``teaching_input``,
  which the built-in demonstrator node publishes), whoever publishes them: each answers one
  observation, with the same stamp.  When the network drives (online) each pattern is learned
  before its next action; when the demonstrator drives (offline) the teacher's teaching input is
  the command.  Learning from a recording (``config: demonstration.recording``) stays offline.
* **Progress.**  Each iteration's PROGRESS_FIELDS (the row progress.csv gets) are published one
  std_msgs/Float64 topic per value, ``training/<field>`` (``training/best``, ``training/mean``, ...:
  a plotting tool names each series by its topic; ``progress_values``), and all together on
  ``training/progress`` (std_msgs/Float64MultiArray, in that order; ``progress_msg``), and logged
  as the line ``led-ros train`` prints.

The training runs in a thread of its own; the main thread spins one executor
(``_ros.make_executor``) with the learner, sim and demonstrator nodes (a MultiThreadedExecutor
makes a lockstep step 2.7 times slower than a SingleThreadedExecutor), so while an episode runs
the whole lockstep loop turns in that one thread and the training thread sleeps until the sim's
result arrives.

Exit status: 0 when the training is done (with ``exit_when_done``; and after SIGINT or SIGTERM
once it is done and the graph was kept up); ``interrupt_status`` (0, a ROS node's, by default; 130,
``led-ros train``'s, from ``scripts/train.sh``) after SIGINT or SIGTERM during the training, which
stop it at once, mid-iteration too: the checkpoint of the last finished iteration stays valid and
the same command resumes from it.  1 if the sim or the teacher stops
answering (one log line; the checkpoint is kept).  2 for bad parameters: one log line, before
anything is written.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import IntegerRange
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.validate_topic_name import validate_topic_name
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from led_ros import messages as m
from led_ros.config import MAX_COUNT, MAX_SEED
from led_ros.core.registry import condition_spec
from led_ros.core.training import GRAPH_RUN_FILE, run_name
from led_ros.errors import UsageError, shown
from led_ros.nodes import qos
from led_ros.nodes._ros import (
    apply_loopback_default,
    declare_parameters,
    finish,
    init,
    make_executor,
    non_ros_args,
    spin_until,
    tear_down,
)
from led_ros.nodes.graph_episodes import EpisodeClient, SimUnavailable

__all__ = ["LearnerNode", "LearnerSettings", "PROGRESS_FIELDS", "Reporter", "main", "progress_msg", "progress_topic",
           "progress_values", "settings_from_values", "train_with_graph"]

BACKENDS = ("fast", "graph")
TOPIC_PROGRESS = "training/progress"
PROGRESS_HISTORY = 1000  # iterations each training/<field> keeps for late subscribers
PROGRESS_FIELDS = ("iteration", "best", "mean", "special", "demo_mse", "eval_steps", "demo_steps")
PROGRESS_LABEL = " ".join(PROGRESS_FIELDS)  # the layout's one dimension names its elements


def progress_topic(field: str) -> str:
    """The std_msgs/Float64 topic of one progress value: ``training/<field>``."""
    return f"training/{field}"

GRAPH_MARKER = GRAPH_RUN_FILE  # in the out directory of a backend:=graph run
INTERRUPTED = 130  # led-ros train's exit status of an interrupted training (128 + SIGINT): interrupt_status
STARTUP_WAIT = 10.0  # s: the shortest wait for the sim at start-up, whatever sim_timeout is

# name: (default, description).  Every parameter has a typed default, so that `ros2 param dump`
# shows them all; for task, condition, seed, iterations and threads the default ('' or -1) means
# "the config file's value, or RunConfig's default", as the flags of `led-ros train` do.
UNSET_STRING, UNSET_NUMBER = "", -1
PARAMETERS: dict[str, tuple[Any, str]] = {
    "task": (UNSET_STRING, "the task; '' = the config file's, else exploration"),
    "condition": (UNSET_STRING, "e, d-offline, d-online, ed or d-then-e; '' = the config file's, else ed"),
    "seed": (UNSET_NUMBER, "int: the run's seed, 0 to 2**63 - 1; -1 = the config file's, else 1"),
    "iterations": (UNSET_NUMBER, "int >= 1; -1 = the config file's, else 500"),
    "threads": (UNSET_NUMBER, "int >= 1: numba threads for evaluation; -1 = the config file's, else 1"),
    "config": ("", ("a shipped config by name (positioning) or a YAML file of RunConfig keys by path, as "
                    "led-ros train --config (a relative path: the working directory's, else the package's)")),
    "out": ("", "run directory (default runs/<task>-<condition>-seed<N>, with -graph for backend graph)"),
    "use_external_sim": (False, ("bool: use the sim already on the graph instead of starting sim and "
                                 "demonstrator in this process")),
    "show_every": (10, "int >= 0: a visible episode of the best network every N iterations; 0 = none"),
    "backend": ("fast", ("fast (fitness and demonstration learning in the fast engine) or graph (every fitness "
                         "and demonstration-learning episode through the sim)")),
    "teacher": (m.TOPIC_TEACHING, ("topic of the teaching inputs (geometry_msgs/TwistStamped) that backend graph "
                                   "learns from; the built-in demonstrator node publishes teaching_input")),
    "sim_timeout": (10.0, ("s > 0 of wall time: the longest wait for the sim (a service answer, the next "
                           "lockstep observation; at start-up, for its reset service, at least 10 s)")),
    "exit_when_done": (False, "bool: exit once the training is done; false keeps the graph up until Ctrl-C"),
    "interrupt_status": (0, ("int 0 to 255: the exit status when SIGINT or SIGTERM cuts the training short; 0, a "
                             "ROS node's (ros2 launch reports no error), or 130, led-ros train's (scripts/train.sh "
                             "sets it)")),
    "force": (False, ("bool: train into an out directory that is not this run's, replacing only the files led_ros "
                      "writes there (as led-ros train --force)")),
}


@dataclass(frozen=True)
class LearnerSettings:
    """The learner's parameters, checked, with the run configuration they name."""

    config: Any  # RunConfig
    out: Path
    use_external_sim: bool
    teacher: str
    show_every: int
    backend: str
    sim_timeout: float
    exit_when_done: bool
    force: bool = False
    interrupt_status: int = 0


def settings_from_values(values: dict[str, Any]) -> LearnerSettings:
    """LearnerSettings from parameter values (None: not set); UsageError naming the first bad one."""
    from led_ros.config import check_seed, load_run_config

    if values["seed"] is not None:
        check_seed(values["seed"], "seed")
    for name in ("iterations", "threads"):
        if values[name] is not None and values[name] < 1:
            raise UsageError(f"{name} must be a positive integer, got {values[name]}")
    if values["backend"] not in BACKENDS:
        raise UsageError(f"unknown backend {shown(values['backend'])}; valid choices: {', '.join(BACKENDS)}")
    if values["show_every"] < 0:
        raise UsageError(f"show_every must be >= 0 (0: no visible episodes), got {values['show_every']}")
    if not (values["sim_timeout"] > 0 and math.isfinite(values["sim_timeout"])):
        raise UsageError(f"sim_timeout must be a positive number of seconds, got {values['sim_timeout']}")
    overrides = {k: values[k] for k in ("task", "condition", "seed", "iterations", "threads")}
    config = load_run_config(values["config"] or None, overrides)
    backend = values["backend"]
    if backend == "graph":
        differs = world_differences(config)
        if differs:
            raise UsageError(f"backend graph: the sim runs the task's default world, but the config sets "
                             f"world.{differs[0]}; only trial_steps and trials_per_evaluation may differ")
    out = values["out"]
    if out:
        out = Path(out)
    else:
        suffix = "-graph" if backend == "graph" else ""
        out = Path("runs") / (run_name(config.task, config.condition, config.seed) + suffix)
    if out.is_dir() and (out / "config.yaml").exists():
        marked = (out / GRAPH_MARKER).exists()
        if marked and backend == "fast":
            raise UsageError(f"{out} holds a backend:=graph run (its trials are the sim's sets); resume it with "
                             "backend:=graph or choose another out")
        if not marked and backend == "graph":
            raise UsageError(f"{out} holds a backend:=fast run; resume it with backend:=fast or choose another out")
    teacher = values["teacher"]
    try:
        validate_topic_name(teacher)
    except InvalidTopicNameException:
        raise UsageError(f"teacher must be a topic name, got {shown(teacher)}") from None
    return LearnerSettings(config, out, bool(values["use_external_sim"]), teacher, int(values["show_every"]), backend,
                           float(values["sim_timeout"]), bool(values["exit_when_done"]), bool(values["force"]),
                           int(values["interrupt_status"]))


def world_differences(config: Any) -> list[str]:
    """The world keys in which ``config`` differs from the sim's world (trial length and count aside)."""
    from led_ros.tasks import get_task

    default = get_task(config.task).world()
    world = dataclasses.replace(config.world, trial_steps=default.trial_steps,
                                trials_per_evaluation=default.trials_per_evaluation)
    return [f.name for f in dataclasses.fields(world) if getattr(world, f.name) != getattr(default, f.name)]


def progress_values(record: Any) -> dict[str, float]:
    """An IterationRecord's PROGRESS_FIELDS as float64 values, by name (NaN where a condition has
    no value, as E's S_d): what ``training/<field>`` and ``training/progress`` carry."""
    return {name: float(getattr(record, name)) for name in PROGRESS_FIELDS}


def progress_msg(record: Any) -> Float64MultiArray:
    """The ``training/progress`` message of an IterationRecord: its PROGRESS_FIELDS, in that order,
    as one float64 array (NaN where a condition has no value, as E's S_d), which rqt_plot,
    PlotJuggler and Foxglove plot element by element and ``ros2 topic echo`` prints in full."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=PROGRESS_LABEL, size=len(PROGRESS_FIELDS), stride=len(PROGRESS_FIELDS))]
    msg.data = list(progress_values(record).values())
    return msg


def train_with_graph(config: Any, out: Path, *, backend: str, client: Any, log: Callable[[str], None],
                     warn: Callable[[str], None], on_iteration: Callable | None = None,
                     on_evaluate: Callable | None = None, force: bool = False,
                     reporter: Reporter | None = None) -> dict:
    """``led_ros.core.training.train``, with the fitness evaluations on the graph if ``backend`` is graph.

    ``client``: a ``graph_episodes.EpisodeClient`` (used by backend graph only); ``on_evaluate``:
    see ``graph_episodes.GraphEngine``; ``force``: as ``train``'s; ``reporter``, if given, is told
    each evaluation, learning run and graph episode (``Reporter``).
    """
    from led_ros.core.training import train
    from led_ros.nodes.graph_episodes import graph_task
    from led_ros.tasks import tasks_wrapped

    # A checkpoint after every iteration: the learner's stop ends the training thread wherever it
    # is, so nothing is saved at the stop (``train``'s checkpoint_seconds).
    def observed(task: Any) -> Any:
        return task if reporter is None else reporter.wrap(task)

    if backend == "fast":
        with tasks_wrapped(observed):
            return train(config, out, log=log, on_iteration=on_iteration, checkpoint_seconds=0.0, warn=warn,
                         force=force)

    def mark(run: Path) -> None:
        (run / GRAPH_MARKER).write_text("This run's fitness evaluations ran through the node graph "
                                        "(learner backend:=graph), on the sim's trial sets.\n")

    on_episode = None if reporter is None else reporter.episode
    with tasks_wrapped(lambda task: observed(graph_task(task, client, on_evaluate, on_episode))):
        return train(config, out, log=log, on_iteration=on_iteration, on_create=mark, checkpoint_seconds=0.0,
                     warn=warn, force=force)


TOPIC_STATUS = "training/status"
REPORT_SECONDS = 15.0  # s of wall time between two reports of the same phase of graph episodes


def kernels_cached(task: str) -> bool:
    """Whether numba's on-disk cache holds ``task``'s fast-engine kernels (led_ros keys the cache
    directory by its sources: ``led_ros._key_numba_cache_by_source``); False means the first
    evaluation compiles them, about a minute of CPU."""
    import os

    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache:
        return True  # numba's default places: nothing to go by, so nothing is said
    return any(Path(cache).glob(f"{task}_*/fast_engine.*.nbi"))


def duration_text(seconds: float) -> str:
    """A wall-clock duration to read at a glance: 45 s, 12 min, 3.2 h, 2.5 days."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


class Reporter:
    """Says what the training does, as each phase starts: one log line, and a
    ``training/status`` message (diagnostic_msgs/DiagnosticArray, latched).

    The phases: compiling the numba kernels (a cold cache), choosing the initial individual (E and
    E&D: the best of ``xnes.initial_candidates`` random networks), each iteration, choosing the
    controller.  With ``backend:=graph`` every episode is counted (``episode``): the phase is
    reported after its first episode and every REPORT_SECONDS, with the measured episodes per
    second and the time left, and after the first iteration the whole run's expected time.  With
    the fast backend an iteration takes a fraction of a second and only the first is announced.
    """

    def __init__(self, config: Any, backend: str, log: Callable[[str], None], publish: Callable[[Any], None],
                 done: int = 0) -> None:
        self.config, self.graph = config, backend == "graph"
        self.log, self.publish = log, publish
        self.done = done  # iterations finished
        self.resumed = done > 0
        self.phase, self.text = "starting", "starting"
        self.announced = 0  # the last iteration announced
        self.phase_total = self.phase_done = 0  # episodes of the phase (graph)
        self.episodes = 0  # graph episodes so far, in this session
        self.first_episode_at: float | None = None  # monotonic time the first graph phase began
        self.last_report = 0.0
        self.iteration_episodes: list[int] = []  # episodes of each iteration finished in this session
        self._at_iteration_start = 0

    # --- what the training calls ----------------------------------------------------------------

    def starting(self, compiling: bool) -> None:
        if compiling:
            self._phase("compiling", "compiling the numba kernels before the first evaluation: no cached copy "
                                     "yet, so this takes about a minute (more on a loaded machine); later runs "
                                     "load them in seconds")

    def wrap(self, task: Any) -> Any:
        """``task`` with its engine observed (``tasks_wrapped``); its results are the engine's."""
        return dataclasses.replace(task, engine=_ObservedEngine(task.engine, self))

    def evaluating(self, networks: int, trials: int) -> None:
        c = self.config
        if (self.done == 0 and not self.resumed and self.announced == 0 and networks == c.xnes.initial_candidates
                and condition_spec(c.condition).starts_from_candidates):
            self._begin("initial", f"choosing the initial individual: the best of {networks} random candidates "
                                   f"on {trials} trials", networks * trials)
        elif self.done >= c.iterations:
            self._begin("selection", f"choosing the controller: {networks} networks on {trials} held-out trials",
                        networks * trials)
        else:
            self._iteration(f"{networks} sample{'s' if networks != 1 else ''} on {trials} trials", networks * trials)

    def learning(self, trials: int) -> None:
        self._iteration(f"demonstration learning on {trials} trials", trials)

    def episode(self) -> None:
        """One graph episode done."""
        self.episodes += 1
        self.phase_done += 1
        now = time.monotonic()
        if self.phase_done == 1 or now - self.last_report >= REPORT_SECONDS:
            self._report(now)

    def iteration_done(self, record: Any) -> None:
        self.done = record.iteration
        if self.graph:
            self.iteration_episodes.append(self.episodes - self._at_iteration_start)
            if len(self.iteration_episodes) == 1 and self.done < self.config.iterations:
                rate = self.rate()
                per = self.iteration_episodes[0]
                rest = per * (self.config.iterations - self.done) + self.selection_episodes()
                left = self.config.iterations - self.done
                plural = "s" if left != 1 else ""
                self.log(f"expected: {duration_text(rest / rate)} more for the {left} iteration{plural}"
                         f" left ({per} episodes each, as iteration {self.done}) and the choice of the controller, "
                         f"at the measured {rate:.2f} episodes/s")
        self.publish(self.status_msg())

    def finished(self, text: str) -> None:
        """The training is done (``text`` says how): the last status, not logged again."""
        self.done, self.phase, self.text = self.config.iterations, "done", text
        self.publish(self.status_msg())

    # --- measures -------------------------------------------------------------------------------

    def rate(self) -> float:
        """Graph episodes per second of wall time in this session (0 before the first)."""
        if not self.episodes or self.first_episode_at is None:
            return 0.0
        return self.episodes / max(time.monotonic() - self.first_episode_at, 1e-9)

    def selection_episodes(self) -> int:
        selection = self.config.selection
        return (min(selection.candidates, self.config.iterations) + 1) * selection.trials

    def seconds_left(self) -> float:
        rate = self.rate()
        return (self.phase_total - self.phase_done) / rate if rate > 0 else math.nan

    def status_msg(self) -> Any:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        values = {"phase": self.phase, "iteration": self.done, "iterations": self.config.iterations,
                  "backend": "graph" if self.graph else "fast"}
        if self.graph:
            values.update(phase_episodes_done=self.phase_done, phase_episodes=self.phase_total,
                          episodes_per_second=self.rate(), phase_seconds_left=self.seconds_left())
        msg = DiagnosticArray()
        msg.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name="training", message=self.text,
                                       values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])]
        return msg

    # --- phases ---------------------------------------------------------------------------------

    def _iteration(self, what: str, episodes: int) -> None:
        k = self.done + 1
        if not self.graph:  # a fraction of a second each: the first of this session is announced
            if self.announced == 0:
                self.announced = k
                self._phase("iteration", f"iterations {k} to {self.config.iterations}: one line as each ends")
            return
        if k != self.announced:
            self.announced = k
            self._at_iteration_start = self.episodes
            self._begin("iteration", f"iteration {k} of {self.config.iterations}: {what}", episodes)
        else:  # another part of the same iteration (E&D: learning, then the samples)
            self._begin("iteration", f"iteration {k} of {self.config.iterations}: {what}", episodes)

    def _begin(self, phase: str, text: str, episodes: int) -> None:
        if not self.graph:
            self._phase(phase, text)
            return
        if self.first_episode_at is None:
            self.first_episode_at = time.monotonic()
        self.phase_total, self.phase_done = episodes, 0
        rate = self.rate()
        expected = (f", about {duration_text(episodes / rate)} at the measured {rate:.2f} episodes/s" if rate
                    else "; the time it takes follows from the first episode's")
        self._phase(phase, f"{text} ({episodes} episode{'s' if episodes != 1 else ''} through the sim{expected})")

    def _phase(self, phase: str, text: str) -> None:
        self.phase, self.text = phase, text
        self.log(text)
        self.last_report = time.monotonic()
        self.publish(self.status_msg())

    def _report(self, now: float) -> None:
        self.last_report = now
        left = self.seconds_left()
        self.text = (f"{self.phase_text()}: {self.phase_done} of {self.phase_total} episodes, "
                     f"{self.rate():.2f} episodes/s, about {duration_text(left)} left")
        self.log(self.text)
        self.publish(self.status_msg())

    def phase_text(self) -> str:
        if self.phase == "initial":
            return "choosing the initial individual"
        if self.phase == "selection":
            return "choosing the controller"
        return f"iteration {self.done + 1} of {self.config.iterations}"


class _ObservedEngine:
    """A task's engine (fast or graph) whose evaluations and learning runs are told to a Reporter
    first; every result is the engine's own (the training's numbers do not change)."""

    def __init__(self, engine: Any, reporter: Reporter) -> None:
        self._engine, self._reporter = engine, reporter

    def __getattr__(self, name: str) -> Any:
        return getattr(self._engine, name)

    def evaluate_with_steps(self, params: np.ndarray, trials: Any) -> Any:
        self._reporter.evaluating(int(np.shape(params)[0]) if np.ndim(params) == 2 else 1, len(trials))
        return self._engine.evaluate_with_steps(params, trials)

    def train_online(self, params: np.ndarray, trials: Any, *args: Any, **kwargs: Any) -> Any:
        self._reporter.learning(len(trials))
        return self._engine.train_online(params, trials, *args, **kwargs)

    def batch_updates(self, params: np.ndarray, trials: Any, *args: Any, **kwargs: Any) -> Any:
        self._reporter.learning(len(trials))
        return self._engine.batch_updates(params, trials, *args, **kwargs)


class LearnerNode(Node):
    """Parameters in, progress out; owns the episode client that drives the sim (UsageError for bad
    parameters)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("learner", **kwargs)
        ranges = {"seed": IntegerRange(from_value=UNSET_NUMBER, to_value=MAX_SEED, step=1),
                  "iterations": IntegerRange(from_value=UNSET_NUMBER, to_value=MAX_COUNT, step=1),
                  "threads": IntegerRange(from_value=UNSET_NUMBER, to_value=1024, step=1),
                  "show_every": IntegerRange(from_value=0, to_value=MAX_COUNT, step=1),
                  "interrupt_status": IntegerRange(from_value=0, to_value=255, step=1)}
        declare_parameters(self, PARAMETERS, read_only=PARAMETERS, ranges=ranges)
        values = {name: self.get_parameter(name).value for name in PARAMETERS}
        unset = {"task": UNSET_STRING, "condition": UNSET_STRING, "seed": UNSET_NUMBER, "iterations": UNSET_NUMBER,
                 "threads": UNSET_NUMBER}
        values.update({name: None for name, marker in unset.items() if values[name] == marker})
        self.settings = settings_from_values(values)
        # One topic per value first: rqt_plot, PlotJuggler and Foxglove name a series by its topic
        # and field (/training/best/data), never by a MultiArrayDimension label.  Each keeps its
        # history, so a plotter started late still draws the whole curve.
        history = qos.profile(m.TopicQos(reliable=True, transient_local=True, depth=PROGRESS_HISTORY))
        self.value_pubs = {name: self.create_publisher(Float64, progress_topic(name), history)
                           for name in PROGRESS_FIELDS}
        self.progress_pub = self.create_publisher(Float64MultiArray, TOPIC_PROGRESS, qos.LATCHED)
        self.status_pub = self.create_publisher(DiagnosticArray, TOPIC_STATUS, qos.LATCHED)
        self.client = EpisodeClient(self, teacher=self.settings.teacher, timeout=self.settings.sim_timeout)

    def publish_progress(self, record: Any) -> None:
        """Publish an iteration's values on ``training/<field>``, then the row on ``training/progress``."""
        for name, value in progress_values(record).items():
            self.value_pubs[name].publish(Float64(data=value))
        self.progress_pub.publish(progress_msg(record))


class _Training:
    """The training thread: waits for the sim, trains, shows episodes; keeps what to report at exit.

    ``wake``: called when the thread ends, so the main thread's spin returns at once (the
    executor's ``wake``).
    """

    def __init__(self, node: Any, wake: Callable[[], None]) -> None:
        self.node = node
        self.wake = wake
        self.settings: LearnerSettings = node.settings
        self.log = node.get_logger()
        self.status: int | None = None  # set when the thread ends
        self.finished = 0  # the last iteration whose checkpoint is written
        self.phase = "starting"
        self.best: tuple[int, float, np.ndarray] | None = None  # best so far: iteration, fitness, params
        self.reporter: Reporter | None = None
        self.thread = threading.Thread(target=self._run, name="training", daemon=True)

    # --- the thread ---------------------------------------------------------------------------

    def _run(self) -> None:
        s = self.settings
        try:
            self.phase = "waiting for the sim"
            wait = max(s.sim_timeout, STARTUP_WAIT)  # discovering another process can take seconds
            if not self.node.client.wait_for_sim(wait):
                raise SimUnavailable(f"its reset service {self.node.resolve_service_name('reset')} and topics did "
                                     f"not appear within {wait:g} s (start one with `ros2 run led_ros sim`, or "
                                     "set use_external_sim:=false)")
            self._load_best_so_far()
            self.phase = "training"
            self.reporter = Reporter(s.config, s.backend, self.log.info, self.node.status_pub.publish, self.finished)
            if not (s.out / "summary.json").exists():
                self.reporter.starting(compiling=s.backend == "fast" and not kernels_cached(s.config.task))
            summary = train_with_graph(s.config, s.out, backend=s.backend, client=self.node.client,
                                       log=self.log.info, warn=self.log.warning,
                                       on_iteration=self._on_iteration, force=s.force, reporter=self.reporter)
            self.finished = s.config.iterations
            if s.show_every:
                self._show_final()
            done = (f"training done: best controller {s.out / 'best.npz'} scores "
                    f"{summary['best_fitness']:.3f} on {summary['best_fitness_trials']} held-out trials")
            self.log.info(done + ("" if s.exit_when_done else "; the graph stays up until Ctrl-C"))
            self.reporter.finished(done)
            self.status = 0
        except UsageError as exc:
            self.log.error(str(exc))
            self.status = 2
        except SimUnavailable as exc:
            if self.phase == "waiting for the sim":
                what = "found no sim"
            else:
                what = f"the sim stopped answering while {self.phase}"
            self.log.error(f"{what}: {exc}; {self._kept()}")
            self.status = 1
        except Exception as exc:  # noqa: BLE001 (reported, with the traceback, and exit 1)
            if self.node.context.ok():
                traceback.print_exc()
                self.log.error(f"training failed while {self.phase}: {type(exc).__name__}: {exc}; {self._kept()}")
            self.status = 1
        finally:
            if self.node.context.ok():
                self.wake()

    def _kept(self) -> str:
        s = self.settings
        if (s.out / "summary.json").exists():
            return f"the run in {s.out} is complete"
        if not (s.out / "checkpoint.npz").exists():
            return "no checkpoint was written"
        return (f"the checkpoint after iteration {self.finished} of {s.config.iterations} is kept in {s.out}: "
                "start again with the same out to resume")

    def _load_best_so_far(self) -> None:
        """On resume, the best network of the iterations done (from the checkpoint's archive)."""
        checkpoint = self.settings.out / "checkpoint.npz"
        if not checkpoint.exists():
            return
        try:
            with np.load(checkpoint, allow_pickle=False) as data:
                rows, archive = data["rows"], data["archive"]
        except Exception:  # noqa: BLE001 (train() reports a checkpoint it cannot use)
            return
        if len(rows):
            k = int(np.argmax(rows[:, 1]))
            self.best = (int(rows[k, 0]), float(rows[k, 1]), np.array(archive[k]))
            self.finished = len(rows)

    def _on_iteration(self, record: Any, best_params: np.ndarray) -> None:
        self.finished = record.iteration
        self.node.publish_progress(record)
        assert self.reporter is not None  # set before the training that calls this starts
        self.reporter.iteration_done(record)
        if self.best is None or record.best > self.best[1]:
            self.best = (record.iteration, float(record.best), np.array(best_params, dtype=np.float64))
        every = self.settings.show_every
        if every and record.iteration % every == 0:
            iteration, fitness, params = self.best
            self._show(params, f"after iteration {record.iteration}",
                       f"the best so far (iteration {iteration}, training fitness {fitness:.3f})")

    def _show_final(self) -> None:
        from led_ros.core.controller import load_controller

        best = load_controller(self.settings.out / "best.npz")
        self._show(best.params, "after the training", f"the chosen controller (held-out fitness "
                                                      f"{best.selection_fitness:.3f})")

    def _show(self, params: np.ndarray, when: str, what: str) -> None:
        from led_ros.core.network import NetworkShape

        config = self.settings.config
        world = config.world
        shape = NetworkShape(world.network_inputs, config.hidden, 2)
        self.phase = f"running the visible episode {when}"
        result = self.node.client.run(params, shape, world, config.seed, 0, config.task)
        self.log.info(f"visible episode {when}, {what}: fitness {result.fitness:g} on trial 0 of set "
                      f"({config.seed},), {result.steps} steps in {result.seconds:.2f} s "
                      f"({result.steps_per_second:.0f} steps/s)")
        self.phase = "training"


HELP_PARAMETERS = "parameters:\n" + "\n".join(
    f"  {name} (default {default!r}): {text}"
    for name, (default, text) in PARAMETERS.items())


def main(args: Sequence[str] | None = None) -> int:
    """``ros2 run led_ros learner``: see the module docstring for what it does and its exit status."""
    import argparse

    argv = list(sys.argv if args is None else args)
    apply_loopback_default()
    import rclpy
    from rclpy.logging import LoggingSeverity

    parser = argparse.ArgumentParser(
        prog="learner", description=__doc__.split("\n\n")[0], epilog=HELP_PARAMETERS,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage="learner [-h] [--ros-args [-p NAME:=VALUE] [--params-file FILE] [-r FROM:=TO] ...]")
    parser.parse_args(non_ros_args(argv, "learner")[1:])

    # SIGINT and SIGTERM set a flag that the main loop checks (led_ros.nodes._ros): the context
    # stays valid, so the interruption is logged (to /rosout too) before the teardown.
    stop = init(argv)
    logger = rclpy.logging.get_logger("learner")
    nodes: list = []
    status = 0
    training: _Training | None = None
    executor = None
    # The exit status of a stop before the training is done (interrupt_status; its default until
    # the parameters are read).
    interrupt = int(PARAMETERS["interrupt_status"][0])
    try:
        executor = make_executor()
        learner = LearnerNode()
        nodes.append(learner)
        settings = learner.settings
        interrupt = settings.interrupt_status
        if not settings.use_external_sim:
            from led_ros.nodes.demonstrator import DemonstratorNode
            from led_ros.nodes.sim import SimNode

            config = settings.config
            # This process's -p overrides (the learner's) reach these nodes too: not refused there.
            sim = SimNode(refuse_unknown_parameters=False, announce=False, parameter_overrides=[
                Parameter("task", value=config.task), Parameter("autostart", value=False),
                Parameter("trial_seed", value=int(config.seed)), Parameter("trial_index", value=0),
                Parameter("trial_steps", value=int(config.world.trial_steps))])
            nodes.append(sim)
            if settings.backend == "graph":  # two lines per episode otherwise
                sim.get_logger().set_level(LoggingSeverity.WARN)
            nodes.append(DemonstratorNode(refuse_unknown_parameters=False, parameter_overrides=[
                Parameter("task", value=config.task), Parameter("use_sim_time", value=False)]))
            differs = world_differences(config)
            if differs and settings.show_every:
                learner.get_logger().warn(f"visible episodes run in the sim's default world; the config's differs "
                                          f"in world.{', world.'.join(differs)}")
        for node in nodes:
            executor.add_node(node)
        training = _Training(learner, executor.wake)
        training.thread.start()
        spin_until(executor, stop, lambda: training.status is not None
                   and (training.status != 0 or settings.exit_when_done))
        status = training.status if training.status is not None else interrupt
    except UsageError as exc:
        logger.error(str(exc))
        status = 2
    if stop.requested and status not in (1, 2):
        # An interrupted training exits with interrupt_status: 0 by default, as a ROS node ends on
        # Ctrl-C (ros2 launch reports any other status as an error), or 130 as led-ros train does,
        # so that a script (train.sh) can tell it from a finished one.  A learner whose training is
        # done ends normally.
        if training is None or training.status is None:
            status = interrupt
            if training is not None:
                logger.info(f"interrupted while {training.phase}: {training._kept()}")
        else:
            status = 0
    torn_down = tear_down(nodes, status, executor)
    return finish(status, args, torn_down)


if __name__ == "__main__":
    raise SystemExit(main())
