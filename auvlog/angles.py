"""Angle wrapping, one definition for the whole package (compiled, scalar or array)."""

from __future__ import annotations

import math

from numba import vectorize


@vectorize(["float64(float64)"], cache=True)
def wrap_angle(a):
    """Wrap an angle (rad) to (-pi, pi]; works on scalars and arrays, and inside numba code.

    NaN (a gap) stays NaN.
    """
    if a != a:
        return a
    return math.pi - (math.pi - a) % (2.0 * math.pi)
