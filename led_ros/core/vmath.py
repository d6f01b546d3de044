"""cos, sin, atan2 and asin that the lane loops can vectorise, for the compiled engines.

The math library's cos, sin, atan2 and asin are calls that a loop over lanes cannot vectorise, and
in the batched kernels they took a quarter of the time (positioning: two atan2, two asin and a
sincos per robot and step).  These are FreeBSD msun's algorithms (``k_sin.c``, ``k_cos.c``,
``s_atan.c``, ``e_atan2.c``, ``e_asin.c``; errors below one ulp) with every branch turned into a
select, so a loop over lanes vectorises and a lane's result does not depend on its neighbours.
They are plain float64 operations, no fastmath, with fused multiply-adds only where written
(``fma``, exact on every machine): the same bits in a scalar call and in any vector, so the
scalar episode kernels and the batched ones still agree bit for bit.

They are not the math library's bits (they differ from it in the last place for some arguments,
``test/test_vmath.py`` measures by how much), so an engine uses them everywhere it evaluates the
world (scalar and batched kernels alike), and the reference pymunk engine keeps its own.

Domains: ``cos_sin`` for |x| < 2**20 (the three-part reduction by pi/2 holds its 2 ulps there; a
robot's heading stays far below), ``atan2`` for any finite (y, x), ``asin`` for x in [-1, 1].
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np
from llvmlite import ir as llvm_ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["COS_SIN_DOMAIN", "asin", "atan2", "bits_of", "cos_sin", "fma", "from_bits"]

COS_SIN_DOMAIN = 2.0**20  # |x| below it, cos_sin is accurate (module docstring)

_hex = float.fromhex


# --- the kernels' building blocks (netkernels.exp uses them too) --------------------------------
# mypy sees how the kernels call them; numba sees the intrinsics, typed by their typing context.
if TYPE_CHECKING:
    def fma(a: float, b: float, c: float) -> float: ...
    def bits_of(x: float) -> np.uint64: ...
    def from_bits(u: np.uint64) -> float: ...
else:
    @intrinsic
    def fma(typingctx, a, b, c):  # numba's intrinsic signature: typingctx is unused
        """a * b + c rounded once (LLVM's fma: the instruction, or an exact library call)."""
        def codegen(context, builder, signature, args):
            double = llvm_ir.DoubleType()
            fma_type = llvm_ir.FunctionType(double, [double] * 3)
            fn = cgutils.get_or_insert_function(builder.module, fma_type, "llvm.fma.f64")
            return builder.call(fn, args)

        return types.float64(types.float64, types.float64, types.float64), codegen

    @intrinsic
    def bits_of(typingctx, x):
        """The 64 bits of the double x, as an unsigned integer."""
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], llvm_ir.IntType(64))

        return types.uint64(types.float64), codegen

    @intrinsic
    def from_bits(typingctx, u):
        """The double whose 64 bits are u."""
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], llvm_ir.DoubleType())

        return types.float64(types.uint64), codegen


# --- cos and sin: reduction by pi/2, then k_cos / k_sin on [-pi/4, pi/4] ------------------------
_TWO_OVER_PI = _hex("0x1.45f306dc9c883p-1")
_SHIFT = _hex("0x1.8p52")  # z + SHIFT rounds z to an integer, held in the low bits
_PIO2_1 = _hex("0x1.921fb54442d18p0")  # pi / 2 = PIO2_1 + PIO2_2 + PIO2_3 to 159 bits
_PIO2_2 = _hex("0x1.1a62633145c07p-54")
_PIO2_3 = _hex("-0x1.f1976b7ed8fbcp-110")
_S1, _S2, _S3, _S4, _S5, _S6 = (-1.66666666666666324348e-01, 8.33333333332248946124e-03,
                                -1.98412698298579493134e-04, 2.75573137070700676789e-06,
                                -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C1, _C2, _C3, _C4, _C5, _C6 = (4.16666666666666019037e-02, -1.38888888888741095749e-03,
                                2.48015872894767294178e-05, -2.75573143513906633035e-07,
                                2.08757232129817482790e-09, -1.13596475577881948265e-11)


@numba.njit(cache=True, inline="always")
def cos_sin(x: float) -> tuple[float, float]:
    """(cos x, sin x) for |x| < COS_SIN_DOMAIN, with no branch."""
    z = fma(x, _TWO_OVER_PI, _SHIFT)
    quadrant = bits_of(z) & np.uint64(3)
    n = z - _SHIFT
    r = fma(-n, _PIO2_1, x)  # exact: the product's high part cancels x's
    r = fma(-n, _PIO2_2, r)
    r = fma(-n, _PIO2_3, r)
    z = r * r
    w = z * z
    # k_sin (its tail term is 0: r carries the reduction's whole result)
    ps = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    sin_r = r + z * r * (_S1 + z * ps)
    # k_cos
    pc = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    one_minus = 1.0 - hz
    cos_r = one_minus + (((1.0 - one_minus) - hz) + z * pc)
    odd = (quadrant & np.uint64(1)) != np.uint64(0)
    sin_x = cos_r if odd else sin_r
    cos_x = sin_r if odd else cos_r
    sin_x = -sin_x if (quadrant & np.uint64(2)) != np.uint64(0) else sin_x
    cos_x = -cos_x if ((quadrant + np.uint64(1)) & np.uint64(2)) != np.uint64(0) else cos_x
    return cos_x, sin_x


# --- atan2: s_atan's reduction to four breakpoints, then e_atan2's quadrants -------------------
# s_atan's breakpoints 7/16, 11/16, 19/16, 39/16 split x >= 0 into five intervals; from the second
# on, t = (P x + Q) / (R x + S) is its reduced argument, s_atan's (2x - 1) / (2 + x), (x - 1) / (x + 1),
# (x - 1.5) / (1 + 1.5 x) and -1 / x operation for operation, and atan x = ATAN_HI + atan t.
_ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01,
            1.57079632679489655800e+00)
_ATAN_LO = (2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17,
            6.12323399573676603587e-17)
_AT0, _AT1, _AT2, _AT3, _AT4, _AT5, _AT6, _AT7, _AT8, _AT9, _AT10 = (
    3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
    -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
    6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
    -3.65315727442169155270e-02, 1.62858201153657823623e-02)
_ATAN_FLAT = 2.0**66
_SMALLEST = 5e-324
_PI = 3.1415926535897931160e+00
_PI_LO = 1.2246467991473531772e-16


@numba.njit(cache=True, inline="always")
def _atan_nonnegative(x: float) -> float:
    """atan(x) for x >= 0 (inf included), with no branch."""
    x = min(x, _ATAN_FLAT)  # s_atan's pi / 2 from 2**66 on; and 0 * inf would be NaN below
    # The interval's constants by selects (a table lookup would stop the lane loops vectorising).
    i1, i2, i3, i4 = x >= 0.4375, x >= 0.6875, x >= 1.1875, x >= 2.4375
    p = 0.0 if i4 else (1.0 if i2 else 2.0)
    q = -1.0 if i4 else (-1.5 if i3 else -1.0)
    r = 1.0 if i4 else (1.5 if i3 else 1.0)
    s = 0.0 if i4 else (1.0 if i2 else 2.0)
    hi = _ATAN_HI[3] if i4 else (_ATAN_HI[2] if i3 else (_ATAN_HI[1] if i2 else _ATAN_HI[0]))
    lo = _ATAN_LO[3] if i4 else (_ATAN_LO[2] if i3 else (_ATAN_LO[1] if i2 else _ATAN_LO[0]))
    t = (p * x + q) / (r * x + s) if i1 else x
    z = t * t
    w = z * z
    s1 = z * (_AT0 + w * (_AT2 + w * (_AT4 + w * (_AT6 + w * (_AT8 + w * _AT10)))))
    s2 = w * (_AT1 + w * (_AT3 + w * (_AT5 + w * (_AT7 + w * _AT9))))
    return hi - ((t * (s1 + s2) - lo) - t) if i1 else t - t * (s1 + s2)


@numba.njit(cache=True, inline="always")
def atan2(y: float, x: float) -> float:
    """The angle of (x, y) in [-pi, pi] for finite x and y (e_atan2's signed zeros), with no branch."""
    # x = 0 divides by the smallest double instead: the ratio is then inf or huge, atan pi / 2, as for
    # x = 0 itself, and a kernel compiled with Python's error model never meets a division by zero.
    z = _atan_nonnegative(abs(y) / max(abs(x), _SMALLEST))
    left = bits_of(x) >> np.uint64(63) != np.uint64(0)  # x < 0, and x = -0.0 as e_atan2 has it
    angle = _PI - (z - _PI_LO) if left else z
    return -angle if bits_of(y) >> np.uint64(63) != np.uint64(0) else angle


# --- asin: e_asin's two formulas, both computed, one kept --------------------------------------
_PIO2_HI = 1.57079632679489655800e+00
_PIO2_LO = 6.12323399573676603587e-17
_PIO4_HI = 7.85398163397448278999e-01
_PS0, _PS1, _PS2, _PS3, _PS4, _PS5 = (1.66666666666666657415e-01, -3.25565818622400915405e-01,
                                      2.01212532134862925881e-01, -4.00555345006794114027e-02,
                                      7.91534994289814532176e-04, 3.47933107596021167570e-05)
_QS1, _QS2, _QS3, _QS4 = (-2.40339491173441421878e+00, 2.02094576023350569471e+00,
                          -6.88283971605453293030e-01, 7.70381505559019352791e-02)
_HIGH_WORD = np.uint64(0xFFFFFFFF00000000)


@numba.njit(cache=True, inline="always")
def asin(x: float) -> float:
    """asin(x) for x in [-1, 1], with no branch."""
    a = abs(x)
    small = a < 0.5
    t = x * x if small else (1.0 - a) * 0.5
    p = t * (_PS0 + t * (_PS1 + t * (_PS2 + t * (_PS3 + t * (_PS4 + t * _PS5)))))
    q = 1.0 + t * (_QS1 + t * (_QS2 + t * (_QS3 + t * _QS4)))
    ratio = p / q
    near_zero = x + x * ratio
    s = np.sqrt(t)
    near_one = _PIO2_HI - (2.0 * (s + s * ratio) - _PIO2_LO)  # a >= 0.975
    w = from_bits(bits_of(s) & _HIGH_WORD)  # s to 21 significant bits, so w * w is exact
    c = (t - w * w) / max(s + w, _SMALLEST)  # s + w = 0 only where this formula is not kept
    middle = _PIO4_HI - ((2.0 * s * ratio - (_PIO2_LO - 2.0 * c)) - (_PIO4_HI - 2.0 * w))
    big = near_one if a >= 0.975 else middle
    big = -big if x < 0.0 else big
    return near_zero if small else big
