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
* **Progress.**  Each iteration is published on ``training/progress`` (std_msgs/Float64MultiArray:
  the PROGRESS_FIELDS, the row progress.csv gets, in that order; ``progress_msg``) and logged as the
  line ``led-ros train`` prints.

The training runs in a thread of its own; the main thread spins one executor
(``_ros.make_executor``) with the learner, sim and demonstrator nodes (a MultiThreadedExecutor
makes a lockstep step 2.7 times slower than a SingleThreadedExecutor), so while an episode runs
the whole lockstep loop turns in that one thread and the training thread sleeps until the sim's
result arrives.

Exit status, as ``led-ros train``'s: 0 when the training is done (with ``exit_when_done``; and
after SIGINT or SIGTERM once it is done and the graph was kept up); 130 after SIGINT or SIGTERM
during the training, which stop it at once, mid-iteration too: the checkpoint of the last finished
iteration stays valid and the same command resumes from it.  1 if the sim or the teacher stops
answering (one log line; the checkpoint is kept).  2 for bad parameters: one log line, before
anything is written.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from rcl_interfaces.msg import IntegerRange
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.validate_topic_name import validate_topic_name
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from led_ros.config import MAX_COUNT, MAX_SEED
from led_ros.core.training import GRAPH_RUN_FILE
from led_ros.errors import UsageError, shown
from led_ros import messages as m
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

__all__ = ["LearnerNode", "LearnerSettings", "PROGRESS_FIELDS", "main", "progress_msg", "settings_from_values",
           "train_with_graph"]

BACKENDS = ("fast", "graph")
TOPIC_PROGRESS = "training/progress"
PROGRESS_FIELDS = ("iteration", "best", "mean", "special", "demo_mse", "eval_steps", "demo_steps")
PROGRESS_LABEL = " ".join(PROGRESS_FIELDS)  # the layout's one dimension names its elements
GRAPH_MARKER = GRAPH_RUN_FILE  # in the out directory of a backend:=graph run
INTERRUPTED = 130  # exit status of an interrupted training (128 + SIGINT)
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
    "config": ("", "a shipped config by name (positioning) or a YAML file of RunConfig keys by path, as "
                   "led-ros train --config (a relative path: the working directory's, else the package's)"),
    "out": ("", "run directory (default runs/<task>-<condition>-seed<N>, with -graph for backend graph)"),
    "use_external_sim": (False, "bool: use the sim already on the graph instead of starting sim and "
                                "demonstrator in this process"),
    "show_every": (10, "int >= 0: a visible episode of the best network every N iterations; 0 = none"),
    "backend": ("fast", "fast (fitness and demonstration learning in the fast engine) or graph (every fitness "
                        "and demonstration-learning episode through the sim)"),
    "teacher": (m.TOPIC_TEACHING, "topic of the teaching inputs (geometry_msgs/TwistStamped) that backend graph "
                                  "learns from; the built-in demonstrator node publishes teaching_input"),
    "sim_timeout": (10.0, "s > 0 of wall time: the longest wait for the sim (a service answer, the next "
                          "lockstep observation; at start-up, for its reset service, at least 10 s)"),
    "exit_when_done": (False, "bool: exit once the training is done; false keeps the graph up until Ctrl-C"),
    "force": (False, "bool: train into an out directory that is not this run's, replacing only the files led_ros "
                     "writes there (as led-ros train --force)"),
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
        out = Path("runs") / f"{config.task}-{config.condition}-seed{config.seed}{suffix}"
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
                           float(values["sim_timeout"]), bool(values["exit_when_done"]), bool(values["force"]))


def world_differences(config: Any) -> list[str]:
    """The world keys in which ``config`` differs from the sim's world (trial length and count aside)."""
    from led_ros.tasks import get_task

    default = get_task(config.task).world()
    world = dataclasses.replace(config.world, trial_steps=default.trial_steps,
                                trials_per_evaluation=default.trials_per_evaluation)
    return [f.name for f in dataclasses.fields(world) if getattr(world, f.name) != getattr(default, f.name)]


def progress_msg(record: Any) -> Float64MultiArray:
    """The ``training/progress`` message of an IterationRecord: its PROGRESS_FIELDS, in that order,
    as one float64 array (NaN where a condition has no value, as E's S_d), which rqt_plot,
    PlotJuggler and Foxglove plot element by element and ``ros2 topic echo`` prints in full."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=PROGRESS_LABEL, size=len(PROGRESS_FIELDS), stride=len(PROGRESS_FIELDS))]
    msg.data = [float(getattr(record, name)) for name in PROGRESS_FIELDS]
    return msg


def train_with_graph(config: Any, out: Path, *, backend: str, client: Any, log: Callable[[str], None],
                     warn: Callable[[str], None], on_iteration: Callable | None = None,
                     on_evaluate: Callable | None = None, force: bool = False) -> dict:
    """``led_ros.core.training.train``, with the fitness evaluations on the graph if ``backend`` is graph.

    ``client``: a ``graph_episodes.EpisodeClient`` (used by backend graph only); ``on_evaluate``:
    see ``graph_episodes.GraphEngine``; ``force``: as ``train``'s.
    """
    from led_ros.core.training import train
    from led_ros.nodes.graph_episodes import graph_task
    from led_ros.tasks import tasks_wrapped

    # A checkpoint after every iteration: the learner's stop ends the training thread wherever it
    # is, so nothing is saved at the stop (``train``'s checkpoint_seconds).
    if backend == "fast":
        return train(config, out, log=log, on_iteration=on_iteration, checkpoint_seconds=0.0, warn=warn, force=force)

    def mark(run: Path) -> None:
        (run / GRAPH_MARKER).write_text("This run's fitness evaluations ran through the node graph "
                                        "(learner backend:=graph), on the sim's trial sets.\n")

    with tasks_wrapped(lambda task: graph_task(task, client, on_evaluate)):
        return train(config, out, log=log, on_iteration=on_iteration, on_create=mark, checkpoint_seconds=0.0,
                     warn=warn, force=force)


class LearnerNode(Node):
    """Parameters in, progress out; owns the episode client that drives the sim (UsageError for bad
    parameters)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("learner", **kwargs)
        ranges = {"seed": IntegerRange(from_value=UNSET_NUMBER, to_value=MAX_SEED, step=1),
                  "iterations": IntegerRange(from_value=UNSET_NUMBER, to_value=MAX_COUNT, step=1),
                  "threads": IntegerRange(from_value=UNSET_NUMBER, to_value=1024, step=1),
                  "show_every": IntegerRange(from_value=0, to_value=MAX_COUNT, step=1)}
        declare_parameters(self, PARAMETERS, read_only=PARAMETERS, ranges=ranges)
        values = {name: self.get_parameter(name).value for name in PARAMETERS}
        unset = {"task": UNSET_STRING, "condition": UNSET_STRING, "seed": UNSET_NUMBER, "iterations": UNSET_NUMBER,
                 "threads": UNSET_NUMBER}
        values.update({name: None for name, marker in unset.items() if values[name] == marker})
        self.settings = settings_from_values(values)
        self.progress_pub = self.create_publisher(Float64MultiArray, TOPIC_PROGRESS, qos.LATCHED)
        self.client = EpisodeClient(self, teacher=self.settings.teacher, timeout=self.settings.sim_timeout)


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
            summary = train_with_graph(s.config, s.out, backend=s.backend, client=self.node.client,
                                       log=self.log.info, warn=self.log.warning,
                                       on_iteration=self._on_iteration, force=s.force)
            self.finished = s.config.iterations
            if s.show_every:
                self._show_final()
            self.log.info(f"training done: best controller {s.out / 'best.npz'} scores "
                          f"{summary['best_fitness']:.3f} on {summary['best_fitness_trials']} held-out trials"
                          + ("" if s.exit_when_done else "; the graph stays up until Ctrl-C"))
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
        self.node.progress_pub.publish(progress_msg(record))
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
    try:
        executor = make_executor()
        learner = LearnerNode()
        nodes.append(learner)
        settings = learner.settings
        if not settings.use_external_sim:
            from led_ros.nodes.demonstrator import DemonstratorNode
            from led_ros.nodes.sim import SimNode

            config = settings.config
            # This process's -p overrides (the learner's) reach these nodes too: not refused there.
            sim = SimNode(refuse_unknown_parameters=False, parameter_overrides=[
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
        status = training.status if training.status is not None else INTERRUPTED
    except UsageError as exc:
        logger.error(str(exc))
        status = 2
    if stop.requested and status not in (1, 2):
        # An interrupted training exits 130 as led-ros train does, so a script can tell it from a
        # finished one; a learner whose training is done ends normally.
        if training is None or training.status is None:
            status = INTERRUPTED
            if training is not None:
                logger.info(f"interrupted while {training.phase}: {training._kept()}")
        else:
            status = 0
    torn_down = tear_down(nodes, status, executor)
    return finish(status, args, torn_down)


if __name__ == "__main__":
    raise SystemExit(main())
