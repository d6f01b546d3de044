"""The fast positioning engine against the numpy reference network and the world's rules."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from led_ros.core import network
from led_ros.core.network import NetworkShape
from led_ros.core.patterns import Driver
from led_ros.tasks.positioning.fast_engine import FastPositioningEngine
from led_ros.tasks.positioning.world import (
    PositioningConfig,
    Trials,
    camera_view,
    make_trials,
    positioning_fitness,
)
from led_ros.worlds.drive import output_to_speed, speed_to_target

SHAPE = NetworkShape(32, 6, 2)
# dP against the starting distance: the mechanics tests need fitness that tells episodes apart, and
# the calibrated 5 cm scale gives most of these short episodes 0.
CFG = PositioningConfig(position_norm="initial")
SHORT = dataclasses.replace(CFG, trial_steps=300)
R, RR, RB = CFG.robot_radius, CFG.red_radius, CFG.blue_radius


@pytest.fixture(scope="module")
def engine() -> FastPositioningEngine:
    return FastPositioningEngine(CFG, SHAPE)


@pytest.fixture(scope="module")
def short() -> FastPositioningEngine:
    return FastPositioningEngine(SHORT, SHAPE)


@pytest.fixture(scope="module")
def trials() -> Trials:
    return make_trials(CFG, 11, 9)


@pytest.fixture(scope="module")
def population() -> np.ndarray:
    return np.random.default_rng(5).standard_normal((6, SHAPE.n_params))


def one_trial(red, start, blue=CFG.blue_position) -> Trials:
    cylinders = np.array([[red, blue]], dtype=float)
    return Trials(cylinders, np.array([start], dtype=float), np.zeros(1, dtype=np.uint64),
                  np.zeros((1, 2), dtype=np.int64), np.zeros(1, dtype=np.int64))


def constant_wheels(left: float, right: float) -> np.ndarray:
    """A network whose outputs are logistic(left), logistic(right) whatever it senses."""
    params = np.zeros(SHAPE.n_params)
    params[-2:] = (left, right)
    return params


def final_poses(rollout):
    return rollout.poses[np.arange(len(rollout.steps)), rollout.steps]


def fitness_at(poses, trials):
    return np.array([positioning_fitness(p[0], p[1], p[2], s[0], s[1], c[0, 0], c[0, 1], c[1, 0], c[1, 1],
                                         R, RR, CFG.position_norm_scale > 0, CFG.position_norm_scale)
                     for p, s, c in zip(poses, trials.start, trials.cylinders)])


# --- episodes ----------------------------------------------------------------------------------


def test_demonstrator_episodes_end_on_touching_red(engine, trials):
    rollout = engine.rollout(None, trials)
    assert rollout.terminated.all()
    assert np.all(rollout.steps < CFG.trial_steps) and np.all(rollout.steps > 10)
    final = final_poses(rollout)
    # It stops where its next move would have touched: within one step (at most vmax/2 * dt) of red.
    gap = np.hypot(*(final[:, :2] - trials.red).T) - (R + RR)
    assert np.all(gap >= 0) and np.all(gap <= CFG.demonstrator_vmax / 2 * CFG.dt + 1e-12)
    np.testing.assert_allclose(rollout.fitness, fitness_at(final, trials), rtol=0, atol=1e-15)
    assert rollout.fitness.mean() > 0.9
    # Rows past the end are NaN, rows before are finite.
    for t, n in enumerate(rollout.steps):
        assert np.all(np.isfinite(rollout.poses[t, : n + 1])) and np.all(np.isnan(rollout.poses[t, n + 1 :]))
        assert np.all(np.isfinite(rollout.ir[t, :n])) and np.all(np.isnan(rollout.ir[t, n:]))
    np.testing.assert_array_equal(engine.evaluate_demonstrator(trials), rollout.fitness)


def test_driving_straight_into_red_from_behind_ends_at_the_touch(engine):
    # Red 0.5 m straight ahead, blue beyond it: the robot drives at full speed onto the target.
    trial = one_trial((2.5, 3.0), (2.5, 2.5, math.pi / 2))
    params = constant_wheels(25.0, 25.0)
    rollout = engine.rollout(params, trial)
    step = output_to_speed(1 / (1 + math.exp(-25.0)), CFG.max_wheel_speed) * CFG.dt
    moves = math.floor((0.5 - (R + RR)) / step)  # moves that keep clear of red
    assert rollout.terminated[0] and rollout.steps[0] == moves + 1
    final = final_poses(rollout)[0]
    assert final == pytest.approx((2.5, 2.5 + moves * step, math.pi / 2))
    left = 0.5 - (R + RR) - moves * step
    assert rollout.fitness[0] == pytest.approx(1 - left / (0.5 - (R + RR)))
    fitness, steps = engine.evaluate_with_steps(params[None], trial)
    assert fitness[0, 0] == rollout.fitness[0] and steps[0, 0] == moves + 1


def test_blue_and_walls_block_the_move_but_do_not_end_the_trial():
    world = dataclasses.replace(CFG, trial_steps=5)
    eng = FastPositioningEngine(world, SHAPE)
    gap = 1e-4
    # Facing blue at point-blank range, turning slightly right while pushing forward.
    trial = one_trial((1.0, 1.0), (2.5, 4.0 - R - RB - gap, math.pi / 2))
    rollout = eng.rollout(constant_wheels(10.0, 8.0), trial)
    assert not rollout.terminated[0] and rollout.steps[0] == 5
    np.testing.assert_array_equal(rollout.poses[0, :, :2], np.repeat(trial.start[:, :2], 6, axis=0))
    assert np.all(np.diff(rollout.poses[0, :, 2]) < 0)
    # Same against the left wall.
    trial = one_trial((1.0, 1.0), (R + gap, 2.0, math.pi))
    rollout = eng.rollout(constant_wheels(10.0, 8.0), trial)
    np.testing.assert_array_equal(rollout.poses[0, :, :2], np.repeat(trial.start[:, :2], 6, axis=0))


def test_robot_never_overlaps_and_respects_speed_limits(short, trials, population):
    for params in (population[0], population[1], None):
        rollout = short.rollout(params, trials)
        for t, n in enumerate(rollout.steps):
            xy = rollout.poses[t, : n + 1, :2]
            assert np.all((xy >= R) & (xy <= CFG.arena_size - R))
            assert np.hypot(*(xy - trials.red[t]).T).min() >= R + RR
            assert np.hypot(*(xy - trials.blue[t]).T).min() >= R + RB
            step = np.hypot(*np.diff(xy, axis=0).T)
            assert step.max(initial=0.0) <= CFG.max_wheel_speed * CFG.dt + 1e-12
            inputs = rollout.ir[t, :n]
            assert inputs.shape[1] == 32 and inputs.min() >= 0.0 and inputs.max() <= 1.0


# --- network and learning against the reference -----------------------------------------------


def test_rollout_actions_are_the_reference_network(short, trials, population):
    rollout = short.rollout(population[0], trials)
    for t in range(len(trials)):
        inputs, _ = rollout.patterns(t)
        expected = output_to_speed(network.forward(SHAPE, population[0], inputs), CFG.max_wheel_speed)
        np.testing.assert_allclose(rollout.speeds[t, : rollout.steps[t]], expected, rtol=0, atol=1e-12)


def test_evaluate_matches_rollout(short, trials, population):
    fitness, steps = short.evaluate_with_steps(population, trials)
    assert fitness.shape == (6, 9) and steps.shape == (6, 9)
    np.testing.assert_array_equal(short.evaluate(population, trials), fitness)
    assert np.all((fitness >= 0) & (fitness <= 1))
    for p in (0, 4):
        rollout = short.rollout(population[p], trials)
        np.testing.assert_array_equal(fitness[p], rollout.fitness)
        np.testing.assert_array_equal(steps[p], rollout.steps)
        np.testing.assert_allclose(rollout.fitness, fitness_at(final_poses(rollout), trials), atol=1e-15)


def test_threads_do_not_change_results(trials, population):
    serial = FastPositioningEngine(SHORT, SHAPE, threads=1)
    parallel = FastPositioningEngine(SHORT, SHAPE, threads=2)
    population = np.vstack([population, constant_wheels(25.0, 25.0)])  # one that touches red
    a, sa = serial.evaluate_with_steps(population, trials)
    b, sb = parallel.evaluate_with_steps(population, trials)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa, sb)


def test_batch_updates_are_the_reference_batch_gradient(engine, short, trials, population):
    # Network driving (full-length episodes) and demonstrator driving (episodes end on the touch).
    for eng, driver, params in ((short, Driver.NETWORK, population[2]), (engine, Driver.DEMONSTRATOR, None)):
        result = eng.batch_updates(population[2], trials, 0.2, driver)
        rollout = eng.rollout(params, trials)
        np.testing.assert_array_equal(result.steps, rollout.steps)
        np.testing.assert_array_equal(result.fitness, rollout.fitness)
        assert result.params.shape == (len(trials), SHAPE.n_params)
        sq = 0.0
        for t in range(len(trials)):
            inputs, teaching = rollout.patterns(t)
            targets = speed_to_target(teaching, CFG.max_wheel_speed)
            expected = network.backprop_batch(SHAPE, population[2], inputs, targets, 0.2)
            np.testing.assert_allclose(result.params[t], expected, rtol=1e-10, atol=1e-12)
            sq += np.sum((targets - network.forward(SHAPE, population[2], inputs)) ** 2)
        assert result.mse == pytest.approx(sq / (2 * rollout.steps.sum()), rel=1e-10)
    assert np.all(result.steps < CFG.trial_steps)


def test_offline_learning_is_per_pattern_backprop_on_the_demonstrators_pairs(engine, trials, population):
    some = trials.subset(slice(0, 3))
    demo = engine.rollout(None, some)
    learned = engine.train_online(population[0], some, 0.2, Driver.DEMONSTRATOR)
    inputs = np.concatenate([demo.patterns(t)[0] for t in range(3)])
    targets = speed_to_target(np.concatenate([demo.patterns(t)[1] for t in range(3)]), CFG.max_wheel_speed)
    reference = network.backprop_online(SHAPE, population[0], inputs, targets, lr=0.2)
    np.testing.assert_allclose(learned.params, reference, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(learned.fitness, demo.fitness)
    np.testing.assert_array_equal(learned.steps, demo.steps)
    assert learned.steps.sum() == len(inputs) < 3 * CFG.trial_steps


def test_online_learning_trains_the_driving_network(trials, population):
    """Two steps replayed by hand: the second pattern is read at the pose the learner's own first
    output reached, and both updates are the reference's."""
    two = FastPositioningEngine(dataclasses.replace(CFG, trial_steps=2), SHAPE)
    one = trials.subset(slice(0, 1))
    params = population[3].copy()
    learned = two.train_online(params, one, 0.2, Driver.NETWORK)
    inputs, teaching = two.rollout(params, one).patterns(0)
    assert len(inputs) == 2
    expected = params
    for t in range(2):
        expected = network.backprop_online(SHAPE, expected, inputs[t:t + 1],
                                           speed_to_target(teaching[t:t + 1], CFG.max_wheel_speed), lr=0.2)
    np.testing.assert_allclose(learned.params, expected, rtol=0, atol=1e-12)
    demo_inputs, _ = two.rollout(None, one).patterns(0)
    assert not np.allclose(demo_inputs[1], inputs[1])
    np.testing.assert_array_equal(learned.steps, [2])


# --- sensors -----------------------------------------------------------------------------------

FAR_RED = (1.0, 1.0)


def readings(engine, pose, red=FAR_RED, blue=CFG.blue_position):
    cylinders = np.array([[red, blue]], dtype=float)
    inputs, raw = engine.sensor_readings(np.array([pose], dtype=float), cylinders)
    return inputs[0], raw[0]


def test_ir_groups_see_an_object_on_the_right_side(engine):
    gap = 0.03
    below_blue = (2.5, 4.0 - R - RB - gap)
    for heading, group in ((math.pi / 2, 0), (0.0, 2), (-math.pi / 2, 4), (math.pi, 6)):
        inputs, raw = readings(engine, (*below_blue, heading))
        groups = inputs[:8]
        assert np.argmax(groups) == group
        others = np.delete(groups, group)
        assert groups[group] > 0.3 and groups[group] > 10 * others.max()
        np.testing.assert_allclose(groups, raw.reshape(8, 3).mean(axis=1))
    # The wall on the robot's left (robot near x = 0, heading up).
    inputs, _ = readings(engine, (R + 0.02, 2.0, math.pi / 2))
    assert np.argmax(inputs[:8]) == 2
    # Nothing within 10 cm in the middle of the arena: all IR inputs are 0.
    inputs, raw = readings(engine, (2.5, 2.0, 0.3))
    assert np.all(raw == 0.0) and np.all(inputs[:8] == 0.0)


def test_ir_response_is_the_khepera_curve_stretched_to_ten_centimetres(engine):
    # Sensor 1 faces the heading; a wall straight ahead at the scaled Khepera distances.
    for distance, value in ((0.0525, 0.80), (0.0625, 0.47), (0.0725, 0.28), (0.0825, 0.12), (0.101, 0.0)):
        _, raw = readings(engine, (CFG.arena_size - R - distance, 2.0, 0.0))
        assert raw[1] == pytest.approx(value, abs=1e-9)
    # The response falls off the axis: sensors 0 and 2, 15 degrees away, read less.
    _, raw = readings(engine, (CFG.arena_size - R - 0.0525, 2.0, 0.0))
    assert raw[0] == pytest.approx(raw[2]) and raw[0] == pytest.approx(0.8 * math.cos(math.radians(15)) ** 8)


def test_camera_inputs_follow_the_ir_groups(engine, trials):
    pose = trials.start[0]
    inputs, _ = readings(engine, pose, red=trials.red[0], blue=trials.blue[0])
    expected = np.zeros(32)
    camera_view(pose[0], pose[1], math.cos(pose[2]), math.sin(pose[2]), *trials.red[0], *trials.blue[0],
                RR, RB, 12, 0.0, 0.0, expected, 8)
    np.testing.assert_array_equal(inputs[8:], expected[8:])
    assert inputs[8:20].sum() > 0 and inputs[20:].sum() > 0
    np.testing.assert_array_equal(engine.ir_readings(pose[None], trials.cylinders[:1]), inputs[None])


def test_demonstrator_actions_are_the_rollouts_teaching(engine, trials):
    rollout = engine.rollout(None, trials.subset(slice(0, 1)))
    n = rollout.steps[0]
    actions = engine.demonstrator_actions(rollout.poses[0, :n], trials.cylinders[0])
    np.testing.assert_array_equal(actions, rollout.teaching[0, :n])
    np.testing.assert_array_equal(actions, rollout.speeds[0, :n])


# --- noise and input checks --------------------------------------------------------------------


def test_noise_is_reproducible_and_changes_the_outcome(trials, population):
    noisy_world = dataclasses.replace(SHORT, sensor_noise=0.05, motor_noise=0.05)
    noisy = FastPositioningEngine(noisy_world, SHAPE)
    a = noisy.evaluate(population[:2], trials)
    b = FastPositioningEngine(noisy_world, SHAPE, threads=2).evaluate(population[:2], trials)
    np.testing.assert_array_equal(a, b)
    clean = FastPositioningEngine(SHORT, SHAPE).evaluate(population[:2], trials)
    assert not np.array_equal(a, clean)
    rollout = noisy.rollout(population[0], trials.subset(slice(0, 1)))
    inputs = rollout.ir[0, : rollout.steps[0]]
    assert inputs.min() >= 0.0 and inputs.max() <= 1.0 and np.count_nonzero(inputs[:, :8]) > 0


def test_bad_params_are_rejected(short, trials):
    with pytest.raises(ValueError, match="shape"):
        short.evaluate(np.zeros((2, 211)), trials)
    with pytest.raises(ValueError, match="NaN"):
        short.evaluate(np.full((1, 212), np.nan), trials)
    with pytest.raises(ValueError, match="32-H-2"):
        FastPositioningEngine(CFG, NetworkShape(6, 6, 2))
