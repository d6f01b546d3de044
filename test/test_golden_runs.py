"""Short fixed-seed trainings of both paper tasks, bit for bit against values recorded earlier.

A refactoring that moves code (issue 12: a task is one folder) or a faster kernel (issue 13) must
not change one bit of a result.  Each (task, condition) runs a tiny configuration in process, and
its ``progress.csv`` and best controller (parameters and selection fitness) are compared, by
SHA-256, with ``data/golden_runs.json``.  The file was written by ``python test/test_golden_runs.py
--record`` at commit 1841970, before the move; rewrite it only for a change that is meant to change
results, and say so in that commit.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import tiny
from led_ros.config import RunConfig, from_dict
from led_ros.core.training import train

GOLDEN = Path(__file__).resolve().parent / "data" / "golden_runs.json"
RUNS = [(task, condition) for task in ("exploration", "positioning")
        for condition in ("e", "d-offline", "d-online", "ed", "d-then-e")]
SEED = 5


def fingerprint(task: str, condition: str, out: Path) -> dict[str, str]:
    """SHA-256 of the run's progress.csv and of its best controller's parameters and selection fitness."""
    config = from_dict(RunConfig, tiny(task=task, condition=condition, seed=SEED, iterations=4))
    train(config, out, log=lambda line: None)
    best = np.load(out / "best.npz", allow_pickle=False)
    return {"progress.csv": hashlib.sha256((out / "progress.csv").read_bytes()).hexdigest(),
            "best.params": hashlib.sha256(np.ascontiguousarray(best["params"], dtype="<f8").tobytes()).hexdigest(),
            "best.selection_fitness": repr(float(best["selection_fitness"]))}


@pytest.mark.parametrize("task,condition", RUNS)
def test_results_are_bit_identical_to_the_recorded_ones(task, condition, tmp_path):
    recorded = json.loads(GOLDEN.read_text())[f"{task}/{condition}"]
    assert fingerprint(task, condition, tmp_path / "run") == recorded


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        values = {f"{t}/{c}": fingerprint(t, c, Path(tmp) / f"{t}-{c}") for t, c in RUNS}
    GOLDEN.write_text(json.dumps(values, indent=1) + "\n")
    print(f"wrote {GOLDEN}")
