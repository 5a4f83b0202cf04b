"""S-plane (S-surface) control, the paper's comparison baseline.

Per channel, F = -F_max (2 / (1 + exp(-k_1 e - k_2 de - k_i int e)) - 1): a sigmoid of a PD
(plus integral) argument, the form used for AUVs at Harbin Engineering University (Liu
Xueming, 2000; see docs/model.md for the formula and citation). It uses no model.
Channels: surge (e_u and its integral), heave (depth error, its rate and integral),
pitch and yaw (wrapped errors, and rates). The integral is clamped (anti-windup) so that
|k_i int e| <= 2.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auvlog.angles import wrap_angle
from auvlog.vehicle import SscGains

INTEGRAL_CLAMP = 2.0


def ssc_gains(g: SscGains) -> np.ndarray:
    """[F_max (4), k1 (4), k2 (4), ki (4)], channels surge, heave, pitch, yaw."""
    return np.array([*g.F_max, *g.k1, *g.k2, *g.ki])


@njit(cache=True, error_model="numpy", inline="always")
def _splane(e, de, ie, G, j):
    x = G[4 + j] * e + G[8 + j] * de + G[12 + j] * ie
    return -G[j] * (2.0 / (1.0 + math.exp(-x)) - 1.0)


@njit(cache=True, error_model="numpy", inline="always")
def ssc_control(y, sp, integ, G, feedforward, out):
    """Commanded [X, Y, Z, M, N] into ``out``; ``integ`` = [int e_u, int e_z]."""
    u, w, q, r = y[0], y[2], y[3], y[4]
    z, theta, psi = y[7], y[8], y[9]
    ff = 1.0 if feedforward else 0.0
    ct, st = math.cos(theta), math.sin(theta)
    out[0] = _splane(u - sp[0], 0.0, integ[0], G, 0)
    out[1] = 0.0
    out[2] = _splane(z - sp[5], -u * st + w * ct - ff * sp[6], integ[1], G, 1)
    out[3] = _splane(wrap_angle(theta - sp[8]), q - ff * sp[9], 0.0, G, 2)
    out[4] = _splane(wrap_angle(psi - sp[2]), r / ct - ff * sp[3], 0.0, G, 3)


@njit(cache=True, error_model="numpy", inline="always")
def clamp_integral(value, ki):
    """Anti-windup: keep |ki * value| <= INTEGRAL_CLAMP."""
    if ki <= 0.0:
        return value
    lim = INTEGRAL_CLAMP / ki
    return min(max(value, -lim), lim)
