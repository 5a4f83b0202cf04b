"""The smoother's state-space model: state layout (49), noise and prior, the continuous
model (4), (38), (39), (41) and its discretization, the allocation prior and the initial state.

State on the grid (m/s, rad/s, rev/s, N, N, -, N m, -, N / N m, -, -)::

    x = [u, w, q, r, n_1..n_4, Delta_1..Delta_4, l_1..l_4, c_1..c_4, b_Q1..b_Q4,
         dH (rows X, Z, M, N x thrusters 1..4), b_X, b_Z, b_M, b_N, k_1..k_4, 1]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from auvlog.model.allocation import misaligned_allocation_matrix
from auvlog.model.dynamics import free_accel
from auvlog.model.params import C_N, J_M, K_1, K_2, K_N, M_Q, M_R, M_U, M_W, TAU
from auvlog.vehicle import Misalignment, Vehicle

TWO_PI = 2.0 * math.pi
NX = 49
NA = 16
"""States with dynamics (u, w, q, r, n_i, Delta_i, l_i); the rest are constant or walks."""
I_N, I_D, I_L, I_C, I_Q, I_H, I_B, I_K, I_ONE = 4, 8, 12, 16, 20, 24, 40, 44, 48
H_ROWS = (0, 2, 3, 4)
"""Rows X, Z, M, N of H (eq. 6) that the surge, heave, pitch and yaw equations use."""
MEAS = ("u", "w", "q", "r", "n_1", "n_2", "n_3", "n_4")
T4 = (1, 2, 3, 4)
GROUP_CHANNELS = ((0, 3), (1, 2))
"""Vehicle channels that see the mains (u, r) and the verticals (w, q)."""
GROUP_OF = (0, 0, 1, 1)


@dataclass
class SmootherNoise:
    """Continuous process-noise densities and measurement variances.

    q_force [N^2/s] unmodelled force (X, Z) and [N^2 m^2/s] moment (M, N); q_torque
    [N^2 m^2 s] white shaft-torque noise and q_torque_bias [N^2 m^2/s] torque-bias walk per
    thruster; q_loss [N^2/s] the w of eq. (39) per thruster; q_scale [1/s] random walk of
    the thrust-proportional fraction c_i; q_bias [N^2/s] wrench-bias walk; r [unit^2]
    measurement variances of the bin means of u, w, q, r, n_1..n_4 (NaN: from the data).
    """

    q_force: tuple[float, float, float, float] = (0.05, 0.05, 0.01, 0.01)
    q_torque: tuple[float, ...] = (1e-4,) * 4
    q_torque_bias: tuple[float, ...] = (1e-6,) * 4
    q_loss: tuple[float, ...] = (0.01,) * 4
    q_bias: float = 1e-4
    q_scale: tuple[float, ...] = (0.0,) * 4
    r: tuple[float, ...] = (math.nan,) * 8


@dataclass(frozen=True)
class SmootherPrior:
    """Prior std of the constant unknowns (what the team does not know about the file).

    thrust_scale [-] of c_i (C_n error, column scale: the deficit proportional to the
    thrust); lag_scale [-] of k_i (a loss proportional to the thrust through (39)'s lag);
    torque_bias_Nm [N m] initial b_Q; gamma_rad [rad] and l_m [m] of each misalignment
    angle and offset of eqs. (7)-(8) around the file's values (0 and 0: the file's
    H_Delta is taken as exact).
    """

    thrust_scale: float = 0.2
    lag_scale: float = 0.2
    torque_bias_Nm: float = 0.1
    gamma_rad: float = 0.05
    l_m: float = 0.03


@njit(cache=True)
def _rhs(x, A0, KS, LIM, v, theta, P, TH, HA, f, out):
    """Continuous model (4), (38), (41), (39) on the state; ``out`` (NX,): the deficit
    c g + k l + Delta, g the thrust, l the thrust through (39)'s lag."""
    free_accel(x[0], v, x[1], x[2], x[3], theta, P, f)
    for a in range(NX):
        out[a] = 0.0
    for i in range(4):
        n = x[I_N + i]
        g = TH[C_N, i] * n * abs(n)
        # eqs. (38), (9): delivered thrust, file's C_n, deficit c g + k l + Delta
        F = g - x[I_C + i] * g - x[I_K + i] * x[I_L + i] - x[I_D + i]
        for a in range(4):
            out[a] += (HA[H_ROWS[a], i] + x[I_H + 4 * a + i]) * F
        # the thrust through the first-order lag of (39)
        out[I_L + i] = (g - x[I_L + i]) / TH[TAU, i]
        # the ESC's motor law on the state speed, saturated
        Q = A0[i] - KS[i] * n
        if LIM[i] > 0.0:
            Q = min(max(Q, -LIM[i]), LIM[i])
        # eq. (41) with the torque bias
        out[I_N + i] = (Q + x[I_Q + i] - TH[K_1, i] * n * abs(n) - TH[K_2, i] * x[I_D + i]
                        - TWO_PI * TH[K_N, i] * n) / (TWO_PI * TH[J_M, i])
        # eq. (39)
        out[I_D + i] = -x[I_D + i] / TH[TAU, i]
    # eq. (4) with the delivered wrench and the bias
    out[0] = f[0] + (out[0] + x[I_B]) / P[M_U]
    out[1] = f[2] + (out[1] + x[I_B + 1]) / P[M_W]
    out[2] = f[3] + (out[2] + x[I_B + 2]) / P[M_Q]
    out[3] = f[4] + (out[3] + x[I_B + 3]) / P[M_R]


@njit(cache=True)
def _jacobian(x, A0, KS, LIM, v, theta, P, TH, HA, f, f2, J):
    """df/dx of :func:`_rhs`, rows 0..NA-1 (the others are zero): (NA, NX)."""
    for a in range(NA):
        for b in range(NX):
            J[a, b] = 0.0
    # the nominal terms f of (4) by forward differences (one call site: compile time)
    acc = (0, 2, 3, 4)
    xs = np.empty(4)
    for c in range(-1, 4):
        for a in range(4):
            xs[a] = x[a]
        eps = 1e-6 * max(1.0, abs(x[c])) if c >= 0 else 0.0
        if c >= 0:
            xs[c] += eps
        free_accel(xs[0], v, xs[1], xs[2], xs[3], theta, P, f2 if c >= 0 else f)
        if c >= 0:
            for a in range(4):
                J[a, c] = (f2[acc[a]] - f[acc[a]]) / eps
    mass = (P[M_U], P[M_W], P[M_Q], P[M_R])
    for i in range(4):
        n = x[I_N + i]
        g = TH[C_N, i] * n * abs(n)
        dg = 2.0 * TH[C_N, i] * abs(n)
        ell = x[I_L + i]
        F = g - x[I_C + i] * g - x[I_K + i] * ell - x[I_D + i]
        dF_dn = dg * (1.0 - x[I_C + i])
        for a in range(4):
            Ht = HA[H_ROWS[a], i] + x[I_H + 4 * a + i]
            J[a, I_N + i] = Ht * dF_dn / mass[a]
            J[a, I_D + i] = -Ht / mass[a]
            J[a, I_C + i] = -Ht * g / mass[a]
            J[a, I_K + i] = -Ht * ell / mass[a]
            J[a, I_L + i] = -Ht * x[I_K + i] / mass[a]
            J[a, I_H + 4 * a + i] = F / mass[a]
        J[I_L + i, I_N + i] = dg / TH[TAU, i]
        J[I_L + i, I_L + i] = -1.0 / TH[TAU, i]
        den = TWO_PI * TH[J_M, i]
        Q = A0[i] - KS[i] * n
        slope = 0.0 if (LIM[i] > 0.0 and abs(Q) >= LIM[i]) else -KS[i]
        J[I_N + i, I_N + i] = (slope - 2.0 * TH[K_1, i] * abs(n) - TWO_PI * TH[K_N, i]) / den
        J[I_N + i, I_D + i] = -TH[K_2, i] / den
        J[I_N + i, I_Q + i] = 1.0 / den
        J[I_D + i, I_D + i] = -1.0 / TH[TAU, i]
    for a in range(4):
        J[a, I_B + a] = 1.0 / mass[a]


@njit(cache=True)
def _transition(x, A0, KS, LIM, v, th, h, n_sub, Pm, TH, HA, act, nd, f, f2, J, Ph,
                term, tmp2, k1, k4, tmp, xp):
    """Predicted mean ``xp`` (RK4 sub-steps, inputs held) and Ph = exp(J h) on the active
    states ``act`` (series to 4th order; only its first nd rows, the active states with
    dynamics, differ from I, and those are what Ph (nd, na) holds)."""
    _jacobian(x, A0, KS, LIM, v, th, Pm, TH, HA, f, f2, J)
    na = act.shape[0]
    for a in range(nd):
        for b in range(na):
            term[a, b] = J[act[a], act[b]] * h
            Ph[a, b] = term[a, b] + (1.0 if a == b else 0.0)
    for p in range(2, 5):
        for a in range(nd):
            for b in range(na):
                tmp2[a, b] = 0.0
            for k in range(nd):
                c = term[a, k] * h / p
                if c != 0.0:
                    for b in range(na):
                        tmp2[a, b] += c * J[act[k], act[b]]
        for a in range(nd):
            for b in range(na):
                term[a, b] = tmp2[a, b]
                Ph[a, b] += term[a, b]
    hs = h / n_sub
    for a in range(NX):
        xp[a] = x[a]
    for _ in range(n_sub):
        # RK4 stages through one call site of _rhs (compile time)
        for a in range(NX):
            tmp[a] = xp[a]
            k4[a] = 0.0
        for stage in range(4):
            _rhs(tmp, A0, KS, LIM, v, th, Pm, TH, HA, f, k1)
            wgt = 1.0 if stage in (0, 3) else 2.0
            step = hs if stage == 2 else 0.5 * hs
            for a in range(NX):
                k4[a] += wgt * k1[a]
                tmp[a] = xp[a] + step * k1[a]
        for a in range(NX):
            xp[a] += hs / 6.0 * k4[a]
    xp[I_ONE] = 1.0


def allocation_prior(vehicle: Vehicle, prior: SmootherPrior) -> np.ndarray:
    """Prior covariance (16, 16) of dH, rows X, Z, M, N x thrusters 1..4 (index 4 row + i).

    cov(dH) = J diag(sigma_gamma^2, sigma_l^2) J^T, J the Jacobian of H_Delta (eqs. 7-8)
    with respect to gamma_1..8 and l_1..12 at the file's values (central differences).
    """
    mis = vehicle.misalignment
    p0 = np.array([*mis.gamma_rad, *mis.l_m])
    sig = np.array([prior.gamma_rad] * 8 + [prior.l_m] * 12)

    def vec(p: np.ndarray) -> np.ndarray:
        H = misaligned_allocation_matrix(vehicle.geometry, Misalignment(tuple(p[:8]),
                                                                        tuple(p[8:])))
        return H[list(H_ROWS), :].reshape(-1)

    Jh = np.empty((16, 20))
    for k in range(20):
        d = np.zeros(20)
        d[k] = 1e-6
        Jh[:, k] = (vec(p0 + d) - vec(p0 - d)) / 2e-6
    return (Jh * sig**2) @ Jh.T


def _initial(z0: np.ndarray, R0: np.ndarray, noise: SmootherNoise, prior: SmootherPrior,
             TH: np.ndarray, cov_dH: np.ndarray, wrench_bias: bool,
             lagged: bool) -> tuple[np.ndarray, np.ndarray]:
    """Start on the first measurement; Delta at its stationary spread, c, b_Q, dH at their
    priors, k at its prior when ``lagged`` (else held at 0); wrench bias 0 (+-1) when on."""
    x0 = np.zeros(NX)
    x0[:8] = np.where(np.isfinite(z0), z0, 0.0)
    x0[I_ONE] = 1.0
    P0 = np.zeros((NX, NX))
    for c in range(8):
        rc = R0[c] if math.isfinite(R0[c]) else 0.0
        P0[c, c] = rc * 10.0 + (1e-2 if c < 4 else 1e-1)
    for i in range(4):
        # stationary variance of (39): q tau / 2
        P0[I_D + i, I_D + i] = max(noise.q_loss[i] * TH[TAU, i] / 2.0, 1e-4)
        P0[I_C + i, I_C + i] = prior.thrust_scale**2
        # the lagged thrust starts on the first speed
        n0 = x0[I_N + i]
        x0[I_L + i] = TH[C_N, i] * n0 * abs(n0)
        P0[I_L + i, I_L + i] = (2.0 * TH[C_N, i] * abs(n0)) ** 2 * P0[I_N + i, I_N + i]
        P0[I_Q + i, I_Q + i] = prior.torque_bias_Nm**2
        P0[I_K + i, I_K + i] = prior.lag_scale**2 if lagged else 0.0
        P0[I_B + i, I_B + i] = 1.0 if wrench_bias else 0.0
    P0[I_H:I_H + 16, I_H:I_H + 16] = cov_dH
    return x0, P0


def _qd(noise: SmootherNoise, P: np.ndarray, TH: np.ndarray, h: float) -> np.ndarray:
    mass = P[[M_U, M_W, M_Q, M_R]]
    q = np.zeros(NX)
    q[:4] = np.asarray(noise.q_force) / mass**2
    q[I_N:I_N + 4] = np.asarray(noise.q_torque) / (TWO_PI * TH[J_M]) ** 2
    q[I_D:I_D + 4] = noise.q_loss
    q[I_Q:I_Q + 4] = noise.q_torque_bias
    q[I_C:I_C + 4] = noise.q_scale
    q[I_B:I_B + 4] = noise.q_bias
    return q * h


@dataclass
class _Model:
    P: np.ndarray
    TH: np.ndarray
    HA: np.ndarray
    KS: np.ndarray
    LIM: np.ndarray
    cov_dH: np.ndarray
    prior: SmootherPrior
    wrench_bias: bool
    h: float
    n_sub: int
    lagged: bool = False
    """The lagged scales k_i estimated (dual reading) rather than held at 0."""


def _active(P0: np.ndarray, Qd: np.ndarray) -> np.ndarray:
    """Full indices of the states the covariance is kept for: those with a prior variance
    or process noise, less the lagged thrusts l_i when their scales k_i are held at 0 (they
    then feed nothing measured or reported). Sorted: the dynamic ones (< NA) come first."""
    on = (np.diag(P0) > 0.0) | (Qd > 0.0)
    on[:8] = True
    on[I_L:I_L + 4] = on[I_K:I_K + 4]
    return np.flatnonzero(on)
