"""Positioning on the ROS graph: the 32 inputs as three LaserScans of one stamp.

``ir``: the 8 IR groups; ``camera/red`` and ``camera/blue``: the 12 camera sectors' coverage by
each colour.  The arena draws red (cylinder 0) and blue (cylinder 1) in their colours and radii.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from builtin_interfaces.msg import Time
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import MarkerArray

from led_ros import messages as m
from led_ros.tasks.positioning.world import PositioningConfig, demonstrator_speeds
from led_ros.worlds.ir import WALL

__all__ = ["TOPIC_CAMERA_BLUE", "TOPIC_CAMERA_RED", "PositioningLayout", "demonstrator_policy"]

TOPIC_CAMERA_RED = "camera/red"  # red in the 12 camera sectors
TOPIC_CAMERA_BLUE = "camera/blue"
_COLOURS = {"red": (0.85, 0.1, 0.1), "blue": (0.1, 0.2, 0.85)}


class PositioningLayout(m.ObservationLayout):
    def __init__(self, world: PositioningConfig) -> None:
        super().__init__(world)
        step = 360.0 / world.n_ir
        groups = [world.ir_first_angle_deg + (g * world.ir_group_size + (world.ir_group_size - 1) / 2) * step
                  for g in range(world.n_groups)]
        sectors = [world.camera_first_sector_centre_deg + 360.0 / world.camera_sectors * j
                   for j in range(world.camera_sectors)]
        reach = world.camera_range if world.camera_range > 0 else math.inf
        g, s = world.n_groups, world.camera_sectors
        self.scans = [
            (m.TOPIC_IR, m.scan_layout(groups, world.robot_radius + world.ir.range_m(WALL), world.dt), slice(0, g)),
            (TOPIC_CAMERA_RED, m.scan_layout(sectors, reach, world.dt), slice(g, g + s)),
            (TOPIC_CAMERA_BLUE, m.scan_layout(sectors, reach, world.dt), slice(g + s, g + 2 * s)),
        ]

    def cylinder_radii(self, cylinders: np.ndarray) -> list[float]:
        return [float(self.world.red_radius), float(self.world.blue_radius)]

    def scan_ranges(self, topic: str, inputs: np.ndarray, x: float, y: float, cylinders: np.ndarray,
                    radii: list[float]) -> np.ndarray:
        """A camera sector's range: the distance to the surface of its colour's cylinder where the
        sector sees it (its input > 0), else +Inf."""
        k = 0 if topic == TOPIC_CAMERA_RED else 1
        gap = float(np.hypot(*(np.asarray(cylinders[k], dtype=float) - (x, y)))) - radii[k]
        return np.where(inputs > 0, gap, np.inf)

    def markers(self, cylinders: np.ndarray, stamp: Time) -> MarkerArray:
        out = m.arena_markers(self.world.arena_size, cylinders, self.world.red_radius, stamp)
        red, blue = out.markers[2], out.markers[3]  # DELETEALL, walls, red (id 0), blue (id 1)
        red.color = ColorRGBA(r=_COLOURS["red"][0], g=_COLOURS["red"][1], b=_COLOURS["red"][2], a=1.0)
        blue.color = ColorRGBA(r=_COLOURS["blue"][0], g=_COLOURS["blue"][1], b=_COLOURS["blue"][2], a=1.0)
        blue.scale.x = blue.scale.y = 2.0 * float(self.world.blue_radius)
        return out


def demonstrator_policy(world: PositioningConfig) -> Callable[[np.ndarray, np.ndarray], tuple[float, float]]:
    """The paper's exact-state demonstrator: (pose, cylinders' centres) -> wheel speeds (m/s)."""
    rule = world.demonstrator_rule

    def policy(pose: np.ndarray, cylinders: np.ndarray) -> tuple[float, float]:
        (rx, ry), (bx, by) = cylinders
        return demonstrator_speeds(float(pose[0]), float(pose[1]), float(pose[2]), float(rx), float(ry),
                                   float(bx), float(by), rule)

    return policy
