"""A user's YAML, however big or odd: one strict loader, and messages that cut the value short.

Issue 28: an alias bomb under ``iterations:`` ran 56 s into a MemoryError (its repr, for the
message), a 50 MB ``task:`` was echoed whole as one 52 MB line, and a second ``task:`` silently
trained another task.
"""

from __future__ import annotations

import ast
import time
from pathlib import Path

import numpy as np
import pytest

from deadlines import deadline
from led_ros import strict_yaml
from led_ros.bags.reader import BagError, open_bag
from led_ros.config import MAX_YAML_BYTES, RunConfig, from_dict, load_run_config
from led_ros.core.controller import Controller, load_controller, save_controller
from led_ros.core.network import NetworkShape
from led_ros.errors import SHOWN_CHARACTERS, UsageError, shown
from led_ros.reproduce.calibration import load_calibration_spec
from led_ros.reproduce.study import load_study_spec

LONG = "x" * 10_000
LONGEST_LINE = 300  # characters: a message names the key and the choices beside the cut value
READERS = {"config": lambda path: load_run_config(path, {}), "study spec": load_study_spec,
           "calibration spec": load_calibration_spec}


PACKAGE = Path(__file__).resolve().parents[1] / "led_ros"


def alias_bomb(levels: int = 9) -> list:
    """What nine YAML aliases of nine make: 9**9 strings, shared by reference."""
    value: list = ["lol"] * 9
    for _ in range(levels - 1):
        value = [value] * 9
    return value


CUT = "..."  # marks a value cut short

LONG_VALUES = [
    ("config", f"task: {LONG}\n", ("unknown task 'xxx", CUT)),
    ("config", f"? {LONG}\n: 1\n", ("unknown config key xxx", CUT)),  # (a key past 1024 characters is explicit)
    ("config", f"ed: {{demonstration: {LONG}}}\n", ("unknown ed.demonstration 'xxx", CUT)),
    ("config", f"iterations: {LONG}\n", ("iterations must be an integer, got 'xxx", CUT)),
    ("config", f"iterations: [{LONG}]\n", ("iterations must be an integer, got ['xxx", CUT)),
    # Python prints no int of more than 4300 digits: this was a ValueError traceback.
    ("config", "iterations: 0x" + "f" * 5000 + "\n", ("up to 2**31 - 1, got <an integer of 20000 bits>",)),
    ("config", f"task: positioning\nworld: {{position_norm: {LONG}}}\n", ("world: position_norm must be one of", CUT)),
    ("study spec", f"readings: [{{label: '{LONG}!'}}]\n", ("label must be a name of letters", CUT)),
    ("study spec", f"readings: [{{label: a}}]\ntasks: [{LONG}]\n", ("unknown task 'xxx", CUT)),
    ("study spec", f"readings: [{LONG}]\n", ("a study reading must be a mapping with a label, got 'xxx", CUT)),
    ("calibration spec", f"task: {LONG}\n", ("calibration task must be one of", CUT)),
    ("calibration spec", f"task: positioning\ntarget: 1\nseed: 1\ndimensions: [{{name: {LONG}}}]\n",
     ("calibration dimension 'xxx", CUT)),
]


@pytest.mark.parametrize("reader, text, words", LONG_VALUES)
def test_a_message_cuts_the_users_value(write_yaml, reader, text, words):
    with pytest.raises(UsageError) as info:
        READERS[reader](write_yaml("long.yaml", text))
    message = str(info.value)
    assert all(word in message for word in words), message[:500]
    assert len(message) < LONGEST_LINE, message[:500]


def test_an_alias_bomb_that_reaches_a_message_is_cut_at_once():
    """A run directory's config.yaml and a controller's embedded config are read back without the
    strict loader's refusal of aliases: the message must not expand the value."""
    start = time.perf_counter()
    with pytest.raises(UsageError, match=r"iterations must be an integer, got \[\[\[\[") as info:
        from_dict(RunConfig, {"iterations": alias_bomb()})
    assert time.perf_counter() - start < deadline(1.0)
    assert len(str(info.value)) < LONGEST_LINE


@pytest.mark.parametrize("value, text", [
    ("positioning", "'positioning'"), (3, "3"), (2**63, "9223372036854775808"), (float("inf"), "inf"),
    ([1, 2], "[1, 2]"), (None, "None"),
])
def test_shown_is_repr_for_a_short_value(value, text):
    assert shown(value) == text


def test_shown_gives_the_size_of_an_integer_python_will_not_print():
    assert shown(1 << 20_000) == "<an integer of 20001 bits>"


def test_shown_cuts_a_long_value_to_its_limit():
    for value in (LONG, [LONG] * 3, {LONG: LONG}, alias_bomb(), 10**4000, b"x" * 10_000):
        assert len(shown(value)) <= SHOWN_CHARACTERS, shown(value)


def alias_bomb_yaml(key: str = "iterations") -> str:
    """The YAML of ``alias_bomb`` under ``key``: 400 bytes."""
    lines = [f"{key}:", '  - &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"  - &l{k} [" + ", ".join([f"*l{k - 1}"] * 9) + "]" for k in range(1, 9)]
    return "\n".join(lines) + "\n"


# --- the strict loader ------------------------------------------------------------------------------


REFUSED = [
    (alias_bomb_yaml(), "found the alias *l0: led_ros reads YAML without aliases (line 3, column"),
    ("task: exploration\niterations: 2\ntask: positioning\n", "found the key 'task' twice (line 3, column 1)"),
    ("world:\n  dt: 0.1\n  dt: 0.2\n", "found the key 'dt' twice (line 3, column 3)"),
    ("iterations: " + "[" * 1000 + "]" * 1000 + "\n", "nested more than 100 levels deep"),  # was a RecursionError
    ("iterations: " + "9" * 5000 + "\n", "Exceeds the limit (4300 digits)"),  # was a ValueError traceback
    ("task: 2020-13-01\n", "month must be in 1..12 (line 1, column 7)"),  # likewise
]


@pytest.mark.parametrize("reader", READERS)
@pytest.mark.parametrize("text, words", REFUSED, ids=["alias bomb", "duplicate key", "duplicate nested key",
                                                      "1000 levels", "5000-digit integer", "month 13"])
def test_every_spec_reader_refuses_what_the_strict_loader_refuses(write_yaml, reader, text, words):
    start = time.perf_counter()
    with pytest.raises(UsageError) as info:
        READERS[reader](write_yaml("refused.yaml", text))
    assert time.perf_counter() - start < deadline(1.0)
    message = str(info.value)
    assert message.startswith(f"{reader} ") and "is not valid YAML: " in message and words in message, message
    assert "\n" not in message and len(message) < LONGEST_LINE


@pytest.mark.parametrize("reader", READERS)
def test_a_file_over_a_mebibyte_is_refused_unread(write_yaml, reader):
    """Issue 28's 50 MB task: took 31 s to parse before its one line."""
    path = write_yaml("big.yaml", "task: " + "x" * MAX_YAML_BYTES + "\n")
    start = time.perf_counter()
    with pytest.raises(UsageError, match=rf"^{reader} .*big.yaml is larger than 1 MiB: not a led_ros YAML file$"):
        READERS[reader](path)
    assert time.perf_counter() - start < deadline(0.5)


def test_anchors_alone_merge_keys_and_repeated_values_load():
    assert strict_yaml.load("a: &x 1\nb: {<<: {c: 1, d: 2}, c: 3}\nd: [1, 1]\ne: {f: 1, g: 1}\n") == {
        "a": 1, "b": {"c": 3, "d": 2}, "d": [1, 1], "e": {"f": 1, "g": 1}}


def test_the_shipped_yaml_files_load_strictly():
    for path in sorted((PACKAGE.parent / "config").glob("*.yaml")):
        assert isinstance(strict_yaml.load(path.read_text()), dict), path


def test_a_controller_files_config_is_read_strictly(tmp_path):
    path = tmp_path / "best.npz"
    save_controller(path, Controller(np.zeros(NetworkShape(2, 1, 2).n_params), NetworkShape(2, 1, 2), "exploration",
                                     "ed", 1, 0.5, {}))
    arrays = dict(np.load(path))
    arrays["config"] = np.array(alias_bomb_yaml())
    np.savez(path, **arrays)
    with pytest.raises(UsageError, match=r"best.npz: its config is not valid YAML: found the alias \*l0"):
        load_controller(path)


def test_a_bags_metadata_with_an_alias_bomb_is_ignored_at_once(tmp_path):
    """As unreadable metadata always was: the reader falls back to the directory's MCAP files
    (before, str() of each relative_file_paths entry expanded the bomb: 91 s to a MemoryError)."""
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n"
                                       + alias_bomb_yaml("  relative_file_paths").replace("\n  ", "\n    "))
    start = time.perf_counter()
    with pytest.raises(BagError, match="holds no MCAP file"):
        open_bag(bag)
    assert time.perf_counter() - start < deadline(1.0)


def test_no_module_reads_yaml_but_through_the_strict_loader():
    readers = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "yaml"
                    and node.attr in ("load", "safe_load", "full_load", "unsafe_load", "load_all", "safe_load_all")):
                readers.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert [reader for reader in readers if not reader.startswith("strict_yaml.py:")] == []
