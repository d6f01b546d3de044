"""Structure-of-arrays helpers for the batched evaluation kernels of the fast engines.

A generation's (sample, trial) episodes run together as *lanes*: every per-robot quantity is an
array over lanes, and each stage of a step is a loop over lanes that LLVM vectorises.  A lane
computes exactly what the scalar episode kernel computes, operation for operation and in the same
order, with no fastmath: a value that the scalar kernel skips (an object out of range, a zero
input) is added here as an exact 0.0, and a branch becomes a select.  So a lane's result does not
depend on its neighbours, on its place in a vector or on how lanes are split into blocks, and the
batched kernels equal the scalar one bit for bit.

The math library's functions are calls that no lane loop vectorises, so the kernels compute their
own: exp (``netkernels.exp``, the C library's algorithm and bits) and cos, sin, atan2 and asin
(``led_ros.core.vmath``, msun's algorithms, branch-free), the scalar kernels the same as the lanes.
Their table lookups (exp's, the IR strengths') are compiled as scalar loads, not vector gathers
(``led_ros._compile_without_gathers``): a gather is many times slower where processors carry the
mitigation of Gather Data Sampling.

Timing (``python -m led_ros.bench --compare``) chose the block sizes and four terms per pass of
the input sums; a block's lane loops cost a fixed set-up each step, so blocks are as large as
threading allows.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from led_ros.core.netkernels import logistic

__all__ = ["BLOCK", "EXPONENT_BITS", "check_exponents", "compact", "hidden_preactivations", "lane_weights",
           "logistic_at", "logistic_rows", "output_preactivations", "power", "serial_and_parallel",
           "table_strengths", "zero_input_outputs"]

# Lanes per block (exploration's; positioning has its own): blocks are the unit of threading.
BLOCK = 64
EXPONENT_BITS = 6  # ``power`` takes exponents below 2 ** EXPONENT_BITS


def serial_and_parallel(kernel: Callable[..., Any]) -> tuple[Any, Any]:
    """``kernel`` (a function whose outer loop is a ``numba.prange``) compiled twice, serial and
    threaded, each with its own on-disk cache.

    numba names a cache entry by the function's qualified name and line, not by its flags: two
    compilations of one function share an entry, and whichever is compiled second loads the
    other's machine code (the threaded kernel then runs serially).  The threaded one is therefore
    compiled from a copy under another name.
    """
    copy = types.FunctionType(kernel.__code__, kernel.__globals__, kernel.__name__ + "_parallel",
                              kernel.__defaults__, kernel.__closure__)
    copy.__qualname__ = kernel.__qualname__ + "_parallel"
    return numba.njit(cache=True)(kernel), numba.njit(cache=True, parallel=True)(copy)


def check_exponents(*exponents: int) -> None:
    """Raise ValueError unless every IR exponent is an integer that ``power`` takes."""
    for e in exponents:
        if int(e) != e or not 0 <= e < 2**EXPONENT_BITS:
            raise ValueError(f"IR exponents must be integers in [0, {2**EXPONENT_BITS}), got {e}")


@numba.njit(cache=True, inline="always")
def lane_weights(params: np.ndarray, n_trials: int, first: int, count: int) -> np.ndarray:
    """(n_params, count): the network of each lane; lane j is episode first + j, sample (first + j) // T."""
    wt = np.empty((params.shape[1], count))
    for j in range(count):
        p = (first + j) // n_trials
        for k in range(params.shape[1]):
            wt[k, j] = params[p, k]
    return wt


@numba.njit(cache=True, inline="always")
def compact(flags: np.ndarray, count: int, idx: np.ndarray) -> int:
    """Write the lanes whose flag is set into idx[:m] in ascending order; return m (no branch)."""
    m = 0
    for j in range(count):
        idx[m] = j
        m += flags[j]
    return m


@numba.njit(cache=True, inline="always")
def hidden_preactivations(wt: np.ndarray, inp: np.ndarray, n_in: int, n_hid: int, count: int,
                          pre: np.ndarray, first: int) -> None:
    """pre[h] = b1[h] + w[h, first] x[first] + w[h, first + 1] x[first + 1] + ..., for every lane.

    Inputs before ``first`` must be 0 in every lane.  ``forward_into`` skips zero inputs; here they
    add w * 0.0 = +-0.0, which changes no sum, so both give the same bits.
    """
    b1 = n_hid * n_in
    for h in range(n_hid):
        for j in range(count):
            pre[h, j] = wt[b1 + h, j]
    # Two hidden units and four inputs per pass over the lanes, each sum's terms added one by one
    # in input order: an input read serves both sums, and each sum is loaded and stored once.
    h = 0
    while h + 2 <= n_hid:
        r0, r1 = h * n_in, (h + 1) * n_in
        i = first
        while i + 4 <= n_in:
            for j in range(count):
                x0, x1, x2, x3 = inp[i, j], inp[i + 1, j], inp[i + 2, j], inp[i + 3, j]
                pre[h, j] = (((pre[h, j] + wt[r0 + i, j] * x0) + wt[r0 + i + 1, j] * x1)
                             + wt[r0 + i + 2, j] * x2) + wt[r0 + i + 3, j] * x3
                pre[h + 1, j] = (((pre[h + 1, j] + wt[r1 + i, j] * x0) + wt[r1 + i + 1, j] * x1)
                                 + wt[r1 + i + 2, j] * x2) + wt[r1 + i + 3, j] * x3
            i += 4
        while i < n_in:
            for j in range(count):
                pre[h, j] += wt[r0 + i, j] * inp[i, j]
                pre[h + 1, j] += wt[r1 + i, j] * inp[i, j]
            i += 1
        h += 2
    if h < n_hid:
        row = h * n_in
        for i in range(first, n_in):
            for j in range(count):
                pre[h, j] += wt[row + i, j] * inp[i, j]


@numba.njit(cache=True, inline="always")
def output_preactivations(wt: np.ndarray, hidden: np.ndarray, n_in: int, n_hid: int, n_out: int,
                          count: int, acc: np.ndarray) -> None:
    """acc[o] = b2[o] + v[o, 0] h[0] + v[o, 1] h[1] + ... for every lane."""
    w2 = n_hid * n_in + n_hid
    b2 = w2 + n_out * n_hid
    for o in range(n_out):
        for j in range(count):
            acc[o, j] = wt[b2 + o, j]
        row = w2 + o * n_hid
        for h in range(n_hid):
            for j in range(count):
                acc[o, j] += wt[row + h, j] * hidden[h, j]


@numba.njit(cache=True, inline="always")
def logistic_at(pre: np.ndarray, rows: int, idx: np.ndarray, m: int, out: np.ndarray,
                packed: np.ndarray) -> None:
    """out[r, j] = logistic(pre[r, j]) for the m lanes j in idx, computed packed in ``packed`` (m,)."""
    for r in range(rows):
        for q in range(m):
            packed[q] = pre[r, idx[q]]
        for q in range(m):  # contiguous: this loop vectorises
            packed[q] = logistic(packed[q])
        for q in range(m):
            out[r, idx[q]] = packed[q]


@numba.njit(cache=True, inline="always")
def logistic_rows(pre: np.ndarray, rows: int, count: int, out: np.ndarray) -> None:
    """out[r, j] = logistic(pre[r, j]) for lanes 0 .. count - 1."""
    for r in range(rows):
        for j in range(count):
            out[r, j] = logistic(pre[r, j])


@numba.njit(cache=True, inline="always")
def zero_input_outputs(wt: np.ndarray, n_in: int, n_hid: int, n_out: int, count: int,
                       hidden: np.ndarray, out: np.ndarray) -> None:
    """The hidden (H, L) and output (O, L) activations of each lane's network when every input is 0.

    The same operations as ``forward_into`` with no nonzero input, so the same bits.
    """
    b1 = n_hid * n_in
    w2 = b1 + n_hid
    b2 = w2 + n_out * n_hid
    for j in range(count):
        for h in range(n_hid):
            hidden[h, j] = logistic(wt[b1 + h, j])
        for o in range(n_out):
            acc = wt[b2 + o, j]
            row = w2 + o * n_hid
            for h in range(n_hid):
                acc += wt[row + h, j] * hidden[h, j]
            out[o, j] = logistic(acc)


@numba.njit(cache=True, inline="always")
def table_strengths(table: np.ndarray, step: float, kind: int, gap: np.ndarray, lo: int, hi: int,
                    strength: np.ndarray, in_table: np.ndarray) -> None:
    """``ir_contribution``'s strength at gaps lo .. hi - 1 (m), and whether the gap lies in the table."""
    top = table.shape[1] - 1
    for u in range(lo, hi):
        xs = max(gap[u], 0.0) / step
        i = min(int(xs), top - 1)  # clamped only to keep the read in bounds; in_table decides
        frac = xs - i
        strength[u] = table[kind, i] * (1.0 - frac) + table[kind, i + 1] * frac
        in_table[u] = int(xs) < top


@numba.njit(cache=True, inline="always")
def power(base: float, exponent: int) -> float:
    """base ** exponent by squaring, the multiplications of ``ir_contribution`` (0 <= exponent < 64)."""
    result = 1.0
    for bit in range(EXPONENT_BITS):  # a fixed count, so the lane loop around it vectorises
        result *= base if (exponent >> bit) & 1 else 1.0
        base *= base
    return result
