"""REPORT.md: our numbers beside the paper's, its claims decided, the figures, the cost.

How each comparison is made:

* A condition's sample is its replications' best robots, post-evaluated (or, for a claim about
  the end of training, scored on held-out trials when training ended), as in the paper's
  Mann-Whitney tests (df = 10).
* D is each task's reference D mode (``TaskReport.reference_d``: the paper's better mode, offline
  for exploration and online for positioning); both modes are reported.
* The demonstrator is one fixed controller.  To compare a condition with it, it is post-evaluated
  once per replication of the condition, each time on a trial set of its own, so that both samples
  have as many values (``postevaluation.demonstrator_replications``).
* Each test gives U and its two-sided p, the probability that a run of A beats one of B (A12) with
  a bootstrap 95 % interval, the verdict on each half of the seeds (1 to n/2, then the rest), and
  one word (``led_ros.reproduce.stats``): *reproduces* (p below the level, A on the paper's side),
  *refuted* (the interval excludes the paper's direction) or *undecided*, with the replications per
  condition that would decide it.  A claim reproduces when every one of its tests does, is refuted
  when one of them is, and is undecided otherwise.
* A level is the paper's where the paper gives a test; where it gives none (Table 1's turns,
  Figure 6) the level is ours, and the claim says so.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from led_ros.config import PAPER_CONDITIONS as CONDITIONS
from led_ros.config import RunConfig, from_dict
from led_ros.core.controller import load_controller
from led_ros.reproduce import figures
from led_ros.reproduce.campaign import Job
from led_ros.reproduce.postevaluation import POST_SEED
from led_ros.reproduce.stats import mann_whitney, superiority, verdict, wilson_interval
from led_ros.tasks import TASK_NAMES, get_task, paper_tasks

__all__ = ["MEASURES", "claims", "failures", "measure_of", "report_outputs", "values_by_condition", "write_report"]

MEASURES = ("mean", "lateralisation", "action_difference", "final")  # what a claim may test


def measure_of(result: dict[str, Any], measure: str) -> float | None:
    """A run's value of ``measure``: a post-evaluation key, or ``final`` (its held-out selection
    score when training ended); None where the task has no such measure."""
    if measure == "final":
        return result["summary"]["best_fitness"]
    return result["post"].get(measure)


def values_by_condition(results: list[dict[str, Any]], task: str, measure: str) -> dict[str, list[float]]:
    """The task's values of ``measure`` per condition, in the order of the replications' seeds."""
    out: dict[str, list[tuple[int, float]]] = {}
    for r in results:
        value = measure_of(r, measure)
        if r["job"]["task"] == task and value is not None:
            out.setdefault(r["job"]["condition"], []).append((r["job"]["seed"], value))
    return {c: [v for _, v in sorted(pairs)] for c, pairs in out.items()}


def _test_row(test: Any, a: list[float], b: list[float]) -> dict[str, Any]:
    whole = verdict(a, b, test.level, test.a_greater)
    halves = [verdict(a[part], b[part], test.level, test.a_greater, with_needed=False).word
              for part in (slice(0, len(a) // 2), slice(len(a) // 2, None))] if len(a) >= 4 else []
    return {"label": test.label, "n": [len(a), len(b)], "U": whole.test.u, "p": whole.test.p, "level": test.level,
            "paper_level": test.paper_level, "a12": whole.a12, "interval": list(whole.interval),
            "verdict": whole.word, "needed": whole.needed, "halves": halves, "holds": whole.word == "reproduces"}


def _claim_word(rows: list[dict[str, Any]]) -> tuple[str, int | None]:
    words = [r["verdict"] for r in rows]
    if all(w == "reproduces" for w in words):
        return "reproduces", None
    if "refuted" in words:
        return "refuted", None
    needed = [r["needed"] for r in rows if r["verdict"] == "undecided"]
    return "undecided", None if None in needed else max(needed)


def claims(values: dict[str, dict[str, dict[str, list[float]]]],
           demonstrators: dict[str, list[float]]) -> list[dict[str, Any]]:
    """The paper's claims that the tasks of ``values`` test, in the paper's order, each decided.

    ``values[task][measure][condition]``: each replication's value, in seed order;
    ``demonstrators[task]``: the demonstrator's post-evaluated score per replication.  A claim is
    tested only when every task that shares it is present (``TaskReport.claims``).
    """
    tests_of: dict[int, list[tuple[str, Any]]] = {}
    for task in TASK_NAMES:
        for test in get_task(task).report.claims:
            tests_of.setdefault(test.order, []).append((task, test))
    found = []
    for order in sorted(tests_of):
        tests = tests_of[order]
        if any(task not in values for task, _ in tests):
            continue
        rows = []
        for task, test in tests:
            a = values[task][test.measure][test.a]
            b = demonstrators[task][:len(a)] if test.b == "demonstrator" else values[task][test.measure][test.b]
            rows.append(_test_row(test, a, b))
        word, needed = _claim_word(rows)
        found.append({"claim": tests[0][1].claim, "order": order, "verdict": word, "needed": needed,
                      "reproduces": word == "reproduces", "paper_level": all(t.paper_level for _, t in tests),
                      "tests": rows})
    return found


def failures(task: str, post: dict[str, list[float]], demonstrator_score: float) -> dict[str, dict[str, Any]]:
    """Per condition: how many replications fail (``TaskReport.failure_threshold``), with the
    rate's Wilson 95 % interval; empty for a task without a failure threshold."""
    threshold = get_task(task).report.failure_threshold(demonstrator_score)
    if threshold is None:
        return {}
    out = {}
    for condition, values in post.items():
        failed = sum(v < threshold for v in values)
        out[condition] = {"threshold": threshold, "failed": failed, "replications": len(values),
                          "rate": failed / len(values), "interval": list(wilson_interval(failed, len(values)))}
    return out


def _fmt(values: list[float], digits: int) -> str:
    if not values:
        return "–"
    return f"{max(values):.{digits}f} / {np.mean(values):.{digits}f} / {np.median(values):.{digits}f}"


def _best_runs(results: list[dict[str, Any]], task: str) -> dict[str, dict[str, Any]]:
    best: dict[str, dict[str, Any]] = {}
    for r in results:
        c = r["job"]["condition"]
        if r["job"]["task"] == task and (c not in best or r["post"]["mean"] > best[c]["post"]["mean"]):
            best[c] = r
    return best


def _trajectory_figure(task: str, results: list[dict[str, Any]], demo: dict[str, Any], root: Path,
                       path: Path) -> Path:
    """Typical trials, chosen as the paper did.

    Exploration (Figure 3): for each condition's best robot, and the demonstrator, the post-evaluation
    trial whose performance is closest to that robot's mean.  Positioning (Figure 7): every robot on
    the same trial, the one where the demonstrator's performance is closest to its mean.
    """
    spec = get_task(task)
    world = RunConfig(task=task).world
    trial_set = (spec.post_trials(world, POST_SEED) if spec.post_trials
                 else spec.make_trials(world, POST_SEED, len(demo["fitness"])))

    def typical(fitness: list[float]) -> int:
        return int(np.argmin(np.abs(np.asarray(fitness) - np.mean(fitness))))

    common = typical(demo["fitness"])
    panels = []
    entries = [("demonstrator", None, demo)] + [
        (figures.LABELS[c], root / "runs" / Job(task, c, r["job"]["seed"]).name / "best.npz", r["post"])
        for c, r in sorted(_best_runs(results, task).items(), key=lambda kv: CONDITIONS.index(kv[0]))]
    for label, controller, post in entries:
        k = common if spec.report.same_trial_for_all else typical(post["fitness"])
        if controller is None:
            params, shape, run_world = None, None, world
        else:
            loaded = load_controller(controller)
            params, shape = loaded.params, loaded.shape
            run_world = from_dict(RunConfig, loaded.config).world
        one = trial_set.subset(slice(k, k + 1))
        engine = spec.fast_engine(run_world, shape or _demo_shape(run_world))
        rollout = engine.rollout(params, one)
        panels.append((label, rollout.poses[0], one.cylinders[0], float(rollout.fitness[0])))
    return figures.trajectories(task, world, panels, path)


def _demo_shape(world: Any):
    from led_ros.core.network import NetworkShape

    return NetworkShape(world.network_inputs, 6, 2)


def _task_section(task: str, results: list[dict[str, Any]], values: dict[str, dict[str, list[float]]],
                  demo: dict[str, Any]) -> list[str]:
    """The task's table: ours (final, post-evaluated, turns, action difference), then the paper's.

    ``values``: the task's post-evaluation values, ``[measure][condition]``.
    """
    report = get_task(task).report
    digits = report.digits
    post, actdiff, lat = values["mean"], values["action_difference"], values["lateralisation"]
    best = _best_runs(results, task)
    protocol = report.post_protocol or f"{len(demo['fitness'])} random trials"
    head = ["condition", "final (held-out) best / mean / median", "post-evaluated best / mean / median"]
    if report.lateralisation:
        head.append("turns in the preferred direction best-robot / mean")
    head += ["action difference (mean)"] + [heading for heading, _ in report.paper_columns]
    lines = [f"## {report.title}", "", f"Post-evaluation: {protocol}.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def paper(row: str) -> list[str]:
        return [column.get(row, "–") for _, column in report.paper_columns]

    for c in CONDITIONS:
        if c not in post:
            continue
        finals = [r["summary"]["best_fitness"] for r in results
                  if r["job"]["task"] == task and r["job"]["condition"] == c]
        cells = [figures.LABELS[c], _fmt(finals, digits), _fmt(post[c], digits)]
        if report.lateralisation:
            cells.append(f"{best[c]['post']['lateralisation']:.1f} / {np.mean(lat[c]):.1f}")
        lines.append("| " + " | ".join(cells + [f"{np.mean(actdiff[c]):.4f}"] + paper(c)) + " |")
    cells = ["demonstrator", "–", f"{demo['mean']:.{digits}f}"]
    if report.lateralisation:
        cells.append(f"{demo['lateralisation']:.1f}")
    lines.append("| " + " | ".join(cells + ["0"] + paper("demonstrator")) + " |")
    return lines + (["", report.note] if report.note else []) + [""]


def _figure_names(tasks: Sequence[str]) -> list[str]:
    kinds = ("boxplot", "learning", "trajectories")
    return [f"{kind}_{task}" for task in tasks for kind in kinds] + ["action_difference"]


def report_outputs(tasks: Sequence[str]) -> list[str]:
    """Every file ``write_report`` writes for ``tasks``, relative to the campaign directory."""
    return ["REPORT.md", "results.json"] + [f"figures/{name}.png" for name in _figure_names(tasks)]


def _interval(values: list[float]) -> str:
    return f"[{values[0]:.2f}, {values[1]:.2f}]"


def _claims_section(found: list[dict[str, Any]]) -> list[str]:
    lines = ["## Claims of the paper", "",
             ("Each claim decided by its tests (below): **reproduces**, **refuted** (the paper's direction is "
              "excluded), or **undecided**, with the replications per condition that would decide it."), "",
             "| claim | level | verdict | replications to decide |", "|---|---|---|---|"]
    for c in found:
        level = "the paper's" if c["paper_level"] else "ours (the paper tests nothing here)"
        needed = "–" if c["verdict"] != "undecided" else (str(c["needed"]) if c["needed"] else "more than 1000")
        lines.append(f"| {c['claim']} | {level} | **{c['verdict']}** | {needed} |")
    lines += ["",
              "| test | n (A, B) | U | p | level | A12 [95 % CI] | first half / second half | verdict | to decide |",
              "|---|---|---|---|---|---|---|---|---|"]
    for c in found:
        for t in c["tests"]:
            needed = "–" if t["verdict"] != "undecided" else (str(t["needed"]) if t["needed"] else "> 1000")
            side = "" if t["paper_level"] else " (ours)"
            lines.append(f"| {t['label']} | {t['n'][0]}, {t['n'][1]} | {t['U']:.1f} | {t['p']:.3g} | "
                         f"{t['level']:g}{side} | {t['a12']:.2f} {_interval(t['interval'])} | "
                         f"{' / '.join(t['halves']) or '–'} | {t['verdict']} | {needed} |")
    return lines + [""]


def _failures_section(tasks: list[str], failed: dict[str, dict[str, dict[str, Any]]],
                      results: list[dict[str, Any]]) -> list[str]:
    lines = ["## Failures", "",
             ("A replication fails when its best robot's post-evaluated score is below the task's threshold "
              "(TaskReport.failure_threshold): exploration 50 cells; positioning half the demonstrator's score."), "",
             "| task | threshold | condition | failed | rate [Wilson 95 %] |", "|---|---|---|---|---|"]
    for task in tasks:
        for c in CONDITIONS:
            f = failed[task].get(c)
            if f is not None:
                lines.append(f"| {task} | {f['threshold']:.3g} | {figures.LABELS[c]} | {f['failed']} of "
                             f"{f['replications']} | {f['rate']:.2f} {_interval(f['interval'])} |")
    diverged = [f"{Job(**r['job']).name} (after iteration {r['summary']['diverged_after']})" for r in results
                if "diverged_after" in r["summary"]]
    if diverged:  # their best robots, chosen from the iterations before, are post-evaluated as any other
        lines += ["", f"Runs whose search diverged and ended early: {', '.join(diverged)}."]
    return lines + [""]


def write_report(results: list[dict[str, Any]], demonstrators: dict[str, dict[str, Any]], root: Path,
                 invocations: list[dict[str, Any]], quick: bool) -> Path:
    """Write ``root/REPORT.md``, its figures and ``root/results.json``; return the report's path.

    ``demonstrators[task]``: its post-evaluation, with ``replications``, its score on a set of its
    own per replication.  ``invocations``: the campaign's invocations so far
    (``campaign.record_invocation``), the last the one writing the report.
    """
    tasks = [t for t in TASK_NAMES if any(r["job"]["task"] == t for r in results)]
    replications = {t: max(r["job"]["seed"] for r in results if r["job"]["task"] == t) for t in tasks}
    values = {t: {m: values_by_condition(results, t, m) for m in MEASURES} for t in tasks}
    post = {t: values[t]["mean"] for t in tasks}
    actdiff = {t: values[t]["action_difference"] for t in tasks}
    paper_claims = claims(values, {t: demonstrators[t]["replications"] for t in tasks})
    failed = {t: failures(t, post[t], demonstrators[t]["mean"]) for t in tasks}

    fig_dir = root / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    for task in tasks:
        figures.boxplots(task, post[task], demonstrators[task]["mean"], fig_dir / f"boxplot_{task}.png")
        runs = {c: [root / "runs" / Job(task, c, s).name for s in range(1, replications[task] + 1)] for c in CONDITIONS}
        figures.learning_curves(task, runs, fig_dir / f"learning_{task}.png")
        _trajectory_figure(task, results, demonstrators[task], root, fig_dir / f"trajectories_{task}.png")
    figures.action_difference_bars(actdiff, fig_dir / "action_difference.png")

    steps = sum(r["summary"]["evaluation_steps"] + r["summary"]["demonstration_steps"]
                + r["summary"]["selection_steps"] for r in results)
    run_seconds = sum(r["summary"]["wall_seconds"] for r in results)
    beyond = [t for t in tasks if not get_task(t).in_paper]
    title = ("Reproduction of Pagliuca & Nolfi (2015)" if set(paper_tasks()) <= set(tasks)
             else "Pagliuca & Nolfi's (2015) conditions")
    grid = "; ".join(f"{t} x {len(CONDITIONS)} conditions x {replications[t]} replications" for t in tasks)
    lines = [f"# {title}{' (quick budget)' if quick else ''}", "",
             *([f"Beyond the paper: {', '.join(beyond)}, the paper's question asked of a task it does not have.", ""]
               if beyond else []),
             (f"{len(results)} training runs: {grid}"
              f"{' at a reduced budget (--quick)' if quick else ' at the paper budgets'}."),
             f"The runs took {run_seconds / 60:.1f} min of process time and simulated {steps:.3g} robot-steps. "
             f"Wall time, per invocation of the campaign (a run finished earlier is reused): "
             + "; ".join(f"`{i['command']}` {i['wall_seconds'] / 60:.1f} min ({i['trained']} runs trained)"
                         for i in invocations) + ".", "",
             ("Post-evaluation: the best robot of each replication, on trials held out from training. "
              "Values are best / mean / median over replications."), ""]
    if paper_claims:
        lines += _claims_section(paper_claims)
    lines += _failures_section(tasks, failed, results)
    for task in tasks:
        lines += _task_section(task, results, values[task], demonstrators[task])
    lines += ["## Mann-Whitney U between every pair of conditions", "",
              ("A12: the probability that a run of A beats one of B. The demonstrator's sample is its score on a "
               "post-evaluation set of its own per replication."), "",
              "| task | measure | A | B | U (A) | p | A12 |", "|---|---|---|---|---|---|---|"]
    for task in tasks:
        for measure, by_condition in (("performance", post[task]), ("action difference", actdiff[task])):
            present = [c for c in CONDITIONS if by_condition.get(c)]
            pairs = [(a, b, by_condition[b]) for i, a in enumerate(present) for b in present[i + 1:]]
            if measure == "performance":
                pairs += [(a, "demonstrator", demonstrators[task]["replications"]) for a in present]
            for a, b, second in pairs:
                first = by_condition[a]
                t = mann_whitney(first, second)
                label = figures.LABELS.get(b, b)
                lines.append(f"| {task} | {measure} | {figures.LABELS[a]} | {label} | {t.u:.1f} | {t.p:.3g} | "
                             f"{superiority(first, second):.2f} |")
    lines += ["", "## Figures", ""]
    for name in _figure_names(tasks):
        lines.append(f"![{name}](figures/{name}.png)")
    lines += ["", "## How the comparisons are made", "", __doc__.split("How each comparison is made:")[1].strip(), ""]
    report = root / "REPORT.md"
    report.write_text("\n".join(lines) + "\n")
    (root / "results.json").write_text(json.dumps({"claims": paper_claims, "failures": failed, "results": results,
                                                   "demonstrators": demonstrators,
                                                   "invocations": invocations}, indent=1))
    return report
