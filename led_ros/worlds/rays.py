"""Straight-line distances in a walled square arena with round cylinders, shared by the tasks.

The sensors' LaserScan ranges (``led_ros.bags.rollouts``' layout, the sim node) are the true
distance from the robot's centre along each beam to the first surface: a wall of the arena
[0, arena_size]^2, or a cylinder.  The network inputs do not depend on them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ray_distances"]


def ray_distances(x: float, y: float, directions: np.ndarray, arena_size: float, centres: np.ndarray,
                  radii: np.ndarray) -> np.ndarray:
    """(D,) distance from (x, y) along each direction (rad, world frame) to the first wall or cylinder.

    ``centres`` (C, 2) and ``radii`` (C,) are the cylinders; one the point lies inside is ignored.
    """
    dx, dy = np.cos(directions), np.sin(directions)
    with np.errstate(divide="ignore", invalid="ignore"):
        to_x = np.where(dx > 0, (arena_size - x) / dx, np.where(dx < 0, -x / dx, np.inf))
        to_y = np.where(dy > 0, (arena_size - y) / dy, np.where(dy < 0, -y / dy, np.inf))
    best = np.minimum(to_x, to_y)
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(centres) == 0:
        return best
    # All beams against all cylinders at once, (D, C): the ray meets a circle at t = b - sqrt(b^2 - q).
    ox, oy = centres[:, 0] - x, centres[:, 1] - y
    outside = ox * ox + oy * oy - np.asarray(radii, dtype=float) ** 2  # > 0: the point is outside
    along = dx[:, None] * ox + dy[:, None] * oy  # distance to the point of the ray nearest the centre
    disc = along * along - outside
    hit = (disc >= 0) & (along > 0) & (outside > 0)
    t = np.where(hit, along - np.sqrt(np.where(hit, disc, 0.0)), np.inf)
    return np.minimum(best, t.min(axis=1))
