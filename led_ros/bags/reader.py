"""Read MCAP recordings: led_ros's own and those of ``ros2 bag record -s mcap``, cut-short ones too.

``open_bag(path)`` takes a bag directory (``metadata.yaml`` and its ``*.mcap`` files, as rosbag2
writes them; split bags are read file after file) or a single ``.mcap`` file.  It reads every file
record by record from the start, so it needs neither the summary nor the indexes:

* **Complete files** end with a footer; everything is read.
* **Files cut short** (a writer killed by ``kill -9``, a full disk) have no footer and end inside a
  record.  Every complete record before that point is kept: every completed chunk, with its
  messages, schemas and channels.  The incomplete tail is skipped.  ``Bag.recoveries`` says, per
  file, how many messages came back from how many chunks, and how many bytes were skipped.

Messages come out in log-time order (ties in file order).  They are decoded without ROS, with
mcap-ros2-support's dynamic decoder and the definitions stored in the file, so anything the file
defines can be read; ``message_class`` imports the installed rclpy class for a type when a caller
needs one (the replay node).

Problems a user can cause reach them as ``BagError`` (a ``UsageError``: one line, exit status 2):
a path that does not exist, a file that is not MCAP, a topic a tool needs that the recording lacks
(or holds with another type), and message types nobody can decode.
"""

from __future__ import annotations

import importlib
import io
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from led_ros import strict_yaml
from led_ros.bags.schemas import UnknownMessageType, normalize_type
from led_ros.bags.writer import INFINITE_NS, QosSpec
from led_ros.errors import UsageError

__all__ = ["Bag", "BagError", "BagMessage", "Recovery", "TopicInfo", "message_class", "open_bag", "parse_qos"]

MAGIC = b"\x89MCAP0\r\n"


class BagError(UsageError):
    """A recording that cannot be used as asked: one line for the user, exit status 2."""


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a recording: its name, type (``pkg/msg/Type``), message count, QoS and hash."""

    name: str
    type: str
    count: int
    qos: tuple[QosSpec, ...]
    type_hash: str
    message_encoding: str
    schema_encoding: str
    definition: str


@dataclass(frozen=True)
class BagMessage:
    topic: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass(frozen=True)
class Recovery:
    """What was recovered of a file that ends without a footer."""

    file: Path
    complete_chunks: int
    messages: int
    skipped_bytes: int
    reason: str

    def __str__(self) -> str:
        return (f"{self.file} was cut short ({self.reason}): recovered {self.messages} messages from "
                f"{self.complete_chunks} complete chunk{'' if self.complete_chunks == 1 else 's'}; skipped the last "
                f"{self.skipped_bytes} bytes")


# --- QoS metadata ---------------------------------------------------------------------------

_V8 = {  # rosbag2 version <= 8 wrote the rmw enum values
    "history": ("system_default", "keep_last", "keep_all", "unknown"),
    "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
    "durability": ("system_default", "transient_local", "volatile", "unknown", "best_available"),
    "liveliness": ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown", "best_available"),
}


# Infinite durations as Foxy-era RMWs reported them (rosbag2_storage/qos.cpp maps them to infinite).
_FOXY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF), (9223372036, 854775807)}


def _duration_ns(value: Any) -> int:
    """ns of a QoS duration ``{sec, nsec}`` (missing: 0; the infinities of any RMW: INFINITE_NS)."""
    d = value or {}
    sec, nsec = int(d.get("sec", 0)), int(d.get("nsec", 0))
    if (sec, nsec) in _FOXY_INFINITE:
        return INFINITE_NS
    return min(sec * 1_000_000_000 + nsec, INFINITE_NS)


def parse_qos(text: str) -> tuple[QosSpec, ...]:
    """The profiles of an ``offered_qos_profiles`` value (rosbag2 version 8 or 9); () if unreadable."""
    if not text:
        return ()
    try:
        profiles = strict_yaml.load(text) if isinstance(text, str) else text
        out = []
        for p in profiles or ():
            policies = {}
            for key, names in _V8.items():
                value = p.get(key, "unknown")
                policies[key] = names[value] if isinstance(value, int) and 0 <= value < len(names) else str(value)

            out.append(QosSpec(history=policies["history"], depth=int(p.get("depth", 0)),
                               reliability=policies["reliability"], durability=policies["durability"],
                               deadline_ns=_duration_ns(p.get("deadline")), lifespan_ns=_duration_ns(p.get("lifespan")),
                               liveliness=policies["liveliness"],
                               liveliness_lease_duration_ns=_duration_ns(p.get("liveliness_lease_duration")),
                               avoid_ros_namespace_conventions=bool(p.get("avoid_ros_namespace_conventions", False))))
        return tuple(out)
    except (yaml.YAMLError, AttributeError, TypeError, ValueError):
        return ()


# --- Scanning one file ----------------------------------------------------------------------

@dataclass
class _FileScan:
    path: Path
    header: Header | None
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    metadata: list[Metadata]
    recovery: Recovery | None


def _scan(path: Path) -> _FileScan:
    """Every complete record of an MCAP file, in file order; stop at the first incomplete one."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    metadata: list[Metadata] = []
    header = None
    chunks = 0
    size = path.stat().st_size
    with open(path, "rb") as handle:
        if handle.read(len(MAGIC)) != MAGIC:
            raise BagError(f"{path} is not an MCAP file")
        offset = len(MAGIC)
        reason = ""
        while True:
            prefix = handle.read(9)
            if len(prefix) < 9:
                reason = "no footer" if not prefix else "it ends inside a record"
                break
            opcode, length = struct.unpack("<BQ", prefix)
            if offset + 9 + length > size:
                reason = "it ends inside a record"
                break
            body = handle.read(length)
            try:
                stream = ReadDataStream(io.BytesIO(body))
                if opcode == Opcode.HEADER:
                    header = Header.read(stream)
                elif opcode == Opcode.SCHEMA:
                    schema = Schema.read(stream)
                    schemas[schema.id] = schema
                elif opcode == Opcode.CHANNEL:
                    channel = Channel.read(stream)
                    channels[channel.id] = channel
                elif opcode == Opcode.MESSAGE:
                    messages.append(Message.read(stream, length))
                elif opcode == Opcode.CHUNK:
                    records = breakup_chunk(Chunk.read(stream), validate_crc=True)
                    for record in records:
                        if isinstance(record, Schema):
                            schemas[record.id] = record
                        elif isinstance(record, Channel):
                            channels[record.id] = record
                        elif isinstance(record, Message):
                            messages.append(record)
                    chunks += 1
                elif opcode == Opcode.METADATA:
                    metadata.append(Metadata.read(stream))
                elif opcode == Opcode.FOOTER:
                    Footer.read(stream)
                    if handle.read(len(MAGIC)) != MAGIC:
                        reason = "its closing magic is missing"
                        offset += 9 + length
                        break
                    return _FileScan(path, header, schemas, channels, messages, metadata, None)
            except (McapError, struct.error, ValueError, EOFError, IndexError, UnicodeDecodeError) as exc:
                kind = Opcode(opcode).name.lower() if opcode in Opcode._value2member_map_ else "unknown"
                reason = f"a damaged {kind} record ({exc})"
                break
            offset += 9 + length
    if header is None:
        raise BagError(f"{path} is not a readable MCAP file: {reason or 'no header'}")
    recovery = Recovery(path, chunks, len(messages), size - offset, reason)
    return _FileScan(path, header, schemas, channels, messages, metadata, recovery)


# --- The recording --------------------------------------------------------------------------

def _mcap_files(path: Path) -> tuple[Path, list[Path], dict | None]:
    """(bag directory, its MCAP files in order, metadata.yaml's description or None)."""
    if not path.exists():
        raise BagError(f"{path} does not exist")
    if path.is_file():
        return path.parent, [path], None
    metadata = None
    meta_file = path / "metadata.yaml"
    if meta_file.is_file():
        try:
            # The strict loader: a recording is the user's file, and its YAML may be an alias bomb.
            loaded = strict_yaml.load(meta_file.read_text(encoding="utf-8"))
            metadata = loaded.get("rosbag2_bagfile_information") if isinstance(loaded, dict) else None
        except (yaml.YAMLError, UnicodeDecodeError):
            metadata = None
    files: list[Path] = []
    if isinstance(metadata, dict) and metadata.get("storage_identifier") not in (None, "mcap"):
        raise BagError(f"{path} is a {metadata.get('storage_identifier')} bag, not MCAP "
                       f"(record with: ros2 bag record -s mcap)")
    if isinstance(metadata, dict):
        for name in metadata.get("relative_file_paths") or ():
            candidate = path / str(name)
            if candidate.is_file():
                files.append(candidate)
    if not files:
        files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"{path} holds no MCAP file")
    return path, files, metadata


class Bag:
    """A recording opened with ``open_bag``: topics, messages and what was recovered."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.directory, self.files, self.metadata = _mcap_files(self.path)
        scans = [_scan(f) for f in self.files]
        self.header = scans[0].header
        self.recoveries = [s.recovery for s in scans if s.recovery is not None]
        if self.metadata is None:
            for scan in scans:
                for entry in scan.metadata:
                    if entry.name == "rosbag2" and "serialized_metadata" in entry.metadata:
                        try:
                            self.metadata = strict_yaml.load(entry.metadata["serialized_metadata"])
                        except yaml.YAMLError:
                            pass
        messages: list[BagMessage] = []
        counts: dict[str, int] = {}
        topics: dict[str, tuple[Channel, Schema | None]] = {}
        for scan in scans:
            by_channel = {}
            for cid, channel in scan.channels.items():
                schema = scan.schemas.get(channel.schema_id)
                topics.setdefault(channel.topic, (channel, schema))
                by_channel[cid] = channel.topic
            for record in scan.messages:
                topic = by_channel.get(record.channel_id)
                if topic is None:
                    continue  # a message whose channel record was lost with the file's tail
                counts[topic] = counts.get(topic, 0) + 1
                messages.append(BagMessage(topic, record.log_time, record.publish_time, record.data))
        messages.sort(key=lambda m: m.log_time)  # stable: ties keep file order
        self._messages = messages
        self.topics: dict[str, TopicInfo] = {}
        for name, (channel, schema) in topics.items():
            raw_type = schema.name if schema is not None else ""
            try:
                type_name = normalize_type(raw_type)
            except UnknownMessageType:
                type_name = raw_type
            self.topics[name] = TopicInfo(
                name, type_name, counts.get(name, 0), parse_qos(channel.metadata.get("offered_qos_profiles", "")),
                channel.metadata.get("topic_type_hash", ""), channel.message_encoding,
                schema.encoding if schema is not None else "",
                schema.data.decode("utf-8", "replace") if schema is not None else "")
        self._decoders: dict[str, Callable[[bytes], Any]] = {}

    # --- overview ------------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        return len(self._messages)

    @property
    def recovered(self) -> bool:
        return bool(self.recoveries)

    def recovery_lines(self) -> list[str]:
        return [str(r) for r in self.recoveries]

    def describe(self) -> str:
        """A few lines: files, duration, and per topic its type and message count."""
        start = self._messages[0].log_time if self._messages else 0
        end = self._messages[-1].log_time if self._messages else 0
        lines = [(f"{self.path}: {self.message_count} messages over {(end - start) / 1e9:.3f} s "
                  f"({', '.join(f.name for f in self.files)})")]
        lines += [f"  {t.name}  {t.type}  {t.count}" for t in self.topics.values()]
        return "\n".join(lines + self.recovery_lines())

    # --- topics --------------------------------------------------------------------------------

    def find_topic(self, name: str, namespace: str | None = None) -> str | None:
        """The recorded topic for ``name`` (``ir``, ``/ir``, ``episode/result``): the exact name,
        ``<namespace>/<name>``, or the only recorded topic ending in ``/<name>``."""
        bare = name.strip("/")
        if namespace:
            wanted = "/" + "/".join(p for p in (namespace.strip("/"), bare) if p)
            return wanted if wanted in self.topics else None
        if name in self.topics:
            return name
        if "/" + bare in self.topics:
            return "/" + bare
        matches = [t for t in self.topics if t.endswith("/" + bare)]
        if len(matches) > 1:
            raise BagError(f"{self.path} holds several '{bare}' topics ({', '.join(sorted(matches))}); "
                           f"choose one with --namespace")
        return matches[0] if matches else None

    def require(self, needs: Mapping[str, Sequence[str]], namespace: str | None = None,
                optional: Iterable[str] = ()) -> dict[str, str]:
        """{logical name: recorded topic} of the topics a tool needs, checking their types.

        ``needs`` maps a topic name (relative, as the graph names it) to the accepted types; a
        missing needed topic or a topic of another type is a BagError.  Names in ``optional`` may
        be missing (they are then left out).
        """
        optional = set(optional)
        found: dict[str, str] = {}
        missing = []
        for name, types in needs.items():
            topic = self.find_topic(name, namespace)
            if topic is None:
                if name not in optional:
                    missing.append(name)
                continue
            info = self.topics[topic]
            if info.type not in types:
                raise BagError(f"{self.path}: topic {topic} has message type {info.type or '(none)'}, "
                               f"expected {' or '.join(types)}")
            self.decoder(topic)  # an undecodable topic fails here, not halfway through
            found[name] = topic
        if missing:
            wanted = ", ".join(f"{namespace.rstrip('/')}/{name}" if namespace else name for name in missing)
            raise BagError(f"{self.path} lacks the topic{'s' if len(missing) > 1 else ''} {wanted} "
                           f"(recorded: {', '.join(self.topics) or 'none'})")
        return found

    # --- messages ------------------------------------------------------------------------------

    def messages(self, topics: Iterable[str] | None = None) -> list[BagMessage]:
        """The messages (all, or those on ``topics``) in log-time order."""
        if topics is None:
            return list(self._messages)
        wanted = set(topics)
        return [m for m in self._messages if m.topic in wanted]

    def decoder(self, topic: str) -> Callable[[bytes], Any]:
        """A function CDR bytes -> message object for ``topic``, from the definition in the file."""
        decoder = self._decoders.get(topic)
        if decoder is not None:
            return decoder
        info = self.topics.get(topic)
        if info is None:
            raise BagError(f"{self.path} has no topic {topic}")
        if info.message_encoding != "cdr":
            raise BagError(f"{self.path}: topic {topic} is encoded as {info.message_encoding!r}, not cdr")
        if info.schema_encoding != "ros2msg" or not info.definition:
            raise BagError(f"{self.path}: unknown message type {info.type or '(none)'} on topic {topic}: "
                           f"the file holds no ros2msg definition of it")
        from mcap_ros2._dynamic import generate_dynamic

        try:
            table = generate_dynamic(info.type, info.definition)
            decoder = table[info.type]
        except Exception as exc:  # noqa: BLE001 (the vendored rosidl parser raises many kinds)
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise BagError(f"{self.path}: unknown message type {info.type} on topic {topic}: its definition "
                           f"cannot be parsed ({why})") from None
        self._decoders[topic] = decoder
        return decoder

    def decoded(self, topics: Iterable[str]) -> Iterator[tuple[BagMessage, Any]]:
        """(message, decoded object) of every message on ``topics``, in log-time order."""
        topics = list(topics)
        decoders = {t: self.decoder(t) for t in topics}
        for message in self.messages(topics):
            try:
                yield message, decoders[message.topic](message.data)
            except Exception as exc:  # noqa: BLE001 (a decoder's error on bad bytes is of any kind)
                raise BagError(f"{self.path}: a {self.topics[message.topic].type} message on {message.topic} "
                               f"at {message.log_time} ns cannot be decoded ({exc})") from None


def open_bag(path: Path | str) -> Bag:
    """Open a recording (bag directory or .mcap file); BagError if it cannot be read at all."""
    try:
        return Bag(path)
    except OSError as exc:
        raise BagError(f"cannot read {path}: {exc.strerror or exc}") from None


def message_class(type_name: str) -> type:
    """The installed rclpy message class of ``pkg/msg/Type``; BagError if it is not installed."""
    try:
        package, namespace, name = normalize_type(type_name).split("/")
        module = importlib.import_module(f"{package}.{namespace}")
        cls = getattr(module, name)
    except (UnknownMessageType, ImportError, AttributeError):
        raise BagError(f"unknown message type {type_name}: no such message is installed") from None
    return cls


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a decoded builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
