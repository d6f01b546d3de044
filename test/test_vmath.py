"""led_ros.core.vmath: the engines' cos, sin, atan2 and asin against the math library, and the same
bits in a vector loop as in a scalar call."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from led_ros.core import vmath

RNG = np.random.default_rng(20261221)


@numba.njit(error_model="numpy")
def _cos_sin_loop(x, cos_out, sin_out):
    for j in range(x.size):  # the lane loops' shape: LLVM vectorises it
        cos_out[j], sin_out[j] = vmath.cos_sin(x[j])


@numba.njit(error_model="numpy")
def _atan2_loop(y, x, out):
    for j in range(x.size):
        out[j] = vmath.atan2(y[j], x[j])


@numba.njit(error_model="numpy")
def _asin_loop(x, out):
    for j in range(x.size):
        out[j] = vmath.asin(x[j])


@numba.njit(error_model="python")
def _one_cos_sin(x):
    return vmath.cos_sin(x)


@numba.njit(error_model="python")
def _one_atan2(y, x):
    return vmath.atan2(y, x)


@numba.njit(error_model="python")
def _one_asin(x):
    return vmath.asin(x)


def _cos_sin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.empty_like(x), np.empty_like(x)
    _cos_sin_loop(x, c, s)
    return c, s


def _atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    _atan2_loop(y, x, out)
    return out


def _asin(x: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    _asin_loop(x, out)
    return out


def _ulps(value: np.ndarray, reference: np.ndarray) -> float:
    """The largest distance between value and the math library's result, in units of the latter's last place."""
    return float(np.max(np.abs(value - reference) / np.spacing(np.abs(reference))))


def _headings(n: int) -> dict[str, np.ndarray]:
    near_axes = RNG.integers(-4000, 4000, n) * (math.pi / 2) + RNG.standard_normal(n) * 1e-7
    return {"one turn": RNG.uniform(-4.0, 4.0, n), "many turns": RNG.uniform(-3000.0, 3000.0, n),
            "to the domain's edge": RNG.uniform(-vmath.COS_SIN_DOMAIN, vmath.COS_SIN_DOMAIN, n),
            "near multiples of pi / 2": near_axes, "tiny": RNG.standard_normal(n) * 1e-9}


@pytest.mark.parametrize("kind", list(_headings(1)))
def test_cos_sin_is_within_two_ulps_of_the_math_library(kind: str) -> None:
    x = _headings(50_000)[kind]
    c, s = _cos_sin(x)
    assert _ulps(c, np.cos(x)) <= 2.0
    assert _ulps(s, np.sin(x)) <= 2.0


def test_cos_sin_at_multiples_of_half_pi() -> None:
    """Where the reduction cancels almost everything: k pi / 2 rounded, r of about k ulps of pi / 2."""
    x = np.arange(-4000, 4001) * (math.pi / 2)
    c, s = _cos_sin(x)
    assert _ulps(c, np.cos(x)) <= 1.0 and _ulps(s, np.sin(x)) <= 1.0


# The share of arguments given exactly the math library's bits, as measured on 200,000 uniform ones
# (printed beside each bound; 50,000 here): msun's algorithms round faithfully and glibc's almost always
# correctly, so a lost correction term shows as a lower share long before it shows as 2 ulps.
SAME_BITS = {"cos": 0.93, "sin": 0.95, "asin below 0.5": 0.88, "asin to 0.975": 0.85, "asin to 1": 0.92}


def test_most_values_are_the_math_librarys_bits() -> None:
    n = 50_000
    x = RNG.uniform(-math.pi / 4, math.pi / 4, n)  # no reduction: k_cos and k_sin alone
    c, s = _cos_sin(x)
    shares = {"cos": np.mean(c == np.cos(x)), "sin": np.mean(s == np.sin(x))}  # measured 0.964, 0.974
    for name, lo, hi in (("asin below 0.5", 0.0, 0.5), ("asin to 0.975", 0.5, 0.975), ("asin to 1", 0.975, 1.0)):
        h = RNG.uniform(lo, hi, n)  # measured 0.910, 0.871, 0.943
        shares[name] = np.mean(_asin(h) == np.arcsin(h))
    assert all(shares[name] >= bound for name, bound in SAME_BITS.items()), shares


def test_atan2_is_within_one_ulp_of_the_math_library() -> None:
    n = 50_000
    y = RNG.standard_normal(n) * 10.0 ** RNG.uniform(-8, 8, n)
    x = RNG.standard_normal(n) * 10.0 ** RNG.uniform(-8, 8, n)
    assert _ulps(_atan2(y, x), np.arctan2(y, x)) <= 1.0
    # Around each of s_atan's breakpoints, where the reduction changes formula.
    ratios = np.concatenate([b + np.arange(-1000, 1001) * np.spacing(b) for b in (0.4375, 0.6875, 1.1875, 2.4375)])
    signs = RNG.choice([-1.0, 1.0], (2, ratios.size))
    y, x = signs[0] * ratios, signs[1] * np.ones_like(ratios)
    assert _ulps(_atan2(y, x), np.arctan2(y, x)) <= 1.0


def test_asin_is_within_one_ulp_of_the_math_library() -> None:
    x = np.concatenate([RNG.uniform(-1.0, 1.0, 50_000), RNG.uniform(0.0, 0.2, 50_000),
                        np.nextafter(np.array([0.5, 0.975]), [[0.0], [1.0]]).ravel(), [0.5, 0.975]])
    assert _ulps(_asin(x), np.arcsin(x)) <= 1.0


def test_the_special_values_are_the_math_librarys() -> None:
    c, s = _one_cos_sin(0.0)
    assert (c, s) == (1.0, 0.0)
    # On the axes, the signed zeros and +-pi exactly; x = 0 (no division by zero, even under
    # Python's error model) and the extremes within an ulp.
    for y, x in [(0.0, 1.0), (-0.0, 1.0), (0.0, -1.0), (-0.0, -1.0), (0.0, 0.0), (-0.0, -0.0), (1.0, 0.0),
                 (-1.0, 0.0)]:
        got = _one_atan2(y, x)
        assert got == math.atan2(y, x) and math.copysign(1.0, got) == math.copysign(1.0, math.atan2(y, x)), (y, x)
    for y, x in [(2.0, -0.0), (-2.0, -0.0), (1e300, 1e-300), (1e-300, 1e300), (-1e-300, -1e300)]:
        assert _one_atan2(y, x) == pytest.approx(math.atan2(y, x), rel=2.3e-16), (y, x)
    for x in (0.0, -0.0, 1.0, -1.0, 0.5, -0.5):
        assert _one_asin(x) == math.asin(x), x


def test_a_vector_loop_gives_the_scalar_calls_bits() -> None:
    """The property the kernels stand on: a lane's value does not depend on its place in a vector."""
    x = np.concatenate(list(_headings(997).values()))
    c, s = _cos_sin(x)
    assert [(float(a), float(b)) for a, b in zip(c, s)] == [_one_cos_sin(v) for v in x]
    y = RNG.standard_normal(x.size)
    assert _atan2(y, x).tolist() == [_one_atan2(a, b) for a, b in zip(y, x)]
    h = RNG.uniform(-1.0, 1.0, x.size)
    assert _asin(h).tolist() == [_one_asin(v) for v in h]
