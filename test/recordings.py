"""Recordings the tests make: a controller's rollout recorded, or a real recording written again changed.

``record_controller`` runs a controller on trials with an engine and writes the episodes as the node
graph would have recorded them (``led_ros.bags.rollouts``).

``rerecord`` reads a recording (``led_ros.bags.reader``) and writes its messages, topics, QoS and
times into a new one with ``BagWriter``: with every header stamp 0 (a driver that stamps
nothing), or stopped without finishing (an interrupted recording: no footer, no metadata.yaml).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from led_ros.core.network import NetworkShape

__all__ = ["record_controller", "rerecord"]


def record_controller(target: Path | str, task: str, world: Any, trials: Any, params: np.ndarray | None,
                      shape: NetworkShape, *, trial_seed: int, first: int = 0, protocol: str = "random",
                      engine: str = "fast", force: bool = False, namespace: str = "/") -> Path:
    """Run a controller (``params`` None: the demonstrator) on ``trials`` with an engine and record it."""
    from led_ros.bags.rollouts import episodes_from_pymunk, episodes_from_rollout, write_episodes
    from led_ros.bags.writer import check_target
    from led_ros.tasks import get_task

    check_target(target, force)
    spec = get_task(task)
    if engine == "fast":
        rollout = spec.fast_engine(world, shape).rollout(params, trials)
        episodes = episodes_from_rollout(world, trials, rollout, params, shape, first)
    else:
        from led_ros.engines.pymunk_common import make_policy

        slow = spec.pymunk_engine_class()(world)
        policy = make_policy(params, shape)
        runs = [slow.run_episode(policy, trials, k) for k in range(len(trials))]
        episodes = episodes_from_pymunk(world, trials, runs, params, shape, first)
    return write_episodes(target, task, world, episodes, trial_seed=trial_seed, protocol=protocol,
                          namespace=namespace, force=force)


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
