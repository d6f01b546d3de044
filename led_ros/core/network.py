"""Reference numpy implementation of the 3-layer logistic feed-forward controller.

Pagliuca & Nolfi (2015) use 6-6-2 (Khepera) and 32-6-2 (marXbot) networks:
inputs in [0, 1], one layer of logistic hidden units with biases and a layer of
logistic output units with biases, so outputs lie in (0, 1).  The same network
is trained by evolution (many parameter vectors evaluated at once, see
:func:`forward`) and by backpropagation on a demonstrator's teaching inputs
(:func:`backprop_online`, :func:`backprop_batch`).

This module is the readable oracle the compiled engine is tested against, so
every formula below is part of the contract.

Flat parameter layout
---------------------
A network with ``I`` inputs, ``H`` hidden and ``O`` output units has
``n_params = H * I + H + O * H + O`` parameters, stored as::

    params = concatenate([W1.ravel(), b1, W2.ravel(), b2])

    W1  (H, I)  row-major: W1[j, i] (input i -> hidden j) is params[j * I + i]
    b1  (H,)    starts at H * I
    W2  (O, H)  row-major: W2[k, j] (hidden j -> output k), starts at H * I + H
    b2  (O,)    starts at H * I + H + O * H

6-6-2 has 36 + 6 + 12 + 2 = 56 parameters, 32-6-2 has 192 + 6 + 12 + 2 = 212.
A population is a ``(P, n_params)`` array, one individual per row.

Forward pass (per pattern ``x``)
--------------------------------
``h = logistic(W1 @ x + b1)``, ``o = logistic(W2 @ h + b2)`` with
``logistic(z) = 1 / (1 + exp(-z))`` evaluated as ``1 / (1 + exp(-z))`` for
``z >= 0`` and ``exp(z) / (1 + exp(z))`` for ``z < 0`` (never overflows).

Delta rule (per pattern, error ``E = 0.5 * sum_k (t_k - o_k)^2``)
----------------------------------------------------------------
::

    delta_o = (t - o) * o * (1 - o)             (O,)
    delta_h = (W2.T @ delta_o) * h * (1 - h)    (H,)
    dW2 = outer(delta_o, h)    db2 = delta_o
    dW1 = outer(delta_h, x)    db1 = delta_h

Both deltas are computed with the weights as they were before the pattern's
update.  These terms equal ``-dE/dparams`` (the descent direction);
:func:`gradient` sums them over patterns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "NetworkShape",
    "SinglePattern",
    "logistic",
    "logistic_float",
    "forward",
    "propagate",
    "gradient",
    "backprop_online",
    "backprop_batch",
    "mean_squared_error",
]


@dataclass(frozen=True)
class NetworkShape:
    """Layer sizes of an ``n_inputs``-``n_hidden``-``n_outputs`` network."""

    n_inputs: int
    n_hidden: int
    n_outputs: int

    def __post_init__(self) -> None:
        for name in ("n_inputs", "n_hidden", "n_outputs"):
            value = getattr(self, name)
            # bool is an int subclass; NetworkShape(True, ...) is surely a bug.
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")

    def __str__(self) -> str:
        return f"{self.n_inputs}-{self.n_hidden}-{self.n_outputs}"

    @property
    def n_params(self) -> int:
        """Length of the flat parameter vector."""
        return self.n_hidden * (self.n_inputs + 1) + self.n_outputs * (self.n_hidden + 1)

    def checked_params(self, params: ArrayLike, batched: bool) -> np.ndarray:
        """``params`` as a contiguous float64 array, (P, n_params) if ``batched`` else (n_params,).

        Raises ValueError for another shape or for NaN or infinite values.
        """
        params = np.ascontiguousarray(params, dtype=np.float64)
        if params.ndim != (2 if batched else 1) or params.shape[-1] != self.n_params:
            want = f"(P, {self.n_params})" if batched else f"({self.n_params},)"
            raise ValueError(f"params must have shape {want} for network {self}, got {params.shape}")
        if not np.all(np.isfinite(params)):
            raise ValueError("params contain NaN or infinite values")
        return params

    def unpack(
        self, params: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Split flat parameters into layer arrays.

        params (..., n_params) -> W1 (..., H, I), b1 (..., H), W2 (..., O, H),
        b2 (..., O).  The results are views of ``params`` (writing to them
        writes to ``params``) whenever ``params`` is already an ndarray.
        """
        params = np.asarray(params)
        if params.ndim == 0:
            raise ValueError(f"params must have shape (..., {self.n_params}), got a scalar")
        if params.shape[-1] != self.n_params:
            raise ValueError(
                f"params has {params.shape[-1]} values, network {self} needs {self.n_params}"
            )
        I, H, O = self.n_inputs, self.n_hidden, self.n_outputs  # noqa: E741 (the module docstring's I, H, O)
        lead = params.shape[:-1]
        b1_at = H * I
        W2_at = b1_at + H
        b2_at = W2_at + O * H
        # Slicing the last axis and splitting it with reshape never copies.
        W1 = params[..., :b1_at].reshape(*lead, H, I)
        b1 = params[..., b1_at:W2_at]
        W2 = params[..., W2_at:b2_at].reshape(*lead, O, H)
        b2 = params[..., b2_at:]
        return W1, b1, W2, b2

    def pack(self, W1: ArrayLike, b1: ArrayLike, W2: ArrayLike, b2: ArrayLike) -> np.ndarray:
        """Inverse of :meth:`unpack`: layer arrays -> new (..., n_params) float array.

        W1 (..., H, I), b1 (..., H), W2 (..., O, H), b2 (..., O); all must share
        the same leading (batch) shape.
        """
        I, H, O = self.n_inputs, self.n_hidden, self.n_outputs  # noqa: E741 (the module docstring's I, H, O)
        parts = {
            "W1": (np.asarray(W1, dtype=float), (H, I)),
            "b1": (np.asarray(b1, dtype=float), (H,)),
            "W2": (np.asarray(W2, dtype=float), (O, H)),
            "b2": (np.asarray(b2, dtype=float), (O,)),
        }
        lead = None
        for name, (array, core) in parts.items():
            k = len(core)
            if array.ndim < k or array.shape[array.ndim - k :] != core:
                raise ValueError(
                    f"{name} must have shape (..., {', '.join(map(str, core))}) "
                    f"for network {self}, got {array.shape}"
                )
            if lead is None:
                lead = array.shape[: array.ndim - k]
            elif array.shape[: array.ndim - k] != lead:
                raise ValueError(
                    f"{name} has batch shape {array.shape[: array.ndim - k]}, "
                    f"W1 has {lead}"
                )
        assert lead is not None  # parts is never empty
        flat = [array.reshape(*lead, -1) for array, _ in parts.values()]
        return np.concatenate(flat, axis=-1)


def logistic(x: ArrayLike) -> np.ndarray:
    """Elementwise ``1 / (1 + exp(-x))``, same shape as ``x``.

    ``exp`` is only ever applied to ``-|x|``, so large ``|x|`` neither overflows
    nor warns: logistic(1000) == 1.0 and logistic(-1000) == 0.0.
    """
    x = np.asarray(x, dtype=float)
    z = np.exp(-np.abs(x))
    result: np.ndarray = np.where(x >= 0, 1.0 / (1.0 + z), z / (1.0 + z))
    return result


def logistic_float(z: float) -> float:
    """:func:`logistic` of one Python float, with the math library's exp."""
    e = math.exp(-abs(z))
    return 1.0 / (1.0 + e) if z >= 0 else e / (1.0 + e)


class SinglePattern:
    """One network run on one pattern at a time, in Python floats: for a controller that answers
    one observation a step (the pymunk engines, the graph's lockstep client, the policy node).

    The forward pass of the module docstring, each sum the bias plus the terms in input order, and
    :func:`logistic_float`.  On a 6-6-2 network it takes 6 us a pattern against numpy's 20
    (:func:`propagate` on one row: a dozen calls on arrays of a few numbers).  Its outputs equal
    :func:`forward`'s to rounding: numpy's exp and its matmul's order of additions are not these.
    """

    def __init__(self, shape: NetworkShape, params: np.ndarray) -> None:
        W1, b1, W2, b2 = shape.unpack(np.asarray(params, dtype=float))
        self._hidden = list(zip(W1.tolist(), b1.tolist()))
        self._output = list(zip(W2.tolist(), b2.tolist()))

    def outputs(self, x: Sequence[float]) -> list[float]:
        """The O outputs for the I inputs ``x``, Python floats."""
        return _layer(self._output, _layer(self._hidden, x))


def _layer(units: list[tuple[list[float], float]], x: Sequence[float]) -> list[float]:
    activations = []
    for weights, bias in units:
        total = bias
        for w, v in zip(weights, x):
            total += w * v
        activations.append(logistic_float(total))
    return activations


def forward(shape: NetworkShape, params: ArrayLike, inputs: ArrayLike) -> np.ndarray:
    """Network outputs for a batch of input patterns.

    Supported combinations (P networks, N patterns):

    * params (n_params,)    inputs (N, I)     -> (N, O)
    * params (P, n_params)  inputs (N, I)     -> (P, N, O)  every net sees the same inputs
    * params (P, n_params)  inputs (P, N, I)  -> (P, N, O)  net p sees inputs[p]
    """
    params = _as_params(shape, params, max_ndim=2)
    inputs = np.asarray(inputs, dtype=float)
    if inputs.ndim not in (2, 3) or inputs.shape[-1] != shape.n_inputs:
        raise ValueError(
            f"inputs must have shape (N, {shape.n_inputs}) or (P, N, {shape.n_inputs}) "
            f"for network {shape}, got {inputs.shape}"
        )
    if inputs.ndim == 3:
        if params.ndim != 2:
            raise ValueError(
                f"inputs of shape {inputs.shape} (one set per net) need params of "
                f"shape (P, {shape.n_params}), got {params.shape}"
            )
        if inputs.shape[0] != params.shape[0]:
            raise ValueError(
                f"inputs has sets for {inputs.shape[0]} nets, params has {params.shape[0]} nets"
            )
    return propagate(shape, params, inputs)[1]


def gradient(
    shape: NetworkShape, params: ArrayLike, inputs: ArrayLike, targets: ArrayLike
) -> np.ndarray:
    """Descent direction ``-dE/dparams`` summed over patterns, (n_params,).

    params (n_params,), inputs (N, I), targets (N, O); ``E`` is
    ``0.5 * sum (t - o)^2`` over patterns and outputs, i.e. the classic
    delta-rule accumulation in the flat layout.
    """
    params, inputs, targets = _check_training(shape, params, inputs, targets)
    return _gradient(shape, params, inputs, targets)


def backprop_online(
    shape: NetworkShape,
    params: ArrayLike,
    inputs: ArrayLike,
    targets: ArrayLike,
    lr: float,
) -> np.ndarray:
    """New params after one online pass: pattern 1 updates, pattern 2 uses them, ...

    params (n_params,), inputs (N, I), targets (N, O) -> new (n_params,) array;
    ``params`` itself is left unchanged.
    """
    params, inputs, targets = _check_training(shape, params, inputs, targets)
    lr = _check_lr(lr)
    updated = params.copy()
    for x, t in zip(inputs, targets):
        # Slicing keeps the (1, I)/(1, O) pattern axis the vectorised code expects.
        updated += lr * _gradient(shape, updated, x[None], t[None])
    return updated


def backprop_batch(
    shape: NetworkShape,
    params: ArrayLike,
    inputs: ArrayLike,
    targets: ArrayLike,
    lr: float,
) -> np.ndarray:
    """Weight change ``lr * gradient(...)`` over all patterns, (n_params,), NOT applied.

    The caller applies it (E&D evaluates ``ind + w``); ``params`` is unchanged.
    """
    params, inputs, targets = _check_training(shape, params, inputs, targets)
    change: np.ndarray = _check_lr(lr) * _gradient(shape, params, inputs, targets)
    return change


def mean_squared_error(
    shape: NetworkShape, params: ArrayLike, inputs: ArrayLike, targets: ArrayLike
) -> float:
    """Mean over patterns and outputs of ``(t - o)^2``.

    params (n_params,), inputs (N, I), targets (N, O).
    """
    params, inputs, targets = _check_training(shape, params, inputs, targets)
    outputs = propagate(shape, params, inputs)[1]
    return float(np.mean((targets - outputs) ** 2))


def propagate(
    shape: NetworkShape, params: np.ndarray, inputs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Hidden (..., N, H) and output (..., N, O) activations; inputs (..., N, I).

    ``forward``'s arithmetic without its checks of the arguments, for callers that checked them.
    """
    W1, b1, W2, b2 = shape.unpack(params)
    # Patterns are rows, so x @ W.T applies W to each; b[..., None, :] broadcasts
    # each net's bias over its N patterns.
    hidden = logistic(inputs @ np.swapaxes(W1, -1, -2) + b1[..., None, :])
    outputs = logistic(hidden @ np.swapaxes(W2, -1, -2) + b2[..., None, :])
    return hidden, outputs


def _gradient(
    shape: NetworkShape, params: np.ndarray, inputs: np.ndarray, targets: np.ndarray
) -> np.ndarray:
    """Unvalidated :func:`gradient`: params (n_params,), inputs (N, I), targets (N, O)."""
    hidden, outputs = propagate(shape, params, inputs)
    W2 = shape.unpack(params)[2]
    delta_o = (targets - outputs) * outputs * (1.0 - outputs)  # (N, O)
    delta_h = (delta_o @ W2) * hidden * (1.0 - hidden)  # (N, H): row n is W2.T @ delta_o[n]
    # delta.T @ activations sums the per-pattern outer products over N.
    return shape.pack(
        delta_h.T @ inputs, delta_h.sum(axis=0), delta_o.T @ hidden, delta_o.sum(axis=0)
    )


def _as_params(shape: NetworkShape, params: ArrayLike, max_ndim: int) -> np.ndarray:
    params = np.asarray(params, dtype=float)
    if not 1 <= params.ndim <= max_ndim:
        allowed = f"({shape.n_params},)" + (f" or (P, {shape.n_params})" if max_ndim == 2 else "")
        raise ValueError(f"params must have shape {allowed}, got {params.shape}")
    if params.shape[-1] != shape.n_params:
        raise ValueError(
            f"params has {params.shape[-1]} values, network {shape} needs {shape.n_params}"
        )
    return params


def _check_training(
    shape: NetworkShape, params: ArrayLike, inputs: ArrayLike, targets: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate one net's params (n_params,), inputs (N, I) and targets (N, O), N >= 1."""
    params = _as_params(shape, params, max_ndim=1)
    inputs = np.asarray(inputs, dtype=float)
    targets = np.asarray(targets, dtype=float)
    for name, array, width in (
        ("inputs", inputs, shape.n_inputs),
        ("targets", targets, shape.n_outputs),
    ):
        if array.ndim != 2 or array.shape[1] != width:
            raise ValueError(
                f"{name} must have shape (N, {width}) for network {shape}, got {array.shape}"
            )
    if targets.shape[0] != inputs.shape[0]:
        raise ValueError(
            f"targets has {targets.shape[0]} patterns, inputs has {inputs.shape[0]}"
        )
    if inputs.shape[0] == 0:
        raise ValueError("need at least one training pattern, got 0")
    for name, array in (("params", params), ("inputs", inputs), ("targets", targets)):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    return params, inputs, targets


def _check_lr(lr: float) -> float:
    lr = float(lr)
    if not (np.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be a finite positive number, got {lr}")
    return lr
