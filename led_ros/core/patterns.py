"""What demonstration learning shares across tasks: who drives, what a pass returns, and
per-pattern backprop over recorded pairs.

The task engines' episode kernels learn as they run (``train_online``, ``batch_updates``); a
recording, or the pairs of a D-offline run, is learnt here, in order, one pattern at a time.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import numba
import numpy as np

from led_ros.core.netkernels import DRIVER_DEMONSTRATOR, DRIVER_NETWORK, add_delta_rule, forward_into
from led_ros.core.network import NetworkShape

__all__ = ["Driver", "LearnResult", "train_patterns"]


class Driver(enum.IntEnum):
    """Who sets the wheel speeds during an episode."""

    NETWORK = DRIVER_NETWORK
    DEMONSTRATOR = DRIVER_DEMONSTRATOR


class LearnResult(NamedTuple):
    """What a pass of demonstration learning over T trials produced.

    params: the new parameters (n,) for online learning, or each trial's accumulated weight
    change (T, n) for batch learning; fitness: (T,) fitness of each trial's episode;
    mse: mean squared teaching error per output; steps: (T,) steps each episode ran.
    """

    params: np.ndarray
    fitness: np.ndarray
    mse: float
    steps: np.ndarray


@numba.njit(cache=True)
def _train_patterns(params: np.ndarray, inputs: np.ndarray, targets: np.ndarray, lr: float, n_hidden: int) -> float:
    """Per-pattern backprop over recorded (N, I) inputs and (N, O) targets, in order; returns SSE."""
    hidden = np.empty(n_hidden)
    nonzero = np.empty(inputs.shape[1], dtype=np.int64)
    out = np.empty(targets.shape[1])
    d_out = np.empty(targets.shape[1])
    d_hid = np.empty(n_hidden)
    sq = 0.0
    for k in range(inputs.shape[0]):
        forward_into(params, inputs[k], hidden, out, nonzero)
        sq += add_delta_rule(params, inputs[k], hidden, out, targets[k], lr, params, d_out, d_hid)
    return sq


def train_patterns(params: np.ndarray, inputs: np.ndarray, targets: np.ndarray, lr: float,
                   shape: NetworkShape) -> tuple[np.ndarray, float]:
    """Per-pattern backprop over recorded pairs: (new params, mean squared error per output)."""
    new = np.ascontiguousarray(params, dtype=np.float64).copy()
    sq = _train_patterns(new, np.ascontiguousarray(inputs, dtype=np.float64),
                         np.ascontiguousarray(targets, dtype=np.float64), lr, shape.n_hidden)
    return new, float(sq / max(targets.size, 1))
