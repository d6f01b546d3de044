"""One scale for every deadline a test waits on.

A deadline bounds a wait for something that does happen (a message, an exit); on a loaded machine
it happens later, not differently, so every deadline is ``deadline(seconds)``: the base value times
``SCALE``.  ``SCALE`` is 3 under CI (the ``CI`` variable, which .ci/run sets) and when the suite
runs on several pytest-xdist workers (scripts/test.sh), whose tests share the cores; else 1.
``LED_ROS_TEST_DEADLINE_SCALE`` overrides it.
"""

from __future__ import annotations

import os

__all__ = ["SCALE", "deadline"]

_SHARED = bool(os.environ.get("CI")) or int(os.environ.get("PYTEST_XDIST_WORKER_COUNT") or 1) > 1
SCALE = float(os.environ.get("LED_ROS_TEST_DEADLINE_SCALE") or (3.0 if _SHARED else 1.0))


def deadline(seconds: float) -> float:
    """``seconds`` scaled for this machine (see the module docstring)."""
    return seconds * SCALE
