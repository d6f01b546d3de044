"""``led-ros reproduce``: run the campaign, post-evaluate the demonstrators, write the report."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from led_ros.reproduce.campaign import FULL, QUICK, claim_campaign_dir, plan, record_invocation, run_campaign
from led_ros.reproduce.postevaluation import cached_demonstrator
from led_ros.reproduce.report import report_outputs, write_report
from led_ros.tasks import paper_tasks

__all__ = ["reproduce"]


def _replication_args(replications: int | None, task_replications: dict[str, int] | None) -> list[str]:
    """The --replications values that ask for these counts."""
    values = [] if replications is None else [str(replications)]
    return values + [f"{task}={n}" for task, n in sorted((task_replications or {}).items())]


def _demonstrator_file(task: str) -> str:
    return f"demonstrator-{task}.json"


def reproduce(out: Path, quick: bool = False, executor: str = "local", workers: int = 2,
              address: str | None = None, log: Callable[[str], None] = print,
              tasks: Sequence[str] | None = None, replications: int | None = None,
              task_replications: dict[str, int] | None = None) -> Path:
    """Run (or resume) the whole study of ``tasks`` (default: the paper's) into ``out`` and return
    the path of its REPORT.md.  ``replications`` None: the budget's (10, or 3 with ``quick``);
    ``task_replications``: a task's own, where it differs."""
    budget = QUICK if quick else FULL
    budget = dataclasses.replace(budget, replications=budget.replications if replications is None else replications,
                                 task_replications=tuple(sorted((task_replications or {}).items())))
    tasks = tuple(dict.fromkeys(tasks)) if tasks else paper_tasks()
    jobs = plan(budget, tasks)
    outputs = report_outputs(tasks) + [_demonstrator_file(task) for task in tasks]
    claim_campaign_dir(out, outputs, jobs, budget)
    counts = ", ".join(f"{budget.replications_of(t)} of {t}" for t in tasks)
    log(f"reproduce: {len(jobs)} runs ({counts}; x 4 "
        f"conditions{', quick budget' if quick else ''}) with {workers} {executor} workers into {out}")
    started = time.perf_counter()
    untrained = sum(not (out / "runs" / job.name / "summary.json").exists() for job in jobs)
    results = run_campaign(jobs, budget, out, executor=executor, workers=workers, address=address, log=log)
    demonstrators = {task: cached_demonstrator(out / _demonstrator_file(task), task, budget.replications_of(task),
                                               budget.random_post_trials) for task in tasks}
    asked = _replication_args(replications, task_replications)
    command = (f"led-ros reproduce{' --quick' if quick else ''} --tasks {' '.join(tasks)}"
               + (f" --replications {' '.join(asked)}" if asked else "") + f" --jobs {workers}")
    invocations = record_invocation(out, command, untrained, time.perf_counter() - started)
    report = write_report(results, demonstrators, out, invocations, quick)
    log(f"reproduce: report written to {report}")
    return report
