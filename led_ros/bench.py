"""``led-ros bench``: robot-steps per second of the fast and pymunk engines, measured in one run.

The fast engine runs one xNES generation's worth of work (16 networks of 6-6-2 on 25 trials of
1500 steps) on one core, repeated until ``seconds`` have passed, after a warm-up call that
compiles or loads the cached kernels.  The pymunk engine runs the same networks episode by
episode.  Networks are drawn from N(0, 1), as at the start of training, from a fixed seed.
"""

from __future__ import annotations

import platform
import time
from typing import Callable

import numpy as np

from led_ros.core.network import NetworkShape
from led_ros.engines.fast_exploration import FastExplorationEngine
from led_ros.engines.pymunk_exploration import PymunkExplorationEngine
from led_ros.worlds.exploration import ExplorationConfig, make_trials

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


def run_bench(seconds: float = 2.0) -> dict:
    """Measure both engines; return figures and the printable lines."""
    world = ExplorationConfig()
    shape = NetworkShape(world.n_sensors, 6, 2)
    population = np.random.default_rng(0).standard_normal((16, shape.n_params))
    trials = make_trials(world, 0, world.trials_per_evaluation)
    fast = FastExplorationEngine(world, shape, threads=1)
    generation_steps = population.shape[0] * len(trials) * world.trial_steps
    fast.evaluate(population, trials)  # compile, or load the cache
    fast_rate, generation_seconds = _rate(lambda: (fast.evaluate(population, trials), generation_steps)[1], seconds)

    fast.evaluate_demonstrator(trials)
    demo_rate, _ = _rate(lambda: (fast.evaluate_demonstrator(trials), len(trials) * world.trial_steps)[1], seconds)

    slow = PymunkExplorationEngine(world)
    one_trial = trials.subset(slice(0, 1))
    slow_rate, _ = _rate(lambda: (slow.evaluate(population[0], shape, one_trial), world.trial_steps)[1], seconds)

    e_run_steps = (100 + 500 * 16) * len(trials) * world.trial_steps
    report = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "fast_steps_per_s": fast_rate,
        "fast_demonstrator_steps_per_s": demo_rate,
        "fast_generation_seconds": generation_seconds,
        "pymunk_steps_per_s": slow_rate,
        "fast_over_pymunk": fast_rate / slow_rate,
        "paper_e_run_steps": e_run_steps,
        "paper_e_run_seconds_estimate": e_run_steps / fast_rate,
    }
    report["lines"] = [
        f"exploration, fast engine, 6-6-2 network, 1 core: {fast_rate / 1e6:.2f} M robot-steps/s "
        f"({generation_seconds * 1e3:.0f} ms per generation of 16 x 25 x 1500 steps)",
        f"exploration, fast engine, demonstrator:          {demo_rate / 1e6:.2f} M robot-steps/s",
        f"exploration, pymunk engine, 6-6-2 network:       {slow_rate / 1e3:.1f} k robot-steps/s",
        f"fast / pymunk: {fast_rate / slow_rate:.0f}x; a paper-budget E run ({e_run_steps / 1e6:.0f} M steps) "
        f"needs about {e_run_steps / fast_rate:.0f} s of fast-engine time",
    ]
    return report
