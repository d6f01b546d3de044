"""``led-ros study``: the paper's campaign under several readings of its open choices.

A study spec (YAML, ``config/study.yaml``) names the readings, each a set of config overrides with
a short label, the tasks, the conditions and the replications::

    replications: 10
    tasks: [exploration, positioning]
    conditions: [e, d-offline, d-online, ed, d-then-e]
    readings:
      - label: default                 # no overrides: the shipped configs
      - label: sequential
        set: {ed.accumulation: sequential}
      - label: position-fixed          # a sensitivity reading of one task and condition
        set: {world.position_norm: fixed}
        tasks: [positioning]
        conditions: [e]
      - label: sequential-20           # more replications of a reading (the first 10 are shared)
        set: {ed.accumulation: sequential}
        replications: 20
    choose_default: [sequential, sequential-batch, default]

``choose_default`` is the rule for the default, fixed before the readings' runs exist: the readings the
text allows, most literal first.  The one that reproduces the most of the paper's five claims
across both tasks wins; ties go to the one with more of the claims' individual tests holding, then
to the more literal.  STUDY.md applies it.

Every (reading, task, condition, replication) is a ``led-ros reproduce`` job.  A run two readings
share (the same ``results_fingerprint``: E and D never read ``ed.*``) is run once, in the
directory of the first reading that needs it, or in the plain ``<task>-<condition>-seed<N>`` one
when the reading's overrides do not touch it.  Runs, post-evaluation, resuming, progress and Ray
are the campaign's (``led_ros.reproduce.campaign``).  ``STUDY.md`` tests the paper's five claims
under every reading that has both tasks and the four paper conditions.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from led_ros.config import CONDITIONS, PAPER_CONDITIONS, TASKS, load_yaml
from led_ros.core.conditions import results_fingerprint
from led_ros.core.controller import atomic_write_text
from led_ros.core.network import NetworkShape
from led_ros.errors import UsageError, shown, shown_key
from led_ros.evaluation import DEMONSTRATOR_REFERENCE_TRIALS
from led_ros.reproduce import figures
from led_ros.reproduce.campaign import FULL, QUICK, Budget, Job, claim_campaign_dir, job_config, run_campaign
from led_ros.reproduce.postevaluation import POST_SEED, cached_demonstrator
from led_ros.reproduce.report import MEASURES, claims, measure_of
from led_ros.reproduce.stats import mann_whitney
from led_ros.tasks import get_task, paper_tasks

__all__ = ["Reading", "StudyPlan", "StudySpec", "chosen_default", "load_study_spec", "plan_study", "study",
           "study_outputs", "write_study_report"]

_SPEC_KEYS = ("replications", "tasks", "conditions", "readings", "choose_default")
_READING_KEYS = ("label", "set", "tasks", "conditions", "replications")


@dataclass(frozen=True)
class Reading:
    """A reading of the paper: config overrides, applied to the tasks and conditions it names."""

    label: str
    overrides: tuple[tuple[str, Any], ...]
    tasks: tuple[str, ...]
    conditions: tuple[str, ...]
    replications: int


@dataclass(frozen=True)
class StudySpec:
    readings: tuple[Reading, ...]
    replications: int
    choose_default: tuple[str, ...] = ()  # candidate readings for the default, most literal first


def _names(value: Any, what: str, choices: tuple[str, ...]) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise UsageError(f"study {what} must be a non-empty list of names")
    for v in value:
        if v not in choices:
            raise UsageError(f"unknown {what[:-1]} {shown(v)} in the study; valid choices: {', '.join(choices)}")
    return tuple(value)


def _replications(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise UsageError(f"{what} must be a positive integer, got {shown(value)}")
    return value


def load_study_spec(path: Path) -> StudySpec:
    """Read and check a study spec (see the module docstring); UsageError names the bad entry."""
    data = load_yaml(path, "study spec")
    unknown = [k for k in data if k not in _SPEC_KEYS]
    if unknown:
        raise UsageError(f"unknown study key {shown_key(unknown[0])}; valid keys: {', '.join(_SPEC_KEYS)}")
    replications = _replications(data.get("replications", FULL.replications), "study replications")
    tasks = _names(data.get("tasks", list(paper_tasks())), "tasks", TASKS)
    conditions = _names(data.get("conditions", list(PAPER_CONDITIONS)), "conditions", CONDITIONS)
    entries = data.get("readings")
    if not isinstance(entries, list) or not entries:
        raise UsageError("a study needs a non-empty list of readings")
    readings, labels = [], set()
    for entry in entries:
        if not isinstance(entry, dict):
            raise UsageError(f"a study reading must be a mapping with a label, got {shown(entry)}")
        unknown = [k for k in entry if k not in _READING_KEYS]
        if unknown:
            raise UsageError(f"unknown key {shown_key(unknown[0])} in a study reading; "
                             f"valid keys: {', '.join(_READING_KEYS)}")
        label = entry.get("label")
        if not isinstance(label, str) or not label or not all(c.isalnum() or c in "-_." for c in label):
            raise UsageError("a study reading's label must be a name of letters, digits, '-', '_' or '.', "
                             f"got {shown(label)}")
        if label in labels:
            raise UsageError(f"study reading {shown(label)} appears twice")
        labels.add(label)
        overrides = entry.get("set", {}) or {}
        if not isinstance(overrides, dict) or not all(isinstance(k, str) for k in overrides):
            raise UsageError(f"study reading {shown(label)}: set must map config keys to values")
        if any(k in ("task", "condition", "seed", "iterations") for k in overrides):
            raise UsageError(f"study reading {shown(label)}: task, condition, seed and iterations are the study's own")
        readings.append(Reading(label, tuple(sorted(overrides.items())),
                                _names(entry.get("tasks", list(tasks)), "tasks", TASKS),
                                _names(entry.get("conditions", list(conditions)), "conditions", CONDITIONS),
                                _replications(entry.get("replications", replications),
                                              f"study reading {shown(label)}: replications")))
    choose = data.get("choose_default", [])
    if not isinstance(choose, list) or not all(isinstance(c, str) for c in choose):
        raise UsageError("study choose_default must be a list of reading labels")
    for label in choose:
        if label not in labels:
            raise UsageError(f"study choose_default names {shown(label)}, which is not a reading")
    return StudySpec(tuple(readings), replications, tuple(choose))


def chosen_default(spec: StudySpec, per_reading: dict[str, list[dict] | None]) -> tuple[str, str] | None:
    """(label, reason) of the default the spec's rule picks, or None without candidates with claims."""
    def score(claims: list[dict]) -> tuple[int, int]:
        return sum(c["reproduces"] for c in claims), sum(t["holds"] for c in claims for t in c["tests"])

    candidates = [(label, score(claims)) for label in spec.choose_default if (claims := per_reading.get(label))]
    if not candidates:
        return None
    label, (n_claims, n_tests) = max(candidates, key=lambda c: c[1])  # the first maximum: the most literal
    table = ", ".join(f"{c} {a} claims / {b} tests" for c, (a, b) in candidates)
    return label, f"{n_claims} claims and {n_tests} tests hold under it ({table}; candidates most literal first)"


@dataclass(frozen=True)
class StudyPlan:
    """The distinct jobs, and for each (reading, task, condition) the jobs holding its replications."""

    jobs: list[Job]
    members: dict[tuple[str, str, str], list[Job]]


def plan_study(spec: StudySpec, budget: Budget | None = None) -> StudyPlan:
    """Every job of the study, each distinct run once, in the order of the spec's readings.

    ``budget`` None: the paper's, with each reading's replications; a budget (``--quick``) sets
    the replications of every reading.  Every configuration is built (and so checked) here, before
    anything is written.
    """
    by_fingerprint: dict[str, Job] = {}
    members: dict[tuple[str, str, str], list[Job]] = {}
    for reading in spec.readings:
        for task in reading.tasks:
            for condition in reading.conditions:
                group = members.setdefault((reading.label, task, condition), [])
                run_budget = budget or dataclasses.replace(FULL, replications=reading.replications)
                for seed in range(1, run_budget.replications + 1):
                    plain = Job(task, condition, seed)
                    job = Job(task, condition, seed, reading.label, reading.overrides)
                    try:
                        fingerprint = results_fingerprint(job_config(job, run_budget))
                    except UsageError as exc:
                        raise UsageError(f"study reading {shown(reading.label)}, {task}: {exc}") from None
                    if fingerprint == results_fingerprint(job_config(plain, run_budget)):
                        job = plain
                    group.append(by_fingerprint.setdefault(fingerprint, job))
    # One task after the other (the spec's reading order within each), so a study stopped half-way
    # has whole readings of the first task.
    jobs = sorted(by_fingerprint.values(), key=lambda j: TASKS.index(j.task))
    return StudyPlan(jobs, members)


def _reading_world(task: str, reading: Reading, budget: Budget) -> Any:
    return job_config(Job(task, "e", 1, reading.label, reading.overrides), budget).world


def _demonstrator_file(task: str, reading: Reading, budget: Budget) -> str:
    """Where the demonstrator of the reading's world is cached: one file per distinct world."""
    default = job_config(Job(task, "e", 1), budget).world
    plain = _reading_world(task, reading, budget) == default
    return f"demonstrator-{task}.json" if plain else f"demonstrator-{task}-{reading.label}.json"


def study_outputs(spec: StudySpec, budget: Budget) -> list[str]:
    """Every file the study writes beside its run directories, relative to its directory."""
    tasks = [t for t in TASKS if any(t in r.tasks for r in spec.readings)]
    demonstrators = {_demonstrator_file(t, r, budget) for r in spec.readings for t in r.tasks}
    return ["STUDY.md", "study.json"] + [f"figures/study_{t}.png" for t in tasks] + sorted(demonstrators)


def _demonstrator(task: str, reading: Reading, budget: Budget, root: Path) -> dict[str, Any]:
    """The demonstrator post-evaluated in the reading's world (cached per distinct world), with its
    score on a set of its own per replication and over the paper's 500 random trials."""
    world = _reading_world(task, reading, budget)
    cached = root / _demonstrator_file(task, reading, budget)
    replications = budget.replications if budget is QUICK else reading.replications
    result = cached_demonstrator(cached, task, replications, budget.random_post_trials, world)
    if "random_500" not in result:  # the figure the paper quotes for positioning (0.79): 500 random trials
        spec = get_task(task)
        engine = spec.fast_engine(world, NetworkShape(world.network_inputs, 6, 2))
        trials = spec.make_trials(world, POST_SEED, DEMONSTRATOR_REFERENCE_TRIALS)
        stored = json.loads(cached.read_text())
        stored["random_500"] = result["random_500"] = float(engine.evaluate_demonstrator(trials).mean())
        atomic_write_text(cached, json.dumps(stored))
    return result


def study(spec_path: Path, out: Path, quick: bool = False, executor: str = "local", workers: int = 2,
          address: str | None = None, log: Callable[[str], None] = print) -> Path:
    """Run (or resume) the study into ``out`` and return the path of its STUDY.md."""
    spec = load_study_spec(spec_path)
    budget = QUICK if quick else FULL
    study_plan = plan_study(spec, QUICK if quick else None)
    claim_campaign_dir(out, study_outputs(spec, budget), study_plan.jobs, budget)
    log(f"study: {len(spec.readings)} readings, {len(study_plan.jobs)} distinct runs"
        f"{' (quick budget)' if quick else ''} with {workers} {executor} workers into {out}")
    started = time.perf_counter()
    results = run_campaign(study_plan.jobs, budget, out, executor=executor, workers=workers, address=address,
                           log=log)
    by_job = dict(zip(study_plan.jobs, results))
    demonstrators = {(r.label, t): _demonstrator(t, r, budget, out) for r in spec.readings for t in r.tasks}
    report = write_study_report(spec, study_plan, by_job, demonstrators, out, time.perf_counter() - started, quick)
    log(f"study: report written to {report}")
    return report


def _values(study_plan: StudyPlan, by_job: dict[Job, dict], reading: str, task: str, condition: str,
            key: str) -> list[float]:
    """The values of measure ``key`` of the reading's runs, in seed order (none where the task lacks it)."""
    values = [measure_of(by_job[j], key) for j in study_plan.members.get((reading, task, condition), [])]
    return [v for v in values if v is not None]


def _reading_claims(spec_reading: Reading, study_plan: StudyPlan, by_job: dict[Job, dict],
                    demonstrators: dict[tuple[str, str], dict]) -> list[dict] | None:
    """The paper's claims under one reading, or None if it lacks a paper task or condition they need."""
    label = spec_reading.label
    if set(paper_tasks()) - set(spec_reading.tasks) or set(PAPER_CONDITIONS) - set(spec_reading.conditions):
        return None
    values = {t: {m: {c: _values(study_plan, by_job, label, t, c, m) for c in PAPER_CONDITIONS} for m in MEASURES}
              for t in paper_tasks()}
    return claims(values, {t: demonstrators[(label, t)]["replications"] for t in paper_tasks()})


def _tests(claim: dict) -> str:
    return "; ".join(f"{t['label']}: U={t['U']:.0f}, p={t['p']:.2g}, A12={t['a12']:.2f}" for t in claim["tests"])


def _mean(values: list[float], digits: int) -> str:
    return f"{np.mean(values):.{digits}f}" if values else "–"


def write_study_report(spec: StudySpec, study_plan: StudyPlan, by_job: dict[Job, dict],
                       demonstrators: dict[tuple[str, str], dict], root: Path, wall_seconds: float,
                       quick: bool) -> Path:
    """Write ``root/STUDY.md``, a boxplot per task and ``root/study.json``; return the report's path."""
    per_reading = {r.label: _reading_claims(r, study_plan, by_job, demonstrators) for r in spec.readings}
    results = list(by_job.values())
    steps = sum(r["summary"]["evaluation_steps"] + r["summary"]["demonstration_steps"]
                + r["summary"]["selection_steps"] for r in results)
    run_seconds = sum(r["summary"]["wall_seconds"] for r in results)
    lines = [f"# Study of the paper's open choices{' (quick budget)' if quick else ''}", "",
             (f"{len(spec.readings)} readings, {len(study_plan.jobs)} distinct training runs"
              f"{' at a reduced budget (--quick)' if quick else ' at the paper budgets'}. "
              f"This invocation took {wall_seconds / 60:.1f} min of wall time (runs finished earlier are reused); "
              f"the runs took {run_seconds / 60:.1f} min of process time "
              f"and simulated {steps:.3g} robot-steps."), "", "## Readings", "",
             "| reading | overrides | tasks | conditions | replications |",
             "|---|---|---|---|---|"]
    for r in spec.readings:
        overrides = ", ".join(f"`{k}: {v}`" for k, v in r.overrides) or "none (the shipped configs)"
        n = len(next(iter(study_plan.members[(r.label, t, c)] for t in r.tasks for c in r.conditions)))
        lines.append(f"| {r.label} | {overrides} | {', '.join(r.tasks)} | {', '.join(r.conditions)} | {n} |")
    lines += ["", "## The paper's claims under each reading", "",
              ("Each claim decided as REPORT.md decides it (reproduces, refuted or undecided; Mann-Whitney U, "
               "two-sided, and A12, the probability that a run of A beats one of B)."), "",
              "| reading | claim | verdict | tests |", "|---|---|---|---|"]
    for r in spec.readings:
        found = per_reading[r.label]
        if found is None:
            continue
        lines += [f"| {r.label} | {c['claim']} | {c['verdict']} | {_tests(c)} |" for c in found]
        lines.append(f"| {r.label} | **reproduced** | **{sum(c['reproduces'] for c in found)} of {len(found)}** | |")
    decision = chosen_default(spec, per_reading)
    if decision is not None:
        lines += ["", (f"**The default by the spec's rule** (`choose_default`, fixed before the readings' runs; "
                       "docs/choices.md says what was known when): "
                       f"**{decision[0]}**: {decision[1]}.")]
    for task in TASKS:
        report = get_task(task).report
        digits = report.digits
        present = [r for r in spec.readings if task in r.tasks]
        if not present:
            continue
        conditions = [c for c in CONDITIONS if any(c in r.conditions for r in present)]
        lines += ["", f"## {task}: mean post-evaluated score per condition", "",
                  "| reading | " + " | ".join(figures.LABELS[c] for c in conditions)
                  + " | demonstrator (post / 500 random) | E&D turns (lateralisation) | E&D vs E | E&D vs D then E |",
                  "|---|" + "---|" * (len(conditions) + 4)]
        for r in present:
            cells = [_mean(_values(study_plan, by_job, r.label, task, c, "mean"), digits) for c in conditions]
            ed = _values(study_plan, by_job, r.label, task, "ed", "mean")
            tests = []
            for other in ("e", "d-then-e"):
                values = _values(study_plan, by_job, r.label, task, other, "mean")
                if ed and values:
                    t = mann_whitney(ed, values)
                    tests.append(f"U={t.u:.0f}, p={t.p:.2g}")
                else:
                    tests.append("–")
            demo = demonstrators[(r.label, task)]
            turns = (_mean(_values(study_plan, by_job, r.label, task, "ed", "lateralisation"), 1)
                     if report.lateralisation else "–")
            lines.append(f"| {r.label} | " + " | ".join(cells)
                         + f" | {demo['mean']:.{digits}f} / {demo['random_500']:.{digits}f} | {turns} | "
                         + f"{' | '.join(tests)} |")
        if report.lateralisation:
            lines += ["", "E turns (lateralisation) per reading: " + ", ".join(
                f"{r.label} {_mean(_values(study_plan, by_job, r.label, task, 'e', 'lateralisation'), 1)}"
                for r in present if "e" in r.conditions) + "."]
    fig_dir = root / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    lines += ["", "## Figures", ""]
    for task in TASKS:
        groups = _figure_groups(spec, study_plan, by_job, task)
        if groups:
            figure = figures.labelled_boxplots(task, groups, demonstrators[(spec.readings[0].label, task)]["mean"]
                                               if (spec.readings[0].label, task) in demonstrators else None,
                                               fig_dir / f"study_{task}.png")
            lines.append(f"![study_{task}](figures/{figure.name})")
    study_md = root / "STUDY.md"
    study_md.write_text("\n".join(lines) + "\n")
    summary = {
        "chosen_default": None if decision is None else decision[0],
        "readings": [{"label": r.label, "overrides": dict(r.overrides), "tasks": r.tasks, "conditions": r.conditions,
                      "claims": per_reading[r.label]} for r in spec.readings],
        "groups": {"/".join(key): [j.name for j in jobs] for key, jobs in study_plan.members.items()},
        "runs": {j.name: {"summary": by_job[j]["summary"], "post": _without_lists(by_job[j]["post"])}
                 for j in study_plan.jobs},
        "demonstrators": {"/".join(key): _without_lists(d) for key, d in demonstrators.items()},
        "wall_seconds": wall_seconds,
    }
    (root / "study.json").write_text(json.dumps(summary, indent=1))
    return study_md


def _without_lists(post: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in post.items() if not isinstance(v, list)}


def _figure_groups(spec: StudySpec, study_plan: StudyPlan, by_job: dict[Job, dict],
                   task: str) -> list[tuple[str, str, list[float]]]:
    """(label, condition, values) boxes: every distinct group of runs of the task, E and D first."""
    groups: dict[tuple[str, ...], tuple[str, str, list[float]]] = {}
    for condition in CONDITIONS:
        for r in spec.readings:
            jobs = study_plan.members.get((r.label, task, condition))
            if not jobs:
                continue
            key = tuple(j.name for j in jobs)
            if key not in groups:
                variant = jobs[0].variant
                label = figures.LABELS[condition] + (f"\n{variant}" if variant else "") + f"\nn={len(jobs)}"
                groups[key] = (label, condition, [by_job[j]["post"]["mean"] for j in jobs])
    better_d = get_task(task).report.reference_d
    order = {"e": 0, better_d: 1, "ed": 2, "d-then-e": 3}
    return sorted(groups.values(), key=lambda g: order.get(g[1], 4))

