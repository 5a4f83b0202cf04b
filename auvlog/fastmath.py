"""Branch-free |x|^y and arctan(x) that LLVM vectorises: the TD nonlinearity of eq. (23).

phi(x, b) = |x|^b arctan(x) is most of the closed loop's and the replay's time (four TD
channels x two terms x four RK4 stages a sample). glibc's ``pow`` and ``atan`` are scalar
calls with branches; these kernels are fdlibm's (the ``log`` and ``exp`` kernels around an
exact split of y log2|x|, ``s_atan.c``'s five intervals) written without branches: every interval
and special case is an LLVM ``select`` (:func:`_select`), exponent and mantissa are integer
operations on the IEEE-754 bits (:func:`_bits`, :func:`_from_bits`: bitcasts, no memory),
and int <-> double conversions use the 1.5 * 2^52 magic number (AVX2 has no packed
int64 -> double). A loop of :func:`phi` over lanes (:func:`phi_lanes`) then compiles to
AVX2 (4 doubles a ymm register). No fastmath: no FMA contraction, results identical on any
x86-64.

Accuracy (``tests/test_fastmath.py``, against glibc's correctly rounded ``math.pow`` and
``math.atan`` over the double range, subnormals, 0, inf and nan): :func:`atan` within 1 ulp
(it is fdlibm's ``atan`` bit for bit), :func:`pow_abs` within 2 ulp for 0 <= y <= 1 (the
TD exponents; the error grows like y beyond, 36 ulp at y = 64).
"""

from __future__ import annotations

import llvmlite.ir as llir
import numpy as np
from numba import config, njit, types
from numba.extending import intrinsic

_SIGN = -0x8000000000000000
_ABS = 0x7FFFFFFFFFFFFFFF
_MAGIC = 6755399441055744.0  # 1.5 * 2^52: (z + M) - M rounds z to an integer, |z| < 2^51
_MAGIC_BITS = 0x4338000000000000
_INF = float("inf")

# e_log.c's kernel: ln(1 + f) polynomial in s^2; e_exp.c's: e^g rational of degree 5
_LG1, _LG2, _LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
_LG4, _LG5, _LG6 = 2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_P1, _P2, _P3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
_P4, _P5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08
_LN2 = 6.93147180559945286227e-01
_INV_LN2 = 1.44269504088896338700e+00
_Y_HI = -0x1000  # keeps 41 significant bits: y_hi k is exact for |k| < 2^12

# s_atan.c: atan(1/2), atan(1), atan(3/2), atan(inf) as hi + lo; odd minimax polynomial
_AH0, _AH1 = 4.63647609000806093515e-01, 7.85398163397448278999e-01
_AH2, _AH3 = 9.82793723247329054082e-01, 1.57079632679489655800e+00
_AL0, _AL1 = 2.26987774529616870924e-17, 3.06161699786838301793e-17
_AL2, _AL3 = 1.39033110312309984516e-17, 6.12323399573676603587e-17
_T0, _T1, _T2 = 3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01
_T3, _T4, _T5 = -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02
_T6, _T7, _T8 = 6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02
_T9, _T10 = -3.65315727442169155270e-02, 1.62858201153657823623e-02


@intrinsic
def _bits(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64 (an LLVM bitcast)."""
    if not isinstance(x, types.Float):
        return None

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], llir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, i):
    """The float64 whose IEEE-754 bits are the int64 ``i`` (an LLVM bitcast)."""
    if not isinstance(i, types.Integer):
        return None

    def codegen(context, builder, sig, args):
        v = context.cast(builder, args[0], sig.args[0], types.int64)
        return builder.bitcast(v, llir.DoubleType())

    return types.float64(i), codegen


@intrinsic
def _select(typingctx, c, a, b):
    """``a if c else b`` as one LLVM ``select`` (both evaluated, no branch); float64 or int64."""
    if not isinstance(c, types.Boolean):
        return None
    if isinstance(a, types.Float) and isinstance(b, types.Float):
        ty = types.float64
    elif isinstance(a, types.Integer) and isinstance(b, types.Integer):
        ty = types.int64
    else:
        return None

    def codegen(context, builder, sig, args):
        av = context.cast(builder, args[1], sig.args[1], ty)
        bv = context.cast(builder, args[2], sig.args[2], ty)
        return builder.select(args[0], av, bv)

    return ty(c, a, b), codegen


if config.DISABLE_JIT:  # plain Python (NUMBA_DISABLE_JIT=1): intrinsics need the compiler

    def _bits(x):
        return int(np.float64(x).view(np.int64))

    def _from_bits(i):
        return float(np.uint64(i & 0xFFFFFFFFFFFFFFFF).view(np.float64))

    def _select(c, a, b):
        return a if c else b


@njit(cache=True, error_model="numpy", inline="always")
def pow_abs(x, y):
    """|x|^y for finite y >= 0 (pow(0, 0) = pow(inf, 0) = 1, pow(0, y) = 0, pow(inf, y) = inf,
    nan for nan x); within 2 ulp of glibc's correctly rounded ``pow`` for y <= 1 over every
    double x (the error grows like y beyond).

    |x| = 2^k m, m in [sqrt(2)/2, sqrt(2)); ln m by fdlibm's ``log`` kernel (s = f/(2 + f),
    f = m - 1, a degree-7 polynomial in s^2); y log2|x| = y_hi k + (y_lo k + y log2 m) with
    y_hi = y to 41 bits, so that y_hi k is exact; its integer part n is split off exactly and
    2^(z - n), |z - n| <= 1/2, is fdlibm's ``exp`` kernel; the exponent is scaled in two
    exact steps, so a subnormal result is rounded once.
    """
    hx0 = _bits(x) & _ABS
    sub = hx0 < 0x0010000000000000  # subnormal (or 0): scale by 2^54 first
    hx = _bits(_from_bits(hx0) * _select(sub, 18014398509481984.0, 1.0))
    mant = hx & 0x000FFFFFFFFFFFFF
    half = (mant + 0x00095F6400000000) & 0x0010000000000000  # m >= sqrt(2): halve it
    f = _from_bits(mant | (half ^ 0x3FF0000000000000)) - 1.0
    k = _from_bits((hx >> 52) - 1023 - _select(sub, 54, 0) + (half >> 52) + _MAGIC_BITS) - _MAGIC
    # ln m = f - (f^2/2 - s (f^2/2 + R(s^2)))
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    R = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7))) + w * (_LG2 + w * (_LG4 + w * _LG6))
    hfsq = 0.5 * f * f
    log2m = (f - (hfsq - s * (hfsq + R))) * _INV_LN2
    # y log2|x| = p + q, p = y_hi k exact; n = round(p) + round(rest), exactly split off
    y_hi = _from_bits(_bits(y) & _Y_HI)
    p = y_hi * k
    pm = p + _MAGIC
    q = (p - (pm - _MAGIC)) + ((y - y_hi) * k + y * log2m)
    qm = q + _MAGIC
    q -= qm - _MAGIC
    n = (_bits(pm) - _MAGIC_BITS) + (_bits(qm) - _MAGIC_BITS)
    # 2^q = e^g, |g| <= ln(2)/2: 1 - ((g c)/(c - 2) - g), c = g - g^2 P(g^2)
    g = q * _LN2
    t = g * g
    c = g - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    e = 1.0 - ((g * c) / (c - 2.0) - g)
    n1 = n >> 1
    res = e * _from_bits((n1 + 1023) << 52) * _from_bits((n - n1 + 1023) << 52)
    big = p + q  # beyond +-1100 the exponent fields above would wrap: inf or 0
    res = _select(big > 1100.0, _INF, _select(big < -1100.0, 0.0, res))
    # special x: 0, inf and nan
    res = _select(hx0 == 0, 0.0, _select(hx0 >= 0x7FF0000000000000, _from_bits(hx0), res))
    return _select(y == 0.0, 1.0, res)


@njit(cache=True, error_model="numpy", inline="always")
def atan(x):
    """arctan(x) (rad), fdlibm's ``atan`` bit for bit (within 1 ulp), without branches.

    |x| in [0, 7/16): t - t^3 P(t^2) with t = |x|; [7/16, 11/16), [11/16, 19/16),
    [19/16, 39/16): atan(c) + atan((|x| - c)/(1 + c|x|)), c = 1/2, 1, 3/2; beyond: pi/2 +
    atan(-1/|x|); the sign of x restored last.
    """
    hx = _bits(x)
    xa = _from_bits(hx & _ABS)
    r0 = xa < 0.4375
    r1 = xa < 0.6875
    r2 = xa < 1.1875
    r3 = xa < 2.4375
    num = _select(r0, xa, _select(r1, 2.0 * xa - 1.0, _select(r2, xa - 1.0, _select(
        r3, xa - 1.5, -1.0))))
    den = _select(r0, 1.0, _select(r1, 2.0 + xa, _select(r2, xa + 1.0, _select(
        r3, 1.0 + 1.5 * xa, xa))))
    hi = _select(r0, 0.0, _select(r1, _AH0, _select(r2, _AH1, _select(r3, _AH2, _AH3))))
    lo = _select(r0, 0.0, _select(r1, _AL0, _select(r2, _AL1, _select(r3, _AL2, _AL3))))
    t = num / den
    z = t * t
    w = z * z
    s1 = z * (_T0 + w * (_T2 + w * (_T4 + w * (_T6 + w * (_T8 + w * _T10)))))
    s2 = w * (_T1 + w * (_T3 + w * (_T5 + w * (_T7 + w * _T9))))
    res = hi - ((t * (s1 + s2) - lo) - t)
    return _from_bits(_bits(res) | (hx & _SIGN))


@njit(cache=True, error_model="numpy", inline="always")
def phi(x, b):
    """|x|^b arctan(x), the TD nonlinearity of eq. (23); phi(0) = 0 for every b >= 0."""
    return _select(x == 0.0, 0.0, pow_abs(x, b) * atan(x))


@njit(cache=True, error_model="numpy", inline="always")
def phi_lanes(lanes):
    """``lanes[i] = phi(lanes[i], lanes[n + i])`` for i < n, ``lanes`` a (2n,) array:
    arguments then exponents. One loop with no branch, which LLVM vectorises: the exponents
    in the same array as the arguments let it prove the lanes independent without a run-time
    check (it refuses one for a loop of fewer than 16 iterations)."""
    n = lanes.shape[0] // 2
    for i in range(n):
        lanes[i] = phi(lanes[i], lanes[n + i])
