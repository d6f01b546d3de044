"""A user's files are never touched: planted in the directory every command that writes is told to
use, each is still there, byte for byte, after the command (issue 28).

The planted files are those a user would have: a recording of their own under ``bags/``, a
``results.json`` and a figure at the very paths a campaign writes, and notes.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import TINY, snapshot
from deadlines import deadline
from domains import domain_id

ROOT = Path(__file__).resolve().parents[1]
LEARNER = Path(sys.prefix) / "lib" / "led_ros" / "learner"


def plant(directory: Path) -> dict[str, tuple[bytes, int]]:
    """A user's files in ``directory``; returns their snapshot."""
    (directory / "bags" / "my_teleop_2025").mkdir(parents=True)
    (directory / "bags" / "my_teleop_2025" / "my_teleop_2025_0.mcap").write_bytes(b"\x89MCAP0\r\n my drive")
    (directory / "figures").mkdir()
    (directory / "figures" / "boxplot_exploration.png").write_bytes(b"\x89PNG my figure")
    (directory / "results.json").write_text('{"mine": true}')
    (directory / "notes.txt").write_text("mine")
    return snapshot(directory)


def untouched(directory: Path, before: dict[str, tuple[bytes, int]]) -> None:
    after = snapshot(directory)
    assert {name: after.get(name) for name in before} == before


@pytest.fixture
def tiny_yaml(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


def study_spec(tmp_path: Path) -> Path:
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"tasks": ["exploration"], "conditions": ["e"], "readings": [{"label": "a"}]}))
    return path


@pytest.mark.parametrize("command", ["reproduce", "study", "calibrate", "train", "evaluate --record"])
def test_a_command_refuses_a_directory_of_the_users_and_touches_nothing(tmp_path, run_cli, tiny_yaml, command):
    out = tmp_path / "mine"
    out.mkdir()
    before = plant(out)
    args = {"reproduce": ("reproduce", "--quick", "--out", out),
            "study": ("study", study_spec(tmp_path), "--quick", "--out", out),
            "calibrate": ("calibrate", ROOT / "config" / "calibration.yaml", "--out", out),
            "train": ("train", "--config", tiny_yaml, "--out", out),
            "evaluate --record": ("evaluate", "--controller", "demonstrator", "--trials", "1", "--record", out),
            }[command]
    result = run_cli(*args)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    untouched(out, before)
    assert snapshot(out) == before  # nothing added either


def test_train_force_replaces_only_its_own_files(tmp_path, run_cli, tiny_yaml):
    out = tmp_path / "mine"
    out.mkdir()
    before = plant(out)
    result = run_cli("train", "--config", tiny_yaml, "--condition", "e", "--out", out, "--force", "--quiet")
    assert result.returncode == 0, result.stderr
    untouched(out, before)
    assert (out / "best.npz").is_file() and (out / "bags" / "best").is_dir()
    # Forced again over its own run: still only its own files.
    result = run_cli("train", "--config", tiny_yaml, "--condition", "d-offline", "--out", out, "--force", "--quiet")
    assert result.returncode == 0, result.stderr
    untouched(out, before)


@pytest.mark.skipif(not LEARNER.exists(), reason="the learner's lib/led_ros wrapper is not installed")
@pytest.mark.parametrize("force", [False, True])
def test_the_learner_keeps_the_users_files(tmp_path, tiny_yaml, force):
    out = tmp_path / "mine"
    out.mkdir()
    before = plant(out)
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id("user-files"))}
    argv = [str(LEARNER), "--ros-args", "-p", f"config:={tiny_yaml}", "-p", f"out:={out}", "-p", "exit_when_done:=true",
            "-p", "show_every:=0", "-p", "condition:=e", "-p", f"force:={'true' if force else 'false'}"]
    result = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=deadline(600), cwd=tmp_path)
    if force:
        assert result.returncode == 0, result.stderr
        assert (out / "best.npz").is_file()
    else:
        assert result.returncode == 2, result.stderr
        assert "is not empty and is not a led_ros run directory" in result.stdout + result.stderr
        assert "-p force:=true" in result.stdout + result.stderr
        assert snapshot(out) == before
    untouched(out, before)
