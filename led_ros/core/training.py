"""A training run on disk: progress, atomic checkpoints, resuming, selection of the best controller.

A run directory holds:

* ``led_ros-run.json``: the marker that makes it a led_ros run directory (format version and the
  results fingerprint of its configuration).  A directory that is not empty and has no marker is
  not ours and is refused, unless ``force``, which then replaces only the files listed here;
* ``led_ros-run.lock``: the advisory lock (``fcntl.flock``) that a training holds while it runs,
  holding its PID: a second training of the same directory (another ``train``, a campaign's
  worker, the learner) fails at once, naming that process;
* ``config.yaml``: the resolved configuration (every default filled in);
* ``progress.csv``: one row per iteration (``IterationRecord`` fields), written with the checkpoint
  (so it never runs ahead of it);
* ``checkpoint.npz``: the whole state after a finished iteration, written atomically at most every
  ``checkpoint_seconds`` (``CHECKPOINT_SECONDS``) of training, after the last iteration, and when
  the run stops on an exception (Ctrl-C, SIGTERM by way of the command line, a campaign's stop);
* ``best.npz``: the chosen controller (see ``led_ros.core.controller``);
* ``summary.json``: task, condition, seed, iterations, steps, best fitness, wall seconds;
* ``post.json``: a campaign's post-evaluation of ``best.npz`` (``led_ros.reproduce``);
* ``bags/best/``: the best controller's episodes on the first ``RECORDED_TRIALS`` trials of
  ``led-ros evaluate --seed <seed>`` (the systematic post-evaluation for positioning), recorded by
  the fast engine as the node graph would record them (``led_ros.bags.rollouts``; needs the ROS 2
  message packages, and is skipped with a log line without them).

The best controller is chosen by re-evaluation, not by a lucky training score: the best sample of
every iteration is kept, the ``selection.candidates`` with the highest training fitness plus the
final centre (or D's final network) are evaluated on ``selection.trials`` held-out trials keyed
(seed, 2), and the highest mean wins (the earliest on ties).

A run killed at any point and started again on the same directory resumes from its checkpoint and
ends bit-identical to an uninterrupted run: every random draw comes from generators whose state is
checkpointed or from trial keys derived from (seed, iteration).  A run stopped by an exception
loses only the iteration it was in; a kill -9 loses at most ``checkpoint_seconds`` of iterations.
Checkpoints are spaced in time because each one rewrites the whole state and fsyncs it: every
iteration, that cost 5 to 8 ms, a sixth of a positioning iteration (issue 13).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import hashlib
import io
import json
import os
import shutil
import sys
import time
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from threadpoolctl import threadpool_limits

from led_ros import strict_yaml
from led_ros.config import RunConfig, from_dict
from led_ros.core.conditions import SELECTION_STREAM, Condition, IterationRecord, make_condition, results_fingerprint
from led_ros.core.controller import Controller, atomic_savez, atomic_write_text, save_controller, temporary_path
from led_ros.core.optimizer import SearchDiverged
from led_ros.errors import UsageError, errno_name
from led_ros.tasks import Task, make_task

__all__ = ["GRAPH_RUN_FILE", "RUN_FILES", "check_run_dir", "run_name", "train"]

MANIFEST = "led_ros-run.json"
MANIFEST_FORMAT = 1
LOCK = "led_ros-run.lock"
GRAPH_RUN_FILE = "backend-graph"  # the learner's mark of a run trained through the node graph


def run_name(task: str, condition: str, seed: int, variant: str = "") -> str:
    """The name of a run's directory under ``runs/``, where ``led-ros train``, the learner and a
    campaign put it; ``variant`` names a study's reading."""
    return f"{task}-{condition}{f'-{variant}' if variant else ''}-seed{seed}"
# Every path led_ros writes in a run directory (relative to it): all that --force replaces.
RUN_FILES = (MANIFEST, LOCK, "config.yaml", "progress.csv", "checkpoint.npz", "best.npz", "summary.json", "post.json",
             GRAPH_RUN_FILE, "bags/best")
FORCE = "--force (-p force:=true for the learner node)"  # what replaces a directory's run files
RECORDED_TRIALS = 3  # episodes of the best controller recorded into bags/best
CHECKPOINT_SECONDS = 1.0  # the most training time between checkpoints (module docstring)


def _csv_text(rows: list[IterationRecord]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(IterationRecord._fields)
    for row in rows:
        writer.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return buffer.getvalue()


def _digest(fingerprint: str) -> str:
    return hashlib.sha256(fingerprint.encode()).hexdigest()


def _write_manifest(out: Path, fingerprint: str) -> None:
    atomic_write_text(out / MANIFEST, json.dumps({"format": MANIFEST_FORMAT, "fingerprint": _digest(fingerprint)})
                       + "\n")


def _manifest_says(out: Path, fingerprint: str) -> bool | None:
    """Whether the marker of ``out`` names this run; None without a marker (UsageError if damaged)."""
    manifest = out / MANIFEST
    if not manifest.exists():
        return None
    try:
        theirs = json.loads(manifest.read_text())
        return bool(theirs["format"] == MANIFEST_FORMAT and theirs["fingerprint"] == _digest(fingerprint))
    except (OSError, ValueError, KeyError, TypeError):
        raise UsageError(f"{manifest} is damaged; move it away, or pass {FORCE} to train into {out} afresh") from None


def _legacy_run(out: Path, fingerprint: str) -> bool | None:
    """A run directory written before the marker existed (its config and a checkpoint): whether it
    holds this run; None if it is not one."""
    config_file = out / "config.yaml"
    if not (config_file.is_file() and (out / "checkpoint.npz").is_file()):
        return None
    try:
        return results_fingerprint(from_dict(RunConfig, strict_yaml.load(config_file.read_text()))) == fingerprint
    except (yaml.YAMLError, UsageError, TypeError, AttributeError, UnicodeDecodeError):
        return None


def _nothing_written(out: Path) -> bool:
    """Whether the directory ``out`` holds nothing but its lock or a run file's temporary, left by a
    run killed in its very first write: a run not yet started, which may start there."""
    ours = {temporary_path(out / name).name for name in RUN_FILES} | {LOCK}
    return all(entry.name in ours for entry in out.iterdir())


def _remove_run_files(out: Path) -> None:
    """Remove what led_ros wrote in ``out`` (``RUN_FILES`` and their temporaries), and nothing else:
    a user's files beside them, ``bags/`` of their own among them, stay."""
    for name in RUN_FILES:
        if name == LOCK:  # held by this very training
            continue
        for target in (out / name, temporary_path(out / name)):
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            elif target.exists() or target.is_symlink():
                target.unlink()
    with contextlib.suppress(OSError):  # bags/ itself only if nothing of the user's is left in it
        (out / "bags").rmdir()


@contextlib.contextmanager
def _run_lock(out: Path) -> Iterator[Callable[[], None]]:
    """Hold ``out``'s advisory lock while the block runs: one training per run directory.  The
    block gets a function that writes this process's PID into the lock file, for a second
    process's message.

    The lock file is never replaced (a rename would leave a second process locking another inode)
    and stays behind, holding the last holder's PID.
    """
    handle = open(out / LOCK, "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise UsageError(f"{out} is being trained by process {holder}; wait for it to end, or choose another "
                             "out directory") from None
        raise
    def name_the_holder() -> None:
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()

    try:
        yield name_the_holder
    finally:
        handle.close()


def _writable(out: Path) -> None:
    """Create ``out`` if need be and prove it writable, before anything is trained: an OS error
    here is bad input (UsageError naming the path and the error), not a failure mid-run."""
    probe = temporary_path(out / LOCK)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with open(probe, "w") as handle:
            handle.write("probe")
            handle.flush()
            os.fsync(handle.fileno())
        probe.unlink()
    except OSError as exc:
        with contextlib.suppress(OSError):
            probe.unlink()
        raise UsageError(f"cannot write in --out {out}: {exc.strerror} ({errno_name(exc)})") from None


def _claim(out: Path, fingerprint: str, force: bool) -> bool:
    """Whether ``out`` may hold this run; True if it must be started afresh (``force``).

    Configurations are compared by ``results_fingerprint``: a run is the same run whatever the
    sections its condition never reads say (an E run does not depend on ``ed.*``), so a campaign
    under a new E&D default reuses its E and D runs.  Nothing is written here.
    """
    if out.is_symlink() and not out.exists():
        raise UsageError(f"--out {out} is a symbolic link to {os.readlink(out)}, which does not exist")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a directory")
    if not out.exists() or _nothing_written(out):
        return False
    # The run's own config.yaml decides where the marker does not (no marker yet, or one of an
    # earlier fingerprint form, which is then renewed).
    try:
        said = _manifest_says(out, fingerprint)
    except UsageError:  # a damaged marker: --force starts afresh, as its message says
        if force:
            return True
        raise
    same = said or _legacy_run(out, fingerprint)
    if same:
        return False
    if force:
        return True
    if same is None:
        raise UsageError(f"{out} is not empty and is not a led_ros run directory; choose another out directory, "
                         f"or pass {FORCE} to train into it")
    raise UsageError(f"{out} holds a run with a different configuration; choose another out directory, "
                     f"or pass {FORCE} to replace it")


def check_run_dir(config: RunConfig, out: Path) -> None:
    """UsageError if ``train(config, out)`` would refuse ``out``; nothing is written (a campaign
    checks all its run directories before it writes anything)."""
    config.validate()
    _claim(Path(out), results_fingerprint(config), force=False)


def _read_summary(path: Path) -> dict[str, Any]:
    summary: dict[str, Any] = json.loads(path.read_text())
    return summary


def _warn_on_stderr(line: str) -> None:
    print(f"warning: {line}", file=sys.stderr)


def train(config: RunConfig, out: Path, log: Callable[[str], None] = print,
          on_iteration: Callable[[IterationRecord, np.ndarray], None] | None = None, force: bool = False,
          on_create: Callable[[Path], None] | None = None, checkpoint_seconds: float = CHECKPOINT_SECONDS,
          warn: Callable[[str], None] = _warn_on_stderr) -> dict[str, Any]:
    """Run (or resume, or report) the training that ``config`` describes in directory ``out``.

    ``log`` receives the progress lines, ``warn`` the lines a quiet ``log`` must not hide (a
    demonstration recording recovered from a file cut short); ``on_iteration``, if given, each
    iteration's record and best parameters (the learner node publishes them); whatever it raises
    stops the run with the iteration checkpointed.  ``force`` trains into a directory that is not
    this run's, replacing the run files there.  ``on_create``, if given, is called with ``out`` once
    a new run directory is made (the learner marks its backend there).  ``checkpoint_seconds``: the
    most training time between checkpoints; 0 writes one after every iteration (the learner, whose
    stop ends its training thread wherever it is, with no exception to save on).
    """
    # xNES decomposes a p x p covariance every iteration.  Multithreaded BLAS on so small a matrix
    # only fights the evaluation (and parallel runs) for the cores: 0.66 s instead of 8 ms for
    # p = 212 on a loaded 2-core machine.
    with threadpool_limits(limits=1, user_api="blas"):
        return _train(config, out, log, on_iteration, force, on_create, checkpoint_seconds, warn)


def _train(config: RunConfig, out: Path, log: Callable[[str], None],
           on_iteration: Callable[[IterationRecord, np.ndarray], None] | None, force: bool,
           on_create: Callable[[Path], None] | None, checkpoint_seconds: float,
           warn: Callable[[str], None]) -> dict[str, Any]:
    config.validate()
    out = Path(out)
    fingerprint = results_fingerprint(config)
    if not _claim(out, fingerprint, force) and (out / "summary.json").exists():
        log(f"{out}: run already complete")  # nothing written, so a finished run reads anywhere
        return _read_summary(out / "summary.json")
    task = make_task(config)
    condition = make_condition(config, task)  # a bad demonstration recording is refused here
    # After every refusal: the directory is created only for a run that may go there.
    _writable(out)
    with _run_lock(out) as lock:
        return _train_locked(config, out, fingerprint, task, condition, lock, log, on_iteration, force, on_create,
                             checkpoint_seconds, warn)


def _train_locked(config: RunConfig, out: Path, fingerprint: str, task: Task, condition: Condition,
                  lock: Callable[[], None], log: Callable[[str], None],
                  on_iteration: Callable[[IterationRecord, np.ndarray], None] | None, force: bool,
                  on_create: Callable[[Path], None] | None, checkpoint_seconds: float,
                  warn: Callable[[str], None]) -> dict[str, Any]:
    """The training, once ``out``'s lock is held; ``lock()`` writes this process's PID into it, as
    soon as the run is known to go ahead (a refused run changes nothing)."""
    if _claim(out, fingerprint, force):  # again, now that no other training can change the directory
        _remove_run_files(out)
        log(f"{out}: --force: its run files are replaced by this run's")
    elif out.is_dir() and not _nothing_written(out) and not _manifest_says(out, fingerprint):
        _write_manifest(out, fingerprint)  # a run of an earlier version, adopted
    summary_file = out / "summary.json"
    if summary_file.exists():
        log(f"{out}: run already complete")
        return _read_summary(summary_file)

    n_params = task.shape.n_params
    label = f"[{config.task} {config.condition} seed {config.seed}]"
    for note in condition.notes:  # what a demonstration recording provided
        log(f"{label} {note}")
    for line in condition.warnings:
        warn(f"{label} {line}")
    checkpoint = out / "checkpoint.npz"
    rows: list[IterationRecord] = []
    archive = np.empty((0, n_params))
    elapsed = 0.0
    started = time.perf_counter()
    if checkpoint.exists():
        try:
            with np.load(checkpoint, allow_pickle=False) as data:
                state = {k: data[k] for k in data.files}
            condition.load_state_dict(state)
            rows = [IterationRecord(int(r[0]), float(r[1]), float(r[2]), float(r[3]), float(r[4]), int(r[5]), int(r[6]))
                    for r in state["rows"]]
            archive = state["archive"]
            elapsed = float(state["elapsed"])
        except (OSError, ValueError, KeyError, IndexError, EOFError, zipfile.BadZipFile) as exc:
            # Nothing is touched: the user decides whether to restore the file or start over.
            reason = f"missing {exc}" if isinstance(exc, KeyError) else type(exc).__name__
            raise UsageError(f"{checkpoint} is damaged or not a led_ros checkpoint ({reason}); move it away "
                             "to start the run again") from None
        lock()
        log(f"{label} resuming after iteration {len(rows)} of {config.iterations}")
    else:
        lock()
        _write_manifest(out, fingerprint)
        atomic_write_text(out / "config.yaml", yaml.safe_dump(config.resolved(), sort_keys=False))
        if on_create is not None:
            on_create(out)
        log(f"{label} {task.shape} network, {n_params} parameters, {config.iterations} iterations")
        condition.start()

    # The iterations done and the condition's state after the last of them, taken together after
    # each iteration: an exception mid-iteration (Ctrl-C) leaves the condition half-updated, and
    # the checkpoint it gets is this one.
    done = (len(rows), condition.state_dict())
    saved = len(rows)  # the iterations the checkpoint file holds

    def save_checkpoint() -> None:
        nonlocal saved
        count, state = done
        state = dict(state, rows=np.array(rows[:count], dtype=np.float64).reshape(count, len(IterationRecord._fields)),
                     archive=archive[:count], elapsed=np.array(elapsed + time.perf_counter() - started))
        atomic_savez(checkpoint, state)
        atomic_write_text(out / "progress.csv", _csv_text(rows[:count]))
        saved = count

    if not rows:
        save_checkpoint()  # the start's state (its random candidates evaluated)
    first = len(rows) + 1
    archive = np.concatenate([archive, np.empty((config.iterations - len(rows), n_params))])
    # The ETA is timed from the end of this session's first iteration: the start (100 random
    # candidates) and the first iteration (numba compiling its kernels) are not the pace.
    paced_from: float | None = None
    saved_at = time.perf_counter()
    diverged: SearchDiverged | None = None
    try:
        for iteration in range(first, config.iterations + 1):
            try:
                record, best_params = condition.iterate(iteration)
            except SearchDiverged as exc:
                diverged = exc
                log(f"{label} {exc}; the run ends after iteration {iteration - 1}")
                break
            state = condition.state_dict()
            rows.append(record)
            archive[iteration - 1] = best_params
            done = (iteration, state)
            now = time.perf_counter()
            if now - saved_at >= checkpoint_seconds or iteration == config.iterations:
                save_checkpoint()
                saved_at = now
            if paced_from is None:
                paced_from, eta = now, None
            else:
                eta = (now - paced_from) / (iteration - first) * (config.iterations - iteration)
            log(_progress_line(label, record, config.iterations, eta))
            if on_iteration is not None:
                on_iteration(record, best_params)
    except BaseException:
        if done[0] > saved:
            save_checkpoint()
        raise
    if diverged is not None and done[0] > saved:
        save_checkpoint()

    # Selection of the best controller on held-out trials.
    order = np.argsort([-r.best for r in rows], kind="stable")[: config.selection.candidates]
    final = condition.final()
    candidates = np.vstack([archive[order]] + ([final[None]] if np.all(np.isfinite(final)) else []))
    held_out = task.trials((config.seed, SELECTION_STREAM), config.selection.trials)
    scores, steps = task.engine.evaluate_with_steps(candidates, held_out)
    scores = scores.mean(axis=1)
    selection_steps = int(steps.sum())
    winner = int(np.argmax(scores))
    save_controller(out / "best.npz", Controller(candidates[winner], task.shape, config.task, config.condition,
                                                 config.seed, float(scores[winner]), config.resolved()))
    _record_best(config, task, candidates[winner], out, log, label)
    wall = elapsed + time.perf_counter() - started
    summary = {
        "task": config.task,
        "condition": config.condition,
        "seed": config.seed,
        "iterations": config.iterations,
        "evaluation_steps": condition.eval_steps,
        "demonstration_steps": condition.demo_steps,
        "selection_steps": selection_steps,
        "best_fitness": float(scores[winner]),
        "best_fitness_trials": config.selection.trials,
        "best_training_fitness": max(r.best for r in rows),
        "final_iteration_best": rows[-1].best if rows else float("nan"),
        "wall_seconds": round(wall, 3),
    }
    if diverged is not None:  # the last iteration before the search stopped being finite
        summary["diverged_after"] = len(rows)
    atomic_write_text(summary_file, json.dumps(summary, indent=2) + "\n")
    log(f"{label} done in {wall:.1f} s: best controller scores {scores[winner]:.2f} on "
        f"{config.selection.trials} held-out trials -> {out / 'best.npz'}")
    return summary


def _record_best(config: RunConfig, task: Task, params: np.ndarray, out: Path, log: Callable[[str], None],
                 label: str) -> None:
    """Record the best controller's first RECORDED_TRIALS evaluation trials into ``out/bags/best``.

    The trials are those of ``led-ros evaluate --seed <run seed>`` (its systematic protocol where
    the task has one), so ``led-ros evaluate --controller best.npz --seed <seed> --trials 3
    --record DIR`` writes the same messages.  Nothing here changes the run's results.
    """
    try:
        from led_ros import messages  # noqa: F401 (the ROS 2 message packages)
        from led_ros.bags.rollouts import episodes_from_rollout, write_episodes
    except ImportError as exc:  # the ROS 2 message packages are not installed
        log(f"{label} not recording bags/best: {exc}")
        return
    spec = task.spec
    protocol = "systematic" if spec.post_trials is not None else "random"
    maker = spec.post_trials if spec.post_trials is not None else spec.make_trials
    trials = maker(task.world, config.seed, RECORDED_TRIALS)
    # The fast engine itself, whatever engine trained (make_task may wrap another one in).
    rollout = spec.fast_engine(task.world, task.shape).rollout(params, trials)
    episodes = episodes_from_rollout(task.world, trials, rollout, params, task.shape)
    target = out / "bags" / "best"
    write_episodes(target, config.task, task.world, episodes, trial_seed=config.seed, protocol=protocol, force=True)
    log(f"{label} recorded the best controller on {RECORDED_TRIALS} {protocol} evaluation trials -> {target}")


def _progress_line(label: str, r: IterationRecord, total: int, eta: float | None) -> str:
    """One iteration's progress line; ``eta`` in s, None while there is no pace to go by."""
    parts = [f"{label} iter {r.iteration:4d}/{total}", f"best {r.best:7.3f}", f"mean {r.mean:7.3f}"]
    if not np.isnan(r.special):
        parts.append(f"S_d {r.special:7.3f}")
    if not np.isnan(r.demo_mse):
        parts.append(f"mse {r.demo_mse:.4f}")
    parts.append(f"steps {r.eval_steps + r.demo_steps:.3g}")
    parts.append("eta -" if eta is None else f"eta {int(eta // 60)}m{int(eta % 60):02d}s")
    return "  ".join(parts)
