"""rosbag2-style message definitions (MCAP schema encoding ``ros2msg``) and RIHS01 type hashes.

``message_definition("sensor_msgs/msg/LaserScan")`` returns the text ``ros2 bag record`` stores as
the MCAP schema of that type.  rosbag2 builds it in ``rosbag2_cpp``'s
``LocalMessageDefinitionSource::get_full_text``, and this module follows it rule for rule:

* the root type's installed ``.msg`` file, byte for byte, comments included
  (``<share>/<pkg>/msg/<Type>.msg``);
* then each dependency once, depth first: for every message, its dependencies are the field types
  of its text that are not primitives, found with rosbag2's own regular expression
  (``(?:^|\\n)\\s*([a-zA-Z0-9_/]+)(?:\\[[^\\]]*\\])?\\s+``), a bare ``Type`` taken from the message's
  own package, and visited in sorted order (rosbag2 keeps them in a ``std::set``);
* each dependency not yet written is appended as ``"\\n"``, a line of 80 ``=``, a line
  ``MSG: pkg/Type`` (the name as the field spells it) and that type's ``.msg`` text, followed by its
  own dependencies.

mcap-ros2-support (``mcap_ros2._dynamic``) and rosbags parse the same convention: both split the
text at the ``===`` lines and take each part's name from its ``MSG:`` line.

The RIHS01 hash (the ``topic_type_hash`` rosbag2 writes on each channel, what rclpy reports as an
endpoint's ``topic_type_hash``) is read from the type description rosidl installs beside the
``.msg`` file (``<Type>.json``, ``type_hashes[0]``).

Nothing here needs rclpy: only the installed interface files.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import re
import sys
from pathlib import Path

__all__ = [
    "DELIMITER",
    "UnknownMessageType",
    "message_definition",
    "normalize_type",
    "share_directory",
    "type_hash",
]

DELIMITER = "=" * 80 + "\n"
# rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                         "int32", "uint32", "int64", "uint64", "string"})
_NAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:([a-zA-Z][a-zA-Z0-9_]*)/)?([a-zA-Z][a-zA-Z0-9_]*)$")


class UnknownMessageType(LookupError):
    """A message type whose interface files are not installed (or a name that is not a type)."""


def normalize_type(name: str) -> str:
    """``pkg/msg/Type`` of ``pkg/Type`` or ``pkg/msg/Type``; UnknownMessageType if neither."""
    match = _NAME.match(name)
    if not match:
        raise UnknownMessageType(f"{name!r} is not a message type name (pkg/msg/Type)")
    package, namespace, type_name = match.groups()
    return f"{package}/{namespace or 'msg'}/{type_name}"


def _prefixes() -> list[Path]:
    """Install prefixes to search: AMENT_PREFIX_PATH, then this interpreter's prefix."""
    paths = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    paths.append(Path(sys.prefix))
    return list(dict.fromkeys(paths))


@functools.cache
def share_directory(package: str) -> Path:
    """``<prefix>/share/<package>`` of an installed interface package.

    Looked for under AMENT_PREFIX_PATH and ``sys.prefix`` (the pip-installed ROS wheels put their
    share files there), then next to the package's Python module (``<prefix>/lib/pythonX.Y/
    site-packages/<package>`` -> ``<prefix>/share/<package>``).
    """
    for prefix in _prefixes():
        candidate = prefix / "share" / package
        if candidate.is_dir():
            return candidate
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        for parent in Path(spec.origin).resolve().parents:
            candidate = parent / "share" / package
            if candidate.is_dir():
                return candidate
    raise UnknownMessageType(f"package {package!r} is not installed (no share/{package} directory)")


def _interface_file(full_name: str, suffix: str) -> Path:
    package, namespace, type_name = full_name.split("/")
    path = share_directory(package) / namespace / f"{type_name}{suffix}"
    if not path.is_file():
        raise UnknownMessageType(f"no {suffix} file for {full_name} ({path} is missing)")
    return path


@functools.cache
def _msg_text(full_name: str) -> str:
    return _interface_file(full_name, ".msg").read_bytes().decode("utf-8")


def _dependencies(text: str, package: str) -> list[str]:
    """Field types of a .msg text that are not primitives, as rosbag2 finds them, sorted."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        name = match.group(1)
        if name in _PRIMITIVES:
            continue
        found.add(name if "/" in name else f"{package}/{name}")
    return sorted(found)


@functools.cache
def message_definition(type_name: str) -> str:
    """The ros2msg schema text of ``type_name`` (``pkg/msg/Type`` or ``pkg/Type``), as rosbag2 writes it."""
    root = normalize_type(type_name)
    seen: set[str] = set()

    def text_of(name: str, depth: int) -> str:
        if depth <= 0:
            raise UnknownMessageType(f"the definition of {root} nests too deeply")
        full = normalize_type(name)
        text = _msg_text(full)
        out = [text]
        for dep in _dependencies(text, full.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                out.append("\n" + DELIMITER + f"MSG: {dep}\n" + text_of(dep, depth - 1))
        return "".join(out)

    return text_of(root, 50)


@functools.cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of ``type_name`` (``RIHS01_<64 hex>``), from rosidl's type description."""
    full = normalize_type(type_name)
    path = _interface_file(full, ".json")
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
        for entry in hashes:
            if entry["type_name"] == full:
                return str(entry["hash_string"])
    except (ValueError, KeyError, TypeError):
        pass
    raise UnknownMessageType(f"{path} holds no type hash for {full}")
