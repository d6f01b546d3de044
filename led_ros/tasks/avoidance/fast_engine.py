"""The fast avoidance engine: the shared Khepera arena engine with Floreano & Mondada's fitness and
the Braitenberg demonstrator as its hooks (``led_ros.engines.khepera``).

Every kernel adds the same per-step term (``step_fitness``) in step order and divides by the
number of steps, so the lanes equal the scalar kernel bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from led_ros.engines import khepera
from led_ros.engines.khepera import KheperaFastEngine, Rollout, TaskKernels
from led_ros.engines.lanes import serial_and_parallel
from led_ros.tasks.avoidance.world import AvoidanceConfig, demonstrator_speeds, step_fitness

__all__ = ["FastAvoidanceEngine", "Rollout"]


class _Task(NamedTuple):
    """Avoidance's numbers, as the hooks read them."""

    vmax: float
    signed: bool
    demo_left: np.ndarray  # int64 sensor indices
    demo_right: np.ndarray
    demo_gain: float
    demo_threshold: float


@numba.njit(cache=True, inline="always")
def _demonstrate(tp, ir, vmax):
    return demonstrator_speeds(ir, tp.demo_left, tp.demo_right, tp.demo_gain, tp.demo_threshold, vmax)


@numba.njit(cache=True, inline="always")
def _fitness_start(tp, x, y):
    return np.zeros(1)  # the sum of the steps' terms


@numba.njit(cache=True, inline="always")
def _fitness_step(tp, total, ir, v_l, v_r, x, y):
    ir_max = 0.0
    for i in range(ir.shape[0]):
        ir_max = max(ir_max, ir[i])
    total[0] += step_fitness(v_l, v_r, ir_max, tp.vmax, tp.signed)


@numba.njit(cache=True, inline="always")
def _fitness_end(tp, total, steps):
    return total[0] / steps


@numba.njit(cache=True, inline="always")
def _lanes_start(tp, x, y, count):
    return np.zeros(count)


@numba.njit(cache=True, inline="always")
def _lanes_step(tp, total, ir, v_l, v_r, x, y, count):
    for j in range(count):
        ir_max = 0.0
        for i in range(ir.shape[0]):
            ir_max = max(ir_max, ir[i, j])
        total[j] += step_fitness(v_l[j], v_r[j], ir_max, tp.vmax, tp.signed)


@numba.njit(cache=True, inline="always")
def _lanes_end(tp, total, lane, steps):
    return total[lane] / steps


# The task's kernels: the shared ones with the hooks above bound in (see led_ros.engines.khepera
# for why error_model="numpy").

@numba.njit(cache=True, error_model="numpy")
def _run_lanes(w, tp, params, n_hidden, cyl, start, keys, first, count, fitness):
    khepera.run_lanes(w, tp, params, n_hidden, cyl, start, keys, first, count, fitness, _lanes_start, _lanes_step,
                      _lanes_end)


# compiled by a call below: mutmut must not wrap it
def _evaluate_lanes(w, tp, params, n_hidden, cyl, start, keys, fitness, block):  # pragma: no mutate block
    khepera.evaluate_lanes(w, tp, params, n_hidden, cyl, start, keys, fitness, block, _run_lanes)


@numba.njit(cache=True, error_model="numpy")
def _evaluate_episodes(w, tp, params, n_hidden, driver, cyl, start, keys, fitness):
    khepera.evaluate_episodes(w, tp, params, n_hidden, driver, cyl, start, keys, fitness, _demonstrate,
                              _fitness_start, _fitness_step, _fitness_end)


@numba.njit(cache=True, error_model="numpy")
def _learn_trials(w, tp, params, n_hidden, driver, learn, lr, cyl, start, keys, grads, fitness, errors):
    khepera.learn_trials(w, tp, params, n_hidden, driver, learn, lr, cyl, start, keys, grads, fitness, errors,
                         _demonstrate, _fitness_start, _fitness_step, _fitness_end)


@numba.njit(cache=True, error_model="numpy")
def _record_trials(w, tp, params, n_hidden, driver, cyl, start, keys, rec_ir, rec_speeds, rec_teach, rec_pose,
                   fitness):
    khepera.record_trials(w, tp, params, n_hidden, driver, cyl, start, keys, rec_ir, rec_speeds, rec_teach,
                          rec_pose, fitness, _demonstrate, _fitness_start, _fitness_step, _fitness_end)


@numba.njit(cache=True, error_model="numpy")
def _step_robots(w, tp, starting, speeds, cyl, start, keys, pose, steps, fstate, inputs, fitness, demo, touched):
    khepera.step_robots(w, tp, starting, speeds, cyl, start, keys, pose, steps, fstate, inputs, fitness, demo,
                        touched, _demonstrate, _fitness_start, _fitness_step, _fitness_end)


class FastAvoidanceEngine(KheperaFastEngine):
    """Batched, compiled evaluation and demonstration learning for the avoidance task
    (``KheperaFastEngine``); its fitness is Floreano & Mondada's, averaged over the steps."""

    kernels = TaskKernels(*serial_and_parallel(_evaluate_lanes), _evaluate_episodes, _learn_trials, _record_trials,
                          _step_robots, _fitness_start)
    task_name = "avoidance"

    @staticmethod
    def task_params(config: AvoidanceConfig) -> _Task:
        return _Task(vmax=float(config.max_wheel_speed), signed=config.signed_speed,
                     demo_left=np.array(config.demonstrator_left_sensors, dtype=np.int64),
                     demo_right=np.array(config.demonstrator_right_sensors, dtype=np.int64),
                     demo_gain=float(config.demonstrator_gain),
                     demo_threshold=float(config.demonstrator_active_threshold))
