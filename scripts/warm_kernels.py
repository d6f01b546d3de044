"""Compile led_ros's numba kernels into the on-disk cache, shared out over processes.

    python scripts/warm_kernels.py [--jobs N]      # N processes (default: one per core, at most 4)

On a machine whose cache is cold (a fresh CI machine) compiling every kernel takes a few minutes
of CPU.  Left to the test suite, each pytest-xdist worker, and each command a test starts, compiles
whatever it meets first, and two of them often compile the same kernel at once.  Run first, this
compiles each kernel once, with the cores working on different parts of the tasks; a warm cache makes it a few
seconds of loading.  It calls every compiled entry point of each task's engines on a trial of a
few steps (a kernel's machine code depends on its argument types, not on the world's numbers).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import multiprocessing
import signal
import time

import numpy as np


PARTS = ("evaluate", "learn", "record")  # a task's kernels in three shares of about equal compile time


def warm(item: tuple[str, str]) -> tuple[str, str, float]:
    """Compile (or load) one part of a task's kernels, ``item`` = (task, part); (task, part, seconds).

    evaluate: the lanes kernels, serial and threaded; learn: the demonstrator's episodes and the
    learning kernels, for either driver; record: rollouts, sensor readings and the pymunk engine.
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
    if part == "evaluate":
        for threads in (1, 2):  # the serial kernels and the threaded copies
            task.fast_engine(world, shape, threads=threads).evaluate_with_steps(params, trials)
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
    return task_name, part, time.perf_counter() - started


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _worker_signals() -> None:
    """A worker leaves Ctrl-C to the parent, which terminates it (SIGTERM, the default action)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})  # forked while blocked


def main(argv: list[str] | None = None) -> int:
    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> None:  # one line, exit 2
            self.exit(2, f"warm_kernels: error: {message}\n")

    parser = Parser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=min(os.cpu_count() or 1, 4), help="processes (default: cores, at most 4)")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    signal.signal(signal.SIGTERM, _interrupt)
    started = time.perf_counter()
    pool = None
    try:
        from led_ros.tasks import TASK_NAMES

        # A signal that came while the pool forks its workers would leave them unowned: it waits
        # until `pool` holds them.
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            pool = multiprocessing.Pool(args.jobs, initializer=_worker_signals)
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
        for name, part, seconds in pool.imap(warm, [(task, part) for task in TASK_NAMES for part in PARTS]):
            print(f"warm_kernels: {name} {part} in {seconds:.1f} s", file=sys.stderr)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop the workers now (the cache keeps what is done)
        if pool is not None:
            pool.terminate()
        print("warm_kernels: interrupted", file=sys.stderr)
        return 130
    pool.close()
    print(f"warm_kernels: every task's kernels in {time.perf_counter() - started:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
