"""Differential-drive rules shared by every robot and engine.

A network's logistic output o in [0, 1] commands a wheel speed (2 o - 1) * v_max, so the teaching
input for a demonstrated speed v is (v / v_max + 1) / 2.  Motion is integrated with forward Euler,
heading after position, exactly as pymunk integrates a kinematic body, so both engines agree.
"""

from __future__ import annotations

import numba
import numpy as np

from led_ros.worlds.noise import noise_uniform

__all__ = ["body_velocity", "euler_move", "output_to_speed", "speed_to_target"]


@numba.njit(cache=True, inline="always")
def body_velocity(v_left: float, v_right: float, axle: float) -> tuple[float, float]:
    """(forward speed m/s, yaw rate rad/s, counter-clockwise) of wheel speeds in m/s."""
    return 0.5 * (v_left + v_right), (v_right - v_left) / axle


@numba.njit(cache=True, inline="always", error_model="numpy")
def euler_move(x: float, y: float, th: float, c: float, s: float, v_l: float, v_r: float, axle: float, dt: float,
               motor_noise: float, vmax: float, key: np.uint64, step: int,
               channel: int) -> tuple[float, float, float, float, float]:
    """One control period from pose (x, y, th), whose heading has cosine c and sine s, at wheel
    speeds (v_l, v_r) m/s plus motor noise (uniform, ``motor_noise`` x vmax, on noise channels
    ``channel`` and ``channel + 1``): (x, y, th, v_l, v_r) proposed, with the speeds as applied.
    Whether the move stands is the task's rule (an overlap undoes it, the turn kept)."""
    if motor_noise > 0.0:
        v_l += motor_noise * vmax * noise_uniform(key, step, channel)
        v_r += motor_noise * vmax * noise_uniform(key, step, channel + 1)
    v, omega = body_velocity(v_l, v_r, axle)
    return x + v * c * dt, y + v * s * dt, th + omega * dt, v_l, v_r


@numba.njit(cache=True, inline="always")
def output_to_speed(output: float, v_max: float) -> float:
    """Wheel speed (m/s) commanded by a logistic output in [0, 1]."""
    return (2.0 * output - 1.0) * v_max


@numba.njit(cache=True, inline="always")
def speed_to_target(speed: float, v_max: float) -> float:
    """Teaching input in [0, 1] for a wheel speed (m/s); the inverse of ``output_to_speed``."""
    return 0.5 * (speed / v_max + 1.0)
