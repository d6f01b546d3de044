#!/usr/bin/env bash
# The test suite (extra arguments go to pytest), run from the project's root.
# It runs on one pytest-xdist worker per core, at most 4 (`-n 0` runs it in this process); the tests
# that start a local Ray instance share one worker (--dist loadgroup, the "ray" group).
# LED_ROS_EXTRAS adds extras to the two the suite needs (dev: pytest-randomly and mutmut).
# Before pytest, the gate: ruff (ruff.toml) over the tree and mypy (setup.cfg [mypy]) over led_ros/;
# either failing fails the script (set -e, from env.sh).  The extra arguments go to pytest alone.
LED_ROS_EXTRAS="ros,test${LED_ROS_EXTRAS:+,$LED_ROS_EXTRAS}"
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
ruff check --quiet
mypy
# The numba kernels first, each compiled once with the cores on different tasks (a few minutes on a
# cold cache, a few seconds on a warm one), instead of by every worker that meets them.
python scripts/warm_kernels.py
exec python -m pytest -n auto --maxprocesses 4 --dist loadgroup "$@"
