"""Straight-line distances in a walled square arena with round cylinders, shared by the tasks.

The sensors' LaserScan ranges (``led_ros.bags.rollouts``' layout, the sim node) are the true
distance from the robot's centre along each beam to the first surface: a wall of the arena
[0, arena_size]^2, or a cylinder.  The network inputs do not depend on them.  The sim computes them
on every lockstep step, between a command and the observation it answers, so the loop is compiled:
numpy's per-call overhead on arrays of a few beams was most of the time.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike

__all__ = ["ray_distances"]


@numba.njit(cache=True)
def _ray_distances(x: float, y: float, directions: np.ndarray, arena_size: float, centres: np.ndarray,
                   radii: np.ndarray, out: np.ndarray) -> None:
    for k in range(directions.shape[0]):
        dx, dy = math.cos(directions[k]), math.sin(directions[k])
        best = math.inf
        if dx > 0:
            best = (arena_size - x) / dx
        elif dx < 0:
            best = -x / dx
        if dy > 0:
            best = min(best, (arena_size - y) / dy)
        elif dy < 0:
            best = min(best, -y / dy)
        for c in range(centres.shape[0]):
            # The ray meets the circle at t = b - sqrt(b^2 - q), b the distance along the ray to the
            # point nearest the centre, q > 0 when (x, y) is outside the circle.
            ox, oy = centres[c, 0] - x, centres[c, 1] - y
            outside = ox * ox + oy * oy - radii[c] * radii[c]
            along = dx * ox + dy * oy
            disc = along * along - outside
            if disc >= 0 and along > 0 and outside > 0:
                best = min(best, along - math.sqrt(disc))
        out[k] = best


def ray_distances(x: float, y: float, directions: ArrayLike, arena_size: float, centres: ArrayLike,
                  radii: ArrayLike) -> np.ndarray:
    """(D,) distance from (x, y) along each direction (rad, world frame) to the first wall or cylinder.

    ``centres`` (C, 2) and ``radii`` (C,) are the cylinders; one the point lies inside is ignored.
    """
    directions = np.asarray(directions, dtype=np.float64).reshape(-1)
    out = np.empty(directions.shape[0])
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    _ray_distances(float(x), float(y), directions, float(arena_size), centres, radii, out)
    return out
