"""The compiled closed loop: plant RK4 at dt, control and observers at the control rate.

Plant state s (18) = [u, v, w, q, r, x, y, z, theta, psi, n_1..n_4, loss_1..loss_4].
At each control tick the controller sets the commanded thrusts T_pd and the motor law
(speed loop or eq. 42) turns them into motor torques Q_m at the shaft speed the ESC
measures (its own sensor, or the logged one), as a digital ESC does; Q_m is held until the
next tick. One row of ``COLUMNS`` is logged per tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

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
from auvlog.observers.gain import gain_observer_advance
from auvlog.observers.td import substeps, td_observer_advance
from auvlog.rk4 import combine, stage_point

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


@njit(cache=True, error_model="numpy", inline="always")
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


@njit(cache=True, error_model="numpy", inline="always")
def rk4_advance(s, Q_m, dt, P, TH, HD, f, k1, k2, k3, k4, tmp):
    """One classical RK4 step of the plant with motor torques ``Q_m`` held.

    ``f`` (5,) and ``k1``..``k4``, ``tmp`` (N_STATE,) are scratch arrays.
    """
    for j in range(N_STATE):
        tmp[j] = s[j]
    plant_rhs(tmp, Q_m, P, TH, HD, f, k1)
    stage_point(s, k1, 0.5 * dt, tmp, N_STATE)
    plant_rhs(tmp, Q_m, P, TH, HD, f, k2)
    stage_point(s, k2, 0.5 * dt, tmp, N_STATE)
    plant_rhs(tmp, Q_m, P, TH, HD, f, k3)
    stage_point(s, k3, dt, tmp, N_STATE)
    plant_rhs(tmp, Q_m, P, TH, HD, f, k4)
    combine(s, dt, k1, k2, k3, k4, N_STATE)


@njit(cache=True, error_model="numpy")
def rk4_step(s, Q_m, dt, P, TH, HD, work):
    """One classical RK4 step of the plant with motor torques ``Q_m`` held; ``work`` is (6, 18)."""
    rk4_advance(s, Q_m, dt, P, TH, HD, work[5, :5], work[0], work[1], work[2], work[3], work[4])


@njit(cache=True, error_model="numpy", inline="always")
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


@njit(cache=True, error_model="numpy", inline="always")
def _log_row(row, t, y, s, n_meas, T_pd, Q_m, T_cmd, xg, d_hat, sp_k, TH_plant, HD):
    """Write one row of ``COLUMNS``."""
    row[0] = t
    for j in range(10):
        row[1 + j] = y[j]
    row[10] = wrap_angle(y[9])
    c = 11
    for i in range(4):
        row[c + i] = n_meas[i]
        row[c + 4 + i] = T_pd[i]
        row[c + 8 + i] = motor_voltage(Q_m[i], s[10 + i], TH_plant, i)
        row[c + 12 + i] = motor_current(Q_m[i], TH_plant, i)
        row[c + 16 + i] = Q_m[i]
    c += 20
    row[c], row[c + 1], row[c + 2], row[c + 3] = T_cmd[0], T_cmd[2], T_cmd[3], T_cmd[4]
    c += 4
    c_act = c
    c += 5
    for i in range(4):
        # delivered thrust F_i = C_n n|n| - Delta_T (eqs. 9, 38), once per thruster
        row[c + i] = thrust(s[10 + i], TH_plant, i) - s[14 + i]
        row[c + 4 + i] = s[14 + i]
        row[c + 8 + i] = xg[4 + i]
        row[c + 12 + i] = xg[i]
    for j in range(5):
        # eq. (9): tau_act = H_Delta F
        acc = 0.0
        for i in range(4):
            acc += HD[j, i] * row[c + i]
        row[c_act + j] = acc
    c += 16
    # true disturbance: applied minus commanded generalized force, DOFs X, Z, M, N
    row[c] = row[c_act] - T_cmd[0]
    row[c + 1] = row[c_act + 2] - T_cmd[2]
    row[c + 2] = row[c_act + 3] - T_cmd[3]
    row[c + 3] = row[c_act + 4] - T_cmd[4]
    for j in range(4):
        row[c + 4 + j] = d_hat[j]
    c += 8
    row[c] = sp_k[0]
    row[c + 1] = wrap_angle(sp_k[2])
    row[c + 2] = sp_k[5]
    row[c + 3] = sp_k[8]


@njit(cache=True, error_model="numpy")
def run_closed_loop(s, xo, xg, sp, z, z_esc, noise_std, dt, sub, controller, feedforward,
                    saturate,
                    P_plant, TH_plant, P, TH, HD, pinvH, G_smc, G_ssc, G_td, K_gain,
                    max_loss_fraction, h_max, observers, log_every, out, itae):
    """Run up to ``sp.shape[0]`` control ticks; state arrays are advanced in place.

    controller: 0 smc, 1 ssc, 2 smc-dob. ``P_plant``, ``TH_plant`` and ``HD`` are the true
    vehicle (loss truth, thruster constants, misalignment); the controller, the ESC's motor
    law and the observers read the nominal ``P`` and ``TH`` of the vehicle file. With the
    dual observer each thrust command F gets its loss estimate added, limited to
    [0, max_loss_fraction |F|] in the direction of F (a guard the paper does not have: an
    estimate that grows with the command it corrects can otherwise run away).
    ``observers``: run the TD and gain observers (always with smc-dob; under smc and ssc
    they only ride along for the log). Measurement noise: ``z`` (ticks, 14) standard normals
    times ``noise_std[:14]`` is added to the measured [u, v, w, q, r, x, y, z, theta, psi,
    n_1..n_4] (what is logged); the ESC reads the logged speed, or, when ``z_esc`` (ticks, 4)
    has rows, its own sensor with noise ``z_esc`` times ``noise_std[14]`` (rev/s). The
    normals are read as the generator wrote them, so no pass over the noise is made before
    the run.

    Tick k is logged into ``out[k // log_every]`` when ``log_every`` divides k (``out`` may
    have no rows). ``itae`` (4,) or (0,): accumulates eq. (54) of the logged-frame errors of
    u, psi, theta, z (trapezoid at the control rate, time from 0), as ``metrics.itae``.
    Returns the number of ticks run: fewer than ``sp.shape[0]`` when the plant state left
    :data:`BOUNDS` (``out_of_bounds``); rows from there on are not written.
    """
    n_ticks = sp.shape[0]
    dtc = dt * sub
    y = np.empty(10)
    n_meas = np.empty(4)
    n_esc = np.empty(4)
    n_prev = np.zeros(4)
    n_esc_prev = np.zeros(4)
    T_cmd = np.zeros(5)
    T_prev = np.zeros(5)
    T_pd = np.zeros(4)
    T_pd_prev = np.zeros(4)
    Q_m = np.zeros(4)
    Q_obs = np.zeros(4)
    d_hat = np.zeros(4)
    zero4 = np.zeros(4)
    integ = np.zeros(2)
    f = np.empty(5)
    fp = np.empty(5)
    k1, k2, k3, k4, tmp = (np.empty(N_STATE), np.empty(N_STATE), np.empty(N_STATE),
                           np.empty(N_STATE), np.empty(N_STATE))
    dob = controller == 2
    own_esc = z_esc.shape[0] > 0
    n_sub, h = substeps(dtc, h_max)
    do_itae = itae.shape[0] == 4
    e_prev = np.zeros(4)
    for k in range(n_ticks):
        if out_of_bounds(s):
            return k
        # measure
        for j in range(10):
            y[j] = s[j] + z[k, j] * noise_std[j]
        for i in range(4):
            e = z[k, 10 + i] * noise_std[10 + i]
            n_meas[i] = s[10 + i] + e
            n_esc[i] = s[10 + i] + (z_esc[k, i] * noise_std[14] if own_esc else e)
        # nominal terms f_i (eq. 12) at the measurement: shared by the TD observer and SMC
        free_accel(y[0], y[1], y[2], y[3], y[4], y[8], P, f)
        # observers over the last interval: inputs held, measurement at its end
        if observers and k > 0:
            td_observer_advance(xo, y, T_prev, f, n_sub, h, P, G_td, k1, k2, k3, k4, tmp)
            for i in range(4):
                # the ESC's torque of the last tick, unless it read its own speed sensor
                Q_obs[i] = Q_m[i] if n_esc_prev[i] == n_prev[i] else motor_torque(
                    T_pd_prev[i], n_prev[i], P, TH, i)
            gain_observer_advance(xg, Q_obs, T_pd_prev, n_prev, n_meas, n_sub, h, P, TH, K_gain,
                                  k1, k2, k3, k4, tmp, False)
        d_hat[0], d_hat[1], d_hat[2], d_hat[3] = xo[1], xo[3], xo[6], xo[9]
        sp_k = sp[k]
        # control
        if controller == 1:
            ssc_control(y, sp_k, integ, G_ssc, feedforward, T_cmd)
        else:
            smc_control(y, sp_k, integ[0], d_hat if dob else zero4, P, G_smc, feedforward, f,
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
        t = k * dtc
        if k % log_every == 0 and out.shape[0] > 0:
            _log_row(out[k // log_every], t, y, s, n_meas, T_pd, Q_m, T_cmd, xg, d_hat, sp_k,
                     TH_plant, HD)
        if do_itae:
            # eq. (54) on the logged errors: psi and psi_d are logged wrapped
            e_prev[0] = _itae_add(itae, 0, t, y[0] - sp_k[0], e_prev[0], dtc, k)
            e_prev[1] = _itae_add(itae, 1, t, wrap_angle(wrap_angle(y[9]) - wrap_angle(sp_k[2])),
                                  e_prev[1], dtc, k)
            e_prev[2] = _itae_add(itae, 2, t, wrap_angle(y[8] - sp_k[8]), e_prev[2], dtc, k)
            e_prev[3] = _itae_add(itae, 3, t, y[7] - sp_k[5], e_prev[3], dtc, k)
        # controller integrators (Euler at the control rate)
        if controller == 1:
            integ[0] = clamp_integral(integ[0] + (y[0] - sp_k[0]) * dtc, G_ssc[12])
            integ[1] = clamp_integral(integ[1] + (y[7] - sp_k[5]) * dtc, G_ssc[13])
        else:
            integ[0] += (y[0] - sp_k[0]) * dtc
        for j in range(5):
            T_prev[j] = T_cmd[j]
        for i in range(4):
            n_prev[i] = n_meas[i]
            n_esc_prev[i] = n_esc[i]
            T_pd_prev[i] = T_pd[i]
        # plant over the control interval with T_pd held
        for _ in range(sub):
            rk4_advance(s, Q_m, dt, P_plant, TH_plant, HD, fp, k1, k2, k3, k4, tmp)
    return n_ticks


@njit(cache=True, error_model="numpy", inline="always")
def _itae_add(itae, j, t, e, prev, dtc, k):
    """Trapezoid step of eq. (54) for channel ``j``; returns t |e| for the next step."""
    cur = t * abs(e)
    if k > 0:
        itae[j] += 0.5 * (prev + cur) * dtc
    return cur


@njit(cache=True, parallel=True, error_model="numpy")
def run_itae_batch(s0, xo0, sp, z, noise_std, dt, sub, controller, feedforward, saturate, P_plants,
                   TH_plants, HDs, P, TH, pinvH, G_smc, G_ssc, G_td, K_gain, max_loss_fraction,
                   h_max, itae, ticks):
    """One closed loop per true vehicle d (``P_plants[d]``, ``TH_plants[d]``, ``HDs[d]``),
    from plant state ``s0`` and TD observer state ``xo0``, in parallel over draws (prange);
    no frame is logged.

    ``z`` (draws, ticks, 14) standard normals, or (1, ticks, 14) shared by every draw, times
    ``noise_std`` (15,) is the measurement noise; the ESC reads the logged speed. ``itae[d]`` (4,)
    receives eq. (54) of u, psi, theta, z as :func:`run_closed_loop` accumulates it and
    ``ticks[d]`` the ticks run (fewer than ``sp.shape[0]``: control lost). The observers run
    only under smc-dob, the one controller that reads them.
    """
    no_rows = np.empty((0, N_COLUMNS))
    no_esc = np.empty((0, 4))
    log_every = np.int64(1)  # not the literal 1: that would compile run_closed_loop twice
    for d in prange(P_plants.shape[0]):
        s = s0.copy()
        xo = xo0.copy()
        xg = np.zeros(8)
        acc = np.zeros(4)
        nz = z[d] if z.shape[0] > 1 else z[0]
        ticks[d] = run_closed_loop(s, xo, xg, sp, nz, no_esc, noise_std, dt, sub, controller,
                                   feedforward, saturate, P_plants[d], TH_plants[d], P, TH,
                                   HDs[d], pinvH, G_smc, G_ssc, G_td, K_gain, max_loss_fraction,
                                   h_max, controller == 2, log_every, no_rows, acc)
        for j in range(4):
            itae[d, j] = acc[j]
