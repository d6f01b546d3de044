"""Scalar-loop network kernels for the compiled engines.

They implement ``led_ros.core.network`` (the numpy reference, same flat layout: W1 (H, I) row-major,
b1 (H,), W2 (O, H) row-major, b2 (O,)) without allocating, so an episode runs its network every
step with no Python and no garbage.  Tests hold them to the reference.
"""

from __future__ import annotations

import math
import struct
import sys
from decimal import Decimal, localcontext

import numba
import numpy as np

from led_ros.core.vmath import bits_of, fma, from_bits

# Who drives an episode, and how the network learns from the teaching input meanwhile.
DRIVER_NETWORK, DRIVER_DEMONSTRATOR = 0, 1
LEARN_NONE, LEARN_ONLINE, LEARN_BATCH = 0, 1, 2

# Beyond these bounds 1 / (1 + exp(v)) is exactly 0 or 1 in float64: exp(v) is inf above EXP_MAX,
# and 1 + exp(v) rounds to 1 below EXP_NEGLIGIBLE.  Trained networks saturate often, and the math
# library's overflow and underflow paths (errno handling) cost many times a normal exp.
EXP_MAX = math.log(sys.float_info.max)  # the largest v with exp(v) finite
EXP_NEGLIGIBLE = -50.0


# --- exp, computed here --------------------------------------------------------------------------
# The math library's exp is a call the lane loops cannot vectorise.  This is glibc's exp (Szabolcs
# Nagy's algorithm, sysdeps/ieee754/dbl-64/e_exp.c) operation for operation as glibc's x86-64 FMA
# build evaluates it, for x in (-512, EXP_MAX]: the same bits (the tests compare it with math.exp
# there), in any loop, on any machine (LLVM's fma is exact everywhere).
_EXP_INV_LN2_N = float.fromhex("0x1.71547652b82fep+7")  # N / ln 2, N = 128 table entries
_EXP_NEG_LN2_HI_N = float.fromhex("-0x1.62e42fefa0000p-8")
_EXP_NEG_LN2_LO_N = float.fromhex("-0x1.cf79abc9e3b3ap-47")
_EXP_C2, _EXP_C3, _EXP_C4, _EXP_C5 = (float.fromhex(h) for h in (
    "0x1.ffffffffffdbdp-2", "0x1.555555555543cp-3", "0x1.55555cf172b91p-5", "0x1.1111167a4d017p-7"))
_EXP_SHIFT = float.fromhex("0x1.8p52")
_EXP_TINY = float.fromhex("0x1p-54")  # below it, exp(x) is 1 + x
_EXP_LARGE = 512.0  # from it, the scale is built 2**1009 small and multiplied back
_EXP_2_1009 = float.fromhex("0x1p1009")


def _exp_table() -> np.ndarray:
    """glibc's table: for k < 128, 2 ** (k / 128) = H (1 + T) with H its double and T the
    correction; entry 2k holds T's bits, 2k + 1 H's bits less k << 45 (``e_exp_data.c``)."""
    def bits(d: float) -> int:
        value: int = struct.unpack("<Q", struct.pack("<d", d))[0]
        return value

    table = np.empty(256, dtype=np.uint64)
    with localcontext() as ctx:
        ctx.prec = 60
        for k in range(128):
            exact = Decimal(2) ** (Decimal(k) / 128)
            high = float(exact)
            table[2 * k] = bits(float((exact - Decimal(high)) / Decimal(high)))
            table[2 * k + 1] = (bits(high) - (k << 45)) % (1 << 64)
    return table


_EXP_TABLE = _exp_table()


@numba.njit(cache=True, inline="always")
def exp(x: float) -> float:
    """exp(x) for x in (-512, EXP_MAX], with no branch (see above)."""
    z = fma(x, _EXP_INV_LN2_N, _EXP_SHIFT)
    ki = bits_of(z)
    kd = z - _EXP_SHIFT
    r = fma(kd, _EXP_NEG_LN2_HI_N, x)
    r = fma(kd, _EXP_NEG_LN2_LO_N, r)
    idx = (ki & np.uint64(127)) << np.uint64(1)
    tail = from_bits(_EXP_TABLE[idx])
    large = x >= _EXP_LARGE
    sbits = _EXP_TABLE[idx + np.uint64(1)] + (ki << np.uint64(45)) - (np.uint64(1009 << 52) if large else np.uint64(0))
    p1 = fma(r, _EXP_C3, _EXP_C2)
    t0 = r + tail
    r2 = r * r
    p2 = fma(r, _EXP_C5, _EXP_C4)
    q = fma(p1, r2, t0)
    tmp = fma(r2 * r2, p2, q)
    scale = from_bits(sbits)
    y = fma(scale, tmp, scale)
    y = y * _EXP_2_1009 if large else y
    return 1.0 + x if abs(x) < _EXP_TINY else y


@numba.njit(cache=True, inline="always")
def clamped_exp(v: float) -> float:
    """exp(v) where ``logistic_of_exp`` uses it: v raised to EXP_NEGLIGIBLE, and 0 past EXP_MAX.

    Never on exp's overflow or underflow paths (past EXP_MAX the value is not used).
    """
    return exp(0.0 if v > EXP_MAX else max(v, EXP_NEGLIGIBLE))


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

