"""Controller files (led_ros.core.controller), in this process: what a good file round-trips to, and
the one-line refusal of each kind of bad file, naming the file and what is wrong.

The command-line view of the same refusals (exit 2, one line) is test_bad_input.py's; these run in
the test process, where mutation runs (setup.cfg [mutmut]) can see them.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from led_ros.core.controller import Controller, load_controller, save_controller
from led_ros.core.network import NetworkShape
from led_ros.errors import UsageError

KHEPERA = NetworkShape(6, 6, 2)


def controller(shape: NetworkShape = KHEPERA) -> Controller:
    params = np.random.default_rng(2).standard_normal(shape.n_params)
    return Controller(params, shape, "exploration", "ed", 3, 51.5, {"iterations": 7})


def arrays_of(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def test_a_saved_controller_loads_as_it_was(tmp_path):
    for shape in (NetworkShape(6, 6, 2), NetworkShape(1, 1, 1)):  # the smallest network is valid
        saved = controller(shape)
        save_controller(tmp_path / "best.npz", saved)
        loaded = load_controller(tmp_path / "best.npz")
        np.testing.assert_array_equal(loaded.params, saved.params)
        assert (loaded.shape, loaded.task, loaded.condition, loaded.seed, loaded.selection_fitness, loaded.config) \
            == (shape, "exploration", "ed", 3, 51.5, {"iterations": 7})


def test_a_directory_is_refused_with_its_controller_named(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    with pytest.raises(UsageError, match=re.escape(f"controller {run} is a directory, not a controller file")
                       + "$"):
        load_controller(run)
    save_controller(run / "best.npz", controller())
    with pytest.raises(UsageError, match=re.escape(f"is a directory, not a controller file; its controller is "
                                                   f"{run / 'best.npz'}") + "$"):
        load_controller(run)


def rewrite(path: Path, **changes) -> Path:
    """The controller file ``path`` with arrays replaced (a value None drops the array)."""
    arrays = {**arrays_of(path), **changes}
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


@pytest.mark.parametrize("changes, message", [
    ({"seed": None, "config": None}, "lacks seed, config; is it from led-ros train?"),
    ({"shape": np.array([6, 0, 2])}, "has an invalid network shape"),
    ({"shape": np.array([6.0, 6.0, 2.0])}, "has an invalid network shape"),
    ({"shape": np.array([6, 6])}, "has an invalid network shape"),
    ({"params": np.zeros(55)}, r"params have shape \(55,\), a 6-6-2 network needs \(56,\)"),
    ({"params": np.zeros(56, dtype=np.int64)}, r"params have shape \(56,\), a 6-6-2 network needs \(56,\)"),
    ({"params": np.full(56, np.nan)}, "params contain NaN or infinite values"),
    ({"seed": np.array([1, 2])}, "seed must be a single number"),
    ({"selection_fitness": np.array("high")}, "selection_fitness must be a single number"),
    ({"config": np.array("{unclosed")}, "its config is not valid YAML"),
])
def test_a_bad_controller_file_is_refused_in_one_line(tmp_path, changes, message):
    path = tmp_path / "best.npz"
    save_controller(path, controller())
    rewrite(path, **changes)
    with pytest.raises(UsageError, match=re.escape(f"controller file {path}") + ".*" + message) as refused:
        load_controller(path)
    assert "\n" not in str(refused.value)


def test_files_that_are_not_controllers_are_refused(tmp_path):
    missing = tmp_path / "none.npz"
    with pytest.raises(UsageError, match=re.escape(f"controller file {missing} does not exist")):
        load_controller(missing)
    text = tmp_path / "notes.npz"
    text.write_text("my notes")
    with pytest.raises(UsageError, match=r"is not an \.npz file \(led-ros train writes best\.npz\)"):
        load_controller(text)
    single = tmp_path / "single.npy"
    np.save(single, np.zeros(3))
    with pytest.raises(UsageError, match="is a single array, not an .npz from led-ros train"):
        load_controller(single)
