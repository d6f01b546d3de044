"""``led-ros calibrate``: a task's unstated details read against the paper's one measurement of it.

The paper measures its positioning task once: "the average performance of the demonstrator robot
calculated over 500 trials is 0.79".  The details that set how hard the task is (dP's
normalisation, the readings of the demonstrator's formulas, motor noise) are not printed.  A
calibration spec (``config/calibration.yaml``) lists them as dimensions, each a list of readings
(world overrides); the calibration scores the demonstrator on every combination and picks one by
the spec's rule, which no learning result enters:

* each combination's demonstrator is scored on the ``trials`` random trials of the set
  (``seed``,), with a percentile-bootstrap 95 % interval of the mean over trials;
* a combination *ties* with the paper when that interval meets the printed value's rounding
  interval (``target`` +- ``target_rounding``): our 500 trials and the paper's cannot tell them
  apart;
* among the tied combinations the most literal wins: the fewest departures from the dimensions'
  ``literal`` readings (a dimension without one counts none), then the earliest in the spec's
  order (dimension by dimension, reading by reading);
* when none ties, the closest mean wins, ties broken the same way.

The demonstrator reads the exact state, never the sensors, so readings of the robot's own sensing
(camera resolution and range, sensor noise) cannot change its score: they are not dimensions here,
and stay at their literal readings.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from led_ros.config import TASKS, load_run_config, load_yaml
from led_ros.core.network import NetworkShape
from led_ros.errors import UsageError, shown, shown_key
from led_ros.reproduce.campaign import FULL, claim_campaign_dir, config_file
from led_ros.tasks import get_task

__all__ = ["CalibrationSpec", "Combination", "Dimension", "Reading", "calibrate", "choose", "load_calibration_spec",
           "score_combinations"]

_SPEC_KEYS = ("task", "target", "target_rounding", "trials", "seed", "bootstrap", "dimensions")


@dataclass(frozen=True)
class Reading:
    """One reading of a dimension: a label and the world values it sets."""

    label: str
    overrides: tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Dimension:
    """An unstated detail: its readings in the spec's order, and the literal one's label (or None)."""

    name: str
    readings: tuple[Reading, ...]
    literal: str | None


@dataclass(frozen=True)
class CalibrationSpec:
    task: str
    target: float
    target_rounding: float
    trials: int
    seed: int
    bootstrap: int
    dimensions: tuple[Dimension, ...]


@dataclass(frozen=True)
class Combination:
    """One reading of every dimension, scored: its index per dimension, departures and the score."""

    choice: tuple[int, ...]
    departures: int
    mean: float
    low: float
    high: float


def _mapping(value: Any, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise UsageError(f"calibration {what} must be a mapping, got {shown(value)}")
    return value


def load_calibration_spec(path: Path) -> CalibrationSpec:
    """Read and check a calibration spec (see the module docstring); UsageError names the bad entry."""
    data = load_yaml(path, "calibration spec")
    unknown = [k for k in data if k not in _SPEC_KEYS]
    if unknown:
        raise UsageError(f"unknown calibration key {shown_key(unknown[0])}; valid keys: {', '.join(_SPEC_KEYS)}")
    task = data.get("task")
    if task not in TASKS:
        raise UsageError(f"calibration task must be one of {', '.join(TASKS)}, got {shown(task)}")
    numbers: dict[str, Any] = {}  # a float or an int, as each key's kind
    for key, kind, default in (("target", float, None), ("target_rounding", float, 0.0), ("trials", int, 500),
                               ("seed", int, None), ("bootstrap", int, 2000)):
        value = data.get(key, default)
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or (kind is int and not isinstance(value, int))):
            raise UsageError(f"calibration {key} must be a{'n integer' if kind is int else ' number'}, "
                             f"got {shown(value)}")
        if value < 0 or (kind is int and value < 1 and key != "seed"):
            raise UsageError(f"calibration {key} must be {'>= 0' if kind is float or key == 'seed' else '>= 1'}, "
                             f"got {shown(value)}")
        numbers[key] = kind(value)
    entries = data.get("dimensions")
    if not isinstance(entries, list) or not entries:
        raise UsageError("a calibration needs a non-empty list of dimensions")
    dimensions = []
    for entry in entries:
        entry = _mapping(entry, "dimension")
        name, literal, values = entry.get("name"), entry.get("literal"), entry.get("readings")
        if not isinstance(name, str) or not name:
            raise UsageError(f"a calibration dimension needs a name, got {shown(name)}")
        if not isinstance(values, list) or not values:
            raise UsageError(f"calibration dimension {shown(name)} needs a non-empty list of readings")
        readings = []
        for value in values:
            value = _mapping(value, f"reading of {shown(name)}")
            label, overrides = value.get("label"), _mapping(value.get("set", {}), f"set of {shown(name)}")
            if not isinstance(label, str) or not label:
                raise UsageError(f"every reading of calibration dimension {shown(name)} needs a label")
            readings.append(Reading(label, tuple(sorted(overrides.items()))))
        labels = [r.label for r in readings]
        if len(set(labels)) != len(labels):
            raise UsageError(f"calibration dimension {shown(name)} repeats a reading's label")
        if literal is not None and literal not in labels:
            raise UsageError(f"calibration dimension {shown(name)}: literal {shown(literal)} "
                             "is not one of its readings")
        dimensions.append(Dimension(name, tuple(readings), literal))
    spec = CalibrationSpec(task, numbers["target"], numbers["target_rounding"], numbers["trials"], numbers["seed"],
                           numbers["bootstrap"], tuple(dimensions))
    for choice in _choices(spec):  # every combination must be a valid world, before anything runs
        world_of(spec, choice)
    return spec


def _choices(spec: CalibrationSpec) -> list[tuple[int, ...]]:
    return list(itertools.product(*(range(len(d.readings)) for d in spec.dimensions)))


def world_of(spec: CalibrationSpec, choice: tuple[int, ...]) -> Any:
    """The task's shipped world with the chosen reading of every dimension."""
    overrides = {f"world.{key}": value
                 for d, i in zip(spec.dimensions, choice) for key, value in d.readings[i].overrides}
    try:
        return load_run_config(config_file(spec.task), {"task": spec.task, **overrides}).world
    except UsageError as exc:
        labels = ", ".join(d.readings[i].label for d, i in zip(spec.dimensions, choice))
        raise UsageError(f"calibration combination ({labels}): {exc}") from None


def departures(spec: CalibrationSpec, choice: tuple[int, ...]) -> int:
    """How many dimensions a combination reads otherwise than literally."""
    return sum(d.literal is not None and d.readings[i].label != d.literal for d, i in zip(spec.dimensions, choice))


def bootstrap_interval(values: np.ndarray, resamples: int, seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap 95 % interval of the mean of ``values``."""
    rng = np.random.default_rng(seed)
    means = rng.choice(values, (resamples, len(values))).mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def score_combinations(spec: CalibrationSpec, log: Callable[[str], None] = print) -> list[Combination]:
    """Every combination of the spec, its demonstrator scored on the spec's trials, in spec order."""
    task = get_task(spec.task)
    scored = []
    choices = _choices(spec)
    for n, choice in enumerate(choices, 1):
        world = world_of(spec, choice)
        engine = task.fast_engine(world, NetworkShape(world.network_inputs, 6, 2))
        fitness = engine.evaluate_demonstrator(task.make_trials(world, spec.seed, spec.trials))
        low, high = bootstrap_interval(fitness, spec.bootstrap)
        scored.append(Combination(choice, departures(spec, choice), float(fitness.mean()), low, high))
        if n % 20 == 0 or n == len(choices):
            log(f"calibrate: {n}/{len(choices)} combinations scored")
    return scored


def ties(spec: CalibrationSpec, combination: Combination) -> bool:
    """Whether the combination's interval meets the paper's value as printed (its rounding interval)."""
    return (combination.low <= spec.target + spec.target_rounding
            and combination.high >= spec.target - spec.target_rounding)


def choose(spec: CalibrationSpec, scored: list[Combination]) -> tuple[Combination, str]:
    """The rule of the module docstring: (the chosen combination, why it won)."""
    tied = [c for c in scored if ties(spec, c)]
    if tied:
        best = min(tied, key=lambda c: (c.departures, c.choice))
        return best, (f"{len(tied)} combinations tie with the paper's {spec.target} (their 95 % interval meets "
                      f"[{spec.target - spec.target_rounding:g}, {spec.target + spec.target_rounding:g}]); "
                      f"this one departs least from the literal readings ({best.departures}), "
                      "then comes first in the spec's order")
    best = min(scored, key=lambda c: (abs(c.mean - spec.target), c.departures, c.choice))
    return best, f"none ties with the paper's {spec.target}; this one's mean is the closest"


def _labels(spec: CalibrationSpec, choice: tuple[int, ...]) -> list[str]:
    return [d.readings[i].label for d, i in zip(spec.dimensions, choice)]


def write_calibration(spec: CalibrationSpec, scored: list[Combination], root: Path) -> Path:
    """Write ``root/CALIBRATION.md`` (the choice, the closest rows, each reading's effect) and
    ``root/calibration.json`` (every row); return the report's path."""
    best, reason = choose(spec, scored)
    names = [d.name for d in spec.dimensions]
    overrides = {key: value for d, i in zip(spec.dimensions, best.choice) for key, value in d.readings[i].overrides}
    lines = [f"# Calibration of the {spec.task} task", "",
             (f"The demonstrator of each of {len(scored)} combinations of the task's unstated details, scored on "
              f"{spec.trials} random trials (set {spec.seed}), against the paper's {spec.target} "
              f"(the rule: led_ros/reproduce/calibration.py)."), "",
             (f"**Chosen:** {', '.join(f'{n}: {label}' for n, label in zip(names, _labels(spec, best.choice)))}: "
              f"{best.mean:.3f} [{best.low:.3f}, {best.high:.3f}]. {reason[0].upper() + reason[1:]}."), "",
             "World values: " + ", ".join(f"`{k}: {v}`" for k, v in overrides.items()) + ".", "",
             "## The 20 combinations closest to the paper", "",
             "| " + " | ".join(names) + " | departures | mean | 95 % interval | ties |",
             "|" + "---|" * (len(names) + 4)]
    for c in sorted(scored, key=lambda c: (abs(c.mean - spec.target), c.departures, c.choice))[:20]:
        lines.append("| " + " | ".join(_labels(spec, c.choice)) + f" | {c.departures} | {c.mean:.3f} | "
                     f"[{c.low:.3f}, {c.high:.3f}] | {'yes' if ties(spec, c) else 'no'} |")
    lines += ["", "## Each reading's effect", "",
              "The mean demonstrator score over the combinations that take the reading, with the lowest and highest.",
              "", "| dimension | reading | literal | mean | lowest | highest |", "|---|---|---|---|---|---|"]
    for k, d in enumerate(spec.dimensions):
        for i, r in enumerate(d.readings):
            means = [c.mean for c in scored if c.choice[k] == i]
            lines.append(f"| {d.name} | {r.label} | {'yes' if r.label == d.literal else ''} | {np.mean(means):.3f} | "
                         f"{min(means):.3f} | {max(means):.3f} |")
    report = root / "CALIBRATION.md"
    report.write_text("\n".join(lines) + "\n")
    rows = [{"readings": dict(zip(names, _labels(spec, c.choice))), "departures": c.departures, "mean": c.mean,
             "interval": [c.low, c.high], "ties": ties(spec, c)} for c in scored]
    (root / "calibration.json").write_text(json.dumps({"chosen": dict(zip(names, _labels(spec, best.choice))),
                                                       "world": overrides, "reason": reason, "rows": rows}, indent=1))
    return report


def calibrate(spec_path: Path, out: Path, log: Callable[[str], None] = print) -> Path:
    """Score every combination of the spec into ``out`` and return the path of its CALIBRATION.md."""
    spec = load_calibration_spec(spec_path)
    claim_campaign_dir(out, ["CALIBRATION.md", "calibration.json"], [], FULL)
    log(f"calibrate: {len(_choices(spec))} combinations of {len(spec.dimensions)} dimensions, "
        f"{spec.trials} trials each, into {out}")
    report = write_calibration(spec, score_combinations(spec, log), out)
    log(f"calibrate: report written to {report}")
    return report
