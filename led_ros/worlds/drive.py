"""Differential-drive rules shared by every robot and engine.

A network's logistic output o in [0, 1] commands a wheel speed (2 o - 1) * v_max, so the teaching
input for a demonstrated speed v is (v / v_max + 1) / 2.  Motion is integrated with forward Euler,
heading after position, exactly as pymunk integrates a kinematic body, so both engines agree.
"""

from __future__ import annotations

import numba

__all__ = ["body_velocity", "output_to_speed", "speed_to_target"]


@numba.njit(cache=True, inline="always")
def body_velocity(v_left: float, v_right: float, axle: float) -> tuple[float, float]:
    """(forward speed m/s, yaw rate rad/s, counter-clockwise) of wheel speeds in m/s."""
    return 0.5 * (v_left + v_right), (v_right - v_left) / axle


@numba.njit(cache=True, inline="always")
def output_to_speed(output: float, v_max: float) -> float:
    """Wheel speed (m/s) commanded by a logistic output in [0, 1]."""
    return (2.0 * output - 1.0) * v_max


@numba.njit(cache=True, inline="always")
def speed_to_target(speed: float, v_max: float) -> float:
    """Teaching input in [0, 1] for a wheel speed (m/s); the inverse of ``output_to_speed``."""
    return 0.5 * (speed / v_max + 1.0)
