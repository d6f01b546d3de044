"""Post-evaluation of a trained controller, as in the paper's section 3 and 5.

A task with a post-evaluation protocol (``TaskDefinition.post_trials``: positioning's 180-trial
systematic protocol) is post-evaluated on it, with seed ``POST_SEED``; any other task on
``RANDOM_POST_TRIALS`` = 500 trials of the set (``POST_SEED``,).  Each gives the fitness, the
action difference from the demonstrator (Figure 6) and, where the task's report asks for it, the
lateralisation index (Table 1).  The demonstrator is post-evaluated the same way, and for the
claims that compare a condition with it, once per replication, each time on a post-evaluation set
of its own, keyed (``POST_SEED``, ``DEMONSTRATOR_STREAM``, k): as the replications of a condition
are, it is then a sample whose spread is that of the trials.  Trial sets never meet training's
(keyed (seed, 0), (seed, 1, iteration) and (seed, 2)), so post-evaluation is held out.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from led_ros.analysis import action_difference, lateralisation
from led_ros.config import RunConfig, from_dict
from led_ros.core.controller import atomic_write_text, load_controller
from led_ros.core.network import NetworkShape
from led_ros.tasks import get_task

__all__ = ["DEMONSTRATOR_STREAM", "RANDOM_POST_TRIALS", "POST_SEED", "cached_demonstrator", "demonstrator_replications",
           "post_evaluate"]

POST_SEED = 1000
RANDOM_POST_TRIALS = 500
DEMONSTRATOR_STREAM = 9


def post_evaluate(task: str, controller: Path | None, trials: int | None = None,
                  world: Any = None, key: int | Sequence[int] = POST_SEED) -> dict[str, Any]:
    """Post-evaluate a controller file, or the demonstrator when ``controller`` is None.

    Returns per-trial fitness, their mean, the action difference, and where the task's report
    asks for it the lateralisation index with its turn counts.  ``trials`` overrides the random
    trials' count; ``world`` the demonstrator's world (default: the task's default world); ``key``
    the trial set.
    """
    spec = get_task(task)
    if controller is None:
        world = RunConfig(task=task).world if world is None else world
        params, shape = None, NetworkShape(world.network_inputs, 6, 2)
    else:
        loaded = load_controller(controller)
        world = from_dict(RunConfig, loaded.config).world
        params, shape = loaded.params, loaded.shape
    if spec.post_trials is not None:
        trial_set = spec.post_trials(world, key)
    else:
        trial_set = spec.make_trials(world, key, trials or RANDOM_POST_TRIALS)
    rollout = spec.fast_engine(world, shape).rollout(params, trial_set)
    result: dict[str, Any] = {
        "fitness": [float(v) for v in rollout.fitness],
        "mean": float(np.mean(rollout.fitness)),
        "action_difference": action_difference(rollout.speeds, rollout.teaching, world.max_wheel_speed),
    }
    if spec.report.lateralisation:
        lat = lateralisation(rollout.poses, rollout.ir)
        result.update(lateralisation=lat.index, turns_left=lat.left, turns_right=lat.right)
    return result


def demonstrator_replications(task: str, count: int, trials: int | None = None, world: Any = None) -> list[float]:
    """The demonstrator's post-evaluated mean on ``count`` sets of its own (see the module docstring)."""
    return [post_evaluate(task, None, trials, world, key=(POST_SEED, DEMONSTRATOR_STREAM, k))["mean"]
            for k in range(1, count + 1)]


def cached_demonstrator(cached: Path, task: str, replications: int, trials: int | None = None,
                        world: Any = None) -> dict[str, Any]:
    """The demonstrator's post-evaluation in ``world`` (default: the task's), with ``replications``
    (``demonstrator_replications``) scores, kept in the file ``cached`` and extended as needed."""
    result = json.loads(cached.read_text()) if cached.exists() else post_evaluate(task, None, trials, world)
    if len(result.get("replications", ())) < replications:
        result["replications"] = demonstrator_replications(task, replications, trials, world)
        atomic_write_text(cached, json.dumps(result))
    elif not cached.exists():
        atomic_write_text(cached, json.dumps(result))
    return {**result, "replications": result["replications"][:replications]}
