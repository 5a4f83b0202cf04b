"""The compiled closed loop: plant RK4 at dt, control and observers at the control rate.

Plant state s (18) = [u, v, w, q, r, x, y, z, theta, psi, n_1..n_4, loss_1..loss_4].
At each control tick the controller sets the commanded thrusts T_pd and the motor law
(speed loop or eq. 42) turns them into motor torques Q_m at the shaft speed the ESC
measures (its own sensor, or the logged one), as a digital ESC does; Q_m is held until the
next tick. One row of ``COLUMNS`` is logged per tick.

A run that loses control stops: before each tick the plant state is checked against
:data:`BOUNDS` (any non-finite state, a body speed, a rate or the pitch beyond its bound),
and the kernel returns how many ticks it ran.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from auvlog.angles import wrap_angle
from auvlog.controllers.smc import smc_control
from auvlog.controllers.ssc import clamp_integral, ssc_control
from auvlog.model.dynamics import free_accel, kinematics
from auvlog.model.params import M_Q, M_R, M_U, M_V, M_W, MAX_THRUST
from auvlog.model.thruster import (
    loss_truth_rate,
    motor_current,
    motor_torque,
    motor_voltage,
    shaft_accel,
    thrust,
)
from auvlog.observers.gain import gain_observer_step
from auvlog.observers.td import td_observer_step

N_STATE = 18
MEASURED = ("u", "v", "w", "q", "r", "x", "y", "z", "theta", "psi")
_T4 = tuple(range(1, 5))
COLUMNS = (
    "t", *MEASURED,
    *(f"n_{i}" for i in _T4), *(f"T_pd_{i}" for i in _T4),
    *(f"V_{i}" for i in _T4), *(f"I_{i}" for i in _T4), *(f"Q_m_{i}" for i in _T4),
    "X", "Z", "M", "N",
    "X_act", "Y_act", "Z_act", "M_act", "N_act",
    *(f"F_{i}" for i in _T4), *(f"loss_true_{i}" for i in _T4), *(f"loss_hat_{i}" for i in _T4),
    *(f"n_hat_{i}" for i in _T4),
    "d_true_1", "d_true_3", "d_true_4", "d_true_5",
    "d_hat_1", "d_hat_3", "d_hat_4", "d_hat_5",
    "u_d", "psi_d", "z_d", "theta_d",
)
N_COLUMNS = len(COLUMNS)

MAX_SPEED_M_S = 20.0
"""|u|, |v|, |w| beyond this (m/s; ten times the AUV-R's top speed) is lost control."""
MAX_RATE_RAD_S = 2.0 * math.pi
"""|q|, |r| beyond one turn per second (rad/s) is lost control."""
MAX_PITCH_RAD = math.radians(80.0)
"""|theta| beyond 80 deg is lost control: eq. (3)'s psi_dot = r / cos(theta) is singular at
90 deg, so the 5-DOF Euler-angle model cannot follow a vehicle past vertical."""
BOUNDS = {"u": MAX_SPEED_M_S, "v": MAX_SPEED_M_S, "w": MAX_SPEED_M_S, "q": MAX_RATE_RAD_S,
          "r": MAX_RATE_RAD_S, "theta": MAX_PITCH_RAD}
"""State -> the bound (SI) beyond which a run has lost control."""


@njit(cache=True)
def out_of_bounds(s):
    """True if any plant state is non-finite or a speed, rate or the pitch is beyond BOUNDS."""
    for j in range(N_STATE):
        if not math.isfinite(s[j]):
            return True
    for j in range(3):
        if abs(s[j]) > MAX_SPEED_M_S:
            return True
    return abs(s[3]) > MAX_RATE_RAD_S or abs(s[4]) > MAX_RATE_RAD_S or abs(s[8]) > MAX_PITCH_RAD


def bounds_violation(s: np.ndarray) -> str:
    """Which bound the plant state ``s`` breaks, in words ('' if none)."""
    if not np.isfinite(s).all():
        return "non-finite state"
    for name, lim in BOUNDS.items():
        x = abs(float(s[MEASURED.index(name)]))
        if x > lim:
            if name == "theta":
                return f"|theta| = {math.degrees(x):.1f} deg > {math.degrees(lim):.0f} deg"
            unit = "rad/s" if name in ("q", "r") else "m/s"
            return f"|{name}| = {x:.3g} {unit} > {lim:.3g} {unit}"
    return ""


@njit(cache=True)
def plant_rhs(s, Q_m, P, TH, HD, f, ds):
    """ds/dt of the plant: eqs. (3), (4), (38), (41) and the loss truth model."""
    u, v, w, q, r = s[0], s[1], s[2], s[3], s[4]
    theta, psi = s[8], s[9]
    free_accel(u, v, w, q, r, theta, P, f)
    # eq. (9)-(10): tau = H_Delta @ (C_n n|n| - Delta_T)
    tx = 0.0
    ty = 0.0
    tz = 0.0
    tm = 0.0
    tn = 0.0
    for i in range(4):
        n = s[10 + i]
        loss = s[14 + i]
        F = thrust(n, TH, i) - loss
        tx += HD[0, i] * F
        ty += HD[1, i] * F
        tz += HD[2, i] * F
        tm += HD[3, i] * F
        tn += HD[4, i] * F
        ds[10 + i] = shaft_accel(Q_m[i], n, loss, TH, i)
        ds[14 + i] = loss_truth_rate(loss, n, u, P, TH, i)
    ds[0] = f[0] + tx / P[M_U]
    ds[1] = f[1] + ty / P[M_V]
    ds[2] = f[2] + tz / P[M_W]
    ds[3] = f[3] + tm / P[M_Q]
    ds[4] = f[4] + tn / P[M_R]
    kinematics(u, v, w, q, r, theta, psi, f)
    for j in range(5):
        ds[5 + j] = f[j]


@njit(cache=True)
def rk4_step(s, Q_m, dt, P, TH, HD, work):
    """One classical RK4 step of the plant with motor torques ``Q_m`` held; ``work`` is (6, 18)."""
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    f = work[5, :5]
    plant_rhs(s, Q_m, P, TH, HD, f, k1)
    for j in range(N_STATE):
        tmp[j] = s[j] + 0.5 * dt * k1[j]
    plant_rhs(tmp, Q_m, P, TH, HD, f, k2)
    for j in range(N_STATE):
        tmp[j] = s[j] + 0.5 * dt * k2[j]
    plant_rhs(tmp, Q_m, P, TH, HD, f, k3)
    for j in range(N_STATE):
        tmp[j] = s[j] + dt * k3[j]
    plant_rhs(tmp, Q_m, P, TH, HD, f, k4)
    for j in range(N_STATE):
        s[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def run_closed_loop(s, xo, xg, sp, noise, dt, sub, controller, feedforward, saturate,
                    P_plant, TH_plant, P, TH, HD, pinvH, G_smc, G_ssc, G_td, K_gain,
                    max_loss_fraction, h_max, out):
    """Run up to ``sp.shape[0]`` control ticks; state arrays are advanced in place.

    controller: 0 smc, 1 ssc, 2 smc-dob. ``P_plant``, ``TH_plant`` and ``HD`` are the true
    vehicle (loss truth, thruster constants, misalignment); the controller, the ESC's motor
    law and the observers read the nominal ``P`` and ``TH`` of the vehicle file. With the
    dual observer each thrust command F gets its loss estimate added, limited to
    [0, max_loss_fraction |F|] in the direction of F (a guard the paper does not have: an
    estimate that grows with the command it corrects can otherwise run away).
    ``noise`` (ticks, 18) is added to the measured [u, v, w, q, r, x, y, z, theta, psi,
    n_1..n_4] (columns 0..13, what is logged) and to the speed the ESC reads from its own
    sensor (columns 14..17; a copy of 10..13 when the ESC reads the logged speed).
    ``out`` (ticks, N_COLUMNS).

    Returns the number of ticks run: fewer than ``sp.shape[0]`` when the plant state left
    :data:`BOUNDS` (``out_of_bounds``); rows from there on are not written.
    """
    n_ticks = sp.shape[0]
    dtc = dt * sub
    y = np.empty(10)
    n_meas = np.empty(4)
    n_esc = np.empty(4)
    n_prev = np.zeros(4)
    T_cmd = np.zeros(5)
    T_prev = np.zeros(5)
    T_pd = np.zeros(4)
    Q_m = np.zeros(4)
    d_hat = np.zeros(4)
    zero4 = np.zeros(4)
    integ = np.zeros(2)
    f = np.empty(5)
    work = np.empty((6, N_STATE))
    work_td = np.empty((6, 10))
    work_g = np.empty((6, 8))
    dob = controller == 2
    for k in range(n_ticks):
        if out_of_bounds(s):
            return k
        # measure
        for j in range(10):
            y[j] = s[j] + noise[k, j]
        for i in range(4):
            n_meas[i] = s[10 + i] + noise[k, 10 + i]
            n_esc[i] = s[10 + i] + noise[k, 14 + i]
        # observers over the last interval: inputs held, measurement at its end
        if k > 0:
            td_observer_step(xo, y, T_prev, dtc, h_max, P, G_td, work_td)
            gain_observer_step(xg, T_pd, n_prev, n_meas, dtc, h_max, P, TH, K_gain, work_g)
        d_hat[0], d_hat[1], d_hat[2], d_hat[3] = xo[1], xo[3], xo[6], xo[9]
        # control
        if controller == 1:
            ssc_control(y, sp[k], integ, G_ssc, feedforward, T_cmd)
        else:
            smc_control(y, sp[k], integ[0], d_hat if dob else zero4, P, G_smc, feedforward, f,
                        T_cmd)
        # allocation F = pinv(H) T, plus loss compensation with the dual observer
        for i in range(4):
            F = 0.0
            for j in range(5):
                F += pinvH[i, j] * T_cmd[j]
            if dob and F != 0.0:
                # loss compensation, guarded: a loss only shrinks |F|, by at most the fraction
                sgn = 1.0 if F > 0.0 else -1.0
                F += sgn * min(max(sgn * xg[4 + i], 0.0), max_loss_fraction * abs(F))
            if saturate:
                lim = TH[MAX_THRUST, i]
                F = min(max(F, -lim), lim)
            T_pd[i] = F
            Q_m[i] = motor_torque(F, n_esc[i], P, TH, i)
        # log
        t = k * dtc
        out[k, 0] = t
        for j in range(10):
            out[k, 1 + j] = y[j]
        out[k, 10] = wrap_angle(y[9])
        c = 11
        for i in range(4):
            out[k, c + i] = n_meas[i]
            out[k, c + 4 + i] = T_pd[i]
            out[k, c + 8 + i] = motor_voltage(Q_m[i], s[10 + i], TH_plant, i)
            out[k, c + 12 + i] = motor_current(Q_m[i], TH_plant, i)
            out[k, c + 16 + i] = Q_m[i]
        c += 20
        out[k, c], out[k, c + 1], out[k, c + 2], out[k, c + 3] = T_cmd[0], T_cmd[2], T_cmd[3], T_cmd[4]
        c += 4
        c_act = c
        for j in range(5):
            acc = 0.0
            for i in range(4):
                acc += HD[j, i] * (thrust(s[10 + i], TH_plant, i) - s[14 + i])
            out[k, c + j] = acc
        c += 5
        for i in range(4):
            out[k, c + i] = thrust(s[10 + i], TH_plant, i) - s[14 + i]
            out[k, c + 4 + i] = s[14 + i]
            out[k, c + 8 + i] = xg[4 + i]
            out[k, c + 12 + i] = xg[i]
        c += 16
        # true disturbance: applied minus commanded generalized force, DOFs X, Z, M, N
        out[k, c] = out[k, c_act] - T_cmd[0]
        out[k, c + 1] = out[k, c_act + 2] - T_cmd[2]
        out[k, c + 2] = out[k, c_act + 3] - T_cmd[3]
        out[k, c + 3] = out[k, c_act + 4] - T_cmd[4]
        for j in range(4):
            out[k, c + 4 + j] = d_hat[j]
        c += 8
        out[k, c] = sp[k, 0]
        out[k, c + 1] = wrap_angle(sp[k, 2])
        out[k, c + 2] = sp[k, 5]
        out[k, c + 3] = sp[k, 8]
        # controller integrators (Euler at the control rate)
        if controller == 1:
            integ[0] = clamp_integral(integ[0] + (y[0] - sp[k, 0]) * dtc, G_ssc[12])
            integ[1] = clamp_integral(integ[1] + (y[7] - sp[k, 5]) * dtc, G_ssc[13])
        else:
            integ[0] += (y[0] - sp[k, 0]) * dtc
        for j in range(5):
            T_prev[j] = T_cmd[j]
        for i in range(4):
            n_prev[i] = n_meas[i]
        # plant over the control interval with T_pd held
        for _ in range(sub):
            rk4_step(s, Q_m, dt, P_plant, TH_plant, HD, work)
    return n_ticks
