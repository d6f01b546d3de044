"""A user's YAML, however big or odd: messages cut the value to about 80 characters.

Issue 28: a 50 MB ``task:`` was echoed whole as one 52 MB line, and the repr of an alias bomb under
``iterations:`` ran 56 s into a MemoryError.
"""

from __future__ import annotations

import time

import pytest

from led_ros.config import RunConfig, from_dict, load_run_config
from led_ros.errors import SHOWN_CHARACTERS, UsageError, shown
from led_ros.reproduce.calibration import load_calibration_spec
from led_ros.reproduce.study import load_study_spec

LONG = "x" * 10_000
LONGEST_LINE = 300  # characters: a message names the key and the choices beside the cut value
READERS = {"config": lambda path: load_run_config(path, {}), "study spec": load_study_spec,
           "calibration spec": load_calibration_spec}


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
    assert time.perf_counter() - start < 1.0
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
