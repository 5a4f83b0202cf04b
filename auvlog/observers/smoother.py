"""Offline thrust-loss smoother: forward extended Kalman filter + RTS backward pass.

State (17), on a uniform grid of step ``h`` (bins of the log, default 0.1 s):

    x = [u, w, q, r, n_1..n_4, Delta_1..Delta_4, b_X, b_Z, b_M, b_N, 1]

(m/s, rad/s, rev/s, N, N / N m, -). The continuous model couples

- the vehicle dynamics (4) in surge, heave, pitch and yaw, driven by the *delivered* thrust
  F'_i = C_n n_i|n_i| - Delta_i (eqs. 38, 9) through an allocation matrix ``H_a`` (eq. 10,
  ``T' = H_a F'``; by default the vehicle file's misaligned H_Delta, eqs. 7-8), plus a
  slowly wandering wrench bias b (random walk: currents, model error)::

      m_u du/dt = m_u f_1 + (H_a F')_X + b_X     (and w, q, r alike; f_i = free_accel)

- each thruster's shaft dynamics (41), with the motor law evaluated on the *state* speed
  (speed loop: Q_m = A(T_pd) + S n, A and S from :func:`auvlog.model.thruster.motor_torque`;
  so the noise of the measured n does not enter Q_m as it does in the gain observer)::

      2 pi J_m dn_i/dt = Q_m,i - K_1 n_i|n_i| - K_2 Delta_i - 2 pi K_n n_i

- the loss as the first-order process (39): dDelta_i/dt = -Delta_i / tau_i + w_i.

v and theta enter (4) as measured (exogenous) values. Measurements: bin means of u, w, q,
r, n_1..n_4 (whichever are logged). The trailing constant state 1 carries the affine part
of the linearized transition, so that filterpy's linear ``rts_smoother`` reproduces the EKF
predicted means exactly (its row/column of P stay zero; its Q entry is then irrelevant).

Equivalence used (justified in docs/replay.md): the forward EKF is a compiled kernel
(scalar sequential updates, R diagonal), the backward pass is
:meth:`filterpy.kalman.KalmanFilter.rts_smoother` on the stored (x, P, Phi, Q); a test
checks the kernel's update against filterpy's ``KalmanFilter.update``.

Noise from the data: measurement variances from the white-noise floor of each channel *on
the smoother's grid* (second differences of the bin means: var(y_{k+1} - 2 y_k + y_{k-1}) / 6,
robust MAD form). Estimating it after binning counts averaging correctly and also when the rows
are not independent samples (a 10 Hz topic interpolated onto a 20 Hz time base: the raw rows'
floor, divided by the rows per bin, would be several times too confident); process noise
of the loss (w in 39) chosen by maximum likelihood of the forward filter's innovations over
a log-spaced grid; the other process noises are fixed small densities (docs/replay.md),
overridable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from filterpy.kalman import KalmanFilter
from numba import njit

from auvlog.errors import MissingChannelError
from auvlog.model.dynamics import free_accel
from auvlog.model.params import (
    C_N,
    J_M,
    K_1,
    K_2,
    K_N,
    K_SPEED,
    M_Q,
    M_R,
    M_U,
    M_W,
    TAU,
    pack,
)
from auvlog.model.thruster import motor_torque
from auvlog.vehicle import Vehicle

TWO_PI = 2.0 * math.pi
NX = 17
I_N, I_D, I_B, I_ONE = 4, 8, 12, 16
MEAS = ("u", "w", "q", "r", "n_1", "n_2", "n_3", "n_4")
STATE = ("u", "w", "q", "r", *(f"n_{i}" for i in range(1, 5)),
         *(f"loss_{i}" for i in range(1, 5)), "b_X", "b_Z", "b_M", "b_N", "one")
T4 = (1, 2, 3, 4)
UNITS = {
    **{f"loss_smooth_{i}": "N" for i in T4},
    **{f"loss_smooth_std_{i}": "N" for i in T4},
    **{f"F_smooth_{i}": "N" for i in T4},
    **{f"n_smooth_{i}": "rev/s" for i in T4},
    "b_X_smooth": "N", "b_Z_smooth": "N", "b_M_smooth": "N*m", "b_N_smooth": "N*m",
}
LOSS_Q_GRID = (1e-4, 1e-3, 1e-2, 3e-2, 1e-1, 3e-1, 1.0)
"""Candidate loss process-noise densities q_Delta (N^2/s) for the likelihood search."""


@dataclass
class SmootherNoise:
    """Continuous process-noise densities and measurement variances.

    q_force [N^2/s] unmodelled force (X, Z) and [N^2 m^2/s] moment (M, N) per DOF;
    q_torque [N^2 m^2/s] shaft torque model error; q_loss [N^2/s] the w of eq. (39);
    q_bias [N^2/s] wrench-bias random walk; r [unit^2] per-sample measurement variances
    of u, w, q, r, n_1..n_4 (white-noise floor of the raw channels).
    """

    q_force: tuple[float, float, float, float] = (0.05, 0.05, 0.01, 0.01)
    q_torque: float = 1e-6
    q_loss: float = 0.01
    q_bias: float = 1e-4
    r: tuple[float, ...] = (1e-6,) * 8


@dataclass
class Observability:
    """Per-thruster observability of the loss (see :func:`observability`)."""

    prior_std_N: list[float]
    posterior_std_N: list[float]
    shaft_sensitivity: list[float]
    shaft_resolution_N: list[float]
    vehicle_sensitivity: list[float]
    trusted: list[bool]
    notes: list[str]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class SmootherResult:
    """Smoothed estimates on the log's own rows (interpolated from the grid)."""

    frame: pd.DataFrame
    units: dict[str, str]
    noise: SmootherNoise
    observability: Observability
    log_likelihood: dict[float, float]
    warnings: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)

    def rmse_against(self, log: pd.DataFrame, segment: np.ndarray, t: np.ndarray,
                     skip_s: float) -> dict[str, float]:
        """RMSE of loss_smooth_i / F_smooth_i against loss_true_i / F_i, settled rows."""
        settled = segment >= 0
        for s in np.unique(segment[segment >= 0]):
            m = segment == s
            settled &= ~(m & (t < t[m][0] + skip_s))
        out: dict[str, float] = {}
        for i in T4:
            for est, truth in ((f"loss_smooth_{i}", f"loss_true_{i}"),
                               (f"F_smooth_{i}", f"F_{i}")):
                if truth in log.columns:
                    err = self.frame[est].to_numpy() - log[truth].to_numpy(dtype=float)
                    ok = settled & np.isfinite(err)
                    if ok.any():
                        out[est] = float(np.sqrt(np.mean(err[ok] ** 2)))
        return out


# ----------------------------------------------------------------------------- kernels
@njit(cache=True)
def _rhs(x, A, S, v, theta, P, TH, HA, f, out):
    """Continuous model (4), (38), (41), (39) on the state; ``out`` (17,)."""
    u, w, q, r = x[0], x[1], x[2], x[3]
    free_accel(u, v, w, q, r, theta, P, f)
    tX = 0.0
    tZ = 0.0
    tM = 0.0
    tN = 0.0
    for i in range(4):
        n = x[I_N + i]
        # eqs. (38), (9): delivered thrust
        F = TH[C_N, i] * n * abs(n) - x[I_D + i]
        tX += HA[0, i] * F
        tZ += HA[2, i] * F
        tM += HA[3, i] * F
        tN += HA[4, i] * F
        # eq. (41) with Q_m = A + S n (motor law on the state speed)
        out[I_N + i] = (A[i] + S[i] * n - TH[K_1, i] * n * abs(n) - TH[K_2, i] * x[I_D + i]
                        - TWO_PI * TH[K_N, i] * n) / (TWO_PI * TH[J_M, i])
        # eq. (39)
        out[I_D + i] = -x[I_D + i] / TH[TAU, i]
    # eq. (4) with the delivered wrench and the bias
    out[0] = f[0] + (tX + x[I_B]) / P[M_U]
    out[1] = f[2] + (tZ + x[I_B + 1]) / P[M_W]
    out[2] = f[3] + (tM + x[I_B + 2]) / P[M_Q]
    out[3] = f[4] + (tN + x[I_B + 3]) / P[M_R]
    for j in range(4):
        out[I_B + j] = 0.0
    out[I_ONE] = 0.0


@njit(cache=True)
def _jacobian(x, A, S, v, theta, P, TH, HA, f, f2, J):
    """df/dx of :func:`_rhs` (17, 17): analytic thruster part, finite-difference (4)."""
    for a in range(NX):
        for b in range(NX):
            J[a, b] = 0.0
    u, w, q, r = x[0], x[1], x[2], x[3]
    free_accel(u, v, w, q, r, theta, P, f)
    acc = (0, 2, 3, 4)
    for c in range(4):
        eps = 1e-6 * max(1.0, abs(x[c]))
        xs0 = u + eps if c == 0 else u
        xs1 = w + eps if c == 1 else w
        xs2 = q + eps if c == 2 else q
        xs3 = r + eps if c == 3 else r
        free_accel(xs0, v, xs1, xs2, xs3, theta, P, f2)
        for a in range(4):
            J[a, c] = (f2[acc[a]] - f[acc[a]]) / eps
    mass = (P[M_U], P[M_W], P[M_Q], P[M_R])
    rows = (0, 2, 3, 4)
    for i in range(4):
        n = x[I_N + i]
        dF_dn = 2.0 * TH[C_N, i] * abs(n)
        for a in range(4):
            J[a, I_N + i] = HA[rows[a], i] * dF_dn / mass[a]
            J[a, I_D + i] = -HA[rows[a], i] / mass[a]
        den = TWO_PI * TH[J_M, i]
        J[I_N + i, I_N + i] = (S[i] - 2.0 * TH[K_1, i] * abs(n) - TWO_PI * TH[K_N, i]) / den
        J[I_N + i, I_D + i] = -TH[K_2, i] / den
        J[I_D + i, I_D + i] = -1.0 / TH[TAU, i]
    for a in range(4):
        J[a, I_B + a] = 1.0 / mass[a]


@njit(cache=True)
def ekf_forward(x0, P0, z, R, A, S, exo, h, n_sub, Qd, Pm, TH, HA, Xf, Pf, Phis):
    """Forward EKF over ``z.shape[0]`` grid steps; returns the innovations log-likelihood.

    z (m, 8) bin-mean measurements (NaN: none), R (m, 8) their variances, A (m, 4) motor
    torque (N m) over the interval from step j to j+1 in A[j], S (4,) its slope dQ/dn,
    exo (m, 2) [v, theta], Qd (17,) the discrete process-noise diagonal (Q_c h). Stores
    the filtered Xf (m, 17), Pf (m, 17, 17) and the transitions Phis (m, 17, 17)
    (Phis[j] maps step j-1 to j; its last column is the affine term, so
    Phis[j] @ Xf[j-1] is the EKF predicted mean).
    """
    m = z.shape[0]
    x = x0.copy()
    Pc = P0.copy()
    f = np.empty(5)
    f2 = np.empty(5)
    J = np.empty((NX, NX))
    k1 = np.empty(NX)
    k2 = np.empty(NX)
    k3 = np.empty(NX)
    k4 = np.empty(NX)
    tmp = np.empty(NX)
    Ai = np.empty(4)
    ll = 0.0
    hs = h / n_sub
    for j in range(m):
        if j > 0:
            for i in range(4):
                Ai[i] = A[j - 1, i]
            v = 0.5 * (exo[j - 1, 0] + exo[j, 0])
            th = 0.5 * (exo[j - 1, 1] + exo[j, 1])
            # linearization at the filtered estimate: Phi = exp(J h) by a 4th-order series
            _jacobian(x, Ai, S, v, th, Pm, TH, HA, f, f2, J)
            Ph = np.eye(NX)
            term = np.eye(NX)
            for p in range(1, 5):
                term = term @ J * (h / p)
                Ph += term
            # predicted mean: RK4 sub-steps of the nonlinear model, inputs held
            xp = x.copy()
            for _ in range(n_sub):
                _rhs(xp, Ai, S, v, th, Pm, TH, HA, f, k1)
                for a in range(NX):
                    tmp[a] = xp[a] + 0.5 * hs * k1[a]
                _rhs(tmp, Ai, S, v, th, Pm, TH, HA, f, k2)
                for a in range(NX):
                    tmp[a] = xp[a] + 0.5 * hs * k2[a]
                _rhs(tmp, Ai, S, v, th, Pm, TH, HA, f, k3)
                for a in range(NX):
                    tmp[a] = xp[a] + hs * k3[a]
                _rhs(tmp, Ai, S, v, th, Pm, TH, HA, f, k4)
                for a in range(NX):
                    xp[a] += hs / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])
            xp[I_ONE] = 1.0
            # affine part in the column of the constant state: Phi x = x_pred
            for a in range(NX - 1):
                acc = 0.0
                for b in range(NX - 1):
                    acc += Ph[a, b] * x[b]
                Ph[a, I_ONE] = xp[a] - acc
            Ph[I_ONE, :] = 0.0
            Ph[I_ONE, I_ONE] = 1.0
            # P- = Phi P Phi^T + Q
            Pc = Ph @ Pc @ Ph.T
            for a in range(NX):
                Pc[a, a] += Qd[a]
            x = xp
            Phis[j] = Ph
        else:
            Phis[j] = np.eye(NX)
        # sequential scalar updates (R diagonal): K = P h / (h^T P h + r)
        for c in range(8):
            zc = z[j, c]
            if not math.isfinite(zc):
                continue
            s = Pc[c, c] + R[j, c]
            nu = zc - x[c]
            ll += -0.5 * (math.log(TWO_PI * s) + nu * nu / s)
            Kc = Pc[:, c] / s
            for a in range(NX):
                x[a] += Kc[a] * nu
            row = Pc[c, :].copy()
            for a in range(NX):
                for b in range(NX):
                    Pc[a, b] -= Kc[a] * row[b]
        # keep P symmetric
        for a in range(NX):
            for b in range(a + 1, NX):
                sym = 0.5 * (Pc[a, b] + Pc[b, a])
                Pc[a, b] = sym
                Pc[b, a] = sym
        Xf[j] = x
        Pf[j] = Pc
    return ll


# ----------------------------------------------------------------------------- data prep
def noise_floor(y: np.ndarray) -> float:
    """White-noise variance of a sampled channel from its second differences.

    For y = s + e with s smooth and e white of variance sigma^2,
    var(y_{k+1} - 2 y_k + y_{k-1}) = 6 sigma^2; a MAD estimate (1.4826 MAD) keeps
    manoeuvres from inflating it.
    """
    y = y[np.isfinite(y)]
    if y.size < 5:
        return math.nan
    d2 = y[2:] - 2.0 * y[1:-1] + y[:-2]
    mad = 1.4826 * np.median(np.abs(d2 - np.median(d2)))
    return float(mad * mad / 6.0)


def _bin_means(idx: np.ndarray, y: np.ndarray, nb: int) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(y)
    cnt = np.bincount(idx[ok], minlength=nb).astype(float)
    s = np.bincount(idx[ok], weights=y[ok], minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)
    return mean, cnt


def _ffill(a: np.ndarray, default: float = 0.0) -> np.ndarray:
    s = pd.Series(a).ffill().bfill()
    return s.fillna(default).to_numpy()


@dataclass
class _Grid:
    t: np.ndarray          # bin centres (s)
    z: np.ndarray          # (m, 8)
    R: np.ndarray          # (m, 8)
    A: np.ndarray          # (m, 4)
    exo: np.ndarray        # (m, 2)
    seg: np.ndarray        # (m,)


def _motor_inputs(frame: pd.DataFrame, vehicle: Vehicle, P: np.ndarray, TH: np.ndarray,
                  esc: str, q_m: str) -> tuple[np.ndarray, np.ndarray, str]:
    """Per-row torque input A (N m), per-thruster slope S = dQ_m/dn on the state speed.

    esc "digital": Q_m per row at the logged speed, held (A = Q_m, S = 0), from the motor
    law or the motor constants (:func:`auvlog.replay.motor_torque_rows`); "continuous": a
    speed loop on the true speed, Q_m = A + S n with A = motor_torque(T_pd, 0).
    """
    from auvlog.replay import motor_torque_rows

    if esc == "digital":
        Q, source, _ = motor_torque_rows(frame, vehicle, q_m)
        return Q, np.zeros(4), source
    if esc != "continuous":
        raise ValueError(f"esc must be 'digital' or 'continuous', got {esc!r}")
    T = np.ascontiguousarray(frame[[f"T_pd_{i}" for i in T4]].to_numpy(dtype=float))
    A = np.empty_like(T)
    S = np.empty(4)
    _motor_at_rest(T, P, TH, A, S)
    return A, S, "motor law from T_pd (continuous speed loop on the state speed)"


@njit(cache=True)
def _motor_at_rest(T, P, TH, A, S):
    """A[k, i] = motor_torque(T[k, i], n = 0); S[i] = dQ_m/dn (unclipped motor law)."""
    for i in range(4):
        S[i] = motor_torque(1.0, 1.0, P, TH, i) - motor_torque(1.0, 0.0, P, TH, i)
        for k in range(T.shape[0]):
            Ti = T[k, i]
            A[k, i] = motor_torque(Ti, 0.0, P, TH, i) if math.isfinite(Ti) else math.nan


def _make_grid(frame: pd.DataFrame, t: np.ndarray, A_rows: np.ndarray, h: float,
               max_gap_s: float, r_floor: np.ndarray, r_from_grid: bool = False) -> _Grid:
    """Bin the log onto the grid; measurement variances are ``r_floor / rows per bin``, or,
    with ``r_from_grid``, the white-noise floor of the bin means (NaN in ``r_floor``: unused)."""
    seg_rows = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])
    ts, zs, Rs, As, es, ss = [], [], [], [], [], []
    for s in np.unique(seg_rows):
        m = seg_rows == s
        tt = t[m]
        nb = math.floor((tt[-1] - tt[0]) / h) + 1
        idx = np.minimum(((tt - tt[0]) / h).astype(np.int64), nb - 1)
        z = np.full((nb, 8), np.nan)
        R = np.full((nb, 8), np.nan)
        for c, name in enumerate(MEAS):
            if name in frame.columns and math.isfinite(r_floor[c]):
                mean, cnt = _bin_means(idx, frame[name].to_numpy(dtype=float)[m], nb)
                z[:, c] = mean
                R[:, c] = r_floor[c] / np.maximum(cnt, 1)
        # torque inputs: row k's Q_m acts over (t_k, t_k+1]; the transition from bin centre
        # j to j+1 integrates the rows in [c_j, c_j+1), i.e. bins shifted by h/2, so that
        # their mean is the exact zero-order-hold average (a K_2 channel turns a torque
        # error of 0.01 N m into a loss error of 1.4 N: the alignment matters)
        idx_in = np.clip(np.floor((tt - tt[0]) / h - 0.5).astype(np.int64), 0, nb - 1)
        A = np.empty((nb, 4))
        for i in range(4):
            A[:, i] = _ffill(_bin_means(idx_in, A_rows[m, i], nb)[0])
        exo = np.empty((nb, 2))
        for c, name in enumerate(("v", "theta")):
            if name in frame.columns:
                exo[:, c] = _ffill(_bin_means(idx, frame[name].to_numpy(dtype=float)[m], nb)[0])
            else:
                exo[:, c] = 0.0
        ts.append(tt[0] + (np.arange(nb) + 0.5) * h)
        zs.append(z)
        Rs.append(R)
        As.append(A)
        es.append(exo)
        ss.append(np.full(nb, s))
    Z, Rm = np.vstack(zs), np.vstack(Rs)
    if r_from_grid:
        for c in range(Z.shape[1]):
            if math.isfinite(r_floor[c]):
                Rm[:, c] = max(noise_floor(Z[:, c]), r_floor[c])
    return _Grid(np.concatenate(ts), Z, Rm, np.vstack(As), np.vstack(es), np.concatenate(ss))


def _initial(z0: np.ndarray, noise: SmootherNoise, TH: np.ndarray) -> tuple[np.ndarray,
                                                                         np.ndarray]:
    """Start on the first measurement; loss 0 with its stationary spread; bias 0 (+-1)."""
    x0 = np.zeros(NX)
    x0[:8] = np.where(np.isfinite(z0), z0, 0.0)
    x0[I_ONE] = 1.0
    P0 = np.zeros((NX, NX))
    for c in range(8):
        rc = noise.r[c] if math.isfinite(noise.r[c]) else 0.0
        P0[c, c] = rc * 10.0 + (1e-2 if c < 4 else 1e-1)
    for i in range(4):
        # stationary variance of (39): q tau / 2, at least (0.5 N)^2
        P0[I_D + i, I_D + i] = max(noise.q_loss * TH[TAU, i] / 2.0, 0.25)
        P0[I_B + i, I_B + i] = 1.0 if noise.q_bias > 0 else 0.0
    return x0, P0


def _qd(noise: SmootherNoise, P: np.ndarray, TH: np.ndarray, h: float) -> np.ndarray:
    mass = P[[M_U, M_W, M_Q, M_R]]
    q = np.zeros(NX)
    q[:4] = np.asarray(noise.q_force) / mass**2
    q[I_N:I_N + 4] = noise.q_torque / (TWO_PI * TH[J_M]) ** 2
    q[I_D:I_D + 4] = noise.q_loss
    q[I_B:I_B + 4] = noise.q_bias
    return q * h


def _run(grid: _Grid, sl: slice, noise: SmootherNoise, P: np.ndarray, TH: np.ndarray,
         HA: np.ndarray, S: np.ndarray, h: float, n_sub: int,
         smooth_pass: bool) -> tuple[np.ndarray, np.ndarray, float]:
    z, R, A, exo = grid.z[sl], grid.R[sl], grid.A[sl], grid.exo[sl]
    m = z.shape[0]
    first = np.argmax(np.isfinite(z).any(axis=1))
    x0, P0 = _initial(z[first], noise, TH)
    P0[I_ONE, I_ONE] = 0.0
    Xf = np.empty((m, NX))
    Pf = np.empty((m, NX, NX))
    Phis = np.empty((m, NX, NX))
    Qd = _qd(noise, P, TH, h)
    ll = ekf_forward(x0, P0, np.ascontiguousarray(z), np.ascontiguousarray(R),
                     np.ascontiguousarray(A), S, np.ascontiguousarray(exo), h, n_sub, Qd, P,
                     TH, HA, Xf, Pf, Phis)
    if not smooth_pass:
        return Xf, Pf, ll
    Qs = np.zeros((m, NX, NX))
    idx = np.arange(NX)
    Qs[:, idx, idx] = Qd
    # states held exactly (the constant 1, the bias when switched off) have zero P rows and
    # columns and identity transition rows: Pp is then block-diagonal and any positive Q on
    # them keeps it invertible without changing the smoothed result
    for a in range(NX):
        if Qd[a] == 0.0 and P0[a, a] == 0.0:
            Qs[:, a, a] = 1.0
    kf = KalmanFilter(dim_x=NX, dim_z=8)
    xs, Ps, _, _ = kf.rts_smoother(Xf, Pf, Phis, Qs)
    return xs, Ps, ll


def _windows(seg: np.ndarray, win: int, overlap: int) -> list[tuple[int, int, int, int]]:
    """(start, stop, keep_from, keep_to) grid-index windows within each segment."""
    out = []
    for s in np.unique(seg):
        idx = np.flatnonzero(seg == s)
        a, b = int(idx[0]), int(idx[-1]) + 1
        start = a
        while True:
            stop = min(b, start + win)
            keep_from = a if start == a else start + overlap // 2
            keep_to = b if stop == b else stop - overlap // 2
            out.append((start, stop, keep_from, keep_to))
            if stop == b:
                break
            start = stop - overlap
    return out


# ----------------------------------------------------------------------------- public
def required_channels(frame: pd.DataFrame) -> None:
    """Raise :class:`MissingChannelError` when the smoother cannot run on ``frame``.

    It needs t, the shaft speeds n_1..n_4 and a Q_m source (T_pd_i, or I_i / V_i: checked
    by :func:`auvlog.replay.gain_inputs`); u, w, q, r are used when present.
    """
    miss = [c for c in ("t", *(f"n_{i}" for i in T4)) if c not in frame.columns]
    if miss:
        raise MissingChannelError(
            f"missing channels {', '.join(miss)}: the smoother (loss_smooth_i) needs the "
            "time and the shaft speeds n_1..n_4 (eq. 41)", field=miss[0])


def smooth(
    frame: pd.DataFrame,
    vehicle: Vehicle,
    *,
    h: float = 0.1,
    allocation: str = "vehicle",
    max_gap_s: float = 1.0,
    noise: SmootherNoise | None = None,
    q_loss_grid: tuple[float, ...] | None = LOSS_Q_GRID,
    window_s: float = 900.0,
    overlap_s: float = 60.0,
    use: tuple[str, ...] = MEAS,
    wrench_bias: bool = False,
    esc: str = "continuous",
    q_m: str = "auto",
) -> SmootherResult:
    """Smooth the thrust loss over a whole log (forward EKF + filterpy RTS).

    Parameters
    ----------
    frame : canonical log with t, T_pd_i and at least some of u, w, q, r, n_i (SI).
    vehicle : nominal model (4), thruster constants (38)-(41), tau_i of (39).
    h : [s] grid step (bins of the log); 0.1 s resolves the ~0.2 s shaft lag.
    allocation : "vehicle" (H_Delta of the vehicle file's [misalignment], eqs. 7-8) or
        "nominal" (H, eq. 6). The vehicle's motion measures H_a F'; a loss proportional to
        thrust is indistinguishable from a scale error of H_a (docs/replay.md).
    max_gap_s : [s] longer gaps split the log into independent segments.
    noise : process/measurement noise; measurement variances are always taken from the
        data (noise floor) unless given; q_loss by likelihood over ``q_loss_grid`` (None:
        keep ``noise.q_loss``).
    window_s, overlap_s : [s] long segments are smoothed in overlapping windows (memory).
    use : measured channels the filter may use (for observability studies).
    esc : "continuous" (default): the motor law's speed loop acts on the state speed,
        Q_m = A(T_pd) + S n; the measurement noise a digital ESC feeds into Q_m is then a
        small zero-mean process noise. "digital": Q_m per row at the logged speed, held
        (exact for the simulator's ESC, but the open-loop shaft inside a bin makes the
        estimate sensitive to the grid step: docs/replay.md).
    q_m : Q_m source for the digital ESC: "auto", "motor-law", "motor-constants".
    wrench_bias : add random-walk wrench-bias states b (currents, model error). They absorb
        the constant part of the loss as well (a constant loss and a constant force are
        the same thing to the vehicle's motion), so the loss then rests on its variations
        and on the weak shaft channel; off by default, as in the paper's model (4).
    """
    required_channels(frame)
    arrays = pack(vehicle, misalignment=(allocation == "vehicle"), loss=False)
    if allocation not in ("vehicle", "nominal"):
        raise ValueError(f"allocation must be 'vehicle' or 'nominal', got {allocation!r}")
    P, TH = arrays.P, arrays.TH
    HA = np.ascontiguousarray(arrays.HD)
    t = frame["t"].to_numpy(dtype=float)
    from auvlog.replay import check_time

    check_time(t)
    noise = SmootherNoise(**(noise.__dict__ if noise else {}))
    if not wrench_bias:
        noise.q_bias = 0.0
    r_from_grid = noise.r == SmootherNoise().r
    if r_from_grid:
        # a noise-free channel still gets a floor (1e-4 of a typical resolution)
        noise.r = tuple((1e-4 if c.startswith("n_") else 1e-5) ** 2
                        if c in frame.columns and c in use else math.nan for c in MEAS)
    r_floor = np.asarray(noise.r, dtype=float)
    for c, name in enumerate(MEAS):
        if name not in use:
            r_floor[c] = math.nan
    A_rows, S, q_m_source = _motor_inputs(frame, vehicle, P, TH, esc, q_m)
    grid = _make_grid(frame, t, A_rows, h, max_gap_s, r_floor, r_from_grid)
    if r_from_grid:
        noise.r = tuple(float(grid.R[0, c]) if math.isfinite(r_floor[c]) else math.nan
                        for c in range(len(MEAS)))
    n_sub = max(1, math.ceil(h / 0.025))
    win = max(10, round(window_s / h))
    ovl = min(win // 2, round(overlap_s / h))
    wins = _windows(grid.seg, win, ovl)

    loglik: dict[float, float] = {}
    if q_loss_grid:
        # maximum likelihood of the innovations (forward pass only), first window
        a, b, _, _ = wins[0]
        for q in q_loss_grid:
            trial = SmootherNoise(**{**noise.__dict__, "q_loss": float(q)})
            loglik[float(q)] = _run(grid, slice(a, b), trial, P, TH, HA, S, h, n_sub,
                                    False)[2]
        noise.q_loss = max(loglik, key=loglik.get)

    m = grid.t.size
    Xs = np.empty((m, NX))
    Vs = np.empty((m, NX))
    for a, b, ka, kb in wins:
        xs, Ps, _ = _run(grid, slice(a, b), noise, P, TH, HA, S, h, n_sub, True)
        Xs[ka:kb] = xs[ka - a:kb - a]
        Vs[ka:kb] = np.diagonal(Ps, axis1=1, axis2=2)[ka - a:kb - a]

    # back onto the log's rows: linear interpolation within each segment
    seg_rows = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])
    cols: dict[str, np.ndarray] = {"t": t}
    out = np.full((t.size, NX), np.nan)
    var = np.full((t.size, NX), np.nan)
    for s in np.unique(seg_rows):
        rm = seg_rows == s
        gm = grid.seg == s
        for c in range(NX):
            out[rm, c] = np.interp(t[rm], grid.t[gm], Xs[gm, c])
            var[rm, c] = np.interp(t[rm], grid.t[gm], Vs[gm, c])
    Cn = TH[C_N]
    for i in range(4):
        loss = out[:, I_D + i]
        cols[f"loss_smooth_{i + 1}"] = loss
        cols[f"loss_smooth_std_{i + 1}"] = np.sqrt(np.maximum(var[:, I_D + i], 0.0))
        n_s = out[:, I_N + i]
        # eqs. (38), (9)
        cols[f"F_smooth_{i + 1}"] = Cn[i] * n_s * np.abs(n_s) - loss
        cols[f"n_smooth_{i + 1}"] = n_s
    for j, name in enumerate(("b_X", "b_Z", "b_M", "b_N")):
        cols[f"{name}_smooth"] = out[:, I_B + j]
    res_frame = pd.DataFrame(cols)
    obs = observability(frame, vehicle, noise, Vs[:, I_D:I_D + 4], HA, use)
    warnings = [f"smoother: {n}" for n, ok in zip(obs.notes, obs.trusted, strict=True)
                if not ok]
    settings = {"h_s": h, "allocation": allocation, "q_loss": noise.q_loss,
                "wrench_bias": wrench_bias, "esc": esc, "q_m_source": q_m_source,
                "windows": len(wins), "channels": [c for c in MEAS if c in use
                                                   and c in frame.columns]}
    return SmootherResult(frame=res_frame, units={c: UNITS[c] for c in cols if c != "t"},
                          noise=noise, observability=obs, log_likelihood=loglik,
                          warnings=warnings, settings=settings)


def observability(frame: pd.DataFrame, vehicle: Vehicle, noise: SmootherNoise,
                  loss_var: np.ndarray, HA: np.ndarray,
                  use: tuple[str, ...] = MEAS) -> Observability:
    """How well each thruster's loss is seen.

    - prior std: stationary std of (39), sqrt(q_Delta tau / 2) (N), for reference;
    - posterior std: median smoothed std (N); *trusted* when below half of a 10 % loss,
      0.5 * max(0.1 rms(C_n n|n|), 0.05 N), and below 0.8 x the prior std (the data, not
      the prior, made it narrow);
    - shaft sensitivity: steady-state speed change per newton of loss under the motor law,
      dn/dDelta = -K_2 / (k_speed + 2 K_1 |n| + 2 pi K_n) (rev/s per N) at the median
      speed, and the loss resolvable from the shaft alone in 10 s of data
      (sigma_n / sqrt(N_10s) / |dn/dDelta|, N);
    - vehicle sensitivity: acceleration per newton of loss, |H_a[:, i] / m| (m/s^2 per N).
    """
    arrays = pack(vehicle, misalignment=False, loss=False)
    P, TH = arrays.P, arrays.TH
    t = frame["t"].to_numpy(dtype=float)
    rate = (t.size - 1) / (t[-1] - t[0]) if t.size > 1 and t[-1] > t[0] else 1.0
    mass = P[[M_U, M_W, M_Q, M_R]]
    prior, post, sens, res, vsens, trusted, notes = [], [], [], [], [], [], []
    for i in range(4):
        pr = math.sqrt(noise.q_loss * TH[TAU, i] / 2.0)
        po = float(np.sqrt(np.nanmedian(loss_var[:, i])))
        name = f"n_{i + 1}"
        n_med = float(np.nanmedian(np.abs(frame[name]))) if name in frame.columns else 0.0
        s = -TH[K_2, i] / (TH[K_SPEED, i] + 2 * TH[K_1, i] * n_med + TWO_PI * TH[K_N, i])
        sig_n = math.sqrt(noise.r[4 + i]) if math.isfinite(noise.r[4 + i]) else math.inf
        resol = sig_n / math.sqrt(max(1.0, 10.0 * rate)) / abs(s) if s != 0 else math.inf
        vs = float(np.sqrt(np.sum((HA[[0, 2, 3, 4], i] / mass) ** 2)))
        thr = TH[C_N, i] * frame[name].to_numpy(dtype=float) ** 2 if name in frame.columns \
            else np.zeros(1)
        ref = max(0.1 * float(np.sqrt(np.nanmean(thr**2))), 0.05)
        ok = po < 0.5 * ref and po < 0.8 * pr
        prior.append(pr)
        post.append(po)
        sens.append(s)
        res.append(resol)
        vsens.append(vs)
        trusted.append(bool(ok))
        notes.append(
            f"thruster {i + 1}: loss posterior std {po:.3g} N (prior {pr:.3g} N, 10 % loss "
            f"{ref:.3g} N)"
            + ("" if ok else " -- weakly observable, do not trust this estimate")
            + f"; shaft alone resolves {resol:.3g} N in 10 s (K_2 = {TH[K_2, i]:g} N m/N)")
    return Observability(prior, post, sens, res, vsens, trusted, notes)
