"""Thruster models, compiled: thrust (38), shaft dynamics (41), motor laws, loss truth, DC motor.

Shaft speed n in rev/s (signed), thrust in N, torque in N m. ``TH`` is the (14, 4) array
of :mod:`auvlog.model.params`; ``i`` the thruster index 0..3.
"""

from __future__ import annotations

import math

from numba import njit

from auvlog.model.params import (
    C_N,
    D_PROP,
    J_M,
    K_1,
    K_2,
    K_E,
    K_N,
    K_Q,
    K_SPEED,
    K_T,
    LAM0,
    LAM1,
    MOTOR_LAW,
    R_A,
    TAU,
    TORQUE_LIMIT,
)

TWO_PI = 2.0 * math.pi


@njit(cache=True, error_model="numpy", inline="always")
def thrust(n, TH, i):
    """Eq. (38): F = C_n n|n| (N), written n|n| so reverse thrust has its sign."""
    return TH[C_N, i] * n * abs(n)


@njit(cache=True, error_model="numpy", inline="always")
def speed_reference(T_pd, TH, i):
    """Shaft speed (rev/s) that delivers ``T_pd`` (N) by eq. (38): sgn(T) sqrt(|T| / C_n)."""
    return math.copysign(math.sqrt(abs(T_pd) / TH[C_N, i]), T_pd)


@njit(cache=True, error_model="numpy", inline="always")
def motor_torque(T_pd, n, P, TH, i):
    """Motor command moment Q_m (N m) for commanded thrust ``T_pd`` (N) at shaft speed ``n``.

    Speed loop (default): Q_m = K_1 n_r|n_r| + 2 pi K_n n_r + k_speed (n_r - n), clipped
    at the torque limit when one is set; or eq. (42): Q_m = D K_Q / K_T T_pd.
    """
    if P[MOTOR_LAW] == 1.0:
        # eq. (42)
        return TH[D_PROP, i] * TH[K_Q, i] / TH[K_T, i] * T_pd
    n_r = speed_reference(T_pd, TH, i)
    Q = TH[K_1, i] * n_r * abs(n_r) + TWO_PI * TH[K_N, i] * n_r + TH[K_SPEED, i] * (n_r - n)
    lim = TH[TORQUE_LIMIT, i]
    if lim > 0.0:
        Q = min(max(Q, -lim), lim)
    return Q


@njit(cache=True, error_model="numpy", inline="always")
def shaft_accel(Q_m, n, loss, TH, i):
    """Eq. (41): dn/dt = (Q_m - K_1 n|n| - K_2 Delta_T - 2 pi K_n n) / (2 pi J_m), rev/s^2."""
    return (Q_m - TH[K_1, i] * n * abs(n) - TH[K_2, i] * loss - TWO_PI * TH[K_N, i] * n) / (
        TWO_PI * TH[J_M, i]
    )


@njit(cache=True, error_model="numpy", inline="always")
def loss_truth_rate(loss, n, u, P, TH, i):
    """Simulator truth: dDelta/dt = (lam(u) C_n n|n| - Delta) / tau, lam = lam0 + lam1 |u|."""
    lam = P[LAM0] + P[LAM1] * abs(u)
    return (lam * thrust(n, TH, i) - loss) / TH[TAU, i]


@njit(cache=True, error_model="numpy", inline="always")
def motor_current(Q_m, TH, i):
    """DC motor: I = Q_m / K_t (A), with K_t = K_e in SI."""
    return Q_m / TH[K_E, i]


@njit(cache=True, error_model="numpy", inline="always")
def motor_voltage(Q_m, n, TH, i):
    """DC motor: V = R_a I + K_e 2 pi n (V)."""
    return TH[R_A, i] * motor_current(Q_m, TH, i) + TH[K_E, i] * TWO_PI * n
