"""Thrust allocation: nominal H (eq. 6), misaligned H_Delta (eqs. 7-8), pseudo-inverse.

``T = H @ F`` maps thruster forces F = [F_1..F_4] (N) to the generalized force
T = [X, Y, Z, M, N] (N, N, N, N m, N m). Allocation is ``F_cmd = pinv(H) @ T_cmd``
(the paper's eqs. 5, 10 and 37 are read this way: docs/model.md).
"""

from __future__ import annotations

import numpy as np

from auvlog.vehicle import Geometry, Misalignment


def allocation_matrix(geometry: Geometry) -> np.ndarray:
    """Nominal 5x4 allocation matrix H (eq. 6) from the thruster lever arms."""
    g = geometry
    return np.array(
        [
            [1.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 1.0],
            [0.0, 0.0, -g.front_x_m, g.back_x_m],
            [g.main_y_m, -g.main_y_m, 0.0, 0.0],
        ]
    )


def misaligned_allocation_matrix(geometry: Geometry, misalignment: Misalignment) -> np.ndarray:
    """Misaligned allocation matrix H_Delta (eq. 7) with E_1..E_8 of eq. (8).

    gamma_1..gamma_8 in rad, l_1..l_12 in m, paper numbering. With every gamma and l zero
    this equals :func:`allocation_matrix`.
    """
    c, s = np.cos, np.sin
    g1, g2, g3, g4, g5, g6, g7, g8 = misalignment.gamma_rad
    l = (0.0, *misalignment.l_m)  # 1-based: l[1]..l[12]
    xm, ym, xf, xb = geometry.main_x_m, geometry.main_y_m, geometry.front_x_m, geometry.back_x_m
    # eq. (8)
    E1 = (xm - l[1]) * s(g3)
    E2 = (xm - l[4]) * s(g4)
    E3 = -(xf + l[7]) * c(g5)
    E4 = (xb - l[10]) * c(g6)
    E5 = (ym - l[2]) * c(g3) * c(g1) - (xm - l[1]) * c(g3) * s(g1)
    E6 = -(ym + l[5]) * c(g4) * c(g2) - (xm - l[4]) * c(g4) * s(g2)
    E7 = -l[8] * s(g5) * c(g7) + (xf + l[7]) * s(g5) * s(g7)
    E8 = -l[11] * s(g6) * c(g8) - (xb - l[10]) * s(g6) * s(g8)
    # eq. (7)
    return np.array(
        [
            [c(g3) * c(g1), c(g4) * c(g2), s(g5) * c(g7), s(g6) * c(g8)],
            [c(g3) * s(g1), c(g4) * s(g2), s(g5) * s(g7), s(g6) * s(g8)],
            [s(g3), s(g4), c(g5), c(g6)],
            [E1, E2, E3, E4],
            [E5, E6, E7, E8],
        ]
    )


def allocation_pinv(H: np.ndarray) -> np.ndarray:
    """Pseudo-inverse of H (4x5): ``F_cmd = pinv(H) @ [X, 0, Z, M, N]``."""
    return np.linalg.pinv(H)
