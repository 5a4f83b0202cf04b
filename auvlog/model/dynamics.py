"""Kinematics (eq. 3) and dynamics (eq. 4) of the 5-DOF model, compiled.

Body velocities nu = [u, v, w, q, r] (m/s, rad/s); pose eta = [x, y, z, theta, psi]
(m, rad; z depth, positive down). The generalized force tau = [X, Y, Z, M, N] (N, N m).
The mass matrix is diagonal, so ``nu_dot = free_accel(nu, eta) + tau / mass``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auvlog.model.params import (
    BUOYANCY,
    M_QQ,
    M_R,
    M_U,
    M_UQ,
    M_UW,
    M_V,
    M_W,
    MASS,
    N_UR,
    N_UV,
    N_VV,
    WEIGHT,
    X_QQ,
    X_RR,
    X_UU,
    X_VV,
    X_WW,
    Y_UR,
    Y_V,
    Y_VV,
    Z_B,
    Z_G,
    Z_UQ,
    Z_UW,
    Z_WW,
)
from auvlog.model.params import M_Q as M_Q_

TWO_PI = 2.0 * math.pi


@njit(cache=True, error_model="numpy", inline="always")
def free_accel(u, v, w, q, r, theta, P, out):
    """Accelerations of eq. (4) with zero control force: the nominal terms f_1..f_5 (eq. 12).

    ``out`` (5,) receives [du, dv, dw, dq, dr] in m/s^2, rad/s^2.
    """
    m = P[MASS]
    # (m - X_udot) du = X_uu u|u| + X_vv v^2 + X_ww w^2 + X_qq q^2 + X_rr r^2
    # (eq. 4 prints X_uu u^2; u|u| keeps the drag opposing the motion when u < 0)
    out[0] = (P[X_UU] * u * abs(u) + P[X_VV] * v * v + P[X_WW] * w * w + P[X_QQ] * q * q
              + P[X_RR] * r * r) / P[M_U]
    # (m - Y_vdot) dv = -(m - Y_ur) u r + Y_v u v + Y_v|v| v|v|
    out[1] = (-(m - P[Y_UR]) * u * r + P[Y_V] * u * v + P[Y_VV] * v * abs(v)) / P[M_V]
    # (m - Z_wdot) dw = -(m - Z_uq) u q + Z_uw u w + Z_w|w| w|w| + m z_g q^2
    out[2] = (-(m - P[Z_UQ]) * u * q + P[Z_UW] * u * w + P[Z_WW] * w * abs(w)
              + m * P[Z_G] * q * q) / P[M_W]
    # (I_y - M_qdot) dq = M_q|q| q|q| - M_uq u q - M_uw u w - (z_g W - z_b B) sin(theta)
    #                     - m z_g (w q - v r)
    out[3] = (P[M_QQ] * q * abs(q) - P[M_UQ] * u * q - P[M_UW] * u * w
              - (P[Z_G] * P[WEIGHT] - P[Z_B] * P[BUOYANCY]) * math.sin(theta)
              - m * P[Z_G] * (w * q - v * r)) / P[M_Q_]
    # (I_z - N_rdot) dr = N_uv u v + N_v|v| v|v| + N_ur u r
    out[4] = (P[N_UV] * u * v + P[N_VV] * v * abs(v) + P[N_UR] * u * r) / P[M_R]


@njit(cache=True, error_model="numpy", inline="always")
def kinematics(u, v, w, q, r, theta, psi, out):
    """Eq. (3): ``out`` (5,) receives [dx, dy, dz, dtheta, dpsi]."""
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    out[0] = u * cp * ct - v * sp + w * cp * st
    out[1] = u * sp * ct + v * cp + w * sp * st
    out[2] = -u * st + w * ct
    out[3] = q
    out[4] = r / ct


def mass_vector(P: np.ndarray) -> np.ndarray:
    """Effective masses [m_u, m_v, m_w, m_q, m_r] (kg, kg m^2) of eq. (11)."""
    return P[[M_U, M_V, M_W, M_Q_, M_R]].copy()
