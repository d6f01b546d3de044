"""The fast positioning engine: whole generations of marXbot episodes in compiled loops.

The same design as ``led_ros.tasks.exploration.fast_engine``: one numba episode kernel runs a (sample,
trial) episode to its end, no Python per step, and also drives demonstration learning (offline:
the demonstrator drives and per-pattern backprop learns its pairs; online: the learner drives and
the demonstrator's action at the learner's pose is the teaching input; batch: the accumulated
weight change of E&D).  Geometry is closed form: the walls are the lines x = 0, L and y = 0, L, red
and blue are circles.  IR is 10 cm long in a 5 m arena, so each object is first tested against its
range and the per-sensor work is done only for the few in reach; the camera computes the two
cylinders' bearings and half-widths once per step (``camera_view``).

``evaluate`` runs a generation's episodes as the lanes of a batched kernel (``_run_lanes``, see
``led_ros.engines.lanes``), the episode kernel's fitnesses and step counts to the bit.

Episodes have variable length: a trial ends when the robot touches red (see the world module).
``LearnResult.steps`` and ``Rollout.steps`` hold the real step counts, and
``evaluate_with_steps`` returns the steps simulated beside the fitness, as both engines do.

Rollout arrays are sized for the longest trial (``trial_steps``); the rows of trial t from
``steps[t]`` on (``steps[t] + 1`` on for ``poses``) are NaN.
"""

from __future__ import annotations

import math
from typing import NamedTuple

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
from led_ros.core.vmath import asin, atan2, cos_sin
from led_ros.engines.lanes import (
    check_exponents,
    compact,
    hidden_preactivations,
    lane_weights,
    logistic_rows,
    output_preactivations,
    power,
    serial_and_parallel,
    table_strengths,
)
from led_ros.engines.robots import Robots
from led_ros.tasks.positioning.world import (
    BLUE,
    CAMERA_NOISE_CHANNEL,
    MOTOR_NOISE_CHANNEL,
    RED,
    DemonstratorRule,
    PositioningConfig,
    Trials,
    _ray_hit,
    camera_view,
    demonstrator_speeds,
    positioning_fitness,
)
from led_ros.worlds.drive import body_velocity, euler_move, output_to_speed, speed_to_target
from led_ros.worlds.ir import CYLINDER, WALL, ir_contribution
from led_ros.worlds.noise import noise_uniform

__all__ = ["FastPositioningEngine", "Rollout"]



class _World(NamedTuple):
    """The world as the kernels see it: plain arrays and scalars."""

    table: np.ndarray  # (2, n) IR strengths, see IRModel.strength_table
    table_step: float  # m
    sensor_cos: np.ndarray  # (24,) cos of each IR sensor's offset from the heading
    sensor_sin: np.ndarray
    group_size: int
    wall_exp: int
    cyl_exp: int
    wall_range: float  # m of body distance
    cyl_range: float
    arena: float
    robot_r: float
    red_r: float
    blue_r: float
    axle: float
    vmax: float
    dt: float
    steps: int
    sectors: int
    first_sector_centre: float  # rad
    camera_range: float
    norm_fixed: bool
    position_scale: float
    sensor_noise: float
    motor_noise: float


class Rollout(NamedTuple):
    """Everything that happened in a set of recorded episodes (T trials of at most N steps).

    ir: (T, N, 32) the network's inputs (8 IR groups, 12 red, 12 blue); speeds: (T, N, 2) wheel
    speeds applied, m/s; teaching: (T, N, 2) the demonstrator's speeds at the same state, m/s;
    poses: (T, N + 1, 3) x, y, heading before each step and after the last; fitness: (T,);
    steps: (T,) steps each episode ran; terminated: (T,) whether it ended by touching red.
    Rows past a trial's end are NaN.
    """

    ir: np.ndarray
    speeds: np.ndarray
    teaching: np.ndarray
    poses: np.ndarray
    fitness: np.ndarray
    steps: np.ndarray
    terminated: np.ndarray

    @property
    def inputs(self) -> np.ndarray:
        return self.ir

    def patterns(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Trial t's (inputs (n, 32), demonstrator speeds (n, 2)) for its n real steps."""
        n = int(self.steps[t])
        return self.ir[t, :n], self.teaching[t, :n]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _read_inputs(w: _World, x: float, y: float, th: float, c: float, s: float, cyl: np.ndarray,
                 key: np.uint64, step: int, ir: np.ndarray, inp: np.ndarray) -> None:
    """Write the 32 network inputs at pose (x, y, th) into ``inp``.

    ``ir`` (24,) receives the unclipped sensor sums when an object is within IR range (or noise is
    on); otherwise it is left as it was.
    """
    n = ir.shape[0]
    n_groups = n // w.group_size
    # Most of the time nothing is within IR range: then the 8 group inputs are 0 (or noise).
    near = (x - w.robot_r < w.wall_range or w.arena - x - w.robot_r < w.wall_range
            or y - w.robot_r < w.wall_range or w.arena - y - w.robot_r < w.wall_range)
    for k in range(2):
        r = w.red_r if k == RED else w.blue_r
        dx = cyl[k, 0] - x
        dy = cyl[k, 1] - y
        reach = w.robot_r + r + w.cyl_range
        if dx * dx + dy * dy < reach * reach:
            near = True
    if near or w.sensor_noise > 0.0:
        for i in range(n):
            ir[i] = 0.0
    if near:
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
            # Cosine and sine of the wall normal's angle from the heading, rotated to each sensor.
            ch = c * nx + s * ny
            sh = c * ny - s * nx
            for i in range(n):
                ir[i] += ir_contribution(w.table, w.table_step, WALL, d,
                                         ch * w.sensor_cos[i] + sh * w.sensor_sin[i], w.wall_exp)
        for k in range(2):
            r = w.red_r if k == RED else w.blue_r
            dx = cyl[k, 0] - x
            dy = cyl[k, 1] - y
            reach = w.robot_r + r + w.cyl_range
            dist2 = dx * dx + dy * dy
            if dist2 >= reach * reach:
                continue
            dist = math.sqrt(dist2)
            d = dist - w.robot_r - r
            ch = (c * dx + s * dy) / dist
            sh = (c * dy - s * dx) / dist
            for i in range(n):
                ir[i] += ir_contribution(w.table, w.table_step, CYLINDER, d,
                                         ch * w.sensor_cos[i] + sh * w.sensor_sin[i], w.cyl_exp)
    if near or w.sensor_noise > 0.0:
        for g in range(n_groups):
            acc = 0.0
            for j in range(g * w.group_size, (g + 1) * w.group_size):
                v = ir[j]
                if w.sensor_noise > 0.0:
                    v += w.sensor_noise * noise_uniform(key, step, j)
                acc += min(max(v, 0.0), 1.0)
            inp[g] = acc / w.group_size
    else:
        for g in range(n_groups):
            inp[g] = 0.0
    camera_view(x, y, c, s, cyl[RED, 0], cyl[RED, 1], cyl[BLUE, 0], cyl[BLUE, 1], w.red_r, w.blue_r,
                w.sectors, w.first_sector_centre, w.camera_range, inp, n_groups)
    if w.sensor_noise > 0.0:
        for j in range(2 * w.sectors):
            v = inp[n_groups + j] + w.sensor_noise * noise_uniform(key, step, CAMERA_NOISE_CHANNEL + j)
            inp[n_groups + j] = min(max(v, 0.0), 1.0)


@numba.njit(cache=True, inline="always")
def _touches_red(w: _World, x: float, y: float, cyl: np.ndarray) -> bool:
    dx = cyl[RED, 0] - x
    dy = cyl[RED, 1] - y
    limit = w.robot_r + w.red_r
    return dx * dx + dy * dy < limit * limit


@numba.njit(cache=True, inline="always")
def _blocked(w: _World, x: float, y: float, cyl: np.ndarray) -> bool:
    """Whether a robot centred at (x, y) overlaps a wall or blue."""
    r = w.robot_r
    if x < r or y < r or x > w.arena - r or y > w.arena - r:
        return True
    dx = cyl[BLUE, 0] - x
    dy = cyl[BLUE, 1] - y
    limit = r + w.blue_r
    return dx * dx + dy * dy < limit * limit


@numba.njit(cache=True, inline="always", error_model="numpy")
def _move(w: _World, x: float, y: float, th: float, c: float, s: float, v_l: float, v_r: float, cyl: np.ndarray,
          key: np.uint64, step: int) -> tuple[float, float, float, float, float, bool]:
    """One control period at wheel speeds (v_l, v_r) m/s from pose (x, y, th), whose heading has
    cosine c and sine s: (x, y, th, v_l, v_r, touched red) after it, the speeds as applied.

    A move onto red is a touch: undone, the turn kept, and the trial ends.  A move onto a wall or
    blue is undone, the turn kept (the exploration rule).
    """
    nx, ny, th, v_l, v_r = euler_move(x, y, th, c, s, v_l, v_r, w.axle, w.dt, w.motor_noise, w.vmax, key, step,
                                      MOTOR_NOISE_CHANNEL)
    touched = _touches_red(w, nx, ny, cyl)
    if not touched and not _blocked(w, nx, ny, cyl):
        x, y = nx, ny
    return x, y, th, v_l, v_r, touched


@numba.njit(cache=True, error_model="numpy")
def _step_robots(w: _World, demo: DemonstratorRule, starting: np.ndarray, speeds: np.ndarray, cyl: np.ndarray,
                 start: np.ndarray, keys: np.ndarray, pose: np.ndarray, steps: np.ndarray, fstate: np.ndarray,
                 inputs: np.ndarray, fitness: np.ndarray, demo_out: np.ndarray, touched: np.ndarray) -> None:
    """One control period of n robots, each a step of ``_episode`` with its wheel speeds given
    (``led_ros.engines.robots``; the arguments are ``led_ros.engines.khepera.step_robots``'s).

    Robot j with ``starting[j]`` begins its trial; the others move at speeds[j] (m/s), and
    ``touched[j]`` says whether the move touched red.  Then each robot's inputs, demonstrator
    speeds and fitness at its new pose.  The fitness reads the pose alone: ``fstate`` is (n, 0).
    """
    ir = np.empty(w.sensor_cos.shape[0])
    for j in range(pose.shape[0]):
        x, y, th = pose[j, 0], pose[j, 1], pose[j, 2]
        if starting[j]:
            x, y, th = start[j, 0], start[j, 1], start[j, 2]
            steps[j] = 0
            touched[j] = False
        else:
            c, s = cos_sin(th)
            x, y, th, _, _, touched[j] = _move(w, x, y, th, c, s, speeds[j, 0], speeds[j, 1], cyl[j], keys[j],
                                               steps[j])
            steps[j] += 1
        pose[j, 0], pose[j, 1], pose[j, 2] = x, y, th
        c, s = cos_sin(th)
        _read_inputs(w, x, y, th, c, s, cyl[j], keys[j], steps[j], ir, inputs[j])
        rx, ry, bx, by = cyl[j, RED, 0], cyl[j, RED, 1], cyl[j, BLUE, 0], cyl[j, BLUE, 1]
        demo_out[j, 0], demo_out[j, 1] = demonstrator_speeds(x, y, th, rx, ry, bx, by, demo)
        fitness[j] = positioning_fitness(x, y, th, start[j, 0], start[j, 1], rx, ry, bx, by, w.robot_r, w.red_r,
                                         w.norm_fixed, w.position_scale)


@numba.njit(cache=True, error_model="numpy")
def _episode(w: _World, demo: DemonstratorRule, params: np.ndarray, n_hidden: int, driver: int, learn: int,
             lr: float, grad: np.ndarray, cyl: np.ndarray, start: np.ndarray, key: np.uint64,
             rec_ir: np.ndarray, rec_speeds: np.ndarray, rec_teach: np.ndarray,
             rec_pose: np.ndarray) -> tuple[float, float, int, bool]:
    """Run one episode; return (fitness, summed squared teaching error, steps, touched red).

    ``learn`` ONLINE updates ``params`` in place after every step; BATCH adds each step's weight
    change to ``grad``.  The rec_* arrays are filled when they have room for the longest episode
    (pass zero-length arrays not to record).
    """
    n_ir = w.sensor_cos.shape[0]
    n_in = n_ir // w.group_size + 2 * w.sectors
    ir = np.empty(n_ir)
    inp = np.empty(n_in)
    hidden = np.empty(n_hidden)
    out = np.empty(2)
    nonzero = np.empty(n_in, dtype=np.int64)
    target = np.empty(2)
    d_out = np.empty(2)
    d_hid = np.empty(n_hidden)
    record = rec_pose.shape[0] > w.steps
    rx, ry, bx, by = cyl[RED, 0], cyl[RED, 1], cyl[BLUE, 0], cyl[BLUE, 1]
    x, y, th = start[0], start[1], start[2]
    sq_error = 0.0
    touched = False
    steps = 0
    use_demo = driver == DRIVER_DEMONSTRATOR or learn != LEARN_NONE
    for t in range(w.steps):
        c, s = cos_sin(th)
        _read_inputs(w, x, y, th, c, s, cyl, key, t, ir, inp)
        if use_demo or record:
            demo_l, demo_r = demonstrator_speeds(x, y, th, rx, ry, bx, by, demo)
        else:
            demo_l, demo_r = 0.0, 0.0
        # Written out here rather than shared with the other engine: as a common inlined function
        # this block measured 8.2 -> 3.9 M robot-steps/s (numba does not optimise it as well).
        if driver == DRIVER_NETWORK or learn != LEARN_NONE:
            forward_into(params, inp, hidden, out, nonzero)
        if driver == DRIVER_NETWORK:
            v_l = output_to_speed(out[0], w.vmax)
            v_r = output_to_speed(out[1], w.vmax)
        else:
            v_l, v_r = demo_l, demo_r
        if learn != LEARN_NONE:
            target[0] = speed_to_target(demo_l, w.vmax)
            target[1] = speed_to_target(demo_r, w.vmax)
            dest = params if learn == LEARN_ONLINE else grad
            sq_error += add_delta_rule(params, inp, hidden, out, target, lr, dest, d_out, d_hid)
        if record:
            rec_pose[t, 0], rec_pose[t, 1], rec_pose[t, 2] = x, y, th
            for i in range(n_in):
                rec_ir[t, i] = inp[i]
            rec_teach[t, 0], rec_teach[t, 1] = demo_l, demo_r
        x, y, th, v_l, v_r, touched = _move(w, x, y, th, c, s, v_l, v_r, cyl, key, t)
        if record:
            rec_speeds[t, 0], rec_speeds[t, 1] = v_l, v_r
        steps = t + 1
        if touched:
            break
    if record:
        rec_pose[steps, 0], rec_pose[steps, 1], rec_pose[steps, 2] = x, y, th
    fitness = positioning_fitness(x, y, th, start[0], start[1], rx, ry, bx, by, w.robot_r, w.red_r,
                                  w.norm_fixed, w.position_scale)
    return fitness, sq_error, steps, touched


# Lanes per block: 96 timed as fast as 192 and faster than 16 to 64 (each lane loop's set-up per
# step favours large blocks), and splits a generation of 20 x 9 episodes in two for two threads.
BLOCK = 96
# The camera's sectors (the world has 12), a constant so that the lane loops over them unroll, and
# how often ``add_interval``'s normalisation adds or subtracts them: the pieces' ends lie within
# 2.5 pi of 0 (bearings in [-pi, pi], blue unwrapped within pi of red, half-widths up to pi / 2),
# 1.25 n + |shift| sectors, so three suffice while the shift is at most n (``_check_camera``).
_SECTORS = 12
_WRAPS = 3
# Rows of the lane state in ``_run_lanes``.
_X, _Y, _TH, _X0, _Y0, _RX, _RY, _BX, _BY = range(9)
_FIELDS = 9


@numba.njit(cache=True, inline="always")
def _wrap_difference(a: float) -> float:
    """``wrap_angle(a)`` for a in [-2 pi, 2 pi] (a difference of two atan2 bearings), with no branch.

    wrap_angle is (a + pi) % (2 pi) - pi, Python's modulo: fmod, then + 2 pi if negative, +0.0 if
    zero.  With a + pi in [-pi, 3 pi], fmod is v - 2 pi (exact, by Sterbenz's lemma) or v itself.
    """
    two_pi = 2.0 * math.pi
    v = a + math.pi
    rem = v - two_pi if v >= two_pi else v
    mod = rem + two_pi if rem < 0.0 else rem
    mod = 0.0 if rem == 0.0 else mod
    return mod - math.pi


@numba.njit(cache=True, error_model="numpy")
def _run_lanes(w: _World, params: np.ndarray, n_hidden: int, cyl: np.ndarray, start: np.ndarray,
               keys: np.ndarray, first: int, count: int, fitness: np.ndarray, steps: np.ndarray) -> None:
    """Run the network episodes first .. first + count - 1 together, one lane each (see ``lanes``).

    Episode e is sample e // T on trial e % T.  Lanes live in columns 0 .. live - 1; an episode
    that touches red is finished and the last live lane moves into its column, so every loop runs
    over running episodes only.  IR readings are computed, object by object in the scalar
    kernel's order, for the lanes with something in range; the camera for every lane, its
    intervals added to the sectors with no branch (``add_interval``'s sums, term for term).
    """
    n_trials = start.shape[0]
    n_ir = w.sensor_cos.shape[0]
    n_groups = n_ir // w.group_size
    n_sec = w.sectors
    n_in = n_groups + 2 * n_sec
    wt = lane_weights(params, n_trials, first, count)
    st = np.empty((_FIELDS, count))
    key = np.empty(count, dtype=np.uint64)
    episode = np.empty(count, dtype=np.int64)
    for j in range(count):
        e = first + j
        t = e % n_trials
        episode[j] = e
        key[j] = keys[t]
        st[_X, j], st[_Y, j], st[_TH, j] = start[t, 0], start[t, 1], start[t, 2]
        st[_X0, j], st[_Y0, j] = start[t, 0], start[t, 1]
        st[_RX, j], st[_RY, j] = cyl[t, RED, 0], cyl[t, RED, 1]
        st[_BX, j], st[_BY, j] = cyl[t, BLUE, 0], cyl[t, BLUE, 1]
    x, y, th = st[_X], st[_Y], st[_TH]
    rx, ry, bx, by = st[_RX], st[_RY], st[_BX], st[_BY]
    c, s = np.empty(count), np.empty(count)
    flag = np.empty(count, dtype=np.int64)
    # Lane numbers that index are unsigned: numba then emits no negative-index fix-up.
    near = np.empty(count, dtype=np.uint64)
    lanes = np.empty(6 * count, dtype=np.uint64)  # also the lanes whose camera intervals overlap
    gaps = np.empty((6, count))  # body distance to each wall, then squared centre distance to red, blue
    inp = np.empty((n_in, count))
    ir = np.empty((count, n_ir))  # lane by lane: a pair's terms go to one row
    # Per in-range (object, lane) pair: the object, the gap, the cosine and sine of the object's
    # direction from the heading, the table strength.
    objs = np.empty(6 * count, dtype=np.int64)
    gap, pc, ps, strength = np.empty(6 * count), np.empty(6 * count), np.empty(6 * count), np.empty(6 * count)
    in_table = np.empty(6 * count, dtype=np.bool_)
    normal_x = np.array([-1.0, 1.0, 0.0, 0.0])  # the walls' outward normals, as ``_read_inputs`` has them
    normal_y = np.array([0.0, 0.0, -1.0, 1.0])
    # Camera: each cylinder's distance, bearing and half-width, and the three angular pieces
    # (the front colour's interval, the back colour's two visible parts) in sector units.
    d0, d1, b0, b1 = np.empty(count), np.empty(count), np.empty(count), np.empty(count)
    h0, h1 = np.empty(count), np.empty(count)
    red_front = np.empty(count, dtype=np.int64)
    piece_lo, piece_hi = np.empty((3, count)), np.empty((3, count))
    sectors = np.empty((3, _SECTORS, count))
    pre = np.empty((n_hidden, count))
    hid = np.empty((n_hidden, count))
    acc = np.empty((2, count))
    out = np.empty((2, count))
    nx, ny = np.empty(count), np.empty(count)
    r = w.robot_r
    reach_red = w.robot_r + w.red_r + w.cyl_range
    reach_blue = w.robot_r + w.blue_r + w.cyl_range
    touch = w.robot_r + w.red_r
    block = r + w.blue_r
    noisy = w.sensor_noise > 0.0
    width = 2.0 * math.pi / n_sec
    shift = 0.5 - w.first_sector_centre / width
    live = count
    for t in range(w.steps):
        if live == 0:
            break
        n = live
        for j in range(n):
            c[j], s[j] = cos_sin(th[j])
        # IR: which lanes have something in range (``_read_inputs``'s tests), then object by object.
        for j in range(n):
            gaps[0, j] = x[j] - r
            gaps[1, j] = w.arena - x[j] - r
            gaps[2, j] = y[j] - r
            gaps[3, j] = w.arena - y[j] - r
            dx, dy = rx[j] - x[j], ry[j] - y[j]
            gaps[4, j] = dx * dx + dy * dy
            dx, dy = bx[j] - x[j], by[j] - y[j]
            gaps[5, j] = dx * dx + dy * dy
            flag[j] = ((gaps[0, j] < w.wall_range) | (gaps[1, j] < w.wall_range)
                       | (gaps[2, j] < w.wall_range) | (gaps[3, j] < w.wall_range)
                       | (gaps[4, j] < reach_red * reach_red) | (gaps[5, j] < reach_blue * reach_blue) | noisy)
        m = compact(flag, n, near)
        for g in range(n_groups):
            for j in range(n):
                inp[g, j] = 0.0
        # The (object, lane) pairs in range, object by object in the scalar kernel's order; each
        # pair's terms are added to its lane's 24 readings (a loop over sensors) in list order.
        k = 0
        k_walls = 0
        for obj in range(6):
            bound = w.wall_range if obj < 4 else (reach_red * reach_red if obj == 4 else reach_blue * reach_blue)
            for q in range(m):
                j = near[q]
                lanes[k] = j
                objs[k] = obj
                k += gaps[obj, j] < bound
            if obj == 3:
                k_walls = k
        for u in range(k_walls):
            j = lanes[u]
            gap[u] = gaps[objs[u], j]
            nrm_x, nrm_y = normal_x[objs[u]], normal_y[objs[u]]
            # Cosine and sine of the wall normal's angle from the heading.
            pc[u] = c[j] * nrm_x + s[j] * nrm_y
            ps[u] = c[j] * nrm_y - s[j] * nrm_x
        for u in range(k_walls, k):
            j = lanes[u]
            red = objs[u] == 4
            dx = (rx[j] if red else bx[j]) - x[j]
            dy = (ry[j] if red else by[j]) - y[j]
            dist = math.sqrt(gaps[objs[u], j])
            gap[u] = dist - w.robot_r - (w.red_r if red else w.blue_r)
            pc[u] = (c[j] * dx + s[j] * dy) / dist
            ps[u] = (c[j] * dy - s[j] * dx) / dist
        table_strengths(w.table, w.table_step, WALL, gap, 0, k_walls, strength, in_table)
        table_strengths(w.table, w.table_step, CYLINDER, gap, k_walls, k, strength, in_table)
        for q in range(m):
            j = near[q]
            for i in range(n_ir):
                ir[j, i] = 0.0
        for u in range(k):
            j = lanes[u]
            pcu, psu, strength_u, ok = pc[u], ps[u], strength[u], in_table[u]
            exponent = w.wall_exp if u < k_walls else w.cyl_exp
            for i in range(n_ir):
                cos_phi = pcu * w.sensor_cos[i] + psu * w.sensor_sin[i]
                value = strength_u * power(cos_phi, exponent)
                ir[j, i] += value if (cos_phi > 0.0) & ok else 0.0
        for q in range(m):
            j = near[q]
            for g in range(n_groups):
                total = 0.0
                for i in range(g * w.group_size, (g + 1) * w.group_size):
                    v = ir[j, i]
                    if noisy:
                        v += w.sensor_noise * noise_uniform(key[j], t, i)
                    total += min(max(v, 0.0), 1.0)
                inp[g, j] = total / w.group_size
        # Camera (``camera_view``): bearings and half-widths, occlusion, then the sectors.
        for j in range(n):
            ex0, ey0 = rx[j] - x[j], ry[j] - y[j]
            ex1, ey1 = bx[j] - x[j], by[j] - y[j]
            d0[j] = math.sqrt(ex0 * ex0 + ey0 * ey0)
            d1[j] = math.sqrt(ex1 * ex1 + ey1 * ey1)
            b0[j] = atan2(c[j] * ey0 - s[j] * ex0, c[j] * ex0 + s[j] * ey0)
            b1[j] = atan2(c[j] * ey1 - s[j] * ex1, c[j] * ex1 + s[j] * ey1)
            vis0 = (d0[j] > w.red_r) & ((w.camera_range <= 0.0) | (d0[j] <= w.camera_range))
            vis1 = (d1[j] > w.blue_r) & ((w.camera_range <= 0.0) | (d1[j] <= w.camera_range))
            h0[j] = asin(w.red_r / d0[j] if vis0 else 0.0)  # asin(0) = 0 for the unseen
            h1[j] = asin(w.blue_r / d1[j] if vis1 else 0.0)
            flag[j] = vis0 & vis1
        for j in range(n):
            b1u = b0[j] + _wrap_difference(b1[j] - b0[j])  # blue's bearing unwrapped next to red's
            lo0, hi0 = b0[j] - h0[j], b0[j] + h0[j]
            lo1, hi1 = b1u - h1[j], b1u + h1[j]
            b1[j] = b1u
            flag[j] &= min(hi0, hi1) > max(lo0, lo1)
        k = compact(flag, n, lanes)
        for j in range(n):
            red_front[j] = 1
        for q in range(k):  # overlapping intervals: which cylinder a ray through the middle meets first
            j = lanes[q]
            lo0, hi0 = b0[j] - h0[j], b0[j] + h0[j]
            lo1, hi1 = b1[j] - h1[j], b1[j] + h1[j]
            mid = 0.5 * (max(lo0, lo1) + min(hi0, hi1))
            red_front[j] = _ray_hit(d0[j], mid - b0[j], w.red_r) <= _ray_hit(d1[j], mid - b1[j], w.blue_r)
        for j in range(n):
            lo0, hi0 = b0[j] - h0[j], b0[j] + h0[j]
            lo1, hi1 = b1[j] - h1[j], b1[j] + h1[j]
            both = flag[j] != 0
            front = red_front[j] != 0
            # The front colour's whole interval; the back colour's parts left and right of it.
            f_lo, f_hi = (lo0, hi0) if front else (lo1, hi1)
            k_lo, k_hi = (lo1, hi1) if front else (lo0, hi0)
            piece_lo[0, j] = f_lo / width + shift
            piece_hi[0, j] = f_hi / width + shift
            piece_lo[1, j] = k_lo / width + shift
            piece_hi[1, j] = (min(k_hi, f_lo) if both else k_hi) / width + shift
            piece_lo[2, j] = (max(k_lo, f_hi) if both else 0.0) / width + shift
            piece_hi[2, j] = (k_hi if both else 0.0) / width + shift
        for p in range(3):
            for j in range(n):
                lo, hi = piece_lo[p, j], piece_hi[p, j]
                start = lo
                for _ in range(_WRAPS):  # add_interval's normalisation of the start into [0, n)
                    start = start + _SECTORS if start < 0.0 else start
                for _ in range(_WRAPS):
                    start = start - _SECTORS if start >= _SECTORS else start
                end = start + (hi - lo)
                # Sector q's share of [start, end) at q and at q + n (end < 2 n; one at most is > 0).
                for q in range(_SECTORS):
                    part = min(end, q + 1.0) - max(start, float(q))
                    wrapped = min(end, q + _SECTORS + 1.0) - max(start, float(q + _SECTORS))
                    sectors[p, q, j] = (part if part > 0.0 else 0.0) + (wrapped if wrapped > 0.0 else 0.0)
        for q in range(n_sec):
            for j in range(n):
                whole = sectors[0, q, j]
                back = sectors[1, q, j] + sectors[2, q, j]
                front = red_front[j] != 0
                inp[n_groups + q, j] = min(whole if front else back, 1.0)
                inp[n_groups + n_sec + q, j] = min(back if front else whole, 1.0)
        if noisy:
            for q in range(2 * n_sec):
                for j in range(n):
                    v = inp[n_groups + q, j] + w.sensor_noise * noise_uniform(key[j], t, CAMERA_NOISE_CHANNEL + q)
                    inp[n_groups + q, j] = min(max(v, 0.0), 1.0)
        # With no lane near anything the IR inputs are all 0: their terms (+-0.0) are skipped.
        hidden_preactivations(wt, inp, n_in, n_hidden, n, pre, 0 if m else n_groups)
        logistic_rows(pre, n_hidden, n, hid)
        output_preactivations(wt, hid, n_in, n_hidden, 2, n, acc)
        logistic_rows(acc, 2, n, out)
        # The move: onto red it is a touch (undone, the turn kept, the episode over); onto a wall
        # or blue it is undone, the turn kept.
        for j in range(n):
            v_l = output_to_speed(out[0, j], w.vmax)
            v_r = output_to_speed(out[1, j], w.vmax)
            if w.motor_noise > 0.0:
                v_l += w.motor_noise * w.vmax * noise_uniform(key[j], t, MOTOR_NOISE_CHANNEL)
                v_r += w.motor_noise * w.vmax * noise_uniform(key[j], t, MOTOR_NOISE_CHANNEL + 1)
            v, omega = body_velocity(v_l, v_r, w.axle)
            nx[j] = x[j] + v * c[j] * w.dt
            ny[j] = y[j] + v * s[j] * w.dt
            th[j] = th[j] + omega * w.dt
            dx, dy = rx[j] - nx[j], ry[j] - ny[j]
            flag[j] = dx * dx + dy * dy < touch * touch
            dx, dy = bx[j] - nx[j], by[j] - ny[j]
            stay = ((nx[j] < r) | (ny[j] < r) | (nx[j] > w.arena - r) | (ny[j] > w.arena - r)
                    | (dx * dx + dy * dy < block * block) | (flag[j] != 0))
            x[j] = x[j] if stay else nx[j]
            y[j] = y[j] if stay else ny[j]
        for j in range(n - 1, -1, -1):  # from the end, so the lane moved in has been checked
            if flag[j]:
                _finish_lane(w, st, episode[j], j, t + 1, n_trials, fitness, steps)
                live -= 1
                _move_lane(st, wt, key, episode, live, j)
    for j in range(live):
        _finish_lane(w, st, episode[j], j, w.steps, n_trials, fitness, steps)


@numba.njit(cache=True, inline="always")
def _finish_lane(w: _World, st: np.ndarray, e: int, j: int, n_steps: int, n_trials: int,
                 fitness: np.ndarray, steps: np.ndarray) -> None:
    p, t = e // n_trials, e % n_trials
    fitness[p, t] = positioning_fitness(st[_X, j], st[_Y, j], st[_TH, j], st[_X0, j], st[_Y0, j],
                                        st[_RX, j], st[_RY, j], st[_BX, j], st[_BY, j], w.robot_r,
                                        w.red_r, w.norm_fixed, w.position_scale)
    steps[p, t] = n_steps


@numba.njit(cache=True, inline="always")
def _move_lane(st: np.ndarray, wt: np.ndarray, key: np.ndarray, episode: np.ndarray, src: int,
               dst: int) -> None:
    for f in range(st.shape[0]):
        st[f, dst] = st[f, src]
    for k in range(wt.shape[0]):
        wt[k, dst] = wt[k, src]
    key[dst] = key[src]
    episode[dst] = episode[src]


# compiled by a call below: mutmut must not wrap it
def _evaluate_lanes(w, params, n_hidden, cyl, start, keys, fitness, steps):  # pragma: no mutate block
    """Fill fitness and steps (P, T) with every network episode, in blocks of ``BLOCK`` lanes."""
    n_episodes = fitness.shape[0] * start.shape[0]
    for blk in numba.prange((n_episodes + BLOCK - 1) // BLOCK):
        first = blk * BLOCK
        _run_lanes(w, params, n_hidden, cyl, start, keys, first, min(BLOCK, n_episodes - first), fitness, steps)


_evaluate_lanes_serial, _evaluate_lanes_parallel = serial_and_parallel(_evaluate_lanes)


@numba.njit(cache=True)
def _evaluate_episodes(w, demo, params, n_hidden, driver, cyl, start, keys, fitness, steps):
    """Fill fitness and steps (P, T) episode by episode with the scalar kernel: the demonstrator's
    evaluation, and the reference that the batched kernel is held to."""
    n_trials = start.shape[0]
    no_rec2 = np.empty((0, 2))
    no_ir = np.empty((0, 1))
    no_pose = np.empty((0, 3))
    no_grad = np.empty(0)
    for job in range(fitness.shape[0] * n_trials):
        p = job // n_trials
        t = job % n_trials
        result = _episode(w, demo, params[p], n_hidden, driver, LEARN_NONE, 0.0, no_grad, cyl[t], start[t],
                          keys[t], no_ir, no_rec2, no_rec2, no_pose)
        fitness[p, t] = result[0]
        steps[p, t] = result[2]


@numba.njit(cache=True)
def _learn_trials(w, demo, params, n_hidden, driver, learn, lr, cyl, start, keys, grads, fitness, errors, steps):
    """Run the trials in order, learning from the demonstrator; per-trial results into the outputs."""
    no_rec2 = np.empty((0, 2))
    no_ir = np.empty((0, 1))
    no_pose = np.empty((0, 3))
    for t in range(start.shape[0]):
        result = _episode(w, demo, params, n_hidden, driver, learn, lr, grads[t], cyl[t], start[t], keys[t],
                          no_ir, no_rec2, no_rec2, no_pose)
        fitness[t] = result[0]
        errors[t] = result[1]
        steps[t] = result[2]


@numba.njit(cache=True)
def _record_trials(w, demo, params, n_hidden, driver, cyl, start, keys, rec_ir, rec_speeds, rec_teach,
                   rec_pose, fitness, steps, terminated):
    no_grad = np.empty(0)
    for t in range(start.shape[0]):
        result = _episode(w, demo, params, n_hidden, driver, LEARN_NONE, 0.0, no_grad, cyl[t], start[t],
                          keys[t], rec_ir[t], rec_speeds[t], rec_teach[t], rec_pose[t])
        fitness[t] = result[0]
        steps[t] = result[2]
        terminated[t] = result[3]


@numba.njit(cache=True)
def _inputs_batch(w, poses, cylinders, out, raw):
    ir = np.empty(w.sensor_cos.shape[0])
    for k in range(poses.shape[0]):
        th = poses[k, 2]
        ir[:] = 0.0  # _read_inputs leaves the scratch untouched when nothing is in range
        c, s = cos_sin(th)
        _read_inputs(w, poses[k, 0], poses[k, 1], th, c, s, cylinders[k],
                     np.uint64(0), 0, ir, out[k])
        for i in range(ir.shape[0]):
            raw[k, i] = min(max(ir[i], 0.0), 1.0)


@numba.njit(cache=True)
def _demo_batch(demo, poses, cylinders, out):
    for k in range(poses.shape[0]):
        out[k, 0], out[k, 1] = demonstrator_speeds(
            poses[k, 0], poses[k, 1], poses[k, 2], cylinders[k, RED, 0], cylinders[k, RED, 1],
            cylinders[k, BLUE, 0], cylinders[k, BLUE, 1], demo)


def _check_camera(config: PositioningConfig) -> None:
    """Raise ValueError for a camera the batched kernel's constants do not cover (see _SECTORS)."""
    shift = 0.5 - config.camera_first_sector_centre_deg / (360.0 / config.camera_sectors)
    if config.camera_sectors != _SECTORS or abs(shift) > _SECTORS:
        raise ValueError(f"the fast engine takes {_SECTORS} camera sectors whose first centre lies in "
                         f"[-345, 375] deg, got {config.camera_sectors} and {config.camera_first_sector_centre_deg}")


class FastPositioningEngine:
    """Batched, compiled evaluation and demonstration learning for the positioning task.

    The same methods and return types as ``FastExplorationEngine``; ``threads`` > 1 spreads the
    blocks of lanes of ``evaluate`` over numba threads without changing the results.
    """

    def __init__(self, config: PositioningConfig, shape: NetworkShape, threads: int = 1) -> None:
        if shape.n_inputs != config.network_inputs or shape.n_outputs != 2:
            raise ValueError(f"positioning needs a {config.network_inputs}-H-2 network, got {shape}")
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.config = config
        self.shape = shape
        self.threads = threads
        self._world = self.kernel_world(config)
        # Outside _World: a tuple inside the tuple is more than numba's parallel lanes kernel takes.
        self._demo = config.demonstrator_rule

    @classmethod
    def robots(cls, config: PositioningConfig, n: int) -> Robots:
        """``n`` robots of this engine stepped one control period per call (``Robots``)."""
        return Robots(_step_robots, cls.kernel_world(config), config.demonstrator_rule, n, config.network_inputs, 2,
                      np.zeros((n, 0)))

    @staticmethod
    def kernel_world(config: PositioningConfig) -> _World:
        """The validated ``config`` as the kernels read it."""
        config.validate()
        check_exponents(config.ir.wall_exponent, config.ir.cylinder_exponent)
        _check_camera(config)
        offsets = np.radians(config.ir_first_angle_deg + np.arange(config.n_ir) * 360.0 / config.n_ir)
        ir = config.ir
        return _World(
            table=ir.strength_table(), table_step=ir.table_step_mm / 1000.0,
            sensor_cos=np.cos(offsets), sensor_sin=np.sin(offsets), group_size=int(config.ir_group_size),
            wall_exp=int(ir.wall_exponent), cyl_exp=int(ir.cylinder_exponent),
            wall_range=ir.range_m(WALL), cyl_range=ir.range_m(CYLINDER),
            arena=float(config.arena_size), robot_r=float(config.robot_radius),
            red_r=float(config.red_radius), blue_r=float(config.blue_radius), axle=float(config.axle),
            vmax=float(config.max_wheel_speed), dt=float(config.dt), steps=int(config.trial_steps),
            sectors=int(config.camera_sectors),
            first_sector_centre=math.radians(config.camera_first_sector_centre_deg),
            camera_range=float(config.camera_range), norm_fixed=config.position_norm_scale > 0.0,
            position_scale=float(config.position_norm_scale or config.position_scale),
            sensor_noise=float(config.sensor_noise), motor_noise=float(config.motor_noise),
        )

    @property
    def steps_per_trial(self) -> int:
        """The longest a trial can run; episodes that touch red end sooner (see ``evaluate_with_steps``)."""
        return self.config.trial_steps

    @staticmethod
    def _arrays(trials: Trials) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.ascontiguousarray(trials.cylinders, dtype=np.float64),
                np.ascontiguousarray(trials.start, dtype=np.float64),
                np.ascontiguousarray(trials.noise_key, dtype=np.uint64))

    def evaluate_with_steps(self, params: np.ndarray, trials: Trials) -> tuple[np.ndarray, np.ndarray]:
        """(fitness (P, T), steps simulated (P, T) int64) of the P networks on each trial."""
        params = self.shape.checked_params(params, batched=True)
        fitness = np.empty((params.shape[0], len(trials)))
        steps = np.empty((params.shape[0], len(trials)), dtype=np.int64)
        kernel = _evaluate_lanes_serial
        if self.threads > 1:
            # numba.config sets NUMBA_NUM_THREADS from the environment at import, through globals().
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
            kernel = _evaluate_lanes_parallel
        kernel(self._world, params, self.shape.n_hidden, *self._arrays(trials), fitness, steps)
        return fitness, steps

    def evaluate(self, params: np.ndarray, trials: Trials) -> np.ndarray:
        """Fitness (P, T) of each of the P networks params (P, n_params) on each trial."""
        return self.evaluate_with_steps(params, trials)[0]

    def evaluate_demonstrator(self, trials: Trials) -> np.ndarray:
        """Fitness (T,) of the hand-designed demonstrator."""
        dummy = np.zeros((1, self.shape.n_params))
        fitness = np.empty((1, len(trials)))
        steps = np.empty((1, len(trials)), dtype=np.int64)
        _evaluate_episodes(self._world, self._demo, dummy, self.shape.n_hidden, int(Driver.DEMONSTRATOR),
                         *self._arrays(trials), fitness, steps)
        return fitness[0]

    def train_online(self, params: np.ndarray, trials: Trials, lr: float, driver: Driver) -> LearnResult:
        """Per-pattern backprop on the demonstrator's teaching inputs, trial after trial.

        ``Driver.DEMONSTRATOR``: offline learning (the demonstrator drives); ``Driver.NETWORK``:
        online (the learner drives while it learns).
        """
        new = self.shape.checked_params(params, batched=False).copy()
        n = len(trials)
        fitness, errors, steps = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
        _learn_trials(self._world, self._demo, new, self.shape.n_hidden, int(driver), LEARN_ONLINE, lr,
                      *self._arrays(trials), np.empty((n, 0)), fitness, errors, steps)
        return self._learn_result(new, fitness, errors, steps)

    def batch_updates(self, params: np.ndarray, trials: Trials, lr: float, driver: Driver) -> LearnResult:
        """Batch backprop: each trial's accumulated weight change (T, n), not applied."""
        params = self.shape.checked_params(params, batched=False)
        n = len(trials)
        grads = np.zeros((n, self.shape.n_params))
        fitness, errors, steps = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
        _learn_trials(self._world, self._demo, params, self.shape.n_hidden, int(driver), LEARN_BATCH, lr,
                      *self._arrays(trials), grads, fitness, errors, steps)
        return self._learn_result(grads, fitness, errors, steps)

    @staticmethod
    def _learn_result(params: np.ndarray, fitness: np.ndarray, errors: np.ndarray,
                      steps: np.ndarray) -> LearnResult:
        return LearnResult(params, fitness, float(errors.sum() / (2 * max(int(steps.sum()), 1))), steps)

    def rollout(self, params: np.ndarray | None, trials: Trials) -> Rollout:
        """Record every step of each trial; ``params`` None means the demonstrator drives."""
        driver = Driver.DEMONSTRATOR if params is None else Driver.NETWORK
        params = np.zeros(self.shape.n_params) if params is None else self.shape.checked_params(params, batched=False)
        n_t, n = len(trials), self.steps_per_trial
        ir = np.full((n_t, n, self.config.network_inputs), np.nan)
        speeds = np.full((n_t, n, 2), np.nan)
        teach = np.full((n_t, n, 2), np.nan)
        poses = np.full((n_t, n + 1, 3), np.nan)
        fitness = np.empty(n_t)
        steps = np.empty(n_t, dtype=np.int64)
        terminated = np.empty(n_t, dtype=np.bool_)
        _record_trials(self._world, self._demo, params, self.shape.n_hidden, int(driver), *self._arrays(trials),
                       ir, speeds, teach, poses, fitness, steps, terminated)
        return Rollout(ir, speeds, teach, poses, fitness, steps, terminated)

    def _poses(self, poses: np.ndarray, cylinders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)
        cylinders = np.ascontiguousarray(np.broadcast_to(cylinders, (poses.shape[0], 2, 2)), dtype=np.float64)
        return poses, cylinders

    def ir_readings(self, poses: np.ndarray, cylinders: np.ndarray) -> np.ndarray:
        """Network inputs (N, 32) of robots at poses (N, 3) with cylinders (N, 2, 2) [red, blue], no noise."""
        return self.sensor_readings(poses, cylinders)[0]

    def sensor_readings(self, poses: np.ndarray, cylinders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(network inputs (N, 32), the 24 individual IR sensors (N, 24)), without noise."""
        poses, cylinders = self._poses(poses, cylinders)
        out = np.empty((poses.shape[0], self.config.network_inputs))
        raw = np.empty((poses.shape[0], self.config.n_ir))
        _inputs_batch(self._world._replace(sensor_noise=0.0), poses, cylinders, out, raw)
        return out, raw

    def demonstrator_actions(self, poses: np.ndarray, cylinders: np.ndarray) -> np.ndarray:
        """The demonstrator's (left, right) wheel speeds (N, 2), m/s, at poses (N, 3)."""
        poses, cylinders = self._poses(poses, cylinders)
        out = np.empty((poses.shape[0], 2))
        _demo_batch(self._demo, poses, cylinders, out)
        return out
