"""REPORT.md: our numbers beside the paper's, its claims tested, the figures, the cost.

How each comparison is made:

* A condition's sample is its replications' post-evaluated best robots (10 values in the full
  campaign), as in the paper's Mann-Whitney tests (df = 10).
* D is the paper's better D mode for each task (offline for exploration, online for positioning);
  both modes are reported.
* The demonstrator is one fixed controller.  To test against it with the same test, its
  post-evaluation trials are split into as many interleaved blocks as there are replications
  (block k = trials k, k + R, ...) and each block's mean is one value.
* A claim "A beats B" reproduces when A's U is above its null mean and p < the paper's level.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from led_ros.config import PAPER_CONDITIONS as CONDITIONS, RunConfig, from_dict
from led_ros.core.controller import load_controller
from led_ros.reproduce import figures
from led_ros.reproduce.postevaluation import POST_SEED
from led_ros.reproduce.stats import MannWhitney, mann_whitney
from led_ros.tasks import get_task

__all__ = ["BETTER_D", "PAPER", "claims", "demonstrator_blocks", "write_report"]

# Every number the paper reports, to put beside ours.
PAPER = {
    "exploration": {"best": {"e": 60.65, "d-offline": 51.36, "ed": 61.90},
                    "mean10": {"e": 55.09, "d-offline": 44.25, "ed": 61.28},
                    "turns_best": {"e": 100.0, "d-offline": 2.4, "ed": 0.8},
                    "turns_mean10": {"e": 90.94, "d-offline": 11.72, "ed": 0.88}},
    "positioning": {"demonstrator": 0.79, "d_learning_error": 0.0042},
}
BETTER_D = {"exploration": "d-offline", "positioning": "d-online"}


def _by_condition(results: list[dict[str, Any]], task: str, key: str) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for r in results:
        if r["job"]["task"] == task:
            out.setdefault(r["job"]["condition"], []).append(r["post"][key])
    return out


def demonstrator_blocks(values: list[float], n: int) -> list[float]:
    array = np.asarray(values)
    return [float(array[k::n].mean()) for k in range(n)]


def _claim(text: str, tests: list[tuple[str, MannWhitney, bool, float]]) -> dict[str, Any]:
    """``tests``: (label, result, first should be greater, level)."""
    rows = [{"label": label, "U": t.u, "p": t.p, "holds": (t.greater() == greater) and t.p < level,
             "level": level} for label, t, greater, level in tests]
    return {"claim": text, "reproduces": all(r["holds"] for r in rows), "tests": rows}


def claims(post: dict[str, dict[str, list[float]]], lat: dict[str, list[float]],
            actdiff: dict[str, list[float]], demo_blocks: list[float]) -> list[dict[str, Any]]:
    po = post["positioning"]
    return [
        _claim("E&D beats E and D in both tasks (p < .01)", [
            (f"{task}: E&D vs {label}", mann_whitney(post[task]["ed"], post[task][other]), True, 0.01)
            for task in ("exploration", "positioning")
            for label, other in (("E", "e"), ("D", BETTER_D[task]))]),
        _claim("E beats D in positioning (p < .05)",
               [("positioning: E vs D online", mann_whitney(po["e"], po["d-online"]), True, 0.05)]),
        _claim("E robots are lateralised while D and E&D robots are not (p < .01)", [
            ("exploration turns: E vs D offline", mann_whitney(lat["e"], lat["d-offline"]), True, 0.01),
            ("exploration turns: E vs E&D", mann_whitney(lat["e"], lat["ed"]), True, 0.01)]),
        _claim("E&D is above the demonstrator in positioning (p < .01)",
               [("positioning: E&D vs demonstrator blocks", mann_whitney(po["ed"], demo_blocks), True, 0.01)]),
        _claim("E&D acts closer to the demonstrator than D in positioning (p < .05)", [
            ("positioning action difference: E&D vs D online",
             mann_whitney(actdiff["ed"], actdiff["d-online"]), False, 0.05)]),
    ]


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
        (figures.LABELS[c], root / "runs" / f"{task}-{c}-seed{r['job']['seed']}" / "best.npz", r["post"])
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


def write_report(results: list[dict[str, Any]], demonstrators: dict[str, dict[str, Any]], root: Path,
                 wall_seconds: float, quick: bool) -> Path:
    """Write ``root/REPORT.md``, its figures and ``root/results.json``; return the report's path."""
    tasks = sorted({r["job"]["task"] for r in results})
    replications = max(r["job"]["seed"] for r in results)
    post = {t: _by_condition(results, t, "mean") for t in tasks}
    actdiff = {t: _by_condition(results, t, "action_difference") for t in tasks}
    lat = _by_condition(results, "exploration", "lateralisation")
    demo_blocks = demonstrator_blocks(demonstrators["positioning"]["fitness"], replications)
    paper_claims = claims(post, lat, actdiff["positioning"], demo_blocks)

    fig_dir = root / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    made = {}
    for task in tasks:
        made[f"boxplot_{task}"] = figures.boxplots(task, post[task], demonstrators[task]["mean"],
                                                    fig_dir / f"boxplot_{task}.png")
        runs = {c: [root / "runs" / f"{task}-{c}-seed{s}" for s in range(1, replications + 1)] for c in CONDITIONS}
        made[f"learning_{task}"] = figures.learning_curves(task, runs, fig_dir / f"learning_{task}.png")
        made[f"trajectories_{task}"] = _trajectory_figure(task, results, demonstrators[task], root,
                                                          fig_dir / f"trajectories_{task}.png")
    made["action_difference"] = figures.action_difference_bars(actdiff, fig_dir / "action_difference.png")

    steps = sum(r["summary"]["evaluation_steps"] + r["summary"]["demonstration_steps"]
                + r["summary"]["selection_steps"] for r in results)
    run_seconds = sum(r["summary"]["wall_seconds"] for r in results)
    lines = [f"# Reproduction of Pagliuca & Nolfi (2015){' (quick budget)' if quick else ''}", "",
             f"{len(results)} training runs: {', '.join(tasks)} x {len(CONDITIONS)} conditions x "
             f"{replications} replications{' at a reduced budget (--quick)' if quick else ' at the paper budgets'}.",
             f"This invocation took {wall_seconds / 60:.1f} min of wall time (runs finished earlier are reused); "
             f"the runs took {run_seconds / 60:.1f} min of "
             f"process time and simulated {steps:.3g} robot-steps.", "",
             f"Post-evaluation: the best robot of each replication, on {len(demonstrators['exploration']['fitness'])} "
             "trials (exploration) or the 180-trial systematic protocol (positioning), held out from training. "
             "Values are best / mean / median over replications.", "",
             "## Claims of the paper", "", "| claim | reproduces | tests (U, p) |", "|---|---|---|"]
    for c in paper_claims:
        tests = "; ".join(f"{t['label']}: U={t['U']:.1f}, p={t['p']:.3g}{'' if t['holds'] else ' (fails)'}"
                          for t in c["tests"])
        lines.append(f"| {c['claim']} | {'yes' if c['reproduces'] else 'no'} | {tests} |")
    lines += ["", "## Exploration (Table 1)", "",
              "| condition | performance best / mean / median | paper best / mean of 10 | "
              "turns in the preferred direction best-robot / mean | paper turns best / mean of 10 | "
              "action difference (mean) |", "|---|---|---|---|---|---|"]
    best_ex = _best_runs(results, "exploration")
    paper = PAPER["exploration"]
    for c in CONDITIONS:
        if c not in post.get("exploration", {}):
            continue
        key = "d-offline" if c.startswith("d-") else c
        paper_perf = f"{paper['best'][key]} / {paper['mean10'][key]}" if c != "d-online" else "–"
        paper_turns = f"{paper['turns_best'][key]} / {paper['turns_mean10'][key]}" if c != "d-online" else "–"
        lines.append(f"| {figures.LABELS[c]} | {_fmt(post['exploration'][c], 2)} | {paper_perf} | "
                     f"{best_ex[c]['post']['lateralisation']:.1f} / {np.mean(lat[c]):.1f} | {paper_turns} | "
                     f"{np.mean(actdiff['exploration'][c]):.4f} |")
    demo_ex = demonstrators["exploration"]
    lines.append(f"| demonstrator | {demo_ex['mean']:.2f} | – | {demo_ex['lateralisation']:.1f} | – | 0 |")
    lines += ["", "The paper's D row is its better mode (offline). Turns: 100 |L - R| / (L + R) over "
              "obstacle-avoidance turns (see led_ros/analysis.py).", "",
              "## Positioning with heading (Figures 5 and 6)", "",
              "| condition | final (held-out) best / mean / median | post-evaluated (180 systematic) best / mean / median "
              "| action difference (mean) |", "|---|---|---|---|"]
    for c in CONDITIONS:
        finals = [r["summary"]["best_fitness"] for r in results
                  if r["job"]["task"] == "positioning" and r["job"]["condition"] == c]
        if finals:
            lines.append(f"| {figures.LABELS[c]} | {_fmt(finals, 3)} | {_fmt(post['positioning'][c], 3)} | "
                         f"{np.mean(actdiff['positioning'][c]):.4f} |")
    demo_po = demonstrators["positioning"]
    lines += [f"| demonstrator | – | {demo_po['mean']:.3f} (paper: {PAPER['positioning']['demonstrator']} "
              f"over 500 trials) | 0 |", "",
              "## Mann-Whitney U between every pair of conditions", "",
              "| task | measure | A | B | U (A) | p |", "|---|---|---|---|---|---|"]
    for task in tasks:
        for measure, values in (("performance", post[task]), ("action difference", actdiff[task])):
            present = [c for c in CONDITIONS if values.get(c)]
            for i, a in enumerate(present):
                for b in present[i + 1:]:
                    t = mann_whitney(values[a], values[b])
                    lines.append(f"| {task} | {measure} | {figures.LABELS[a]} | {figures.LABELS[b]} | "
                                 f"{t.u:.1f} | {t.p:.3g} |")
            blocks = demonstrator_blocks(demonstrators[task]["fitness"], replications)
            if measure == "performance":
                for a in present:
                    t = mann_whitney(values[a], blocks)
                    lines.append(f"| {task} | performance | {figures.LABELS[a]} | demonstrator (blocks) | "
                                 f"{t.u:.1f} | {t.p:.3g} |")
    lines += ["", "## Figures", ""]
    for name, figure in made.items():
        lines.append(f"![{name}](figures/{figure.name})")
    lines += ["", "## How the comparisons are made", "", __doc__.split("How each comparison is made:")[1].strip(), ""]
    report = root / "REPORT.md"
    report.write_text("\n".join(lines) + "\n")
    (root / "results.json").write_text(json.dumps({"claims": paper_claims, "results": results,
                                                   "demonstrators": demonstrators,
                                                   "wall_seconds": wall_seconds}, indent=1))
    return report
