"""The ``led-ros`` command line: train, evaluate, reproduce, study, calibrate, bench, plot-bag and node.

Bad input (an unknown choice, a non-positive count, a missing or corrupt file, an unknown config
key) is reported as one line on stderr with exit status 2, before anything is written.  Ctrl-C
(SIGINT) or SIGTERM stops a command at once with exit status 130, its run checkpointed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from led_ros.config import CONDITIONS, TASKS, RunConfig, check_seed, load_run_config
from led_ros.errors import UsageError, os_error_line, sigterm_as_interrupt
from led_ros.evaluation import PROTOCOLS
from led_ros.run_profile import PROFILE_ITERATIONS
from led_ros.tasks import DEFAULT_TASK

__all__ = ["main"]

NODES = ("sim", "demonstrator", "policy", "learner", "record", "replay")  # led_ros.nodes.<name>


class _Parser(argparse.ArgumentParser):
    """argparse, but errors are one line and raise UsageError instead of printing usage."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


class _DefaultsFormatter(argparse.HelpFormatter):
    """--help with each option's default, where it has one its help does not already state."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if not action.option_strings or action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return f"{text} (default: %(default)s)".lstrip()


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _replications(text: str) -> tuple[str | None, int]:
    """``N`` (every task) or ``TASK=N`` (one task) of reproduce's --replications."""
    task, _, count = text.rpartition("=")
    if task and task not in TASKS:
        raise argparse.ArgumentTypeError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}")
    return task or None, _positive(count)


def _seed(text: str) -> int:
    try:
        return check_seed(int(text), "a seed")
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer from 0 to 2**63 - 1, got {text!r}") from None
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _campaign_options(parser: argparse.ArgumentParser, out: Path) -> None:
    """The options of the campaign commands, reproduce and study."""
    parser.add_argument("--out", type=Path, default=out)
    parser.add_argument("--quick", action="store_true",
                        help="3 replications of 12 iterations, every output (about a minute)")
    parser.add_argument("--executor", choices=("local", "ray"), default="local")
    parser.add_argument("--jobs", type=_positive, default=2, help="parallel runs (default 2)")
    parser.add_argument("--address", help="Ray cluster address (--executor ray); default: a local Ray")


def _campaign_kwargs(args: argparse.Namespace) -> dict:
    if args.address and args.executor != "ray":
        raise UsageError("--address needs --executor ray")
    return {"quick": args.quick, "executor": args.executor, "workers": args.jobs, "address": args.address,
            "log": _print}


def _build_parser() -> _Parser:
    parser = _Parser(prog="led-ros", description=__doc__.splitlines()[0].replace("``", ""))
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    train = sub.add_parser("train", help="train a controller and write its run directory")
    defaults = RunConfig()
    train.add_argument("--task", choices=TASKS, help=f"default: the config file's, else {defaults.task}")
    train.add_argument("--condition", choices=CONDITIONS, help=f"default: the config file's, else {defaults.condition}")
    train.add_argument("--seed", type=_seed, help=f"default: the config file's, else {defaults.seed}")
    train.add_argument("--iterations", type=_positive, help=f"default: the config file's, else {defaults.iterations}")
    train.add_argument("--threads", type=_positive, help="numba threads for evaluation (default 1)")
    # A str, not a Path: Path("./positioning") drops the "./" that makes it a path (config.is_path).
    train.add_argument("--config", metavar="NAME_OR_PATH",
                       help="a shipped config by name (positioning), or a YAML file of RunConfig keys by path")
    train.add_argument("--out", type=Path, help="run directory (default runs/<task>-<condition>-seed<N>)")
    train.add_argument("--quiet", action="store_true", help="no per-iteration progress lines")
    train.add_argument("--force", action="store_true",
                       help="train into --out even if it is not this run's directory (its run files are replaced)")
    train.add_argument("--demonstrations", type=Path, metavar="DIR_OR_FILE",
                       help="a recording (bag directory or .mcap) whose (observation, teaching_input) pairs, "
                            "or (observation, next cmd_vel) pairs if it holds no teaching_input "
                            "(demonstration.pairing), d-offline and E&D's special sample learn from, instead of "
                            "the built-in demonstrator")
    train.add_argument("--allow-few-pairs", action="store_true",
                       help="learn from a --demonstrations recording even if its pairing yields fewer pairs than "
                            "half its observations (demonstration.allow_few_pairs)")

    evaluate = sub.add_parser("evaluate", help="score a controller or the demonstrator")
    evaluate.add_argument("--task", choices=TASKS,
                          help=f"default: the controller file's own task ({DEFAULT_TASK} for the demonstrator)")
    evaluate.add_argument("--controller", required=True, help="'demonstrator' or a best.npz path")
    evaluate.add_argument("--trials", type=_positive,
                          help="number of trials (default 100 random, 180 systematic)")
    evaluate.add_argument("--protocol", choices=PROTOCOLS, default="random",
                          help="random trials, or the paper's systematic post-evaluation (positioning)")
    evaluate.add_argument("--seed", type=_seed, default=0)
    evaluate.add_argument("--engine", choices=("fast", "pymunk"), default="fast")
    evaluate.add_argument("--json", action="store_true", help="print JSON with per-trial values")
    evaluate.add_argument("--record", type=Path, metavar="DIR",
                          help="also write the episodes as a recording of the node graph (MCAP bag directory)")
    evaluate.add_argument("--force", action="store_true", help="let --record overwrite an existing recording")

    reproduce = sub.add_parser("reproduce", help="run the paper's whole study and write REPORT.md")
    _campaign_options(reproduce, Path("runs/reproduce"))
    reproduce.add_argument("--tasks", nargs="+", choices=TASKS, metavar="TASK",
                           help=f"the tasks to run: any of {', '.join(TASKS)} (default: the paper's)")
    reproduce.add_argument("--replications", type=_replications, nargs="+", metavar="N|TASK=N",
                           help="replications of every task and condition (N), or of one task (TASK=N); default: "
                                "the paper's 10, or 3 with --quick.  Runs are seeds 1..N, so a larger N extends a "
                                "campaign")
    study = sub.add_parser("study", help="run the paper's campaign under several readings and write STUDY.md")
    study.add_argument("spec", type=Path, metavar="SPEC.yaml", help="the study spec (e.g. config/study.yaml)")
    _campaign_options(study, Path("runs/study"))
    calibrate = sub.add_parser("calibrate", help="score the demonstrator under every reading of a task's unstated "
                                                 "details and choose one by the spec's rule (CALIBRATION.md)")
    calibrate.add_argument("spec", type=Path, metavar="SPEC.yaml", help="the calibration spec "
                                                                       "(e.g. config/calibration.yaml)")
    calibrate.add_argument("--out", type=Path, default=Path("runs/calibration"))

    bench = sub.add_parser("bench", help="robot-steps per second of the engines")
    bench.add_argument("--seconds", type=float, default=2.0, help="minimum timing per figure (with --compare: "
                                                                    "per figure and version)")
    what = bench.add_mutually_exclusive_group()
    what.add_argument("--compare", metavar="REV", help="time git revision REV's fast engines and graph lockstep "
                                                       "beside this tree's, interleaved, and print the ratios")
    what.add_argument("--profile-run", nargs=2, metavar=("CONDITION", "TASK"),
                      help="run one short campaign job of CONDITION on TASK and print where its time goes: engine, "
                           "learning pass, optimizer, selection, post-evaluation, I/O")
    bench.add_argument("--iterations", type=_positive,
                       help=f"--profile-run's iterations, each at the paper's budget (default {PROFILE_ITERATIONS})")
    bench.add_argument("--repeats", type=int,
                       help="--compare's turns per figure (default 5; more, shorter turns ride out bursts of load)")
    bench.add_argument("--json", action="store_true")

    plot = sub.add_parser("plot-bag", help="draw a recording's trajectories, arena and objects as a PNG")
    plot.add_argument("file", type=Path, metavar="FILE", help="a bag directory or .mcap file")
    plot.add_argument("--out", type=Path, metavar="PNG", help="output (default <bag>.png beside the bag)")
    plot.add_argument("--namespace", help="the robot's namespace, if the recording holds several robots")

    node = sub.add_parser("node", help="run one of the ROS 2 nodes (as `ros2 run led_ros NAME` does)",
                          description="Run a node of the graph; its own --help lists its parameters.")
    node.add_argument("name", choices=NODES)
    node.add_argument("node_args", nargs=argparse.REMAINDER, metavar="...",
                      help="the node's arguments, e.g. --ros-args -p task:=positioning")
    for command in sub.choices.values():
        command.formatter_class = _DefaultsFormatter
    return parser


def _print(line: str) -> None:
    """Print a progress line; a closed pipe (``| head``) silences the output, never the work."""
    try:
        print(line, flush=True)
    except BrokenPipeError:
        # Point stdout at /dev/null so that later prints, and the interpreter's final flush, are quiet.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _warn(line: str) -> None:
    print(f"led-ros: warning: {line}", file=sys.stderr)


def _train(args: argparse.Namespace) -> int:
    from led_ros.core.training import run_name, train

    overrides = {"task": args.task, "condition": args.condition, "seed": args.seed,
                 "iterations": args.iterations, "threads": args.threads}
    if args.demonstrations is not None:
        overrides["demonstration.recording"] = str(args.demonstrations)
    if args.allow_few_pairs:
        overrides["demonstration.allow_few_pairs"] = True
    config = load_run_config(args.config, overrides)
    out = args.out or Path("runs") / run_name(config.task, config.condition, config.seed)
    log = (lambda _line: None) if args.quiet else _print
    summary = train(config, out, log=log, force=args.force, warn=_warn)  # warnings with --quiet too
    if args.quiet:
        print(json.dumps(summary))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from led_ros.evaluation import evaluate_controller

    if args.force and args.record is None:
        raise UsageError("--force only applies with --record")
    result = evaluate_controller(args.task, args.controller, args.trials, args.seed, args.engine, args.protocol,
                                 record=args.record, force=args.force)
    if args.json:
        print(json.dumps(result))
    else:
        s = result["summary"]
        print(f"{result['controller']} on {result['trials']} {args.protocol} {result['task']} trials "
              f"(seed {args.seed}, {args.engine} engine): mean {s['mean']:.3f}  median {s['median']:.3f}  "
              f"quartiles {s['q1']:.3f} .. {s['q3']:.3f}  min {s['min']:.3f}  max {s['max']:.3f}  "
              f"action difference from the demonstrator {result['action_difference']:.4f}")
        if "demonstrator_random_500" in result:
            print(f"the demonstrator scores {result['demonstrator_random_500']:.3f} over "
                  f"500 random trials (seed {args.seed}; the paper reports 0.79)")
        if "recording" in result:
            print(f"recorded {result['trials']} episodes -> {result['recording']}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from led_ros.reproduce.command import reproduce

    given = args.replications or []
    every = [n for task, n in given if task is None]
    if len(every) > 1:
        raise UsageError("--replications takes one N for every task, and TASK=N for single tasks")
    reproduce(args.out, tasks=args.tasks, replications=every[0] if every else None,
              task_replications={task: n for task, n in given if task is not None}, **_campaign_kwargs(args))
    return 0


def _study(args: argparse.Namespace) -> int:
    from led_ros.reproduce.study import study

    study(args.spec, args.out, **_campaign_kwargs(args))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from led_ros.reproduce.calibration import calibrate

    calibrate(args.spec, args.out, log=_print)
    return 0


def _bench(args: argparse.Namespace) -> int:
    if not 0 < args.seconds < 3600:
        raise UsageError(f"--seconds must be a number of seconds in (0, 3600), got {args.seconds}")
    from led_ros.bench import REPEATS, compare_bench, run_bench

    repeats = REPEATS if args.repeats is None else args.repeats
    if not 1 <= repeats <= 1000:
        raise UsageError(f"--repeats must be in [1, 1000], got {repeats}")
    if args.iterations is not None and args.profile_run is None:
        raise UsageError("--iterations only applies with --profile-run")
    if args.profile_run is not None:
        from led_ros.run_profile import profile_run

        condition, task = args.profile_run
        report = profile_run(condition, task, args.iterations or PROFILE_ITERATIONS)
    else:
        try:
            report = compare_bench(args.compare, args.seconds, repeats) if args.compare else run_bench(args.seconds)
        except RuntimeError as exc:  # a revision that is not one, a worker that failed
            raise UsageError(str(exc)) from None
    if args.json:
        print(json.dumps(report))
    else:
        for line in report["lines"]:
            print(line)
    return 0


def _plot_bag(args: argparse.Namespace) -> int:
    from led_ros.bags.plot import plot_bag

    print(plot_bag(args.file, args.out, namespace=args.namespace, warn=_warn))
    return 0


def _node(args: argparse.Namespace) -> int:
    """The node as its own program: its name as argv[0], its exit status (it never returns here)."""
    import importlib

    module = importlib.import_module(f"led_ros.nodes.{args.name}")
    sys.argv = [args.name, *args.node_args]
    return module.main()


def main(argv: Sequence[str] | None = None) -> int:
    commands = {"train": _train, "evaluate": _evaluate, "reproduce": _reproduce, "study": _study,
                "calibrate": _calibrate, "bench": _bench, "plot-bag": _plot_bag, "node": _node}
    try:
        args = _build_parser().parse_args(argv)
        if args.command == "node":  # a node handles its signals itself, and exits 0 on them
            return commands[args.command](args)
        with sigterm_as_interrupt():
            return commands[args.command](args)
    except UsageError as exc:
        print(f"led-ros: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # mid-run (a full disk): what was written before is whole (atomic writes)
        print(f"led-ros: error: {os_error_line(exc)}", file=sys.stderr)
        return 1
    except BaseException as exc:  # after OSError, which it would swallow as not an interrupt
        if not _interrupted(exc):
            raise
        print("led-ros: interrupted", file=sys.stderr)
        return 130


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` is a stop signal's KeyboardInterrupt, or an error raised from one: a signal
    during the import of rclpy's C extension (the recorder's serializer) comes out as ImportError."""
    cause: BaseException | None = exc
    while cause is not None:
        if isinstance(cause, KeyboardInterrupt):
            return True
        cause = cause.__cause__
    return False


if __name__ == "__main__":
    sys.exit(main())
