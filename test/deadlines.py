"""One scale for every deadline a test waits on.

A deadline bounds a wait for something that does happen (a message, an exit); on a loaded machine
it happens later, not differently, so every deadline is ``deadline(seconds)``: the base value times
``SCALE``.  ``SCALE`` is the larger of two factors:

* 3 under CI (the ``CI`` variable, which .ci/run sets) and when the suite runs on several
  pytest-xdist workers (scripts/test.sh), whose tests share the cores; else 1;
* 1 + L / N for a load average L on N cores: a test whose processes fill the cores gets N / (N + L)
  of them beside that load, so it runs that many times slower.  ``colcon test`` runs the suite on
  one worker without ``CI``: at a load of 5 on 2 cores this gives 3.5.  L is the one-minute load
  average when this module is imported, at the start of the session, before the suite's own
  processes add to it (Windows has none: 0).

``LED_ROS_TEST_DEADLINE_SCALE`` overrides it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

__all__ = ["SCALE", "deadline", "machine_scale"]


def load_per_core() -> float:
    """The one-minute load average over the number of cores; 0 where there is none."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # Windows has no load average
        return 0.0
    return load / (os.cpu_count() or 1)


def machine_scale(environ: Mapping[str, str], load: float) -> float:
    """The deadline scale for these environment variables at this load per core (module docstring)."""
    if environ.get("LED_ROS_TEST_DEADLINE_SCALE"):
        return float(environ["LED_ROS_TEST_DEADLINE_SCALE"])
    shared = bool(environ.get("CI")) or int(environ.get("PYTEST_XDIST_WORKER_COUNT") or 1) > 1
    return max(3.0 if shared else 1.0, 1.0 + load)


SCALE = machine_scale(os.environ, load_per_core())


def deadline(seconds: float) -> float:
    """``seconds`` scaled for this machine (see the module docstring)."""
    return seconds * SCALE
