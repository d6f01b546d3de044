"""The fast engine of a Khepera in a walled square arena with round cylinders, for any such task.

One call runs every (sample, trial) episode to the end with numba, no Python per step.  Geometry is
closed-form: the arena walls are the lines x = 0, x = L, y = 0, y = L and cylinders are circles, so
the nearest-point distance and direction of each object are a subtraction and a square root.
Objects beyond IR range are skipped before any trigonometry, and the heading's cosine and sine are
computed once per step and rotated to each sensor with precomputed offsets.

The same episode kernel (``episode``) also drives learning: with the demonstrator at the wheels and
per-pattern backprop it is offline demonstration learning; with the learner at the wheels it is
online demonstration learning (the demonstrator's action at the learner's pose is the teaching
input); with batch accumulation it gives E&D's weight change w.  ``run_lanes`` runs a generation's
network episodes side by side instead, as the lanes of a batched kernel (``led_ros.engines.lanes``):
robots innermost, so LLVM vectorises each stage of a step, and the same operations in the same
order, so its fitnesses are the episode kernel's to the bit.  ``step_robots`` cuts the episode at
every control period, the wheel speeds given from outside, for a step API (``led_ros.engines.robots``):
it shares ``read_ir``, ``move`` and the hooks with ``episode``.

What makes a task is its demonstrator and its fitness, given to the kernels as compiled functions,
the *hooks*.  A task module compiles its own kernels (``TaskKernels``) as thin cached functions
that call the ones here with its hooks (six wrappers of a few lines, the same in every task: a
cached kernel that took the hooks as arguments would miss numba's cache in every process, and a
factory's closures are not cached at all); everything here is inlined into them, so each task gets
machine code of its own, cached on disk like any other kernel.  They must be compiled with
``error_model="numpy"``: the inlined code takes the caller's error model, and the default one
checks every division for zero, which stops LLVM vectorising the lanes (measured 18.6 -> 13.6 M
robot-steps/s).  The hooks, for a task parameter
tuple ``tp`` (the task's own numbers, ``KheperaFastEngine.task_params``):

* ``demonstrate(tp, ir, vmax) -> (left, right)``: the demonstrator's wheel speeds (m/s) at IR
  readings ``ir`` (S,).
* ``fitness_start(tp, x, y) -> state`` at the start pose; ``fitness_step(tp, state, ir, v_l, v_r,
  x, y)`` after each move, with the step's readings, the speeds applied (m/s) and the new position;
  ``fitness_end(tp, state, steps) -> float`` the trial's fitness.
* ``lanes_start(tp, x, y, count) -> state``, ``lanes_step(tp, state, ir, v_l, v_r, x, y, count)``
  and ``lanes_end(tp, state, lane, steps) -> float``: the same over ``count`` lanes, where ``ir`` is
  (S, count) and the rest (count,) arrays.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba
import numpy as np

from led_ros.core.netkernels import (
    DRIVER_DEMONSTRATOR,
    DRIVER_NETWORK,
    LEARN_BATCH,
    LEARN_NONE,
    LEARN_ONLINE,
    add_delta_rule,
    forward_into,
)
from led_ros.core.network import NetworkShape
from led_ros.core.patterns import Driver, LearnResult
from led_ros.core.vmath import cos_sin
from led_ros.engines.lanes import (
    BLOCK,
    check_exponents,
    compact,
    hidden_preactivations,
    lane_weights,
    logistic_at,
    output_preactivations,
    power,
    table_strengths,
    zero_input_outputs,
)
from led_ros.engines.robots import Robots
from led_ros.worlds.arena import KheperaArenaConfig, Trials
from led_ros.worlds.drive import body_velocity, euler_move, output_to_speed, speed_to_target
from led_ros.worlds.ir import CYLINDER, WALL, ir_contribution
from led_ros.worlds.noise import noise_uniform

__all__ = ["KheperaFastEngine", "Rollout", "TaskKernels", "World", "episode", "evaluate_episodes",
           "evaluate_lanes", "learn_trials", "move", "record_trials", "run_lanes", "step_robots"]


class World(NamedTuple):
    """The arena as the kernels see it: plain arrays and scalars."""

    table: np.ndarray  # (2, n) IR strengths, see IRModel.strength_table
    table_step: float  # m
    sensor_cos: np.ndarray  # (S,) cos of each sensor's offset from the heading
    sensor_sin: np.ndarray
    wall_exp: int
    cyl_exp: int
    wall_range: float  # m of body distance
    cyl_range: float
    arena: float
    robot_r: float
    cyl_r: float
    axle: float
    vmax: float
    dt: float
    steps: int
    sensor_noise: float
    motor_noise: float


class Rollout(NamedTuple):
    """Everything that happened in a set of recorded episodes (T trials of N steps).

    ir: (T, N, S) the network's inputs; speeds: (T, N, 2) wheel speeds applied, m/s;
    teaching: (T, N, 2) the demonstrator's wheel speeds at the same state, m/s;
    poses: (T, N + 1, 3) x, y, heading before each step and after the last; fitness: (T,).
    """

    ir: np.ndarray
    speeds: np.ndarray
    teaching: np.ndarray
    poses: np.ndarray
    fitness: np.ndarray


class TaskKernels(NamedTuple):
    """A task's compiled kernels: the functions of this module with the task's hooks bound in.

    ``evaluate_serial`` and ``evaluate_parallel`` are ``evaluate_lanes`` compiled both ways
    (``led_ros.engines.lanes.serial_and_parallel``).
    """

    evaluate_serial: Any
    evaluate_parallel: Any
    evaluate_episodes: Any
    learn_trials: Any
    record_trials: Any
    step_robots: Any
    fitness_start: Any  # the hook itself, called once from Python to size a robot's fitness state


@numba.njit(cache=True, inline="always", error_model="numpy")
def read_ir(w: World, x: float, y: float, c: float, s: float, cyl: np.ndarray, key: np.uint64,
            step: int, ir: np.ndarray, ux: np.ndarray, uy: np.ndarray) -> None:
    """Write the S readings at pose (x, y) with heading cosine c and sine s into ``ir``.

    ``ux``, ``uy`` (S,) are scratch for the sensors' axes, rotated once per step.
    """
    n = ir.shape[0]
    for i in range(n):
        ir[i] = 0.0
        ux[i] = c * w.sensor_cos[i] - s * w.sensor_sin[i]
        uy[i] = s * w.sensor_cos[i] + c * w.sensor_sin[i]
    # Walls, each as (body distance, outward normal); the normal is the direction to the wall.
    for wall in range(4):
        if wall == 0:
            d, nx, ny = x - w.robot_r, -1.0, 0.0
        elif wall == 1:
            d, nx, ny = w.arena - x - w.robot_r, 1.0, 0.0
        elif wall == 2:
            d, nx, ny = y - w.robot_r, 0.0, -1.0
        else:
            d, nx, ny = w.arena - y - w.robot_r, 0.0, 1.0
        if d >= w.wall_range:
            continue
        for i in range(n):
            ir[i] += ir_contribution(w.table, w.table_step, WALL, d, ux[i] * nx + uy[i] * ny, w.wall_exp)
    reach = w.robot_r + w.cyl_r + w.cyl_range
    for k in range(cyl.shape[0]):
        dx = cyl[k, 0] - x
        dy = cyl[k, 1] - y
        dist2 = dx * dx + dy * dy
        if dist2 >= reach * reach:
            continue
        dist = math.sqrt(dist2)
        d = dist - w.robot_r - w.cyl_r
        for i in range(n):
            ir[i] += ir_contribution(w.table, w.table_step, CYLINDER, d, (ux[i] * dx + uy[i] * dy) / dist, w.cyl_exp)
    for i in range(n):
        v = ir[i]
        if w.sensor_noise > 0.0:
            v += w.sensor_noise * noise_uniform(key, step, i)
        ir[i] = min(max(v, 0.0), 1.0)


@numba.njit(cache=True, inline="always")
def overlaps(w: World, x: float, y: float, cyl: np.ndarray) -> bool:
    """Whether a robot centred at (x, y) overlaps a wall or a cylinder."""
    r = w.robot_r
    if x < r or y < r or x > w.arena - r or y > w.arena - r:
        return True
    limit = (r + w.cyl_r) * (r + w.cyl_r)
    for k in range(cyl.shape[0]):
        dx = cyl[k, 0] - x
        dy = cyl[k, 1] - y
        if dx * dx + dy * dy < limit:
            return True
    return False


@numba.njit(cache=True, inline="always", error_model="numpy")
def move(w: World, x: float, y: float, th: float, c: float, s: float, v_l: float, v_r: float, cyl: np.ndarray,
         key: np.uint64, step: int) -> tuple[float, float, float, float, float]:
    """One control period at wheel speeds (v_l, v_r) m/s from pose (x, y, th), whose heading has
    cosine c and sine s: (x, y, th, v_l, v_r) after it, with the speeds as applied (motor noise).

    The authors' rule: a move that would overlap is undone; the turn is kept.
    """
    nx, ny, th, v_l, v_r = euler_move(x, y, th, c, s, v_l, v_r, w.axle, w.dt, w.motor_noise, w.vmax, key, step,
                                      w.sensor_cos.shape[0])  # the motor channels follow the sensors'
    if not overlaps(w, nx, ny, cyl):
        x, y = nx, ny
    return x, y, th, v_l, v_r


@numba.njit(inline="always", error_model="numpy")
def episode(w, tp, params, n_hidden, driver, learn, lr, grad, cyl, start, key, rec_ir, rec_speeds,
            rec_teach, rec_pose, demonstrate, fitness_start, fitness_step, fitness_end):
    """Run one episode; return (fitness, summed squared teaching error).

    ``learn`` ONLINE updates ``params`` in place after every step; BATCH adds each step's weight
    change to ``grad``.  The rec_* arrays are filled when they have room for the episode (pass
    zero-length arrays not to record).
    """
    n_sens = w.sensor_cos.shape[0]
    ir = np.empty(n_sens)
    ux = np.empty(n_sens)
    uy = np.empty(n_sens)
    hidden = np.empty(n_hidden)
    out = np.empty(2)
    nonzero = np.empty(n_sens, dtype=np.int64)
    target = np.empty(2)
    d_out = np.empty(2)
    d_hid = np.empty(n_hidden)
    record = rec_pose.shape[0] > w.steps
    x, y, th = start[0], start[1], start[2]
    state = fitness_start(tp, x, y)
    sq_error = 0.0
    for t in range(w.steps):
        c, s = cos_sin(th)
        read_ir(w, x, y, c, s, cyl, key, t, ir, ux, uy)
        if driver == DRIVER_DEMONSTRATOR or learn != LEARN_NONE or record:
            demo_l, demo_r = demonstrate(tp, ir, w.vmax)
        else:
            demo_l, demo_r = 0.0, 0.0
        # Written out here rather than shared with the other engine: as a common inlined function
        # this block measured 8.2 -> 3.9 M robot-steps/s (numba does not optimise it as well).
        if driver == DRIVER_NETWORK or learn != LEARN_NONE:
            forward_into(params, ir, hidden, out, nonzero)
        if driver == DRIVER_NETWORK:
            v_l = output_to_speed(out[0], w.vmax)
            v_r = output_to_speed(out[1], w.vmax)
        else:
            v_l, v_r = demo_l, demo_r
        if learn != LEARN_NONE:
            target[0] = speed_to_target(demo_l, w.vmax)
            target[1] = speed_to_target(demo_r, w.vmax)
            dest = params if learn == LEARN_ONLINE else grad
            sq_error += add_delta_rule(params, ir, hidden, out, target, lr, dest, d_out, d_hid)
        if record:
            rec_pose[t, 0], rec_pose[t, 1], rec_pose[t, 2] = x, y, th
            for i in range(n_sens):
                rec_ir[t, i] = ir[i]
            rec_teach[t, 0], rec_teach[t, 1] = demo_l, demo_r
        x, y, th, v_l, v_r = move(w, x, y, th, c, s, v_l, v_r, cyl, key, t)
        if record:
            rec_speeds[t, 0], rec_speeds[t, 1] = v_l, v_r
        fitness_step(tp, state, ir, v_l, v_r, x, y)
    if record:
        rec_pose[w.steps, 0], rec_pose[w.steps, 1], rec_pose[w.steps, 2] = x, y, th
    return fitness_end(tp, state, w.steps), sq_error


@numba.njit(inline="always", error_model="numpy")
def run_lanes(w, tp, params, n_hidden, cyl, start, keys, first, count, fitness, lanes_start, lanes_step,
              lanes_end):
    """Run the network episodes first .. first + count - 1 together, one lane each (see ``lanes``).

    Episode e is sample e // T on trial e % T; its fitness goes to fitness[e // T, e % T].
    A step is a sequence of loops over lanes.  Lanes with nothing in IR range (the common case)
    have all-zero inputs, so their wheel speeds are the network's constant zero-input speeds.  For
    the others each object is taken in the scalar kernel's order with the lanes in its range, so
    every reading is the same sum of the same terms.
    """
    n_trials = start.shape[0]
    n_sens = w.sensor_cos.shape[0]
    n_cyl = cyl.shape[1]
    wt = lane_weights(params, n_trials, first, count)
    hz = np.empty((n_hidden, count))
    oz = np.empty((2, count))
    zero_input_outputs(wt, n_sens, n_hidden, 2, count, hz, oz)
    x, y, th = np.empty(count), np.empty(count), np.empty(count)
    c, s = np.empty(count), np.empty(count)
    nx, ny = np.empty(count), np.empty(count)
    v_l, v_r = np.empty(count), np.empty(count)
    vz_l, vz_r = np.empty(count), np.empty(count)
    flag = np.empty(count, dtype=np.int64)
    # Lane numbers are unsigned where they index: numba then checks no negative index.
    near = np.empty(count, dtype=np.uint64)  # the lanes with something in IR range
    in_range = np.empty((4 + n_cyl, count), dtype=np.bool_)  # each object's lanes in range
    any_in_range = np.empty(4 + n_cyl, dtype=np.bool_)
    cx, cy = np.empty((n_cyl, count)), np.empty((n_cyl, count))
    key = np.empty(count, dtype=np.uint64)
    ir = np.zeros((n_sens, count))
    pre = np.empty((n_hidden, count))
    hid = np.empty((n_hidden, count))
    acc = np.empty((2, count))
    out = np.empty((2, count))
    packed = np.empty(count)
    # Per in-range (object, lane) pair: the lane, the object, the geometry, the table strength and
    # one sensor's term.  A lane has each cylinder in range once at most, and two walls at most
    # unless the arena is about as narrow as two ranges.
    walls_in_range = 2 if w.arena > 2.5 * (w.robot_r + w.wall_range) else 4
    n_pairs = count * (walls_in_range + n_cyl)
    lanes, objs = np.empty(n_pairs, dtype=np.uint64), np.empty(n_pairs, dtype=np.int64)
    gap, dist, ex, ey = np.empty(n_pairs), np.empty(n_pairs), np.empty(n_pairs), np.empty(n_pairs)
    pc, ps, strength = np.empty(n_pairs), np.empty(n_pairs), np.empty(n_pairs)
    in_table = np.empty(n_pairs, dtype=np.bool_)
    term = np.empty(n_pairs)
    normal_x = np.array([-1.0, 1.0, 0.0, 0.0])  # the walls' outward normals, as ``read_ir`` has them
    normal_y = np.array([0.0, 0.0, -1.0, 1.0])
    gaps = np.empty((4, count))  # each lane's body distance to each wall
    dist2 = np.empty((n_cyl, count))  # and squared centre distance to each cylinder
    for j in range(count):
        t = (first + j) % n_trials
        x[j], y[j], th[j] = start[t, 0], start[t, 1], start[t, 2]
        key[j] = keys[t]
        for k in range(n_cyl):
            cx[k, j], cy[k, j] = cyl[t, k, 0], cyl[t, k, 1]
        vz_l[j] = output_to_speed(oz[0, j], w.vmax)
        vz_r[j] = output_to_speed(oz[1, j], w.vmax)
    state = lanes_start(tp, x, y, count)
    r = w.robot_r
    reach = w.robot_r + w.cyl_r + w.cyl_range
    reach2 = reach * reach
    limit = (r + w.cyl_r) * (r + w.cyl_r)
    noisy = w.sensor_noise > 0.0
    for t in range(w.steps):
        for j in range(count):
            c[j], s[j] = cos_sin(th[j])
        # Which lanes have a wall or a cylinder within IR range (the scalar kernel's culling tests),
        # and whether any lane has each object in range.
        for j in range(count):
            gaps[0, j] = x[j] - r
            gaps[1, j] = w.arena - x[j] - r
            gaps[2, j] = y[j] - r
            gaps[3, j] = w.arena - y[j] - r
            flag[j] = noisy
        for obj in range(4 + n_cyl):
            hit = False
            if obj < 4:
                for j in range(count):
                    in_range[obj, j] = gaps[obj, j] < w.wall_range
                    hit |= in_range[obj, j]
            else:
                for j in range(count):
                    dx = cx[obj - 4, j] - x[j]
                    dy = cy[obj - 4, j] - y[j]
                    dist2[obj - 4, j] = dx * dx + dy * dy
                    in_range[obj, j] = dist2[obj - 4, j] < reach2
                    hit |= in_range[obj, j]
            any_in_range[obj] = hit
            for j in range(count):
                flag[j] |= in_range[obj, j]
        m = compact(flag, count, near)
        for i in range(n_sens):
            for j in range(count):
                ir[i, j] = 0.0
        # The (object, lane) pairs in range, object by object in the scalar kernel's order, so
        # that adding their terms in list order gives every reading the scalar kernel's sum.
        k = 0
        k_walls = 0
        for obj in range(4 + n_cyl):
            if any_in_range[obj]:
                for q in range(m):
                    j = near[q]
                    lanes[k] = j
                    objs[k] = obj
                    k += in_range[obj, j]
            if obj == 3:
                k_walls = k
        for u in range(k_walls):  # a wall as its normal at distance 1: (ux nx + uy ny) / 1.0 is exact
            j = lanes[u]
            gap[u] = gaps[objs[u], j]
            ex[u] = normal_x[objs[u]]
            ey[u] = normal_y[objs[u]]
            dist[u] = 1.0
            pc[u] = c[j]
            ps[u] = s[j]
        for u in range(k_walls, k):
            j = lanes[u]
            cyl_k = objs[u] - 4
            ex[u] = cx[cyl_k, j] - x[j]
            ey[u] = cy[cyl_k, j] - y[j]
            dist[u] = math.sqrt(dist2[cyl_k, j])
            gap[u] = dist[u] - w.robot_r - w.cyl_r
            pc[u] = c[j]
            ps[u] = s[j]
        table_strengths(w.table, w.table_step, WALL, gap, 0, k_walls, strength, in_table)
        table_strengths(w.table, w.table_step, CYLINDER, gap, k_walls, k, strength, in_table)
        for i in range(n_sens):
            sc, ss = w.sensor_cos[i], w.sensor_sin[i]
            for u in range(k):
                ux = pc[u] * sc - ps[u] * ss
                uy = ps[u] * sc + pc[u] * ss
                cos_phi = (ux * ex[u] + uy * ey[u]) / dist[u]
                value = strength[u] * power(cos_phi, w.wall_exp if u < k_walls else w.cyl_exp)
                term[u] = value if (cos_phi > 0.0) & in_table[u] else 0.0
            for u in range(k):
                ir[i, lanes[u]] += term[u]
        for i in range(n_sens):
            for j in range(count):
                v = ir[i, j]
                if noisy:
                    v += w.sensor_noise * noise_uniform(key[j], t, i)
                ir[i, j] = min(max(v, 0.0), 1.0)
        hidden_preactivations(wt, ir, n_sens, n_hidden, count, pre, 0)
        for h in range(n_hidden):
            for j in range(count):
                hid[h, j] = hz[h, j]
        logistic_at(pre, n_hidden, near, m, hid, packed)
        output_preactivations(wt, hid, n_sens, n_hidden, 2, count, acc)
        logistic_at(acc, 2, near, m, out, packed)
        for j in range(count):
            v_l[j] = vz_l[j]
            v_r[j] = vz_r[j]
        for q in range(m):
            j = near[q]
            v_l[j] = output_to_speed(out[0, j], w.vmax)
            v_r[j] = output_to_speed(out[1, j], w.vmax)
        if w.motor_noise > 0.0:
            for j in range(count):
                v_l[j] += w.motor_noise * w.vmax * noise_uniform(key[j], t, n_sens)
                v_r[j] += w.motor_noise * w.vmax * noise_uniform(key[j], t, n_sens + 1)
        # The move, undone where it would overlap (``overlaps``); the turn is kept.
        for j in range(count):
            v, omega = body_velocity(v_l[j], v_r[j], w.axle)
            nx[j] = x[j] + v * c[j] * w.dt
            ny[j] = y[j] + v * s[j] * w.dt
            th[j] = th[j] + omega * w.dt
            flag[j] = (nx[j] < r) | (ny[j] < r) | (nx[j] > w.arena - r) | (ny[j] > w.arena - r)
        for k in range(n_cyl):
            for j in range(count):
                dx = cx[k, j] - nx[j]
                dy = cy[k, j] - ny[j]
                flag[j] |= dx * dx + dy * dy < limit
        for j in range(count):
            stay = flag[j] != 0
            x[j] = x[j] if stay else nx[j]
            y[j] = y[j] if stay else ny[j]
        lanes_step(tp, state, ir, v_l, v_r, x, y, count)
    for j in range(count):
        e = first + j
        fitness[e // n_trials, e % n_trials] = lanes_end(tp, state, j, w.steps)


@numba.njit(inline="always")
def evaluate_lanes(w, tp, params, n_hidden, cyl, start, keys, fitness, block, run_block):
    """Fill fitness (P, T) with every network episode, in blocks of ``block`` lanes (``BLOCK`` in
    the engine; threaded where the caller is compiled with ``parallel``).

    ``run_block`` is the task's compiled ``run_lanes``: one lane kernel per task, as tests run it.
    """
    n_episodes = fitness.shape[0] * start.shape[0]
    for b in numba.prange((n_episodes + block - 1) // block):
        first = b * block
        run_block(w, tp, params, n_hidden, cyl, start, keys, first, min(block, n_episodes - first), fitness)


@numba.njit(inline="always")
def evaluate_episodes(w, tp, params, n_hidden, driver, cyl, start, keys, fitness, demonstrate, fitness_start,
                      fitness_step, fitness_end):
    """Fill fitness (P, T) episode by episode with the scalar kernel: the demonstrator's
    evaluation, and the reference that the batched kernel is held to."""
    n_trials = start.shape[0]
    no_rec2 = np.empty((0, 2))
    no_ir = np.empty((0, w.sensor_cos.shape[0]))
    no_pose = np.empty((0, 3))
    no_grad = np.empty(0)
    for job in range(fitness.shape[0] * n_trials):
        p = job // n_trials
        t = job % n_trials
        fitness[p, t] = episode(w, tp, params[p], n_hidden, driver, LEARN_NONE, 0.0, no_grad, cyl[t], start[t],
                                keys[t], no_ir, no_rec2, no_rec2, no_pose, demonstrate, fitness_start,
                                fitness_step, fitness_end)[0]


@numba.njit(inline="always")
def learn_trials(w, tp, params, n_hidden, driver, learn, lr, cyl, start, keys, grads, fitness, errors, demonstrate,
                 fitness_start, fitness_step, fitness_end):
    """Run the trials in order, learning from the demonstrator; per-trial results into the outputs.

    ONLINE: ``params`` (n,) is updated in place, pattern by pattern, across all trials.
    BATCH: ``grads[t]`` (n,) receives trial t's accumulated weight change; params are untouched.
    """
    no_rec2 = np.empty((0, 2))
    no_ir = np.empty((0, w.sensor_cos.shape[0]))
    no_pose = np.empty((0, 3))
    for t in range(start.shape[0]):
        fitness[t], errors[t] = episode(w, tp, params, n_hidden, driver, learn, lr, grads[t], cyl[t], start[t],
                                        keys[t], no_ir, no_rec2, no_rec2, no_pose, demonstrate, fitness_start,
                                        fitness_step, fitness_end)


@numba.njit(inline="always")
def record_trials(w, tp, params, n_hidden, driver, cyl, start, keys, rec_ir, rec_speeds, rec_teach, rec_pose,
                  fitness, demonstrate, fitness_start, fitness_step, fitness_end):
    no_grad = np.empty(0)
    for t in range(start.shape[0]):
        fitness[t] = episode(w, tp, params, n_hidden, driver, LEARN_NONE, 0.0, no_grad, cyl[t], start[t], keys[t],
                             rec_ir[t], rec_speeds[t], rec_teach[t], rec_pose[t], demonstrate, fitness_start,
                             fitness_step, fitness_end)[0]


@numba.njit(inline="always", error_model="numpy")
def step_robots(w, tp, starting, speeds, cyl, start, keys, pose, steps, fstate, inputs, fitness, demo, touched,
                demonstrate, fitness_start, fitness_step, fitness_end):
    """One control period of n robots, each a step of ``episode`` with its wheel speeds given.

    Robot j with ``starting[j]`` begins its trial (cyl[j], start[j], keys[j]) instead of moving;
    the others move at speeds[j] (m/s) and count the step in their fitness state fstate[j], with
    the readings they acted on (inputs[j]).  Then every robot's inputs, demonstrator speeds and
    fitness so far (``fitness_end`` as at the trial's end) are those of its new state.  A Khepera
    never touches anything that ends a trial: ``touched`` stays False.
    """
    ux = np.empty(w.sensor_cos.shape[0])
    uy = np.empty(w.sensor_cos.shape[0])
    for j in range(pose.shape[0]):
        x, y, th = pose[j, 0], pose[j, 1], pose[j, 2]
        if starting[j]:
            x, y, th = start[j, 0], start[j, 1], start[j, 2]
            steps[j] = 0
            touched[j] = False
            fstate[j, :] = fitness_start(tp, x, y)
        else:
            c, s = cos_sin(th)
            x, y, th, v_l, v_r = move(w, x, y, th, c, s, speeds[j, 0], speeds[j, 1], cyl[j], keys[j], steps[j])
            fitness_step(tp, fstate[j], inputs[j], v_l, v_r, x, y)
            steps[j] += 1
        pose[j, 0], pose[j, 1], pose[j, 2] = x, y, th
        c, s = cos_sin(th)
        read_ir(w, x, y, c, s, cyl[j], keys[j], steps[j], inputs[j], ux, uy)
        demo[j, 0], demo[j, 1] = demonstrate(tp, inputs[j], w.vmax)
        fitness[j] = fitness_end(tp, fstate[j], w.steps)


@numba.njit(cache=True)
def _ir_batch(w, poses, cylinders, out):
    ux = np.empty(out.shape[1])
    uy = np.empty(out.shape[1])
    for k in range(poses.shape[0]):
        th = poses[k, 2]
        c, s = cos_sin(th)
        read_ir(w, poses[k, 0], poses[k, 1], c, s, cylinders[k], np.uint64(0), 0, out[k], ux, uy)


class KheperaFastEngine:
    """Batched, compiled evaluation and demonstration learning for a Khepera arena task.

    A task subclasses it with ``kernels`` (its ``TaskKernels``), ``task_name`` and
    ``task_params(config)``, the tuple its hooks read.  ``threads`` > 1 spreads the blocks of lanes
    of ``evaluate`` over numba threads; the results do not depend on it.
    """

    kernels: TaskKernels
    task_name: str

    def __init__(self, config: KheperaArenaConfig, shape: NetworkShape, threads: int = 1) -> None:
        if shape.n_inputs != config.n_sensors or shape.n_outputs != 2:
            raise ValueError(f"{self.task_name} needs a {config.n_sensors}-H-2 network, got {shape}")
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.config = config
        self.shape = shape
        self.threads = threads
        self._world = self.kernel_world(config)
        self._task = self.task_params(config)

    @staticmethod
    def kernel_world(config: KheperaArenaConfig) -> World:
        """The validated ``config`` as the kernels read it."""
        config.validate()
        check_exponents(config.ir.wall_exponent, config.ir.cylinder_exponent)
        offsets = np.radians(np.array(config.ir_angles_deg, dtype=float))
        ir = config.ir
        return World(
            table=ir.strength_table(), table_step=ir.table_step_mm / 1000.0,
            sensor_cos=np.cos(offsets), sensor_sin=np.sin(offsets),
            wall_exp=int(ir.wall_exponent), cyl_exp=int(ir.cylinder_exponent),
            wall_range=ir.range_m(WALL), cyl_range=ir.range_m(CYLINDER),
            arena=float(config.arena_size), robot_r=float(config.robot_radius),
            cyl_r=float(config.cylinder_radius), axle=float(config.axle),
            vmax=float(config.max_wheel_speed), dt=float(config.dt), steps=int(config.trial_steps),
            sensor_noise=float(config.sensor_noise), motor_noise=float(config.motor_noise),
        )

    @staticmethod
    def task_params(config: Any) -> tuple:
        """The task's numbers as its hooks read them (a NamedTuple of arrays and scalars); ``config``
        is the task's own world configuration, a KheperaArenaConfig."""
        raise NotImplementedError

    @classmethod
    def robots(cls, config: KheperaArenaConfig, n: int) -> Robots:
        """``n`` robots of this engine stepped one control period per call (``Robots``)."""
        world, params = cls.kernel_world(config), cls.task_params(config)
        template = cls.kernels.fitness_start(params, 0.0, 0.0)
        return Robots(cls.kernels.step_robots, world, params, n, config.n_sensors, config.n_cylinders,
                      np.zeros((n, template.shape[0]), dtype=template.dtype))

    @property
    def steps_per_trial(self) -> int:
        return self.config.trial_steps

    def evaluate_with_steps(self, params: np.ndarray, trials: Trials) -> tuple[np.ndarray, np.ndarray]:
        """(fitness (P, T), steps simulated (P, T)); a Khepera arena trial always runs to the end."""
        fitness = self.evaluate(params, trials)
        return fitness, np.full(fitness.shape, self.steps_per_trial, dtype=np.int64)

    def evaluate(self, params: np.ndarray, trials: Trials) -> np.ndarray:
        """Fitness, (P, T), of each of the P networks params (P, n_params) on each trial."""
        params = self.shape.checked_params(params, batched=True)
        fitness = np.empty((params.shape[0], len(trials)))
        kernel = self.kernels.evaluate_serial
        if self.threads > 1:
            # numba.config sets NUMBA_NUM_THREADS from the environment at import, through globals().
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
            kernel = self.kernels.evaluate_parallel
        kernel(self._world, self._task, params, self.shape.n_hidden, trials.cylinders, trials.start,
               trials.noise_key, fitness, BLOCK)
        return fitness

    def evaluate_demonstrator(self, trials: Trials) -> np.ndarray:
        """Fitness, (T,), of the task's demonstrator on each trial."""
        dummy = np.zeros((1, self.shape.n_params))
        fitness = np.empty((1, len(trials)))
        self.kernels.evaluate_episodes(self._world, self._task, dummy, self.shape.n_hidden, int(Driver.DEMONSTRATOR),
                                       trials.cylinders, trials.start, trials.noise_key, fitness)
        return fitness[0]

    def train_online(self, params: np.ndarray, trials: Trials, lr: float, driver: Driver) -> LearnResult:
        """Per-pattern backprop on the demonstrator's teaching inputs, trial after trial.

        With ``Driver.DEMONSTRATOR`` the demonstrator drives (offline learning: the pairs are the
        ones it experiences); with ``Driver.NETWORK`` the learner drives while it learns (online).
        """
        new = self.shape.checked_params(params, batched=False).copy()
        fitness = np.empty(len(trials))
        errors = np.empty(len(trials))
        self.kernels.learn_trials(self._world, self._task, new, self.shape.n_hidden, int(driver), LEARN_ONLINE, lr,
                                  trials.cylinders, trials.start, trials.noise_key, np.empty((len(trials), 0)),
                                  fitness, errors)
        return self._learn_result(new, fitness, errors)

    def batch_updates(self, params: np.ndarray, trials: Trials, lr: float, driver: Driver) -> LearnResult:
        """Batch backprop: each trial's accumulated weight change (T, n), not applied."""
        params = self.shape.checked_params(params, batched=False)
        grads = np.zeros((len(trials), self.shape.n_params))
        fitness = np.empty(len(trials))
        errors = np.empty(len(trials))
        self.kernels.learn_trials(self._world, self._task, params, self.shape.n_hidden, int(driver), LEARN_BATCH, lr,
                                  trials.cylinders, trials.start, trials.noise_key, grads, fitness, errors)
        return self._learn_result(grads, fitness, errors)

    def _learn_result(self, params: np.ndarray, fitness: np.ndarray, errors: np.ndarray) -> LearnResult:
        steps = np.full(fitness.shape[0], self.steps_per_trial, dtype=np.int64)
        return LearnResult(params, fitness, float(errors.sum() / (2 * steps.sum())), steps)

    def rollout(self, params: np.ndarray | None, trials: Trials) -> Rollout:
        """Record every step of each trial; ``params`` None means the demonstrator drives."""
        driver = Driver.DEMONSTRATOR if params is None else Driver.NETWORK
        params = np.zeros(self.shape.n_params) if params is None else self.shape.checked_params(params, batched=False)
        n_t, n = len(trials), self.steps_per_trial
        ir = np.empty((n_t, n, self.config.n_sensors))
        speeds = np.empty((n_t, n, 2))
        teach = np.empty((n_t, n, 2))
        poses = np.empty((n_t, n + 1, 3))
        fitness = np.empty(n_t)
        self.kernels.record_trials(self._world, self._task, params, self.shape.n_hidden, int(driver), trials.cylinders,
                                   trials.start, trials.noise_key, ir, speeds, teach, poses, fitness)
        return Rollout(ir, speeds, teach, poses, fitness)

    def ir_readings(self, poses: np.ndarray, cylinders: np.ndarray) -> np.ndarray:
        """IR readings (N, S) of robots at poses (N, 3) among cylinders (N, C, 2), without noise."""
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        cylinders = np.ascontiguousarray(cylinders, dtype=np.float64)
        out = np.empty((poses.shape[0], self.config.n_sensors))
        _ir_batch(self._world._replace(sensor_noise=0.0), poses, cylinders, out)
        return out
