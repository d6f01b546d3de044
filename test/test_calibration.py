"""The calibration of a task's unstated details against the paper's demonstrator score (issue 27)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from led_ros.cli import main
from led_ros.errors import UsageError
from led_ros.reproduce.calibration import (
    Combination,
    bootstrap_interval,
    choose,
    departures,
    load_calibration_spec,
    ties,
    world_of,
)
from led_ros.tasks.positioning.world import PositioningConfig

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "config" / "calibration.yaml"

TWO_DIMENSIONS = """\
task: positioning
target: 0.79
target_rounding: 0.005
trials: {trials}
seed: 1000
bootstrap: 200
dimensions:
  - name: norm
    readings:
      - {{label: initial, set: {{position_norm: initial}}}}
      - {{label: 5 cm, set: {{position_norm: fixed, position_scale: 0.05}}}}
  - name: side
    literal: toward
    readings:
      - {{label: away, set: {{demonstrator_side: away-from-blue}}}}
      - {{label: toward, set: {{demonstrator_side: toward-blue}}}}
"""


def spec_file(tmp_path: Path, trials: int = 500, text: str = TWO_DIMENSIONS) -> Path:
    path = tmp_path / "calibration.yaml"
    path.write_text(text.format(trials=trials))
    return path


def scored(*rows: tuple[tuple[int, ...], int, float, float, float]) -> list[Combination]:
    return [Combination(*row) for row in rows]


def test_a_tie_goes_to_the_fewest_departures_then_to_the_spec_order(tmp_path):
    spec = load_calibration_spec(spec_file(tmp_path))
    # Three tie (their intervals meet [0.785, 0.795]); the one nearest 0.79 departs from the literal side.
    rows = scored(((0, 0), 1, 0.790, 0.78, 0.80), ((1, 1), 0, 0.775, 0.76, 0.786), ((0, 1), 0, 0.805, 0.794, 0.82),
                  ((1, 0), 1, 0.60, 0.58, 0.62))
    best, reason = choose(spec, rows)
    assert best.choice == (0, 1)  # no departure, and (0, 1) comes before (1, 1)
    assert "3 combinations tie" in reason


def test_with_no_tie_the_closest_mean_wins(tmp_path):
    spec = load_calibration_spec(spec_file(tmp_path))
    rows = scored(((0, 1), 0, 0.95, 0.94, 0.96), ((1, 0), 1, 0.72, 0.71, 0.73), ((1, 1), 0, 0.88, 0.87, 0.89))
    best, reason = choose(spec, rows)
    assert best.choice == (1, 0) and "closest" in reason
    # Equally close: the fewer departures, whatever the order.
    rows = scored(((0, 0), 1, 0.70, 0.69, 0.71), ((1, 1), 0, 0.70, 0.69, 0.71))
    assert choose(spec, rows)[0].choice == (1, 1)


def test_ties_meet_the_printed_values_rounding_interval(tmp_path):
    spec = load_calibration_spec(spec_file(tmp_path))
    assert ties(spec, Combination((0, 0), 0, 0.70, 0.60, 0.785))
    assert not ties(spec, Combination((0, 0), 0, 0.70, 0.60, 0.7849))
    assert ties(spec, Combination((0, 0), 0, 0.90, 0.795, 0.99))
    assert not ties(spec, Combination((0, 0), 0, 0.90, 0.7951, 0.99))


def test_departures_count_only_dimensions_with_a_literal_reading(tmp_path):
    spec = load_calibration_spec(spec_file(tmp_path))
    assert [departures(spec, c) for c in ((0, 0), (1, 0), (0, 1), (1, 1))] == [1, 1, 0, 0]
    world = world_of(spec, (1, 1))
    assert (world.position_norm, world.position_scale, world.demonstrator_side) == ("fixed", 0.05, "toward-blue")
    # The rest is the shipped positioning config's.
    assert world.trial_steps == 1000 and world.trials_per_evaluation == 9


def test_bootstrap_interval_brackets_the_mean():
    values = np.random.default_rng(3).uniform(0, 1, 500)
    low, high = bootstrap_interval(values, 2000)
    assert low < values.mean() < high
    # The standard error of a uniform mean over 500 values is 0.0129: the interval spans about 4 of them.
    assert 0.04 < high - low < 0.06
    assert bootstrap_interval(values, 2000) == (low, high)


def test_the_shipped_spec_holds_every_reading_issue_27_names():
    spec = load_calibration_spec(SHIPPED)
    by_name = {d.name: d for d in spec.dimensions}
    assert [r.overrides for r in by_name["dP normalisation"].readings] == [
        (("position_norm", "initial"),), (("position_norm", "fixed"), ("position_scale", 0.05)),
        (("position_norm", "fixed"), ("position_scale", 0.29)), (("position_norm", "fixed"), ("position_scale", 1.5)),
        (("position_norm", "arena"),)]
    assert by_name["dP normalisation"].literal is None
    assert by_name["theta sign"].literal == "right-positive"
    assert by_name["destination side"].literal == "toward blue"
    assert (spec.target, spec.trials, spec.seed) == (0.79, 500, 1000)


@pytest.mark.parametrize("change, message", [
    ("target: 0.79", "unknown calibration key colour"),
    ("task: positioning", "calibration task must be one of"),
    ("trials: 500", "calibration trials must be an integer"),
    ("    literal: toward", "literal 'never' is not one of its readings"),
    ("      - {label: 5 cm, set: {position_norm: fixed, position_scale: 0.05}}", "position_norm"),
])
def test_bad_specs_are_refused_before_anything_runs(tmp_path, change, message):
    text = TWO_DIMENSIONS.format(trials=500)
    bad = {"target: 0.79": "target: 0.79\ncolour: red", "task: positioning": "task: chess",
           "trials: 500": "trials: many", "    literal: toward": "    literal: never",
           "      - {label: 5 cm, set: {position_norm: fixed, position_scale: 0.05}}":
               "      - {label: 5 cm, set: {position_norm: sideways}}"}[change]
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(change, bad))
    with pytest.raises(UsageError, match=message):
        load_calibration_spec(path)


def test_calibrate_scores_every_combination_and_writes_the_choice(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["calibrate", str(spec_file(tmp_path, trials=18)), "--out", str(out)]) == 0
    data = json.loads((out / "calibration.json").read_text())
    assert len(data["rows"]) == 4
    means = {(r["readings"]["norm"], r["readings"]["side"]): r["mean"] for r in data["rows"]}
    # A 5 cm scale is far stricter than the starting distance, so the same demonstrator scores less.
    assert means[("5 cm", "away")] < means[("initial", "away")]
    assert data["chosen"] in [r["readings"] for r in data["rows"]]
    report = (out / "CALIBRATION.md").read_text()
    assert "**Chosen:**" in report and "| norm | side | departures |" in report
    assert "calibrate: 4/4 combinations scored" in capsys.readouterr().out


def test_calibrate_never_overwrites_a_users_report(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "CALIBRATION.md").write_text("mine")
    assert main(["calibrate", str(spec_file(tmp_path, trials=9)), "--out", str(out)]) == 2
    assert (out / "CALIBRATION.md").read_text() == "mine"
    assert "is not empty and is not a led_ros campaign directory" in capsys.readouterr().err


def test_the_default_world_is_the_calibrations_choice():
    """PositioningConfig's defaults and config/positioning.yaml carry the committed choice."""
    chosen = json.loads((ROOT / "docs" / "results" / "calibration" / "calibration.json").read_text())["world"]
    shipped = yaml.safe_load((ROOT / "config" / "positioning.yaml").read_text())["world"]
    default = PositioningConfig()
    for key, value in chosen.items():
        assert getattr(default, key) == value, key
        assert shipped.get(key, value) == value, key
    assert (shipped["position_norm"], shipped["position_scale"]) == ("fixed", 0.05)
