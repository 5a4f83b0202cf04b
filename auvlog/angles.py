"""Angle wrapping to (-pi, pi], defined once: a compiled scalar form and an array form."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def wrap_angle(a):
    """Wrap a scalar angle (rad) to (-pi, pi]; for compiled kernels. Equal bit for bit to
    pi - (pi - a) mod 2 pi: where |pi - a| < 2 pi the modulo is exact, so it is skipped (a
    sum instead of fmod, as :func:`wrap_angles_in_place`)."""
    d = math.pi - a
    if -2.0 * math.pi < d < 2.0 * math.pi:
        return math.pi - (d + 2.0 * math.pi if d < 0.0 else d)
    return math.pi - d % (2.0 * math.pi)


def wrap_angles(a):
    """Wrap angles (rad, scalar or array) to (-pi, pi]; NaN (a gap) stays NaN."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


_BLOCK = 1 << 16  # elements per block of in-place work (no column-sized temporaries)


def wrap_angles_in_place(a: np.ndarray) -> None:
    """Wrap a 1-D float64 array of angles (rad) to (-pi, pi] in place, equal bit for bit to
    :func:`wrap_angles`: where |pi - a| < 2 pi the modulo is exact, so it is skipped (a sum
    instead of fmod); a block with anything else takes :func:`wrap_angles`."""
    two_pi = 2.0 * np.pi
    for i in range(0, len(a), _BLOCK):
        blk = a[i:i + _BLOCK]
        d = np.subtract(np.pi, blk)
        if np.fmin.reduce(d, initial=np.inf) > -two_pi and np.fmax.reduce(d, initial=-np.inf) < two_pi:
            np.add(d, two_pi, out=d, where=d < 0.0)
            np.subtract(np.pi, d, out=blk)
        else:
            blk[:] = wrap_angles(blk)
