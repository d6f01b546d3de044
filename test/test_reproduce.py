"""led-ros reproduce: statistics on known inputs, the --quick campaign end to end, resuming, Ray."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from deadlines import deadline
from domains import domain_id
from led_ros.errors import UsageError
from led_ros.reproduce.campaign import Budget, Job, plan, run_campaign
from led_ros.reproduce.stats import mann_whitney

TINY = Budget(replications=2, iterations=2, random_post_trials=10, selection_trials=3, initial_candidates=3)


class TestMannWhitney:
    def test_separated_groups(self):
        # U counts the pairs the first group wins.  All 9 lost: U = 0.  Exact two-sided p: the
        # most extreme of C(6, 3) = 20 equally likely rankings, at both ends: 2 / 20.
        result = mann_whitney([1, 2, 3], [4, 5, 6])
        assert result.u == 0.0 and result.p == pytest.approx(0.1)
        assert not result.greater()
        flipped = mann_whitney([4, 5, 6], [1, 2, 3])
        assert flipped.u == 9.0 and flipped.greater()

    def test_ties_count_half(self):
        # Pairs of [1, 2] against [2, 3]: 1<2, 1<3, 2=2 (half), 2<3.
        assert mann_whitney([1, 2], [2, 3]).u == 0.5

    def test_ten_against_ten_as_in_the_paper(self):
        # 10 values all above 10 others: U = 100 and exact two-sided p = 2 / C(20, 10).
        result = mann_whitney(list(range(10, 20)), list(range(10)))
        assert result.u == 100.0 and result.p == pytest.approx(2 / 184756)

    def test_empty_group_is_an_error(self):
        with pytest.raises(ValueError):
            mann_whitney([], [1.0])


def test_the_demonstrator_is_post_evaluated_on_a_set_of_its_own_per_replication(tmp_path):
    from led_ros.reproduce.postevaluation import (
        POST_SEED,
        cached_demonstrator,
        demonstrator_replications,
        post_evaluate,
    )

    scores = demonstrator_replications("positioning", 3)
    assert len(set(scores)) == 3  # three different trial sets
    assert scores[1] == post_evaluate("positioning", None, key=(POST_SEED, 9, 2))["mean"]
    assert post_evaluate("positioning", None)["mean"] not in scores  # none is the robots' own set
    cached = tmp_path / "demonstrator-positioning.json"
    assert cached_demonstrator(cached, "positioning", 2)["replications"] == scores[:2]
    assert cached_demonstrator(cached, "positioning", 3)["replications"] == scores  # extended, not redrawn
    assert json.loads(cached.read_text())["replications"] == scores
    assert cached_demonstrator(cached, "positioning", 1)["replications"] == scores[:1]
    assert len(json.loads(cached.read_text())["replications"]) == 3  # a shorter request keeps the file


def test_plan_covers_the_study_most_expensive_first():
    jobs = plan(Budget(replications=10, iterations=None, random_post_trials=500))
    assert len(jobs) == 2 * 4 * 10
    assert {(j.task, j.condition) for j in jobs} == {(t, c) for t in ("exploration", "positioning")
                                                    for c in ("e", "d-offline", "d-online", "ed")}
    costs = [j.cost for j in jobs]
    assert costs == sorted(costs, reverse=True)


def test_the_last_progress_line_leaves_no_time(tmp_path, monkeypatch):
    """Runs end in any order; in some, their costs summed pass the total by a round-off, which
    printed ``eta -1m59s``."""
    from led_ros.reproduce import campaign

    jobs = plan(campaign.QUICK)

    def summed_in_order(order: list[Job]) -> float:
        done = 0.0
        for job in order:
            done += job.cost
        return done

    orders = (random.Random(seed).sample(jobs, len(jobs)) for seed in range(100))
    order = next(o for o in orders if summed_in_order(o) > sum(job.cost for job in jobs))

    def end_in_that_order(_jobs, _budget, _root, _workers, _address, finished) -> None:
        for job in order:
            finished(job, {"summary": {"best_fitness": 1.0}, "post": {"mean": 1.0}})

    monkeypatch.setattr(campaign, "_run_local", end_in_that_order)
    lines: list[str] = []
    run_campaign(jobs, campaign.QUICK, tmp_path, log=lines.append)
    assert len(lines) == len(jobs)
    assert lines[-1].endswith(", eta 0m00s"), lines[-1]


def cli_env(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)}


@pytest.mark.slow
def test_quick_end_to_end(tmp_path):
    out = tmp_path / "quick"
    result = subprocess.run([sys.executable, "-m", "led_ros", "reproduce", "--quick", "--out", str(out)],
                            env=cli_env(domain_id("reproduce-quick")), capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert sum("eta" in line for line in lines) == 24  # one progress line per run
    report = (out / "REPORT.md").read_text()
    for heading in ("## Claims of the paper", "## Exploration (Table 1)", "## Positioning with heading",
                    "## Mann-Whitney U between every pair of conditions", "## Figures"):
        assert heading in report
    results = json.loads((out / "results.json").read_text())
    assert len(results["results"]) == 24
    claims = results["claims"]
    assert [c["claim"].split(" (")[0] for c in claims] == CLAIMS
    for claim in claims:
        assert claim["reproduces"] == all(t["holds"] for t in claim["tests"])
        assert claim["verdict"] in ("reproduces", "refuted", "undecided") and f"**{claim['verdict']}**" in report
        for test in claim["tests"]:
            assert 0 <= test["p"] <= 1 and f"| {test['p']:.3g} |" in report
            assert len(test["halves"]) == 0  # 3 replications: too few to halve
    for figure in ("boxplot_exploration", "boxplot_positioning", "learning_exploration", "learning_positioning",
                   "trajectories_exploration", "trajectories_positioning", "action_difference"):
        path = out / "figures" / f"{figure}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"figures/{figure}.png" in report
    # Run again: nothing is trained, and the report lists both invocations with their wall times.
    again = subprocess.run([sys.executable, "-m", "led_ros", "reproduce", "--quick", "--out", str(out)],
                           env=cli_env(domain_id("reproduce-quick")), capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stderr
    invocations = json.loads((out / "results.json").read_text())["invocations"]
    assert [i["trained"] for i in invocations] == [24, 0]
    assert invocations[0]["command"] == "led-ros reproduce --quick --tasks exploration positioning --jobs 2"
    assert all(i["wall_seconds"] > 0 for i in invocations)
    assert invocations[1]["wall_seconds"] < invocations[0]["wall_seconds"]
    assert f"{invocations[1]['wall_seconds'] / 60:.1f} min (0 runs trained)" in (out / "REPORT.md").read_text()


def summaries(root: Path) -> dict[str, float]:
    return {p.parent.name: p.stat().st_mtime_ns for p in (root / "runs").glob("*/summary.json")}


@pytest.mark.slow
def test_killed_campaign_resumes_and_skips_finished_runs(tmp_path):
    """Kill the campaign mid-way; started again, finished runs are not redone."""
    out = tmp_path / "campaign"
    code = ("import sys; from pathlib import Path; from led_ros.reproduce.campaign import Budget, plan, run_campaign; "
            "b = Budget(replications=2, iterations=30, random_post_trials=10, selection_trials=3, "
            "initial_candidates=3); run_campaign([j for j in plan(b) if j.task == 'exploration'], b, "
            "Path(sys.argv[1]), workers=2, log=lambda l: print(l, flush=True))")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], env=cli_env(domain_id("reproduce-killed")),
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    until = time.monotonic() + deadline(300)
    while len(summaries(out)) < 2 and time.monotonic() < until and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = summaries(out)
    assert 2 <= len(before) < 8, "the campaign should have been killed part-way"
    lines: list[str] = []
    budget = Budget(replications=2, iterations=30, random_post_trials=10, selection_trials=3,
                    initial_candidates=3)
    results = run_campaign([j for j in plan(budget) if j.task == "exploration"], budget, out, workers=2,
                           log=lines.append)
    after = summaries(out)
    assert len(after) == 8 and len(results) == 8 and len(lines) == 8
    assert all(after[name] == mtime for name, mtime in before.items())  # finished runs untouched


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one local Ray instance at a time (see test_campaign_stop.EXECUTORS)
def test_ray_executor_on_a_local_instance(tmp_path):
    ray = pytest.importorskip("ray")
    jobs = [Job("exploration", "d-online", 1), Job("positioning", "e", 1)]
    results = run_campaign(jobs, TINY, tmp_path, executor="ray", workers=2, log=lambda _l: None)
    local = run_campaign(jobs, TINY, tmp_path / "local", executor="local", workers=1, log=lambda _l: None)
    ray.shutdown()
    for a, b in zip(results, local):
        assert a["job"] == b["job"]
        assert a["post"] == b["post"]  # same seed, same results, whatever ran it
        assert a["summary"]["best_fitness"] == b["summary"]["best_fitness"]


def test_ties_use_the_tie_corrected_approximation():
    from scipy import stats

    a, b = [100.0, 100.0, 98.0, 100.0], [20.0, 100.0, 15.0, 30.0]
    expected = stats.mannwhitneyu(a, b, alternative="two-sided", method="asymptotic")
    assert mann_whitney(a, b).p == pytest.approx(expected.pvalue)


CLAIMS = ["E&D beats E and D in both tasks", "E beats D in positioning",
          "E robots are lateralised while D and E&D robots are not", "E&D is above the demonstrator in positioning",
          "E&D acts closer to the demonstrator than D in positioning",
          "E&D beats E and D at the end of training in positioning",
          "E and D differ at the end of training in positioning",
          "E acts farther from the demonstrator than D and E&D in positioning"]


def synthetic(ed_shift: float) -> tuple[dict, dict]:
    """Ten replications per condition: E&D sits ed_shift above E, which sits above D.

    Returns (values[task][measure][condition], the demonstrator's score per replication per task).
    """
    base = [float(v) for v in range(10)]
    post = {"e": [v + 20 for v in base], "d-offline": base, "d-online": base, "ed": [v + 20 + ed_shift for v in base]}
    lat = {"e": [95.0 + v / 10 for v in base], "d-offline": [5.0 + v for v in base], "ed": [1.0 + v / 10 for v in base],
           "d-online": base}
    actdiff = {"e": [0.2] * 10, "d-online": [0.05 + v / 1000 for v in base], "ed": [0.01 + v / 1000 for v in base],
               "d-offline": [0.05] * 10}
    values = {"exploration": {"mean": dict(post), "lateralisation": lat, "action_difference": dict(actdiff),
                              "final": dict(post)},
              "positioning": {"mean": dict(post), "lateralisation": {}, "action_difference": actdiff,
                              "final": dict(post)}}
    demo = [10.0 + k / 10 for k in range(10)]  # 10.0 .. 10.9
    return values, {"exploration": demo, "positioning": demo}


def by_claim(found: list[dict]) -> dict[str, dict]:
    return {c["claim"].split(" (")[0]: c for c in found}


def test_claims_reproduce_only_in_the_papers_direction_at_its_level():
    from led_ros.reproduce.report import claims

    values, demo = synthetic(ed_shift=20)
    found = claims(values, demo)
    assert [c["claim"].split(" (")[0] for c in found] == CLAIMS
    assert [len(c["tests"]) for c in found] == [4, 1, 3, 1, 1, 2, 1, 2]
    assert [c["verdict"] for c in found] == ["reproduces"] * 8
    assert [c["paper_level"] for c in found] == [True, True, False, True, False, True, True, False]
    # E&D below E by as much: the wrong direction, and its interval excludes the paper's: refuted.
    values, demo = synthetic(ed_shift=-15)
    first = claims(values, demo)[0]
    assert first["verdict"] == "refuted" and not first["reproduces"]
    e_vs_ed = [t for t in first["tests"] if t["label"].endswith("E&D vs E")]
    assert len(e_vs_ed) == 2 and all(t["p"] < 0.01 and t["verdict"] == "refuted" for t in e_vs_ed)
    assert all(t["interval"][1] < 0.5 for t in e_vs_ed)
    # Overlapping samples: the right direction but not at p < .01: undecided, with what would decide.
    values, demo = synthetic(ed_shift=2)
    first = claims(values, demo)[0]
    e_vs_ed = [t for t in first["tests"] if t["label"].endswith("E&D vs E")]
    assert all(t["U"] > 50 and t["p"] > 0.01 and t["verdict"] == "undecided" for t in e_vs_ed)
    assert all(t["needed"] is not None and t["needed"] > 10 for t in e_vs_ed)
    assert first["verdict"] == "undecided" and first["needed"] == max(t["needed"] for t in e_vs_ed)
    # As lateralised as E: E vs E&D undecided, and E&D above D (the paper's E&D is below it) refuted.
    values, demo = synthetic(ed_shift=20)
    values["exploration"]["lateralisation"]["ed"] = values["exploration"]["lateralisation"]["e"]
    third = by_claim(claims(values, demo))["E robots are lateralised while D and E&D robots are not"]
    assert [t["verdict"] for t in third["tests"]] == ["reproduces", "undecided", "refuted"]
    assert third["verdict"] == "refuted"
    # The action difference is a "lower is closer" test: E&D above D refutes the fifth claim.
    values["positioning"]["action_difference"]["ed"] = [0.2 + v / 1000 for v in range(10)]
    assert by_claim(claims(values, demo))["E&D acts closer to the demonstrator than D in positioning"][
        "verdict"] == "refuted"
    # E&D among the demonstrator's scores: not above it.
    values, demo = synthetic(ed_shift=-19.5)
    values["positioning"]["mean"]["ed"] = [10.05 + v / 10 for v in range(10)]
    assert not by_claim(claims(values, demo))["E&D is above the demonstrator in positioning"]["reproduces"]
    # At the end of training the claims read the final scores, not the post-evaluated ones.
    values, demo = synthetic(ed_shift=20)
    values["positioning"]["final"]["ed"] = values["positioning"]["final"]["e"]
    values["positioning"]["final"]["d-online"] = values["positioning"]["final"]["e"]
    found = by_claim(claims(values, demo))
    assert found["E&D beats E and D at the end of training in positioning"]["verdict"] == "undecided"
    assert found["E and D differ at the end of training in positioning"]["verdict"] == "undecided"
    assert found["E&D beats E and D in both tasks"]["verdict"] == "reproduces"


def test_each_half_of_the_seeds_is_decided_alone():
    from led_ros.reproduce.report import claims

    values, demo = synthetic(ed_shift=20)
    # E&D far above E in seeds 1-5 only.
    values["exploration"]["mean"]["ed"] = [v + 40 for v in range(5)] + [v + 20 for v in range(5, 10)]
    test = next(t for t in claims(values, demo)[0]["tests"] if t["label"] == "exploration: E&D vs E")
    assert test["halves"] == ["reproduces", "undecided"]


def test_a_claim_is_tested_only_with_every_task_it_needs():
    from led_ros.reproduce.report import claims

    values, demo = synthetic(ed_shift=20)
    only = claims({"exploration": values["exploration"]}, demo)
    # Exploration alone: the lateralisation claim only (the first needs positioning too).
    assert [c["claim"] for c in only] == [
        "E robots are lateralised while D and E&D robots are not (Table 1; level ours: p < .01)"]


def test_failures_are_counted_below_each_tasks_threshold():
    from led_ros.reproduce.report import failures

    exploration = failures("exploration", {"e": [45.0, 49.9, 50.0, 61.0], "ed": [59.0] * 4}, 54.0)
    assert exploration["e"]["failed"] == 2 and exploration["e"]["threshold"] == 50.0
    assert exploration["ed"]["failed"] == 0 and exploration["ed"]["interval"][0] == 0.0
    # Positioning: below half the demonstrator's score.
    positioning = failures("positioning", {"e": [0.1, 0.39, 0.41]}, 0.8)
    assert positioning["e"]["threshold"] == pytest.approx(0.4) and positioning["e"]["failed"] == 2
    assert failures("avoidance", {"e": [0.1]}, 0.7) == {}


def test_tasks_sharing_a_claim_state_it_alike():
    from led_ros.tasks import TASK_NAMES, get_task

    texts: dict[int, set[str]] = {}
    for task in TASK_NAMES:
        for test in get_task(task).report.claims:
            texts.setdefault(test.order, set()).add(test.claim)
            assert test.measure in ("mean", "lateralisation", "action_difference", "final")
    assert all(len(t) == 1 for t in texts.values()), texts


def test_a_report_we_did_not_write_is_never_overwritten(tmp_path, run_cli):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "REPORT.md").write_text("my report")
    result = run_cli("reproduce", "--quick", "--out", out)
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert f"{out} is not empty and is not a led_ros campaign directory" in result.stderr
    assert (out / "REPORT.md").read_text() == "my report" and sorted(p.name for p in out.iterdir()) == ["REPORT.md"]


def test_a_campaign_replaces_only_the_files_its_marker_lists(tmp_path):
    from led_ros.reproduce.campaign import CAMPAIGN_MARKER, claim_campaign_dir

    out = tmp_path / "campaign"
    claim_campaign_dir(out, ["REPORT.md", "figures/a.png"], [], TINY)
    assert json.loads((out / CAMPAIGN_MARKER).read_text())["files"] == ["REPORT.md", "figures/a.png"]
    (out / "REPORT.md").write_text("ours")
    (out / "notes.txt").write_text("mine")  # a user's file beside ours: left alone, and no obstacle
    claim_campaign_dir(out, ["REPORT.md", "figures/a.png"], [], TINY)
    (out / "study.json").write_text("mine too")  # at a path a later command would write: refused
    with pytest.raises(UsageError, match="study.json was not written by a led_ros campaign"):
        claim_campaign_dir(out, ["STUDY.md", "study.json"], [], TINY)
    assert (out / "study.json").read_text() == "mine too" and (out / "notes.txt").read_text() == "mine"
    # A marker of format 1 (before the list) owns the outputs it has.
    (out / CAMPAIGN_MARKER).write_text(json.dumps({"format": 1, "invocations": []}))
    claim_campaign_dir(out, ["REPORT.md", "results.json"], [], TINY)
    marker = json.loads((out / CAMPAIGN_MARKER).read_text())
    assert marker["format"] == 2 and marker["files"] == ["REPORT.md", "results.json"] and marker["invocations"] == []
    (out / CAMPAIGN_MARKER).write_text("{cut")
    with pytest.raises(UsageError, match="is damaged"):
        claim_campaign_dir(out, ["REPORT.md"], [], TINY)


def test_a_task_may_have_replications_of_its_own():
    budget = Budget(replications=2, iterations=2, random_post_trials=10, task_replications=(("positioning", 3),))
    jobs = plan(budget)
    assert sorted({j.seed for j in jobs if j.task == "exploration"}) == [1, 2]
    assert sorted({j.seed for j in jobs if j.task == "positioning"}) == [1, 2, 3]
    assert budget.replications_of("avoidance") == 2


def test_replications_on_the_command_line(run_cli, tmp_path):
    for args, message in ((["3", "4"], "one N for every task"), (["chess=3"], "unknown task 'chess'"),
                          (["positioning=0"], "expected a positive integer")):
        result = run_cli("reproduce", "--quick", "--replications", *args, "--out", tmp_path / "out")
        assert result.returncode == 2 and result.stderr.count("\n") == 1 and message in result.stderr, result.stderr
    assert not (tmp_path / "out").exists()


def test_every_claims_level_is_the_one_written():
    """Samples with .01 < p < .05 on the paper's side: a test at .05 reproduces, one at .01 does not
    (issue 33: claim 1 at .05 instead of .01 was caught by nothing)."""
    from scipy import stats

    from led_ros.reproduce.report import _test_row
    from led_ros.tasks import TASK_NAMES, get_task

    spread = stats.norm.ppf((np.arange(15) + 0.5) / 15)
    high, low = list(0.9 + spread), list(np.random.default_rng(1).permutation(spread))
    assert 0.01 < mann_whitney(high, low).p < 0.05
    seen = set()
    for task in TASK_NAMES:
        for test in get_task(task).report.claims:
            a, b = (low, high) if test.a_greater is False else (high, low)
            row = _test_row(test, a, b)
            assert row["verdict"] == ("reproduces" if test.level == 0.05 else "undecided"), test.label
            seen.add(test.level)
    assert seen == {0.01, 0.05}
