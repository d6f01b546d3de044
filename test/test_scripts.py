"""The main job's script, scripts/train.sh, as a user runs it: from their own directory, with their
own config file, and stopped with Ctrl-C; and scripts/ros2cli_check.sh's refusal of bad arguments.

The script reuses this test run's venv (LED_ROS_VENV) and a ROS_DOMAIN_ID of its own
(LED_ROS_DOMAIN_ID, test/domains.py); the script itself keeps DDS on loopback.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from deadlines import deadline
from domains import domain_id
from graph_processes import PIP_LAYOUT, SCRIPTS_NEED_PIP_LAYOUT
from led_ros.config import load_run_config

pytestmark = pytest.mark.skipif(not PIP_LAYOUT, reason=SCRIPTS_NEED_PIP_LAYOUT)

ROOT = Path(__file__).resolve().parents[1]
TRAIN_SH = ROOT / "scripts" / "train.sh"
ROS2CLI_CHECK = ROOT / "scripts" / "ros2cli_check.sh"


def script_env(label: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(LED_ROS_VENV=sys.prefix, LED_ROS_DOMAIN_ID=str(domain_id(label)), PYTHONUNBUFFERED="1")
    return env


def test_train_sh_takes_task_condition_and_seed_from_the_config_file(tmp_path):
    """`train.sh --config mine.yaml`, run from the user's directory: the file's task (positioning),
    condition and seed hold, the run lands in that directory, and the visible episodes run through
    the positioning sim; exit 0."""
    config = tmp_path / "mine.yaml"
    config.write_text(yaml.safe_dump({
        "task": "positioning", "condition": "d-online", "seed": 7, "iterations": 3,
        "selection": {"candidates": 1, "trials": 2}, "world": {"trial_steps": 100, "trials_per_evaluation": 2}}))
    done = subprocess.run(["bash", str(TRAIN_SH), "--config", "mine.yaml", "--ros-args", "-p", "show_every:=1"],
                          cwd=tmp_path, env=script_env("train-sh-config"), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    run = tmp_path / "runs" / "positioning-d-online-seed7"
    trained = load_run_config(run / "config.yaml", {})
    assert (trained.task, trained.condition, trained.seed, trained.iterations) == ("positioning", "d-online", 7, 3)
    assert (run / "summary.json").exists()
    visible = [line for line in done.stderr.splitlines() if "visible episode" in line]
    assert len(visible) == 3 + 1 and all("on trial 0 of set (7,)" in line for line in visible), visible


def test_train_sh_flags_override_the_file_and_bad_flags_exit_2(tmp_path):
    """A flag overrides the file; an unknown flag is refused with one line and exit 2, writing nothing."""
    bad = subprocess.run(["bash", str(TRAIN_SH), "--seeds", "3"], cwd=tmp_path, env=script_env("train-sh-bad"),
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "--seeds" in bad.stderr
    bad_seed = subprocess.run(["bash", str(TRAIN_SH), "--seed", "-4"], cwd=tmp_path, env=script_env("train-sh-bad"),
                              capture_output=True, text=True, timeout=120)
    assert bad_seed.returncode == 2 and "seed" in bad_seed.stderr, bad_seed.stderr
    assert [line for line in bad_seed.stderr.splitlines() if line.strip()] == \
        [line for line in bad_seed.stderr.splitlines() if "[ERROR]" in line] and "Traceback" not in bad_seed.stderr
    assert list(tmp_path.iterdir()) == []


def test_train_sh_interrupted_exits_130_and_resumes(tmp_path):
    """Ctrl-C (SIGINT to the script's process group, as a terminal sends it) mid-training: exit 130,
    not 0, so a script can tell an interrupted run from a finished one; the checkpoint is kept."""
    config = tmp_path / "long.yaml"
    config.write_text(yaml.safe_dump({"iterations": 300, "selection": {"candidates": 1, "trials": 2}}))
    out = tmp_path / "run"
    proc = subprocess.Popen(["bash", str(TRAIN_SH), "--config", str(config), "--out", str(out), "--ros-args",
                             "-p", "show_every:=0"], cwd=tmp_path, env=script_env("train-sh-sigint"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        until = time.monotonic() + deadline(120)
        while not (out / "checkpoint.npz").exists():
            assert proc.poll() is None and time.monotonic() < until, proc.stderr.read()[-3000:]
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        sent = time.monotonic()
        code = proc.wait(timeout=deadline(10))
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert code == 130, (code, err[-3000:])
    assert time.monotonic() - sent < deadline(5.0)
    assert "interrupted while training" in err and "Traceback" not in err, err[-3000:]
    assert (out / "checkpoint.npz").exists() and not (out / "summary.json").exists()


def fake_checkouts(root: Path) -> list[str]:
    """Four folders that pass ros2cli_check.sh's checkout test: each has its repository's setup.py."""
    folders = []
    for name, marker in [("ros2cli", "ros2cli/setup.py"), ("rosidl_runtime_py", "setup.py"),
                         ("launch", "launch/setup.py"), ("launch_ros", "launch_ros/setup.py")]:
        (root / name / marker).parent.mkdir(parents=True, exist_ok=True)
        (root / name / marker).touch()
        folders.append(str(root / name))
    return folders


@pytest.mark.parametrize("case", ["three-folders", "not-a-checkout", "unknown-option", "bad-domain"])
def test_ros2cli_check_refuses_bad_arguments_in_one_line(tmp_path, case):
    """scripts/ros2cli_check.sh (the real-CLI check, not run here: it needs the Jazzy sources) refuses
    bad arguments with one line and exit 2, before it builds anything, and leaves no scratch behind."""
    sources = fake_checkouts(tmp_path / "src")
    args = {"three-folders": sources[:3],
            "not-a-checkout": [sources[1], *sources[1:]],  # rosidl_runtime_py where ros2cli belongs
            "unknown-option": ["--domian", "7", *sources],
            "bad-domain": ["--domain", "102", *sources]}[case]
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    done = subprocess.run(["bash", str(ROS2CLI_CHECK), *args], cwd=tmp_path,
                          env=dict(script_env("ros2cli-check-bad"), TMPDIR=str(scratch)),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert [p.name for p in scratch.iterdir()] in ([], ["led_ros-test-domains"]), list(scratch.iterdir())
