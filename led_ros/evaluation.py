"""Scoring a controller, or the demonstrator, on a seeded trial set with either engine.

Protocols: ``random`` draws trials from the task's generator (set key (seed,)); ``systematic`` is
the paper's post-evaluation of the positioning task (180 trials, robot-blue distance varied over
[0.625, 3.0] m; see ``led_ros.tasks.positioning.world.make_post_trials``).  Every evaluation also
reports the action difference from the demonstrator (the paper's Figure 6, see
``led_ros.analysis``), and a systematic one the demonstrator's own score over 500 random trials,
the figure the paper quotes (0.79).

With ``record``, the evaluated episodes are also written as a recording of the node graph
(``led_ros.bags.rollouts``): one bag directory, the trials one after the other.  An existing
recording there is refused before anything runs, unless ``force``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from led_ros.analysis import action_difference
from led_ros.config import RunConfig, from_dict
from led_ros.core.controller import load_controller
from led_ros.core.network import NetworkShape
from led_ros.errors import UsageError, shown
from led_ros.tasks import DEFAULT_TASK, get_task

__all__ = ["PROTOCOLS", "evaluate_controller", "summarize"]

PROTOCOLS = ("random", "systematic")
DEMONSTRATOR_REFERENCE_TRIALS = 500


def summarize(values: np.ndarray) -> dict[str, float]:
    """Mean, median, quartiles and range of per-trial values."""
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return {"mean": float(values.mean()), "median": float(median), "q1": float(q1), "q3": float(q3),
            "min": float(values.min()), "max": float(values.max())}


def _controller_world(task: str | None, controller: str):
    """(task, world, params or None, network shape, label) for 'demonstrator' or a controller file.

    A controller is evaluated in the world it was trained in (its own resolved config), on its own
    task unless ``task`` names it too; the demonstrator on ``task`` (default: the default task).
    """
    if controller == "demonstrator":
        task = task or DEFAULT_TASK
        world = RunConfig(task=task).world
        return task, world, None, NetworkShape(world.network_inputs, 6, 2), "demonstrator"
    loaded = load_controller(Path(controller))
    if task is not None and loaded.task != task:
        raise UsageError(f"controller {controller} was trained on task {shown(loaded.task)}, not {task!r}")
    task = loaded.task
    try:
        run = from_dict(RunConfig, loaded.config)
        run.validate()
    except UsageError as exc:
        raise UsageError(f"controller file {controller}: its config is invalid: {exc}") from None
    if loaded.shape.n_inputs != run.world.network_inputs or loaded.shape.n_outputs != 2:
        raise UsageError(f"controller file {controller} holds a {loaded.shape} network; the {task} "
                         f"task needs {run.world.network_inputs}-H-2")
    return task, run.world, loaded.params, loaded.shape, controller


def evaluate_controller(task: str | None, controller: str, trials: int | None, seed: int, engine: str,
                        protocol: str = "random", record: Path | None = None, force: bool = False) -> dict:
    """Per-trial fitness and the action difference of ``controller`` on the chosen trial set.

    ``task`` None: the controller file's own (the default task for the demonstrator).  ``record``:
    also write the episodes as a recording there (see the module docstring).
    """
    task, world, params, shape, label = _controller_world(task, controller)
    spec = get_task(task)
    if protocol == "systematic" and spec.post_trials is None:
        raise UsageError(f"the {task} task has no systematic protocol; valid protocols: random")
    if record is not None:
        from led_ros.bags.writer import check_target

        check_target(record, force)
    if protocol == "systematic":
        post_trials = spec.post_trials
        assert post_trials is not None  # refused above
        trial_set = post_trials(world, seed) if trials is None else post_trials(world, seed, trials)
    else:
        trial_set = spec.make_trials(world, seed, 100 if trials is None else trials)
    recorded = None
    if engine == "fast":
        fast = spec.fast_engine(world, shape)
        rollout = fast.rollout(params, trial_set)
        values, speeds, teaching = rollout.fitness, rollout.speeds, rollout.teaching
        if record is not None:
            from led_ros.bags.rollouts import episodes_from_rollout

            recorded = episodes_from_rollout(world, trial_set, rollout, params, shape)
    else:
        from led_ros.engines.pymunk_common import NetworkPolicy

        slow = spec.pymunk_engine_class()(world)
        policy = None if params is None else NetworkPolicy(shape, params)
        episodes = [slow.run_episode(policy, trial_set, k) for k in range(len(trial_set))]
        values = np.array([e.fitness for e in episodes])
        speeds = np.concatenate([e.speeds for e in episodes])
        teaching = np.concatenate([e.teaching for e in episodes])
        if record is not None:
            from led_ros.bags.rollouts import episodes_from_pymunk

            recorded = episodes_from_pymunk(world, trial_set, episodes, params, shape)
    result = {"task": task, "controller": label, "engine": engine, "protocol": protocol, "seed": seed,
              "trials": len(trial_set), "summary": summarize(values),
              "action_difference": action_difference(speeds, teaching, world.max_wheel_speed),
              "per_trial": [float(v) for v in values]}
    if recorded is not None and record is not None:  # recorded only for a record target
        from led_ros.bags.rollouts import write_episodes

        result["recording"] = str(write_episodes(record, task, world, recorded, trial_seed=seed, protocol=protocol,
                                                 force=force))
    if protocol == "systematic":
        reference = spec.make_trials(world, seed, DEMONSTRATOR_REFERENCE_TRIALS)
        demonstrator = spec.fast_engine(world, shape).evaluate_demonstrator(reference)
        result["demonstrator_random_500"] = float(demonstrator.mean())
    return result
