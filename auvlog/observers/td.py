"""TD (tracking-differentiator) disturbance observers, eqs. (29)-(32).

State ``xo`` = [u_hat, d1_hat, w_hat, d3_hat, theta_hat, q_hat, d4_hat, psi_hat, r_hat, d5_hat]
(m/s, N, m/s, N, rad, rad/s, N m, rad, rad/s, N m). The disturbances d_1, d_3, d_4, d_5
are in force/moment units: the model reads ``m_u du = f_1 m_u + X + d_1`` and so on.
The drift of each estimate is the model's own nominal term f_i (:func:`free_accel`).

Innovation: as printed, (31)-(32) innovate the pitch/yaw channels with the angle error,
which gives an error polynomial with no s term (unstable for any positive gain,
docs/model.md). The default innovates with the rate error q_hat - q, r_hat - r.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auvlog.angles import wrap_angle
from auvlog.model.dynamics import free_accel
from auvlog.model.params import M_Q, M_R, M_U, M_W
from auvlog.rk4 import combine, stage_point
from auvlog.vehicle import TdGains

TD_STATE = ("u_hat", "d_hat_1", "w_hat", "d_hat_3", "theta_hat", "q_hat", "d_hat_4",
            "psi_hat", "r_hat", "d_hat_5")
_N = 10
# gain array layout: b (4), R (4), L (8), innovation flag (0 rate, 1 angle)
_B, _R, _L, _INNOV = 0, 4, 8, 16


def td_gains(g: TdGains, innovation: str | None = None) -> np.ndarray:
    """Pack TD gains into the array the kernels read; ``innovation`` overrides the file's."""
    mode = innovation or g.innovation
    return np.array([*g.b, *g.R, *g.L, 1.0 if mode == "angle" else 0.0])


@njit(cache=True, error_model="numpy", inline="always")
def _phi(x, b):
    """|x|^b arctan(x), the TD nonlinearity of eq. (23)."""
    return abs(x) ** b * math.atan(x) if x != 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def td_rhs(xo, y, T, P, G, f, out):
    """Observer ODE right-hand side; ``y`` = measured [u, v, w, q, r, x, y, z, theta, psi],
    ``T`` = commanded [X, Y, Z, M, N]; ``f`` = the nominal terms ``free_accel`` at ``y``
    (eq. 12), which the caller computes once per interval since ``y`` is held."""
    _td_rhs(xo, y, math.cos(y[8]), T, P, G, f, out)


@njit(cache=True, error_model="numpy", inline="always")
def _td_rhs(xo, y, ct, T, P, G, f, out):
    """:func:`td_rhs` with ``ct`` = cos(theta) of ``y``, held with ``y`` over an interval."""
    u, w, q, r = y[0], y[2], y[3], y[4]
    theta, psi = y[8], y[9]
    angle = G[_INNOV] == 1.0
    # eq. (29): surge
    out[0] = f[0] + (T[0] + xo[1]) / P[M_U]
    R1 = G[_R]
    out[1] = R1 * R1 * (-G[_L] * _phi(xo[0] - u, G[_B]) - G[_L + 1] * _phi(xo[1] / R1, G[_B]))
    # eq. (30): heave
    out[2] = f[2] + (T[2] + xo[3]) / P[M_W]
    R3 = G[_R + 1]
    out[3] = R3 * R3 * (-G[_L + 2] * _phi(xo[2] - w, G[_B + 1])
                        - G[_L + 3] * _phi(xo[3] / R3, G[_B + 1]))
    # eq. (31): pitch
    out[4] = xo[5]
    out[5] = f[3] + (T[3] + xo[6]) / P[M_Q]
    e4 = xo[4] - theta if angle else xo[5] - q
    R4 = G[_R + 2]
    out[6] = R4 * R4 * (-G[_L + 4] * _phi(e4, G[_B + 2]) - G[_L + 5] * _phi(xo[6] / R4, G[_B + 2]))
    # eq. (32): yaw
    out[7] = xo[8] / ct
    out[8] = f[4] + (T[4] + xo[9]) / P[M_R]
    e5 = wrap_angle(xo[7] - psi) if angle else xo[8] - r
    R5 = G[_R + 3]
    out[9] = R5 * R5 * (-G[_L + 6] * _phi(e5, G[_B + 3]) - G[_L + 7] * _phi(xo[9] / R5, G[_B + 3]))


@njit(cache=True, error_model="numpy", inline="always")
def td_observer_advance(xo, y, T, f, n_sub, h, P, G, k1, k2, k3, k4, tmp):
    """Advance ``xo`` in place by ``n_sub`` RK4 steps of ``h`` (s), ``y`` and ``T`` held.

    ``f`` = ``free_accel`` at ``y`` (eq. 12), computed once by the caller (the closed loop
    shares it with the controller); ``k1``..``k4``, ``tmp`` are (10,) scratch arrays.
    """
    ct = math.cos(y[8])
    for _ in range(n_sub):
        for j in range(_N):
            tmp[j] = xo[j]
        _td_rhs(tmp, y, ct, T, P, G, f, k1)
        stage_point(xo, k1, 0.5 * h, tmp, _N)
        _td_rhs(tmp, y, ct, T, P, G, f, k2)
        stage_point(xo, k2, 0.5 * h, tmp, _N)
        _td_rhs(tmp, y, ct, T, P, G, f, k3)
        stage_point(xo, k3, h, tmp, _N)
        _td_rhs(tmp, y, ct, T, P, G, f, k4)
        combine(xo, h, k1, k2, k3, k4, _N)


@njit(cache=True, error_model="numpy")
def substeps(dt, h_max):
    """RK4 sub-steps over a sample interval ``dt`` (s): (count, length <= ``h_max``)."""
    n_sub = max(1, math.ceil(dt / h_max))
    return n_sub, dt / n_sub


@njit(cache=True, error_model="numpy")
def td_observer_step(xo, y, T, dt, h_max, P, G, work):
    """Advance ``xo`` in place over ``dt`` (s) with ``y`` and ``T`` held, by RK4 sub-steps.

    ``work`` is a (6, 10) scratch array.
    """
    n_sub, h = substeps(dt, h_max)
    f = work[5]
    free_accel(y[0], y[1], y[2], y[3], y[4], y[8], P, f)
    td_observer_advance(xo, y, T, f, n_sub, h, P, G, work[0], work[1], work[2], work[3], work[4])


def td_initial_state(y: np.ndarray) -> np.ndarray:
    """Observer state started on the measurement, with zero disturbance estimates."""
    xo = np.zeros(_N)
    xo[0], xo[2], xo[4], xo[5], xo[7], xo[8] = y[0], y[2], y[8], y[3], y[9], y[4]
    return xo
