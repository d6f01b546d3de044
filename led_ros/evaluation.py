"""Scoring a controller, or the demonstrator, on a seeded trial set with either engine."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from led_ros.config import RunConfig, from_dict
from led_ros.core.controller import load_controller
from led_ros.core.network import NetworkShape
from led_ros.errors import UsageError
from led_ros.worlds.exploration import ExplorationConfig, make_trials

__all__ = ["evaluate_controller", "summarize"]


def summarize(values: np.ndarray) -> dict[str, float]:
    """Mean, median, quartiles and range of per-trial values."""
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return {"mean": float(values.mean()), "median": float(median), "q1": float(q1), "q3": float(q3),
            "min": float(values.min()), "max": float(values.max())}


def evaluate_controller(task: str, controller: str, trials: int, seed: int, engine: str) -> dict:
    """Per-trial fitness of ``controller`` ('demonstrator' or a controller file) on trial set (seed,).

    A controller is evaluated in the world it was trained in (its own resolved config).
    """
    if controller == "demonstrator":
        world, params, shape, label = ExplorationConfig(), None, NetworkShape(6, 6, 2), "demonstrator"
    else:
        loaded = load_controller(Path(controller))
        if loaded.task != task:
            raise UsageError(f"controller {controller} was trained on task {loaded.task!r}, not {task!r}")
        try:
            run = from_dict(RunConfig, loaded.config)
            run.validate()
        except UsageError as exc:
            raise UsageError(f"controller file {controller}: its config is invalid: {exc}") from None
        world = run.world
        if loaded.shape.n_inputs != world.network_inputs or loaded.shape.n_outputs != 2:
            raise UsageError(f"controller file {controller} holds a {loaded.shape} network; the {task} "
                             f"task needs {world.network_inputs}-H-2")
        params, shape, label = loaded.params, loaded.shape, controller
    trial_set = make_trials(world, seed, trials)
    if engine == "fast":
        from led_ros.engines.fast_exploration import FastExplorationEngine

        fast = FastExplorationEngine(world, shape)
        values = fast.evaluate_demonstrator(trial_set) if params is None else fast.evaluate(params[None], trial_set)[0]
    else:
        from led_ros.engines.pymunk_exploration import PymunkExplorationEngine

        values = PymunkExplorationEngine(world).evaluate(params, shape, trial_set)
    return {"task": task, "controller": label, "engine": engine, "seed": seed, "trials": trials,
            "summary": summarize(values), "per_trial": [float(v) for v in values]}
