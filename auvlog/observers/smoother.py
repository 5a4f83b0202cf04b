"""Offline thrust-loss smoother: forward extended Kalman filter + RTS backward pass.

State (45), on a uniform grid of step ``h`` (bins of the log, default 0.1 s)::

    x = [u, w, q, r, n_1..n_4, Delta_1..Delta_4, l_1..l_4, c_1..c_4, b_Q1..b_Q4,
         dH (rows X, Z, M, N x thrusters 1..4), b_X, b_Z, b_M, b_N, 1]

(m/s, rad/s, rev/s, N, N, -, N m, -, N / N m, -). What the smoother estimates is the
paper's thrust loss Delta_T of eqs. (38), (9) *relative to the vehicle file's C_n*: the
deficit D_i = C_n n_i|n_i| - F_i between the thrust the file predicts and the thrust
delivered. On a real vehicle that deficit is the loss plus any error of the file's C_n
(and of the allocation column's scale): to the vehicle's motion and to the shaft a C_n
error and a loss proportional to thrust are the same thing, so no lake log separates them
(docs/replay.md, section 2). It is a thrust-proportional part plus the first-order process
(39)::

    D_i = c_i b_i + Delta_i,    F_i = C_n n_i|n_i| - D_i

with b_i the thrust C_n n_i|n_i| (instantaneous reading: a C_n error) or the thrust through
(39)'s lag, dl_i/dt = (C_n n_i|n_i| - l_i) / tau_i (lagged reading: a loss), c_i a slow
random walk. The continuous model couples

- the vehicle dynamics (4) in surge, heave, pitch and yaw (nominal terms from
  ``free_accel``), driven by F through the allocation H_a + dH (eq. 10; H_a the file's
  H_Delta, eqs. 7-8; dH the unknown error of the file's misalignment, constant, with the
  prior covariance that misalignment angles and offsets of ``SmootherPrior`` give through
  the Jacobian of eqs. 7-8), plus optional random-walk wrench biases b;
- each shaft (41) with the ESC's motor law on the *state* speed, saturated:
  Q_m = clip(A - k_speed n, +-Q_lim), A = K_1e n_r|n_r| + 2 pi K_ne n_r + k_speed n_r
  (the ESC's constants, ``[esc]``; zero slope while clipped), plus a random-walk torque
  bias b_Q (the plant's K_1, K_n, J_m and the ESC's own speed sensor differ from the
  file's)::

      2 pi J_m dn_i/dt = Q_m,i + b_Q,i - K_1 n_i|n_i| - K_2 Delta_i - 2 pi K_n n_i

- dDelta_i/dt = -Delta_i / tau_i + w_i (39).

v and theta enter (4) as measured (exogenous) values. Measurements: bin means of u, w, q,
r, n_1..n_4 (whichever are logged). The trailing constant state 1 carries the affine part
of the linearized transition, so the linear RTS recursion reproduces the EKF predicted
means exactly (its row/column of P stay zero).

Noise from the data: measurement variances from the white-noise floor of each channel on
the grid; each shaft's torque noise and torque-bias walk by maximum likelihood of a
shaft-only filter's innovations; the model error of each equation of (4), the loss noise
q_Delta and the walk of c_i by maximum likelihood of the full filter's innovations (the
mains from the u and r channels, the verticals from w and q). The readings (instantaneous,
lagged, the file's allocation exact) are averaged by their marginal likelihoods, and each
thruster gets a verdict (inputs, prior-data conflict, grid edges, NIS, signal to band)
before it is trusted; one not trusted reports the prior (no deficit) with a covering band.
The covariance is kept for the active states only (prior variance or noise; docs/replay.md).
"""

from __future__ import annotations

import dataclasses
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numba import njit

from auvlog.errors import LogFormatError, MissingChannelError
from auvlog.model.allocation import misaligned_allocation_matrix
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
    TORQUE_LIMIT,
    pack,
)
from auvlog.observers.inputs import (
    InputIssue,
    check_inputs,
    check_time,
    esc_arrays,
    loss_truth,
    missing,
    motor_torque_rows,
)
from auvlog.vehicle import Misalignment, Vehicle

TWO_PI = 2.0 * math.pi
NX = 45
NA = 16
"""States with dynamics (u, w, q, r, n_i, Delta_i, l_i); the rest are constant or walks."""
I_N, I_D, I_L, I_C, I_Q, I_H, I_B, I_ONE = 4, 8, 12, 16, 20, 24, 40, 44
H_ROWS = (0, 2, 3, 4)
"""Rows X, Z, M, N of H (eq. 6) that the surge, heave, pitch and yaw equations use."""
MEAS = ("u", "w", "q", "r", "n_1", "n_2", "n_3", "n_4")
T4 = (1, 2, 3, 4)
GROUP_CHANNELS = ((0, 3), (1, 2))
"""Vehicle channels that see the mains (u, r) and the verticals (w, q)."""
GROUP_OF = (0, 0, 1, 1)
UNITS = {
    **{f"loss_smooth_{i}": "N" for i in T4},
    **{f"loss_smooth_std_{i}": "N" for i in T4},
    **{f"F_smooth_{i}": "N" for i in T4},
    **{f"F_smooth_std_{i}": "N" for i in T4},
    **{f"n_smooth_{i}": "rev/s" for i in T4},
    "b_X_smooth": "N", "b_Z_smooth": "N", "b_M_smooth": "N*m", "b_N_smooth": "N*m",
}
FORCE_SCALE_GRID = (1e-2, 1e-1, 1.0, 10.0)
"""Candidate factors on the default model-error densities ``SmootherNoise.q_force``."""
SCALE_Q_GRID = (1e-8, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2)
"""Candidate random-walk densities (1/s) of the thrust-proportional fraction c_i."""
LOSS_Q_GRID = (1e-7, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
"""Candidate loss process-noise densities q_Delta (N^2/s) for the likelihood search."""
TORQUE_Q_GRID = (1e-8, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
"""Candidate white shaft-torque noise densities (N^2 m^2 s)."""
TORQUE_BIAS_Q_GRID = (1e-8, 1e-6, 1e-4, 1e-2)
"""Candidate torque-bias random-walk densities (N^2 m^2 / s)."""
MIN_SPAN_S = 2.0
"""s; shorter logs have too few grid steps for the noise estimates."""
SIGNAL_TO_BAND = 3.0
"""A trusted loss's estimate rms is at least this many times its band's rms: with error e ~
band, the truth's rms is then >= 2 e, so the estimate beats half of it (docs/replay.md)."""
RESOLUTION = 0.05
"""A trusted loss has a band (rms std) of at most this fraction of the thruster's thrust."""
PRIOR_CONFLICT = 3.0
"""A constant unknown smoothed more than this many prior std from the file's value is a
prior-data conflict: the thruster is not trusted (harness draw 1003: dH_X1 at 7.9 std, the
mains' bands covering 16 % and 9 %)."""
NIS_MAX = 2.0
"""A channel whose mean normalized innovation squared exceeds this fails the consistency test."""
MIN_WEIGHT = 1e-9
"""Readings whose likelihood weight is below this are left out of the average."""
EDGE_INFLATION = 2.0
"""Band factor of an estimate whose likelihood optimum lies on the edge of its grid."""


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

    thrust_scale [-] of c_i (C_n error, loss proportional to thrust, column scale);
    torque_bias_Nm [N m] initial b_Q; gamma_rad [rad] and l_m [m] of each misalignment
    angle and offset of eqs. (7)-(8) around the file's values (0 and 0: the file's
    H_Delta is taken as exact).
    """

    thrust_scale: float = 0.2
    torque_bias_Nm: float = 0.1
    gamma_rad: float = 0.05
    l_m: float = 0.03


@dataclass
class Observability:
    """Per-thruster verdict on the loss estimate (see docs/replay.md, 'Verdict').

    prior_std_N, posterior_std_N (rms of the band over the log), estimate_rms_N [N]; the
    loss the shaft alone would resolve in 10 s if its model were exact [N]; the worst NIS of
    the thruster's channels; its q_Delta [N^2/s]; whether a likelihood optimum lay on a grid's
    top edge; the factor its band was widened by; trusted, the reasons when not, one note.
    """

    prior_std_N: list[float]
    posterior_std_N: list[float]
    estimate_rms_N: list[float]
    shaft_resolution_N: list[float]
    nis: list[float]
    q_loss: list[float]
    ml_edge: list[bool]
    band_inflation: list[float]
    trusted: list[bool]
    reasons: list[list[str]]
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
    log_likelihood: dict[str, dict[float, float]]
    input_issues: list[InputIssue] = field(default_factory=list)
    parameters: dict[str, tuple[float, float]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)

    def rmse_against(self, log: pd.DataFrame, vehicle: Vehicle, segment: np.ndarray,
                     t: np.ndarray, skip_s: float) -> dict[str, float]:
        """RMSE of loss_smooth_i against the loss truth (:func:`~auvlog.observers.inputs.
        loss_truth`) and of F_smooth_i against F_i, on rows ``skip_s`` after each segment start."""
        ok = segment >= 0
        ids, first = np.unique(segment[ok], return_index=True)
        t_ok = t[ok]
        settled = np.zeros(t.size, dtype=bool)
        settled[ok] = t_ok >= t_ok[first][np.searchsorted(ids, segment[ok])] + skip_s
        out: dict[str, float] = {}
        for i in T4:
            truths = {f"loss_smooth_{i}": loss_truth(log, vehicle, i)[0],
                      f"F_smooth_{i}": log[f"F_{i}"].to_numpy(dtype=float)
                      if f"F_{i}" in log.columns else None}
            for est, truth in truths.items():
                if truth is not None:
                    err = self.frame[est].to_numpy() - truth
                    ok = settled & np.isfinite(err)
                    if ok.any():
                        out[est] = float(np.sqrt(np.mean(err[ok] ** 2)))
        return out


# ----------------------------------------------------------------------------- kernels
@njit(cache=True)
def _rhs(x, A0, KS, LIM, lagged, v, theta, P, TH, HA, f, out):
    """Continuous model (4), (38), (41), (39) on the state; ``out`` (NX,). ``lagged``: the
    thrust-proportional deficit follows the lagged thrust l (39's tau) instead of g."""
    free_accel(x[0], v, x[1], x[2], x[3], theta, P, f)
    for a in range(NX):
        out[a] = 0.0
    for i in range(4):
        n = x[I_N + i]
        g = TH[C_N, i] * n * abs(n)
        # eqs. (38), (9): delivered thrust, file's C_n, deficit c g + Delta (or c l + Delta)
        F = g - x[I_C + i] * (x[I_L + i] if lagged else g) - x[I_D + i]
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
def _jacobian(x, A0, KS, LIM, lagged, v, theta, P, TH, HA, f, f2, J):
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
        base = x[I_L + i] if lagged else g
        F = g - x[I_C + i] * base - x[I_D + i]
        dF_dn = dg * (1.0 if lagged else 1.0 - x[I_C + i])
        for a in range(4):
            Ht = HA[H_ROWS[a], i] + x[I_H + 4 * a + i]
            J[a, I_N + i] = Ht * dF_dn / mass[a]
            J[a, I_D + i] = -Ht / mass[a]
            J[a, I_C + i] = -Ht * base / mass[a]
            if lagged:
                J[a, I_L + i] = -Ht * x[I_C + i] / mass[a]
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
def _propagate(Ph, Pc, nd, G, out):
    """out = Ph Pc Ph^T on the active states, for a transition whose rows nd.. are the
    identity (Ph (nd, na) holds the others); G = Ph Pc (nd, na). Cost nd na^2."""
    na = Pc.shape[0]
    for a in range(nd):
        for b in range(na):
            G[a, b] = 0.0
        for k in range(na):
            p = Ph[a, k]
            if p != 0.0:
                for b in range(na):
                    G[a, b] += p * Pc[k, b]
    for a in range(na):
        for b in range(na):
            out[a, b] = Pc[a, b]
    for a in range(nd):
        for b in range(a, nd):
            acc = 0.0
            for k in range(na):
                acc += G[a, k] * Ph[b, k]
            out[a, b] = acc
            out[b, a] = acc
        for b in range(nd, na):
            out[a, b] = G[a, b]
            out[b, a] = G[a, b]


@njit(cache=True)
def _transition(x, A0, KS, LIM, lagged, v, th, h, n_sub, Pm, TH, HA, act, nd, f, f2, J, Ph,
                term, tmp2, k1, k4, tmp, xp):
    """Predicted mean ``xp`` (RK4 sub-steps, inputs held) and Ph = exp(J h) on the active
    states ``act`` (series to 4th order; only its first nd rows, the active states with
    dynamics, differ from I, and those are what Ph (nd, na) holds)."""
    _jacobian(x, A0, KS, LIM, lagged, v, th, Pm, TH, HA, f, f2, J)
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
            _rhs(tmp, A0, KS, LIM, lagged, v, th, Pm, TH, HA, f, k1)
            wgt = 1.0 if stage in (0, 3) else 2.0
            step = hs if stage == 2 else 0.5 * hs
            for a in range(NX):
                k4[a] += wgt * k1[a]
                tmp[a] = xp[a] + step * k1[a]
        for a in range(NX):
            xp[a] += hs / 6.0 * k4[a]
    xp[I_ONE] = 1.0


@njit(cache=True, nogil=True)
def ekf_forward(x0, P0, act, nd, z, R, A0, KS, LIM, lagged, exo, h, n_sub, Qd, Pm, TH, HA,
                store, Xf, Xp, Pf, Phis, NU, S):
    """Forward EKF over ``z.shape[0]`` grid steps.

    The covariance lives on the active states ``act`` (sorted full indices; the first nd
    have dynamics, the measured states 0..7 are act[0..7]); the others are held exactly
    (zero variance, no noise) or feed nothing that is measured or reported. P0 (na, na),
    Qd (na,) the discrete process-noise diagonal (Q_c h) on them. z (m, 8) bin-mean
    measurements (NaN: none), R (m, 8) their variances, A0 (m, 4) the ESC's unclipped
    torque at n = 0 (N m) over the interval from step j to j+1 in A0[j], KS (4,) its speed
    gain, LIM (4,) its torque limit (0: none), exo (m, 2) [v, theta]. With ``store``: the
    filtered Xf (m, NX), predicted Xp (m, NX) means, Pf (m, na, na) and the transitions'
    dynamic rows Phis (m, nd, na) (Phis[j] maps step j-1 to j). NU, S (m, 8): innovations
    and their variances (NaN: no update).
    """
    m = z.shape[0]
    na = act.shape[0]
    x = x0.copy()
    Pc = P0.copy()
    Pn = np.empty((na, na))
    f = np.empty(5)
    f2 = np.empty(5)
    J = np.empty((NA, NX))
    Ph = np.zeros((max(nd, 1), na))
    term = np.empty((max(nd, 1), na))
    tmp2 = np.empty((max(nd, 1), na))
    G = np.empty((max(nd, 1), na))
    k1 = np.empty(NX)
    k4 = np.empty(NX)
    tmp = np.empty(NX)
    xp = np.empty(NX)
    row = np.empty(na)
    Kc = np.empty(na)
    for j in range(m):
        if j > 0:
            v = 0.5 * (exo[j - 1, 0] + exo[j, 0])
            th = 0.5 * (exo[j - 1, 1] + exo[j, 1])
            _transition(x, A0[j - 1], KS, LIM, lagged, v, th, h, n_sub, Pm, TH, HA, act, nd, f,
                        f2, J, Ph, term, tmp2, k1, k4, tmp, xp)
            # P- = Phi P Phi^T + Q
            _propagate(Ph, Pc, nd, G, Pn)
            for a in range(na):
                for b in range(na):
                    Pc[a, b] = Pn[a, b]
                Pc[a, a] += Qd[a]
            for a in range(NX):
                x[a] = xp[a]
            if store:
                Phis[j] = Ph[:nd]
        elif store:
            Phis[j] = 0.0
            for a in range(nd):
                Phis[j, a, a] = 1.0
        if store:
            Xp[j] = x
        # sequential scalar updates (R diagonal): K = P h / (h^T P h + r)
        for c in range(8):
            zc = z[j, c]
            NU[j, c] = math.nan
            S[j, c] = math.nan
            if not math.isfinite(zc):
                continue
            s = Pc[c, c] + R[j, c]
            nu = zc - x[c]
            NU[j, c] = nu
            S[j, c] = s
            for a in range(na):
                Kc[a] = Pc[a, c] / s
                row[a] = Pc[c, a]
            for a in range(na):
                x[act[a]] += Kc[a] * nu
            for a in range(na):
                for b in range(na):
                    Pc[a, b] -= Kc[a] * row[b]
        for a in range(na):
            for b in range(a + 1, na):
                sym = 0.5 * (Pc[a, b] + Pc[b, a])
                Pc[a, b] = sym
                Pc[b, a] = sym
        if store:
            Xf[j] = x
            Pf[j] = Pc


@njit(cache=True)
def _cholesky_solve(A, B, L, out):
    """out = A^-1 B for symmetric positive-definite A (n, n), B (n, n); L scratch."""
    n = A.shape[0]
    for j in range(n):
        acc = A[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(max(acc, 1e-300))
        for i in range(j + 1, n):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    for c in range(B.shape[1]):
        for i in range(n):
            acc = B[i, c]
            for k in range(i):
                acc -= L[i, k] * out[k, c]
            out[i, c] = acc / L[i, i]
        for i in range(n - 1, -1, -1):
            acc = out[i, c]
            for k in range(i + 1, n):
                acc -= L[k, i] * out[k, c]
            out[i, c] = acc / L[i, i]


@njit(cache=True, nogil=True)
def rts_backward(Xf, Xp, Pf, Phis, Qd, act, nd, Xs, Vs, Ps_keep, keep):
    """Rauch-Tung-Striebel backward pass on the EKF's linearization (active states).

    x_s,k = x_k + C_k (x_s,k+1 - x-_k+1), P_s,k = P_k + C_k (P_s,k+1 - P-_k+1) C_k^T,
    C_k = P_k Phi_k+1^T (P-_k+1)^-1, P-_k+1 = Phi_k+1 P_k Phi_k+1^T + Q, x-_k+1 the EKF's
    predicted mean Xp. The states outside ``act`` keep their filtered means (zero
    variance). Outputs the smoothed means Xs (m, NX), variances Vs (m, NX) and, where
    ``keep[k]``, the covariance block of the states [n_i, Delta_i, c_i, l_i] in Ps_keep
    (m, 4, 4, 4) (zero for an inactive one).
    """
    m = Xf.shape[0]
    na = act.shape[0]
    pos = np.full(NX, -1)
    for a in range(na):
        pos[act[a]] = a
    Ps = Pf[m - 1].copy()
    Pp = np.empty((na, na))
    G = np.empty((max(nd, 1), na))
    B = np.empty((na, na))
    CT = np.empty((na, na))
    L = np.zeros((na, na))
    D = np.empty((na, na))
    E = np.empty((na, na))
    dx = np.empty(na)
    for a in range(NX):
        Xs[m - 1, a] = Xf[m - 1, a]
    for k in range(m - 1, -1, -1):
        if k < m - 1:
            Ph = Phis[k + 1]
            Pk = Pf[k]
            _propagate(Ph, Pk, nd, G, Pp)
            for a in range(na):
                # a relative jitter keeps the Cholesky factor of a near-singular P- finite
                Pp[a, a] += Qd[a] + 1e-9 * Pp[a, a]
            # B = Phi P_k (= (P_k Phi^T)^T); C^T = Pp^-1 B
            for a in range(na):
                for b in range(na):
                    B[a, b] = G[a, b] if a < nd else Pk[a, b]
            _cholesky_solve(Pp, B, L, CT)
            # x_s,k = x_k + C (x_s,k+1 - x-_k+1)
            for a in range(NX):
                Xs[k, a] = Xf[k, a]
            for a in range(na):
                dx[a] = Xs[k + 1, act[a]] - Xp[k + 1, act[a]]
            for a in range(na):
                acc = 0.0
                for c in range(na):
                    acc += CT[c, a] * dx[c]
                Xs[k, act[a]] += acc
            # P_s,k = P_k + C (P_s,k+1 - Pp) C^T
            for a in range(na):
                for b in range(na):
                    D[a, b] = Ps[a, b] - Pp[a, b]
            for a in range(na):
                for b in range(na):
                    E[a, b] = 0.0
                for c in range(na):
                    q = CT[c, a]
                    if q != 0.0:
                        for b in range(na):
                            E[a, b] += q * D[c, b]
            for a in range(na):
                for b in range(a, na):
                    acc = 0.0
                    for c in range(na):
                        acc += E[a, c] * CT[c, b]
                    Ps[a, b] = Pk[a, b] + acc
                    Ps[b, a] = Ps[a, b]
        for a in range(NX):
            Vs[k, a] = 0.0
        for a in range(na):
            Vs[k, act[a]] = Ps[a, a]
        if keep[k]:
            for i in range(4):
                for a in range(4):
                    pa = pos[(I_N + i, I_D + i, I_C + i, I_L + i)[a]]
                    for b in range(4):
                        pb = pos[(I_N + i, I_D + i, I_C + i, I_L + i)[b]]
                        Ps_keep[k, i, a, b] = Ps[pa, pb] if pa >= 0 and pb >= 0 else 0.0


@njit(cache=True)
def shaft_loglik(z, R, A0, ks, lim, c_n, k1, kn, jm, seg, h, n_sub, q_t, q_b, P0_b):
    """Log-likelihood of one shaft's bin means ``z`` under the shaft-only filter.

    State [n, b_Q]: 2 pi J_m dn/dt = clip(A0 - k_s n, +-lim) + b_Q - K_1 n|n| - 2 pi K_n n
    (eq. 41 with the loss torque K_2 Delta inside the bias), white torque noise q_t
    (N^2 m^2 s), bias walk q_b (N^2 m^2/s). Restarts at each new segment ``seg``.
    """
    den = TWO_PI * jm
    ll = 0.0
    n = 0.0
    b = 0.0
    p00 = p01 = p11 = 0.0
    started = False
    hs = h / n_sub
    for j in range(z.shape[0]):
        if not started or seg[j] != seg[j - 1]:
            started = math.isfinite(z[j])
            if not started:
                continue
            n, b = z[j], 0.0
            p00, p01, p11 = R[j] + 0.01, 0.0, P0_b
            continue
        a0 = A0[j - 1]
        # mean: RK4 sub-steps; slope for Phi at the start of the interval
        Q = a0 - ks * n
        clipped = lim > 0.0 and abs(Q) >= lim
        a = ((0.0 if clipped else -ks) - 2.0 * k1 * abs(n) - TWO_PI * kn) / den
        for _ in range(n_sub):
            y = n
            kk = 0.0
            for stage in range(4):
                Qs = a0 - ks * y
                if lim > 0.0:
                    Qs = min(max(Qs, -lim), lim)
                d = (Qs + b - k1 * y * abs(y) - TWO_PI * kn * y) / den
                if stage == 0:
                    kk += d
                    y = n + 0.5 * hs * d
                elif stage == 1:
                    kk += 2.0 * d
                    y = n + 0.5 * hs * d
                elif stage == 2:
                    kk += 2.0 * d
                    y = n + hs * d
                else:
                    kk += d
            n += hs / 6.0 * kk
        # Phi = exp([[a, 1/den], [0, 0]] h)
        e = math.exp(a * h)
        g = (e - 1.0) / (a * den) if a != 0.0 else h / den
        q00 = p00 * e * e + 2.0 * p01 * e * g + p11 * g * g + q_t / den**2 * h
        q01 = p01 * e + p11 * g
        q11 = p11 + q_b * h
        p00, p01, p11 = q00, q01, q11
        if math.isfinite(z[j]):
            s = p00 + R[j]
            nu = z[j] - n
            ll += -0.5 * (math.log(TWO_PI * s) + nu * nu / s)
            k0 = p00 / s
            kb = p01 / s
            n += k0 * nu
            b += kb * nu
            p00, p01, p11 = p00 - k0 * p00, p01 - k0 * p01, p11 - kb * p01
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


def _esc_inputs(frame: pd.DataFrame, vehicle: Vehicle, esc: str,
                q_m: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, str]:
    """Per-row torque input A0 (N m), per-thruster speed gain KS and torque limit LIM.

    "continuous": the ESC's motor law on the state speed, Q_m = clip(A0 - KS n, +-LIM),
    A0 = K_1e n_r|n_r| + 2 pi K_ne n_r + k_speed n_r (the ESC's constants, logged T_pd);
    "digital": Q_m per row at the logged speed, held (A0 = Q_m, KS = 0, no limit), from
    the motor law or the motor constants; "auto": continuous when T_pd is logged.
    """
    if esc == "auto":
        esc = "continuous" if not missing(frame, [f"T_pd_{i}" for i in T4]) else "digital"
    if esc == "digital":
        Q, source, _ = motor_torque_rows(frame, vehicle, q_m)
        return Q, np.zeros(4), np.zeros(4), source, esc
    if esc != "continuous":
        raise ValueError(f"esc must be 'auto', 'digital' or 'continuous', got {esc!r}")
    miss = missing(frame, [f"T_pd_{i}" for i in T4])
    if miss:
        raise MissingChannelError(
            f"missing channels {', '.join(miss)}: the smoother's continuous ESC model needs "
            "the commanded thrusts T_pd_1..T_pd_4 (use esc='digital' with current/voltage)",
            field=miss[0])
    TH = esc_arrays(vehicle).TH
    T = frame[[f"T_pd_{i}" for i in T4]].to_numpy(dtype=float)
    n_r = np.sign(T) * np.sqrt(np.abs(T) / TH[C_N])
    A0 = TH[K_1] * n_r * np.abs(n_r) + TWO_PI * TH[K_N] * n_r + TH[K_SPEED] * n_r
    return (A0, TH[K_SPEED].copy(), TH[TORQUE_LIMIT].copy(),
            "motor law from T_pd (the ESC's speed loop on the state speed, saturated)", esc)


def _make_grid(frame: pd.DataFrame, t: np.ndarray, A_rows: np.ndarray, h: float,
               max_gap_s: float, used: list[bool], r_min: np.ndarray) -> _Grid:
    """Bin the log onto the grid; measurement variances are the white-noise floor of each
    channel's bin means (at least ``r_min``); channels not ``used`` stay NaN."""
    seg_rows = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])
    ts, zs, As, es, ss = [], [], [], [], []
    data = {name: frame[name].to_numpy(dtype=float) for name in (*MEAS, "v", "theta")
            if name in frame.columns}
    for s, (a, b) in enumerate(_runs(seg_rows)):
        m = slice(a, b)
        tt = t[m]
        nb = math.floor((tt[-1] - tt[0]) / h) + 1
        idx = np.minimum(((tt - tt[0]) / h).astype(np.int64), nb - 1)
        z = np.full((nb, 8), np.nan)
        for c, name in enumerate(MEAS):
            if used[c]:
                z[:, c] = _bin_means(idx, data[name][m], nb)[0]
        # torque inputs: row k's Q_m acts over (t_k, t_k+1]; the transition from bin centre
        # j to j+1 integrates the rows in [c_j, c_j+1), i.e. bins shifted by h/2, so that
        # their mean is the zero-order-hold average
        idx_in = np.clip(np.floor((tt - tt[0]) / h - 0.5).astype(np.int64), 0, nb - 1)
        A = np.empty((nb, 4))
        for i in range(4):
            A[:, i] = _ffill(_bin_means(idx_in, A_rows[m, i], nb)[0])
        exo = np.empty((nb, 2))
        for c, name in enumerate(("v", "theta")):
            if name in data:
                exo[:, c] = _ffill(_bin_means(idx, data[name][m], nb)[0])
            else:
                exo[:, c] = 0.0
        ts.append(tt[0] + (np.arange(nb) + 0.5) * h)
        zs.append(z)
        As.append(A)
        es.append(exo)
        ss.append(np.full(nb, s))
    Z = np.vstack(zs)
    Rm = np.full_like(Z, np.nan)
    for c in range(8):
        if used[c]:
            Rm[:, c] = max(noise_floor(Z[:, c]), r_min[c])
    return _Grid(np.concatenate(ts), Z, Rm, np.vstack(As), np.vstack(es), np.concatenate(ss))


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
             TH: np.ndarray, cov_dH: np.ndarray, wrench_bias: bool) -> tuple[np.ndarray,
                                                                       np.ndarray]:
    """Start on the first measurement; Delta at its stationary spread, c, b_Q, dH at their
    priors; wrench bias 0 (+-1) when switched on."""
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


def _active(P0: np.ndarray, Qd: np.ndarray, lagged: bool) -> np.ndarray:
    """Full indices of the states the covariance is kept for: those with a prior variance
    or process noise, less the lagged thrusts l_i when the reading does not use them (they
    then feed nothing measured or reported). Sorted: the dynamic ones (< NA) come first."""
    on = (np.diag(P0) > 0.0) | (Qd > 0.0)
    on[:8] = True
    if not lagged:
        on[I_L:I_L + 4] = False
    return np.flatnonzero(on)


def _forward(grid: _Grid, sl: slice, noise: SmootherNoise, md: _Model,
             store: bool) -> tuple[Any, ...]:
    """Forward EKF over grid slice ``sl``: Xf, Xp, Pf, Phis, NU, S, Qd (on the active states),
    act, nd (see :func:`ekf_forward`)."""
    z, R = np.ascontiguousarray(grid.z[sl]), np.ascontiguousarray(grid.R[sl])
    m = z.shape[0]
    first = int(np.argmax(np.isfinite(z).any(axis=1)))
    x0, P0 = _initial(z[first], R[first], noise, md.prior, md.TH, md.cov_dH, md.wrench_bias)
    Qd = _qd(noise, md.P, md.TH, md.h)
    act = _active(P0, Qd, md.lagged)
    na, nd = act.size, int(np.sum(act < NA))
    k = m if store else 1
    Xf, Xp = np.empty((k, NX)), np.empty((k, NX))
    Pf = np.empty((k, na, na))
    Phis = np.empty((k, nd, na))
    NU = np.empty((m, 8))
    S = np.empty((m, 8))
    Qa = np.ascontiguousarray(Qd[act])
    ekf_forward(x0, np.ascontiguousarray(P0[np.ix_(act, act)]), act, nd, z, R,
                np.ascontiguousarray(grid.A[sl]), md.KS, md.LIM, md.lagged,
                np.ascontiguousarray(grid.exo[sl]), md.h, md.n_sub, Qa, md.P, md.TH, md.HA,
                store, Xf, Xp, Pf, Phis, NU, S)
    return Xf, Xp, Pf, Phis, NU, S, Qa, act, nd


def _channel_loglik(NU: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Innovation log-likelihood per measured channel (8,)."""
    with np.errstate(invalid="ignore"):
        terms = -0.5 * (np.log(TWO_PI * S) + NU**2 / S)
    return np.nansum(terms, axis=0)


def _runs(seg: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of equal values of a nondecreasing ``seg``, in order (O(n))."""
    cut = (np.flatnonzero(np.diff(seg)) + 1).tolist()
    return list(zip([0, *cut], [*cut, seg.size], strict=True))


def _windows(seg: np.ndarray, win: int, overlap: int) -> list[tuple[int, int, int, int]]:
    """(start, stop, keep_from, keep_to) grid-index windows within each segment."""
    out = []
    for a, b in _runs(seg):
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


def _group_search(grid: _Grid, win: tuple[int, int, int, int], noise: SmootherNoise,
                  md: _Model, name: str, values: tuple[float, ...],
                  used: list[bool]) -> tuple[tuple[float, ...], list[bool],
                                             dict[str, dict[float, float]]]:
    """Maximum likelihood of the noise field ``name`` over ``values``, per thruster group.

    One forward pass per value (the same value for all four thrusters); the mains take
    the value that maximizes the innovation likelihood of the u and r channels, the
    verticals that of w and q (:data:`GROUP_CHANNELS`).
    """
    a, b, _, _ = win

    def loglik_at(q: float) -> np.ndarray:
        trial = SmootherNoise(**{**noise.__dict__, name: (float(q),) * 4})
        return _channel_loglik(*_forward(grid, slice(a, b), trial, md, False)[4:6])

    per = dict(zip(map(float, values), _map(loglik_at, list(values)), strict=True))
    best: list[float] = []
    edges: list[bool] = []
    lls: dict[str, dict[float, float]] = {}
    for g, chans in enumerate(GROUP_CHANNELS):
        ll = {q: float(sum(v[c] for c in chans)) for q, v in per.items()}
        lls[f"{name}_" + ("mains" if g == 0 else "verticals")] = ll
        q, edge = _pick(ll) if any(used[c] for c in chans) else (getattr(noise, name)[2 * g],
                                                                  False)
        best += [q, q]
        edges += [edge, edge]
    return tuple(best), edges, lls


def _pick(ll: dict[float, float]) -> tuple[float, bool]:
    """Maximum-likelihood grid value and whether it lies on the grid's upper edge.

    The lowest value of each grid is a process negligible over any log (no variation), a
    model the family contains, so an optimum there is no misfit; an optimum at the top
    means the data ask for more variation than the grid allows.
    """
    keys = sorted(ll)
    best = max(keys, key=lambda q: ll[q])
    return best, len(keys) > 1 and best == keys[-1]


# ----------------------------------------------------------------------------- public
def required_channels(frame: pd.DataFrame) -> None:
    """Raise :class:`MissingChannelError` when the smoother cannot run on ``frame``.

    It needs t, the shaft speeds n_1..n_4 and a Q_m source (T_pd_i, or I_i / V_i: checked
    by :func:`auvlog.observers.inputs.gain_inputs`); u, w, q, r are used when present.
    """
    miss = missing(frame, ["t", *(f"n_{i}" for i in T4)])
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
    prior: SmootherPrior | None = None,
    q_loss_grid: tuple[float, ...] | None = LOSS_Q_GRID,
    scale_grid: tuple[float, ...] | None = SCALE_Q_GRID,
    force_grid: tuple[float, ...] | None = FORCE_SCALE_GRID,
    torque_grid: tuple[tuple[float, ...], tuple[float, ...]] | None = (TORQUE_Q_GRID,
                                                                      TORQUE_BIAS_Q_GRID),
    window_s: float = 600.0,
    overlap_s: float = 60.0,
    use: tuple[str, ...] = MEAS,
    wrench_bias: bool = False,
    esc: str = "auto",
    q_m: str = "auto",
    skip_s: float = 10.0,
) -> SmootherResult:
    """Smooth the thrust loss over a whole log (forward EKF + RTS), with a verdict.

    Parameters
    ----------
    frame : canonical log with t, n_i, T_pd_i (or I_i / V_i) and some of u, w, q, r (SI).
    vehicle : nominal model (4), thruster constants (38)-(41), tau_i of (39), the ESC's
        constants (``[esc]``), k_speed and torque limit.
    h : [s] grid step (bins of the log); 0.1 s resolves the ~0.2 s shaft lag.
    allocation : "vehicle" (H_Delta of the file's [misalignment], eqs. 7-8) or "nominal"
        (H, eq. 6); either way dH carries the error of that choice (``prior``).
    max_gap_s : [s] longer gaps split the log into independent segments.
    noise : process/measurement noise; measurement variances come from the data unless
        given (finite ``noise.r``); by likelihood: q_torque / q_torque_bias over
        ``torque_grid``, the model error q_force over ``force_grid`` (factors on
        ``noise.q_force``), q_loss over ``q_loss_grid`` and q_scale over ``scale_grid``
        (a grid of None keeps ``noise``'s value).
    prior : prior std of c_i, b_Q, and of the misalignment behind dH (0 and 0: the file's
        allocation is exact and only one allocation reading is smoothed).
    window_s, overlap_s : [s] long segments are smoothed in overlapping windows (memory).
    use : measured channels the filter may use (for observability studies).
    esc : "auto" (continuous when T_pd is logged), "continuous" (the ESC's saturated speed
        loop on the state speed) or "digital" (Q_m per row at the logged speed, held: from
        the motor law or, with ``q_m``, the motor constants and I / V).
    q_m : Q_m source for the digital ESC: "auto", "motor-law", "motor-constants".
    wrench_bias : add random-walk wrench-bias states b (currents, model error). They absorb
        the constant part of the loss as well; off by default, as in the paper's model (4).
    skip_s : [s] start of each segment left out of the verdict's statistics.
    """
    required_channels(frame)
    if allocation not in ("vehicle", "nominal"):
        raise ValueError(f"allocation must be 'vehicle' or 'nominal', got {allocation!r}")
    t = frame["t"].to_numpy(dtype=float)
    check_time(t)
    if t[-1] - t[0] < MIN_SPAN_S:
        raise LogFormatError(f"the log spans {t[-1] - t[0]:.3g} s; the smoother needs at least "
                             f"{MIN_SPAN_S:g} s", field="t")
    prior = prior or SmootherPrior()
    arrays = pack(vehicle, misalignment=(allocation == "vehicle"), loss=False)
    P, TH = arrays.P, arrays.TH
    issues = check_inputs(frame, vehicle)
    bad_n = {f"n_{i}" for iss in issues for i in iss.thrusters if iss.channel == f"n_{i}"}
    used = [name in frame.columns and name in use and name not in bad_n for name in MEAS]
    noise = SmootherNoise(**(noise.__dict__ if noise else {}))
    A_rows, KS, LIM, q_m_source, esc = _esc_inputs(frame, vehicle, esc, q_m)
    r_min = np.array([(1e-4 if c.startswith("n_") else 1e-5) ** 2 for c in MEAS])
    grid = _make_grid(frame, t, A_rows, h, max_gap_s, used, r_min)
    if all(math.isfinite(r) for r, u in zip(noise.r, used, strict=True) if u):
        grid.R[:, :] = np.where(used, noise.r, np.nan)
    noise.r = tuple(float(grid.R[0, c]) if used[c] else math.nan for c in range(8))
    cov_dH = allocation_prior(vehicle, prior)
    cov_dH += np.eye(16) * 1e-12 * max(1.0, float(np.max(np.diag(cov_dH))))
    if prior.gamma_rad == 0.0 and prior.l_m == 0.0:
        cov_dH[:] = 0.0
    # the main pass estimates the surge and yaw rows of dH; the heave and pitch rows, where
    # the estimate absorbed the verticals' loss dynamics on development logs, stay at the
    # file's values (their effect is measured below)
    cov_main = cov_dH.copy()
    rows_zm = np.r_[4:12]
    cov_main[rows_zm, :] = 0.0
    cov_main[:, rows_zm] = 0.0
    md = _Model(P, TH, np.ascontiguousarray(arrays.HD), KS, LIM, cov_main, prior, wrench_bias,
                h, max(1, math.ceil(h / 0.025)))
    if not wrench_bias:
        noise.q_bias = 0.0
    win = max(10, round(window_s / h))
    ovl = min(win // 2, round(overlap_s / h))
    wins = _windows(grid.seg, win, ovl)

    loglik: dict[str, dict[float, float]] = {}
    edges = [False] * 4
    if torque_grid:
        # each shaft alone: white torque noise and torque-bias walk by maximum likelihood
        qt, qb = list(noise.q_torque), list(noise.q_torque_bias)
        for i in range(4):
            c = 4 + i
            if not used[c]:
                continue
            lls = {(a, b): shaft_loglik(grid.z[:, c], grid.R[:, c], grid.A[:, i], KS[i],
                                        LIM[i], TH[C_N, i], TH[K_1, i], TH[K_N, i],
                                        TH[J_M, i], grid.seg, h, md.n_sub, a, b,
                                        prior.torque_bias_Nm**2)
                   for a in torque_grid[0] for b in torque_grid[1]}
            qt[i], qb[i] = max(lls, key=lambda k: lls[k])
            ll_t = {a: max(lls[(a, b)] for b in torque_grid[1]) for a in torque_grid[0]}
            loglik[f"q_torque_{i + 1}"] = ll_t
            edges[i] = _pick(ll_t)[1]
        noise.q_torque, noise.q_torque_bias = tuple(qt), tuple(qb)
    if force_grid:
        # the model-error density of each of (4)'s equations from its own channel
        base = noise.q_force

        def ll_force(k: float) -> np.ndarray:
            trial = SmootherNoise(**{**noise.__dict__,
                                     "q_force": tuple(float(k) * q for q in base)})
            return _channel_loglik(*_forward(grid, slice(*wins[0][:2]), trial, md, False)[4:6])

        per = dict(zip(map(float, force_grid), _map(ll_force, list(force_grid)), strict=True))
        qf = list(base)
        for c, name in enumerate(("X", "Z", "M", "N")):
            if used[c]:
                ll = {k: float(v[c]) for k, v in per.items()}
                loglik[f"q_force_{name}"] = ll
                k, edge = _pick(ll)
                qf[c] = k * base[c]
                for i in (0, 1) if c in GROUP_CHANNELS[0] else (2, 3):
                    edges[i] = edges[i] or edge
        noise.q_force = tuple(qf)
    if q_loss_grid:
        # maximum likelihood of the innovations (forward pass, first window), the mains
        # from the u and r channels, the verticals from w and q: the loss noise, then the
        # walk of the thrust-proportional fraction at that loss noise
        for name, values in (("q_loss", q_loss_grid), ("q_scale", scale_grid or ())):
            if values:
                best, edge, lls = _group_search(grid, wins[0], noise, md, name, values, used)
                setattr(noise, name, best)
                loglik.update(lls)
                edges = [e or x for e, x in zip(edges, edge, strict=True)]

    # readings of the model, averaged by their marginal likelihoods (the forward innovations,
    # in which the priors of c, dH, b_Q are integrated: the Occam factor): the deficit's
    # thrust-proportional part instantaneous (a C_n or column-scale error) or through (39)'s
    # lag (a loss), the surge and yaw rows of dH estimated or the file's allocation exact
    readings = {"instant": md, "lagged": dataclasses.replace(md, lagged=True)}
    if np.any(cov_dH):
        readings["file allocation"] = dataclasses.replace(md, cov_dH=0 * cov_dH)
    lls = dict(zip(readings, _map(lambda r: _loglik_windows(grid, wins, noise, r),
                                  list(readings.values())), strict=True))
    top = max(lls.values())
    wts = {k: math.exp(v - top) for k, v in lls.items()}
    # a reading of negligible weight changes the mean and band by < MIN_WEIGHT x its move:
    # it is not smoothed
    wts = {k: w for k, w in wts.items() if w >= MIN_WEIGHT}
    wts = {k: w / sum(wts.values()) for k, w in wts.items()}
    best = max(wts, key=wts.get)
    models = {k: readings[k] for k in wts}
    if np.any(cov_dH):
        # sensitivity to the heave and pitch rows of dH, held at the file's values above (on
        # development logs their estimate absorbed the verticals' loss dynamics): the best
        # reading estimating them too; the move enters the band
        models["sensitivity"] = dataclasses.replace(readings[best], cov_dH=cov_dH)
    runs = dict(zip(models, _map(lambda r: _smooth_windows(grid, wins, noise, r),
                                 list(models.values())), strict=True))
    r2 = runs.pop("sensitivity", None)
    parts = {k: _deficit(r[0], r[2], TH, readings[k].lagged) for k, r in runs.items()}
    D = sum(w * parts[k][0] for k, w in wts.items())
    F = sum(w * parts[k][1] for k, w in wts.items())
    sD = np.sqrt(sum(w * (parts[k][2] ** 2 + (parts[k][0] - D) ** 2) for k, w in wts.items()))
    sF = np.sqrt(sum(w * (parts[k][3] ** 2 + (parts[k][1] - F) ** 2) for k, w in wts.items()))
    Xs, Vs, _, NUa, Sa = runs[best]
    if r2 is not None:
        move = np.abs(parts[best][0] - _deficit(r2[0], r2[2], TH, readings[best].lagged)[0])
        sD = np.hypot(sD, move)
        sF = np.hypot(sF, move)
    m = grid.t.size
    settled = np.ones(m, dtype=bool)
    for a, b in _runs(grid.seg):
        settled[a:b] = grid.t[a:b] >= grid.t[a] + skip_s
    # prior-data conflict: how many prior std the constant unknowns of each thruster's column
    # (c_i, the estimated entries of dH) sit from the file's values (rms over the log)
    sd = np.r_[np.full(4, prior.thrust_scale), np.sqrt(np.diag(readings[best].cov_dH))]
    conflict = []
    sel = settled if settled.any() else np.ones(m, dtype=bool)
    for i in range(4):
        js = [(I_C + i, sd[i])] + [(I_H + 4 * a + i, sd[4 + 4 * a + i]) for a in range(4)]
        z = {j: float(np.sqrt(np.mean(Xs[sel, j] ** 2))) / s for j, s in js if s > 0.0}
        conflict.append(max(z.items(), key=lambda kv: kv[1]) if z else (I_C + i, 0.0))
    # the thrusters of a group share the vehicle channels that split their thrust: a conflict
    # in one column leaves the other's share unexplained too
    conflict = [max((conflict[k] for k in range(4) if GROUP_OF[k] == GROUP_OF[i]),
                    key=lambda jk: jk[1]) for i in range(4)]
    obs = _verdict(grid, D, sD, F, NUa, Sa, settled, noise, prior, TH, used, edges, issues,
                   conflict)
    g = F + D  # C_n n|n| (eq. 38)
    for i in range(4):
        sD[:, i] *= obs.band_inflation[i]
        sF[:, i] *= obs.band_inflation[i]
        if not obs.trusted[i]:
            # not identified: report the prior's mean (no deficit, F = C_n n|n|) with a band
            # that covers the prior std of c_i g + Delta_i and the data's reading, |D| + band
            pr = np.hypot(prior.thrust_scale * g[:, i], math.sqrt(noise.q_loss[i]
                                                                   * TH[TAU, i] / 2.0))
            sD[:, i] = np.maximum(pr, np.abs(D[:, i]) + sD[:, i])
            sF[:, i] = np.maximum(pr, np.abs(D[:, i]) + sF[:, i])
            D[:, i] = 0.0
            F[:, i] = g[:, i]

    # back onto the log's rows: linear interpolation within each segment
    spans = list(zip(_runs(np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])),
                     _runs(grid.seg), strict=True))
    cols: dict[str, np.ndarray] = {"t": t}

    def rows(y: np.ndarray) -> np.ndarray:
        out = np.empty(t.size)
        for (a, b), (ga, gb) in spans:
            out[a:b] = np.interp(t[a:b], grid.t[ga:gb], y[ga:gb])
        return out

    for i in range(4):
        cols[f"loss_smooth_{i + 1}"] = rows(D[:, i])
        cols[f"loss_smooth_std_{i + 1}"] = rows(sD[:, i])
        cols[f"F_smooth_{i + 1}"] = rows(F[:, i])
        cols[f"F_smooth_std_{i + 1}"] = rows(sF[:, i])
        cols[f"n_smooth_{i + 1}"] = rows(Xs[:, I_N + i])
    for j, name in enumerate(("b_X", "b_Z", "b_M", "b_N")):
        cols[f"{name}_smooth"] = rows(Xs[:, I_B + j])
    # the constant unknowns, smoothed (mean, std) at the end of the last window
    names = {**{f"c_{i}": I_C + i - 1 for i in T4}, **{f"b_Q_{i}": I_Q + i - 1 for i in T4},
             **{f"dH_{r}{i}": I_H + 4 * a + i - 1 for a, r in enumerate("XZMN") for i in T4}}
    parameters = {k: (float(Xs[-1, j]), float(math.sqrt(max(Vs[-1, j], 0.0))))
                  for k, j in names.items()}
    warnings = [str(iss) for iss in issues]
    warnings += [f"smoother: {n}" for n, ok in zip(obs.notes, obs.trusted, strict=True)
                 if not ok]
    settings = {"h_s": h, "allocation": allocation, "q_loss": list(noise.q_loss),
                "q_torque": list(noise.q_torque), "q_torque_bias": list(noise.q_torque_bias),
                "wrench_bias": wrench_bias, "esc": esc, "q_m_source": q_m_source,
                "prior": dict(prior.__dict__), "windows": len(wins),
                "readings": {k: round(w, 4) for k, w in wts.items()},
                "channels": [c for c, u in zip(MEAS, used, strict=True) if u],
                "estimand": "thrust deficit vs the vehicle file's C_n (eq. 38): "
                            "C_n n|n| - F_i"}
    return SmootherResult(frame=pd.DataFrame(cols),
                          units={c: UNITS[c] for c in cols if c != "t"}, noise=noise,
                          observability=obs, log_likelihood=loglik, input_issues=issues,
                          parameters=parameters, warnings=warnings, settings=settings)


def _map(fn: Any, items: list[Any]) -> list[Any]:
    """``[fn(x) for x in items]`` on up to cpu_count threads (the compiled passes release
    the GIL)."""
    workers = min(len(items), os.cpu_count() or 1)
    if workers <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(fn, items))


def _loglik_windows(grid: _Grid, wins: list[tuple[int, int, int, int]], noise: SmootherNoise,
                    md: _Model) -> float:
    """Innovation log-likelihood of a reading over the kept part of every window."""
    total = 0.0
    for a, b, ka, kb in wins:
        NU, S = _forward(grid, slice(a, b), noise, md, False)[4:6]
        total += float(np.sum(_channel_loglik(NU[ka - a:kb - a], S[ka - a:kb - a])))
    return total


def _smooth_windows(grid: _Grid, wins: list[tuple[int, int, int, int]], noise: SmootherNoise,
                    md: _Model) -> tuple[np.ndarray, ...]:
    """Forward EKF + RTS over each window; smoothed means Xs (m, NX), variances Vs, the
    [n_i, Delta_i, c_i, l_i] covariance blocks Pk (m, 4, 4, 4), innovations NU and S."""
    m = grid.t.size
    Xs = np.empty((m, NX))
    Vs = np.empty((m, NX))
    Pk = np.zeros((m, 4, 4, 4))
    NUa = np.full((m, 8), np.nan)
    Sa = np.full((m, 8), np.nan)
    for a, b, ka, kb in wins:
        Xf, Xp, Pf, Phis, NU, S, Qd, act, nd = _forward(grid, slice(a, b), noise, md, True)
        xs = np.empty_like(Xf)
        vs = np.empty_like(Xf)
        pk = np.zeros((b - a, 4, 4, 4))
        keep = np.zeros(b - a, dtype=np.bool_)
        keep[ka - a:kb - a] = True
        rts_backward(Xf, Xp, Pf, Phis, Qd, act, nd, xs, vs, pk, keep)
        Xs[ka:kb], Vs[ka:kb], Pk[ka:kb] = xs[ka - a:kb - a], vs[ka - a:kb - a], pk[ka - a:kb - a]
        NUa[ka:kb], Sa[ka:kb] = NU[ka - a:kb - a], S[ka - a:kb - a]
    return Xs, Vs, Pk, NUa, Sa


def _deficit(Xs: np.ndarray, Pk: np.ndarray, TH: np.ndarray,
             lagged: bool) -> tuple[np.ndarray, ...]:
    """Loss (deficit) D and delivered thrust F on the grid with their std, from the block of
    [n_i, Delta_i, c_i, l_i]: D = c b + Delta, F = C_n n|n| - D (eq. 38), b = C_n n|n| or,
    ``lagged``, the lagged thrust l."""
    m = Xs.shape[0]
    Cn = TH[C_N]
    D = np.empty((m, 4))
    F = np.empty((m, 4))
    sD = np.empty((m, 4))
    sF = np.empty((m, 4))
    one, zero = np.ones(m), np.zeros(m)
    for i in range(4):
        n, d, c, ell = Xs[:, I_N + i], Xs[:, I_D + i], Xs[:, I_C + i], Xs[:, I_L + i]
        g = Cn[i] * n * np.abs(n)
        dg = 2 * Cn[i] * np.abs(n)
        b = ell if lagged else g
        D[:, i] = c * b + d
        F[:, i] = g - D[:, i]
        # gradients with respect to [n, Delta, c, l]
        gD = np.stack([zero if lagged else dg * c, one, b, c if lagged else zero], axis=1)
        gF = np.stack([dg - gD[:, 0], -one, -b, -gD[:, 3]], axis=1)
        sD[:, i] = np.sqrt(np.maximum(np.einsum("ka,kab,kb->k", gD, Pk[:, i], gD), 0.0))
        sF[:, i] = np.sqrt(np.maximum(np.einsum("ka,kab,kb->k", gF, Pk[:, i], gF), 0.0))
    return D, F, sD, sF


def _verdict(grid: _Grid, D: np.ndarray, sD: np.ndarray, F: np.ndarray, NU: np.ndarray,
             S: np.ndarray, settled: np.ndarray, noise: SmootherNoise, prior: SmootherPrior,
             TH: np.ndarray, used: list[bool], edges: list[bool],
             issues: list[InputIssue], conflict: list[tuple[int, float]]) -> Observability:
    """Per-thruster verdict: trusted only when every test passes (docs/replay.md).

    - inputs: no channel of the thruster (or of the vehicle) fails :func:`check_inputs`;
    - prior consistency: no c_k nor estimated entry of column k of dH, k in its group
      (mains or verticals, which share the channels that split their thrust), lies more
      than :data:`PRIOR_CONFLICT` prior std from the file's value (``conflict``: the worst
      (state index, distance) per thruster); the linearized band cannot hold a bilinear
      model pulled that far (c_i and a column's scale trade against each other);
    - likelihood: neither its q_Delta nor its shaft's q_torque lies on a grid edge;
    - consistency: on each channel that sees it (mains u, r, n_i; verticals w, q, n_i) the
      mean normalized innovation squared NIS = mean(nu^2 / s) is at most :data:`NIS_MAX`;
    - resolution: the estimate's rms is at least :data:`SIGNAL_TO_BAND` x the band's rms
      (resolved from zero, so its error is well below the truth's size), the band below
      0.8 x the prior std sqrt((sigma_c rms(C_n n|n|))^2 + q_Delta tau / 2) (the data made
      it narrow) and at most RESOLUTION x the rms thrust.

    A thruster not trusted reports the prior's mean (no deficit) in ``smooth``.

    A failed NIS widens the band by sqrt(NIS), a grid edge by :data:`EDGE_INFLATION`.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        e2 = NU**2 / S
    ok = settled[:, None] & np.isfinite(e2)
    nis_c = np.array([float(np.mean(e2[ok[:, c], c])) if ok[:, c].any() else math.nan
                      for c in range(8)])
    sig_n = np.array([math.sqrt(float(np.median(grid.R[:, 4 + i]))) if used[4 + i] else math.nan
                      for i in range(4)])
    rate = 1.0 / float(np.median(np.diff(grid.t))) if grid.t.size > 1 else 1.0
    out = Observability([], [], [], [], [], [], [], [], [], [], [])
    for i in range(4):
        g = F[settled, i] + D[settled, i]  # C_n n|n| (eq. 38)
        pr = math.sqrt((prior.thrust_scale * float(np.sqrt(np.mean(g**2)))) ** 2
                       + noise.q_loss[i] * TH[TAU, i] / 2.0) if g.size else math.nan
        po = float(np.sqrt(np.mean(sD[settled, i] ** 2))) if settled.any() else math.nan
        rms = float(np.sqrt(np.mean(D[settled, i] ** 2))) if settled.any() else math.nan
        chans = [c for c in (*GROUP_CHANNELS[GROUP_OF[i]], 4 + i) if math.isfinite(nis_c[c])]
        nis = max((nis_c[c] for c in chans), default=math.nan)
        # the loss the shaft alone resolves in 10 s, if the shaft model were exact:
        # steady dn/dDelta = -K_2 / (k_speed + 2 K_1 |n| + 2 pi K_n)
        s_n = TH[K_2, i] / (TH[K_SPEED, i] + TWO_PI * TH[K_N, i])
        resol = float(sig_n[i]) / math.sqrt(max(1.0, 10.0 * rate)) / s_n if s_n else math.inf
        reasons = [str(iss) for iss in issues if i + 1 in iss.thrusters]
        j, k = conflict[i]
        if not k <= PRIOR_CONFLICT:
            col = (j - I_C + 1) if j < I_H else (j - I_H) % 4 + 1
            name = f"c_{col}" if j < I_H else f"dH_{'XZMN'[(j - I_H) // 4]}{col}"
            reasons.append(f"{name} lies {k:.3g} prior std from the file (> {PRIOR_CONFLICT:g}):"
                           " the data contradict the model's priors")
        if edges[i]:
            reasons.append("a likelihood optimum (q_Delta or q_torque) lies on its grid's edge:"
                           " the noise model does not fit")
        if not math.isfinite(nis) or nis > NIS_MAX:
            reasons.append(f"innovations inconsistent (NIS {nis:.3g} > {NIS_MAX:g})")
        if not SIGNAL_TO_BAND * po <= rms:
            reasons.append(f"not resolved from zero (std {po:.3g} N vs estimate rms {rms:.3g} N,"
                           f" needs {SIGNAL_TO_BAND:g} x)")
        if not po < 0.8 * pr:
            reasons.append(f"the data barely narrow the prior (std {po:.3g} N, prior {pr:.3g} N)")
        thrust_rms = float(np.sqrt(np.mean(g**2))) if g.size else math.nan
        if not po <= RESOLUTION * thrust_rms:
            reasons.append(f"band wider than {100 * RESOLUTION:g} % of the thrust (std {po:.3g} N,"
                           f" thrust rms {thrust_rms:.3g} N)")
        infl = 1.0
        if math.isfinite(nis) and nis > NIS_MAX:
            infl = math.sqrt(nis)
        if edges[i]:
            infl = max(infl, EDGE_INFLATION)
        trusted = not reasons
        out.prior_std_N.append(pr)
        out.posterior_std_N.append(po)
        out.estimate_rms_N.append(rms)
        out.shaft_resolution_N.append(resol)
        out.nis.append(nis)
        out.q_loss.append(noise.q_loss[i])
        out.ml_edge.append(edges[i])
        out.band_inflation.append(infl)
        out.trusted.append(trusted)
        out.reasons.append(reasons)
        out.notes.append(
            f"thruster {i + 1}: loss (deficit vs the file's C_n) rms {rms:.3g} N, std {po:.3g} N"
            f" (prior {pr:.3g} N), NIS {nis:.3g}, q_Delta {noise.q_loss[i]:.3g} N^2/s -- "
            + ("trusted" if trusted else "not identified: " + "; ".join(reasons)))
    return out
