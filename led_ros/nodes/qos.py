"""The graph's QoS as rclpy profiles (from ``led_ros.messages``' TopicQos), and the event
callbacks of the per-step endpoints."""

from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from led_ros import messages as m

__all__ = ["CLOCK", "LATCHED", "STREAM", "TF", "fast_publisher_events", "fast_subscription_events", "profile"]


def profile(qos: m.TopicQos) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=qos.depth,
                      reliability=ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local else DurabilityPolicy.VOLATILE)


STREAM, LATCHED, CLOCK, TF = (profile(m.QOS_STREAM), profile(m.QOS_LATCHED), profile(m.QOS_CLOCK),
                              profile(m.QOS_TF))


def fast_publisher_events() -> PublisherEventCallbacks:
    """No QoS event handlers, for the per-step publishers (ir, odom, tf, /clock, cmd_vel, teaching_input).

    By default rclpy gives every publisher and subscription handlers that log an incompatible QoS
    or type, and the executor rebuilds its wait set with each of them before every callback; on the
    per-step topics that costs a large share of a lockstep step.  ``ros2 topic info -v`` still shows
    every endpoint's QoS.  The low-rate topics (markers, episode/result) keep the handlers.
    """
    return PublisherEventCallbacks(use_default_callbacks=False)


def fast_subscription_events() -> SubscriptionEventCallbacks:
    """No QoS event handlers, for the per-step subscriptions (see ``fast_publisher_events``)."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)
