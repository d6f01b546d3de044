"""The one YAML loader of led_ros: every YAML file or text the project reads goes through ``load``.

It is PyYAML's safe loader (no tag runs code), stricter where plain YAML lets a file mislead or
exhaust the reader:

* **No aliases.**  ``*name`` repeats an earlier ``&name`` node by reference: nine levels of nine
  aliases make 9**9 strings out of 400 bytes (an "alias bomb"), which whatever walks the value (the
  repr of an error message, a copy) expands until memory runs out.  No file led_ros reads needs
  one, and rosbag2's writer (yaml-cpp) emits none.
* **No duplicate keys.**  YAML requires the keys of a mapping to be unique, but PyYAML keeps the
  last one without a word: a second ``task:`` trains another task.
* **At most MAX_NESTING levels deep**, where PyYAML would end in a RecursionError.

Each of these is a ``yaml.YAMLError`` pointing at its line, as a syntax error is, and so is a value
YAML reads but Python cannot build (an integer of more than 4300 digits, a 13th month).
``problem`` says any of them in one short line.
"""

from __future__ import annotations

from typing import Any, cast

import yaml
from yaml.composer import ComposerError
from yaml.constructor import ConstructorError
from yaml.error import Mark
from yaml.nodes import MappingNode, Node

from led_ros.errors import cut, shown

__all__ = ["MAX_NESTING", "StrictLoader", "load", "problem"]

MAX_NESTING = 100  # levels of mappings and lists; a config has four at most
_MERGE_TAG = "tag:yaml.org,2002:merge"  # the ``<<`` key: its pairs are the merged mapping's, not repeats


class StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses aliases, duplicate keys and nesting past MAX_NESTING."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            mark = cast(Mark, event.start_mark)  # the pure-Python SafeLoader's marks
            raise ComposerError(None, None, f"found the alias *{cut(event.anchor or '')}: led_ros reads YAML without "
                                            "aliases", mark)
        if self._depth >= MAX_NESTING:
            raise ComposerError(None, None, f"nested more than {MAX_NESTING} levels deep", event.start_mark)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == _MERGE_TAG:
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                repeated = key in seen
            except TypeError:  # unhashable: the safe constructor's own error names it
                continue
            if repeated:
                raise ConstructorError("while constructing a mapping", node.start_mark,
                                       f"found the key {shown(key)} twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)

    def construct_object(self, node: Node, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep=deep)
        except ValueError as exc:  # int(), datetime() and the like on a scalar that YAML accepted
            raise ConstructorError(None, None, cut(str(exc)), node.start_mark) from None


def load(text: str) -> Any:
    """The data of the YAML document ``text``; a ``yaml.YAMLError`` for anything ``StrictLoader``
    refuses, as for a syntax error."""
    return yaml.load(text, Loader=StrictLoader)  # a SafeLoader


def problem(exc: yaml.YAMLError) -> str:
    """``exc`` in one line of about a hundred characters: what is wrong, and on which line."""
    mark = getattr(exc, "problem_mark", None)
    what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return cut(" ".join(what.split())) + where
