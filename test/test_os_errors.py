"""OS errors are bad input too: one line naming the path and the errno, exit 2 before anything is
trained (or 1 mid-run), no temporary left, and the last checkpoint still whole and resumable.

Real files and real limits: a directory made read-only (``chattr +i`` for root, who ignores file
modes; ``chmod`` for anyone else), a full disk as a file-size limit (``RLIMIT_FSIZE``, with
SIGXFSZ ignored so that the write fails with EFBIG instead of killing the process), and a dangling
symbolic link.
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import TINY
from deadlines import deadline
from domains import domain_id

ENV = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id("os-errors")),
       "PYTHONDONTWRITEBYTECODE": "1"}
CHECKPOINT_LIMIT = 60_000  # bytes: the start's checkpoint (29 kB) fits, one after about 60 iterations does not


def led(*args: object, limit: int | None = None) -> subprocess.CompletedProcess[str]:
    def file_size_limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run([sys.executable, "-m", "led_ros", *map(str, args)], env=ENV, capture_output=True, text=True,
                          timeout=deadline(600), preexec_fn=file_size_limit if limit is not None else None)


@contextlib.contextmanager
def read_only(path: Path) -> Iterator[None]:
    """``path`` (a directory) unwritable for the block, even for root; skip where that cannot be made."""
    if os.geteuid() == 0:
        made = subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0
        undo = ["chattr", "-i", str(path)]
    else:
        path.chmod(0o555)
        made, undo = True, ["chmod", "755", str(path)]
    if not made:
        pytest.skip("cannot make a directory read-only here (root without chattr)")
    try:
        yield
    finally:
        subprocess.run(undo, check=True)


def one_line(result: subprocess.CompletedProcess[str], code: int, *parts: str) -> None:
    assert result.returncode == code, result.stderr
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("led-ros: error: "), result.stderr
    for part in parts:
        assert part in result.stderr, result.stderr


@pytest.fixture
def tiny_yaml(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({**TINY, "iterations": 300}))
    return path


def test_training_into_a_read_only_directory_is_refused_before_anything_runs(tmp_path, tiny_yaml):
    out = tmp_path / "ro"
    out.mkdir()
    with read_only(out):
        result = led("train", "--config", tiny_yaml, "--condition", "e", "--out", out, "--quiet")
    one_line(result, 2, f"cannot write in --out {out}", "(EPERM)" if os.geteuid() == 0 else "(EACCES)")
    assert list(out.iterdir()) == []


def test_resuming_into_a_read_only_directory_is_refused_before_training(tmp_path, tiny_yaml):
    out = tmp_path / "run"
    first = led("train", "--config", tiny_yaml, "--condition", "e", "--out", out, "--iterations", "3", "--quiet")
    assert first.returncode == 0, first.stderr
    # A different budget of the same run is another configuration: resume the same one, unfinished.
    (out / "summary.json").unlink()
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with read_only(out):
        result = led("train", "--config", tiny_yaml, "--condition", "e", "--out", out, "--iterations", "3")
    one_line(result, 2, f"cannot write in --out {out}")
    assert "iter" not in result.stdout  # refused before an iteration ran
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_a_full_disk_mid_run_is_one_line_and_leaves_the_last_checkpoint_whole(tmp_path, tiny_yaml):
    out = tmp_path / "run"
    args = ("train", "--config", tiny_yaml, "--condition", "e", "--out", out, "--quiet")
    result = led(*args, limit=CHECKPOINT_LIMIT)
    one_line(result, 1, "checkpoint.npz", "File too large (EFBIG)")
    assert sorted(p.name for p in out.iterdir() if p.name.endswith(".tmp")) == []
    with np.load(out / "checkpoint.npz") as checkpoint:
        done = len(checkpoint["rows"])
    assert done < 300  # the start (0 iterations) when the first periodic checkpoint is the one that fails
    assert len((out / "progress.csv").read_text().splitlines()) == done + 1  # as far as the checkpoint
    # With room again, the run resumes and ends as an uninterrupted one does.
    assert led(*args).returncode == 0
    clean = tmp_path / "clean"
    assert led(*args[:-3], "--out", clean, "--quiet").returncode == 0
    assert (out / "progress.csv").read_bytes() == (clean / "progress.csv").read_bytes()


def test_a_campaign_into_a_read_only_directory_is_one_line(tmp_path):
    out = tmp_path / "ro"
    out.mkdir()
    with read_only(out):
        result = led("reproduce", "--quick", "--out", out)
    one_line(result, 2, f"cannot write in --out {out}")


def test_a_dangling_symbolic_link_as_out_says_so(tmp_path, tiny_yaml):
    out = tmp_path / "link"
    out.symlink_to(tmp_path / "gone")
    result = led("train", "--config", tiny_yaml, "--out", out)
    one_line(result, 2, f"--out {out} is a symbolic link to {tmp_path / 'gone'}, which does not exist")
