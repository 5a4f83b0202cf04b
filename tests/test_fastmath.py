"""auvlog.fastmath against glibc's math.pow / math.atan (correctly rounded) in ulp.

The grid spans every binade of the double range (subnormals included) on both sides of
1, plus the edge cases; a cruder kernel (exp(b log|x|) in plain double, a shorter
polynomial, no subnormal scaling) fails the ulp bounds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from auvlog.fastmath import atan, phi, phi_lanes, pow_abs

EDGES = [5e-324, 1e-320, 2.2250738585072009e-308, 2.2250738585072014e-308, 1e-300, 0.5,
         math.sqrt(0.5), 1.0 - 2**-53, 1.0, 1.0 + 2**-52, math.sqrt(2.0), 1.5, 2.0, 1e300,
         1.7976931348623157e308]


@njit(error_model="numpy")
def _pow_all(x, y, out):
    for i in range(x.shape[0]):
        out[i] = pow_abs(x[i], y)


@njit(error_model="numpy")
def _atan_all(x, out):
    for i in range(x.shape[0]):
        out[i] = atan(x[i])


@njit(error_model="numpy")
def _phi_one(x, b):
    return phi(x, b)


@njit(error_model="numpy")
def _phi_lanes(lanes):
    phi_lanes(lanes)


def _ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in units in the last place (same-sign finite doubles, or equal)."""
    ia, ib = a.view(np.int64), b.view(np.int64)
    sign = np.int64(-0x8000000000000000)
    ia = np.where(ia < 0, sign - ia, ia)
    ib = np.where(ib < 0, sign - ib, ib)
    return np.abs(ia - ib)


@pytest.fixture(scope="module")
def grid():
    rng = np.random.default_rng(20261217)
    x = np.concatenate([10.0 ** rng.uniform(-323.5, 308.2, 40_000),
                        rng.uniform(0.0, 4.0, 20_000), 10.0 ** rng.uniform(-6, 2, 20_000),
                        EDGES])
    return x[x > 0.0]


def _glibc_pow(x: np.ndarray, y: float) -> np.ndarray:
    out = np.empty_like(x)
    for i, a in enumerate(x):
        try:
            out[i] = math.pow(a, y)
        except OverflowError:
            out[i] = math.inf
    return out


@pytest.mark.parametrize("b", [0.0, 0.1, 0.37, 0.5, 0.9, 1.0])
def test_pow_within_2_ulp_over_the_double_range(grid, b):
    out = np.empty_like(grid)
    _pow_all(grid, b, out)
    ref = _glibc_pow(grid, b)
    assert _ulps(out, ref).max() <= 2, grid[np.argmax(_ulps(out, ref))]
    _pow_all(-grid, b, out)  # |x|
    assert _ulps(out, ref).max() <= 2


def test_pow_beyond_one_grows_like_the_exponent(grid):
    """Overflow to inf, underflow through the subnormals to 0, and the stated growth."""
    for b, bound in ((2.0, 4), (10.0, 10)):
        out = np.empty_like(grid)
        _pow_all(grid, b, out)
        ref = _glibc_pow(grid, b)
        assert np.array_equal(np.isinf(out), np.isinf(ref)) and np.array_equal(out == 0, ref == 0)
        assert _ulps(out, ref).max() <= bound, b


def test_pow_special_values():
    x = np.array([0.0, -0.0, math.inf, -math.inf, math.nan])
    out = np.empty(5)
    _pow_all(x, 0.1, out)
    assert out[0] == 0.0 and out[1] == 0.0 and out[2] == math.inf and out[3] == math.inf
    assert math.isnan(out[4])
    _pow_all(x, 0.0, out)
    assert (out == 1.0).all()  # as C's pow, nan included


def test_atan_within_1_ulp(grid):
    x = np.concatenate([grid, -grid, [0.0, -0.0, math.inf, -math.inf]])
    out = np.empty_like(x)
    _atan_all(x, out)
    ref = np.array([math.atan(a) for a in x])
    assert _ulps(out, ref).max() <= 1
    assert math.copysign(1.0, out[-3]) == -1.0  # atan(-0) = -0
    one = np.empty(1)
    _atan_all(np.array([math.nan]), one)
    assert math.isnan(one[0])


def test_phi_is_eq23_with_phi_of_zero_zero():
    """phi(x, b) = |x|^b atan(x) to 3 ulp, in the scalar and the lane form; phi(0) = 0."""
    rng = np.random.default_rng(7)
    x = rng.choice([-1.0, 1.0], 4000) * 10.0 ** rng.uniform(-8, 3, 4000)
    b = rng.choice([0.0, 0.1, 0.5, 1.0], 4000)
    ref = np.array([abs(a) ** c * math.atan(a) for a, c in zip(x, b, strict=True)])
    lanes = np.concatenate([x, b])
    _phi_lanes(lanes)
    assert _ulps(lanes[:4000], ref).max() <= 3
    assert _phi_one(x[0], b[0]) == lanes[0]
    for b0 in (0.0, 0.1, 1.0):
        assert _phi_one(0.0, b0) == 0.0 and _phi_one(-0.0, b0) == 0.0
    assert _phi_one(math.inf, 0.1) == math.inf and _phi_one(-math.inf, 0.1) == -math.inf
    assert math.isnan(_phi_one(math.nan, 0.1))
