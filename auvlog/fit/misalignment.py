"""Misalignment from data: the wrench map (eqs. 5-10) by least squares, then gamma_i, l_i.

With misalignment the applied wrench is T' = H_Delta F' (eq. 10) while the controller
allocated F = pinv(H) T (eq. 37). The TD observers' disturbance estimates (29)-(32) then
measure, in the rows X, Z, M, N,

    d = (H_Delta pinv(H) - I) T_reg = A T_reg                         (eqs. 5-10)

A is the 4x4 *wrench map* (rows and columns X, Z, M, N). Two regressors:

- ``"commanded"``: T_reg = T_cmd = [X, Z, M, N] as logged (the paper's reading);
- ``"delivered"``: T_reg = H F_hat with F_hat = C_n n|n| - Delta_hat (eqs. 38, 9) from the
  logged shaft speeds and a loss estimate (smoother or gain observer), and the target
  d + T_cmd - T_reg. This removes the thrust loss and the shaft lag from the map; with
  the commanded regressor both fold into A (a loss of a fraction lam of the thrust reads
  as A - lam H_Delta pinv(H)).

Target and regressors pass through the same centred moving average (``smooth_s``) so the
TD observers' lag does not bias the fit; an optional intercept absorbs
constant external forces.
Standard errors are OLS errors inflated by the residuals' integrated autocorrelation time.

From A: H_Delta[XZMN rows] = (A + I) H[XZMN rows] (H has a zero Y row), and gamma_1..8 with
the lever deviations l_1, l_2, l_4, l_5, l_7, l_8, l_10, l_11 of eq. (8) by weighted
nonlinear least squares; l_3, l_6, l_9, l_12 do not enter eq. (8) and are never
identifiable. A parameter is reported identifiable when its standard error is below
``ident_gamma_rad`` / ``ident_l_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from auvlog.errors import FitError, MissingChannelError
from auvlog.model.allocation import allocation_matrix, misaligned_allocation_matrix
from auvlog.model.params import C_N, pack
from auvlog.vehicle import Misalignment, Vehicle

ROWS = (0, 2, 3, 4)  # X, Z, M, N in T = [X, Y, Z, M, N]
DOF = ("X", "Z", "M", "N")
D_COLS = ("d_hat_1", "d_hat_3", "d_hat_4", "d_hat_5")
L_USED = (1, 2, 4, 5, 7, 8, 10, 11)  # 1-based l_i that appear in eq. (8)


@dataclass
class MisalignmentFit:
    """Fitted wrench map and misalignment parameters (SI: rad, m; A dimensionless/m)."""

    A: np.ndarray                    # (4, 4) d = A T_reg, rows/cols X, Z, M, N
    A_std: np.ndarray                # (4, 4) standard errors
    intercept: np.ndarray            # (4,) N, N, N m, N m
    H_delta: np.ndarray              # (4, 4) rows X, Z, M, N of H_Delta
    gamma_rad: np.ndarray            # (8,)
    gamma_std: np.ndarray
    l_m: np.ndarray                  # (12,), unused entries from the prior vehicle
    l_std: np.ndarray                # (12,), inf where not in eq. (8)
    identifiable_gamma: list[bool]
    identifiable_l: list[bool]
    regressor: str
    n_samples: int
    r2: list[float]
    notes: list[str] = field(default_factory=list)

    def map_error(self, vehicle: Vehicle) -> float:
        """Max |A - A_true| with A_true from ``vehicle``'s misalignment."""
        return float(np.max(np.abs(self.A - true_map(vehicle))))

    def to_dict(self) -> dict[str, Any]:
        return {
            "regressor": self.regressor, "n_samples": self.n_samples,
            "A": self.A.tolist(), "A_std": self.A_std.tolist(),
            "intercept": self.intercept.tolist(), "r2": self.r2,
            "gamma_rad": self.gamma_rad.tolist(), "gamma_std_rad": self.gamma_std.tolist(),
            "identifiable_gamma": self.identifiable_gamma,
            "l_m": self.l_m.tolist(),
            "l_std_m": [None if not math.isfinite(s) else s for s in self.l_std],
            "identifiable_l": self.identifiable_l, "notes": self.notes,
        }

    def vehicle(self, base: Vehicle, source: str = "") -> Vehicle:
        """``base`` with the identifiable gamma_i, l_i replaced (others kept), provenance."""
        g = [float(self.gamma_rad[i]) if self.identifiable_gamma[i] else base.misalignment
             .gamma_rad[i] for i in range(8)]
        l_ = [float(self.l_m[i]) if self.identifiable_l[i] else base.misalignment.l_m[i]
              for i in range(12)]
        v = base.with_values(misalignment={"gamma_rad": tuple(g), "l_m": tuple(l_)})
        prov = {**base.provenance, "misalignment": {
            "method": f"auvlog replay: wrench-map least squares ({self.regressor} regressor)",
            "source": source, "n_samples": self.n_samples,
            "gamma_std_rad": [float(x) for x in self.gamma_std],
            "identifiable_gamma": self.identifiable_gamma,
            "identifiable_l": self.identifiable_l}}
        return v.with_values(provenance=prov)


def true_map(vehicle: Vehicle) -> np.ndarray:
    """(H_Delta pinv(H) - I) in rows/columns X, Z, M, N from the vehicle's misalignment."""
    H = allocation_matrix(vehicle.geometry)
    HD = misaligned_allocation_matrix(vehicle.geometry, vehicle.misalignment)
    M = HD @ np.linalg.pinv(H) - np.eye(5)
    return M[np.ix_(ROWS, ROWS)]


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    k = np.ones(n) / n
    return np.column_stack([np.convolve(c, k, mode="same") for c in x.T])


def _tau_int(r: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time (samples): 1 + 2 sum rho_k up to the first rho < 0."""
    r = r - r.mean()
    n = r.size
    if n < 10 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[: min(n, max_lag)]
    ac /= ac[0]
    neg = np.flatnonzero(ac < 0)
    stop = int(neg[0]) if neg.size else ac.size
    return float(max(1.0, 1.0 + 2.0 * ac[1:stop].sum()))


def fit_misalignment(
    log: pd.DataFrame,
    estimates: pd.DataFrame,
    vehicle: Vehicle,
    *,
    regressor: str = "commanded",
    loss_prefix: str | None = "loss_smooth_",
    smooth_s: float = 2.0,
    skip_s: float = 20.0,
    ident_gamma_rad: float = 0.02,
    ident_l_m: float = 0.05,
    intercept: bool = False,
) -> MisalignmentFit:
    """Least-squares wrench map A (d = A T_reg) and gamma_i / l_i where identifiable.

    log : the replayed log (X, Z, M, N; n_i for the delivered regressor).
    estimates : replay frame with d_hat_1/3/4/5, ``segment`` and, for the delivered
        regressor, ``<loss_prefix>i`` loss estimates (None: no loss correction).
    smooth_s : [s] common moving-average window; skip_s : [s] dropped after each restart.
    intercept : also fit a constant wrench (external force). Off by default: at cruise the
        surge force is nearly constant, and a constant is then inseparable from A's X column.
    """
    miss = [c for c in D_COLS if c not in estimates.columns]
    if miss:
        raise MissingChannelError(f"missing {', '.join(miss)}: the misalignment fit needs "
                                  "the TD disturbance estimates (run without --only gain)",
                                  field=miss[0])
    miss = [c for c in DOF if c not in log.columns]
    if miss:
        raise MissingChannelError(f"missing channels {', '.join(miss)}: the misalignment fit "
                                  "needs the commanded forces", field=miss[0])
    if regressor not in ("commanded", "delivered"):
        raise ValueError(f"regressor must be 'commanded' or 'delivered', got {regressor!r}")
    arrays = pack(vehicle, misalignment=False, loss=False)
    H = arrays.H
    t = log["t"].to_numpy(dtype=float)
    d = estimates[list(D_COLS)].to_numpy(dtype=float)
    Tc = log[list(DOF)].to_numpy(dtype=float)
    if regressor == "delivered":
        nn = log[[f"n_{i}" for i in (1, 2, 3, 4)]].to_numpy(dtype=float)
        F = arrays.TH[C_N] * nn * np.abs(nn)
        if loss_prefix is not None:
            cols = [f"{loss_prefix}{i}" for i in (1, 2, 3, 4)]
            if all(c in estimates.columns for c in cols):
                F = F - estimates[cols].to_numpy(dtype=float)
            else:
                loss_prefix = None
        Treg = F @ H[ROWS, :].T
        y = d + Tc - Treg
    else:
        Treg = Tc
        y = d
    seg = estimates["segment"].to_numpy() if "segment" in estimates else np.zeros(t.size, int)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    nwin = max(1, round(smooth_s / dt))
    keep = np.zeros(t.size, dtype=bool)
    Ys, Xs = [], []
    for s in np.unique(seg[seg >= 0]):
        m = np.flatnonzero(seg == s)
        if m.size <= nwin:  # shorter than the averaging window: no usable sample
            continue
        ys = _moving_average(y[m], nwin)
        xs = _moving_average(Treg[m], nwin)
        ok = (t[m] >= t[m[0]] + skip_s) & (t[m] <= t[m[-1]] - nwin * dt)
        ok &= np.isfinite(ys).all(axis=1) & np.isfinite(xs).all(axis=1)
        Ys.append(ys[ok])
        Xs.append(xs[ok])
        keep[m[ok]] = True
    Y = np.vstack(Ys) if Ys else np.empty((0, 4))
    X = np.vstack(Xs) if Xs else np.empty((0, 4))
    if Y.shape[0] < 50:
        raise FitError(f"only {Y.shape[0]} usable samples for the misalignment fit "
                       "(need >= 50)", field="d_hat")
    Phi = np.column_stack([X, np.ones(X.shape[0])]) if intercept else X
    # normal equations per row: theta = (Phi^T Phi)^-1 Phi^T y
    scale = np.maximum(np.abs(Phi).max(axis=0), 1e-12)
    Phin = Phi / scale
    G = np.linalg.inv(Phin.T @ Phin)
    A = np.zeros((4, 4))
    A_std = np.zeros((4, 4))
    b = np.zeros(4)
    r2 = []
    notes: list[str] = []
    cond = float(np.linalg.cond(Phin))
    if cond > 1e4:
        notes.append(f"regressors nearly collinear (condition {cond:.3g}): the map is poorly "
                     "determined; a log with more varied commands helps")
    for r in range(4):
        th = G @ Phin.T @ Y[:, r]
        res = Y[:, r] - Phin @ th
        tau = _tau_int(res)
        sig2 = res @ res / max(1, Y.shape[0] - Phi.shape[1]) * tau
        std = np.sqrt(np.diag(G) * sig2) / scale
        th = th / scale
        A[r] = th[:4]
        b[r] = th[4] if intercept else 0.0
        A_std[r] = std[:4]
        tot = np.sum((Y[:, r] - Y[:, r].mean()) ** 2)
        r2.append(float(1 - res @ res / tot) if tot > 0 else math.nan)
    if regressor == "commanded":
        notes.append("commanded regressor: thrust loss and shaft lag fold into the map")
    elif loss_prefix is None:
        notes.append("delivered regressor without a loss estimate: the loss folds into the map")

    # H_Delta rows X, Z, M, N from the map; gamma, l by weighted nonlinear least squares
    Hr = H[ROWS, :]
    HDr = (A + np.eye(4)) @ Hr
    HD_std = np.sqrt((A_std**2) @ (Hr**2))
    HD_std = np.maximum(HD_std, 1e-6)
    geom = vehicle.geometry
    base_l = np.array(vehicle.misalignment.l_m, dtype=float)

    def model(p: np.ndarray) -> np.ndarray:
        l_ = base_l.copy()
        for k, li in enumerate(L_USED):
            l_[li - 1] = p[8 + k]
        mis = Misalignment(gamma_rad=tuple(p[:8]), l_m=tuple(l_))
        return misaligned_allocation_matrix(geom, mis)[ROWS, :]

    def resid(p: np.ndarray) -> np.ndarray:
        return ((model(p) - HDr) / HD_std).ravel()

    sol = least_squares(resid, np.zeros(16), method="lm", x_scale=np.full(16, 0.05))
    Jm = sol.jac
    cov = np.linalg.pinv(Jm.T @ Jm)
    chi2 = float(sol.fun @ sol.fun)
    pstd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # 16 parameters and 16 data: no residual degrees of freedom; a direction the Jacobian
    # does not see gets a huge (or pinv-zeroed) variance: treat tiny singular values too
    sv = np.linalg.svd(Jm, compute_uv=False)
    if sv.size and sv[-1] < 1e-8 * sv[0]:
        _, _, Vt = np.linalg.svd(Jm)
        null = np.abs(Vt[-1]) > 0.1
        pstd[null] = math.inf
        notes.append("some gamma/l combinations are not separable from the map (e.g. the "
                     "sign of gamma_5..gamma_8 enters only through cosines)")
    gam, gstd = sol.x[:8], pstd[:8]
    l_full = base_l.copy()
    l_std = np.full(12, math.inf)
    for k, li in enumerate(L_USED):
        l_full[li - 1] = sol.x[8 + k]
        l_std[li - 1] = pstd[8 + k]
    id_g = [bool(s < ident_gamma_rad) for s in gstd]
    id_l = [bool(s < ident_l_m) for s in l_std]
    notes.append(f"gamma/l fit: chi^2 {chi2:.3g} over 16 map entries")
    return MisalignmentFit(A=A, A_std=A_std, intercept=b, H_delta=HDr, gamma_rad=gam,
                           gamma_std=gstd, l_m=l_full, l_std=l_std, identifiable_gamma=id_g,
                           identifiable_l=id_l, regressor=regressor, n_samples=int(Y.shape[0]),
                           r2=r2, notes=notes)
