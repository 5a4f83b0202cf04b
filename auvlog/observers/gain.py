"""Gain (thrust-loss) observer, eq. (43), one per thruster; output y = n (rev/s).

    2 pi J_m dn_hat/dt = Q_m - K_1 n_hat|n_hat| - K_2 D_hat - 2 pi K_n n_hat + p (y - n_hat)
    dD_hat/dt          = -D_hat / tau + m (y - n_hat)

State ``xg`` = [n_hat_1..n_hat_4, loss_hat_1..loss_hat_4] (rev/s, N). A loss lowers the
shaft speed through K_2, so y - n_hat < 0 when the loss is underestimated: m must be
negative to correct it (Table 2's m = +0.5 feeds the error back with the wrong sign;
docs/model.md derives the designed gains in the vehicle file).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from auvlog.model.params import J_M, TAU
from auvlog.model.thruster import TWO_PI, motor_torque, shaft_accel
from auvlog.observers.td import substeps
from auvlog.rk4 import combine, stage_point
from auvlog.vehicle import GainObserverGains


def gain_gains(g: GainObserverGains, which: str = "designed") -> np.ndarray:
    """(2, 4) array [p; m] of the designed (vehicle file) or the paper's (Table 2) gains."""
    if which == "paper":
        return np.array([g.p_paper, g.m_paper], dtype=float)
    if which == "designed":
        return np.array([g.p, g.m], dtype=float)
    raise ValueError(f"gain set must be 'designed' or 'paper', got {which!r}")


@njit(cache=True, error_model="numpy", inline="always")
def gain_rhs(xg, Q_m, T_pd, esc_on_state, n0, n1, frac, P, TH, K, out):
    """Right-hand side of eq. (43) for the four thrusters; ``K`` = [p; m] (2, 4).

    The motor torque is ``Q_m`` (N m), held over the interval, or with ``esc_on_state`` the
    motor law's torque for the held command ``T_pd`` at the observer's own speed n_hat (a
    continuous speed loop). The measured speed y is interpolated linearly from ``n0`` to
    ``n1`` (``frac`` in [0, 1] of the interval).
    """
    for i in range(4):
        e = n0[i] + frac * (n1[i] - n0[i]) - xg[i]
        Q = motor_torque(T_pd[i], xg[i], P, TH, i) if esc_on_state else Q_m[i]
        out[i] = shaft_accel(Q, xg[i], xg[4 + i], TH, i) + K[0, i] * e / (TWO_PI * TH[J_M, i])
        out[4 + i] = -xg[4 + i] / TH[TAU, i] + K[1, i] * e


@njit(cache=True, error_model="numpy", inline="always")
def gain_observer_advance(xg, Q, T_pd, n0, n1, n_sub, h, P, TH, K, k1, k2, k3, k4, tmp,
                          esc_on_state):
    """Advance ``xg`` in place by ``n_sub`` RK4 steps of ``h`` (s) over one sample interval.

    ``Q`` (4,) the held motor torques (N m, unused with ``esc_on_state``); the measured speed
    goes linearly from ``n0`` to ``n1``. ``k1``..``k4``, ``tmp`` are (8,) scratch arrays.
    """
    for s in range(n_sub):
        for j in range(8):
            tmp[j] = xg[j]
        # the measured speed at the stages' times: fraction s, s + 1/2, s + 1/2, s + 1
        gain_rhs(tmp, Q, T_pd, esc_on_state, n0, n1, (s + 0.0) / n_sub, P, TH, K, k1)
        stage_point(xg, k1, 0.5 * h, tmp, 8)
        gain_rhs(tmp, Q, T_pd, esc_on_state, n0, n1, (s + 0.5) / n_sub, P, TH, K, k2)
        stage_point(xg, k2, 0.5 * h, tmp, 8)
        gain_rhs(tmp, Q, T_pd, esc_on_state, n0, n1, (s + 0.5) / n_sub, P, TH, K, k3)
        stage_point(xg, k3, h, tmp, 8)
        gain_rhs(tmp, Q, T_pd, esc_on_state, n0, n1, (s + 1.0) / n_sub, P, TH, K, k4)
        combine(xg, h, k1, k2, k3, k4, 8)


@njit(cache=True, error_model="numpy")
def gain_observer_step(xg, T_pd, n0, n1, dt, h_max, P, TH, K, work, esc_on_state=False):
    """Advance ``xg`` in place over a sample interval ``dt`` (s) by RK4 sub-steps.

    The motor applies the motor law's torque for the held command ``T_pd`` (N) at the speed
    measured at the start, ``n0``, held over the interval (a digital ESC at the sample rate:
    exact on board, where the observer runs at the control rate). With ``esc_on_state`` the
    torque follows the observer's own shaft speed instead (a continuous speed loop), which is
    the better model when the samples are much slower than the ESC (a 10 Hz log of a 100 Hz
    ESC). The measured speed goes linearly from ``n0`` to ``n1``. ``work`` is (6, 8) scratch.
    """
    n_sub, h = substeps(dt, h_max)
    Q = work[5, :4]
    for i in range(4):
        Q[i] = motor_torque(T_pd[i], n0[i], P, TH, i)
    gain_observer_advance(xg, Q, T_pd, n0, n1, n_sub, h, P, TH, K, work[0], work[1],
                          work[2], work[3], work[4], esc_on_state)
