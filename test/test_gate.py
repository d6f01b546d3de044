"""The gate scripts/test.sh runs before pytest: ruff, then mypy with setup.cfg's [mypy] sections.

mypy runs here on a small package laid out as led_ros is (led_ros/core/ and beside it), with the
project's own setup.cfg, so the test holds the configuration to what it promises: strict in
led_ros/core, the bodies of unannotated functions checked elsewhere, and a type error anywhere a
failure.  A few seconds, not the full run's minute.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UNANNOTATED = "def double(x):\n    return 2 * x\n"
TYPE_ERROR = "def count() -> int:\n    return 'three'\n"
UNTYPED_BODY_ERROR = "def count():\n    n: int = 'three'\n    return n\n"

pytest.importorskip("mypy")


def mypy(tmp_path: Path, files: dict[str, str]) -> subprocess.CompletedProcess:
    """mypy on led_ros/<path> files written under tmp_path, configured by the project's setup.cfg."""
    shutil.copy(ROOT / "setup.cfg", tmp_path / "setup.cfg")
    for name in ("led_ros/__init__.py", "led_ros/core/__init__.py"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("")
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / ".mypy_cache"), "led_ros"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("where", ["core/injected.py", "injected.py"])
def test_a_type_error_fails_mypy_in_the_core_and_beside_it(tmp_path, where):
    result = mypy(tmp_path, {f"led_ros/{where}": TYPE_ERROR})
    assert result.returncode == 1 and "[return-value]" in result.stdout, result.stdout + result.stderr


def test_the_core_is_strict_and_the_rest_checks_untyped_bodies(tmp_path):
    result = mypy(tmp_path, {"led_ros/core/injected.py": UNANNOTATED, "led_ros/injected.py": UNANNOTATED})
    assert result.returncode == 1, result.stdout + result.stderr
    errors = [line for line in result.stdout.splitlines() if ": error:" in line]
    assert len(errors) == 1 and errors[0].startswith("led_ros/core/injected.py") and "[no-untyped-def]" in errors[0]
    result = mypy(tmp_path, {"led_ros/core/injected.py": "", "led_ros/injected.py": UNTYPED_BODY_ERROR})
    assert result.returncode == 1 and "led_ros/injected.py:2" in result.stdout, result.stdout + result.stderr


def test_test_sh_runs_ruff_and_mypy_before_pytest_and_gives_pytest_the_arguments():
    lines = [line.strip() for line in (ROOT / "scripts" / "test.sh").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    ruff, check, pytest_line = lines.index("ruff check --quiet"), lines.index("mypy"), len(lines) - 1
    assert ruff < check < pytest_line and lines[pytest_line].startswith("exec python -m pytest ")
    assert lines[pytest_line].endswith('"$@"') and sum('"$@"' in line for line in lines) == 1
    assert "set -euo pipefail" in (ROOT / "scripts" / "env.sh").read_text()  # a failing gate stops the script
