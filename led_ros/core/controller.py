"""Controller files: a trained network as a pickle-free .npz with the configuration that made it.

Controller files travel between people, so loading one never runs code: ``np.load`` with
``allow_pickle=False``, and every array is checked before use.  Keys:

* ``params`` (n,) float64, the flat network parameters (layout in ``led_ros.core.network``);
* ``shape`` (3,) int64, inputs, hidden and outputs;
* ``task``, ``condition`` () unicode; ``seed`` () int64;
* ``selection_fitness`` () float64, its mean fitness on the held-out selection trials;
* ``config`` () unicode, the run's resolved configuration as YAML.
"""

from __future__ import annotations

import contextlib
import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import yaml

from led_ros import strict_yaml
from led_ros.core.network import NetworkShape
from led_ros.errors import UsageError, shown

__all__ = ["Controller", "atomic_savez", "atomic_write_text", "load_controller", "save_controller", "temporary_path"]


@dataclass(frozen=True)
class Controller:
    params: np.ndarray
    shape: NetworkShape
    task: str
    condition: str
    seed: int
    selection_fitness: float
    config: dict[str, Any]


def temporary_path(path: Path) -> Path:
    """Where a file is written before it is renamed into place (``atomic_savez``, the run files)."""
    return path.with_name(f".{path.name}.tmp")


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` so that ``path`` holds either the old file or the whole new one, as
    ``atomic_savez`` does: a kill -9 at any moment never leaves a file cut short."""
    _atomic_write(Path(path), lambda handle: handle.write(text.encode()))


def atomic_savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an .npz so that ``path`` holds either the old file or the whole new one, never part.

    The data goes to a temporary file in the same directory, is flushed to disk, and then replaces
    ``path`` in one rename; a kill -9 at any moment leaves a readable file.
    """
    # allow_pickle=False, as every loader of these files (np.load(..., allow_pickle=False)).
    _atomic_write(Path(path), lambda handle: np.savez(handle, allow_pickle=False, **arrays))


def _atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> None:
    """``write`` into the temporary, flush it to disk, rename it over ``path``; on any error (a full
    disk, a signal) the temporary is removed and ``path`` is left as it was."""
    tmp = temporary_path(path)
    try:
        with open(tmp, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename is None:  # a failed write names no file: this one
            exc.filename = str(path)
        raise


def save_controller(path: Path, controller: Controller) -> None:
    atomic_savez(path, {
        "params": np.asarray(controller.params, dtype=np.float64),
        "shape": np.array([controller.shape.n_inputs, controller.shape.n_hidden, controller.shape.n_outputs],
                          dtype=np.int64),
        "task": np.array(controller.task),
        "condition": np.array(controller.condition),
        "seed": np.array(controller.seed, dtype=np.int64),
        "selection_fitness": np.array(controller.selection_fitness, dtype=np.float64),
        "config": np.array(yaml.safe_dump(controller.config, sort_keys=False)),
    })


def load_controller(path: Path) -> Controller:
    """Read a controller file; any problem is a UsageError naming the file and what is wrong."""
    path = Path(path)
    if path.is_dir():
        hint = f"; its controller is {path / 'best.npz'}" if (path / "best.npz").is_file() else ""
        raise UsageError(f"controller {path} is a directory, not a controller file{hint}")
    if not path.is_file():
        raise UsageError(f"controller file {path} does not exist")
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise UsageError(f"controller file {path} is a single array, not an .npz from led-ros train")
        with loaded as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        # numpy's own message would advise loading the file "unsafely" with pickle: never.
        raise UsageError(f"controller file {path} is not an .npz file (led-ros train writes best.npz)") from None
    required = ("params", "shape", "task", "condition", "seed", "selection_fitness", "config")
    missing = [k for k in required if k not in arrays]
    if missing:
        raise UsageError(f"controller file {path} lacks {', '.join(missing)}; is it from led-ros train?")
    shape_values = arrays["shape"]
    if shape_values.shape != (3,) or shape_values.dtype.kind not in "iu" or np.any(shape_values < 1):
        raise UsageError(f"controller file {path} has an invalid network shape {shown(shape_values)}")
    shape = NetworkShape(*(int(v) for v in shape_values))
    params = arrays["params"]
    if params.dtype.kind != "f" or params.shape != (shape.n_params,):
        raise UsageError(f"controller file {path}: params have shape {params.shape}, "
                         f"a {shape} network needs ({shape.n_params},)")
    if not np.all(np.isfinite(params)):
        raise UsageError(f"controller file {path}: params contain NaN or infinite values")
    for key, kind in (("seed", "iu"), ("selection_fitness", "fiu")):
        if arrays[key].shape != () or arrays[key].dtype.kind not in kind:
            raise UsageError(f"controller file {path}: {key} must be a single number, got {shown(arrays[key])}")
    try:
        config = strict_yaml.load(str(arrays["config"]))
    except yaml.YAMLError as exc:
        raise UsageError(f"controller file {path}: its config is not valid YAML: {strict_yaml.problem(exc)}") from None
    return Controller(params.astype(np.float64), shape, str(arrays["task"]), str(arrays["condition"]),
                      int(arrays["seed"]), float(arrays["selection_fitness"]),
                      config if isinstance(config, dict) else {})
