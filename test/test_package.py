"""Package-level behaviour: the numba cache key, and what the scripts install."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import led_ros
from conftest import descendants
from deadlines import deadline


def cache_dir(env: dict[str, str]) -> str:
    code = "import os, led_ros; print(os.environ['NUMBA_CACHE_DIR'])"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_numba_cache_is_keyed_by_the_compiled_sources(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    first = cache_dir(env)
    assert first.startswith(str(tmp_path / "led_ros" / "numba")) and first == cache_dir(env)
    # A user's own cache directory is respected.
    assert cache_dir({**env, "NUMBA_CACHE_DIR": str(tmp_path / "mine")}) == str(tmp_path / "mine")


# A lane loop of the kernels' logistic (a table lookup in glibc's exp), compiled in a fresh process
# with no cache; it prints the CPU features numba compiled for and whether the code has a gather.
LANE_LOOP = """
import os, led_ros, numba, numpy as np
from led_ros.core.netkernels import logistic

@numba.njit(error_model="numpy")
def lanes(pre, out):
    for q in range(pre.shape[0]):
        out[q] = logistic(pre[q])

pre = np.linspace(-8.0, 8.0, 64)
out = np.empty(64)
lanes(pre, out)
assert out.tolist() == [logistic(v) for v in pre.tolist()]
print(os.environ.get("NUMBA_CPU_FEATURES", ""))
print("gather" in lanes.inspect_asm(lanes.signatures[0]))
"""


def lane_loop(env: dict[str, str]) -> tuple[str, bool]:
    out = subprocess.run([sys.executable, "-c", LANE_LOOP], env=env, capture_output=True, text=True, check=True)
    features, gathers = out.stdout.split()
    assert out.stderr == "", out.stderr  # no LLVM warning of an unknown feature
    return features, gathers == "True"


@pytest.mark.skipif(led_ros.host_features_without_gathers() is None,
                    reason="led_ros tunes gathers on x86-64 with AVX2 and LLVM 17+")
def test_kernels_compile_without_vector_gathers_unless_the_user_says():
    """led_ros compiles with LLVM's prefer-no-gather (``led_ros._compile_without_gathers``); a
    NUMBA_CPU_FEATURES of the user's wins, and with the host's plain features the same loop has
    gathers (so this test can fail).

    Whether LLVM emits a gather at all is its cost model's choice for the target CPU: it does for
    Intel's Skylake and later (their fast-gather tuning), not for AMD's Zen 3, whatever the
    features.  So both halves compile for a named Skylake (``NUMBA_CPU_NAME``) with the host's
    features, and hold on an Intel or an AMD host alike.
    """
    import llvmlite.binding as llvm

    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_FEATURES", "NUMBA_ENABLE_AVX")}
    env["NUMBA_CPU_NAME"] = "skylake"
    host = llvm.get_host_cpu_features().flatten()
    assert lane_loop(env) == (f"{host},+prefer-no-gather", False)
    assert lane_loop({**env, "NUMBA_CPU_FEATURES": host}) == (host, True)


def test_the_key_covers_every_module_with_compiled_code():
    import led_ros

    package = Path(led_ros.__file__).parent
    compiled = {p for p in package.rglob("*.py") if "numba.njit" in p.read_text()}
    keyed = set(led_ros.compiled_sources())
    assert len(compiled) >= 8 and compiled <= keyed, compiled - keyed


def test_the_main_job_installs_the_runtime_only():
    """scripts/train.sh installs led_ros[ros] (no Ray, no test tools: a venv of about half the size),
    the test command adds [test]; both say so in one line before pip runs."""
    import importlib.metadata

    root = Path(__file__).resolve().parents[1]
    requirements = importlib.metadata.metadata("led_ros").get_all("Requires-Dist")
    runtime = [r for r in requirements if "extra ==" not in r or 'extra == "ros"' in r]
    names = {re.match(r"[A-Za-z0-9_.-]+", r).group(0).lower() for r in runtime}
    assert not names & {"ray", "pytest", "pytest-timeout", "rosbags", "mutmut", "ruff", "mypy", "gymnasium"}, names
    assert {"ros-jazzy-rclpy", "numpy", "pymunk", "mcap"} <= names
    env_sh = (root / "scripts" / "env.sh").read_text()
    assert 'EXTRAS="${LED_ROS_EXTRAS:-ros}"' in env_sh and 'echo "led_ros: installing led_ros[$EXTRAS]' in env_sh
    assert "LED_ROS_EXTRAS" not in (root / "scripts" / "train.sh").read_text()
    # test.sh asks for ros,test, plus whatever extras the caller's LED_ROS_EXTRAS names (dev).
    script = (root / "scripts" / "test.sh").read_text().splitlines()
    line = next(text for text in script if text.startswith("LED_ROS_EXTRAS="))
    for given, wanted in (("", "ros,test"), ("dev", "ros,test,dev")):
        out = subprocess.run(["bash", "-c", f'LED_ROS_EXTRAS={given}; {line}; echo "$LED_ROS_EXTRAS"'],
                             capture_output=True, text=True, check=True).stdout.strip()
        assert out == wanted, (given, out)


def test_every_runtime_dependency_has_a_rosdep_key_or_a_pip_line():
    """The ROS-native path installs every install_requires: by its rosdep key in package.xml, or by
    the ROS-native path's pip line in docs/ros.md (pymunk and threadpoolctl have no key in rosdistro's
    rosdep/python.yaml)."""
    import importlib.metadata
    import xml.etree.ElementTree as ET

    root = Path(__file__).resolve().parents[1]
    keys = {e.text for e in ET.parse(root / "package.xml").getroot().iter("exec_depend")}
    rosdep = {"numpy": "python3-numpy", "numba": "python3-numba", "pyyaml": "python3-yaml", "scipy": "python3-scipy",
              "matplotlib": "python3-matplotlib", "mcap-ros2-support": "mcap-ros2-support",
              "mcap": "mcap-ros2-support"}  # mcap comes with mcap-ros2-support
    readme = (root / "docs" / "ros.md").read_text()
    pip_line = {name for line in re.findall(r"^pip install (.+)$", readme, re.M) for name in line.split()}
    required = [r for r in importlib.metadata.metadata("led_ros").get_all("Requires-Dist") if "extra ==" not in r]
    for requirement in required:
        name = re.match(r"[A-Za-z0-9_.-]+", requirement).group(0).lower()
        assert rosdep.get(name) in keys or name in pip_line, name
    assert "rosdep install --from-paths src --ignore-src -y" in readme


def test_warm_kernels_runs_every_task_and_refuses_bad_jobs():
    """scripts/warm_kernels.py, which scripts/test.sh runs first: a line per part of each task (warm by now: a
    few seconds), and --jobs 0 is one line and exit 2."""
    from led_ros.tasks import TASK_NAMES

    script = Path(__file__).resolve().parents[1] / "scripts" / "warm_kernels.py"
    done = subprocess.run([sys.executable, str(script), "--jobs", "2"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    parts = [tuple(line.split()[1:3]) for line in done.stderr.splitlines() if line.endswith(" s")][:-1]
    assert sorted(parts) == sorted((task, part) for task in TASK_NAMES for part in ("evaluate", "learn", "record"))
    bad = subprocess.run([sys.executable, str(script), "--jobs", "0"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr == "warm_kernels: error: --jobs must be >= 1, got 0\n", bad.stderr


def test_a_warm_kernels_child_writes_each_line_in_one_write(tmp_path, monkeypatch):
    """The children share one stderr, which writes through: a line in two writes (print's text, then
    its "\\n") can be joined to another child's line, which is how CI once lost two parts' lines."""
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "scripts" / "warm_kernels.py"
    spec = importlib.util.spec_from_file_location("warm_kernels", script)
    warm_kernels = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(warm_kernels)
    from led_ros.tasks import TASK_NAMES

    for task in TASK_NAMES:  # every part claimed already, but one
        for part in warm_kernels.PARTS:
            if (task, part) != ("avoidance", "record"):
                (tmp_path / f"{task}:{part}").touch()
    writes: list[str] = []

    class Recording:
        def write(self, text: str) -> int:
            writes.append(text)
            return len(text)

        def flush(self) -> None:
            pass

    monkeypatch.setattr(sys, "stderr", Recording())
    assert warm_kernels.main(["--claim", str(tmp_path)]) == 0
    assert len(writes) == 1 and re.fullmatch(r"warm_kernels: avoidance record in [0-9.]+ s\n", writes[0]), writes


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_warm_kernels_stops_at_once_on_a_signal(tmp_path, signum):
    """A signal while the kernels compile (a cold cache of its own, whose first kernel takes a minute
    on a loaded machine) stops it within seconds, exit 130."""
    script = Path(__file__).resolve().parents[1] / "scripts" / "warm_kernels.py"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cold"))
    proc = subprocess.Popen([sys.executable, str(script), "--jobs", "2"], env=env, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + deadline(60)
        while not ((tmp_path / "cold").exists() and len(descendants(proc.pid)) >= 2) and time.monotonic() < end:
            time.sleep(0.05)  # until the workers compile
        assert proc.poll() is None
        proc.send_signal(signum)
        sent = time.monotonic()
        assert proc.wait(timeout=deadline(10)) == 130
        assert time.monotonic() - sent < deadline(5)
        assert proc.stderr.read().strip().splitlines()[-1] == "warm_kernels: interrupted"
    finally:
        proc.kill()
        proc.wait()
