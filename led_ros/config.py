"""Run configuration: frozen dataclasses, loaded from YAML with a safe loader and checked strictly.

A run is fully described by a ``RunConfig``; ``resolved`` writes it back out with every default
filled in, so a run directory says exactly what produced it.  Unknown keys, wrong types and values
outside their range are ``UsageError``s naming the key and, where there is a fixed set, the choices.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union, cast

import yaml

from led_ros import strict_yaml
from led_ros.core.optimizer import OPTIMIZER_NAMES
from led_ros.core.registry import CONDITION_NAMES, PAPER_CONDITIONS, condition_spec
from led_ros.errors import UsageError, cut, shown, shown_key
from led_ros.tasks import DEFAULT_TASK, TASK_NAMES, get_task

__all__ = [
    "CONDITIONS",
    "PAPER_CONDITIONS",
    "MAX_SEED",
    "MAX_YAML_BYTES",
    "TASKS",
    "world_config_class",
    "CMAConfig",
    "DThenEConfig",
    "DemonstrationConfig",
    "EDConfig",
    "RunConfig",
    "SelectionConfig",
    "XNESConfig",
    "check_seed",
    "from_dict",
    "is_path",
    "load_run_config",
    "load_yaml",
    "resolve_config",
    "shipped_config",
]

TASKS = TASK_NAMES  # the registry's (led_ros.tasks.REGISTRY)


def world_config_class(task: str) -> Any:
    """The world configuration class of ``task``: the ``world`` section of a config is read with it."""
    return get_task(task).world

# The registry's (led_ros.core.registry): the paper's conditions, and d-then-e, the sequential
# baseline its introduction argues against.
CONDITIONS = CONDITION_NAMES
ETA_COV_VARIANTS = ("paper", "authors-code")
UTILITIES = ("paper", "baseline")
# Seeds key numpy SeedSequences and are stored in int64 trial arrays.
MAX_COUNT = 2**31 - 1  # iterations, trials and the like: what a ROS int parameter range and the learner take
MAX_SEED = 2**63 - 1
# What a recorded observation is paired with (DemonstrationConfig.pairing).
PAIRINGS = ("auto", "teaching_input", "cmd_vel")
ACCUMULATIONS = ("trial-mean", "sum", "mean", "sequential", "sequential-batch")


@dataclass(frozen=True)
class XNESConfig:
    """xNES as the paper's Algorithm 1 (docs/choices.md gives the open points)."""

    eta_cov: str | float = "authors-code"  # "paper" | "authors-code" | a number
    eta_ind: float = 1.0
    popsize: int = 0  # 0: the paper's 4 + floor(3 ln p)
    initial_candidates: int = 100  # the start point is the best of this many N(0, 1) vectors
    # Equation 4 as printed ("paper"), or minus 1/lambda ("baseline": Glasmachers et al. 2010, pybrain).
    utility: str = "paper"


@dataclass(frozen=True)
class CMAConfig:
    """CMA-ES from pycma (``optimizer: cma``), at pycma's documented defaults but for sigma0."""

    sigma0: float = 1.0  # pycma has no default: 1 samples N(x0, I) first, as xNES does
    popsize: int = 0  # 0: pycma's 4 + floor(3 ln p)


@dataclass(frozen=True)
class DemonstrationConfig:
    """Backprop on the demonstrator's teaching inputs (section 2.2)."""

    learning_rate: float = 0.2
    # D's budget is iterations x trials_per_evaluation x trial_steps: 500 x 25 x 1500 = 1.875e7 steps.
    # A recording (bag directory or .mcap file, `led-ros train --demonstrations`) whose (sensors,
    # teacher's action) pairs d-offline and E&D's special sample learn from instead of the built-in
    # demonstrator: one pass over all its pairs per iteration (msg_docs/recording.md).  Empty: the
    # built-in demonstrator.
    recording: str = ""
    # What a recorded observation is paired with: "teaching_input" (of its stamp: a teacher's answer,
    # whoever drove), "cmd_vel" (the next command: the driver taught), or "auto" (teaching_input if
    # the recording holds any, else cmd_vel).
    pairing: str = "auto"
    # Learn from a recording whose pairing yields fewer pairs than half its observations (header
    # stamps all 0, a teacher that answered few states), which is refused otherwise.  Never changes
    # what is learned, so it is no part of a run's results fingerprint.
    allow_few_pairs: bool = False


@dataclass(frozen=True)
class EDConfig:
    """The open choices of E&D (Algorithm 2)."""

    # Who drives while the batch backprop accumulates w: the demonstrator ("offline"), or the
    # current individual with the demonstrator's action at its pose as teaching input ("online").
    demonstration: str = "offline"
    # S_d is an extra sample beside lambda random ones ("extra", the authors' later code), or takes
    # the place of one of them ("replace").
    special: str = "extra"
    special_rank: str = "always-second"  # the paper; or "second-unless-first"
    # How S_d is made from ind (docs/choices.md quotes the sentences each reads):
    # "trial-mean" sums, over the trials, each trial's mean change computed at ind (one batch
    # update per trial, as Algorithm 2's loop reads); "sum" adds every pattern's change; "mean"
    # averages over all patterns; "sequential" trains a copy of ind pattern by pattern, as D
    # trains, and S_d is the copy; "sequential-batch" applies each trial's mean change to the copy
    # before the next trial.  The default is the study's choice (docs/choices.md).
    accumulation: str = "sequential"
    # Learning rate of that backprop pass.  The paper gives 0.2 for D; the scale of w in E&D is
    # exactly what it leaves open (see docs/choices.md for what this value does to the results).
    learning_rate: float = 0.2
    # Trials of the backprop pass; 0: the task's trials per evaluation (the paper's 25 and 9).
    # A sensitivity knob only: the text fixes the number.
    trials: int = 0


@dataclass(frozen=True)
class DThenEConfig:
    """d-then-e: D for the first part of the iterations, then xNES started from D's network."""

    split: float = 0.5  # fraction of the iterations spent in D (rounded, at least 1, at most all but 1)
    demonstration: str = "offline"  # D's mode in the first phase: "offline" or "online"


@dataclass(frozen=True)
class SelectionConfig:
    """How the saved best controller is chosen: re-evaluation on held-out trials."""

    candidates: int = 10  # the best of each iteration, ranked by training fitness, top this many
    trials: int = 100


@dataclass(frozen=True)
class RunConfig:
    task: str = DEFAULT_TASK
    condition: str = "ed"
    seed: int = 1
    iterations: int = 500
    hidden: int = 6
    threads: int = 1  # numba threads for evaluation; results do not depend on it
    # The search of e, ed and d-then-e: a name of led_ros.core.optimizer.REGISTRY, whose options are
    # the section of that name.  xNES starts, as Algorithm 1, from the best of xnes.initial_candidates
    # random vectors whatever the optimizer.
    optimizer: str = "xnes"
    # The task's world; None means its defaults (filled in by __post_init__).
    world: Any = None  # the task's world configuration, an instance of world_config_class(task)
    xnes: XNESConfig = field(default_factory=XNESConfig)
    cma: CMAConfig = field(default_factory=CMAConfig)
    demonstration: DemonstrationConfig = field(default_factory=DemonstrationConfig)
    ed: EDConfig = field(default_factory=EDConfig)
    d_then_e: DThenEConfig = field(default_factory=DThenEConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)

    def __post_init__(self) -> None:
        if self.world is None and self.task in TASKS:
            object.__setattr__(self, "world", world_config_class(self.task)())

    def validate(self) -> None:
        """Raise UsageError for the first value that cannot run."""
        _choice("task", self.task, TASKS)
        check_seed(self.seed, "seed")
        _check_finite(self.resolved())
        if not isinstance(self.world, world_config_class(self.task)):
            raise UsageError(f"the world section does not describe the {self.task} task")
        _choice("condition", self.condition, CONDITIONS)
        _choice("optimizer", self.optimizer, OPTIMIZER_NAMES)
        _choice("ed.demonstration", self.ed.demonstration, ("offline", "online"))
        _choice("demonstration.pairing", self.demonstration.pairing, PAIRINGS)
        _choice("ed.special", self.ed.special, ("extra", "replace"))
        _choice("ed.special_rank", self.ed.special_rank, ("always-second", "second-unless-first"))
        _choice("ed.accumulation", self.ed.accumulation, ACCUMULATIONS)
        _choice("xnes.utility", self.xnes.utility, UTILITIES)
        _choice("d_then_e.demonstration", self.d_then_e.demonstration, ("offline", "online"))
        if not 0.0 < self.d_then_e.split < 1.0:
            raise UsageError(f"d_then_e.split must be in (0, 1), got {shown(self.d_then_e.split)}")
        if self.ed.trials < 0:
            raise UsageError("ed.trials must be 0 (the task's trials per evaluation) or positive, "
                             f"got {shown(self.ed.trials)}")
        if isinstance(self.xnes.eta_cov, str):
            _choice("xnes.eta_cov", self.xnes.eta_cov, ETA_COV_VARIANTS + ("<a number>",))
        elif not self.xnes.eta_cov >= 0:
            raise UsageError(f"xnes.eta_cov must be >= 0, got {shown(self.xnes.eta_cov)}")
        positive = {
            "iterations": self.iterations, "hidden": self.hidden, "threads": self.threads,
            "xnes.initial_candidates": self.xnes.initial_candidates,
            "selection.candidates": self.selection.candidates, "selection.trials": self.selection.trials,
        }
        for name, value in positive.items():
            if value < 1:
                raise UsageError(f"{name} must be a positive integer, got {shown(value)}")
            if value > MAX_COUNT:
                raise UsageError(f"{name} must be a positive integer up to 2**31 - 1, got {shown(value)}")
        for section in ("xnes", "cma"):
            popsize = getattr(self, section).popsize
            if popsize < 0 or popsize == 1:
                raise UsageError(f"{section}.popsize must be 0 (automatic) or >= 2, got {shown(popsize)}")
        spec = condition_spec(self.condition)
        if self.iterations < spec.min_iterations:
            raise UsageError(f"condition {self.condition} needs iterations >= {spec.min_iterations}, "
                             f"got {shown(self.iterations)}")
        if self.demonstration.recording:
            # a recording is what the demonstrator did; E&D's S_d driven online has no use for it
            online_ed = "ed" in spec.reads and self.ed.demonstration != "offline"
            if not spec.learns_from_recording or online_ed:
                takers = " and ".join(n for n in CONDITION_NAMES if condition_spec(n).learns_from_recording)
                raise UsageError(f"demonstration.recording (--demonstrations) applies to {takers} (E&D with "
                                 f"ed.demonstration offline), not to condition {self.condition}"
                                 + (" with ed.demonstration online" if online_ed else ""))
        elif self.demonstration.allow_few_pairs:
            raise UsageError("demonstration.allow_few_pairs (--allow-few-pairs) applies only with "
                             "demonstration.recording (--demonstrations)")
        rates: tuple[tuple[str, float], ...] = (("xnes.eta_ind", self.xnes.eta_ind), ("cma.sigma0", self.cma.sigma0),
                                                ("demonstration.learning_rate", self.demonstration.learning_rate),
                                                ("ed.learning_rate", self.ed.learning_rate))
        for name, rate in rates:
            if not rate > 0:
                raise UsageError(f"{name} must be > 0, got {shown(rate)}")
        try:
            self.world.validate()
        except ValueError as exc:
            raise UsageError(f"world: {exc}") from None

    def resolved(self) -> dict[str, Any]:
        """The whole configuration as plain YAML-able data, every default filled in."""
        return _plain(dataclasses.asdict(self))


def check_seed(value: int, name: str) -> int:
    """A seed: an integer in [0, 2**63 - 1]."""
    if not 0 <= value <= MAX_SEED:
        raise UsageError(f"{name} must be an integer from 0 to 2**63 - 1, got {shown(value)}")
    return value


def _check_finite(data: dict[str, Any], prefix: str = "") -> None:
    """Every number of a configuration is finite: an infinite rate or step cannot run."""
    for key, value in data.items():
        if isinstance(value, dict):
            _check_finite(value, f"{prefix}{key}.")
        elif isinstance(value, float) and not math.isfinite(value):
            raise UsageError(f"{prefix}{key} must be a finite number, got {shown(value)}")


def _choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise UsageError(f"unknown {name} {shown(value)}; valid choices: {', '.join(choices)}")


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _coerce(path: str, value: Any, hint: Any) -> Any:
    """Check ``value`` against the type ``hint`` and convert YAML lists to tuples."""
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise UsageError(f"{path} must be a mapping, got {type(value).__name__}")
        return from_dict(cast(type, hint), value, prefix=f"{path}.")
    if origin in (Union, types.UnionType):
        for option in typing.get_args(hint):
            try:
                return _coerce(path, value, option)
            except UsageError:
                continue
        names = " or ".join(getattr(o, "__name__", str(o)) for o in typing.get_args(hint))
        raise UsageError(f"{path} must be {names}, got {shown(value)}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise UsageError(f"{path} must be a list, got {shown(value)}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{path}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(args) != len(value):
            raise UsageError(f"{path} must have {len(args)} entries, got {len(value)}")
        return tuple(_coerce(f"{path}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UsageError(f"{path} must be a number, got {shown(value)}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            raise UsageError(f"{path} must be an integer, got {shown(value)}")
        return int(value)
    if hint is str:
        if not isinstance(value, str):
            raise UsageError(f"{path} must be a string, got {shown(value)}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise UsageError(f"{path} must be true or false, got {shown(value)}")
        return value
    raise TypeError(f"unsupported config type {hint!r} at {path}")


def from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Build the dataclass ``cls`` from ``data``; every key must be one of its fields.

    A RunConfig's ``world`` section is read with the world class of its ``task``.
    """
    hints = typing.get_type_hints(cls)
    if cls is RunConfig:
        task = data.get("task", RunConfig.task)
        if not isinstance(task, str) or task not in TASKS:
            raise UsageError(f"unknown task {shown(task)}; valid choices: {', '.join(TASKS)}")
        hints["world"] = world_config_class(task)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in data if k not in names]
    if unknown:
        raise UsageError(f"unknown config key {prefix}{shown_key(unknown[0])}; valid keys: {', '.join(names)}")
    return cls(**{k: _coerce(f"{prefix}{k}", v, hints[k]) for k, v in data.items()})


def _share_directories() -> list[Path]:
    """Where the shipped files are: the source checkout, then the installed share/led_ros."""
    places = [Path(__file__).resolve().parents[1]]
    try:
        from ament_index_python.packages import get_package_share_directory

        places.append(Path(get_package_share_directory("led_ros")))
    # No ROS wheels, no AMENT_PREFIX_PATH, or not in the index: the pip prefix's share directory.
    except (ImportError, LookupError, OSError, ValueError):
        pass
    places.append(Path(sys.prefix) / "share" / "led_ros")
    return places


def shipped_config(name: str) -> Path | None:
    """The shipped ``config/<name>.yaml`` of the task ``name`` (source checkout or installed
    ``share/led_ros``), or None for a name that ships none.  Never a file of the working directory."""
    if name not in TASKS:
        return None
    for place in _share_directories():
        candidate = place / "config" / f"{name}.yaml"
        if candidate.is_file():
            return candidate
    return None


def is_path(value: str | Path) -> bool:
    """Whether a config is given as a path: it has a directory part (``./x``, ``config/x.yaml``,
    ``/abs/x``) or a YAML suffix (``x.yaml``, ``x.yml``).  Anything else is a name, and only ever
    a shipped config's."""
    text = str(value)
    return any(sep in text for sep in (os.sep, os.altsep) if sep) or text.endswith((".yaml", ".yml"))


def resolve_config(value: str | Path) -> Path:
    """The config file ``value`` names: a shipped config by name, or a file given as a path.

    A name (``positioning``) is that task's shipped ``config/positioning.yaml``, found in the
    source checkout or the installed ``share/led_ros`` (pip, editable or colcon) whatever the
    working directory holds; a UsageError if no task of that name ships one.  A path (``is_path``)
    is read as given, relative to the working directory; one that names nothing there is looked
    for among the shipped files (so ``config/positioning.yaml`` works from any directory), and is
    else returned as given, for ``load_yaml`` to report.
    """
    if not is_path(value):
        shipped = shipped_config(str(value))
        if shipped is None:
            names = ", ".join(task for task in TASKS if shipped_config(task) is not None)
            raise UsageError(f"no shipped config is named {shown(str(value))} (shipped: {names}); "
                             f"give a file of yours as a path, e.g. ./{cut(str(value), 40)}")
        return shipped
    path = Path(value)
    if path.is_absolute() or path.exists():
        return path
    for place in _share_directories():
        for candidate in (place / path, place / "config" / path):
            if candidate.is_file():
                return candidate
    return path


MAX_YAML_BYTES = 1 << 20  # the shipped configs and specs are under 10 kB; a bigger file is no config


def load_yaml(path: Path, what: str = "config") -> dict[str, Any]:
    """A YAML mapping from ``path``, read with ``led_ros.strict_yaml`` (no code runs, no aliases,
    no duplicate keys); ``what`` names the file in the messages.

    A file over MAX_YAML_BYTES is refused unread: PyYAML parses about a megabyte a second.
    """
    try:
        with open(path, "rb") as stream:
            raw = stream.read(MAX_YAML_BYTES + 1)
    except OSError as exc:
        raise UsageError(f"cannot read {what} {path}: {exc.strerror}") from None
    if len(raw) > MAX_YAML_BYTES:
        raise UsageError(f"{what} {path} is larger than {MAX_YAML_BYTES >> 20} MiB: not a led_ros YAML file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise UsageError(f"{what} {path} is not UTF-8 text") from None
    try:
        data = strict_yaml.load(text)
    except yaml.YAMLError as exc:
        raise UsageError(f"{what} {path} is not valid YAML: {strict_yaml.problem(exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UsageError(f"{what} {path} must be a mapping of keys to values")
    return data


def load_run_config(path: str | Path | None, overrides: dict[str, Any]) -> RunConfig:
    """The run configuration from an optional config (a shipped one's name or a path, as
    ``resolve_config`` reads it), with command-line ``overrides`` on top."""
    data = load_yaml(resolve_config(path)) if path is not None else {}
    for key, value in overrides.items():
        if value is None:
            continue
        if "." in key:  # a nested key, "section.name"
            section, name = key.split(".", 1)
            nested = data.get(section)
            data[section] = {**(nested if isinstance(nested, dict) else {}), name: value}
        else:
            data[key] = value
    config = from_dict(RunConfig, data)
    config.validate()
    return config
