"""ROS_DOMAIN_IDs for the test graphs that no other graph on this machine holds at the same time.

Each id is held by an exclusive ``flock`` on ``<tmp>/led_ros-test-domains/<id>.lock`` for the life
of the test process, so two suites running at once never share a domain, and a graph never hears
another one's ``/clock``.  Ids come from 1-101, the range that is safe on Linux (higher ids reach
the ephemeral ports), less 42, which the project's scripts use.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO

SAFE_IDS = [d for d in range(1, 102) if d != 42]
_HELD: dict[str, tuple[int, IO[str]]] = {}


def domain_id(label: str) -> int:
    """A domain id held by this process alone; the same one for the same label."""
    if label in _HELD:
        return _HELD[label][0]
    locks = Path(tempfile.gettempdir()) / "led_ros-test-domains"
    locks.mkdir(exist_ok=True)
    start = os.getpid() % len(SAFE_IDS)
    for k in range(len(SAFE_IDS)):
        domain = SAFE_IDS[(start + k) % len(SAFE_IDS)]
        if any(held == domain for held, _ in _HELD.values()):
            continue
        handle = open(locks / f"{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _HELD[label] = (domain, handle)
        return domain
    raise RuntimeError("every ROS domain id of the test range is held by another process")
