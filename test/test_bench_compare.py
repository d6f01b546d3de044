"""``led-ros bench --compare REV``: two source trees timed side by side, each figure a ratio.

The trees are two commits of a small git repository holding a stand-in ``led_ros`` with the parts
the bench's worker uses (RunConfig, NetworkShape, the task registry, a fast engine, the graph
figures).  Its engine runs on a clock of its own: the worker's ``time.perf_counter`` advances only
by CALL_SECONDS in each engine call, which reports RATE robot-steps per second of that clock, so no
load on the machine enters the figures; its graph figures are constants.  The newer commit is twice
as fast in the engine and three times in the graph.  So the ratios are known
exactly, and the test checks their direction, the interleaving and the git plumbing, not a speed.
"""

from __future__ import annotations

import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from led_ros import bench

STAND_IN = {
    "led_ros/__init__.py": "",
    "led_ros/core/__init__.py": "",
    "led_ros/config.py": """
        import types

        class RunConfig:
            def __init__(self, task):
                self.world = types.SimpleNamespace(network_inputs=2, trials_per_evaluation=3)
    """,
    "led_ros/core/network.py": """
        class NetworkShape:
            def __init__(self, n_in, n_hid, n_out):
                self.n_in = n_in
    """,
    "led_ros/tasks/__init__.py": """
        import time
        import numpy as np

        RATE = {rate}  # robot-steps per second of the stand-in's clock
        CALL_SECONDS = 0.002
        clock = [0.0]
        time.perf_counter = lambda: clock[0]  # the worker times the engine by this clock

        class Engine:
            def evaluate_with_steps(self, population, trials):
                clock[0] += CALL_SECONDS
                return np.zeros(len(population)), np.array([RATE * CALL_SECONDS])

        class Spec:
            def fast_engine(self, world, shape, threads):
                return Engine()

            def make_trials(self, world, seed, n):
                return list(range(n))

        def get_task(name):
            if name != "exploration":  # the one task this tree has
                raise KeyError(name)
            return Spec()
    """,
    "led_ros/bench.py": """
        import os

        def _graph_figures(seconds):
            with open(os.environ["STAND_IN_LOG"], "a") as log:  # the order of the trees' turns
                log.write("{graph}\\n")
            return {{"one_process_steps_per_s": {graph}, "across_processes_steps_per_s": {graph} / 2}}
    """,
}


def commit_tree(repo: Path, rate: float, graph: float, message: str) -> None:
    for path, text in STAND_IN.items():
        target = repo / path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(textwrap.dedent(text).format(rate=rate, graph=graph))
    git = ["git", "-C", str(repo), "-c", "user.name=test", "-c", "user.email=test@example.com"]
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", message], check=True)


@pytest.fixture
def repo(tmp_path, monkeypatch):
    """The stand-in's repository: commit "old" at 1 M steps/s and 1,000 lockstep steps/s, then HEAD
    at 2 M and 3,000.  The populations are small ones (the real ones need trained networks)."""
    repo = tmp_path / "repo"
    repo.mkdir()
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    commit_tree(repo, 1e6, 1000.0, "old")
    subprocess.run(["git", "-C", str(repo), "tag", "old"], check=True)
    commit_tree(repo, 2e6, 3000.0, "new")
    monkeypatch.setenv("STAND_IN_LOG", str(tmp_path / "turns.log"))
    monkeypatch.setattr(bench, "fast_populations",
                        lambda task: {"n01": np.zeros((4, 3)), "trained": np.ones((4, 3))})
    return repo


def test_compare_gives_each_figure_as_this_tree_over_the_revision(repo, tmp_path):
    report = bench.compare_bench("old", seconds=0.2, repeats=3, tree=repo)
    # The trees take turns in alternating order (so a drift in the machine's speed falls on both).
    assert (tmp_path / "turns.log").read_text().split() == ["1000.0", "3000.0", "3000.0", "1000.0", "1000.0", "3000.0"]
    assert report["repeats"] == 3 and report["rev"] == "old"
    assert report["commit"] == subprocess.run(["git", "-C", str(repo), "rev-parse", "old"], capture_output=True,
                                              text=True, check=True).stdout.strip()
    # Only the task both trees have; then the graph's two figures.
    assert sorted(report["figures"]) == ["exploration/n01", "exploration/trained", "graph/across_processes",
                                         "graph/one_process"]
    for population in ("n01", "trained"):
        figure = report["figures"][f"exploration/{population}"]
        assert len(figure["base"]["repeats"]) == len(figure["this"]["repeats"]) == 3
        assert figure["base"]["median"] == pytest.approx(1e6, rel=1e-9)
        assert figure["this"]["median"] == pytest.approx(2e6, rel=1e-9)
        assert figure["ratio"]["min"] == pytest.approx(2.0, rel=1e-9)
        assert figure["ratio"]["max"] == pytest.approx(2.0, rel=1e-9)
    for key, old in (("one_process", 1000.0), ("across_processes", 500.0)):
        figure = report["figures"][f"graph/{key}"]
        assert figure["base"]["repeats"] == [old] * 3 and figure["this"]["repeats"] == [3 * old] * 3
        assert figure["ratio"]["repeats"] == [3.0] * 3
    assert len(report["lines"]) == 1 + 4
    assert report["lines"][-2].startswith("graph lockstep, one process: old 1000 [1000-1000] steps/s, this tree "
                                          "3000 [3000-3000] steps/s, ratio 3.00 [3.00-3.00]")
    # The temporary worktree is gone.
    listed = subprocess.run(["git", "-C", str(repo), "worktree", "list"], capture_output=True, text=True, check=True)
    assert len(listed.stdout.strip().splitlines()) == 1


def test_each_tree_chooses_its_own_numba_settings(tmp_path, monkeypatch):
    """A worker's environment keeps the user's numba settings and drops those led_ros chose in this
    process (``led_ros.NUMBA_ENVIRONMENT_SET``): the other revision's tree must not run with this
    tree's codegen tuning or cache."""
    import led_ros

    monkeypatch.setenv("NUMBA_CPU_FEATURES", "+chosen-here")
    monkeypatch.setenv("NUMBA_OPT", "2")  # the user's
    monkeypatch.setattr(led_ros, "NUMBA_ENVIRONMENT_SET", {"NUMBA_CPU_FEATURES"})
    env = bench.worker_environment(tmp_path)
    assert "NUMBA_CPU_FEATURES" not in env and env["NUMBA_OPT"] == "2"
    assert env["PYTHONPATH"] == str(tmp_path) and env["NUMBA_NUM_THREADS"] == "1"
    monkeypatch.setattr(led_ros, "NUMBA_ENVIRONMENT_SET", set())  # the user set it: kept
    assert bench.worker_environment(tmp_path)["NUMBA_CPU_FEATURES"] == "+chosen-here"


def test_the_bench_says_whether_the_kernels_have_vector_gathers(monkeypatch):
    monkeypatch.delenv("NUMBA_CPU_FEATURES", raising=False)
    assert bench.vector_gathers() == "numba's default"
    monkeypatch.setenv("NUMBA_CPU_FEATURES", "+avx2,+fma,+prefer-no-gather")
    assert bench.vector_gathers() == "off (prefer-no-gather)"
    monkeypatch.setenv("NUMBA_CPU_FEATURES", "+avx2,-prefer-no-gather")
    assert bench.vector_gathers() == "as NUMBA_CPU_FEATURES says"


def test_compare_refuses_what_is_not_a_revision_or_not_a_checkout(repo, tmp_path):
    with pytest.raises(RuntimeError, match="'no-such-rev' is not a revision"):
        bench.compare_bench("no-such-rev", tree=repo)
    (tmp_path / "plain").mkdir()
    with pytest.raises(RuntimeError, match="needs led_ros to run from a git checkout"):
        bench.compare_bench("HEAD", tree=tmp_path / "plain")


def test_compare_of_a_bad_revision_is_a_usage_error_on_the_command_line(run_cli):
    """One line naming the revision, exit status 2 (the CLI turns compare_bench's RuntimeError into
    a usage error)."""
    from test_cli import assert_usage_error

    assert_usage_error(run_cli("bench", "--compare", "no-such-rev-of-led-ros"), "no-such-rev-of-led-ros",
                       "is not a revision")
