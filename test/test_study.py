"""led-ros study: the spec, the plan's sharing of runs, and the shipped grid end to end (--quick)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import snapshot, tiny
from domains import domain_id
from led_ros.config import CONDITIONS, load_run_config
from led_ros.core.conditions import results_fingerprint
from led_ros.core.registry import condition_spec
from led_ros.core.training import train
from led_ros.errors import UsageError
from led_ros.reproduce.campaign import QUICK, Job
from led_ros.reproduce.study import chosen_default, load_study_spec, plan_study

SHIPPED = Path(__file__).resolve().parents[1] / "config" / "study.yaml"


def spec_file(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_shipped_grid_runs_each_distinct_run_once():
    """config/study.yaml: every reading names every condition, and only what it changes is trained."""
    spec = load_study_spec(SHIPPED)
    study_plan = plan_study(spec)
    names = [j.name for j in study_plan.jobs]
    assert len(names) == len(set(names))
    # Per task: sequential (the shipped default) all five conditions; sequential-batch and
    # trial-mean their E&D; baseline E, E&D and D-then-E; eta-cov-paper E and E&D.  Positioning
    # adds position-initial (E, D online, E&D) and noise (E, E&D).  10 replications each.
    assert len(study_plan.jobs) == 2 * (5 + 1 + 1 + 3 + 2) * 10 + (3 + 2) * 10
    members = study_plan.members
    for task in ("exploration", "positioning"):
        for condition in ("e", "d-offline", "d-online", "d-then-e"):  # none of them reads ed.*
            assert members[("trial-mean", task, condition)] == members[("sequential", task, condition)][:10]
        assert members[("baseline", task, "d-online")] == members[("sequential", task, "d-online")][:10]
        assert members[("baseline", task, "e")][0].name == f"{task}-e-baseline-seed1"
        assert members[("trial-mean", task, "ed")][0] == Job(task, "ed", 1, "trial-mean",
                                                            (("ed.accumulation", "trial-mean"),))
        assert members[("sequential", task, "ed")][0] == Job(task, "ed", 1)  # the shipped default's layout
        assert [j.seed for j in members[("sequential", task, "e")]] == list(range(1, 11))
        assert members[("eta-cov-paper", task, "e")][0].name == f"{task}-e-eta-cov-paper-seed1"
    # Tasks one after the other, so a half-run study has whole readings of the first.
    tasks = [j.task for j in study_plan.jobs]
    assert tasks == sorted(tasks)


@pytest.mark.parametrize("condition", CONDITIONS)
def test_sections_a_condition_does_not_read_do_not_change_its_run(tmp_path, condition):
    """What makes sharing sound: changing every unread section leaves the run bit-identical."""
    changes = {"xnes": {"utility": "baseline", "eta_ind": 0.5}, "demonstration": {"learning_rate": 0.05},
               "ed": {"accumulation": "sequential", "learning_rate": 1.0}, "d_then_e": {"split": 0.25},
               "optimizer": "cma", "cma": {"sigma0": 0.5}}
    reads = set(condition_spec(condition).reads)
    if "search" in reads:  # the optimizer's name and the default optimizer's section
        reads |= {"optimizer", "xnes"}
    unread = {k: v for k, v in changes.items() if k not in reads}
    base = load_run_config(None, tiny(condition=condition, iterations=4))
    changed = load_run_config(None, tiny(condition=condition, iterations=4, **unread))
    assert results_fingerprint(base) == results_fingerprint(changed)
    train(base, tmp_path / "a", log=lambda _line: None)
    train(changed, tmp_path / "b", log=lambda _line: None)
    assert (tmp_path / "a" / "progress.csv").read_bytes() == (tmp_path / "b" / "progress.csv").read_bytes()
    with np.load(tmp_path / "a" / "best.npz") as a, np.load(tmp_path / "b" / "best.npz") as b:
        np.testing.assert_array_equal(a["params"], b["params"])
    # And a section it reads does change the fingerprint.
    read = {k: v for k, v in changes.items() if k in reads}
    for section, values in read.items():
        other = load_run_config(None, tiny(condition=condition, iterations=4, **{section: values}))
        assert results_fingerprint(other) != results_fingerprint(base), section



def test_allowing_few_demonstration_pairs_keeps_the_runs_fingerprint():
    """demonstration.allow_few_pairs only lets a run start: a run of a recording resumes with it set."""
    recorded = {"recording": "bags/me_driving"}
    base = load_run_config(None, tiny(condition="d-offline", demonstration=recorded))
    allowed = load_run_config(None, tiny(condition="d-offline", demonstration={**recorded, "allow_few_pairs": True}))
    assert allowed.demonstration.allow_few_pairs and results_fingerprint(allowed) == results_fingerprint(base)

BAD_SPECS = {
    "unknown key": ({"readings": [{"label": "a"}], "replicas": 3}, "unknown study key replicas"),
    "no readings": ({"readings": []}, "non-empty list of readings"),
    "bad label": ({"readings": [{"label": "a b"}]}, "label must be a name"),
    "twice": ({"readings": [{"label": "a"}, {"label": "a"}]}, "appears twice"),
    "unknown condition": ({"readings": [{"label": "a", "conditions": ["x"]}]}, "unknown condition 'x'"),
    "unknown task": ({"tasks": ["swimming"], "readings": [{"label": "a"}]}, "unknown task 'swimming'"),
    "seed override": ({"readings": [{"label": "a", "set": {"seed": 3}}]}, "the study's own"),
    "bad replications": ({"replications": 0, "readings": [{"label": "a"}]}, "replications must be a positive"),
    "reading key": ({"readings": [{"label": "a", "overrides": {}}]}, "unknown key overrides"),
}


@pytest.mark.parametrize("case", BAD_SPECS, ids=list(BAD_SPECS))
def test_bad_specs_are_one_line_errors(tmp_path, case):
    data, message = BAD_SPECS[case]
    with pytest.raises(UsageError, match=message):
        load_study_spec(spec_file(tmp_path, data))


def test_bad_overrides_fail_at_planning_before_anything_is_written(tmp_path, run_cli):
    """A reading's bad config value is caught when the plan is built: exit 2, one line, no --out."""
    spec = spec_file(tmp_path, {"readings": [{"label": "typo", "set": {"ed.acumulation": "sum"}}]})
    out = tmp_path / "out"
    result = run_cli("study", spec, "--quick", "--out", out)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "ed.acumulation" in result.stderr and "typo" in result.stderr
    assert not out.exists()
    bad_value = spec_file(tmp_path, {"readings": [{"label": "v", "set": {"ed.accumulation": "sideways"}}]})
    result = run_cli("study", bad_value, "--quick", "--out", out)
    assert result.returncode == 2 and "sideways" in result.stderr and not out.exists()


def summary_default(out: Path) -> str:
    return json.loads((out / "study.json").read_text())["chosen_default"]


@pytest.mark.slow
def test_quick_study_of_the_shipped_grid_end_to_end(tmp_path):
    out = tmp_path / "study"
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id("study"))}
    command = [sys.executable, "-m", "led_ros", "study", str(SHIPPED), "--quick", "--out", str(out), "--jobs", "2"]
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stderr
    spec = load_study_spec(SHIPPED)
    n_runs = len(plan_study(spec, QUICK).jobs)
    assert f"{n_runs} distinct runs" in result.stdout
    assert result.stdout.count("] ") >= n_runs  # one progress line per run
    report = (out / "STUDY.md").read_text()
    totals = [line for line in report.splitlines() if "| **reproduced** |" in line]
    # One claims table per reading that has both tasks and the paper's conditions.
    assert [row.split(" | ")[0][2:] for row in totals] == ["sequential", "sequential-batch", "trial-mean", "baseline"]
    assert all(" of 8** |" in row for row in totals)
    rows = [line for line in report.splitlines() if line.startswith("| sequential | ") and "A12=" in line]
    assert len(rows) == 8 and sum(row.count("U=") for row in rows) == 15  # 4 + 1 + 3 + 1 + 1 + 2 + 1 + 2 tests
    assert "**The default by the spec's rule**" in report
    assert summary_default(out) in ("sequential", "sequential-batch", "trial-mean")
    assert "## exploration: mean post-evaluated score per condition" in report
    assert "| position-initial |" in report and "| noise |" in report
    for task in ("exploration", "positioning"):
        assert (out / "figures" / f"study_{task}.png").stat().st_size > 10_000
    summary = json.loads((out / "study.json").read_text())
    assert {r["label"] for r in summary["readings"]} == {r.label for r in spec.readings}
    assert len(summary["runs"]) == n_runs
    assert not any(isinstance(v, list) for run in summary["runs"].values() for v in run["post"].values())
    assert summary["groups"]["sequential/exploration/e"] == summary["groups"]["trial-mean/exploration/e"]
    # The world a sensitivity reading changes has its own demonstrator scores, the paper's 500 random
    # trials among them.
    noisy = json.loads((out / "demonstrator-positioning-noise.json").read_text())
    plain = json.loads((out / "demonstrator-positioning.json").read_text())
    assert 0 < noisy["random_500"] < plain["random_500"] < 1
    assert f"| {plain['mean']:.3f} / {plain['random_500']:.3f} |" in report

    # Started again, the study trains nothing: every run and post-evaluation is left as it was.
    before = snapshot(out / "runs")
    again = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr
    assert snapshot(out / "runs") == before


def test_a_run_is_reused_under_a_config_that_differs_only_where_it_never_reads(tmp_path, snapshot):
    """A campaign under a new E&D default reuses its E runs; a change E reads is still refused."""
    out = tmp_path / "e"
    train(load_run_config(None, tiny(condition="e")), out, log=lambda _line: None)
    before = snapshot(out)
    lines: list[str] = []
    train(load_run_config(None, tiny(condition="e", ed={"accumulation": "sequential"})), out, log=lines.append)
    assert lines == [f"{out}: run already complete"]
    assert snapshot(out) == before
    with pytest.raises(UsageError, match="holds a run with a different configuration"):
        train(load_run_config(None, tiny(condition="e", xnes={"utility": "baseline"})), out, log=lambda _line: None)
    assert snapshot(out) == before


def claims_holding(pattern: list[list[bool]]) -> list[dict]:
    return [{"reproduces": all(tests), "tests": [{"holds": t} for t in tests]} for tests in pattern]


def test_the_default_rule_counts_claims_then_tests_then_literalness(tmp_path):
    spec = load_study_spec(spec_file(tmp_path, {"readings": [{"label": "a"}, {"label": "b"}, {"label": "c"}],
                                                "choose_default": ["b", "a", "c"]}))
    two_claims = claims_holding([[True], [True], [False, False]])
    one_claim_many_tests = claims_holding([[True], [False, True], [True, False]])
    assert chosen_default(spec, {"a": two_claims, "b": one_claim_many_tests, "c": None})[0] == "a"
    assert chosen_default(spec, {"a": one_claim_many_tests, "b": claims_holding([[True], [False, False]]),
                                 "c": None})[0] == "a"  # the same claims: more tests win
    assert chosen_default(spec, {"a": two_claims, "b": two_claims, "c": two_claims})[0] == "b"  # the most literal
    assert chosen_default(spec, {"a": None, "b": None, "c": None}) is None
    with pytest.raises(UsageError, match="not a reading"):
        load_study_spec(spec_file(tmp_path, {"readings": [{"label": "a"}], "choose_default": ["z"]}))


def test_the_shipped_rule_names_the_readings_of_s_d_most_literal_first():
    assert load_study_spec(SHIPPED).choose_default == ("sequential", "sequential-batch", "trial-mean")


def test_a_reading_may_have_more_replications_and_shares_the_first_ones(tmp_path):
    spec = load_study_spec(spec_file(tmp_path, {
        "replications": 2, "tasks": ["exploration"], "conditions": ["e", "ed"],
        "readings": [{"label": "a"}, {"label": "b", "set": {"ed.accumulation": "trial-mean"}, "replications": 4}]}))
    members = plan_study(spec).members
    assert [j.seed for j in members[("a", "exploration", "ed")]] == [1, 2]
    assert [j.name for j in members[("b", "exploration", "e")]] == [f"exploration-e-seed{s}" for s in (1, 2, 3, 4)]
    assert members[("b", "exploration", "e")][:2] == members[("a", "exploration", "e")]
    assert [j.name for j in members[("b", "exploration", "ed")]][-1] == "exploration-ed-b-seed4"
    assert len(plan_study(spec).jobs) == 2 + 2 + 4 + 2  # a: e, ed; b: e 3-4 and ed 1-4
    assert all(len(v) == 3 for v in plan_study(spec, QUICK).members.values())  # --quick: 3 of every reading
    with pytest.raises(UsageError, match="'b': replications must be a positive integer"):
        load_study_spec(spec_file(tmp_path, {"readings": [{"label": "b", "replications": 0}]}))


def test_a_study_report_we_did_not_write_is_never_overwritten(tmp_path, run_cli):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "STUDY.md").write_text("my notes")
    spec = spec_file(tmp_path, {"tasks": ["exploration"], "conditions": ["e"], "readings": [{"label": "a"}]})
    result = run_cli("study", spec, "--quick", "--out", out)
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert f"{out} is not empty and is not a led_ros campaign directory" in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["STUDY.md"] and (out / "STUDY.md").read_text() == "my notes"
