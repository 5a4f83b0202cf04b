"""Pack a Vehicle into the flat arrays the compiled kernels read.

``P`` holds the rigid-body and hydrodynamic terms of eq. (4) (index constants below),
``TH`` is a (14, 4) array of per-thruster constants (row constants below). Kernels index
them with these module constants, which numba freezes at compile time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auvlog.model.allocation import (
    allocation_matrix,
    allocation_pinv,
    misaligned_allocation_matrix,
)
from auvlog.vehicle import Vehicle

# P: effective masses (eq. 11) and eq. (4) coefficients
M_U, M_V, M_W, M_Q, M_R = 0, 1, 2, 3, 4
MASS, X_UU, X_VV, X_WW, X_QQ, X_RR = 5, 6, 7, 8, 9, 10
Y_UR, Y_V, Y_VV = 11, 12, 13
Z_UQ, Z_UW, Z_WW = 14, 15, 16
M_QQ, M_UQ, M_UW = 17, 18, 19
N_UV, N_VV, N_UR = 20, 21, 22
Z_G, Z_B, WEIGHT, BUOYANCY = 23, 24, 25, 26
LAM0, LAM1 = 27, 28
MOTOR_LAW = 29  # 0 speed loop, 1 eq. (42)
N_P = 30

# TH rows (per thruster)
C_N, K_1, K_2, J_M, K_N, D_PROP, K_Q, K_T, TAU, K_SPEED, TORQUE_LIMIT, MAX_THRUST, R_A, K_E = range(
    14
)
N_TH = 14


@dataclass(frozen=True)
class ModelArrays:
    """Arrays for the compiled kernels; ``HD`` is the true (plant) allocation matrix."""

    P: np.ndarray
    TH: np.ndarray
    H: np.ndarray
    HD: np.ndarray
    pinvH: np.ndarray


def pack(vehicle: Vehicle, *, misalignment: bool = True, loss: bool = True) -> ModelArrays:
    """Pack ``vehicle``; ``misalignment=False`` gives HD == H, ``loss=False`` zero loss truth."""
    rb, hy = vehicle.rigid_body, vehicle.hydrodynamics
    m = rb.mass_kg
    W = m * rb.gravity_m_s2
    P = np.zeros(N_P)
    P[M_U] = m - hy.X_udot
    P[M_V] = m - hy.Y_vdot
    P[M_W] = m - hy.Z_wdot
    P[M_Q] = rb.I_y_kgm2 - hy.M_qdot
    P[M_R] = rb.I_z_kgm2 - hy.N_rdot
    P[MASS] = m
    P[X_UU], P[X_VV], P[X_WW], P[X_QQ], P[X_RR] = hy.X_uu, hy.X_vv, hy.X_ww, hy.X_qq, hy.X_rr
    P[Y_UR], P[Y_V], P[Y_VV] = hy.Y_ur, hy.Y_v, hy.Y_vv
    P[Z_UQ], P[Z_UW], P[Z_WW] = hy.Z_uq, hy.Z_uw, hy.Z_ww
    P[M_QQ], P[M_UQ], P[M_UW] = hy.M_qq, hy.M_uq, hy.M_uw
    P[N_UV], P[N_VV], P[N_UR] = hy.N_uv, hy.N_vv, hy.N_ur
    P[Z_G], P[Z_B], P[WEIGHT], P[BUOYANCY] = rb.z_g_m, rb.z_b_m, W, W
    if loss:
        P[LAM0], P[LAM1] = vehicle.loss_truth.lam0, vehicle.loss_truth.lam1
    P[MOTOR_LAW] = 0.0 if vehicle.thrusters.motor_law == "speed-loop" else 1.0

    t, mo = vehicle.thrusters, vehicle.motor
    TH = np.array(
        [t.C_n, t.K_1, t.K_2, t.J_m, t.K_n, t.D, t.K_Q, t.K_T, t.tau, t.k_speed,
         t.torque_limit_Nm, t.max_thrust_N, mo.R_a_ohm, mo.K_e_Vs_rad],
        dtype=float,
    )
    H = allocation_matrix(vehicle.geometry)
    HD = misaligned_allocation_matrix(vehicle.geometry, vehicle.misalignment) if misalignment else H
    return ModelArrays(P=P, TH=TH, H=H, HD=np.ascontiguousarray(HD), pinvH=allocation_pinv(H))
