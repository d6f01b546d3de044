"""Package-level behaviour: the numba cache key, and what the scripts install."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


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


def test_the_key_covers_every_module_with_compiled_code():
    import led_ros

    package = Path(led_ros.__file__).parent
    compiled = {p for p in package.rglob("*.py") if "numba.njit" in p.read_text()}
    assert len(compiled) >= 8 and compiled <= set(led_ros.compiled_sources()), compiled - set(led_ros.compiled_sources())


def test_the_main_job_installs_the_runtime_only():
    """scripts/train.sh installs led_ros[ros] (no Ray, no test tools: a venv of about half the size),
    the test command adds [test]; both say so in one line before pip runs."""
    import importlib.metadata
    import re

    root = Path(__file__).resolve().parents[1]
    requirements = importlib.metadata.metadata("led_ros").get_all("Requires-Dist")
    runtime = [r for r in requirements if "extra ==" not in r or 'extra == "ros"' in r]
    names = {re.match(r"[A-Za-z0-9_.-]+", r).group(0).lower() for r in runtime}
    assert not names & {"ray", "pytest", "pytest-timeout", "rosbags", "mutmut"}, names
    assert {"ros-jazzy-rclpy", "numpy", "pymunk", "mcap"} <= names
    env_sh = (root / "scripts" / "env.sh").read_text()
    assert 'EXTRAS="${LED_ROS_EXTRAS:-ros}"' in env_sh and 'echo "led_ros: installing led_ros[$EXTRAS]' in env_sh
    assert "LED_ROS_EXTRAS" not in (root / "scripts" / "train.sh").read_text()
    # test.sh asks for ros,test, plus whatever extras the caller's LED_ROS_EXTRAS names (dev).
    line = next(l for l in (root / "scripts" / "test.sh").read_text().splitlines() if l.startswith("LED_ROS_EXTRAS="))
    for given, wanted in (("", "ros,test"), ("dev", "ros,test,dev")):
        out = subprocess.run(["bash", "-c", f'LED_ROS_EXTRAS={given}; {line}; echo "$LED_ROS_EXTRAS"'],
                             capture_output=True, text=True, check=True).stdout.strip()
        assert out == wanted, (given, out)


def test_every_runtime_dependency_has_a_rosdep_key_or_a_pip_line():
    """The ROS-native path installs every install_requires: by its rosdep key in package.xml, or by
    the README's pip line (pymunk and threadpoolctl have no key in rosdistro's rosdep/python.yaml)."""
    import importlib.metadata
    import re
    import xml.etree.ElementTree as ET

    root = Path(__file__).resolve().parents[1]
    keys = {e.text for e in ET.parse(root / "package.xml").getroot().iter("exec_depend")}
    rosdep = {"numpy": "python3-numpy", "numba": "python3-numba", "pyyaml": "python3-yaml", "scipy": "python3-scipy",
              "matplotlib": "python3-matplotlib", "mcap-ros2-support": "mcap-ros2-support",
              "mcap": "mcap-ros2-support"}  # mcap comes with mcap-ros2-support
    readme = (root / "README.md").read_text()
    pip_line = {name for line in re.findall(r"^pip install (.+)$", readme, re.M) for name in line.split()}
    required = [r for r in importlib.metadata.metadata("led_ros").get_all("Requires-Dist") if "extra ==" not in r]
    for requirement in required:
        name = re.match(r"[A-Za-z0-9_.-]+", requirement).group(0).lower()
        assert rosdep.get(name) in keys or name in pip_line, name
    assert "rosdep install --from-paths src --ignore-src -y" in readme
