"""Scalar-loop network kernels for the compiled engines.

They implement ``led_ros.core.network`` (the numpy reference, same flat layout: W1 (H, I) row-major,
b1 (H,), W2 (O, H) row-major, b2 (O,)) without allocating, so an episode runs its network every
step with no Python and no garbage.  Tests hold them to the reference.
"""

from __future__ import annotations

import ctypes
import math
import sys

import numba
import numpy as np
from llvmlite import binding as llvm_binding
from llvmlite import ir as llvm_ir
from numba.core import cgutils, types
from numba.extending import intrinsic

# Who drives an episode, and how the network learns from the teaching input meanwhile.
DRIVER_NETWORK, DRIVER_DEMONSTRATOR = 0, 1
LEARN_NONE, LEARN_ONLINE, LEARN_BATCH = 0, 1, 2

# Beyond these bounds 1 / (1 + exp(v)) is exactly 0 or 1 in float64: exp(v) is inf above EXP_MAX,
# and 1 + exp(v) rounds to 1 below EXP_NEGLIGIBLE.  Trained networks saturate often, and the math
# library's overflow and underflow paths (errno handling) cost many times a normal exp.
EXP_MAX = math.log(sys.float_info.max)  # the largest v with exp(v) finite
EXP_NEGLIGIBLE = -50.0




def _c_exp_address() -> int:
    """The address of the C library's exp, as the process resolves the name.

    numba's math.exp calls it through numba's helper and, on glibc, the old-ABI exp whose SVID
    error wrapper costs about a fifth of the call; both end in the same function, and the tests
    hold ``clamped_exp`` to math.exp bit for bit.  Where the name cannot be resolved (Windows),
    numba's own helper is used.
    """
    try:
        return ctypes.cast(ctypes.CDLL(None).exp, ctypes.c_void_p).value
    except (OSError, AttributeError, TypeError):
        from numba import _helperlib

        return _helperlib.c_helpers["exp"]


# A symbol of our own: compiled (and cached) kernels call it by name, resolved at load.
llvm_binding.add_symbol("led_ros_c_exp", _c_exp_address())


@intrinsic
def _c_exp(typingctx, v):  # noqa: ARG001 (numba's intrinsic signature)
    if not isinstance(v, types.Float):
        return None

    def codegen(context, builder, signature, args):
        double = llvm_ir.DoubleType()
        fn = cgutils.get_or_insert_function(builder.module, llvm_ir.FunctionType(double, [double]), "led_ros_c_exp")
        return builder.call(fn, [context.cast(builder, args[0], signature.args[0], types.float64)])

    return types.float64(v), codegen


@numba.njit(cache=True, inline="always")
def clamped_exp(v: float) -> float:
    """exp(v) where ``logistic_of_exp`` uses it: v raised to EXP_NEGLIGIBLE, and 0 past EXP_MAX.

    Never on exp's overflow or underflow paths (past EXP_MAX the value is not used).
    """
    return _c_exp(0.0 if v > EXP_MAX else max(v, EXP_NEGLIGIBLE))


@numba.njit(cache=True, inline="always")
def logistic_of_exp(v: float, e: float) -> float:
    """1 / (1 + exp(v)) given e = clamped_exp(v): the same bits as the plain formula."""
    return 0.0 if v > EXP_MAX else 1.0 / (1.0 + e)


@numba.njit(cache=True, inline="always")
def logistic(a: float) -> float:
    """1 / (1 + exp(-a)), bit for bit, without exp's overflow and underflow paths."""
    return logistic_of_exp(-a, clamped_exp(-a))


@numba.njit(cache=True, inline="always")
def forward_into(params: np.ndarray, x: np.ndarray, hidden: np.ndarray, out: np.ndarray,
                 nonzero: np.ndarray) -> None:
    """Write the hidden (H,) and output (O,) logistic activations of input x (I,).

    Sensor inputs are mostly zero (nothing in range), so only the nonzero ones are visited.  Each
    hidden sum is still bias + w_0 x_0 + w_1 x_1 + ... in input order, and a skipped term would add
    exactly 0, so the result is the dense one bit for bit.  ``nonzero`` (I,) int64 is scratch.
    """
    n_in, n_hid, n_out = x.shape[0], hidden.shape[0], out.shape[0]
    b1 = n_hid * n_in
    w2 = b1 + n_hid
    b2 = w2 + n_out * n_hid
    m = 0
    for i in range(n_in):
        if x[i] != 0.0:
            nonzero[m] = i
            m += 1
    for h in range(n_hid):
        hidden[h] = params[b1 + h]
    for k in range(m):
        i = nonzero[k]
        xi = x[i]
        for h in range(n_hid):
            hidden[h] += params[h * n_in + i] * xi
    for h in range(n_hid):
        hidden[h] = logistic(hidden[h])
    for o in range(n_out):
        acc = params[b2 + o]
        row = w2 + o * n_hid
        for h in range(n_hid):
            acc += params[row + h] * hidden[h]
        out[o] = logistic(acc)


@numba.njit(cache=True, inline="always")
def add_delta_rule(params: np.ndarray, x: np.ndarray, hidden: np.ndarray, out: np.ndarray,
                   target: np.ndarray, lr: float, dest: np.ndarray, delta_out: np.ndarray,
                   delta_hid: np.ndarray) -> float:
    """Add lr * (-dE/dparams) of one pattern to ``dest``; return the pattern's summed squared error.

    ``dest`` may be ``params`` itself (per-pattern online learning): both deltas are computed from
    the old weights before anything is written.  ``delta_out`` (O,) and ``delta_hid`` (H,) are
    scratch buffers.
    """
    n_in, n_hid, n_out = x.shape[0], hidden.shape[0], out.shape[0]
    b1 = n_hid * n_in
    w2 = b1 + n_hid
    b2 = w2 + n_out * n_hid
    sq = 0.0
    for o in range(n_out):
        err = target[o] - out[o]
        sq += err * err
        delta_out[o] = err * out[o] * (1.0 - out[o])
    for h in range(n_hid):
        back = 0.0
        for o in range(n_out):
            back += params[w2 + o * n_hid + h] * delta_out[o]
        delta_hid[h] = back * hidden[h] * (1.0 - hidden[h])
    for o in range(n_out):
        step = lr * delta_out[o]
        row = w2 + o * n_hid
        for h in range(n_hid):
            dest[row + h] += step * hidden[h]
        dest[b2 + o] += step
    for h in range(n_hid):
        step = lr * delta_hid[h]
        row = h * n_in
        for i in range(n_in):
            dest[row + i] += step * x[i]
        dest[b1 + h] += step
    return sq

