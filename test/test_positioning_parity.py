"""Parity of the pymunk positioning engine with the fast numba engine, and its reset/step API.

Both engines share every scalar rule (IR response, sector binning, demonstrator, fitness, noise,
kinematics), so what these tests check is the geometry pymunk supplies (nearest points, overlaps,
ray casts for the camera's occlusion) and the step order, including how a trial ends.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from led_ros.core.network import NetworkShape
from led_ros.engines.pymunk_common import NetworkPolicy
from led_ros.tasks.positioning.fast_engine import FastPositioningEngine, Rollout
from led_ros.tasks.positioning.pymunk_engine import PymunkPositioningEngine
from led_ros.tasks.positioning.world import BLUE, RED, PositioningConfig, Trials, make_trials
from led_ros.worlds.ir import CYLINDER, WALL

SHAPE = NetworkShape(32, 6, 2)
CONFIG = PositioningConfig()
SHORT = dataclasses.replace(CONFIG, trial_steps=200)
RR, R_RED, R_BLUE = CONFIG.robot_radius, CONFIG.red_radius, CONFIG.blue_radius
RADII = {RED: R_RED, BLUE: R_BLUE}
SECTOR = math.pi / 6


def engines(config: PositioningConfig) -> tuple[FastPositioningEngine, PymunkPositioningEngine]:
    return FastPositioningEngine(config, SHAPE), PymunkPositioningEngine(config)


def one_trial(red, blue, start) -> Trials:
    return Trials(np.array([[red, blue]], dtype=float), np.array([start], dtype=float),
                  np.zeros(1, dtype=np.uint64), np.zeros((1, 2), dtype=np.int64), np.zeros(1, dtype=np.int64))


def constant_wheels(left: float, right: float) -> np.ndarray:
    """A network whose outputs are logistic(left), logistic(right) whatever it senses."""
    params = np.zeros(SHAPE.n_params)
    params[-2:] = (left, right)
    return params


FULL_AHEAD = constant_wheels(50.0, 50.0)  # logistic(50) == 1.0 exactly: both wheels at +vmax


def roaming_network(seed: int) -> np.ndarray:
    """A random 32-6-2 network with forward-biased outputs: it drives around and reacts to inputs."""
    params = np.random.default_rng(seed).uniform(-1.0, 1.0, SHAPE.n_params)
    params[-2:] += 1.0
    return params


def bumping_network(seed: int) -> np.ndarray:
    """Small random weights and strong forward biases: it drives nearly straight into the walls."""
    rng = np.random.default_rng(seed)
    params = rng.uniform(-0.5, 0.5, SHAPE.n_params)
    params[-2:] = 2.0 + rng.uniform(-0.1, 0.1, 2)
    return params


def blocked_steps(rollout: Rollout) -> np.ndarray:
    """(T, N) steps whose move the fast engine undid at a wall or blue (not the final touch of red)."""
    stayed = np.all(rollout.poses[:, 1:, :2] == rollout.poses[:, :-1, :2], axis=2)
    driven = rollout.speeds.sum(axis=2) != 0.0  # NaN past the end compares unequal: masked below
    n = rollout.speeds.shape[1]
    real = np.arange(n)[None, :] < (rollout.steps - rollout.terminated)[:, None]
    return stayed & driven & real


# --- 1. network inputs on random poses and worlds ----------------------------------------------


def random_scenes(config: PositioningConfig, n_worlds: int, per_world: int,
                  seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Valid robot poses (N, 3) with their worlds' cylinders (N, 2, 2), red and blue anywhere.

    Per world, poses cycle through six kinds: uniform in free space; within IR range of a wall; of
    a corner; of a cylinder; and two kinds behind one cylinder as seen from the other (on a line
    from the back cylinder past the front one, turned so that their angular intervals mostly
    overlap), one within IR range of the front cylinder and one up to 1.5 m from it, so that the
    back cylinder is partly or fully hidden.
    """
    rng = np.random.default_rng(seed)
    size = config.arena_size
    wall_near = config.ir.range_m(WALL) + 0.005
    cyl_near = config.ir.range_m(CYLINDER) + 0.005
    poses, worlds = [], []

    def valid(p: np.ndarray, cyl: np.ndarray) -> bool:
        return (bool(np.all(p >= RR) and np.all(p <= size - RR))
                and all(math.dist(p, cyl[k]) >= RR + RADII[k] for k in (RED, BLUE)))

    for _ in range(n_worlds):
        while True:  # two cylinders that do not overlap, well inside the arena
            cyl = rng.uniform(0.4, size - 0.4, (2, 2))
            if math.dist(cyl[RED], cyl[BLUE]) > R_RED + R_BLUE + 0.02:
                break
        for k in range(per_world):
            mode = k % 6
            while True:
                p = rng.uniform(RR, size - RR, 2)
                if mode == 1:
                    axis = rng.integers(2)
                    gap = rng.uniform(0.0, wall_near)
                    p[axis] = RR + gap if rng.random() < 0.5 else size - RR - gap
                elif mode == 2:
                    p = RR + rng.uniform(0.0, wall_near, 2)
                    p = np.where(rng.random(2) < 0.5, p, size - p)
                elif mode == 3:
                    c = rng.integers(2)
                    a = rng.uniform(-math.pi, math.pi)
                    p = cyl[c] + (RR + RADII[c] + rng.uniform(0.0, cyl_near)) * np.array([math.cos(a), math.sin(a)])
                elif mode in (4, 5):
                    # On a line from the back cylinder K past the front one F, turned so that F's
                    # centre appears at a bearing eps from K's, |eps| up to 1.2 times the sum of
                    # their half-widths: mostly overlapping intervals, partly or fully hidden.
                    front = rng.integers(2)
                    back = 1 - front
                    u = cyl[front] - cyl[back]
                    s = math.hypot(*u)
                    d_f = RR + RADII[front] + (rng.uniform(0.0, cyl_near) if mode == 4 else rng.uniform(0.0, 1.5))
                    half = math.asin(RADII[front] / d_f) + math.asin(RADII[back] / (s + d_f))
                    eps = rng.uniform(-1.2, 1.2) * half
                    a = math.atan2(u[1], u[0]) + math.asin(min(1.0, d_f * abs(math.sin(eps)) / s)) * np.sign(eps)
                    p = cyl[back] + (s + d_f) * np.array([math.cos(a), math.sin(a)])
                if valid(p, cyl):
                    break
            poses.append([p[0], p[1], rng.uniform(-math.pi, math.pi)])
            worlds.append(cyl)
    return np.array(poses), np.array(worlds)


def visible_angles(inputs: np.ndarray, poses: np.ndarray, cylinders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(visible, unoccluded) angular width (N, 2) of red and blue: from the sectors, and in closed form."""
    visible = np.stack([inputs[:, 8:20].sum(axis=1), inputs[:, 20:32].sum(axis=1)], axis=1) * SECTOR
    dist = np.hypot(*(cylinders - poses[:, None, :2]).transpose(2, 0, 1))
    full = 2.0 * np.arcsin(np.array([R_RED, R_BLUE]) / dist)
    return visible, full


def test_network_inputs_agree_on_random_poses_and_worlds() -> None:
    fast, pym = engines(CONFIG)
    poses, cylinders = random_scenes(CONFIG, n_worlds=200, per_world=6, seed=1)
    assert poses.shape[0] >= 1000
    a, a_raw = fast.sensor_readings(poses, cylinders)
    b, b_raw = pym.sensor_readings(poses, cylinders)
    # The IR must actually be exercised: active, partly saturated and partly graded groups.
    ir = a[:, :8]
    assert np.mean(ir.max(axis=1) > 0.0) > 0.5
    assert np.any(a_raw == 1.0) and np.mean((ir > 0.0) & (ir < 1.0)) > 0.1
    # And so must occlusion: one cylinder partly hidden in many scenes, fully hidden in some.
    visible, full = visible_angles(a, poses, cylinders)
    hidden = visible < full - 1e-9
    partly = hidden & (visible > 1e-9)
    assert np.mean(hidden.any(axis=1)) > 0.25
    assert partly.any(axis=1).sum() > 100 and (hidden & ~partly).any(axis=1).sum() > 100
    # 1e-6 (the bound asked): the same rules on the same geometry.  pymunk's nearest points and
    # distances differ from the closed forms by rounding (~1e-16 m), which the steepest IR slope
    # (~1.2e3 per m) keeps below 1e-12; the camera's pieces have the same asin/atan2 endpoints and
    # differ only in summation (~1e-15 per sector).  The occlusion decisions are exact: along a ray
    # the two entry points are at least the cylinders' gap apart (> 2 cm here), far beyond rounding.
    np.testing.assert_allclose(b_raw, a_raw, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(b, a, rtol=0.0, atol=1e-6)
    print(f"inputs, {len(poses)} scenes: max |pymunk - fast| = {np.abs(b - a).max():.1e}; "
          f"{np.mean(hidden.any(axis=1)):.0%} with occlusion")


def test_camera_range_hides_far_cylinders_in_both_engines() -> None:
    ranged = dataclasses.replace(CONFIG, camera_range=1.0)
    fast, pym = engines(ranged)
    poses, cylinders = random_scenes(ranged, n_worlds=60, per_world=6, seed=2)
    a, b = fast.ir_readings(poses, cylinders), pym.ir_readings(poses, cylinders)
    dist = np.hypot(*(cylinders - poses[:, None, :2]).transpose(2, 0, 1))
    assert np.any(dist > 1.0) and np.any(dist <= 1.0)
    # Beyond the range a cylinder is not seen, and (the fast engine's rule) hides nothing either.
    assert np.all(b[dist[:, RED] > 1.0, 8:20] == 0.0) and np.all(b[dist[:, BLUE] > 1.0, 20:32] == 0.0)
    np.testing.assert_allclose(b, a, rtol=0.0, atol=1e-6)  # 1e-6: as in the test above


# --- 2-3. trajectories, fitness and trial ends -----------------------------------------------


@pytest.mark.parametrize("driver", ["demonstrator", "network"])
def test_collision_free_trajectories_agree(driver: str) -> None:
    fast, pym = engines(SHORT)
    trials = make_trials(SHORT, 202, 30)
    params = None if driver == "demonstrator" else roaming_network(3)
    policy = None if params is None else NetworkPolicy(SHAPE, params)
    rollout = fast.rollout(params, trials)
    free = ~blocked_steps(rollout).any(axis=1)
    compared = 0
    for k in np.flatnonzero(free):
        episode = pym.run_episode(policy, trials, int(k))
        n = int(rollout.steps[k])
        assert episode.steps == n and episode.terminated == rollout.terminated[k]
        assert not episode.collided[:n - int(episode.terminated)].any()
        # 1e-9 m and rad over 200 steps (the bound asked): pymunk's kinematic Euler step is the
        # fast engine's to the bit; only the inputs (~1e-15, see above) and the network (numpy vs
        # compiled loop) round differently, and that barely grows in 200 steps.
        np.testing.assert_allclose(episode.poses, rollout.poses[k, :n + 1], rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(episode.ir, rollout.ir[k, :n], rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(episode.teaching, rollout.teaching[k, :n], rtol=0.0, atol=1e-9)
        assert episode.fitness == pytest.approx(rollout.fitness[k], abs=1e-9)  # fitness of a 1e-9 pose
        compared += 1
    assert compared >= 10
    if driver == "demonstrator":  # its trials mostly end by touching red: those ends are compared too
        assert rollout.terminated[free].sum() >= 5


READINGS = {"default": {}, "readings": {"position_norm": "arena", "demonstrator_side": "toward-blue",
                                        "demonstrator_alpha_frame": "robot", "demonstrator_line": "segment",
                                        "demonstrator_vmin": 0.0}}


@pytest.mark.parametrize("readings", READINGS, ids=str)
def test_demonstrator_mean_fitness_and_trial_ends_agree(readings: str) -> None:
    config = dataclasses.replace(CONFIG, **READINGS[readings])
    fast, pym = engines(config)
    trials = make_trials(config, 303, 100)
    rollout = fast.rollout(None, trials)
    start = time.perf_counter()
    fitness, steps = pym.evaluate_with_steps(None, None, trials)
    seconds = time.perf_counter() - start
    print(f"demonstrator mean fitness over 100 trials: fast {rollout.fitness.mean():.6f}, "
          f"pymunk {fitness.mean():.6f}; {steps.sum()} steps ({steps.sum() / seconds:.0f} steps/s)")
    # 2% (the bound asked of the mean).  In fact every trial agrees: the demonstrator reads the exact
    # state, so both engines take bit-identical steps, and the touch (the same strict comparison of
    # squared distances) happens on the same step.
    assert abs(fitness.mean() - rollout.fitness.mean()) <= 0.02 * rollout.fitness.mean()
    np.testing.assert_array_equal(steps, rollout.steps)
    assert rollout.terminated.all() or readings != "default"
    np.testing.assert_allclose(fitness, rollout.fitness, rtol=0.0, atol=1e-12)


def test_full_network_episodes_with_collisions_agree() -> None:
    fast, pym = engines(CONFIG)
    trials = make_trials(CONFIG, 404, 3)
    params = bumping_network(7)
    rollout = fast.rollout(params, trials)
    blocked = blocked_steps(rollout)
    assert blocked.sum() > 300  # it bumps into the walls a lot ...
    assert rollout.terminated.any() and not rollout.terminated.all()  # ... and runs into red once
    for k in range(len(trials)):
        episode = pym.run_episode(NetworkPolicy(SHAPE, params), trials, k)
        n = int(rollout.steps[k])
        # Exact: both engines decide every overlap with the same (or an equivalent) comparison,
        # and the trajectories differ by ~1e-13 m, so no decision flips in these fixed trials.
        assert episode.steps == n and episode.terminated == rollout.terminated[k]
        moves = n - int(episode.terminated)  # the final touch is undone too, but is not a block
        np.testing.assert_array_equal(episode.collided[:moves], blocked[k, :moves])
        np.testing.assert_allclose(episode.poses, rollout.poses[k, :n + 1], rtol=0.0, atol=1e-9)


def test_noisy_trials_replay_identically() -> None:
    noisy = dataclasses.replace(SHORT, sensor_noise=0.05, motor_noise=0.1)
    fast, pym = engines(noisy)
    trials = make_trials(noisy, 505, 3)
    clean = FastPositioningEngine(SHORT, SHAPE).rollout(None, trials)
    rollout = fast.rollout(None, trials)
    for k in range(len(trials)):
        episode = pym.run_episode(None, trials, k)
        n = int(rollout.steps[k])
        m = min(n, int(clean.steps[k]))
        assert np.abs(rollout.poses[k, :m] - clean.poses[k, :m]).max() > 1e-3  # the noise matters
        assert episode.steps == n
        # 1e-9: the same hash noise enters at the same places; see the collision-free test.
        np.testing.assert_allclose(episode.ir, rollout.ir[k, :n], rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(episode.speeds, rollout.speeds[k, :n], rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(episode.poses, rollout.poses[k, :n + 1], rtol=0.0, atol=1e-9)


# --- 4. hand-placed camera scenes --------------------------------------------------------------


def observe(pym: PymunkPositioningEngine, red, blue, pose) -> tuple[np.ndarray, np.ndarray]:
    """(red sectors (12,), blue sectors (12,)) of the pymunk engine's first observation."""
    obs = pym.reset(one_trial(red, blue, pose))
    return obs[8:20], obs[20:32]


def sectors(values: dict[int, float]) -> np.ndarray:
    out = np.zeros(12)
    for j, v in values.items():
        out[j] = v
    return out


def test_camera_cylinder_straight_ahead_and_behind() -> None:
    fast, pym = engines(CONFIG)
    pose = (2.5, 2.0, math.pi / 2)  # facing +y
    red, blue = (2.5, 3.0), (2.5, 1.2)  # red 1 m ahead, blue 0.8 m behind
    seen_red, seen_blue = observe(pym, red, blue, pose)
    # 1e-12: closed forms against pymunk's geometry, rounding only.
    np.testing.assert_allclose(seen_red, sectors({0: 2 * math.asin(R_RED / 1.0) / SECTOR}), atol=1e-12)
    np.testing.assert_allclose(seen_blue, sectors({6: 2 * math.asin(R_BLUE / 0.8) / SECTOR}), atol=1e-12)
    np.testing.assert_allclose(pym.observation, fast.ir_readings(np.array([pose]), np.array([[red, blue]]))[0],
                               atol=1e-12)


@pytest.mark.parametrize("front", [RED, BLUE])
def test_camera_cylinder_hidden_behind_the_other(front: int) -> None:
    pym = PymunkPositioningEngine(CONFIG)
    pose = (2.5, 1.0, math.pi / 2)
    near, far = (2.5, 1.5), (2.5, 3.0)  # 0.5 m and 2 m ahead, on the same line
    red, blue = (near, far) if front == RED else (far, near)
    seen = observe(pym, red, blue, pose)
    # The nearer cylinder's 2 asin(r / 0.5) (>= 13.8 deg) covers the farther's (<= 4.9 deg) entirely.
    np.testing.assert_allclose(seen[front], sectors({0: 2 * math.asin(RADII[front] / 0.5) / SECTOR}), atol=1e-12)
    np.testing.assert_array_equal(seen[1 - front], np.zeros(12))


def test_camera_cylinder_partly_hidden() -> None:
    fast, pym = engines(CONFIG)
    pose = (2.5, 1.0, math.pi / 2)
    h_red = math.asin(R_RED / 0.5)
    h_blue = math.asin(R_BLUE / 1.0)
    red = (2.5, 1.5)  # straight ahead, [-h_red, h_red]
    # Blue 1 m away, centred at bearing h_red to the left: its right half is behind red.
    blue = (2.5 + math.cos(math.pi / 2 + h_red), 1.0 + math.sin(math.pi / 2 + h_red))
    seen_red, seen_blue = observe(pym, red, blue, pose)
    np.testing.assert_allclose(seen_red, sectors({0: 2 * h_red / SECTOR}), atol=1e-12)
    np.testing.assert_allclose(seen_blue, sectors({0: h_blue / SECTOR}), atol=1e-12)  # only [h_red, h_red + h_blue]
    np.testing.assert_allclose(pym.observation, fast.ir_readings(np.array([pose]), np.array([[red, blue]]))[0],
                               atol=1e-12)


def test_camera_cylinder_straddling_two_sectors() -> None:
    pym = PymunkPositioningEngine(CONFIG)
    pose = (2.0, 2.0, 0.0)
    d = 1.2
    red = (2.0 + d * math.cos(SECTOR / 2), 2.0 + d * math.sin(SECTOR / 2))  # on the 15 deg boundary
    blue = (2.0 + d * math.cos(math.radians(100)), 2.0 + d * math.sin(math.radians(100)))  # inside sector 3
    seen_red, seen_blue = observe(pym, red, blue, pose)
    half = math.asin(R_RED / d) / SECTOR
    # 1e-12: the boundary bearing is 15 deg up to rounding, so each side gets half of red's width.
    np.testing.assert_allclose(seen_red, sectors({0: half, 1: half}), atol=1e-12)
    np.testing.assert_allclose(seen_blue, sectors({3: 2 * math.asin(R_BLUE / d) / SECTOR}), atol=1e-12)


# --- 5. API, terminated and truncated ----------------------------------------------------------


def test_reset_step_api_errors() -> None:
    config = dataclasses.replace(SHORT, trial_steps=5)
    pym = PymunkPositioningEngine(config)
    trials = make_trials(config, 606, 2)
    with pytest.raises(RuntimeError, match="reset"):
        pym.step((0.0, 0.0))
    for name in ("pose", "observation", "steps", "fitness", "cylinders", "terminated"):
        with pytest.raises(RuntimeError, match="reset"):
            getattr(pym, name)
    with pytest.raises(RuntimeError, match="reset"):
        pym.demonstrator_action()
    with pytest.raises(IndexError):
        pym.reset(trials, 2)
    obs = pym.reset(trials, 1)
    assert obs.shape == (config.network_inputs,)
    np.testing.assert_array_equal(pym.pose, trials.start[1])
    np.testing.assert_array_equal(pym.cylinders, trials.cylinders[1])
    assert pym.steps == 0 and not pym.terminated and not pym.done
    assert pym.fitness == 0.0  # at the start dP = 1: (1 - dP)(1 - dO) = 0
    for bad in ((0.1,), (0.1, 0.1, 0.1), np.zeros((2, 1)), (math.nan, 0.0), (0.0, math.inf)):
        with pytest.raises(ValueError):
            pym.step(bad)
    with pytest.raises(ValueError, match="32-H-2"):
        pym.run_episode(NetworkPolicy(NetworkShape(6, 6, 2), np.zeros(NetworkShape(6, 6, 2).n_params)), trials)
    with pytest.raises(ValueError, match="NetworkShape"):
        pym.evaluate(np.zeros(SHAPE.n_params), None, trials)


def test_truncated_after_trial_steps() -> None:
    config = dataclasses.replace(SHORT, trial_steps=5)
    pym = PymunkPositioningEngine(config)
    trials = make_trials(config, 606, 2)
    pym.reset(trials, 1)
    result = pym.step((5.0, -5.0))  # clipped to +-max_wheel_speed: a turn on the spot
    np.testing.assert_array_equal(result.info["wheel_speeds"], [config.max_wheel_speed, -config.max_wheel_speed])
    np.testing.assert_allclose(result.info["pose"][:2], trials.start[1, :2], atol=1e-15)
    assert result.info["step"] == 1 and not result.terminated and not result.truncated
    for _ in range(3):
        result = pym.step((0.1, -0.1))
        assert not result.terminated and not result.truncated
    result = pym.step((0.1, -0.1))
    assert result.truncated and not result.terminated and result.info["step"] == 5 and pym.done
    assert result.fitness == pym.fitness
    with pytest.raises(RuntimeError, match="truncated"):
        pym.step((0.0, 0.0))
    pym.reset(trials, 0)  # a new trial can start after the end
    assert pym.steps == 0 and not pym.done
    np.testing.assert_array_equal(pym.pose, trials.start[0])


def test_touching_red_terminates_at_the_pose_before_the_touch() -> None:
    fast, pym = engines(CONFIG)
    red, blue = (2.5, 3.25), CONFIG.blue_position
    start = (2.5, 3.25 - RR - R_RED - 0.02, math.pi / 2)  # 2 cm short of red, facing it
    trials = one_trial(red, blue, start)
    step = CONFIG.max_wheel_speed * CONFIG.dt  # 1.35 cm
    pym.reset(trials)
    first = pym.step((1.0, 1.0))  # clipped to full ahead
    assert not first.terminated and not first.truncated and not first.info["collided"]
    second = pym.step((1.0, 1.0))  # would overlap red: undone, and the trial ends
    assert second.terminated and not second.truncated
    assert second.info["collided"] and second.info["touched_red"] and pym.terminated and pym.done
    np.testing.assert_allclose(second.info["pose"], (2.5, start[1] + step, math.pi / 2), atol=1e-15)
    assert second.fitness == pym.fitness > 0.0
    with pytest.raises(RuntimeError, match="terminated"):
        pym.step((0.0, 0.0))
    # The fast engine ends the same trial on the same step at the same pose with the same fitness.
    rollout = fast.rollout(FULL_AHEAD, trials)
    episode = pym.run_episode(NetworkPolicy(SHAPE, FULL_AHEAD), trials)
    assert episode.steps == rollout.steps[0] == 2 and episode.terminated and rollout.terminated[0]
    assert episode.collided.tolist() == [False, True]
    np.testing.assert_array_equal(episode.poses, rollout.poses[0, :3])
    assert episode.fitness == rollout.fitness[0] == second.fitness
    # A touch on the last step is both: terminated (the MDP ended) and truncated (time is up), as
    # Gymnasium's TimeLimit reports it.
    pym2 = PymunkPositioningEngine(dataclasses.replace(CONFIG, trial_steps=2))
    pym2.reset(trials)
    pym2.step((1.0, 1.0))
    last = pym2.step((1.0, 1.0))
    assert last.terminated and last.truncated


def test_walls_and_blue_block_without_ending_the_trial() -> None:
    pym = PymunkPositioningEngine(CONFIG)
    blue = CONFIG.blue_position
    for start in ((RR + 0.005, 1.0, math.pi), (blue[0], blue[1] - RR - R_BLUE - 0.005, math.pi / 2)):
        pym.reset(one_trial((1.5, 2.0), blue, start))
        result = pym.step((0.27, 0.27))
        assert result.info["collided"] and not result.info["touched_red"]
        assert not result.terminated and not result.truncated
        np.testing.assert_array_equal(result.info["pose"], start)


def test_touching_exactly_is_not_a_touch_but_overlap_is() -> None:
    # Dyadic radii, speed and dt make every position exact: the first step ends exactly touching
    # red, the second would overlap it by 1/256 m.  Both engines compare squared distances strictly.
    config = dataclasses.replace(CONFIG, robot_radius=0.03125, red_radius=0.015625, max_wheel_speed=0.0625,
                                 demonstrator_vmax=0.0625, demonstrator_vmin=-0.0625, dt=0.0625, trial_steps=4)
    fast, pym = engines(config)
    gap = config.robot_radius + config.red_radius
    trials = one_trial((1.0, 1.0), config.blue_position, (1.0 - gap - 1 / 256, 1.0, 0.0))
    episode = pym.run_episode(NetworkPolicy(SHAPE, FULL_AHEAD), trials)
    rollout = fast.rollout(FULL_AHEAD, trials)
    assert episode.steps == rollout.steps[0] == 2 and episode.terminated and rollout.terminated[0]
    assert episode.poses[1, 0] == 1.0 - gap  # exactly touching after step 1
    np.testing.assert_array_equal(episode.poses, rollout.poses[0, :3])


def test_network_episode_speed() -> None:
    pym = PymunkPositioningEngine(CONFIG)
    trials = make_trials(CONFIG, 707, 1)
    start = time.perf_counter()
    _, steps = pym.evaluate_with_steps(roaming_network(13), SHAPE, trials)
    rate = steps.sum() / (time.perf_counter() - start)
    print(f"pymunk network-driven episode: {steps.sum()} steps, {rate:.0f} steps/s")
    assert steps.sum() >= 500  # long enough to measure
    assert rate > 500  # generous: the sim node needs 20 steps/s (dt = 50 ms)
