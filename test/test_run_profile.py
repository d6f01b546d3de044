"""``led-ros bench --profile-run``: one short campaign job, its wall time split into stages."""

from __future__ import annotations

import re
import time

import pytest

from led_ros import run_profile
from led_ros.reproduce import campaign


def test_the_clock_charges_the_innermost_stage_and_loses_nothing() -> None:
    clock = run_profile.StageClock()
    started = time.perf_counter()
    inner = clock.timed("optimizer", lambda: time.sleep(0.02))

    def outer() -> None:
        time.sleep(0.02)
        inner()

    clock.timed("engine", outer)()
    time.sleep(0.01)
    seconds = clock.stop()
    wall = time.perf_counter() - started
    assert seconds["optimizer"] >= 0.02
    assert 0.02 <= seconds["engine"] < 0.02 + seconds["optimizer"]  # the inner stage's time is not the outer's
    assert seconds["other"] >= 0.01
    assert sum(seconds.values()) == pytest.approx(wall, abs=1e-3)


@pytest.mark.parametrize("condition,charged,idle", [
    ("ed", run_profile.STAGES, ()),
    ("d-offline", tuple(s for s in run_profile.STAGES if s != "optimizer"), ("optimizer",)),
])
def test_a_profiled_job_accounts_for_its_wall_time(condition, charged, idle, monkeypatch):
    """On a tiny job (the quick campaign's selection, candidates and post-evaluation), every stage
    the condition has takes time, the others none, and the rows with "other" are the wall time."""
    monkeypatch.setattr(campaign, "FULL", campaign.QUICK)
    report = run_profile.profile_run(condition, "exploration", iterations=1)
    seconds = report["stage_seconds"]
    assert tuple(seconds) == run_profile.STAGES
    assert all(seconds[stage] > 0 for stage in charged), seconds
    assert all(seconds[stage] == 0 for stage in idle), seconds
    assert sum(seconds.values()) == pytest.approx(report["wall_seconds"], abs=1e-3)
    rows = [line.split()[0] for line in report["lines"][2:]]
    assert rows == [stage.split()[0] for stage in run_profile.STAGES]


def test_the_command_prints_the_table(run_cli):
    """``led-ros bench --profile-run`` at the paper's budget, for one iteration of the cheapest job."""
    result = run_cli("bench", "--profile-run", "d-online", "positioning", "--iterations", "1", timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.splitlines()
    assert lines[0].startswith("d-online on positioning: 1 iterations at the paper's per-iteration budget "
                               "(9 trials of up to 1000 steps), selection of 2 candidates on 99 held-out trials, "
                               "post-evaluation on the systematic protocol: ")
    rows = [re.match(r"  (\S+(?: pass)?) +(\d+\.\d{3}) +(\d+\.\d)%", line) for line in lines[2:]]
    assert [row.group(1) for row in rows if row] == list(run_profile.STAGES), lines
    assert sum(float(row.group(3)) for row in rows if row) == pytest.approx(100, abs=0.05 * len(rows))
