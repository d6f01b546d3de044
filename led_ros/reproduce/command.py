"""``led-ros reproduce``: run the campaign, post-evaluate the demonstrators, write the report."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from led_ros.config import TASKS
from led_ros.reproduce.campaign import FULL, QUICK, claim_campaign_dir, plan, run_campaign
from led_ros.reproduce.postevaluation import post_evaluate
from led_ros.reproduce.report import write_report

__all__ = ["reproduce"]


def reproduce(out: Path, quick: bool = False, executor: str = "local", workers: int = 2,
              address: str | None = None, log: Callable[[str], None] = print) -> Path:
    """Run (or resume) the whole study into ``out`` and return the path of its REPORT.md."""
    budget = QUICK if quick else FULL
    jobs = plan(budget)
    claim_campaign_dir(out, "REPORT.md", jobs, budget)
    log(f"reproduce: {len(jobs)} runs ({budget.replications} replications of {len(TASKS)} tasks x 4 "
        f"conditions{', quick budget' if quick else ''}) with {workers} {executor} workers into {out}")
    started = time.perf_counter()
    results = run_campaign(jobs, budget, out, executor=executor, workers=workers, address=address, log=log)
    demonstrators = {}
    for task in TASKS:
        cached = out / f"demonstrator-{task}.json"
        if not cached.exists():
            cached.write_text(json.dumps(post_evaluate(task, None, budget.exploration_post_trials)))
        demonstrators[task] = json.loads(cached.read_text())
    report = write_report(results, demonstrators, out, time.perf_counter() - started, quick)
    log(f"reproduce: report written to {report}")
    return report
