"""The campaign: every (task, condition, replication) training run, run locally or on Ray.

Each job is one ``led-ros train`` run in ``<out>/runs/<task>-<condition>-seed<N>``, configured from
the task's shipped ``config/<task>.yaml``, or from the defaults where a task ships none.  A
finished run (it has ``summary.json``) is skipped; an interrupted one resumes from its checkpoint
(``led_ros.core.training``), so the campaign can be killed at any moment and started again.
Post-evaluation results are cached next to each run in ``post.json``.

Stopping.  The first Ctrl-C (SIGINT, to the process group as a terminal sends it) or SIGTERM stops
the campaign within a few seconds: queued runs are cancelled, running ones stop after their current
iteration, checkpointed (the local workers ignore SIGINT and watch a shared event instead), and the
command exits 130.  A run's bad-input error stops the campaign the same way and is reported with the
run's name.  Started again, the campaign resumes.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed, wait
from dataclasses import dataclass
from multiprocessing import get_context, parent_process
from multiprocessing.connection import wait as wait_for_ready
from pathlib import Path
from typing import Any

from led_ros.config import PAPER_CONDITIONS, RunConfig, load_run_config, shipped_config
from led_ros.core.controller import atomic_write_text
from led_ros.core.training import check_run_dir, run_name, train
from led_ros.errors import UsageError, die_with_parent, errno_name, raise_interrupt, sigterm_as_interrupt
from led_ros.reproduce.postevaluation import post_evaluate
from led_ros.tasks import get_task, paper_tasks

__all__ = ["Budget", "Job", "FULL", "QUICK", "check_campaign_dir", "claim_campaign_dir", "plan", "record_invocation",
           "run_campaign", "run_job"]


@dataclass(frozen=True)
class Budget:
    """How much of the paper's study to run."""

    replications: int
    iterations: int | None  # None: the config's (the paper's 500)
    random_post_trials: int
    selection_trials: int | None = None  # None: the config's
    initial_candidates: int | None = None
    task_replications: tuple[tuple[str, int], ...] = ()  # (task, replications) where not ``replications``

    def replications_of(self, task: str) -> int:
        """The replications of ``task``: its own where it has some, else ``replications``."""
        return dict(self.task_replications).get(task, self.replications)


FULL = Budget(replications=10, iterations=None, random_post_trials=500)
# A first look in about a minute, with every output of the full campaign.
QUICK = Budget(replications=3, iterations=12, random_post_trials=100, selection_trials=20,
               initial_candidates=20)

@dataclass(frozen=True)
class Job:
    """One training run: the task's shipped config, the condition and seed, and config overrides.

    ``variant`` names the overrides (a study's reading) in the run directory's name; the paper's
    campaign has none.  ``overrides``: ((dotted key, value), ...), as ``load_run_config`` takes them.
    """

    task: str
    condition: str
    seed: int
    variant: str = ""
    overrides: tuple[tuple[str, Any], ...] = ()

    @property
    def name(self) -> str:
        return run_name(self.task, self.condition, self.seed, self.variant)

    @property
    def cost(self) -> float:
        """Relative cost, in paper-budget robot-steps: orders the jobs and the time estimates."""
        return get_task(self.task).campaign_cost[self.condition]


def config_file(task: str) -> Path | None:
    """The shipped ``config/<task>.yaml`` (source checkout or installed ``share/led_ros``), or None
    for a task that ships none and runs on the defaults; never a file of the working directory."""
    return shipped_config(task)


def job_config(job: Job, budget: Budget) -> RunConfig:
    overrides: dict[str, Any] = {**dict(job.overrides), "task": job.task, "condition": job.condition,
                                 "seed": job.seed, "iterations": budget.iterations}
    config = load_run_config(config_file(job.task), overrides)
    data = config.resolved()
    if budget.selection_trials is not None:
        data["selection"]["trials"] = budget.selection_trials
    if budget.initial_candidates is not None:
        data["xnes"]["initial_candidates"] = budget.initial_candidates
    return load_run_config(None, data)


def plan(budget: Budget, tasks: Iterable[str] | None = None) -> list[Job]:
    """Every job of the campaign (default: the paper's tasks), the most expensive first (so the pool
    ends evenly)."""
    tasks = paper_tasks() if tasks is None else tasks
    jobs = [Job(task, condition, seed) for task in tasks for condition in PAPER_CONDITIONS
            for seed in range(1, budget.replications_of(task) + 1)]
    return sorted(jobs, key=lambda j: -j.cost)


STOP_GRACE_SECONDS = 3.0  # after a stop, how long running workers get to end their iteration


class CampaignStopped(Exception):
    """Raised in a worker's run after an iteration, once the campaign is asked to stop (the run
    checkpoints that iteration as it stops)."""


# Set in each local worker by ``_init_worker``: the campaign's stop event.
_STOP: Any = None


def _init_worker(stop: Any, campaign_pid: int) -> None:
    global _STOP
    _STOP = stop
    # Ctrl-C reaches the whole process group; the parent decides, and tells the workers by _STOP.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _end_with_campaign(campaign_pid)


def _end_with_campaign(campaign_pid: int) -> None:
    """Have this worker killed when the campaign's process ends, even by kill -9.

    Otherwise it waits forever on the pool's queues, whose other ends it holds itself, and keeps
    the resource tracker (which exits once every holder of its pipe has) waiting with it.  On Linux
    the kernel sends SIGKILL (PR_SET_PDEATHSIG), whatever the worker is doing; the checkpoints are
    atomic.  That signal comes when the *thread* that started the worker ends: the pool starts its
    workers from the thread that submits the runs (``_run_local``'s) or from its manager thread,
    and both outlive the pool.  Elsewhere a thread waits for the parent's end (``_exit_with_parent``).
    """
    if not die_with_parent():
        threading.Thread(target=_exit_with_parent, name="exit-with-parent", daemon=True).start()
    if os.getppid() != campaign_pid:  # the campaign ended before the prctl, so no signal will come
        os._exit(1)


def _exit_with_parent() -> None:
    """End this process as soon as its multiprocessing parent ends, whose sentinel (a pipe or a
    handle) becomes ready then; os.getppid() would not do, as Windows keeps a dead parent's pid."""
    parent = parent_process()
    assert parent is not None  # this runs in the campaign's pool workers only
    wait_for_ready([parent.sentinel])
    os._exit(1)


def _stop_if_asked(_record: Any, _params: Any) -> None:
    if _STOP is not None and _STOP.is_set():
        raise CampaignStopped


def run_job(job: Job, budget: Budget, root: str,
            on_iteration: Callable[[Any, Any], None] | None = None) -> dict[str, Any]:
    """Train (or resume, or skip) one run and post-evaluate its best controller; return both.

    ``on_iteration`` is also called after each iteration (the bench times them)."""
    _stop_if_asked(None, None)  # a run the pool had already queued when the campaign stopped

    def iteration_done(record: Any, params: Any) -> None:
        _stop_if_asked(record, params)
        if on_iteration is not None:
            on_iteration(record, params)

    out = Path(root) / "runs" / job.name
    summary = train(job_config(job, budget), out, log=lambda _line: None, on_iteration=iteration_done)
    post_file = out / "post.json"
    if post_file.exists():
        post = json.loads(post_file.read_text())
    else:
        post = post_evaluate(job.task, out / "best.npz", budget.random_post_trials)
        atomic_write_text(post_file, json.dumps(post))
    return {"job": job.__dict__, "summary": summary, "post": post}


CAMPAIGN_MARKER = "led_ros-campaign.json"
CAMPAIGN_FORMAT = 2  # 2: the marker lists the files the campaign writes; 1 did not


def _read_marker(root: Path) -> dict[str, Any] | None:
    """The campaign marker of ``root``, or None without one (UsageError if it is damaged)."""
    marker = root / CAMPAIGN_MARKER
    if not marker.exists():
        return None
    try:
        data = json.loads(marker.read_text())
        if not isinstance(data, dict) or not isinstance(data.get("files", []), list):
            raise ValueError
    except (OSError, ValueError):
        raise UsageError(f"{marker} is damaged; move it away, or choose another --out") from None
    return data


def record_invocation(root: Path, command: str, trained: int, wall_seconds: float) -> list[dict[str, Any]]:
    """Add an invocation (its command line, the runs it trained, its wall time) to the campaign's
    marker; return every invocation so far, the first first.  A campaign resumed or extended over
    several invocations reports them all."""
    data = _read_marker(root) or {"format": CAMPAIGN_FORMAT}
    data.setdefault("invocations", []).append({"command": command, "trained": int(trained),
                                               "wall_seconds": float(wall_seconds)})
    atomic_write_text(root / CAMPAIGN_MARKER, json.dumps(data) + "\n")
    return data["invocations"]


def check_campaign_dir(root: Path) -> None:
    """A campaign's --out is a directory, or does not exist yet."""
    if root.exists() and not root.is_dir():
        raise UsageError(f"--out {root} exists and is not a directory")


def claim_campaign_dir(root: Path, outputs: Sequence[str], jobs: list[Job], budget: Budget) -> None:
    """Make ``root`` a campaign directory of ours, where the command will write ``outputs`` (paths
    relative to it) and the run directories of ``jobs``; nothing is written before every check.

    Refused: a directory that is not empty and has no campaign marker (it is not ours), an output
    that exists but the marker does not list (a file of the user's), and a run directory that
    ``train`` would refuse.  The marker then lists the outputs, so that only led_ros's own files
    are ever replaced.  A marker of format 1 listed nothing: the outputs present are taken as its.
    """
    check_campaign_dir(root)
    data = _read_marker(root)
    if data is None and root.is_dir() and any(root.iterdir()):
        raise UsageError(f"{root} is not empty and is not a led_ros campaign directory (no {CAMPAIGN_MARKER}); "
                         "choose another --out")
    owned = set(data.get("files", outputs)) if data is not None else set()
    for name in outputs:
        if (root / name).exists() and name not in owned:
            raise UsageError(f"{root / name} was not written by a led_ros campaign in {root}; choose another --out, "
                             "or move it away")
    for job in jobs:
        try:
            check_run_dir(job_config(job, budget), root / "runs" / job.name)
        except UsageError as exc:
            raise _failed(job, exc) from None
    data = {"format": CAMPAIGN_FORMAT, **(data or {})}
    data["format"], data["files"] = CAMPAIGN_FORMAT, sorted(owned | set(outputs))
    try:
        root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(root / CAMPAIGN_MARKER, json.dumps(data) + "\n")
    except OSError as exc:
        raise UsageError(f"cannot write in --out {root}: {exc.strerror} ({errno_name(exc)})") from None


def _format_duration(seconds: float) -> str:
    return f"{int(seconds // 60)}m{int(seconds % 60):02d}s"


def run_campaign(jobs: list[Job], budget: Budget, root: Path, executor: str = "local", workers: int = 2,
                 address: str | None = None, log: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """Run every job; print a line with an ETA as each one ends; return the results in job order."""
    check_campaign_dir(root)
    root.mkdir(parents=True, exist_ok=True)
    total_cost = sum(j.cost for j in jobs)
    done_cost, results, started = 0.0, {}, time.perf_counter()

    def finished(job: Job, result: dict[str, Any]) -> None:
        nonlocal done_cost
        results[job] = result
        done_cost += job.cost
        elapsed = time.perf_counter() - started
        # Summed in the order the runs end, the costs can pass their total by a round-off at the end.
        eta = elapsed / done_cost * max(total_cost - done_cost, 0.0)
        diverged = result["summary"].get("diverged_after")
        log(f"[{len(results)}/{len(jobs)}] {job.name}: best {result['summary']['best_fitness']:.3f}, "
            f"post-evaluated {result['post']['mean']:.3f}"
            + ("" if diverged is None else f" (its search diverged after iteration {diverged})")
            + f"; elapsed {_format_duration(elapsed)}, eta {_format_duration(eta)}")

    if executor not in ("local", "ray"):
        raise UsageError(f"unknown executor {executor!r}; valid choices: local, ray")
    run = _run_local if executor == "local" else _run_ray
    with sigterm_as_interrupt():
        run(jobs, budget, root, workers, address, finished)
    return [results[job] for job in jobs]


def _failed(job: Job, exc: BaseException) -> BaseException:
    """A run's bad input, named by the run; anything else (a bug) as it is."""
    if isinstance(exc, UsageError):
        return UsageError(f"run {job.name}: {exc}")
    return exc


def _run_local(jobs: list[Job], budget: Budget, root: Path, workers: int, _address: str | None,
               finished: Callable[[Job, dict[str, Any]], None]) -> None:
    context = get_context("spawn")
    stop = context.Event()
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                               initargs=(stop, os.getpid()))
    futures: dict[Any, Job] = {}
    try:
        futures = {pool.submit(run_job, job, budget, str(root)): job for job in jobs}
        for future in as_completed(futures):
            exc = future.exception()
            if exc is not None:
                raise _failed(futures[future], exc) from None
            finished(futures[future], future.result())
    except BaseException:
        stop.set()  # running workers stop after their iteration, checkpointed; queued runs never start
        running = [f for f in futures if not f.cancel() and not f.done()]
        wait(running, timeout=STOP_GRACE_SECONDS)
        # A worker still busy (compiling a kernel, or in a long evaluation) is killed: its last
        # checkpoint is whole, at most CHECKPOINT_SECONDS behind.  (ProcessPoolExecutor.kill_workers
        # arrives in Python 3.14.)
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            if process.is_alive():
                process.kill()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_ray(jobs: list[Job], budget: Budget, root: Path, workers: int, address: str | None,
             finished: Callable[[Job, dict[str, Any]], None]) -> None:
    try:
        import ray
    except ImportError:
        raise UsageError("--executor ray needs Ray: pip install 'led_ros[ray]'") from None
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False,
             num_cpus=None if address else workers)  # None: ray.init's default, the cluster's own
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, raise_interrupt)  # ray.init installs a SIGTERM handler of its own
    remote = ray.remote(run_job)
    refs = {remote.remote(job, budget, str(root)): job for job in jobs}
    pending = list(refs)
    try:
        while pending:
            # A bounded wait: a blocking ray.wait holds the main thread in C++, where Ctrl-C's
            # KeyboardInterrupt is not raised until a run ends.
            ready, pending = ray.wait(pending, num_returns=1, timeout=0.1)
            if not ready:
                continue
            try:
                result = ray.get(ready[0])
            except ray.exceptions.RayTaskError as exc:
                raise _failed(refs[ready[0]], exc.cause if exc.cause is not None else exc) from None
            finished(refs[ready[0]], result)
    finally:
        # Queued runs are dropped; a running one gets a KeyboardInterrupt mid-iteration, and its
        # checkpoint is whole.  Then the local Ray instance, workers and all, is shut down.
        for ref in pending:
            ray.cancel(ref)
        if pending:
            ray.wait(pending, num_returns=len(pending), timeout=STOP_GRACE_SECONDS)
        if address is None:
            ray.shutdown()
