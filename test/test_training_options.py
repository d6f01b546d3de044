"""Every E&D option in a real training, --threads 2, and kill -9 at the checkpoint write, for every
condition of both tasks: each resumes bit-identical to an uninterrupted run."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import GRADED_POSITIONING, tiny
from led_ros.config import CONDITIONS, load_run_config
from led_ros.core.training import train
from led_ros.tasks import paper_tasks

QUIET = lambda _line: None  # noqa: E731
PAPER_TASKS = paper_tasks()  # the learning conditions are pinned on the paper's tasks (avoidance: test_avoidance.py)


def config_for(task: str, condition: str, **overrides):
    data = tiny(task=task, condition=condition, **overrides)
    if task == "positioning":
        data["world"] = {**GRADED_POSITIONING, "trial_steps": 60, "trials_per_evaluation": 3}
    return load_run_config(None, data)


def same_run(a: Path, b: Path) -> None:
    """Bit-identical results: the log, the chosen controller, and the whole optimizer state (the
    files also hold the wall time, and best.npz the configuration with its threads)."""
    assert (a / "progress.csv").read_bytes() == (b / "progress.csv").read_bytes()
    for name, skip in (("best.npz", {"config"}), ("checkpoint.npz", {"elapsed"})):
        with np.load(a / name) as x, np.load(b / name) as y:
            assert set(x.files) == set(y.files), name
            for key in set(x.files) - skip:
                assert x[key].tobytes() == y[key].tobytes(), (name, key)


# (task, the run's ed section, the option on top of it): the option must change the run.  The rank
# rule only matters when S_d beats every random sample strictly, which the sequential S_d does in
# positioning's continuous fitness (iterations 3 and 5 of seed 1); exploration's cell counts tie.
ED_OPTIONS = [(task, {}, option) for task in PAPER_TASKS
              for option in ({"demonstration": "online"}, {"special": "replace"}, {"accumulation": "sum"},
                             {"accumulation": "mean"}, {"trials": 5})] + [
    (task, {"accumulation": "sequential"}, {"demonstration": "online"}) for task in PAPER_TASKS] + [
    (task, {"accumulation": "sequential-batch"}, {"special": "replace"}) for task in PAPER_TASKS] + [
    ("positioning", {"accumulation": "sequential"}, {"special_rank": "second-unless-first"})]


@pytest.mark.parametrize("task, base, option", ED_OPTIONS,
                         ids=[f"{t}:" + ",".join(f"{k}={v}" for k, v in {**b, **o}.items()) for t, b, o in ED_OPTIONS])
def test_every_ed_option_trains_and_changes_the_run(tmp_path, task, base, option):
    train(config_for(task, "ed", ed=base, iterations=5), tmp_path / "base", log=QUIET)
    train(config_for(task, "ed", ed={**base, **option}, iterations=5), tmp_path / "option", log=QUIET)
    default = (tmp_path / "base" / "progress.csv").read_text()
    option_rows = (tmp_path / "option" / "progress.csv").read_text()
    assert len(option_rows.splitlines()) == len(default.splitlines()) == 6
    assert option_rows != default  # the option reached the training


@pytest.mark.parametrize("task", PAPER_TASKS)
@pytest.mark.parametrize("condition", ["e", "ed"])
def test_threads_do_not_change_a_training(tmp_path, task, condition):
    train(config_for(task, condition), tmp_path / "one", log=QUIET)
    train(config_for(task, condition, threads=2), tmp_path / "two", log=QUIET)
    same_run(tmp_path / "one", tmp_path / "two")


# A training that SIGKILLs itself in the middle of its Nth checkpoint write: the temporary file is
# written and flushed, the rename has not happened.  It checkpoints every iteration, so the Nth
# write is the one after iteration N - 1.
KILL_AT_WRITE = """
import os, signal, sys
import led_ros.core.controller as controller
from led_ros.config import load_run_config
from led_ros.core.training import train
import yaml
config_file, out, nth = sys.argv[1], sys.argv[2], int(sys.argv[3])
calls = [0]
real_replace = os.replace
def replace(src, dst):
    if str(dst).endswith("checkpoint.npz"):
        calls[0] += 1
        if calls[0] == nth:
            os.kill(os.getpid(), signal.SIGKILL)
    real_replace(src, dst)
controller.os.replace = replace
train(load_run_config(config_file, {}), out, log=lambda _line: None, checkpoint_seconds=0.0)
"""


@pytest.mark.parametrize("task", PAPER_TASKS)
@pytest.mark.parametrize("condition", CONDITIONS)
def test_kill9_at_the_checkpoint_write_resumes_bit_identical(tmp_path, cli_env, task, condition):
    config = config_for(task, condition, iterations=5)
    train(config, tmp_path / "whole", log=QUIET)
    config_file = tmp_path / "config.yaml"
    import yaml

    config_file.write_text(yaml.safe_dump(config.resolved()))
    out = tmp_path / "killed"
    for nth in (3, 2):  # killed writing checkpoint 3 (after iteration 2), then again, on resume
        proc = subprocess.run([sys.executable, "-c", KILL_AT_WRITE, str(config_file), str(out), str(nth)],
                              env=cli_env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == -signal.SIGKILL, proc.stderr
        assert (out / ".checkpoint.npz.tmp").exists()  # the kill came mid-write
        assert not (out / "summary.json").exists()
        with np.load(out / "checkpoint.npz") as state:  # the previous checkpoint is whole
            assert state["rows"].shape[0] >= 1
    train(config, out, log=QUIET)
    same_run(tmp_path / "whole", out)
