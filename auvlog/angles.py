"""Angle wrapping to (-pi, pi], defined once: a compiled scalar form and an array form."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def wrap_angle(a):
    """Wrap a scalar angle (rad) to (-pi, pi]; for compiled kernels."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


def wrap_angles(a):
    """Wrap angles (rad, scalar or array) to (-pi, pi]; NaN (a gap) stays NaN."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)
