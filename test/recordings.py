"""Recordings the tests derive from real ones: a recording's messages written again, one thing changed.

``rerecord`` reads a recording (``led_ros.bags.reader``) and writes its messages, topics, QoS and
times into a new one with ``BagWriter``: with every header stamp 0 (a driver that stamps
nothing), or stopped without finishing (an interrupted recording: no footer, no metadata.yaml).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["rerecord"]


def rerecord(source: Path, target: Path, *, zero_stamps: bool = False, finished: bool = True) -> Path:
    """``source``'s messages recorded again into ``target`` (in chunks of 4 kB); returns ``target``.

    ``zero_stamps``: every message with a ``header`` gets the stamp 0 (its log time is kept).
    ``finished`` False: the writer is abandoned at the end, as an interrupted recording is.
    """
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message

    from led_ros.bags.reader import message_class, open_bag
    from led_ros.bags.writer import BagWriter

    bag = open_bag(source)
    writer = BagWriter(target, chunk_size=4096)
    classes = {}
    for topic, info in bag.topics.items():
        writer.add_topic(topic, info.type, info.qos, info.type_hash)
        classes[topic] = message_class(info.type)
    for message in bag.messages():
        data = message.data
        if zero_stamps and "header" in classes[message.topic].get_fields_and_field_types():
            msg = deserialize_message(data, classes[message.topic])
            msg.header.stamp = Time()
            data = serialize_message(msg)
        writer.write(message.topic, data, message.log_time, message.publish_time)
    if finished:
        writer.close()
    else:
        writer.abandon()
    return target
