"""A campaign stops at once: one SIGINT to its process group (a terminal's Ctrl-C) or one SIGTERM,
or a run's bad input, ends it within seconds with no worker left, and loses nothing.  Killed with
SIGKILL, it leaves no process behind either, and resumes."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from conftest import descendants, tiny
from deadlines import deadline
from domains import domain_id
from led_ros.reproduce.campaign import CAMPAIGN_FORMAT, CAMPAIGN_MARKER

pytestmark = pytest.mark.slow

STOP_SECONDS = 5.0  # the promise: a full-budget campaign is gone this soon after one signal (idle machine)
ORPHAN_SECONDS = 5.0  # the promise: after a kill -9 of the campaign, none of its processes outlives it longer


def start_campaign(out: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id("campaign-stop"))}
    return subprocess.Popen([sys.executable, "-m", "led_ros", "reproduce", "--out", str(out), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)  # its own process group, as a shell job has


def wait_for_checkpoints(out: Path, n: int, process: subprocess.Popen, timeout: float = 120.0) -> None:
    until = time.monotonic() + deadline(timeout)
    while len(list((out / "runs").glob("*/checkpoint.npz"))) < n:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < until, "the campaign never wrote its first checkpoints"
        time.sleep(0.05)


def group_is_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"


# Every test that starts a local Ray instance runs on one xdist worker (the "ray" group), one at a time.
EXECUTORS = ["local", pytest.param("ray", marks=[pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                                                                    reason="Ray is not installed"),
                                                 pytest.mark.xdist_group("ray")])]


@pytest.mark.parametrize("executor", EXECUTORS)
@pytest.mark.parametrize("how", ["sigint-to-group", "sigterm"])
def test_one_signal_stops_a_full_campaign_within_seconds(tmp_path, how, executor):
    out = tmp_path / "campaign"
    process = start_campaign(out, "--jobs", "2", "--executor", executor)
    pgid = os.getpgid(process.pid)
    try:
        wait_for_checkpoints(out, 2, process)
        workers = descendants(process.pid)
        assert len(workers) >= 2
        sent = time.monotonic()
        if how == "sigint-to-group":
            os.killpg(pgid, signal.SIGINT)
        else:
            process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=deadline(30))
        elapsed = time.monotonic() - sent
        assert process.returncode == 130, stderr
        # Scaled like every deadline: beside 4 busy loops a Ray campaign stopped in 5.2 s.
        assert elapsed < deadline(STOP_SECONDS), f"stopped after {elapsed:.1f} s"
        until = time.monotonic() + deadline(2.0)
        while not group_is_gone(pgid) and time.monotonic() < until:
            time.sleep(0.05)
        assert group_is_gone(pgid), "a worker outlived the campaign"
        assert not [pid for pid in workers if alive(pid)], "a worker outlived the campaign"
        print(f"\n{executor}: {how} stopped the campaign in {elapsed:.2f} s")
        assert stderr.strip().splitlines()[-1] == "led-ros: interrupted"
        assert "Traceback" not in stderr
        # Queued runs never started: only the two that were running have directories, and both
        # stopped on a whole checkpoint.
        runs = sorted((out / "runs").iterdir())
        assert len(runs) == 2
        for run in runs:
            assert (run / "checkpoint.npz").is_file() and not (run / "summary.json").exists()
    finally:
        if not group_is_gone(pgid):
            os.killpg(pgid, signal.SIGKILL)
        for pid in descendants(process.pid) if process.poll() is None else ():
            os.kill(pid, signal.SIGKILL)


def test_a_runs_bad_input_stops_the_campaign_at_once_and_names_the_run(tmp_path):
    out = tmp_path / "campaign"
    theirs = out / "runs" / "exploration-ed-seed1"
    theirs.mkdir(parents=True)
    # A campaign's directory (its marker, listing nothing yet) in which a run's place holds a user's
    # directory: without the marker the whole --out is refused first, as not a campaign's.
    (out / CAMPAIGN_MARKER).write_text(json.dumps({"format": CAMPAIGN_FORMAT, "files": []}) + "\n")
    (theirs / "config.yaml").write_text(yaml.safe_dump({**tiny(condition="ed"), "task": "exploration", "seed": 1}))
    started = time.monotonic()
    process = start_campaign(out, "--quick", "--jobs", "2")
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 2
    assert stderr.count("\n") == 1
    assert stderr.startswith("led-ros: error: run exploration-ed-seed1: ") and "not a led_ros run directory" in stderr
    assert time.monotonic() - started < deadline(60)  # not after the rest of the campaign
    assert sorted(p.name for p in theirs.iterdir()) == ["config.yaml"]
    assert not (out / "REPORT.md").exists()


def wait_until_gone(pids: set[int], seconds: float) -> set[int]:
    """Those of ``pids`` still alive after up to ``seconds`` (scaled) of waiting for them to end."""
    until = time.monotonic() + deadline(seconds)
    while [pid for pid in pids if alive(pid)] and time.monotonic() < until:
        time.sleep(0.05)
    return {pid for pid in pids if alive(pid)}


def test_kill_9_leaves_no_worker_and_the_campaign_resumes(tmp_path):
    out = tmp_path / "campaign"
    # One task, one replication: 4 runs, so that the resumed campaign finishes in well under a minute.
    args = ("--quick", "--tasks", "exploration", "--replications", "1", "--jobs", "2")
    process = start_campaign(out, *args)
    processes: set[int] = set()
    try:
        wait_for_checkpoints(out, 2, process)  # both workers are training
        processes = descendants(process.pid)
        assert len(processes) >= 3  # the two workers and multiprocessing's resource tracker
        process.kill()
        process.wait()  # not communicate(): a worker left alive would hold its pipes open for ever
        left = wait_until_gone(processes, ORPHAN_SECONDS)
        assert not left, f"{len(left)} of {len(processes)} processes outlived the campaign's kill -9"
    finally:
        process.kill()
        for pid in processes | descendants(process.pid):
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
    again = start_campaign(out, *args)
    try:
        _, stderr = again.communicate(timeout=deadline(300))
    finally:
        if again.poll() is None:
            os.killpg(again.pid, signal.SIGKILL)  # its process group, workers and all
    assert again.returncode == 0, stderr
    runs = sorted((out / "runs").iterdir())
    assert len(runs) == 4 and all((run / "summary.json").is_file() for run in runs)
    assert (out / "REPORT.md").is_file()


# A campaign's stand-in: it forks a worker, which calls what the pool's initializer calls as on a
# platform without prctl, prints its pid, and waits.
WITHOUT_PRCTL = """
import multiprocessing, os, sys, time
from led_ros.reproduce import campaign

def worker():
    sys.platform = "darwin"
    campaign._end_with_campaign(os.getppid())
    print(os.getpid(), flush=True)
    time.sleep(600)

if __name__ == "__main__":
    multiprocessing.get_context("fork").Process(target=worker).start()
    time.sleep(600)
"""


def test_without_prctl_a_worker_still_ends_with_its_campaign():
    parent = subprocess.Popen([sys.executable, "-c", WITHOUT_PRCTL], stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())
    try:
        assert alive(worker)
        parent.kill()
        parent.wait()  # not communicate(): the worker, if left alive, holds the pipe open
        assert not wait_until_gone({worker}, ORPHAN_SECONDS), "the worker outlived its parent's kill -9"
    finally:
        parent.kill()
        if alive(worker):
            os.kill(worker, signal.SIGKILL)


def test_a_worker_whose_campaign_ended_before_it_started_exits_at_once():
    # Reparented already: its parent is not the campaign it was started for, so no signal will come.
    code = "from led_ros.reproduce import campaign; campaign._end_with_campaign(0); print('still running')"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=deadline(60))
    assert result.returncode == 1 and result.stdout == "", result.stderr
