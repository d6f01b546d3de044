"""Exploration on the ROS graph: its observation is the IR ring's LaserScan (``messages.IRRingLayout``),
and the demonstrator node runs the paper's demonstrator."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from led_ros.tasks.exploration.world import ExplorationConfig, demonstrator_speeds

__all__ = ["demonstrator_policy"]


def demonstrator_policy(world: ExplorationConfig) -> Callable[[np.ndarray], tuple[float, float]]:
    """The paper's Braitenberg demonstrator, IR readings -> wheel speeds (m/s)."""
    left = np.array(world.demonstrator_left_sensors, dtype=np.int64)
    right = np.array(world.demonstrator_right_sensors, dtype=np.int64)
    threshold, vmax = float(world.demonstrator_active_threshold), float(world.max_wheel_speed)

    def policy(ir: np.ndarray) -> tuple[float, float]:
        return demonstrator_speeds(ir, left, right, threshold, vmax)

    return policy
