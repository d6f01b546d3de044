"""The ``led-ros`` command line: train, evaluate and bench.

Bad input (an unknown choice, a non-positive count, a missing or corrupt file, an unknown config
key) is reported as one line on stderr with exit status 2, before anything is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

from led_ros.config import CONDITIONS, TASKS, load_run_config
from led_ros.evaluation import PROTOCOLS
from led_ros.errors import UsageError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """argparse, but errors are one line and raise UsageError instead of printing usage."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return value


def _build_parser() -> _Parser:
    parser = _Parser(prog="led-ros", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    train = sub.add_parser("train", help="train a controller and write its run directory")
    train.add_argument("--task", choices=TASKS)
    train.add_argument("--condition", choices=CONDITIONS)
    train.add_argument("--seed", type=_seed)
    train.add_argument("--iterations", type=_positive)
    train.add_argument("--threads", type=_positive, help="numba threads for evaluation (default 1)")
    train.add_argument("--config", type=Path, help="YAML file of RunConfig keys")
    train.add_argument("--out", type=Path, help="run directory (default runs/<task>-<condition>-seed<N>)")
    train.add_argument("--quiet", action="store_true", help="no per-iteration progress lines")

    evaluate = sub.add_parser("evaluate", help="score a controller or the demonstrator")
    evaluate.add_argument("--task", choices=TASKS, default="exploration")
    evaluate.add_argument("--controller", required=True, help="'demonstrator' or a best.npz path")
    evaluate.add_argument("--trials", type=_positive,
                          help="number of trials (default 100 random, 180 systematic)")
    evaluate.add_argument("--protocol", choices=PROTOCOLS, default="random",
                          help="random trials, or the paper's systematic post-evaluation (positioning)")
    evaluate.add_argument("--seed", type=_seed, default=0)
    evaluate.add_argument("--engine", choices=("fast", "pymunk"), default="fast")
    evaluate.add_argument("--json", action="store_true", help="print JSON with per-trial values")

    bench = sub.add_parser("bench", help="robot-steps per second of the engines")
    bench.add_argument("--seconds", type=float, default=2.0, help="minimum timing per figure")
    bench.add_argument("--json", action="store_true")
    return parser


def _train(args: argparse.Namespace) -> int:
    from led_ros.core.training import train

    overrides = {"task": args.task, "condition": args.condition, "seed": args.seed,
                 "iterations": args.iterations, "threads": args.threads}
    config = load_run_config(args.config, overrides)
    out = args.out or Path("runs") / f"{config.task}-{config.condition}-seed{config.seed}"
    log = (lambda _line: None) if args.quiet else (lambda line: print(line, flush=True))
    summary = train(config, out, log=log)
    if args.quiet:
        print(json.dumps(summary))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from led_ros.evaluation import evaluate_controller

    result = evaluate_controller(args.task, args.controller, args.trials, args.seed, args.engine, args.protocol)
    if args.json:
        print(json.dumps(result))
    else:
        s = result["summary"]
        print(f"{result['controller']} on {result['trials']} {args.protocol} {args.task} trials (seed {args.seed}, "
              f"{args.engine} engine): mean {s['mean']:.3f}  median {s['median']:.3f}  "
              f"quartiles {s['q1']:.3f} .. {s['q3']:.3f}  min {s['min']:.3f}  max {s['max']:.3f}  "
              f"action difference from the demonstrator {result['action_difference']:.4f}")
        if "demonstrator_random_500" in result:
            print(f"the demonstrator scores {result['demonstrator_random_500']:.3f} over "
                  f"500 random trials (seed {args.seed}; the paper reports 0.79)")
    return 0


def _bench(args: argparse.Namespace) -> int:
    if not args.seconds > 0:
        raise UsageError(f"--seconds must be > 0, got {args.seconds}")
    from led_ros.bench import run_bench

    report = run_bench(args.seconds)
    if args.json:
        print(json.dumps(report))
    else:
        for line in report["lines"]:
            print(line)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    commands = {"train": _train, "evaluate": _evaluate, "bench": _bench}
    try:
        args = _build_parser().parse_args(argv)
        return commands[args.command](args)
    except UsageError as exc:
        print(f"led-ros: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("led-ros: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
