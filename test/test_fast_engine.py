"""The fast exploration engine against the numpy reference network and the world's rules."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from led_ros.core import network
from led_ros.core.network import NetworkShape
from led_ros.core.patterns import Driver, train_patterns
from led_ros.tasks.exploration.fast_engine import FastExplorationEngine
from led_ros.tasks.exploration.world import ExplorationConfig
from led_ros.worlds.arena import make_trials
from led_ros.worlds.drive import output_to_speed, speed_to_target

SHAPE = NetworkShape(6, 6, 2)
SHORT = dataclasses.replace(ExplorationConfig(), trial_steps=300)


@pytest.fixture(scope="module")
def engine() -> FastExplorationEngine:
    return FastExplorationEngine(SHORT, SHAPE)


@pytest.fixture(scope="module")
def trials():
    return make_trials(SHORT, 11, 6)


@pytest.fixture(scope="module")
def population() -> np.ndarray:
    return np.random.default_rng(5).standard_normal((8, SHAPE.n_params))


def targets_of(speeds: np.ndarray) -> np.ndarray:
    return speed_to_target(speeds, SHORT.max_wheel_speed)


def test_rollout_actions_are_the_reference_network(engine, trials, population):
    rollout = engine.rollout(population[0], trials)
    outputs = network.forward(SHAPE, population[0], rollout.ir.reshape(-1, 6))
    expected = output_to_speed(outputs, SHORT.max_wheel_speed).reshape(rollout.speeds.shape)
    # Both compute logistic(.) in float64 with a different but exact formula: ulp-level agreement.
    np.testing.assert_allclose(rollout.speeds, expected, rtol=0, atol=1e-12)


def test_evaluate_matches_rollout_and_counts_cells(engine, trials, population):
    fitness = engine.evaluate(population, trials)
    assert fitness.shape == (8, 6)
    for p in (0, 3):
        rollout = engine.rollout(population[p], trials)
        np.testing.assert_array_equal(fitness[p], rollout.fitness)
        for t in range(len(trials)):
            xy = rollout.poses[t, :, :2]
            cells = np.unique(np.minimum((xy * 10).astype(int), 9) @ np.array([1, 10]))
            assert rollout.fitness[t] == len(cells)


def test_robot_never_overlaps_and_moves_within_speed_limits(engine, trials, population):
    for params in (population[1], None):
        rollout = engine.rollout(params, trials)
        xy = rollout.poses[..., :2]
        r = SHORT.robot_radius
        assert np.all((xy >= r) & (xy <= SHORT.arena_size - r))
        gap = np.linalg.norm(xy[:, :, None, :] - trials.cylinders[:, None], axis=-1)
        assert gap.min() >= r + SHORT.cylinder_radius
        step = np.linalg.norm(np.diff(xy, axis=1), axis=-1)
        assert step.max() <= SHORT.max_wheel_speed * SHORT.dt + 1e-12


def test_collision_undoes_the_move_but_keeps_the_turn():
    # A robot facing a wall at point-blank range, driven straight ahead by the demonstrator
    # with only the front sensors seeing: it cannot move, and its heading does not change.
    world = dataclasses.replace(SHORT, n_cylinders=0, trial_steps=5)
    engine = FastExplorationEngine(world, SHAPE)
    trials = make_trials(world, 0, 1)
    start = np.array([[world.robot_radius + 1e-4, 0.5, np.pi]])
    trials = dataclasses.replace(trials, start=start)
    big_left = np.zeros(SHAPE.n_params)
    W1, b1, W2, b2 = SHAPE.unpack(big_left)
    b2[:] = [10.0, 8.0]  # both wheels forward, the left faster: a slight right turn into the wall
    rollout = engine.rollout(big_left, trials)
    np.testing.assert_array_equal(rollout.poses[0, :, :2], np.repeat(start[:, :2], 6, axis=0))
    assert np.all(np.diff(rollout.poses[0, :, 2]) < 0)


def test_demonstrator_explores_better_than_random_networks(engine, trials, population):
    demo = engine.evaluate_demonstrator(trials).mean()
    random = engine.evaluate(population, trials).mean()
    assert demo > 2 * random


def test_threads_do_not_change_results(trials, population):
    serial = FastExplorationEngine(SHORT, SHAPE, threads=1).evaluate(population, trials)
    parallel = FastExplorationEngine(SHORT, SHAPE, threads=2).evaluate(population, trials)
    np.testing.assert_array_equal(serial, parallel)


def test_offline_learning_is_per_pattern_backprop_on_the_demonstrators_pairs(engine, trials, population):
    demo = engine.rollout(None, trials)
    learned = engine.train_online(population[0], trials, 0.2, Driver.DEMONSTRATOR)
    reference = network.backprop_online(SHAPE, population[0], demo.ir.reshape(-1, 6),
                                        targets_of(demo.teaching).reshape(-1, 2), lr=0.2)
    # 1,800 sequential updates in float64: rounding differences stay far below any learning effect.
    np.testing.assert_allclose(learned.params, reference, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(learned.fitness, demo.fitness)
    np.testing.assert_array_equal(learned.steps, np.full(len(trials), SHORT.trial_steps))


def test_online_learning_takes_teaching_inputs_at_the_learners_pose(population):
    """Two steps replayed by hand.  Step 0 reads the start pose, moves by the untrained network's
    output and updates it; step 1 reads the pose that move reached (the learner's, not the
    demonstrator's) and updates again.  Trials start next to obstacles, where the two differ."""
    two = FastExplorationEngine(dataclasses.replace(SHORT, trial_steps=2), SHAPE)
    many = make_trials(SHORT, 12, 200)
    params = population[2].copy()
    own_all, demo_all = two.rollout(params, many), two.rollout(None, many)
    near = [t for t in range(len(many)) if not np.allclose(own_all.ir[t, 1], demo_all.ir[t, 1])]
    assert len(near) >= 3
    for t in near[:3]:
        one = many.subset(slice(t, t + 1))
        learned = two.train_online(params, one, 0.2, Driver.NETWORK)
        own = two.rollout(params, one)  # the untrained network drives: poses 0 and 1 are the learner's
        expected = params
        for k in range(2):
            expected = network.backprop_online(SHAPE, expected, own.ir[0, k][None],
                                               targets_of(own.teaching[0, k])[None], lr=0.2)
        np.testing.assert_allclose(learned.params, expected, rtol=0, atol=1e-12)
        offline = two.train_online(params, one, 0.2, Driver.DEMONSTRATOR)
        assert not np.allclose(offline.params, learned.params)


def test_batch_updates_are_the_reference_batch_gradient(engine, trials, population):
    for driver in (Driver.NETWORK, Driver.DEMONSTRATOR):
        result = engine.batch_updates(population[4], trials, 0.2, driver)
        rollout = engine.rollout(population[4] if driver == Driver.NETWORK else None, trials)
        assert result.params.shape == (len(trials), SHAPE.n_params)
        for t in range(len(trials)):
            expected = network.backprop_batch(SHAPE, population[4], rollout.ir[t], targets_of(rollout.teaching[t]), 0.2)
            np.testing.assert_allclose(result.params[t], expected, rtol=1e-10, atol=1e-12)


def online_reference(shape: NetworkShape, params: np.ndarray, inputs: np.ndarray, targets: np.ndarray,
                     lr: float) -> tuple[np.ndarray, float]:
    """Pattern by pattern with the numpy reference: (new params, summed squared error before each
    pattern's update, over the number of target values)."""
    squared = 0.0
    for x, t in zip(inputs, targets):
        squared += float(np.sum((t - network.forward(shape, params, x[None])[0]) ** 2))
        params = network.backprop_online(shape, params, x[None], t[None], lr)
    return params, squared / targets.size


def test_train_patterns_matches_reference():
    rng = np.random.default_rng(3)
    params = rng.standard_normal(SHAPE.n_params)
    inputs, targets = rng.uniform(0, 1, (200, 6)), rng.uniform(0, 1, (200, 2))
    new, mse = train_patterns(params, inputs, targets, 0.2, SHAPE)
    want, want_mse = online_reference(SHAPE, params, inputs, targets, 0.2)
    np.testing.assert_allclose(new, want, atol=1e-12)
    assert mse == pytest.approx(want_mse, rel=1e-12)
    # One pattern of a one-output network: the error is over that single value.
    one = NetworkShape(6, 6, 1)
    single = rng.standard_normal(one.n_params)
    _, mse = train_patterns(single, inputs[:1], targets[:1, :1], 0.2, one)
    assert mse == pytest.approx(online_reference(one, single, inputs[:1], targets[:1, :1], 0.2)[1], rel=1e-12)


def test_train_patterns_computes_in_float64_whatever_it_is_given():
    """Integer parameters, float32 patterns: the same result as float64 arrays of the same values."""
    rng = np.random.default_rng(4)
    params = rng.integers(-3, 4, SHAPE.n_params)
    inputs = rng.uniform(0, 1, (50, 6)).astype(np.float32)
    targets = rng.uniform(0, 1, (50, 2)).astype(np.float32)
    new, mse = train_patterns(params, inputs, targets, 0.2, SHAPE)
    want, want_mse = train_patterns(params.astype(np.float64), inputs.astype(np.float64),
                                    targets.astype(np.float64), 0.2, SHAPE)
    assert new.dtype == np.float64
    np.testing.assert_array_equal(new, want)
    assert mse == want_mse


def test_memory_per_step_stays_flat(engine, population):
    # A generation of long trials allocates nothing per step: the result is all that grows.
    import tracemalloc

    long = dataclasses.replace(SHORT, trial_steps=3000)
    eng = FastExplorationEngine(long, SHAPE)
    trials = make_trials(long, 1, 4)
    eng.evaluate(population, trials)
    tracemalloc.start()
    eng.evaluate(population, trials)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 64 * 1024


def test_bad_params_are_rejected(engine, trials):
    with pytest.raises(ValueError, match="shape"):
        engine.evaluate(np.zeros((2, 55)), trials)
    with pytest.raises(ValueError, match="NaN"):
        engine.evaluate(np.full((1, 56), np.nan), trials)
    with pytest.raises(ValueError, match="6-H-2"):
        FastExplorationEngine(SHORT, NetworkShape(5, 6, 2))


def test_the_threaded_kernel_has_a_cache_entry_of_its_own():
    """numba names a cache entry by function name and line, not flags: the threaded kernel compiled
    from the serial one's function would load the serial machine code from the cache."""
    from led_ros.engines.lanes import serial_and_parallel
    from led_ros.tasks.positioning import fast_engine as positioning

    def kernel(out):  # pragma: no cover (compiled only)
        for b in range(out.shape[0]):
            out[b] = b

    serial, parallel = serial_and_parallel(kernel)
    assert not serial.targetoptions.get("parallel") and parallel.targetoptions["parallel"]
    assert serial.py_func.__qualname__ != parallel.py_func.__qualname__
    assert serial.py_func.__code__ is parallel.py_func.__code__  # one source, two compilations
    for pair in ((FastExplorationEngine.kernels.evaluate_serial, FastExplorationEngine.kernels.evaluate_parallel),
                 (positioning._evaluate_lanes_serial, positioning._evaluate_lanes_parallel)):
        assert pair[0].py_func.__qualname__ != pair[1].py_func.__qualname__ and pair[1].targetoptions["parallel"]
