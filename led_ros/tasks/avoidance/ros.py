"""Avoidance on the ROS graph: its observation is the IR ring's LaserScan (``messages.IRRingLayout``),
and the demonstrator node runs the Braitenberg avoider."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from led_ros.tasks.avoidance.world import AvoidanceConfig, demonstrator_speeds

__all__ = ["demonstrator_policy"]


def demonstrator_policy(world: AvoidanceConfig) -> Callable[[np.ndarray], tuple[float, float]]:
    """The Braitenberg avoider, IR readings -> wheel speeds (m/s)."""
    left = np.array(world.demonstrator_left_sensors, dtype=np.int64)
    right = np.array(world.demonstrator_right_sensors, dtype=np.int64)
    gain, threshold = float(world.demonstrator_gain), float(world.demonstrator_active_threshold)
    vmax = float(world.max_wheel_speed)

    def policy(ir: np.ndarray) -> tuple[float, float]:
        return demonstrator_speeds(ir, left, right, gain, threshold, vmax)

    return policy
