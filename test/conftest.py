"""Shared fixtures for the CLI, config and training tests.

* ``tiny_config``: a YAML file with a configuration small enough for a run to take well under a
  second (3 iterations of 3 trials of 60 steps);
* ``write_yaml``: write any YAML text (or mapping) to a file in ``tmp_path``;
* ``run_cli`` / ``cli_command`` / ``cli_env``: run ``python -m led_ros`` in a subprocess, so exit
  status and stderr are the real ones;
* ``trained_run``: one tiny E&D run trained once per session (its directory must not be modified:
  copy it with ``copy_run`` first);
* ``snapshot``: the bytes and mtimes of every file under a directory, to prove nothing changed;
* ``processes``: a list to append started processes to (anything with ``stop()``, such as
  test_learner's ``Process``); each is stopped at teardown.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml

from deadlines import deadline
from domains import domain_id


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """pytest-timeout's limit per test (pytest.ini) is a deadline like any other: scaled where the
    cores are shared (a Ray campaign test took over 600 s beside 4 busy loops).  A --timeout given on
    the command line (the mutation runs' 60 s) is kept as it is.  SIGINT is not left ignored."""
    if config.pluginmanager.hasplugin("timeout") and config.getoption("timeout", None) is None:
        limit = config.getini("timeout")
        if limit:
            config.option.timeout = deadline(float(limit))
    # The commands the tests start and stop with Ctrl-C get SIGINT as a terminal gives it.  A suite
    # run as a background job of a script (`bash -c '... &'`) inherits SIGINT ignored and passes it
    # down to every child, where Ctrl-C then does nothing (both loaded runs of 2026-12-20 failed
    # every SIGINT test of a Python command this way).
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.hookimpl(trylast=True)  # after pytest-randomly's shuffle, which then orders each of the two parts
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The slow tests (minutes of end-to-end campaigns and studies) and the Ray group first.

    pytest-xdist hands tests out in this order as workers free up: a long test handed out last
    runs on alone at the end while the other worker idles.  Longest first shortens that tail.
    """
    items.sort(key=lambda item: not (item.get_closest_marker("slow") or item.get_closest_marker("xdist_group")))


TINY = {
    "iterations": 3,
    "xnes": {"initial_candidates": 8},
    "selection": {"candidates": 3, "trials": 4},
    "world": {"trial_steps": 60, "trials_per_evaluation": 3},
}

GRADED_POSITIONING = {"position_norm": "initial"}  # see ``tiny``

# The session run's command-line choices.
TRAINED_CONDITION = "ed"
TRAINED_SEED = 1


def tiny(**overrides) -> dict:
    """The tiny config with top-level keys replaced (nested mappings are merged one level).

    A positioning one scores dP against the starting distance (unless told otherwise): in 60 steps
    no robot comes within the calibrated 5 cm of its target, so every fitness would be 0 and the
    tests could not tell samples apart.
    """
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in TINY.items()}
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    if data.get("task") == "positioning":
        data["world"] = {**GRADED_POSITIONING, **data["world"]}
    return data


@pytest.fixture(name="tiny_data", scope="session")
def tiny_data_fixture() -> Callable[..., dict]:
    """``tiny_data(**overrides)``: the tiny config mapping with overrides (see ``tiny``)."""
    return tiny


@pytest.fixture
def write_yaml(tmp_path: Path) -> Callable[..., Path]:
    def write(name: str, content: str | dict) -> Path:
        path = tmp_path / name
        text = content if isinstance(content, str) else yaml.safe_dump(content, sort_keys=False)
        path.write_text(text)
        return path

    return write


@pytest.fixture
def tiny_config(write_yaml) -> Path:
    return write_yaml("tiny.yaml", TINY)


@pytest.fixture
def tiny_file(write_yaml) -> Callable[..., Path]:
    """``tiny_file(name, **overrides)``: the tiny config with overrides, written to ``name``."""

    def write(name: str, **overrides) -> Path:
        return write_yaml(name, tiny(**overrides))

    return write


@pytest.fixture(scope="session")
def cli_env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id("cli"))
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def cli_command(*args: object) -> list[str]:
    return [sys.executable, "-m", "led_ros", *map(str, args)]


@pytest.fixture(name="cli_command", scope="session")
def cli_command_fixture() -> Callable[..., list[str]]:
    """``cli_command(*args)``: the argv of ``python -m led_ros *args`` (for Popen)."""
    return cli_command


@pytest.fixture(scope="session")
def run_cli(cli_env) -> Callable[..., subprocess.CompletedProcess]:
    """Run ``python -m led_ros *args`` to completion; text stdout/stderr, never raises on status."""

    def run(*args: object, cwd: Path | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
        return subprocess.run(cli_command(*args), capture_output=True, text=True, env=cli_env,
                              cwd=cwd, timeout=deadline(timeout))

    return run


def snapshot(root: Path) -> dict[str, tuple[bytes, int]]:
    """{relative path: (bytes, mtime_ns)} of every file under ``root`` (hidden files included)."""
    return {str(p.relative_to(root)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(name="snapshot")
def snapshot_fixture() -> Callable[[Path], dict[str, tuple[bytes, int]]]:
    return snapshot


@pytest.fixture
def processes() -> Iterator[list]:
    started: list = []
    yield started
    for proc in started:
        proc.stop()


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory) -> Path:
    """A finished tiny E&D run (seed 1), trained in-process once per session.  Do not modify."""
    from led_ros.cli import main

    root = tmp_path_factory.mktemp("trained")
    config = root / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY, sort_keys=False))
    out = root / "run"
    status = main(["train", "--task", "exploration", "--condition", TRAINED_CONDITION, "--seed",
                   str(TRAINED_SEED), "--config", str(config), "--out", str(out), "--quiet"])
    assert status == 0
    assert (out / "summary.json").is_file()
    return out


@pytest.fixture(scope="session")
def trained_controller(trained_run) -> Path:
    return trained_run / "best.npz"


@pytest.fixture
def copy_run(tmp_path: Path, trained_run: Path) -> Callable[[str], Path]:
    """A private copy of the session run (mtimes kept), safe to train over."""

    def copy(name: str = "run-copy") -> Path:
        return Path(shutil.copytree(trained_run, tmp_path / name))

    return copy


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` now (from /proc): Ray's workers, for one, leave its process group."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found
