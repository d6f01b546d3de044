"""``led-ros bench --profile-run CONDITION TASK``: where the time of one campaign job goes.

The job is the campaign's own (``led_ros.reproduce.campaign.run_job``: training with the task's
shipped config, then post-evaluation) at the paper's per-iteration budget for a few iterations,
after an unmeasured two-iteration run of the same job that loads the kernels, as a worker's first
job does (two, so that d-then-e's second phase loads its own).  Every moment of its wall time goes
to the innermost stage it is in:

* engine: the fast engine's fitness evaluations while training (the initial candidates, and every
  iteration's samples);
* learning pass: the engine's backprop passes (``train_online``, ``batch_updates``: D's learning,
  E&D's S_d);
* optimizer: the search's making, ``inject``, ``ask`` and ``tell`` (xNES, or the optimizer the
  config names);
* trials: building the training's trial sets (``Task.trials``: the initial candidates', every
  iteration's, the held-out set);
* selection: the evaluations after the last iteration (the candidates on the held-out trials);
* post-evaluation: ``post_evaluate`` of the best controller;
* I/O: what the training and the job write (checkpoints, progress, config, marker, summary,
  best.npz, post.json);
* bags/best: the recording of the best controller's episodes, their rollout included;
* other: the rest (the conditions' own arithmetic, the checkpoints' state, setting the run up).

The stages are timed by wrapping, for the job's duration, what the code already calls: the task's
engine (through ``tasks_wrapped``), the optimizer (through the conditions' ``get_optimizer``),
``Task.trials``, and the writers the training and campaign modules call.  So the core carries no
timing code; a stage costs two ``perf_counter`` calls.
"""

from __future__ import annotations

import contextlib
import dataclasses
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any

from led_ros.config import CONDITIONS, TASKS
from led_ros.errors import UsageError, shown

__all__ = ["PROFILE_ITERATIONS", "STAGES", "StageClock", "profile_run"]

PROFILE_ITERATIONS = 12  # the default: as many as the bench's campaign estimate times
STAGES = ("engine", "learning pass", "optimizer", "trials", "selection", "post-evaluation", "I/O", "bags/best",
          "other")


class StageClock:
    """Wall time charged to the innermost open stage, "other" when none is open.

    Each stage's seconds are differences of consecutive ``perf_counter`` readings, so all of them
    together are the clock's whole span: nothing is counted twice, nothing is lost.
    """

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.selecting = False  # set once the training's last iteration is done
        self._open: list[str] = []
        self._mark = time.perf_counter()

    def _charge(self) -> None:
        now = time.perf_counter()
        self.seconds[self._open[-1] if self._open else "other"] += now - self._mark
        self._mark = now

    def timed(self, stage: str | Callable[[], str], function: Callable[..., Any]) -> Callable[..., Any]:
        """``function`` with each call charged to ``stage`` (a name, or a function that names it)."""

        def call(*args: Any, **kwargs: Any) -> Any:
            self._charge()
            self._open.append(stage if isinstance(stage, str) else stage())
            try:
                return function(*args, **kwargs)
            finally:
                self._charge()
                self._open.pop()

        return call

    def stop(self) -> dict[str, float]:
        """Close the span: every stage's seconds."""
        self._charge()
        return dict(self.seconds)


class _Timed:
    """``target`` with the methods of ``stages`` charged to their stages; the rest is ``target``'s."""

    def __init__(self, target: Any, clock: StageClock, stages: dict[str, str | Callable[[], str]]) -> None:
        self._target = target
        for method, stage in stages.items():
            setattr(self, method, clock.timed(stage, getattr(target, method)))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._target, name)


@contextlib.contextmanager
def _replaced(owner: Any, name: str, value: Any) -> Iterator[None]:
    original = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, original)


@contextlib.contextmanager
def _instrumented(clock: StageClock) -> Iterator[None]:
    """Within the block, the stages of the module docstring are charged to ``clock``."""
    from led_ros.core import conditions, training
    from led_ros.core.optimizer import get_optimizer  # what the conditions call, timed below
    from led_ros.reproduce import campaign
    from led_ros.tasks import Task, tasks_wrapped

    def evaluation_stage() -> str:  # selection evaluates its candidates through the same engine
        return "selection" if clock.selecting else "engine"

    Stages = dict[str, str | Callable[[], str]]
    engine_stages: Stages = {"evaluate_with_steps": evaluation_stage, "train_online": "learning pass",
                             "batch_updates": "learning pass"}
    optimizer_stages: Stages = dict.fromkeys(("inject", "ask", "tell"), "optimizer")

    def timed_optimizer(name: str) -> Callable[..., Any]:
        make = clock.timed("optimizer", get_optimizer(name))
        return lambda *args, **kwargs: _Timed(make(*args, **kwargs), clock, optimizer_stages)

    with contextlib.ExitStack() as stack:
        stack.enter_context(tasks_wrapped(lambda task: dataclasses.replace(task, engine=_Timed(task.engine, clock,
                                                                                               engine_stages))))
        stack.enter_context(_replaced(conditions, "get_optimizer", timed_optimizer))
        stack.enter_context(_replaced(Task, "trials", clock.timed("trials", Task.trials)))
        for writer in ("atomic_savez", "atomic_write_text", "save_controller"):
            stack.enter_context(_replaced(training, writer, clock.timed("I/O", getattr(training, writer))))
        stack.enter_context(_replaced(training, "_record_best", clock.timed("bags/best", training._record_best)))
        stack.enter_context(_replaced(campaign, "atomic_write_text", clock.timed("I/O", campaign.atomic_write_text)))
        stack.enter_context(_replaced(campaign, "post_evaluate", clock.timed("post-evaluation",
                                                                             campaign.post_evaluate)))
        yield


def _budget_line(config: Any, iterations: int, post_trials: str) -> str:
    """What the profiled job runs, in the paper's units."""
    from led_ros.core.network import NetworkShape
    from led_ros.core.registry import condition_spec
    from led_ros.core.xnes import default_popsize

    world = config.world
    per_iteration = f"{world.trials_per_evaluation} trials of up to {world.trial_steps} steps"
    searches = "search" in condition_spec(config.condition).reads
    if searches and config.optimizer == "xnes":
        popsize = config.xnes.popsize or default_popsize(NetworkShape(world.network_inputs, config.hidden, 2).n_params)
        per_iteration += f", {popsize} xNES samples"
    elif searches:
        per_iteration += f", the {config.optimizer} optimizer's samples"
    candidates = min(config.selection.candidates, iterations) + 1  # the best of each iteration, and the final
    return (f"{iterations} iterations at the paper's per-iteration budget ({per_iteration}), selection of "
            f"{candidates} candidates on {config.selection.trials} held-out trials, post-evaluation on {post_trials}")


def profile_run(condition: str, task: str, iterations: int = PROFILE_ITERATIONS) -> dict[str, Any]:
    """Profile one job of ``condition`` on ``task`` for ``iterations`` iterations (module docstring).

    Returns the stages' seconds, the wall time, the steps and the printable lines; UsageError for a
    condition or task that is not one, or too few iterations for the condition.
    """
    if condition not in CONDITIONS:
        raise UsageError(f"--profile-run: unknown condition {shown(condition)}; valid conditions: "
                         f"{', '.join(CONDITIONS)}")
    if task not in TASKS:
        raise UsageError(f"--profile-run: unknown task {shown(task)}; valid tasks: {', '.join(TASKS)}")
    from led_ros.reproduce.campaign import FULL, Budget, Job, job_config, run_job
    from led_ros.tasks import get_task

    job = Job(task, condition, 1)
    budget = dataclasses.replace(FULL, replications=1, iterations=iterations)
    config = job_config(job, budget)  # UsageError, before any run, for too few iterations (d-then-e)

    def run(budget: Budget, on_iteration: Callable[[Any, Any], None] | None = None) -> dict[str, Any]:
        with tempfile.TemporaryDirectory(prefix="led_ros_profile_") as root:
            return run_job(job, budget, root, on_iteration=on_iteration)

    run(dataclasses.replace(budget, iterations=2))  # loads the kernels (compiles them, the first time)
    clock = StageClock()

    def iteration_done(record: Any, _best: Any) -> None:
        clock.selecting = record.iteration == iterations

    started = time.perf_counter()
    with _instrumented(clock):
        result = run(budget, iteration_done)
    seconds = clock.stop()
    wall = time.perf_counter() - started
    summary = result["summary"]
    steps = {"engine": summary["evaluation_steps"], "learning pass": summary["demonstration_steps"],
             "selection": summary["selection_steps"]}
    post = ("the systematic protocol" if get_task(task).post_trials is not None
            else f"{budget.random_post_trials} random trials")
    lines = [f"{condition} on {task}: {_budget_line(config, iterations, post)}: {wall:.2f} s of wall time",
             f"  {'stage':<16} {'seconds':>8} {'share':>7}"]
    for stage, spent in seconds.items():
        rate = f"  {steps[stage] / spent / 1e6:6.2f} M robot-steps/s" if steps.get(stage) and spent > 0 else ""
        lines.append(f"  {stage:<16} {spent:8.3f} {spent / wall:7.1%}{rate}")
    return {"condition": condition, "task": task, "iterations": iterations, "wall_seconds": wall,
            "stage_seconds": seconds, "steps": steps, "lines": lines}
