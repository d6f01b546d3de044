"""Tests for the numpy reference network (led_ros.core.network)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from led_ros.core.network import (
    NetworkShape,
    SinglePattern,
    backprop_batch,
    backprop_online,
    forward,
    gradient,
    logistic,
    logistic_float,
    mean_squared_error,
)

KHEPERA = NetworkShape(6, 6, 2)
MARXBOT = NetworkShape(32, 6, 2)


def random_problem(
    shape: NetworkShape, n_patterns: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random params in [-1, 1], inputs and targets in [0, 1]."""
    rng = np.random.default_rng(seed)
    params = rng.uniform(-1.0, 1.0, shape.n_params)
    inputs = rng.uniform(0.0, 1.0, (n_patterns, shape.n_inputs))
    targets = rng.uniform(0.0, 1.0, (n_patterns, shape.n_outputs))
    return params, inputs, targets


def half_squared_error(
    shape: NetworkShape, params: np.ndarray, inputs: np.ndarray, targets: np.ndarray
) -> float:
    """E = 0.5 * sum (t - o)^2, the error whose negative gradient is tested."""
    return 0.5 * float(np.sum((targets - forward(shape, params, inputs)) ** 2))


# --- layout -------------------------------------------------------------------


def test_n_params_of_paper_networks() -> None:
    assert KHEPERA.n_params == 56
    assert MARXBOT.n_params == 212
    assert str(KHEPERA) == "6-6-2"


def test_unpack_layout_on_arange() -> None:
    W1, b1, W2, b2 = KHEPERA.unpack(np.arange(56.0))
    assert W1.shape == (6, 6) and b1.shape == (6,) and W2.shape == (2, 6) and b2.shape == (2,)
    # Row-major: W1[j, i] is params[6 * j + i].
    assert W1[0, 0] == 0 and W1[0, 5] == 5 and W1[1, 0] == 6 and W1[5, 5] == 35
    np.testing.assert_array_equal(b1, np.arange(36, 42))
    assert W2[0, 0] == 42 and W2[0, 5] == 47 and W2[1, 0] == 48 and W2[1, 5] == 53
    np.testing.assert_array_equal(b2, [54, 55])


def test_unpack_batched_returns_views() -> None:
    population = np.arange(3 * 56.0).reshape(3, 56)
    W1, b1, W2, b2 = KHEPERA.unpack(population)
    assert W1.shape == (3, 6, 6) and b1.shape == (3, 6)
    assert W2.shape == (3, 2, 6) and b2.shape == (3, 2)
    assert W1[1, 0, 0] == 56 and b2[2, 1] == 3 * 56 - 1
    for part in (W1, b1, W2, b2):
        assert np.shares_memory(part, population)
    W2[0, 1, 2] = -1.0
    assert population[0, 42 + 6 + 2] == -1.0


@pytest.mark.parametrize("batch", [(), (4,), (2, 3)])
def test_pack_unpack_round_trip(batch: tuple[int, ...]) -> None:
    params = np.random.default_rng(1).normal(size=(*batch, MARXBOT.n_params))
    packed = MARXBOT.pack(*MARXBOT.unpack(params))
    np.testing.assert_array_equal(packed, params)
    assert not np.shares_memory(packed, params)


# --- logistic -----------------------------------------------------------------


@pytest.mark.filterwarnings("error")
def test_logistic_extreme_values_do_not_warn() -> None:
    np.testing.assert_array_equal(logistic([-1000.0, 0.0, 1000.0]), [0.0, 0.5, 1.0])


def test_logistic_matches_formula() -> None:
    x = np.linspace(-30.0, 30.0, 121)
    np.testing.assert_allclose(logistic(x), 1.0 / (1.0 + np.exp(-x)), rtol=1e-15)
    np.testing.assert_allclose(logistic(-x), 1.0 - logistic(x), atol=1e-15)


# --- forward ------------------------------------------------------------------


def test_forward_tiny_net_by_hand() -> None:
    shape = NetworkShape(2, 2, 1)
    w1 = [[0.5, -1.0], [2.0, 0.25]]
    c1 = [0.1, -0.3]
    w2 = [1.5, -2.0]
    c2 = 0.2
    params = np.array([0.5, -1.0, 2.0, 0.25, 0.1, -0.3, 1.5, -2.0, 0.2])
    inputs = np.array([[0.0, 0.0], [1.0, 0.5], [0.3, 0.9]])

    def sig(z: float) -> float:
        return 1.0 / (1.0 + math.exp(-z))

    expected = []
    for x in inputs:
        h = [sig(w1[j][0] * x[0] + w1[j][1] * x[1] + c1[j]) for j in range(2)]
        expected.append([sig(w2[0] * h[0] + w2[1] * h[1] + c2)])
    np.testing.assert_allclose(forward(shape, params, inputs), expected, rtol=1e-14)


@pytest.mark.parametrize("shape", [KHEPERA, MARXBOT], ids=str)
@pytest.mark.parametrize("scale", [1.0, 30.0], ids=["moderate", "saturating"])
def test_single_pattern_is_forward_to_rounding(shape: NetworkShape, scale: float) -> None:
    """The one-pattern form gives forward's outputs to rounding (numpy's exp and matmul round
    otherwise), for weights that keep units in range and weights that saturate them.  A sum of
    terms of size ``scale`` is known to about scale * 1e-16 absolutely, and a logistic passes that
    on as a relative error, hence the tolerance."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        params = rng.normal(0.0, scale, shape.n_params)
        inputs = rng.uniform(0.0, 1.0, (4, shape.n_inputs))
        inputs[0] = 0.0  # nothing in range: the biases alone
        net = SinglePattern(shape, params)
        got = np.array([net.outputs(x.tolist()) for x in inputs])
        np.testing.assert_allclose(got, forward(shape, params, inputs), rtol=scale * 1e-13, atol=1e-300)


def test_single_pattern_tiny_net_by_hand() -> None:
    """W1 rows are hidden units, b1 follows W1, W2 rows are output units (the flat layout)."""
    shape = NetworkShape(2, 2, 1)
    net = SinglePattern(shape, np.array([0.5, -1.0, 2.0, 0.25, 0.1, -0.3, 1.5, -2.0, 0.2]))
    h = [logistic_float(0.5 * 0.3 - 1.0 * 0.9 + 0.1), logistic_float(2.0 * 0.3 + 0.25 * 0.9 - 0.3)]
    assert net.outputs([0.3, 0.9]) == pytest.approx([logistic_float(1.5 * h[0] - 2.0 * h[1] + 0.2)], rel=1e-15)


def test_logistic_float_is_logistic_without_overflow() -> None:
    assert [logistic_float(z) for z in (-1000.0, 0.0, 1000.0)] == [0.0, 0.5, 1.0]
    z = np.linspace(-30.0, 30.0, 121)
    np.testing.assert_allclose([logistic_float(v) for v in z.tolist()], logistic(z), rtol=1e-15)


def test_forward_batching_modes_match_single_calls() -> None:
    rng = np.random.default_rng(2)
    population = rng.uniform(-2.0, 2.0, (5, KHEPERA.n_params))
    shared = rng.uniform(0.0, 1.0, (7, 6))
    own = rng.uniform(0.0, 1.0, (5, 7, 6))

    single = forward(KHEPERA, population[0], shared)
    assert single.shape == (7, 2)
    assert np.all((single > 0) & (single < 1))

    same = forward(KHEPERA, population, shared)
    each = forward(KHEPERA, population, own)
    assert same.shape == each.shape == (5, 7, 2)
    for p in range(5):
        np.testing.assert_allclose(same[p], forward(KHEPERA, population[p], shared), rtol=1e-12)
        np.testing.assert_allclose(each[p], forward(KHEPERA, population[p], own[p]), rtol=1e-12)


# --- gradient and backprop ----------------------------------------------------


def test_gradient_matches_central_differences() -> None:
    params, inputs, targets = random_problem(KHEPERA, n_patterns=4, seed=3)
    analytic = gradient(KHEPERA, params, inputs, targets)
    eps = 1e-5
    numeric = np.empty_like(params)
    for k in range(params.size):
        step = np.zeros_like(params)
        step[k] = eps
        up = half_squared_error(KHEPERA, params + step, inputs, targets)
        down = half_squared_error(KHEPERA, params - step, inputs, targets)
        numeric[k] = -(up - down) / (2 * eps)  # descent direction is -dE/dparams
    assert np.max(np.abs(analytic)) > 1e-2  # the check is not trivially on zeros
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-9)


def test_gradient_is_sum_of_per_pattern_gradients() -> None:
    params, inputs, targets = random_problem(KHEPERA, n_patterns=5, seed=4)
    per_pattern = sum(
        gradient(KHEPERA, params, inputs[n : n + 1], targets[n : n + 1]) for n in range(5)
    )
    np.testing.assert_allclose(gradient(KHEPERA, params, inputs, targets), per_pattern, rtol=1e-12)


def test_backprop_batch_is_lr_times_gradient_and_pure() -> None:
    params, inputs, targets = random_problem(KHEPERA, n_patterns=6, seed=5)
    original = params.copy()
    change = backprop_batch(KHEPERA, params, inputs, targets, lr=0.2)
    np.testing.assert_allclose(change, 0.2 * gradient(KHEPERA, params, inputs, targets), rtol=1e-15)
    np.testing.assert_array_equal(params, original)


def test_backprop_online_single_pattern_equals_batch_step() -> None:
    params, inputs, targets = random_problem(KHEPERA, n_patterns=1, seed=6)
    original = params.copy()
    updated = backprop_online(KHEPERA, params, inputs, targets, lr=0.2)
    np.testing.assert_array_equal(params, original)
    assert not np.shares_memory(updated, params)
    expected = params + backprop_batch(KHEPERA, params, inputs, targets, lr=0.2)
    np.testing.assert_allclose(updated, expected, rtol=1e-12)


def test_backprop_online_is_sequential() -> None:
    params, inputs, targets = random_problem(KHEPERA, n_patterns=2, seed=7)
    online = backprop_online(KHEPERA, params, inputs, targets, 0.2)
    first = backprop_online(KHEPERA, params, inputs[:1], targets[:1], 0.2)
    two_steps = backprop_online(KHEPERA, first, inputs[1:], targets[1:], 0.2)
    np.testing.assert_allclose(online, two_steps, rtol=1e-12)
    # Pattern 2 sees pattern 1's update, so the result is not the batch step.
    batch = params + backprop_batch(KHEPERA, params, inputs, targets, 0.2)
    assert np.max(np.abs(online - batch)) > 1e-4


def test_backprop_online_learns_smooth_mapping() -> None:
    rng = np.random.default_rng(8)
    inputs = rng.uniform(0.0, 1.0, (40, 6))
    A = rng.uniform(-2.0, 2.0, (2, 6))
    c = rng.uniform(-1.0, 1.0, 2)
    targets = logistic(inputs @ A.T + c)
    params = rng.uniform(-1.0, 1.0, KHEPERA.n_params)

    before = mean_squared_error(KHEPERA, params, inputs, targets)
    for _ in range(200):
        params = backprop_online(KHEPERA, params, inputs, targets, lr=0.2)
    after = mean_squared_error(KHEPERA, params, inputs, targets)
    # Observed with this seed: before 0.0392, after 0.00198 (about 20x lower).
    assert before > 0.01
    assert after < before / 10


# --- validation ---------------------------------------------------------------


def test_network_shape_rejects_non_positive_sizes() -> None:
    with pytest.raises(ValueError, match="n_hidden must be a positive int, got 0"):
        NetworkShape(6, 0, 2)
    with pytest.raises(ValueError, match="n_inputs"):
        NetworkShape(6.0, 6, 2)  # type: ignore[arg-type]


def test_params_length_error_names_network() -> None:
    inputs = np.zeros((3, 6))
    with pytest.raises(ValueError, match="params has 55 values, network 6-6-2 needs 56"):
        forward(KHEPERA, np.zeros(55), inputs)
    with pytest.raises(ValueError, match="params has 55 values, network 6-6-2 needs 56"):
        KHEPERA.unpack(np.zeros((2, 55)))
    with pytest.raises(ValueError, match="params has 57 values"):
        gradient(KHEPERA, np.zeros(57), inputs, np.zeros((3, 2)))


@pytest.mark.parametrize(
    ("params", "inputs", "message"),
    [
        (np.zeros(56), np.zeros((3, 5)), r"inputs must have shape \(N, 6\)"),
        (np.zeros(56), np.zeros(6), r"inputs must have shape \(N, 6\)"),
        (np.zeros((2, 2, 56)), np.zeros((3, 6)), r"params must have shape"),
        (np.zeros(56), np.zeros((2, 3, 6)), r"need params of shape \(P, 56\)"),
        (np.zeros((4, 56)), np.zeros((3, 2, 6)), "inputs has sets for 3 nets, params has 4"),
    ],
)
def test_forward_rejects_bad_shapes(params: np.ndarray, inputs: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        forward(KHEPERA, params, inputs)


@pytest.mark.parametrize(
    "function", [gradient, backprop_online, backprop_batch, mean_squared_error]
)
def test_training_functions_reject_bad_data(function) -> None:
    params, inputs, targets = random_problem(KHEPERA, n_patterns=3, seed=9)
    if function in (backprop_online, backprop_batch):  # the ones with a learning rate
        function = functools.partial(function, lr=0.2)
    with pytest.raises(ValueError, match=r"targets must have shape \(N, 2\)"):
        function(KHEPERA, params, inputs, targets[:, :1])
    with pytest.raises(ValueError, match="targets has 2 patterns, inputs has 3"):
        function(KHEPERA, params, inputs, targets[:2])
    with pytest.raises(ValueError, match=r"params must have shape \(56,\)"):
        function(KHEPERA, np.tile(params, (2, 1)), inputs, targets)
    with pytest.raises(ValueError, match="at least one training pattern"):
        function(KHEPERA, params, inputs[:0], targets[:0])
    bad_inputs = inputs.copy()
    bad_inputs[1, 2] = np.nan
    with pytest.raises(ValueError, match="inputs contains non-finite"):
        function(KHEPERA, params, bad_inputs, targets)
    bad_targets = targets.copy()
    bad_targets[0, 0] = np.inf
    with pytest.raises(ValueError, match="targets contains non-finite"):
        function(KHEPERA, params, inputs, bad_targets)
    bad_params = params.copy()
    bad_params[10] = -np.inf
    with pytest.raises(ValueError, match="params contains non-finite"):
        function(KHEPERA, bad_params, inputs, targets)


@pytest.mark.parametrize("lr", [0.0, -0.2, float("nan"), float("inf")])
def test_backprop_rejects_bad_learning_rate(lr: float) -> None:
    params, inputs, targets = random_problem(KHEPERA, n_patterns=2, seed=10)
    for function in (backprop_online, backprop_batch):
        with pytest.raises(ValueError, match="lr must be a finite positive number"):
            function(KHEPERA, params, inputs, targets, lr=lr)


def test_pack_rejects_bad_shapes() -> None:
    W1, b1, W2, b2 = KHEPERA.unpack(np.zeros(56))
    with pytest.raises(ValueError, match=r"W2 must have shape \(\.\.\., 2, 6\)"):
        KHEPERA.pack(W1, b1, W2.T, b2)
    with pytest.raises(ValueError, match=r"b1 has batch shape \(3,\), W1 has \(\)"):
        KHEPERA.pack(W1, np.zeros((3, 6)), W2, b2)
    with pytest.raises(ValueError, match=r"^W1 must have shape \(\.\.\., 6, 6\)"):
        KHEPERA.pack(W1[:5], b1, W2, b2)


def test_pack_makes_float64_params_of_integer_layers() -> None:
    W1, b1, W2, b2 = (np.rint(a).astype(np.int64) for a in KHEPERA.unpack(np.arange(56.0)))
    packed = KHEPERA.pack(W1, b1, W2, b2)
    assert packed.dtype == np.float64
    np.testing.assert_array_equal(packed, np.arange(56.0))


def test_checked_params_names_the_expected_shape():
    shape = NetworkShape(6, 6, 2)
    assert shape.checked_params(np.zeros((3, 56), dtype=np.float32), batched=True).dtype == np.float64
    with pytest.raises(ValueError, match=r"\(P, 56\) for network 6-6-2, got \(56,\)"):
        shape.checked_params(np.zeros(56), batched=True)
    with pytest.raises(ValueError, match=r"\(56,\)"):
        shape.checked_params(np.zeros((1, 56)), batched=False)
    with pytest.raises(ValueError, match="NaN"):
        shape.checked_params(np.full(56, np.inf), batched=False)
