"""Behavioural measures of trained controllers (ROS-free).

Lateralisation (the paper's Table 1, "turns in the preferred direction").  The paper does not say
how it counts.  Its values run from 100 (E robots that always avoid to the same side) down to about
1 (D and E&D robots with no preference), so we report the index

    100 * |left - right| / (left + right)

over obstacle-avoidance turns.  A turn is a maximal run of steps in which some IR sensor reads
above ``active`` (the robot is near something), whose net heading change exceeds ``min_turn``
radians; its sign (counter-clockwise positive) says left or right.  Runs that barely turn (passing
alongside a wall) are not avoidance manoeuvres and are not counted.

Action difference (the paper's Figure 6).  The mean, over every step that was run, of the summed
squared difference between the wheel speeds the robot applied and those the demonstrator would
apply in the same state, normalised to [0, 1]: each wheel's difference is divided by its largest
possible value, 2 v_max, and the sum over the two wheels by 2.  The demonstrator itself scores 0.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Lateralisation", "action_difference", "lateralisation"]


class Lateralisation(NamedTuple):
    index: float  # type: ignore[assignment]  # (shadows tuple.index) 100 |L - R| / (L + R); NaN when no turn
    left: int
    right: int


def lateralisation(poses: np.ndarray, ir: np.ndarray, active: float = 0.3,
                   min_turn: float = np.radians(20.0)) -> Lateralisation:
    """Count avoidance turns in recorded episodes.

    poses: (T, N + 1, 3) x, y, unwrapped heading before each step and after the last;
    ir: (T, N, S) the readings at each step.
    """
    if poses.ndim != 3 or ir.ndim != 3 or poses.shape[:2] != (ir.shape[0], ir.shape[1] + 1):
        raise ValueError(f"poses {poses.shape} and ir {ir.shape} do not describe the same episodes")
    left = right = 0
    for heading, readings in zip(poses[:, :, 2], ir):
        near = np.concatenate([[False], readings.max(axis=1) > active, [False]])
        edges = np.flatnonzero(np.diff(near.astype(np.int8)))
        for start, stop in zip(edges[::2], edges[1::2]):
            # Steps start..stop-1 are near; the heading after the last of them is heading[stop].
            turn = heading[stop] - heading[start]
            if turn > min_turn:
                left += 1
            elif turn < -min_turn:
                right += 1
    total = left + right
    index = 100.0 * abs(left - right) / total if total else float("nan")
    return Lateralisation(index, left, right)


def action_difference(speeds: np.ndarray, teaching: np.ndarray, v_max: float) -> float:
    """Normalised mean squared wheel-speed difference from the demonstrator, in [0, 1].

    speeds, teaching: (..., 2) wheel speeds in m/s; rows that are NaN (steps after a trial ended)
    are left out.
    """
    if speeds.shape != teaching.shape or speeds.shape[-1] != 2:
        raise ValueError(f"speeds {speeds.shape} and teaching {teaching.shape} must both be (..., 2)")
    diff = ((speeds - teaching) / (2.0 * v_max)).reshape(-1, 2)
    diff = diff[~np.isnan(diff).any(axis=1)]
    if not len(diff):
        raise ValueError("no steps to compare")
    return float(np.mean(np.sum(diff**2, axis=1) / 2.0))
