"""Tests for training runs on disk (led_ros.core.training): files, determinism, checkpoints, resuming."""

from __future__ import annotations

import csv
import fcntl
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from deadlines import deadline
from domains import domain_id
from led_ros.cli import main
from led_ros.config import CONDITIONS, load_run_config
from led_ros.core.conditions import SELECTION_STREAM, TRAIN_STREAM, IterationRecord
from led_ros.core.controller import load_controller
from led_ros.core.training import GRAPH_RUN_FILE, RUN_FILES, check_run_dir, run_name, train
from led_ros.core.xnes import XNES, default_popsize
from led_ros.errors import UsageError
from led_ros.tasks import make_task

CONTROLLER_KEYS = {"params", "shape", "task", "condition", "seed", "selection_fitness", "config"}
SUMMARY_KEYS = {"task", "condition", "seed", "iterations", "evaluation_steps", "demonstration_steps",
                "selection_steps", "best_fitness", "best_fitness_trials", "best_training_fitness",
                "final_iteration_best", "wall_seconds"}


def read_progress(out: Path) -> list[dict[str, str]]:
    with open(out / "progress.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def load_summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def assert_same_run(a: Path, b: Path) -> None:
    """Bit-identical results: progress bytes, controller arrays, summary but for wall seconds."""
    assert (a / "progress.csv").read_bytes() == (b / "progress.csv").read_bytes()
    assert (a / "config.yaml").read_bytes() == (b / "config.yaml").read_bytes()
    best_a, best_b = load_npz(a / "best.npz"), load_npz(b / "best.npz")
    assert best_a.keys() == best_b.keys()
    for key in best_a:
        assert best_a[key].dtype == best_b[key].dtype, key
        np.testing.assert_array_equal(best_a[key], best_b[key], err_msg=key)
    assert best_a["params"].tobytes() == best_b["params"].tobytes()
    sum_a, sum_b = load_summary(a), load_summary(b)
    sum_a.pop("wall_seconds"), sum_b.pop("wall_seconds")
    assert sum_a == sum_b


def tiny_run_config(tiny_config: Path, condition: str, seed: int = 1, **overrides):
    return load_run_config(tiny_config, {"condition": condition, "seed": seed, **overrides})


# Every condition with the default optimizer, and those that search with the second one (pycma).
SEARCHES = [(condition, "xnes") for condition in CONDITIONS] + [("e", "cma"), ("ed", "cma"), ("d-then-e", "cma")]


# --- what a run writes ----------------------------------------------------------------------

@pytest.mark.parametrize("condition", CONDITIONS)
def test_run_directory(tmp_path, tiny_config, condition):
    config = tiny_run_config(tiny_config, condition, seed=2)
    out = tmp_path / "run"
    lines: list[str] = []
    summary = train(config, out, log=lines.append)

    # Every file led_ros writes there but a campaign's post.json, and no temporary left.
    # post.json is the campaign's, GRAPH_RUN_FILE the learner's.
    written = {name.split("/")[0] for name in RUN_FILES} - {"post.json", GRAPH_RUN_FILE}
    assert sorted(p.name for p in out.iterdir()) == sorted(written)
    # config.yaml: the full resolved configuration.
    assert yaml.safe_load((out / "config.yaml").read_text()) == config.resolved()
    assert load_run_config(out / "config.yaml", {}) == config

    # progress.csv: one row per iteration, IterationRecord's columns.
    with open(out / "progress.csv", newline="") as handle:
        header = next(csv.reader(handle))
    assert header == list(IterationRecord._fields)
    rows = read_progress(out)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    best = [float(r["best"]) for r in rows]
    mean = [float(r["mean"]) for r in rows]
    special = [float(r["special"]) for r in rows]
    mse = [float(r["demo_mse"]) for r in rows]
    # Each row's best is the archived best sample of that iteration, scored on that iteration's trials.
    with np.load(out / "checkpoint.npz") as checkpoint:
        archive = checkpoint["archive"]
    task = make_task(config)
    for i, row_best in enumerate(best):
        trials = task.trials((config.seed, TRAIN_STREAM, i + 1), config.world.trials_per_evaluation)
        assert row_best == float(task.engine.evaluate(archive[i][None], trials).mean()), i
    if condition == "ed":
        assert all(math.isfinite(s) and s <= b for s, b in zip(special, best))
    else:
        assert all(math.isnan(s) for s in special)
    # d-then-e: D for round(0.5 * 3) = 2 iterations, then xNES for the third.
    demonstrating = {"e": 0, "ed": 3, "d-offline": 3, "d-online": 3, "d-then-e": 2}[condition]
    assert all(math.isfinite(v) and v >= 0 for v in mse[:demonstrating])
    if condition != "ed":
        assert all(math.isnan(v) for v in mse[demonstrating:])
    if condition.startswith("d-"):
        assert best[:demonstrating] == mean[:demonstrating]  # D has one network per iteration

    # Step accounting: cumulative columns end on the summary's totals.
    steps, tpe = config.world.trial_steps, config.world.trials_per_evaluation
    popsize = default_popsize(56)
    per_iteration = {"e": [popsize] * 3, "ed": [popsize + 1] * 3, "d-offline": [1] * 3, "d-online": [1] * 3,
                     "d-then-e": [1, 1, popsize]}[condition]
    initial = config.xnes.initial_candidates if condition in ("e", "ed") else 0
    eval_steps = [int(r["eval_steps"]) for r in rows]
    demo_steps = [int(r["demo_steps"]) for r in rows]
    assert eval_steps == [(initial + sum(per_iteration[:i])) * tpe * steps for i in (1, 2, 3)]
    assert demo_steps == [min(i, demonstrating) * tpe * steps for i in (1, 2, 3)]

    # summary.json
    assert summary == load_summary(out)
    assert set(summary) == SUMMARY_KEYS
    assert (summary["task"], summary["condition"], summary["seed"], summary["iterations"]) == \
        ("exploration", condition, 2, 3)
    assert summary["evaluation_steps"] == eval_steps[-1]
    assert summary["demonstration_steps"] == demo_steps[-1]
    assert summary["selection_steps"] == (config.selection.candidates + 1) * config.selection.trials * steps
    assert summary["best_fitness_trials"] == config.selection.trials
    assert summary["best_training_fitness"] == max(best)
    assert summary["final_iteration_best"] == best[-1]
    assert isinstance(summary["wall_seconds"], float) and summary["wall_seconds"] > 0

    # Progress lines: one per iteration naming it, its best and mean fitness (and S_d for ed).
    iteration_lines = [line for line in lines if re.search(r"\biter\s+\d+/3\b", line)]
    assert len(iteration_lines) == 3
    for line, row in zip(iteration_lines, rows):
        assert re.search(rf"iter\s+{row['iteration']}/3", line)
        assert re.search(rf"best\s+{float(row['best']):.3f}", line)
        assert re.search(rf"mean\s+{float(row['mean']):.3f}", line)
        if condition == "ed":
            assert re.search(rf"S_d\s+{float(row['special']):.3f}", line)
        else:
            assert "S_d" not in line
    assert any(f"{summary['best_fitness']:.2f}" in line for line in lines[-1:])


def test_best_controller_is_the_held_out_winner(trained_run):
    """best.npz loads without pickle and holds the re-evaluation winner with its run's config."""
    best = load_npz(trained_run / "best.npz")  # allow_pickle=False
    assert set(best) == CONTROLLER_KEYS
    assert all(a.dtype != object for a in best.values())
    config = load_run_config(trained_run / "config.yaml", {})
    assert yaml.safe_load(str(best["config"])) == yaml.safe_load((trained_run / "config.yaml").read_text())
    assert best["params"].dtype == np.float64 and best["params"].shape == (56,)
    assert best["shape"].tolist() == [6, 6, 2]
    assert (str(best["task"]), str(best["condition"]), int(best["seed"])) == ("exploration", "ed", 1)
    summary = load_summary(trained_run)
    assert float(best["selection_fitness"]) == summary["best_fitness"]

    controller = load_controller(trained_run / "best.npz")
    np.testing.assert_array_equal(controller.params, best["params"])
    assert controller.config == config.resolved()

    # Redo the selection from the checkpoint: top candidates by training fitness plus the final centre,
    # scored on the held-out trials keyed (seed, 2); the highest mean (earliest on ties) wins.
    state = load_npz(trained_run / "checkpoint.npz")
    order = np.argsort(-state["rows"][:, 1], kind="stable")[: config.selection.candidates]
    candidates = np.vstack([state["archive"][order], state["xnes/ind"][None]])
    task = make_task(config)
    held_out = task.trials((config.seed, SELECTION_STREAM), config.selection.trials)
    scores = task.engine.evaluate(candidates, held_out).mean(axis=1)
    winner = int(np.argmax(scores))
    np.testing.assert_array_equal(candidates[winner], best["params"])
    assert scores[winner] == summary["best_fitness"]
    assert summary["best_fitness"] == scores.max()


# --- determinism ----------------------------------------------------------------------------

@pytest.mark.parametrize("condition, optimizer", SEARCHES)
def test_same_seed_same_results_other_seed_differs(tmp_path, tiny_config, condition, optimizer):
    quiet = lambda _line: None  # noqa: E731
    train(tiny_run_config(tiny_config, condition, seed=5, optimizer=optimizer), tmp_path / "a", log=quiet)
    train(tiny_run_config(tiny_config, condition, seed=5, optimizer=optimizer), tmp_path / "b", log=quiet)
    assert_same_run(tmp_path / "a", tmp_path / "b")
    ckpt_a, ckpt_b = load_npz(tmp_path / "a" / "checkpoint.npz"), load_npz(tmp_path / "b" / "checkpoint.npz")
    assert ckpt_a.keys() == ckpt_b.keys()
    for key in set(ckpt_a) - {"elapsed"}:
        np.testing.assert_array_equal(ckpt_a[key], ckpt_b[key], err_msg=key)

    train(tiny_run_config(tiny_config, condition, seed=6, optimizer=optimizer), tmp_path / "c", log=quiet)
    assert (tmp_path / "c" / "progress.csv").read_bytes() != (tmp_path / "a" / "progress.csv").read_bytes()
    assert not np.array_equal(load_npz(tmp_path / "c" / "best.npz")["params"],
                              load_npz(tmp_path / "a" / "best.npz")["params"])


def test_resolved_config_file_reproduces_the_run(tmp_path, trained_run):
    """config.yaml says exactly what produced the run: training from it gives the same results."""
    again = tmp_path / "again"
    assert main(["train", "--config", str(trained_run / "config.yaml"), "--out", str(again), "--quiet"]) == 0
    assert_same_run(trained_run, again)


def test_cli_train_same_seed_bit_identical(tmp_path, tiny_config, capsys):
    args = ["train", "--task", "exploration", "--condition", "d-online", "--seed", "9", "--iterations", "2",
            "--config", str(tiny_config)]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    assert_same_run(tmp_path / "a", tmp_path / "b")
    assert len(read_progress(tmp_path / "a")) == 2  # --iterations overrides the file's 3
    assert load_summary(tmp_path / "a")["iterations"] == 2
    assert main(args[:-4] + ["--seed", "10"] + args[-4:] + ["--out", str(tmp_path / "c")]) == 0
    assert (tmp_path / "c" / "progress.csv").read_bytes() != (tmp_path / "a" / "progress.csv").read_bytes()


# --- resuming -------------------------------------------------------------------------------

class Interrupt(Exception):
    pass


def interrupt_after(k: int):
    def log(line: str) -> None:
        if re.search(rf"iter\s+{k}/", line):
            raise Interrupt

    return log


@pytest.mark.parametrize("condition, optimizer", SEARCHES)
def test_interrupted_run_resumes_bit_identical(tmp_path, tiny_config, condition, optimizer):
    config = tiny_run_config(tiny_config, condition, iterations=5, optimizer=optimizer)
    quiet = lambda _line: None  # noqa: E731
    train(config, tmp_path / "whole", log=quiet)

    out = tmp_path / "resumed"
    with pytest.raises(Interrupt):
        train(config, out, log=interrupt_after(2))
    assert not (out / "summary.json").exists() and not (out / "best.npz").exists()
    assert len(read_progress(out)) == 2
    lines: list[str] = []
    train(config, out, log=lines.append)
    assert any("resuming after iteration 2 of 5" in line for line in lines)
    assert not any(re.search(r"iter\s+[12]/5", line) for line in lines)  # done iterations are not redone
    assert_same_run(tmp_path / "whole", out)


def test_resume_rewrites_a_lagging_progress_file(tmp_path, tiny_config):
    """A kill between the checkpoint and progress.csv leaves the csv one row short: resume repairs it."""
    config = tiny_run_config(tiny_config, "e", iterations=4)
    train(config, tmp_path / "whole", log=lambda _l: None)
    out = tmp_path / "resumed"
    with pytest.raises(Interrupt):
        train(config, out, log=interrupt_after(3))
    lines = (out / "progress.csv").read_text().splitlines(keepends=True)
    (out / "progress.csv").write_text("".join(lines[:-1]))
    train(config, out, log=lambda _l: None)
    assert_same_run(tmp_path / "whole", out)


def test_finished_run_is_not_redone(copy_run, snapshot):
    out = copy_run()
    before = snapshot(out)
    config = load_run_config(out / "config.yaml", {})
    lines: list[str] = []
    summary = train(config, out, log=lines.append)
    assert summary == load_summary(out)
    assert any("already complete" in line for line in lines)
    assert snapshot(out) == before


def test_cli_finished_run_reports_already_complete(copy_run, snapshot, run_cli):
    out = copy_run()
    before = snapshot(out)
    result = run_cli("train", "--config", out / "config.yaml", "--out", out)
    assert result.returncode == 0, result.stderr
    assert "already complete" in result.stdout
    assert result.stderr == ""
    assert snapshot(out) == before


@pytest.mark.parametrize("change", [{"seed": 2}, {"condition": "e"}, {"iterations": 4}])
def test_directory_of_another_config_is_refused(copy_run, snapshot, tiny_config, change):
    out = copy_run()
    before = snapshot(out)
    config = load_run_config(tiny_config, {"condition": "ed", "seed": 1, **change})
    with pytest.raises(UsageError, match="different configuration"):
        train(config, out, log=lambda _l: None)
    assert snapshot(out) == before


def test_partial_run_of_another_config_is_refused(tmp_path, tiny_config, tiny_file, snapshot):
    out = tmp_path / "run"
    with pytest.raises(Interrupt):
        train(tiny_run_config(tiny_config, "ed", iterations=5), out, log=interrupt_after(2))
    before = snapshot(out)
    other = load_run_config(tiny_file("other.yaml", world={"trial_steps": 61}), {"condition": "ed", "seed": 1,
                                                                              "iterations": 5})
    with pytest.raises(UsageError, match="different configuration"):
        train(other, out, log=lambda _l: None)
    assert snapshot(out) == before


def test_out_that_is_a_file_is_refused(tmp_path, tiny_config):
    target = tmp_path / "file"
    target.write_text("keep me")
    with pytest.raises(UsageError, match="not a directory"):
        train(tiny_run_config(tiny_config, "e"), target, log=lambda _l: None)
    assert target.read_text() == "keep me"


# --- kill -9 -------------------------------------------------------------------------------

def progress_rows(out: Path) -> int:
    try:
        return max(0, len((out / "progress.csv").read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


def kill_after(command: list[str], env: dict, out: Path, rows: int, timeout: float = 60.0,
               signum: int = signal.SIGKILL) -> tuple[subprocess.Popen, str]:
    """Start ``command`` and send it ``signum`` once progress.csv shows ``rows`` iterations; return
    it, ended, and its stdout (a file: a pipe nobody reads would stall the progress lines)."""
    stdout = out.with_name(out.name + ".stdout")
    with open(stdout, "w") as sink:
        proc = subprocess.Popen(command, env=env, stdout=sink, stderr=subprocess.PIPE, text=True)
    until = time.monotonic() + deadline(timeout)
    try:
        while progress_rows(out) < rows:
            if proc.poll() is not None:
                pytest.fail(f"training ended (status {proc.returncode}) before it could be stopped: "
                            f"{proc.stderr.read()[-500:]}")
            if time.monotonic() > until:
                pytest.fail(f"no {rows} iterations within {timeout} s")
            time.sleep(0.005)
        proc.send_signal(signum)
        proc.wait(timeout=deadline(10))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=deadline(30))
    return proc, stdout.read_text()


# Runs long enough for several checkpoints, CHECKPOINT_SECONDS apart: an iteration of the tiny
# config takes 3 ms (ed) or 0.6 ms (d-offline) here.
LONG_RUNS = {"ed": 1500, "d-offline": 8000}


@pytest.mark.parametrize("condition, kills", [("ed", 2), ("d-offline", 1)])
def test_kill9_resume_is_bit_identical(tmp_path, tiny_file, cli_env, cli_command, capsys, condition, kills):
    iterations = LONG_RUNS[condition]
    config = tiny_file("long.yaml", iterations=iterations)
    args = ["train", "--task", "exploration", "--condition", condition, "--seed", "3", "--config", config]
    whole = tmp_path / "whole"
    assert main([str(a) for a in args] + ["--out", str(whole), "--quiet"]) == 0

    out = tmp_path / "killed"
    done = 0
    for _ in range(kills):  # each kill once a new checkpoint is on disk
        proc, _ = kill_after(cli_command(*args, "--out", out), cli_env, out, done + 1)
        assert proc.returncode == -9  # killed, not finished
        done = progress_rows(out)
        assert 0 < done < iterations
        assert not (out / "summary.json").exists() and not (out / "best.npz").exists()
        state = load_npz(out / "checkpoint.npz")  # the checkpoint is whole whatever the moment of the kill
        assert state["rows"].shape[0] == done  # and progress.csv is written with it
    capsys.readouterr()
    assert main([str(a) for a in args] + ["--out", str(out)]) == 0
    resumed = re.search(r"resuming after iteration (\d+) of (\d+)", capsys.readouterr().out)
    assert resumed and int(resumed.group(1)) == done and int(resumed.group(2)) == iterations
    assert_same_run(whole, out)
    assert len(read_progress(out)) == iterations


def test_sigterm_stops_train_with_every_iteration_it_printed_checkpointed(tmp_path, tiny_file, cli_env,
                                                                        cli_command):
    """SIGTERM, as Ctrl-C: exit 130 at once, and the checkpoint holds every iteration whose
    progress line was printed, though the last periodic checkpoint is older."""
    iterations = LONG_RUNS["ed"]
    config = tiny_file("long.yaml", iterations=iterations)
    args = ["train", "--task", "exploration", "--condition", "ed", "--seed", "3", "--config", config]
    out = tmp_path / "stopped"
    proc, stdout = kill_after(cli_command(*args, "--out", out), cli_env, out, 1, signum=signal.SIGTERM)
    err = proc.stderr.read()
    assert proc.returncode == 130, err[-2000:]
    assert err.strip().splitlines()[-1] == "led-ros: interrupted"
    printed = [int(m.group(1)) for m in re.finditer(r"iter\s+(\d+)/", stdout)]
    assert printed and printed == list(range(1, len(printed) + 1))
    kept = load_npz(out / "checkpoint.npz")["rows"].shape[0]
    # Every printed iteration is kept (and the one the signal came after, if it came before its line).
    assert kept in (len(printed), len(printed) + 1) and kept == progress_rows(out) < iterations
    assert main([str(a) for a in args] + ["--out", str(tmp_path / "whole"), "--quiet"]) == 0
    assert main([str(a) for a in args] + ["--out", str(out), "--quiet"]) == 0
    assert_same_run(tmp_path / "whole", out)


@pytest.mark.parametrize("every, written", [(0.0, [1, 2, 3]), (1e9, [0, 0, 3])], ids=["each", "spaced"])
def test_checkpoints_are_written_at_most_checkpoint_seconds_apart_and_after_the_last_iteration(
        tmp_path, tiny_config, every, written):
    seen = []

    def on_iteration(record, best_params):
        state = load_npz(tmp_path / "run" / "checkpoint.npz")
        assert state["archive"].shape == (state["rows"].shape[0], 56)  # a best sample per iteration kept
        seen.append((record.iteration, state["rows"].shape[0], len(read_progress(tmp_path / "run")),
                     best_params.shape))

    train(tiny_run_config(tiny_config, "ed"), tmp_path / "run", log=lambda _l: None, on_iteration=on_iteration,
          checkpoint_seconds=every)
    assert [s[0] for s in seen] == [1, 2, 3]
    assert [s[1] for s in seen] == [s[2] for s in seen] == written  # progress.csv goes with the checkpoint
    assert all(s[3] == (56,) for s in seen)


@pytest.mark.parametrize("where", ["log", "on_iteration", "mid-iteration"])
def test_a_run_stopped_by_an_exception_checkpoints_its_last_finished_iteration(tmp_path, tiny_config,
                                                                             monkeypatch, where):
    """Stopped in iteration 3 (mid-iteration: after xNES drew its samples), with no periodic
    checkpoint since the start: the checkpoint holds iterations 1 and 2 (and 3 where it had ended)
    and the state after the last of them, so the run resumes bit-identical."""
    config = tiny_run_config(tiny_config, "ed", iterations=5)
    train(config, tmp_path / "whole", log=lambda _l: None)

    def stop(*_args):
        raise KeyboardInterrupt

    log, on_iteration = (lambda _l: None), None
    if where == "log":
        log = interrupt_after(3)
    elif where == "on_iteration":
        on_iteration = lambda record, _params: stop() if record.iteration == 3 else None  # noqa: E731
    else:  # in iteration 3's tell: its samples drawn, its steps counted, the optimizer not updated
        tell, calls = XNES.tell, []

        def tell_or_stop(self, *args, **kwargs):
            calls.append(None)
            if len(calls) == 3:
                stop()
            return tell(self, *args, **kwargs)

        monkeypatch.setattr(XNES, "tell", tell_or_stop)
    out = tmp_path / "stopped"
    with pytest.raises((KeyboardInterrupt, Interrupt)):
        train(config, out, log=log, on_iteration=on_iteration, checkpoint_seconds=1e9)
    expected = 3 if where in ("log", "on_iteration") else 2
    assert load_npz(out / "checkpoint.npz")["rows"].shape[0] == len(read_progress(out)) == expected
    monkeypatch.undo()
    lines: list[str] = []
    train(config, out, log=lines.append)
    assert any(f"resuming after iteration {expected} of 5" in line for line in lines)
    assert_same_run(tmp_path / "whole", out)


# --- who owns an output directory ----------------------------------------------------------------

def test_a_directory_that_is_not_ours_is_refused_and_left_alone(tmp_path, tiny_config, snapshot):
    """A user's progress.csv and best.npz, or a lone summary.json, are not a run: refused, untouched."""
    config = tiny_run_config(tiny_config, "e")
    for files in ({"progress.csv": "my notes\n", "best.npz": "my controller"}, {"summary.json": "{}"}):
        out = tmp_path / f"theirs-{len(files)}"
        out.mkdir()
        for name, text in files.items():
            (out / name).write_text(text)
        before = snapshot(out)
        with pytest.raises(UsageError, match="is not empty and is not a led_ros run directory"):
            train(config, out, log=lambda _line: None)
        assert snapshot(out) == before


def test_check_run_dir_says_what_train_would_and_writes_nothing(tmp_path, tiny_config, snapshot):
    """A campaign checks every run directory first: the run's own (finished or partial) passes, another
    configuration's run and a directory that is not a run are refused, as train refuses them."""
    config = tiny_run_config(tiny_config, "e")
    done = tmp_path / "done"
    train(config, done, log=lambda _line: None)
    partial = tmp_path / "partial"
    with pytest.raises(Interrupt):
        train(config, partial, log=interrupt_after(1))
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("mine")
    before = snapshot(tmp_path)
    check_run_dir(config, done)
    check_run_dir(config, partial)
    check_run_dir(config, tmp_path / "new")
    for out, refusal in ((done, "holds a run with a different configuration"),
                         (theirs, "is not empty and is not a led_ros run directory")):
        with pytest.raises(UsageError, match=refusal):
            check_run_dir(tiny_run_config(tiny_config, "ed"), out)
    assert snapshot(tmp_path) == before


def test_a_config_file_without_a_checkpoint_is_not_a_run(tmp_path, tiny_config):
    """Without a marker, a directory is a run of earlier versions only with both its config.yaml and a
    checkpoint: the run's config.yaml alone (a user's copy, say) is refused."""
    config = tiny_run_config(tiny_config, "e")
    train(config, tmp_path / "done", log=lambda _line: None)
    out = tmp_path / "config-only"
    out.mkdir()
    (out / "config.yaml").write_bytes((tmp_path / "done" / "config.yaml").read_bytes())
    with pytest.raises(UsageError, match="is not empty and is not a led_ros run directory"):
        check_run_dir(config, out)


def test_a_run_killed_in_its_first_write_starts_where_it_was(tmp_path, tiny_config):
    """A kill -9 between a run file's temporary and its rename, before anything else was written,
    leaves only that temporary: the run is not started, and may start there (a campaign's resume
    hit this).  A temporary beside a file of someone else's is still refused."""
    config = tiny_run_config(tiny_config, "e")
    reference = train(config, tmp_path / "reference", log=lambda _line: None)
    for leftover in (".led_ros-run.json.tmp", ".config.yaml.tmp", ".checkpoint.npz.tmp"):
        out = tmp_path / leftover.strip(".")
        out.mkdir()
        (out / leftover).write_text("cut short")
        check_run_dir(config, out)
        summary = train(config, out, log=lambda _line: None)
        assert {k: v for k, v in summary.items() if k != "wall_seconds"} == \
            {k: v for k, v in reference.items() if k != "wall_seconds"}
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / ".led_ros-run.json.tmp").write_text("cut short")
    (theirs / "notes.txt").write_text("mine")
    with pytest.raises(UsageError, match="is not empty and is not a led_ros run directory"):
        train(config, theirs, log=lambda _line: None)


def test_force_trains_into_a_foreign_directory_and_keeps_other_files(tmp_path, tiny_config, snapshot):
    out = tmp_path / "theirs"
    (out / "bags" / "my_teleop_2025").mkdir(parents=True)
    (out / "bags" / "my_teleop_2025" / "my_teleop_2025_0.mcap").write_bytes(b"\x89MCAP0\r\n mine")
    (out / "bags" / "best").mkdir()
    (out / "bags" / "best" / "old.mcap").write_bytes(b"an earlier run's")
    (out / "summary.json").write_text("{}")
    (out / "notes.txt").write_text("mine")
    (out / "results.json").write_text("[1, 2]")
    theirs = {k: v for k, v in snapshot(out).items() if not k.startswith(("bags/best", "summary.json"))}
    lines: list[str] = []
    summary = train(tiny_run_config(tiny_config, "e"), out, log=lines.append, force=True)
    assert summary["iterations"] == 3 and (out / "best.npz").is_file()
    after = snapshot(out)
    assert {k: after.get(k) for k in theirs} == theirs  # the user's files, byte for byte
    assert not (out / "bags" / "best" / "old.mcap").exists()  # bags/best is a run file: replaced
    assert any("--force" in line for line in lines)
    train(tiny_run_config(tiny_config, "e"), tmp_path / "clean", log=lambda _line: None)
    assert (out / "progress.csv").read_bytes() == (tmp_path / "clean" / "progress.csv").read_bytes()


def test_force_removes_bags_only_if_nothing_of_the_users_is_in_it(tmp_path, tiny_config):
    from led_ros.core.training import _remove_run_files

    out = tmp_path / "run"
    train(tiny_run_config(tiny_config, "e"), out, log=lambda _line: None)
    _remove_run_files(out)
    assert sorted(p.name for p in out.iterdir()) == ["led_ros-run.lock"]


def test_a_second_training_of_the_same_directory_fails_at_once_naming_the_first(tmp_path, tiny_config):
    """One writer per run directory: the lock is held for the whole training (a real second process)."""
    config_file = tmp_path / "long.yaml"
    config_file.write_text(yaml.safe_dump({**yaml.safe_load(tiny_config.read_text()), "iterations": 400}))
    out = tmp_path / "run"
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id("lock"))}
    command = [sys.executable, "-m", "led_ros", "train", "--config", str(config_file), "--condition", "e",
               "--out", str(out), "--quiet"]
    first = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        limit = time.monotonic() + deadline(120)
        while not (out / "checkpoint.npz").exists():  # the first holds the lock and trains
            assert first.poll() is None and time.monotonic() < limit, first.stderr.read() if first.stderr else ""
            time.sleep(0.05)
        started = time.monotonic()
        second = subprocess.run(command, env=env, capture_output=True, text=True, timeout=deadline(120))
        assert second.returncode == 2 and second.stderr.count("\n") == 1, second.stderr
        assert f"is being trained by process {first.pid}" in second.stderr
        assert time.monotonic() - started < deadline(30)
        assert first.poll() is None  # the first goes on, undisturbed
    finally:
        first.send_signal(signal.SIGINT)
        first.wait(timeout=deadline(60))
    assert first.returncode == 130
    # The lock is gone with its holder (the file stays, naming it).
    with open(out / "led_ros-run.lock") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert handle.read().strip() == str(first.pid)


def test_a_run_of_another_configuration_is_replaced_only_with_force(tmp_path, tiny_config, snapshot):
    out = tmp_path / "run"
    train(tiny_run_config(tiny_config, "e"), out, log=lambda _line: None)
    before = snapshot(out)
    with pytest.raises(UsageError, match="different configuration"):
        train(tiny_run_config(tiny_config, "ed"), out, log=lambda _line: None)
    assert snapshot(out) == before
    train(tiny_run_config(tiny_config, "ed"), out, log=lambda _line: None, force=True)
    assert load_summary(out)["condition"] == "ed"


def test_a_run_written_before_the_marker_is_still_ours(tmp_path, tiny_config):
    """Run directories of earlier versions (config.yaml and a checkpoint, no marker) resume."""
    config = tiny_run_config(tiny_config, "ed", iterations=5)
    train(config, tmp_path / "whole", log=lambda _line: None)
    out = tmp_path / "old"

    def stop(record, _params):
        if record.iteration == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(config, out, log=lambda _line: None, on_iteration=stop)
    (out / "led_ros-run.json").unlink()
    train(config, out, log=lambda _line: None)
    assert (out / "progress.csv").read_bytes() == (tmp_path / "whole" / "progress.csv").read_bytes()
    with pytest.raises(UsageError, match="different configuration"):
        (out / "led_ros-run.json").unlink()
        train(tiny_run_config(tiny_config, "e"), out, log=lambda _line: None)


def test_a_damaged_marker_is_refused_and_force_trains_afresh(tmp_path, tiny_config, snapshot):
    """A marker cut short is refused with one line that points to --force, and --force does it."""
    config = tiny_run_config(tiny_config, "e")
    out = tmp_path / "run"
    train(config, out, log=lambda _line: None)
    marker = out / "led_ros-run.json"
    marker.write_text(marker.read_text()[:7])
    before = snapshot(out)
    with pytest.raises(UsageError, match="is damaged; move it away, or pass --force"):
        train(config, out, log=lambda _line: None)
    assert snapshot(out) == before
    summary = train(config, out, log=lambda _line: None, force=True)
    assert summary["iterations"] == 3 and json.loads(marker.read_text())["format"]


def test_a_diverging_search_ends_its_run_early_and_the_run_is_whole(tmp_path, tiny_config):
    """xNES at eta_cov 50 overflows its covariance exponential after one iteration: the run ends
    there, as a result (its best robot chosen from the iteration before), not as an error that stops
    a campaign, and says so in its log and summary."""
    config = tiny_run_config(tiny_config, "e", iterations=6, xnes={"eta_cov": 50.0})
    lines: list[str] = []
    with np.errstate(over="ignore", invalid="ignore"):
        summary = train(config, tmp_path / "run", log=lines.append)
    assert summary["diverged_after"] == 1 and summary["iterations"] == 6
    assert any("the search diverged at iteration 2" in line for line in lines)
    assert len(read_progress(tmp_path / "run")) == 1
    best = load_npz(tmp_path / "run" / "best.npz")
    assert np.all(np.isfinite(best["params"]))
    assert load_summary(tmp_path / "run") == summary
    assert "diverged_after" not in train(tiny_run_config(tiny_config, "e", iterations=6), tmp_path / "calm",
                                         log=lambda _line: None)


def test_one_function_names_every_run_directory():
    """led-ros train's default --out, the learner's and a campaign's job all come from run_name."""
    from led_ros.reproduce.campaign import Job

    assert run_name("exploration", "ed", 3) == "exploration-ed-seed3"
    assert run_name("positioning", "e", 1, "cma") == "positioning-e-cma-seed1"
    assert Job("positioning", "e", 1, "cma").name == run_name("positioning", "e", 1, "cma")
