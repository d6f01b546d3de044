"""Short fixed-seed trainings of both paper tasks, against values recorded earlier.

A refactoring that moves code (issue 12: a task is one folder) or a faster kernel (issue 13) must
not change one bit of a result.  Each (task, condition) runs a tiny configuration in process, and
its ``progress.csv`` and best controller (parameters and selection fitness) are compared with
``data/golden_runs.json``.

Bit for bit holds on the platform that recorded the values, named in the file (``platform``: the
numpy version and the BLAS builds and kernels that threadpoolctl reports).  Elsewhere the linear
algebra of xNES (OpenBLAS picks its kernels by CPU) may differ in the last bits: the values were
first recorded on an AVX-512 machine, and an AVX2 one gave the same progress of exploration but
best parameters that differed in their last bits.  On that AVX2 machine, OpenBLAS's Sandybridge
kernels against its Haswell ones moved parameters by at most 8.5e-14 relative and progress values by
4.0e-15 (numba's generic CPU target against the native one moved nothing).  So on another platform
every number must agree within ``FOREIGN_RTOL``, four orders of magnitude above that, and
everything else (text, counts, NaNs) exactly.

``python test/test_golden_runs.py --record`` writes the file; rewrite it only for a change that is
meant to change results, or to move the exact check to a new platform (same values within
``FOREIGN_RTOL`` first), and say so in that commit.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from conftest import tiny
from led_ros.config import RunConfig, from_dict
from led_ros.core.training import train

GOLDEN = Path(__file__).resolve().parent / "data" / "golden_runs.json"
RUNS = [(task, condition) for task in ("exploration", "positioning")
        for condition in ("e", "d-offline", "d-online", "ed", "d-then-e")]
SEED = 5
FOREIGN_RTOL = 1e-9  # relative agreement on another platform (see the module docstring)


def platform() -> str:
    """numpy's version and its BLAS: the things that decide the last bits of xNES's linear algebra."""
    np.ones((2, 2)) @ np.ones((2, 2))  # loads the BLAS, so that threadpoolctl sees it
    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    # numpy's own BLAS where its wheel bundles one (scipy's, loaded or not by then, plays no part).
    blas = [i for i in blas if "numpy" in i["filepath"]] or blas
    names = sorted(f"{i['internal_api']} {i['version']} {i.get('architecture', '?')}" for i in blas)
    return f"numpy {np.__version__}; {', '.join(names) or 'no BLAS found'}"


def outcome(task: str, condition: str, out: Path) -> dict:
    """The run's progress.csv text and its best controller's parameters and selection fitness."""
    config = from_dict(RunConfig, tiny(task=task, condition=condition, seed=SEED, iterations=4))
    train(config, out, log=lambda line: None)
    best = np.load(out / "best.npz", allow_pickle=False)
    return {"progress.csv": (out / "progress.csv").read_text(),
            "best.params": [float(v) for v in best["params"]],  # JSON floats round-trip exactly
            "best.selection_fitness": float(best["selection_fitness"])}


def _cells(progress: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(progress)))


def assert_close(got: dict, recorded: dict) -> None:
    """Every number of ``got`` within FOREIGN_RTOL of ``recorded`` (NaN where it is NaN); the rest equal."""
    got_rows, recorded_rows = _cells(got["progress.csv"]), _cells(recorded["progress.csv"])
    assert [len(r) for r in got_rows] == [len(r) for r in recorded_rows]
    assert got_rows[0] == recorded_rows[0]  # the header
    for got_row, recorded_row in zip(got_rows[1:], recorded_rows[1:]):
        for a, b in zip(got_row, recorded_row):
            assert np.isclose(float(a), float(b), rtol=FOREIGN_RTOL, atol=0.0, equal_nan=True), (a, b, got_row)
    np.testing.assert_allclose(got["best.params"], recorded["best.params"], rtol=FOREIGN_RTOL, atol=0.0)
    assert got["best.selection_fitness"] == pytest.approx(recorded["best.selection_fitness"], rel=FOREIGN_RTOL)


@pytest.mark.parametrize("task,condition", RUNS)
def test_results_match_the_recorded_ones(task, condition, tmp_path):
    golden = json.loads(GOLDEN.read_text())
    recorded = golden["runs"][f"{task}/{condition}"]
    got = outcome(task, condition, tmp_path / "run")
    if platform() == golden["platform"]:
        assert got == recorded  # bit for bit
    else:
        assert_close(got, recorded)


def test_the_foreign_platform_check_can_fail():
    """A change in the 8th significant digit of one parameter, or of one progress cell, is caught."""
    recorded = json.loads(GOLDEN.read_text())["runs"]["exploration/e"]
    assert_close(recorded, recorded)
    params = recorded["best.params"]
    with pytest.raises(AssertionError):
        assert_close(dict(recorded, **{"best.params": [params[0] * (1 + 1e-8), *params[1:]]}), recorded)
    rows = _cells(recorded["progress.csv"])
    rows[-1][1] = repr(float(rows[-1][1]) * (1 + 1e-8))
    with pytest.raises(AssertionError):
        assert_close(dict(recorded, **{"progress.csv": "\n".join(",".join(r) for r in rows) + "\n"}), recorded)


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        runs = {f"{t}/{c}": outcome(t, c, Path(tmp) / f"{t}-{c}") for t, c in RUNS}
    GOLDEN.write_text(json.dumps({"platform": platform(), "runs": runs}, indent=1) + "\n")
    print(f"wrote {GOLDEN} ({platform()})")
