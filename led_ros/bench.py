"""``led-ros bench``: robot-steps per second of the fast and pymunk engines, measured in one run.

For each task the fast engine runs one xNES generation's worth of work on one core (exploration:
16 networks of 6-6-2 on 25 trials of 1500 steps; positioning: 20 networks of 32-6-2 on 9 trials of
up to 1000 steps, counting the steps actually run), repeated until ``seconds`` have passed, after
a warm-up call that compiles or loads the cached kernels.  The pymunk engine runs the same networks
episode by episode.  Networks are drawn from N(0, 1), as at the start of training, from a fixed seed.
"""

from __future__ import annotations

import platform
import time
from typing import Callable

import numpy as np

from led_ros.config import RunConfig
from led_ros.core.network import NetworkShape
from led_ros.engines.pymunk_exploration import NetworkPolicy
from led_ros.tasks import TASK_SPECS

__all__ = ["run_bench"]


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
    report["lines"] = lines
    return report
