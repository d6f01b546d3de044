"""Tests for the ``led-ros`` command line (led_ros.cli): train, evaluate, bench and bad input.

Bad input runs in a subprocess so that the exit status, stderr and the absence of a traceback are
the real ones; well-formed commands mostly run in-process through ``led_ros.cli.main``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from deadlines import deadline
from led_ros.cli import main
from led_ros.config import CONDITIONS, RunConfig, XNESConfig, from_dict
from led_ros.core.network import NetworkShape
from led_ros.tasks.exploration.fast_engine import FastExplorationEngine
from led_ros.tasks.exploration.world import ExplorationConfig
from led_ros.worlds.arena import make_trials

SUMMARY_STATS = ("mean", "median", "q1", "q3", "min", "max")


def assert_usage_error(result, *needles: str) -> str:
    """Exit status 2, one line on stderr naming the problem, no traceback, nothing on stdout."""
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip("\n").splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith("led-ros: error: "), line
    for needle in needles:
        assert needle in line, (needle, line)
    assert result.stdout == ""
    return line


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def evaluate_json(capsys, *args: str) -> dict:
    capsys.readouterr()
    assert main(["evaluate", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


# --- train: bad input ----------------------------------------------------------------------

TRAIN_BAD = {
    "unknown task": (["--task", "foraging"], ["--task", "foraging", "exploration"]),
    "unknown condition": (["--condition", "x"], ["--condition", "'x'", *CONDITIONS]),
    "zero iterations": (["--iterations", "0"], ["--iterations", "positive", "0"]),
    "negative iterations": (["--iterations", "-3"], ["--iterations", "positive", "-3"]),
    "text iterations": (["--iterations", "abc"], ["--iterations", "'abc'"]),
    "negative seed": (["--seed", "-1"], ["--seed", "-1"]),
    "zero threads": (["--threads", "0"], ["--threads", "positive"]),
    "missing config": (["--config", "{tmp}/absent.yaml"], ["cannot read config", "absent.yaml"]),
    "unknown key": (["--config", "{tmp}/unknown_key.yaml"],
                    ["unknown config key nope", *[f.name for f in dataclasses.fields(RunConfig)]]),
    "unknown nested key": (["--config", "{tmp}/unknown_nested.yaml"],
                           ["xnes.nope", *[f.name for f in dataclasses.fields(XNESConfig)]]),
    "malformed yaml": (["--config", "{tmp}/malformed.yaml"], ["malformed.yaml", "not valid YAML"]),
    "zero iterations in file": (["--config", "{tmp}/zero_iterations.yaml"], ["iterations", "positive"]),
    "bad condition in file": (["--config", "{tmp}/bad_condition.yaml"], ["sideways", *CONDITIONS]),
    "config not a mapping": (["--config", "{tmp}/not_mapping.yaml"], ["not_mapping.yaml", "mapping"]),
    "negative seed in file": (["--config", "{tmp}/negative_seed.yaml"], ["seed", "2**63 - 1", "-4"]),
    "seed past 2**63 - 1": (["--seed", "99999999999999999999999"], ["--seed", "2**63 - 1"]),
    "infinite rate in file": (["--config", "{tmp}/infinite_rate.yaml"], ["xnes.eta_ind", "finite"]),
}


@pytest.fixture
def bad_config_dir(tmp_path: Path, tiny_data) -> Path:
    """The bad config files.  All but the unparsable ones also hold the tiny config, so that if an
    error were missed the run would still be short."""
    files = {
        "unknown_key.yaml": yaml.safe_dump(tiny_data(nope=1)),
        "unknown_nested.yaml": yaml.safe_dump(tiny_data(xnes={"nope": 1})),
        "malformed.yaml": "iterations: [1, 2\nxnes: {\n",
        "zero_iterations.yaml": yaml.safe_dump(tiny_data(iterations=0)),
        "bad_condition.yaml": yaml.safe_dump(tiny_data(condition="sideways")),
        "not_mapping.yaml": "- 1\n- 2\n",
        "negative_seed.yaml": yaml.safe_dump(tiny_data(seed=-4)),
        "infinite_rate.yaml": yaml.safe_dump(tiny_data(xnes={"eta_ind": float("inf")})),
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return tmp_path


@pytest.mark.parametrize("case", list(TRAIN_BAD))
def test_train_bad_input_fresh_out(run_cli, bad_config_dir, tiny_config, case):
    flags, needles = TRAIN_BAD[case]
    flags = [f.replace("{tmp}", str(bad_config_dir)) for f in flags]
    out = bad_config_dir / "out"
    base = ["train", "--task", "exploration"]
    if "--config" not in flags:  # flags on top of the tiny config; file cases get no overriding flags
        base += ["--condition", "ed", "--seed", "1", "--config", str(tiny_config)]
    result = run_cli(*base, *flags, "--out", out, cwd=bad_config_dir)
    assert_usage_error(result, *needles)
    assert not out.exists()
    assert not (bad_config_dir / "runs").exists()


@pytest.mark.parametrize("case", ["unknown condition", "zero iterations", "text iterations",
                                  "unknown nested key", "malformed yaml"])
def test_train_bad_input_existing_run_unchanged(run_cli, bad_config_dir, copy_run, snapshot, case):
    flags, needles = TRAIN_BAD[case]
    flags = [f.replace("{tmp}", str(bad_config_dir)) for f in flags]
    out = copy_run()
    before = snapshot(out)
    base = ["train"]
    if "--config" not in flags:
        base += ["--condition", "ed", "--seed", "1", "--config", str(out / "config.yaml")]
    result = run_cli(*base, *flags, "--out", out)
    assert_usage_error(result, *needles)
    assert snapshot(out) == before


@pytest.mark.parametrize("damage", ["garbage", "cut short", "not ours"])
def test_train_on_a_damaged_checkpoint_is_refused_and_nothing_changes(run_cli, copy_run, snapshot, damage):
    out = copy_run()
    (out / "summary.json").unlink()  # an unfinished run: train resumes from the checkpoint
    checkpoint = out / "checkpoint.npz"
    if damage == "garbage":
        checkpoint.write_bytes(b"garbage")
    elif damage == "cut short":
        checkpoint.write_bytes(checkpoint.read_bytes()[:500])
    else:
        np.savez(checkpoint, x=np.zeros(3))
    before = snapshot(out)
    result = run_cli("train", "--config", out / "config.yaml", "--out", out)
    assert_usage_error(result, str(checkpoint), "damaged", "move it away")
    assert snapshot(out) == before


def test_train_into_a_closed_pipe_goes_on_and_finishes(tiny_config, tmp_path, cli_env, cli_command):
    """`led-ros train ... | head -1`: the output ends quietly, the training does not."""
    import subprocess

    out = tmp_path / "run"
    pipe = subprocess.Popen(cli_command("train", "--config", tiny_config, "--out", out), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=cli_env)
    pipe.stdout.readline()
    pipe.stdout.close()  # the reader is gone, as head -1 leaves
    assert pipe.wait(timeout=deadline(120)) == 0, pipe.stderr.read().decode()
    assert pipe.stderr.read() == b""
    assert (out / "summary.json").is_file()


@pytest.mark.parametrize("tag", ["!!python/object/apply:os.system", "!!python/object/new:os.system"])
def test_train_yaml_with_python_tag_is_refused_and_not_run(run_cli, tmp_path, tag):
    marker = tmp_path / "pwned"
    config = tmp_path / "evil.yaml"
    config.write_text(f'iterations: 2\nseed: {tag} ["touch {marker}"]\n')
    out = tmp_path / "out"
    result = run_cli("train", "--condition", "e", "--config", config, "--out", out)
    assert_usage_error(result, "evil.yaml", "not valid YAML")
    assert not marker.exists()
    assert not out.exists()


def test_train_binary_config_file(run_cli, tmp_path):
    config = tmp_path / "binary.yaml"
    config.write_bytes(bytes(range(256)) * 4)
    out = tmp_path / "out"
    result = run_cli("train", "--config", config, "--out", out)
    assert not out.exists()
    assert_usage_error(result, "binary.yaml")


@pytest.mark.parametrize("flags", [["--seed", "2"], ["--condition", "e"], ["--iterations", "4"]])
def test_train_out_of_another_config_is_refused(run_cli, copy_run, snapshot, flags):
    out = copy_run()
    before = snapshot(out)
    args = {"--condition": "ed", "--seed": "1", **dict(zip(flags[::2], flags[1::2]))}
    result = run_cli("train", "--config", out / "config.yaml", *[x for kv in args.items() for x in kv],
                     "--out", out)
    assert_usage_error(result, str(out), "different configuration")
    assert snapshot(out) == before


def test_train_out_below_a_file(run_cli, tiny_config, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("keep")
    result = run_cli("train", "--condition", "e", "--config", tiny_config, "--out", blocker / "run")
    assert blocker.read_text() == "keep"
    assert_usage_error(result, "file")


def test_no_command_and_unknown_command(run_cli):
    assert_usage_error(run_cli(), "command")
    assert_usage_error(run_cli("frobnicate"), "frobnicate", "train", "evaluate", "bench")


# --- train: good input ----------------------------------------------------------------------

def test_python_m_train_quiet_prints_the_summary(run_cli, tiny_config, tmp_path):
    out = tmp_path / "run"
    result = run_cli("train", "--task", "exploration", "--condition", "d-offline", "--seed", "4",
                     "--iterations", "2", "--config", tiny_config, "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1  # --quiet: no progress, only the summary
    printed = json.loads(lines[0])
    assert printed == json.loads((out / "summary.json").read_text())
    assert (printed["task"], printed["condition"], printed["seed"], printed["iterations"]) == \
        ("exploration", "d-offline", 4, 2)
    for name in ("config.yaml", "progress.csv", "best.npz", "summary.json"):
        assert (out / name).is_file()


def test_train_progress_lines(tiny_config, tmp_path, capsys):
    assert main(["train", "--condition", "ed", "--seed", "2", "--config", str(tiny_config),
                 "--out", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    rows = (tmp_path / "run" / "progress.csv").read_text().splitlines()[1:]
    iteration_lines = [line for line in out.splitlines() if re.search(r"iter\s+\d+/3", line)]
    assert len(iteration_lines) == len(rows) == 3
    for i, (line, row) in enumerate(zip(iteration_lines, rows), start=1):
        values = row.split(",")
        assert re.search(rf"iter\s+{i}/3", line)
        assert re.search(rf"best\s+{float(values[1]):.3f}\b", line)
        assert re.search(rf"mean\s+{float(values[2]):.3f}\b", line)
        assert re.search(rf"S_d\s+{float(values[3]):.3f}\b", line)
    # No ETA from the first iteration (it includes the start and the kernels' compile), then one.
    assert iteration_lines[0].endswith("eta -")
    assert all(re.search(r"eta \d+m\d\ds$", line) for line in iteration_lines[1:])


def test_default_out_directory(tiny_config, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--condition", "e", "--seed", "8", "--iterations", "1", "--config", str(tiny_config),
                 "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    out = tmp_path / "runs" / "exploration-e-seed8"
    assert json.loads((out / "summary.json").read_text()) == summary


# --- evaluate: bad input --------------------------------------------------------------------

def _controller_arrays(trained_controller: Path) -> dict[str, np.ndarray]:
    return load_npz(trained_controller)


class Evil:
    """Unpickling this runs ``touch marker``."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _make_bad_controller(kind: str, tmp_path: Path, good: Path) -> Path:
    path = tmp_path / f"{kind}.npz"
    arrays = _controller_arrays(good)
    if kind == "random_bytes":
        path.write_bytes(np.random.default_rng(0).bytes(4096))
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        data = good.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "missing_keys":
        arrays.pop("config"), arrays.pop("shape")
        np.savez(path, **arrays)
    elif kind == "short_params":
        arrays["params"] = arrays["params"][:-1]
        np.savez(path, **arrays)
    elif kind == "long_params":
        arrays["params"] = np.concatenate([arrays["params"], [0.0]])
        np.savez(path, **arrays)
    elif kind == "nan_params":
        arrays["params"][3] = np.nan
        np.savez(path, **arrays)
    elif kind == "inf_params":
        arrays["params"][0] = np.inf
        np.savez(path, **arrays)
    elif kind == "int_params":
        arrays["params"] = np.zeros(arrays["params"].shape, dtype=np.int64)
        np.savez(path, **arrays)
    elif kind == "bad_shape":
        arrays["shape"] = np.array([6, 0, 2])
        np.savez(path, **arrays)
    elif kind == "pickled_params":
        arrays["params"] = np.array([Evil(tmp_path / "pwned-params")], dtype=object)
        np.savez(path, **arrays)
    elif kind == "pickled_extra":
        arrays["extra"] = np.array([Evil(tmp_path / "pwned-extra")], dtype=object)
        np.savez(path, **arrays)
    elif kind == "other_task":
        arrays["task"] = np.array("foraging")
        np.savez(path, **arrays)
    else:
        raise AssertionError(kind)
    return path


BAD_CONTROLLERS = {
    "random_bytes": ["is not an .npz file"],
    "empty": ["is not an .npz file"],
    "truncated": ["is not an .npz file"],
    "missing_keys": ["config", "shape"],
    "short_params": ["params", "(55,)", "(56,)"],
    "long_params": ["params", "(57,)", "(56,)"],
    "nan_params": ["NaN"],
    "inf_params": ["infinite"],
    "int_params": ["params"],
    "bad_shape": ["shape"],
    "pickled_params": [],
    "pickled_extra": [],
    "other_task": ["foraging", "exploration"],
}


@pytest.mark.parametrize("kind", list(BAD_CONTROLLERS))
def test_evaluate_bad_controller_file(run_cli, tmp_path, trained_controller, snapshot, kind):
    path = _make_bad_controller(kind, tmp_path, trained_controller)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    before = snapshot(tmp_path)
    result = run_cli("evaluate", "--task", "exploration", "--controller", path, "--trials", "2", cwd=cwd)
    assert_usage_error(result, str(path), *BAD_CONTROLLERS[kind])
    assert snapshot(tmp_path) == before  # nothing written, no code run from a pickle


def test_pickled_controller_would_really_run_code(tmp_path, trained_controller):
    """The pickled fixtures are live: loading them with pickle allowed does run ``touch``."""
    path = _make_bad_controller("pickled_params", tmp_path, trained_controller)
    with np.load(path, allow_pickle=True) as data:
        data["params"]
    assert (tmp_path / "pwned-params").exists()


def test_evaluate_missing_controller(run_cli, tmp_path):
    result = run_cli("evaluate", "--controller", tmp_path / "absent.npz", "--trials", "2", cwd=tmp_path)
    assert_usage_error(result, "absent.npz", "does not exist")
    assert list(tmp_path.iterdir()) == []


# Controller files that pass the documented checks of load_controller but still crash later.


@pytest.mark.parametrize("kind", ["npy", "text_seed", "wrong_inputs", "bad_world"])
def test_evaluate_inconsistent_controller_file(run_cli, tmp_path, trained_controller, kind):
    arrays = _controller_arrays(trained_controller)
    path = tmp_path / f"{kind}.npz"
    if kind == "npy":
        path = tmp_path / "params.npy"
        np.save(path, arrays["params"])
    elif kind == "text_seed":
        arrays["seed"] = np.array("one")
        np.savez(path, **arrays)
    elif kind == "wrong_inputs":
        arrays["shape"] = np.array([7, 6, 2])
        arrays["params"] = np.zeros(NetworkShape(7, 6, 2).n_params)
        np.savez(path, **arrays)
    elif kind == "bad_world":
        config = yaml.safe_load(str(arrays["config"]))
        config["world"]["trial_steps"] = 0
        arrays["config"] = np.array(yaml.safe_dump(config))
        np.savez(path, **arrays)
    result = run_cli("evaluate", "--controller", path, "--trials", "2", cwd=tmp_path)
    assert_usage_error(result, path.name)


@pytest.mark.parametrize("flags, needles", [
    (["--trials", "0"], ["--trials", "positive", "0"]),
    (["--trials", "-3"], ["--trials", "-3"]),
    (["--trials", "abc"], ["--trials", "'abc'"]),
    (["--seed", "-2"], ["--seed", "-2"]),
    (["--task", "foraging"], ["--task", "foraging", "exploration"]),
    (["--engine", "warp"], ["--engine", "warp", "fast", "pymunk"]),
])
def test_evaluate_bad_flags(run_cli, tmp_path, flags, needles):
    result = run_cli("evaluate", "--controller", "demonstrator", *flags, cwd=tmp_path)
    assert_usage_error(result, *needles)
    assert list(tmp_path.iterdir()) == []


def test_evaluate_requires_a_controller(run_cli, tmp_path):
    assert_usage_error(run_cli("evaluate", "--trials", "2", cwd=tmp_path), "--controller")


# --- evaluate: results ----------------------------------------------------------------------

def check_summary(result: dict, trials: int) -> None:
    assert set(result) >= {"task", "controller", "engine", "seed", "trials", "summary", "per_trial"}
    per_trial = np.array(result["per_trial"])
    assert isinstance(result["per_trial"], list) and len(per_trial) == trials == result["trials"]
    summary = result["summary"]
    assert set(summary) == set(SUMMARY_STATS)
    q1, median, q3 = np.percentile(per_trial, [25, 50, 75])
    assert summary["mean"] == pytest.approx(per_trial.mean(), abs=1e-12)
    assert summary["median"] == pytest.approx(np.median(per_trial), abs=1e-12) == pytest.approx(median)
    assert summary["q1"] == pytest.approx(q1, abs=1e-12)
    assert summary["q3"] == pytest.approx(q3, abs=1e-12)
    assert summary["min"] == per_trial.min() and summary["max"] == per_trial.max()
    assert summary["min"] <= summary["q1"] <= summary["median"] <= summary["q3"] <= summary["max"]


def test_evaluate_demonstrator_json(capsys):
    result = evaluate_json(capsys, "--task", "exploration", "--controller", "demonstrator", "--trials", "6",
                           "--seed", "3")
    check_summary(result, 6)
    assert (result["task"], result["controller"], result["engine"], result["seed"]) == \
        ("exploration", "demonstrator", "fast", 3)
    world = ExplorationConfig()
    expected = FastExplorationEngine(world, NetworkShape(6, 6, 2)).evaluate_demonstrator(make_trials(world, 3, 6))
    assert result["per_trial"] == expected.tolist()
    # Cells visited: whole numbers between 0 and the grid, and the demonstrator explores.
    assert all(float(v).is_integer() and 0 <= v <= world.grid_cells ** 2 for v in result["per_trial"])
    assert result["summary"]["mean"] > 10


def test_evaluate_same_seed_same_numbers(run_cli, capsys):
    args = ["--controller", "demonstrator", "--trials", "4", "--seed", "11"]
    first = evaluate_json(capsys, *args)
    assert evaluate_json(capsys, *args) == first
    sub = run_cli("evaluate", *args, "--json")  # and in a fresh process
    assert sub.returncode == 0, sub.stderr
    assert json.loads(sub.stdout) == first
    other = evaluate_json(capsys, "--controller", "demonstrator", "--trials", "4", "--seed", "12")
    assert other["per_trial"] != first["per_trial"]
    # Trial sets of different sizes share their prefixes.
    longer = evaluate_json(capsys, "--controller", "demonstrator", "--trials", "7", "--seed", "11")
    assert longer["per_trial"][:4] == first["per_trial"]


def test_evaluate_text_output_matches_json(capsys):
    args = ["evaluate", "--controller", "demonstrator", "--trials", "5", "--seed", "1"]
    assert main(args) == 0
    text = capsys.readouterr().out.strip()
    assert len(text.splitlines()) == 1
    summary = evaluate_json(capsys, *args[1:])["summary"]
    number = r"(-?\d+\.\d+)"
    match = re.search(rf"mean {number}\s+median {number}\s+quartiles {number} \.\. {number}", text)
    assert match, text
    mean, median, q1, q3 = map(float, match.groups())
    assert (mean, median, q1, q3) == tuple(round(summary[k], 3) for k in ("mean", "median", "q1", "q3"))


def test_evaluate_trained_controller(capsys, trained_controller):
    result = evaluate_json(capsys, "--controller", str(trained_controller), "--trials", "5", "--seed", "2")
    check_summary(result, 5)
    assert result["controller"] == str(trained_controller)
    # Evaluated in the world it was trained in (its own resolved config: 60-step trials).
    arrays = load_npz(trained_controller)
    world = from_dict(RunConfig, yaml.safe_load(str(arrays["config"]))).world
    assert world.trial_steps == 60 and world != ExplorationConfig()
    engine = FastExplorationEngine(world, NetworkShape(6, 6, 2))
    expected = engine.evaluate(arrays["params"][None], make_trials(world, 2, 5))[0]
    assert result["per_trial"] == expected.tolist()


def test_console_script(trained_controller, cli_env, tmp_path):
    """The installed led-ros command: <venv>/bin/led-ros from pip, else the console script colcon
    installs in <prefix>/lib/led_ros (setup.cfg's install_scripts; colcon puts none in bin)."""
    import subprocess

    from graph_processes import executable

    script = Path(sys.executable).with_name("led-ros")
    if not script.exists():
        script = executable("led-ros")
    if not script.exists():
        pytest.skip("no led-ros console script: neither in this interpreter's bin nor in <prefix>/lib/led_ros")

    result = subprocess.run([str(script), "evaluate", "--controller", str(trained_controller), "--trials", "3",
                             "--json"], capture_output=True, text=True, env=cli_env, cwd=tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr
    check_summary(json.loads(result.stdout), 3)
    assert_usage_error(subprocess.run([str(script), "evaluate", "--controller", "demonstrator", "--trials", "0"],
                                      capture_output=True, text=True, env=cli_env, cwd=tmp_path, timeout=120),
                       "--trials")


# --- pymunk engine and bench ----------------------------------------------------------------

def test_evaluate_pymunk_equals_fast(capsys, trained_controller):
    """Cells are counted, not measured: the engines agree to 1e-14 in pose (test_engine_parity.py),
    so on these trials every count is the same."""
    for args in (["--controller", str(trained_controller), "--trials", "4", "--seed", "5"],
                 ["--controller", "demonstrator", "--trials", "2", "--seed", "5"]):
        fast = evaluate_json(capsys, *args, "--engine", "fast")
        slow = evaluate_json(capsys, *args, "--engine", "pymunk")
        check_summary(slow, len(fast["per_trial"]))
        assert slow["engine"] == "pymunk" and fast["engine"] == "fast"
        assert slow["per_trial"] == fast["per_trial"]
        assert slow["summary"] == fast["summary"]
        assert evaluate_json(capsys, *args, "--engine", "pymunk") == slow  # deterministic too


@pytest.mark.slow  # about 40 s: every figure of the bench, the graph lockstep among them
def test_bench_json(run_cli):
    result = run_cli("bench", "--json", "--seconds", "0.2", timeout=180)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    from led_ros.tasks import TASK_NAMES

    for task in TASK_NAMES:
        figures = report[task]
        for key in ("fast_steps_per_s", "pymunk_steps_per_s", "fast_over_pymunk", "fast_generation_seconds"):
            assert isinstance(figures[key], float) and np.isfinite(figures[key]) and figures[key] > 0, key
        assert figures["fast_over_pymunk"] == pytest.approx(figures["fast_steps_per_s"] / figures["pymunk_steps_per_s"])
        vector = figures["vector_env"]  # the Gymnasium vector env: the test extra installs gymnasium
        assert vector["error"] is None and vector["robots"] == 64 and vector["min"] <= vector["median"] > 0, vector
    # Lockstep episodes through the ROS graph: one process, and the sim in a subprocess.
    graph = report["graph"]
    for where in ("one_process", "across_processes"):
        rate = graph[f"{where}_steps_per_s"]
        assert graph[f"{where}_error"] is None, graph
        assert isinstance(rate, float) and np.isfinite(rate) and rate > 0, where
        assert graph[f"target_{where}_steps_per_s"] > 0
    assert graph["episode_steps"] == 1500
    # Per task: the fast engine's line, the pymunk engine's, the vector env's and the E-run
    # estimate; then the campaign's estimate and the graph's two.
    assert len(report["lines"]) == 4 * len(TASK_NAMES) + 3
    assert report["lines"][2].startswith("exploration, Gymnasium vector env, 64 robots at the demonstrator's actions: ")
    assert f"vector gathers {report['vector_gathers']}: " in report["lines"][0]
    campaign = report["campaign"]
    assert campaign["runs"] == 80 and campaign["workers"] == 2 and campaign["tasks"] == ["exploration", "positioning"]
    for kind, timing in campaign["per_kind"].items():
        assert timing["iteration_seconds"] > 0 and timing["fixed_seconds"] >= 0, kind
        assert timing["job_seconds"] == pytest.approx(timing["fixed_seconds"] + 500 * timing["iteration_seconds"])
    jobs = {kind: timing["job_seconds"] for kind, timing in campaign["per_kind"].items()}
    assert campaign["process_seconds"] == pytest.approx(10 * sum(jobs.values()))
    # Two workers: at best half the process time (to rounding: the sums run in another order), at
    # worst that plus the longest job.
    half = campaign["process_seconds"] / 2
    assert half * (1 - 1e-12) <= campaign["wall_seconds"] <= half + max(jobs.values())
    assert report["lines"][-3].startswith("the paper's campaign (80 runs, led-ros reproduce --jobs 2): about ")
    for task in TASK_NAMES:
        steps = report["paper_e_run_steps"][task]
        assert report["paper_e_run_seconds_estimate"][task] == pytest.approx(steps / report[task]["fast_steps_per_s"])
    assert report["paper_e_run_steps"]["exploration"] == (100 + 500 * 16) * 25 * 1500
    assert graph["executor"] == "events"  # make_executor's default
    assert report["lines"][-2].startswith("graph lockstep, one process (events executor): ")
    assert report["lines"][-1].startswith("graph lockstep, across processes (events executor): ")


def test_campaign_schedule_gives_each_job_to_the_first_free_worker():
    from led_ros.bench import schedule_seconds

    assert schedule_seconds([5.0, 3.0, 3.0, 1.0], 2) == 6.0  # 5 + 1 and 3 + 3
    assert schedule_seconds([4.0, 1.0, 1.0, 1.0], 2) == 4.0  # the short ones all go beside the long one
    assert schedule_seconds([1.0, 3.0], 2) == 3.0
    assert schedule_seconds([1.0, 1.0, 1.0], 1) == 3.0
    assert schedule_seconds([], 2) == 0.0


@pytest.mark.parametrize("seconds", ["0", "-1", "nan", "abc", "inf", "1e9"])
def test_bench_bad_seconds(run_cli, seconds):
    assert_usage_error(run_cli("bench", "--seconds", seconds), "seconds")


def test_evaluate_seed_past_the_limit(run_cli):
    assert_usage_error(run_cli("evaluate", "--controller", "demonstrator", "--seed", str(2**63)), "--seed", "2**63 - 1")


def test_reproduce_into_a_file_is_refused(run_cli, tmp_path):
    target = tmp_path / "a-file"
    target.write_text("mine")
    assert_usage_error(run_cli("reproduce", "--quick", "--out", target), str(target), "not a directory")
    assert target.read_text() == "mine"


def test_evaluate_a_text_file_or_a_run_directory_as_controller(run_cli, tmp_path, trained_run):
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    line = assert_usage_error(run_cli("evaluate", "--controller", text), str(text), "is not an .npz file")
    assert "pickle" not in line  # numpy's advice to load it unsafely is never passed on
    assert_usage_error(run_cli("evaluate", "--controller", trained_run), "is a directory",
                       str(trained_run / "best.npz"))
