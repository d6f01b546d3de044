"""An MCAP writer in the rosbag2 layout: what ``ros2 bag record -s mcap`` writes, without rosbag2.

A recording is a bag directory::

    <bag>/
      <bag>_0.mcap      the messages
      metadata.yaml     rosbag2's bag description (version 9, as Jazzy writes it)

The MCAP file follows rosbag2's MCAP storage plugin (``rosbag2_storage_mcap/src/mcap_storage.cpp``):

* header profile ``ros2``;
* one Schema per message type, named ``pkg/msg/Type``, encoding ``ros2msg``, the definition text of
  ``led_ros.bags.schemas.message_definition``;
* one Channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (the
  publishers' QoS as rosbag2 serialises it: a YAML list with version-9 policy names) and
  ``topic_type_hash`` (RIHS01);
* Message records holding ``rclpy.serialization.serialize_message`` bytes (CDR), sequence 0,
  ``log_time`` = ``publish_time`` = the sim time the message belongs to (see ``msg_docs/recording.md``);
* chunks (zstd by default) with message indexes, chunk indexes, statistics and summary offsets,
  and a Metadata record ``rosbag2`` whose ``serialized_metadata`` is the bag description (rosbag2's
  ``update_metadata``).

Kill safety: every finished chunk goes to the operating system in a single write as soon as it is
complete, so a writer killed at any moment (even ``kill -9``) leaves a file whose every completed
chunk ``led_ros.bags.reader`` recovers.  The chunk being filled is lost.

Only a whole recording says it is whole: ``metadata.yaml`` is written last, once the summary and
footer are written and the file is fsynced.  A recording stopped before that (a kill, or an
exception such as Ctrl-C's ``KeyboardInterrupt`` leaving the ``with`` block) has no footer and no
``metadata.yaml``, and the reader recovers it with a warning.  An exception raised inside one of
the writer's own calls may leave the MCAP writer's indexes half-updated; such a writer is never
finished (its summary would point at chunks it lacks), only abandoned.

A recording never replaces an existing one unless asked to (``force``).
"""

from __future__ import annotations

import glob
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, cast

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

from led_ros import __version__
from led_ros.bags.schemas import UnknownMessageType, message_definition, normalize_type, type_hash
from led_ros.core.controller import atomic_write_text
from led_ros.errors import UsageError

__all__ = [
    "BagWriter",
    "INFINITE_NS",
    "QosSpec",
    "bag_paths",
    "check_target",
    "dump_qos",
    "graph_offered_qos",
    "metadata_yaml",
    "qos_from_rclpy",
]

ROSBAG2_VERSION = 9  # rosbag2_storage::BagMetadata::version in Jazzy
ROS_DISTRO = "jazzy"
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE, {sec 9223372036, nsec 854775807}
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


# --- QoS as rosbag2 records it --------------------------------------------------------------

@dataclass(frozen=True)
class QosSpec:
    """One publisher's offered QoS as the ROS graph reports it (``get_publishers_info_by_topic``).

    Policies are rosbag2's version-9 names (``keep_last``, ``reliable``, ``transient_local``,
    ``automatic``, ``unknown``, ...); durations are in ns (``INFINITE_NS`` for infinite).
    """

    history: str = "unknown"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def as_dict(self) -> dict[str, Any]:
        def duration(ns: int) -> dict[str, int]:
            return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}

        return {"history": self.history, "depth": int(self.depth), "reliability": self.reliability,
                "durability": self.durability, "deadline": duration(self.deadline_ns),
                "lifespan": duration(self.lifespan_ns), "liveliness": self.liveliness,
                "liveliness_lease_duration": duration(self.liveliness_lease_duration_ns),
                "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions)}


def qos_from_rclpy(profile: Any) -> QosSpec:
    """The QosSpec of an rclpy ``QoSProfile`` (as ``TopicEndpointInfo.qos_profile`` gives it)."""
    return QosSpec(history=profile.history.name.lower(), depth=int(profile.depth),
                   reliability=profile.reliability.name.lower(), durability=profile.durability.name.lower(),
                   deadline_ns=int(profile.deadline.nanoseconds), lifespan_ns=int(profile.lifespan.nanoseconds),
                   liveliness=profile.liveliness.name.lower(),
                   liveliness_lease_duration_ns=int(profile.liveliness_lease_duration.nanoseconds),
                   avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def graph_offered_qos(qos: Any) -> QosSpec:
    """What the graph reports for a publisher created with ``qos`` (a ``led_ros.messages.TopicQos``).

    Fast DDS reports neither history nor depth (``unknown``, 0), and unspecified durations and
    liveliness come back as infinite and ``automatic``; reliability and durability are the
    publisher's.  This is what ``ros2 bag record`` stores for the led_ros graph's topics
    (checked against a live graph in ``test/test_bags_nodes.py``).
    """
    return QosSpec(reliability="reliable" if qos.reliable else "best_effort",
                   durability="transient_local" if qos.transient_local else "volatile",
                   deadline_ns=INFINITE_NS, lifespan_ns=INFINITE_NS, liveliness="automatic",
                   liveliness_lease_duration_ns=INFINITE_NS, avoid_ros_namespace_conventions=False)


# --- YAML as yaml-cpp emits it (rosbag2's YAML::Dump) ------------------------------------------

def _scalar(value: Any) -> str:
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    text = str(value)
    if text == "":
        return '""'
    plain = (text.strip() == text and text[0] not in "-?:,[]{}#&*!|>'\"%@`~"
             and ": " not in text and " #" not in text and "\n" not in text
             and text.lower() not in ("true", "false", "null", "yes", "no", "on", "off", "~"))
    if plain:
        try:
            float(text)
        except ValueError:
            return text
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def _emit(node: Any, indent: int, lines: list[str]) -> None:
    pad = " " * indent
    if isinstance(node, Mapping):
        for key, value in node.items():
            if isinstance(value, Mapping) and value:
                lines.append(f"{pad}{key}:")
                _emit(value, indent + 2, lines)
            elif isinstance(value, (list, tuple)):
                lines.append(f"{pad}{key}:")
                if value:
                    _emit(list(value), indent + 2, lines)
                else:
                    lines.append(f"{pad}  []")
            else:
                lines.append(f"{pad}{key}: {_scalar(None if isinstance(value, Mapping) else value)}")
    else:  # a sequence: "- " items, maps continue two columns in
        for item in node:
            if isinstance(item, Mapping) and item:
                sub: list[str] = []
                _emit(item, indent + 2, sub)
                sub[0] = f"{pad}- {sub[0][indent + 2:]}"
                lines.extend(sub)
            else:
                lines.append(f"{pad}- {_scalar(item)}")


def _dump(node: Any) -> str:
    """YAML text of ``node`` laid out as yaml-cpp's emitter does (no trailing newline)."""
    lines: list[str] = []
    if isinstance(node, (list, tuple)) and not node:
        return "[]"
    _emit(node, 0, lines)
    return "\n".join(lines)


def dump_qos(profiles: Sequence[QosSpec]) -> str:
    """The ``offered_qos_profiles`` channel metadata: ``serialize_rclcpp_qos_vector`` (version 9)."""
    return _dump([p.as_dict() for p in profiles])


# --- Paths ----------------------------------------------------------------------------------

def bag_paths(target: Path | str) -> tuple[Path, Path]:
    """(bag directory, MCAP file) of a recording target.

    A path ending in ``.mcap`` is the file itself, its directory the bag directory; any other path
    is the bag directory, holding ``<name>_0.mcap`` as ``ros2 bag record -o <name>`` names it.
    """
    target = Path(target)
    if target.suffix == ".mcap":
        return target.parent, target
    return target, target / f"{target.name}_0.mcap"


def check_target(target: Path | str, force: bool = False) -> tuple[Path, Path]:
    """(bag directory, MCAP file) if a recording may be written there; UsageError otherwise.

    Refused unless ``force``: a bag directory that exists and is not empty (as ``ros2 bag record
    -o`` refuses an existing directory; a user's files are never mixed with a recording), and, for
    an ``.mcap`` target, an existing file or metadata.yaml beside it.  Always refused: a bag
    directory path that is a file.
    """
    directory, file = bag_paths(target)
    if directory.exists() and not directory.is_dir():
        raise UsageError(f"cannot record into {directory}: it exists and is not a directory")
    if force:
        return directory, file
    if Path(target).suffix != ".mcap" and directory.is_dir() and any(directory.iterdir()):
        raise UsageError(f"{directory} already exists and is not empty; choose another output or use --force "
                         "to record into it")
    existing = [p for p in (file, directory / "metadata.yaml") if p.exists()]
    if existing:
        raise UsageError(f"{existing[0]} already exists; choose another output or use --force to overwrite it")
    return directory, file


# --- Writer ---------------------------------------------------------------------------------

@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: list[QosSpec]
    type_hash: str
    count: int = 0


@dataclass
class _Times:
    start: int | None = None
    end: int = 0
    count: int = 0
    extra: dict = field(default_factory=dict)


class _ThroughStream:
    """A file the MCAP writer writes to, each write handed to the OS at once (no user-space buffer).

    The MCAP writer writes a finished chunk with one ``write`` call, so the file always ends with
    whole chunks plus, after a kill, at most part of one record.
    """

    def __init__(self, path: Path, exclusive: bool) -> None:
        flags = os.O_WRONLY | os.O_CREAT | (os.O_EXCL if exclusive else os.O_TRUNC)
        self._fd = os.open(path, flags, 0o644)
        self._pos = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class BagWriter:
    """Write messages into a new rosbag2-layout MCAP recording.

    >>> with BagWriter("bags/run1") as bag:                       # doctest: +SKIP
    ...     bag.add_topic("/ir", "sensor_msgs/msg/LaserScan", [QosSpec()])
    ...     bag.write("/ir", scan, time_ns=0)

    ``write`` takes a ROS message (serialised with ``rclpy.serialization.serialize_message``) or its
    CDR bytes.  ``close`` (or leaving the ``with`` block normally) finishes the file: the remaining
    chunk, the summary, the ``rosbag2`` metadata record and, last, ``metadata.yaml``.  Leaving the
    block on an exception ``abandon``s it instead: an interrupted recording never claims to be whole.
    """

    def __init__(self, target: Path | str, *, force: bool = False, chunk_size: int = 256 * 1024,
                 compression: str = "zstd", library: str | None = None) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}, got {compression!r}")
        self.directory, self.path = check_target(target, force)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot create {self.directory}: {exc.strerror}") from None
        if force:  # the recording replaced: its description and, for a bag directory, its split files
            (self.directory / "metadata.yaml").unlink(missing_ok=True)
            if self.path.name == f"{self.directory.name}_0.mcap":
                for old in self.directory.glob(f"{glob.escape(self.directory.name)}_*.mcap"):
                    if old != self.path and old.name[len(self.directory.name) + 1:-5].isdigit():
                        old.unlink()
        try:
            self._stream = _ThroughStream(self.path, exclusive=not force)
        except FileExistsError:
            raise UsageError(f"{self.path} already exists; choose another output or use --force") from None
        except OSError as exc:
            raise UsageError(f"cannot write {self.path}: {exc.strerror}") from None
        try:
            stream = cast(IO[bytes], self._stream)  # a file as far as the MCAP writer is concerned
            self._mcap = McapWriter(stream, chunk_size=chunk_size, compression=_COMPRESSION[compression],
                                    index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                                    use_chunking=True, use_statistics=True, use_summary_offsets=True,
                                    enable_crcs=True)
            self._mcap.start(profile="ros2", library=library or f"led_ros {__version__}; mcap-python")
        except BaseException:
            # Stopped (Ctrl-C) between the magic and the header: no file that is not yet an MCAP file.
            self._stream.close()
            self.path.unlink(missing_ok=True)
            raise
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._times = _Times()
        self._serialize: Callable[[Any], bytes] | None = None
        self._intact = True  # see _mcap_call
        self.closed = False

    @contextmanager
    def _mcap_call(self) -> Iterator[None]:
        """Around every change of the MCAP writer's state: ``_intact`` stays False if an exception (a
        signal's KeyboardInterrupt, a full disk) interrupts the change halfway."""
        self._intact = False
        yield
        self._intact = True

    # --- topics and messages -------------------------------------------------------------------

    def add_topic(self, name: str, type_name: str, qos: Sequence[QosSpec] | None = None,
                  topic_type_hash: str | None = None, definition: str | None = None) -> None:
        """Declare a topic (once): its type ``pkg/msg/Type``, offered QoS and type hash.

        The definition and hash default to the installed interface files; UsageError names a type
        that is not installed.
        """
        if name in self._topics:
            raise ValueError(f"topic {name} was added already")
        try:
            full = normalize_type(type_name)
            if full not in self._schemas:
                text = definition if definition is not None else message_definition(full)
                with self._mcap_call():
                    self._schemas[full] = self._mcap.register_schema(full, SchemaEncoding.ROS2, text.encode("utf-8"))
            digest = topic_type_hash if topic_type_hash is not None else type_hash(full)
        except UnknownMessageType as exc:
            raise UsageError(f"topic {name}: unknown message type {type_name}: {exc}") from None
        profiles = list(qos) if qos is not None else []
        metadata = {"offered_qos_profiles": dump_qos(profiles), "topic_type_hash": digest}
        with self._mcap_call():
            channel = self._mcap.register_channel(topic=name, message_encoding=MessageEncoding.CDR,
                                                  schema_id=self._schemas[full], metadata=metadata)
            self._topics[name] = _Topic(name, full, channel, profiles, digest)

    @property
    def topics(self) -> dict[str, str]:
        return {name: t.type for name, t in self._topics.items()}

    def write(self, topic: str, message: Any, time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append ``message`` (a ROS message or its CDR bytes) on ``topic`` at ``time_ns``."""
        entry = self._topics.get(topic)
        if entry is None:
            raise KeyError(f"topic {topic} was not added")
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        else:
            if self._serialize is None:
                from rclpy.serialization import serialize_message

                self._serialize = serialize_message
            data = self._serialize(message)
        t = int(time_ns)
        with self._mcap_call():  # the counts metadata.yaml gives change with the file
            self._mcap.add_message(channel_id=entry.channel_id, log_time=t, data=data,
                                   publish_time=t if publish_time_ns is None else int(publish_time_ns), sequence=0)
            entry.count += 1
            times = self._times
            times.start = t if times.start is None else min(times.start, t)
            times.end = max(times.end, t)
            times.count += 1

    @property
    def message_count(self) -> int:
        return self._times.count

    def flush(self) -> None:
        """End the chunk being filled (if it holds messages) and hand it to the OS: a kill loses nothing
        written before this call."""
        with self._mcap_call():
            self._mcap.flush()

    # --- closing ---------------------------------------------------------------------------------

    def metadata(self) -> dict[str, Any]:
        """The bag description (rosbag2 ``BagMetadata``, version 9) of what was written so far."""
        times = self._times
        start = times.start if times.start is not None else INFINITE_NS
        duration = (times.end - times.start) if times.start is not None else 0
        name = self.path.name
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": times.count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                    "offered_qos_profiles": [q.as_dict() for q in t.qos],
                                    "type_description_hash": t.type_hash},
                 "message_count": t.count}
                for t in self._topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": times.count}],
            "custom_data": None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the MCAP file, fsync it, then write metadata.yaml beside it.

        A writer whose last call was interrupted by an exception is abandoned instead.
        """
        if self.closed:
            return
        if not self._intact:
            self.abandon()
            return
        self.closed = True
        metadata = self.metadata()
        try:
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": _dump(metadata)})
            self._mcap.finish()
            self._stream.fsync()
        finally:
            self._stream.close()
        _fsync_directory(self.directory)  # the MCAP file's name is on disk before metadata.yaml names it
        atomic_write_text(self.directory / "metadata.yaml", metadata_yaml(metadata))

    def abandon(self) -> None:
        """Stop without finishing: no summary, footer or metadata.yaml, as after a kill.

        Every message written so far stays readable (the chunk being filled is ended and synced),
        unless the writer's last call was interrupted: then that chunk is lost.
        """
        if self.closed:
            return
        self.closed = True
        try:
            if self._intact:
                self._mcap.flush()
                self._stream.fsync()
        finally:
            self._stream.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()


def _fsync_directory(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def metadata_yaml(metadata: Mapping[str, Any]) -> str:
    """metadata.yaml's text: the description under ``rosbag2_bagfile_information``."""
    return _dump({"rosbag2_bagfile_information": metadata}) + "\n"
