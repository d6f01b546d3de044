"""The report's figures (PNG, matplotlib): Figures 2/5 (boxplots), 3/7 (trajectories), 6 (action
difference) of the paper, and learning curves."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: no display is needed or wanted
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Rectangle

from led_ros.config import CONDITIONS
from led_ros.core.registry import CONDITIONS as CONDITION_SPECS
from led_ros.tasks import get_task

__all__ = ["action_difference_bars", "boxplots", "labelled_boxplots", "learning_curves", "trajectories"]

# Each condition's, from the registry, and the demonstrator's, which the figures draw beside them.
LABELS = {name: spec.label for name, spec in CONDITION_SPECS.items()} | {"demonstrator": "demonstrator"}
COLOURS = {name: spec.colour for name, spec in CONDITION_SPECS.items()} | {"demonstrator": "tab:gray"}


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def boxplots(task: str, post_means: dict[str, list[float]], demonstrator: float, path: Path) -> Path:
    """Post-evaluated performance of each condition's replications (Figures 2 and 5)."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    conditions = [c for c in CONDITIONS if post_means.get(c)]
    ax.boxplot([post_means[c] for c in conditions], whis=1.5)
    ax.set_xticks(range(1, len(conditions) + 1), [LABELS[c] for c in conditions])
    ax.axhline(demonstrator, color=COLOURS["demonstrator"], linestyle="--", label="demonstrator")
    ax.set_ylabel(get_task(task).report.fitness_label)
    ax.set_title(f"{task}: post-evaluated best robot of each replication")
    ax.legend(loc="lower right")
    return _save(fig, path)


def labelled_boxplots(task: str, groups: list[tuple[str, str, list[float]]], demonstrator: float | None,
                      path: Path) -> Path:
    """Boxes of (label, condition, values), coloured by condition (a study's readings side by side)."""
    fig, ax = plt.subplots(figsize=(max(5.5, 1.1 * len(groups) + 1.5), 4.5))
    box = ax.boxplot([values for _, _, values in groups], whis=1.5, patch_artist=True)
    for patch, (_, condition, _) in zip(box["boxes"], groups):
        patch.set_facecolor(COLOURS[condition])
        patch.set_alpha(0.5)
    ax.set_xticks(range(1, len(groups) + 1), [label for label, _, _ in groups], fontsize=8)
    if demonstrator is not None:
        ax.axhline(demonstrator, color=COLOURS["demonstrator"], linestyle="--", label="demonstrator")
        ax.legend(loc="lower right")
    ax.set_ylabel(get_task(task).report.fitness_label)
    ax.set_title(f"{task}: post-evaluated best robot of each replication, per reading")
    return _save(fig, path)


def learning_curves(task: str, runs: dict[str, list[Path]], path: Path) -> Path:
    """Best and mean fitness against robot-steps: median and quartiles over replications."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for condition, dirs in runs.items():
        tables = []
        for d in dirs:
            with open(d / "progress.csv") as handle:
                rows = list(csv.DictReader(handle))
            tables.append(np.array([[float(r["eval_steps"]) + float(r["demo_steps"]), float(r["best"]),
                                     float(r["mean"])] for r in rows]))
        n = min(len(t) for t in tables)
        data = np.stack([t[:n] for t in tables])  # (replications, iterations, 3)
        steps = np.median(data[:, :, 0], axis=0)
        for ax, column, title in ((axes[0], 1, "best of iteration"), (axes[1], 2, "mean of iteration")):
            q1, med, q3 = np.percentile(data[:, :, column], [25, 50, 75], axis=0)
            ax.plot(steps, med, color=COLOURS[condition], label=LABELS[condition])
            ax.fill_between(steps, q1, q3, color=COLOURS[condition], alpha=0.2)
            ax.set_title(f"{task}: {title}")
            ax.set_xlabel("robot-steps simulated")
    axes[0].set_ylabel("training fitness")
    axes[0].legend()
    return _save(fig, path)


def action_difference_bars(values: dict[str, dict[str, list[float]]], path: Path) -> Path:
    """Mean action difference from the demonstrator per task and condition (Figure 6)."""
    tasks = list(values)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.8), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        conditions = [c for c in CONDITIONS if values[task].get(c)]
        means = [np.mean(values[task][c]) for c in conditions]
        spread = [np.std(values[task][c]) for c in conditions]
        ax.bar([LABELS[c] for c in conditions], means, yerr=spread, color=[COLOURS[c] for c in conditions])
        ax.set_title(f"{task}: difference from the demonstrator's actions")
        ax.set_ylabel("normalised squared wheel-speed difference")
    return _save(fig, path)


def _draw_world(ax: plt.Axes, task: str, world: Any, cylinders: np.ndarray) -> None:
    size = world.arena_size
    ax.add_patch(Rectangle((0, 0), size, size, fill=False, color="black"))
    for centre, (colour, radius) in zip(cylinders, get_task(task).report.cylinder_styles(world, len(cylinders))):
        ax.add_patch(Circle(centre, radius, color=colour))
    ax.set_aspect("equal")
    ax.axis("off")  # the arena's own walls are the frame


def trajectories(task: str, world: Any, panels: list[tuple[str, np.ndarray, np.ndarray, float]],
                 path: Path) -> Path:
    """One panel per robot: (label, poses (N + 1, 3), cylinders, fitness) (Figures 3 and 7)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.8), squeeze=False)
    for ax, (label, poses, cylinders, fitness) in zip(axes[0], panels):
        _draw_world(ax, task, world, cylinders)
        xy = poses[~np.isnan(poses[:, 0]), :2]
        ax.plot(xy[:, 0], xy[:, 1], color="black", linewidth=0.8)
        ax.add_patch(Circle(xy[-1], world.robot_radius, color="tab:cyan", alpha=0.8))
        ax.set_title(f"{label}: {fitness:.3g}")
        if get_task(task).report.zoom_on_scene:  # the scene, not the empty arena
            box = np.vstack([xy, cylinders])
            lo, hi = box.min(axis=0) - 0.3, box.max(axis=0) + 0.3
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
    return _save(fig, path)
