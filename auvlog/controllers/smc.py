"""Sliding-mode control, eqs. (13)-(22), derived from the model's own nominal terms.

Surfaces (14): S_1 = e_u + k_u int(e_u), S_2 = k_psi e_psi + de_psi, S_3 = k_z e_z + de_z,
S_4 = k_theta e_theta + de_theta, with the reaching law (17) dS = -k tanh(S) - k' S.
Instead of transcribing d_u, d_w, d_q, d_r of (22) (which carry slips, docs/model.md),
each force solves the reaching law through ``free_accel``, the same code the simulator
integrates. ``feedforward`` keeps the set-point derivatives; without it they are dropped
as in eq. (20). Yaw and pitch errors are wrapped to (-pi, pi].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auvlog.angles import wrap_angle
from auvlog.model.params import M_Q, M_R, M_U, M_W
from auvlog.vehicle import SmcGains


def smc_gains(g: SmcGains) -> np.ndarray:
    """[k_u, k_psi, k_z, k_theta, k_1..k_8] for the kernel."""
    return np.array([g.k_u, g.k_psi, g.k_z, g.k_theta, *g.k])


@njit(cache=True, error_model="numpy", inline="always")
def smc_control(y, sp, int_eu, d_hat, P, G, feedforward, f, out):
    """Commanded [X, Y, Z, M, N] (N, N m) into ``out``.

    ``y`` = [u, v, w, q, r, x, y, z, theta, psi]; ``sp`` a set-point row (SETPOINT_COLUMNS);
    ``int_eu`` = int e_u dt (m); ``d_hat`` = [d_1, d_3, d_4, d_5] estimates to cancel
    (zeros for plain SMC); ``f`` = ``free_accel`` at ``y``, the nominal terms f_i of eq. (12)
    (computed once per tick by the caller, which shares them with the TD observer).
    """
    u, w, q, r = y[0], y[2], y[3], y[4]
    z, theta, psi = y[7], y[8], y[9]
    k_u, k_psi, k_z, k_th = G[0], G[1], G[2], G[3]
    k1, k2, k3, k4, k5, k6, k7, k8 = G[4], G[5], G[6], G[7], G[8], G[9], G[10], G[11]
    ff = 1.0 if feedforward else 0.0
    ct, st = math.cos(theta), math.sin(theta)

    # surge: dS_1 = du - du_d + k_u e_u = -k_1 tanh S_1 - k_2 S_1
    e_u = u - sp[0]
    S1 = e_u + k_u * int_eu
    du = -k1 * math.tanh(S1) - k2 * S1 - k_u * e_u + ff * sp[1]
    out[0] = P[M_U] * (du - f[0]) - d_hat[0]
    out[1] = 0.0

    # yaw: psi_dot = r / cos(theta); dS_2 = k_psi de + dde = -k_3 tanh S_2 - k_4 S_2
    e_psi = wrap_angle(psi - sp[2])
    de_psi = r / ct - ff * sp[3]
    S2 = k_psi * e_psi + de_psi
    dde_psi = -k3 * math.tanh(S2) - k4 * S2 - k_psi * de_psi
    # psi_ddot = dr / cos(theta) + r q sin(theta) / cos(theta)^2
    dr = ct * (dde_psi + ff * sp[4] - r * q * st / (ct * ct))
    out[4] = P[M_R] * (dr - f[4]) - d_hat[3]

    # pitch: theta_dot = q
    e_th = wrap_angle(theta - sp[8])
    de_th = q - ff * sp[9]
    S4 = k_th * e_th + de_th
    dq = -k7 * math.tanh(S4) - k8 * S4 - k_th * de_th + ff * sp[10]
    out[3] = P[M_Q] * (dq - f[3]) - d_hat[2]

    # depth: z_dot = -u sin(theta) + w cos(theta) (eq. 3)
    e_z = z - sp[5]
    de_z = -u * st + w * ct - ff * sp[6]
    S3 = k_z * e_z + de_z
    dde_z = -k5 * math.tanh(S3) - k6 * S3 - k_z * de_z + ff * sp[7]
    # z_ddot = -du sin(theta) - u q cos(theta) + dw cos(theta) - w q sin(theta)
    dw = (dde_z + du * st + u * q * ct + w * q * st) / ct
    out[2] = P[M_W] * (dw - f[2]) - d_hat[1]
