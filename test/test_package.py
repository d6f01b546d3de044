"""Package-level behaviour: the numba cache key."""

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
    package = Path(__file__).resolve().parents[1] / "led_ros"
    compiled = {p.relative_to(package).parts[0] for p in package.rglob("*.py") if "numba.njit" in p.read_text()}
    assert compiled <= {"worlds", "engines"}, compiled
