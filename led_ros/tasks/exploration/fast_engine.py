"""The fast exploration engine: the shared Khepera arena engine with the cell-visit fitness and the
paper's demonstrator as its hooks (``led_ros.engines.khepera``).

Fitness is the number of 10 x 10 cm cells visited, the start cell included.  The scalar kernels
keep a visited flag per cell and the count in the last slot; the lanes keep one bit per cell, in
64-bit words, and count the bits at the end.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from led_ros.engines import khepera
from led_ros.engines.khepera import KheperaFastEngine, Rollout, TaskKernels
from led_ros.engines.lanes import serial_and_parallel
from led_ros.tasks.exploration.world import ExplorationConfig, cell_index, demonstrator_speeds

__all__ = ["FastExplorationEngine", "Rollout"]


class _Task(NamedTuple):
    """Exploration's numbers, as the hooks read them."""

    arena: float
    cells: int
    demo_left: np.ndarray  # (2,) int64
    demo_right: np.ndarray
    demo_threshold: float


@numba.njit(cache=True, inline="always")
def _demonstrate(tp, ir, vmax):
    return demonstrator_speeds(ir, tp.demo_left, tp.demo_right, tp.demo_threshold, vmax)


@numba.njit(cache=True, inline="always")
def _fitness_start(tp, x, y):
    visited = np.zeros(tp.cells * tp.cells + 1, dtype=np.int64)  # a flag per cell, then the count
    visited[cell_index(x, y, tp.arena, tp.cells)] = 1
    visited[-1] = 1
    return visited


@numba.njit(cache=True, inline="always")
def _fitness_step(tp, visited, ir, v_l, v_r, x, y):
    cell = cell_index(x, y, tp.arena, tp.cells)
    if not visited[cell]:
        visited[cell] = 1
        visited[-1] += 1


@numba.njit(cache=True, inline="always")
def _fitness_end(tp, visited, steps):
    return float(visited[-1])


@numba.njit(cache=True, inline="always")
def _lanes_start(tp, x, y, count):
    """(visited bits (words, count), scratch for each lane's cell), the start cells visited."""
    state = (np.zeros(((tp.cells * tp.cells + 63) // 64, count), dtype=np.uint64), np.empty(count, dtype=np.int64))
    _visit(tp, state, x, y, count)
    return state


@numba.njit(cache=True, inline="always")
def _lanes_step(tp, state, ir, v_l, v_r, x, y, count):
    _visit(tp, state, x, y, count)


@numba.njit(cache=True, inline="always")
def _visit(tp, state, x, y, count):
    """Each lane's cell joins its visited set: a bit set in every word, branch-free."""
    bits, cell = state
    one = np.uint64(1)
    for j in range(count):
        cell[j] = cell_index(x[j], y[j], tp.arena, tp.cells)
    for wd in range(bits.shape[0]):
        for j in range(count):
            hit = (cell[j] >> 6) == wd
            bits[wd, j] |= (one << np.uint64(cell[j] & 63)) if hit else np.uint64(0)


@numba.njit(cache=True, inline="always")
def _lanes_end(tp, state, lane, steps):
    bits = state[0]
    one = np.uint64(1)
    n_visited = 0
    for wd in range(bits.shape[0]):
        b = bits[wd, lane]
        while b:
            b &= b - one
            n_visited += 1
    return float(n_visited)


# The task's kernels: the shared ones with the hooks above bound in (compiled and cached here).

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


class FastExplorationEngine(KheperaFastEngine):
    """Batched, compiled evaluation and demonstration learning for the exploration task
    (``KheperaFastEngine``); its fitness is cells visited."""

    kernels = TaskKernels(*serial_and_parallel(_evaluate_lanes), _evaluate_episodes, _learn_trials, _record_trials,
                          _step_robots, _fitness_start)
    task_name = "exploration"

    @staticmethod
    def task_params(config: ExplorationConfig) -> _Task:
        return _Task(arena=float(config.arena_size), cells=int(config.grid_cells),
                     demo_left=np.array(config.demonstrator_left_sensors, dtype=np.int64),
                     demo_right=np.array(config.demonstrator_right_sensors, dtype=np.int64),
                     demo_threshold=float(config.demonstrator_active_threshold))
