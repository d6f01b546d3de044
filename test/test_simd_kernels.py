"""The batched (structure-of-arrays) evaluation kernels against the scalar episode kernel, bit for bit.

``evaluate`` runs all (sample, trial) episodes of a generation as lanes (``led_ros.engines.lanes``);
the scalar ``_episode`` kernel, which the demonstrator, learning and recording still run, is the
reference.  No tolerance: every fitness (exploration's cells, positioning's continuous score and
step count) must be the same float, for any thread count and any split of the lanes into blocks.
"""

from __future__ import annotations

import dataclasses
import math
import platform

import numba
import numpy as np
import pytest
from llvmlite import binding as llvm_binding

from led_ros.bench import trained_population
from led_ros.core.netkernels import EXP_MAX, EXP_NEGLIGIBLE, exp, logistic
from led_ros.core.network import NetworkShape
from led_ros.tasks.exploration.fast_engine import FastExplorationEngine
from led_ros.tasks.exploration.world import ExplorationConfig
from led_ros.tasks.positioning import fast_engine as fast_positioning
from led_ros.tasks.positioning import world as positioning
from led_ros.tasks.positioning.fast_engine import FastPositioningEngine
from led_ros.tasks.positioning.world import PositioningConfig, wrap_angle
from led_ros.worlds import arena
from led_ros.worlds.ir import IRModel

X_SHAPE = NetworkShape(6, 6, 2)
P_SHAPE = NetworkShape(32, 6, 2)


def scalar_exploration(engine: FastExplorationEngine, params: np.ndarray, trials) -> np.ndarray:
    fitness = np.empty((params.shape[0], len(trials)))
    engine.kernels.evaluate_episodes(engine._world, engine._task, params, engine.shape.n_hidden, 0, trials.cylinders,
                                     trials.start, trials.noise_key, fitness)
    return fitness


def scalar_positioning(engine: FastPositioningEngine, params: np.ndarray, trials) -> tuple[np.ndarray, np.ndarray]:
    fitness = np.empty((params.shape[0], len(trials)))
    steps = np.empty(fitness.shape, dtype=np.int64)
    fast_positioning._evaluate_episodes(engine._world, engine._demo, params, engine.shape.n_hidden, 0,
                                        *engine._arrays(trials), fitness, steps)
    return fitness, steps


def roaming(shape: NetworkShape, n: int, seed: int) -> np.ndarray:
    """Random networks with forward-biased outputs: they drive about and bump into things."""
    params = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, shape.n_params))
    params[:, -2:] += 1.0
    return params


@pytest.fixture(scope="module")
def exploration_populations() -> dict[str, np.ndarray]:
    return {"n01": np.random.default_rng(1).standard_normal((16, X_SHAPE.n_params)),
            "roaming": roaming(X_SHAPE, 16, 2),
            "trained": trained_population("exploration", generations=8),
            # Large weights: saturated units, exp far beyond its overflow and underflow bounds.
            "saturated": 40.0 * np.random.default_rng(3).standard_normal((16, X_SHAPE.n_params))}


@pytest.fixture(scope="module")
def positioning_populations() -> dict[str, np.ndarray]:
    return {"n01": np.random.default_rng(1).standard_normal((20, P_SHAPE.n_params)),
            "roaming": roaming(P_SHAPE, 20, 2),
            "trained": trained_population("positioning", generations=8),
            "saturated": 40.0 * np.random.default_rng(3).standard_normal((20, P_SHAPE.n_params))}


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("name", ["n01", "roaming", "trained", "saturated"])
def test_exploration_batched_kernel_is_the_scalar_kernel(exploration_populations, name, threads):
    config = ExplorationConfig()
    engine = FastExplorationEngine(config, X_SHAPE, threads=threads)
    trials = arena.make_trials(config, 7, config.trials_per_evaluation)
    params = exploration_populations[name]
    np.testing.assert_array_equal(engine.evaluate(params, trials), scalar_exploration(engine, params, trials))


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("name", ["n01", "roaming", "trained", "saturated"])
def test_positioning_batched_kernel_is_the_scalar_kernel(positioning_populations, name, threads):
    config = PositioningConfig()
    engine = FastPositioningEngine(config, P_SHAPE, threads=threads)
    trials = positioning.make_trials(config, 7, config.trials_per_evaluation)
    params = positioning_populations[name]
    fitness, steps = engine.evaluate_with_steps(params, trials)
    expected_fitness, expected_steps = scalar_positioning(engine, params, trials)
    np.testing.assert_array_equal(fitness, expected_fitness)
    np.testing.assert_array_equal(steps, expected_steps)
    if name == "trained":  # the population exercises the early ends (the lanes' compaction)
        assert (steps < config.trial_steps).any() and (steps == config.trial_steps).any()


@pytest.mark.parametrize("config", [
    ExplorationConfig(trial_steps=400, sensor_noise=0.05, motor_noise=0.1),
    ExplorationConfig(trial_steps=400, n_cylinders=0),
    # 144 cells need three 64-bit words of the visited set; 9 cylinders crowd the arena.
    ExplorationConfig(trial_steps=400, n_cylinders=9, grid_cells=12),
    ExplorationConfig(trial_steps=400, ir=IRModel(wall_exponent=1, cylinder_exponent=63)),
], ids=["noise", "no-cylinders", "grid-12-nine-cylinders", "exponents"])
def test_exploration_worlds(exploration_populations, config):
    engine = FastExplorationEngine(config, X_SHAPE)
    trials = arena.make_trials(config, 3, 10)
    for params in (exploration_populations["roaming"], exploration_populations["trained"]):
        np.testing.assert_array_equal(engine.evaluate(params, trials), scalar_exploration(engine, params, trials))


@pytest.mark.parametrize("config", [
    PositioningConfig(trial_steps=300, sensor_noise=0.05, motor_noise=0.1),
    PositioningConfig(trial_steps=300, camera_range=1.2),
    # A shifted first sector: intervals wrap further, past the default's normalisation.
    PositioningConfig(trial_steps=300, camera_first_sector_centre_deg=170.0),
    PositioningConfig(trial_steps=300, position_norm="fixed"),
], ids=["noise", "camera-range", "sector-shift", "fixed-norm"])
def test_positioning_worlds(positioning_populations, config):
    engine = FastPositioningEngine(config, P_SHAPE)
    trials = positioning.make_trials(config, 3, 9)
    for params in (positioning_populations["roaming"], positioning_populations["trained"]):
        fitness, steps = engine.evaluate_with_steps(params, trials)
        expected_fitness, expected_steps = scalar_positioning(engine, params, trials)
        np.testing.assert_array_equal(fitness, expected_fitness)
        np.testing.assert_array_equal(steps, expected_steps)


@pytest.mark.parametrize("block", [1, 5, 64, 1000])
def test_a_lane_does_not_depend_on_its_block(exploration_populations, positioning_populations, block):
    # Lanes are independent: any split of the episodes into blocks gives the same bits.
    x_config = ExplorationConfig(trial_steps=300)
    x_engine = FastExplorationEngine(x_config, X_SHAPE)
    x_trials = arena.make_trials(x_config, 5, 7)
    params = exploration_populations["roaming"][:9]
    fitness = np.empty((params.shape[0], len(x_trials)))
    x_engine.kernels.evaluate_serial(x_engine._world, x_engine._task, params, 6, x_trials.cylinders, x_trials.start,
                                     x_trials.noise_key, fitness, block)
    np.testing.assert_array_equal(fitness, scalar_exploration(x_engine, params, x_trials))

    p_config = PositioningConfig(trial_steps=300)
    p_engine = FastPositioningEngine(p_config, P_SHAPE)
    p_trials = positioning.make_trials(p_config, 5, 7)
    params = positioning_populations["trained"][:9]
    fitness = np.empty((params.shape[0], len(p_trials)))
    steps = np.empty(fitness.shape, dtype=np.int64)
    for first in range(0, fitness.size, block):
        fast_positioning._run_lanes(p_engine._world, params, 6, *p_engine._arrays(p_trials), first,
                                    min(block, fitness.size - first), fitness, steps)
    expected_fitness, expected_steps = scalar_positioning(p_engine, params, p_trials)
    np.testing.assert_array_equal(fitness, expected_fitness)
    np.testing.assert_array_equal(steps, expected_steps)


@numba.njit
def _plain_logistic(a):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = 1.0 / (1.0 + math.exp(-a[i]))
    return out


@numba.njit
def _logistic(a):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = logistic(a[i])
    return out


@numba.njit
def _exps(a):
    out = np.empty((2, a.shape[0]))
    for i in range(a.shape[0]):
        out[0, i] = exp(a[i])
        out[1, i] = math.exp(a[i])
    return out


# The port is glibc's exp as its x86-64 FMA build computes it; elsewhere the C library's own exp
# may round differently, and only the kernels' agreement with each other is promised.
glibc_fma = pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64") or platform.libc_ver()[0] != "glibc"
    or "+fma" not in llvm_binding.get_host_cpu_features().flatten().split(","),
    reason="the C library's exp is not glibc's FMA build here")


@glibc_fma
def test_exp_is_the_c_librarys_bit_for_bit():
    edges = [0.0, -0.0, 2.0**-54, -(2.0**-54), np.nextafter(2.0**-54, 0), 1e-300, -1e-300, 5e-324, 1.0, -1.0,
             np.nextafter(512.0, 0), 512.0, np.nextafter(512.0, 1e3), np.nextafter(-512.0, 0), EXP_MAX,
             np.nextafter(EXP_MAX, 0), EXP_NEGLIGIBLE]
    rng = np.random.default_rng(1)
    values = np.concatenate([edges, rng.uniform(np.nextafter(-512.0, 0), EXP_MAX, 2_000_000),
                             rng.standard_normal(1_000_000) * 5, rng.uniform(-1e-12, 1e-12, 100_000),
                             rng.uniform(500.0, 530.0, 200_000)])
    mine, libm = _exps(values)
    np.testing.assert_array_equal(mine.view(np.uint64), libm.view(np.uint64))


@glibc_fma
def test_logistic_is_the_plain_formula_bit_for_bit():
    # The clamping must change nothing, right up to exp's overflow and where 1 + exp(v) is 1.
    edges = [0.0, -0.0, 1e-300, -1e-300, 36.0, 37.0, 40.0, 745.2, 800.0, 1e308, -1e308]
    for bound in (EXP_MAX, -EXP_NEGLIGIBLE):
        v = bound
        for _ in range(4):
            edges += [v, -v]
            v = np.nextafter(v, np.inf)
        v = bound
        for _ in range(4):
            v = np.nextafter(v, -np.inf)
            edges += [v, -v]
    rng = np.random.default_rng(0)
    values = np.concatenate([edges, rng.standard_normal(200_000) * 10, rng.uniform(-900, 900, 200_000)])
    assert math.isfinite(math.exp(EXP_MAX))
    with pytest.raises(OverflowError):
        math.exp(np.nextafter(EXP_MAX, np.inf))
    np.testing.assert_array_equal(_logistic(values), _plain_logistic(values))


@numba.njit
def _wraps(a):
    out = np.empty((2, a.shape[0]))
    for i in range(a.shape[0]):
        out[0, i] = fast_positioning._wrap_difference(a[i])
        out[1, i] = wrap_angle(a[i])
    return out


def test_wrap_difference_is_wrap_angle_on_bearing_differences():
    edges = []
    for v in (0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi):
        lo = hi = v
        for _ in range(3):
            lo, hi = np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)
            edges += [lo, hi]
        edges.append(v)
    edges = [e for e in edges if -2 * math.pi <= e <= 2 * math.pi] + [-0.0]
    rng = np.random.default_rng(0)
    b0, b1 = rng.uniform(-math.pi, math.pi, (2, 500_000))
    wrapped = _wraps(np.concatenate([edges, b1 - b0, rng.uniform(-2 * math.pi, 2 * math.pi, 200_000)]))
    np.testing.assert_array_equal(wrapped[0], wrapped[1])


@pytest.mark.parametrize("exponents", [(8, 64), (-1, 20), (8, 2.5)])
def test_ir_exponents_the_batched_kernel_cannot_take_are_refused(exponents):
    ir = IRModel(wall_exponent=exponents[0], cylinder_exponent=exponents[1])
    with pytest.raises(ValueError, match="IR exponents"):
        FastExplorationEngine(ExplorationConfig(ir=ir), X_SHAPE)
    with pytest.raises(ValueError, match="IR exponents"):
        FastPositioningEngine(dataclasses.replace(PositioningConfig(), ir=ir), P_SHAPE)


def test_a_camera_the_batched_kernel_cannot_take_is_refused():
    with pytest.raises(ValueError, match="12 camera sectors"):
        FastPositioningEngine(PositioningConfig(camera_first_sector_centre_deg=400.0), P_SHAPE)
    FastPositioningEngine(PositioningConfig(camera_first_sector_centre_deg=-345.0), P_SHAPE)
