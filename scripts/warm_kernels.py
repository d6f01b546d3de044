"""Compile led_ros's numba kernels into the on-disk cache, shared out over processes.

    python scripts/warm_kernels.py [--jobs N]      # N at once (default: one per core, at most 4)

On a machine whose cache is cold (a fresh CI machine) compiling every kernel takes a few minutes
of CPU.  Left to the test suite, each pytest-xdist worker, and each command a test starts, compiles
whatever it meets first, and two of them often compile the same kernel at once.  Run first, this
compiles each kernel once, with the cores working on different parts of the tasks; a warm cache
makes it a few seconds of loading.  It calls every compiled entry point of each task's engines on a trial of a
few steps (a kernel's machine code depends on its argument types, not on the world's numbers).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

PARTS = ("evaluate", "learn", "record")  # a task's kernels in three shares of about equal compile time


def warm(item: tuple[str, str]) -> tuple[str, str, float]:
    """Compile (or load) one part of a task's kernels, ``item`` = (task, part); (task, part, seconds).

    evaluate: the lanes kernels, serial and threaded; learn: the demonstrator's episodes and the
    learning kernels, for either driver; record: rollouts, sensor readings, the pymunk engine and
    the robots stepped one control period at a time (``led_ros.engines.robots``).
    """
    from led_ros.core.network import NetworkShape
    from led_ros.core.patterns import Driver
    from led_ros.tasks import get_task

    started = time.perf_counter()
    task_name, part = item
    task = get_task(task_name)
    world = dataclasses.replace(task.world(), trial_steps=3)
    shape = NetworkShape(world.network_inputs, 2, 2)
    trials = task.make_trials(world, 0, 2)
    params = np.random.default_rng(0).standard_normal((2, shape.n_params))
    engine = task.fast_engine(world, shape)
    if part == "evaluate":  # the serial kernels, then the threaded copies
        engine.evaluate_with_steps(params, trials)
        task.fast_engine(world, shape, threads=2).evaluate_with_steps(params, trials)
    elif part == "learn":
        engine.evaluate_demonstrator(trials)
        for driver in Driver:
            engine.train_online(params[0], trials, 0.1, driver)
            engine.batch_updates(params[0], trials, 0.1, driver)
    else:
        for policy in (None, params[0]):
            rollout = engine.rollout(policy, trials)
        engine.ir_readings(rollout.poses[:, 0], trials.cylinders)
        if hasattr(engine, "demonstrator_actions"):  # the tasks whose demonstrator reads the state
            engine.demonstrator_actions(rollout.poses[:, 0], trials.cylinders)
        task.pymunk_engine_class()(world).evaluate(params[0], shape, trials)
        robots = task.fast_robots(world, 2)  # the step kernel of the Gymnasium environments
        robots.place(np.arange(2), trials)
        robots.advance(np.zeros((2, 2)), np.ones(2, dtype=np.bool_))
    return task_name, part, time.perf_counter() - started


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> None:  # one line, exit 2
            self.exit(2, f"warm_kernels: error: {message}\n")

    parser = Parser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=min(os.cpu_count() or 1, 4),
                        help="processes (default: cores, at most 4)")
    parser.add_argument("--claim", metavar="DIR", help=argparse.SUPPRESS)  # a child: take parts not yet taken
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    from led_ros.tasks import TASK_NAMES

    items = [(task, part) for task in TASK_NAMES for part in PARTS]
    if args.claim:
        for item in items:
            try:  # the first child to create the part's file takes it
                os.close(os.open(os.path.join(args.claim, ":".join(item)), os.O_CREAT | os.O_EXCL))
            except FileExistsError:
                continue
            name, part, seconds = warm(item)
            # One write per line: stderr writes through, so print's separate "\n" could land
            # after another child's line and join the two.
            sys.stderr.write(f"warm_kernels: {name} {part} in {seconds:.1f} s\n")
        return 0
    signal.signal(signal.SIGTERM, _interrupt)
    started = time.perf_counter()
    # --jobs children that take the parts one by one, each in a session of its own: Ctrl-C
    # reaches this process alone, which kills them (the cache keeps what is done).
    children: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory(prefix="led_ros_warm_") as claims:
        try:
            children = [subprocess.Popen([sys.executable, __file__, "--claim", claims], start_new_session=True)
                        for _ in range(min(args.jobs, len(items)))]
            while any(child.poll() is None for child in children):
                time.sleep(0.05)  # a poll interval
        except KeyboardInterrupt:
            print("warm_kernels: interrupted", file=sys.stderr)
            return 130
        finally:
            for child in children:
                child.kill()
                child.wait()
    failed = [child.returncode for child in children if child.returncode != 0]
    if failed:
        print(f"warm_kernels: a compiling process failed (exit {failed[0]})", file=sys.stderr)
        return 1
    print(f"warm_kernels: every task's kernels in {time.perf_counter() - started:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
