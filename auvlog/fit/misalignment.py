"""Misalignment from data: the wrench map (eqs. 5-10) by least squares, then gamma_i, l_i.

With misalignment the applied wrench is T' = H_Delta F' (eq. 10) while the controller
allocated F = pinv(H) T (eq. 37). The TD observers' disturbance estimates (29)-(32) then
measure, in the rows X, Z, M, N, the applied minus the commanded wrench,

    d = T_app - T_cmd,   T_app = H_Delta F = (H_Delta pinv(H)) (H F) = (A + I) T_reg

(H has full column rank, so pinv(H) H = I). A is the 4x4 *wrench map* (rows and columns
X, Z, M, N). Two regressors:

- ``"delivered"``: T_reg = H F_hat with F_hat = C_n n|n| - Delta_hat (eqs. 38, 9) from the
  logged shaft speeds and the smoother's loss estimate: the loss and the shaft lag stay out
  of the map;
- ``"commanded"``: T_reg = T_cmd as logged (no shaft speeds): loss and lag fold into A.

``"auto"`` (the one choice the CLI and the report share) takes the delivered regressor when
the log has the four shaft speeds, the commanded one otherwise. Target and regressors pass
through the same centred moving average (``smooth_s``) so the TD observers' lag does not bias
the fit. The covariance of A is the OLS one with the residuals' cross-covariance between the
four rows, inflated by their integrated autocorrelation time (an effective sample size).

**Fit statistic.** ``r2`` is the fraction of the variance of the *disturbance* d explained by
the predicted d = (A + I) T_reg - T_cmd, per axis: it reaches 1 only when map and loss
explain every observed disturbance (regressing d + T_cmd - T_reg on T_reg instead, as before,
reaches R^2 = 1 whenever the loss estimate is wrong, since the target then contains minus
the regressor).

**gamma, l.** The map's columns are H_Delta's (eq. 7, 8) times an unknown thrust scale k_i
per thruster (C_n and loss errors scale a column): (A + I) = H_Delta(gamma, l) diag(k) pinv(H).
gamma_1..8, the eight l of eq. (8) (l_3, l_6, l_9, l_12 do not enter it) and k_1..4 are a
*bounded* maximum-a-posteriori fit: a physical prior |gamma| <= ``gamma_bound_rad`` (default
10 deg), |l| <= ``l_bound_m`` (0.1 m) as hard bounds and as a zero-mean Gaussian of the box's
sd (bound / sqrt 3), k ~ N(1, ``thrust_scale_sd``). The posterior covariance is
(J^T Sigma_A^-1 J + Lambda_0)^-1, scaled up by chi^2/dof when the map does not fit: every
direction keeps at least the prior's variance (no truncated pseudo-inverse). A constant is
identifiable when the data reduce its prior variance below ``INFO_RATIO`` and no other
solution of comparable fit (multi-start over sign flips, :data:`AMBIGUITY_CHI2`) puts it
more than 3 sd away. The vehicle file gets only identifiable constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from auvlog.errors import FitError, MissingChannelError
from auvlog.fit.estimation import tau_int
from auvlog.fit.priors import Priors, wrench_prior
from auvlog.fit.propulsion import NAV, fit_groups, segments_from_frames
from auvlog.model.allocation import allocation_matrix, misaligned_allocation_matrix
from auvlog.model.params import C_N, pack
from auvlog.vehicle import Geometry, Misalignment, Vehicle

ROWS = (0, 2, 3, 4)  # X, Z, M, N in T = [X, Y, Z, M, N]
DOF = ("X", "Z", "M", "N")
D_COLS = ("d_hat_1", "d_hat_3", "d_hat_4", "d_hat_5")
FIT_COLUMNS = ("t", *NAV, *(f"n_{i}" for i in range(1, 5)), *DOF)
"""The log columns :func:`misalignment_from_replay` reads (the estimates: ``D_COLS``)."""
L_USED = (1, 2, 4, 5, 7, 8, 10, 11)  # 1-based l_i that appear in eq. (8)
GAMMA_BOUND_RAD = math.radians(10.0)
L_BOUND_M = 0.1
THRUST_SCALE_SD = 0.3
INFO_RATIO = 0.25
"""Identifiable: posterior variance below this fraction of the prior's."""
AMBIGUITY_CHI2 = 4.0
"""Another local optimum whose cost exceeds the best by less than this is a rival solution."""
N_STARTS = 24
MODEL_REL = 0.02
"""Model-error floor of a thrust-column entry from the motion fit, relative to the column's
largest entry: the 10 Hz interpolation of chattering shaft speeds and the torque between
samples are not in the model, and without it a lever arm came out 6 sd off (docs/fit.md)."""


@dataclass
class MisalignmentFit:
    """Fitted wrench map and misalignment parameters (SI: rad, m; A dimensionless/m)."""

    A: np.ndarray                    # (4, 4) d = A T_reg, rows/cols X, Z, M, N
    A_std: np.ndarray                # (4, 4) standard errors
    intercept: np.ndarray            # (4,) N, N, N m, N m
    H_delta: np.ndarray              # (4, 4) rows X, Z, M, N of H_Delta (unit thrust scale)
    gamma_rad: np.ndarray            # (8,)
    gamma_std: np.ndarray
    l_m: np.ndarray                  # (12,), unused entries from the prior vehicle
    l_std: np.ndarray                # (12,), inf where not in eq. (8)
    identifiable_gamma: list[bool]
    identifiable_l: list[bool]
    regressor: str
    n_samples: int
    r2: list[float]
    thrust_scale: np.ndarray = field(default_factory=lambda: np.ones(4))
    thrust_scale_std: np.ndarray = field(default_factory=lambda: np.zeros(4))
    info_ratio_gamma: np.ndarray = field(default_factory=lambda: np.ones(8))
    info_ratio_l: np.ndarray = field(default_factory=lambda: np.ones(12))
    ambiguous: list[str] = field(default_factory=list)
    chi2: float = math.nan
    notes: list[str] = field(default_factory=list)

    def map_error(self, vehicle: Vehicle) -> float:
        """Max |A - A_true| with A_true from ``vehicle``'s misalignment."""
        return float(np.max(np.abs(self.A - true_map(vehicle))))

    @property
    def any_identifiable(self) -> bool:
        return any(self.identifiable_gamma) or any(self.identifiable_l)

    def to_dict(self) -> dict[str, Any]:
        def fin(xs: np.ndarray) -> list[float | None]:
            return [float(x) if math.isfinite(x) else None for x in xs]

        return {
            "regressor": self.regressor, "n_samples": self.n_samples,
            "A": self.A.tolist(), "A_std": self.A_std.tolist(),
            "intercept": self.intercept.tolist(),
            "r2_disturbance": self.r2,
            "gamma_rad": self.gamma_rad.tolist(), "gamma_std_rad": fin(self.gamma_std),
            "identifiable_gamma": self.identifiable_gamma,
            "info_ratio_gamma": self.info_ratio_gamma.tolist(),
            "l_m": self.l_m.tolist(), "l_std_m": fin(self.l_std),
            "identifiable_l": self.identifiable_l,
            "thrust_scale": self.thrust_scale.tolist(),
            "thrust_scale_std": self.thrust_scale_std.tolist(),
            "ambiguous": self.ambiguous, "chi2": self.chi2, "notes": self.notes,
        }

    def vehicle(self, base: Vehicle, source: str = "") -> Vehicle:
        """``base`` with the identifiable gamma_i, l_i replaced (others kept), provenance."""
        g = [float(self.gamma_rad[i]) if self.identifiable_gamma[i] else base.misalignment
             .gamma_rad[i] for i in range(8)]
        l_ = [float(self.l_m[i]) if self.identifiable_l[i] else base.misalignment.l_m[i]
              for i in range(12)]
        v = base.with_values(misalignment={"gamma_rad": tuple(g), "l_m": tuple(l_)})
        prov = {**base.provenance, "misalignment": {
            "method": f"auvlog misalignment: bounded MAP on the wrench map ({self.regressor} "
                      "regressor)",
            "source": source, "n_samples": self.n_samples,
            "gamma_std_rad": [float(x) for x in self.gamma_std],
            "identifiable_gamma": self.identifiable_gamma,
            "identifiable_l": self.identifiable_l, "ambiguous": self.ambiguous}}
        return v.with_values(provenance=prov)

    def supported_vehicle(self, base: Vehicle, source: str = "") -> Vehicle:
        """:meth:`vehicle`, refusing (:class:`FitError`) when the data identify nothing."""
        if not self.any_identifiable:
            raise FitError("no misalignment angle or lever arm is identifiable from this log: "
                           "nothing to write", path=source or None, field="misalignment")
        return self.vehicle(base, source)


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


def _regressor_choice(log: pd.DataFrame, regressor: str) -> str:
    if regressor == "auto":
        return "delivered" if all(f"n_{i}" in log.columns for i in range(1, 5)) else "commanded"
    if regressor not in ("commanded", "delivered"):
        raise FitError(f"regressor must be 'auto', 'commanded' or 'delivered', got "
                       f"{regressor!r}", field="regressor")
    return regressor


def _wrench_data(log: pd.DataFrame, estimates: pd.DataFrame, vehicle: Vehicle, regressor: str,
                 loss_prefix: str | None, smooth_s: float, skip_s: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Smoothed applied wrench T_app, regressor T_reg and commanded T_cmd (rows: samples)."""
    notes: list[str] = []
    arrays = pack(vehicle, misalignment=False, loss=False)
    H = arrays.H
    t = log["t"].to_numpy(dtype=float)
    d = estimates[list(D_COLS)].to_numpy(dtype=float)
    Tc = log[list(DOF)].to_numpy(dtype=float)
    if regressor == "delivered":
        nn = log[[f"n_{i}" for i in (1, 2, 3, 4)]].to_numpy(dtype=float)
        F = arrays.TH[C_N] * nn * np.abs(nn)
        cols = [f"{loss_prefix}{i}" for i in (1, 2, 3, 4)] if loss_prefix else []
        if cols and all(c in estimates.columns for c in cols):
            F = F - estimates[cols].to_numpy(dtype=float)
        else:
            notes.append("delivered regressor without a loss estimate: the loss folds into "
                         "the map (run the smoother)")
        Treg = F @ H[ROWS, :].T
    else:
        Treg = Tc
        notes.append("commanded regressor: thrust loss and shaft lag fold into the map")
    seg = estimates["segment"].to_numpy() if "segment" in estimates else np.zeros(t.size, int)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    nwin = max(1, round(smooth_s / dt))
    parts: list[list[np.ndarray]] = [[], [], []]
    for s in np.unique(seg[seg >= 0]):
        m = np.flatnonzero(seg == s)
        if m.size <= nwin:  # shorter than the window: no settled row
            continue
        arrs = [_moving_average(x[m], nwin) for x in (d + Tc, Treg, Tc)]
        ok = (t[m] >= t[m[0]] + skip_s) & (t[m] <= t[m[-1]] - nwin * dt)
        for a in arrs:
            ok &= np.isfinite(a).all(axis=1)
        for p, a in zip(parts, arrs, strict=True):
            p.append(a[ok])
    out = [np.vstack(p) if p else np.empty((0, 4)) for p in parts]
    return out[0], out[1], out[2], notes


def _map_fit(Y: np.ndarray, X: np.ndarray, Tc: np.ndarray, intercept: bool
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[float], float]:
    """Y = (A + I) X (+ b): A, its (16, 16) covariance (row-major), b, A_std, disturbance
    R^2 per axis, the condition number of the regressors."""
    Phi = np.column_stack([X, np.ones(X.shape[0])]) if intercept else X
    scale = np.maximum(np.abs(Phi).max(axis=0), 1e-12)
    Phin = Phi / scale
    G = np.linalg.inv(Phin.T @ Phin)
    theta = G @ Phin.T @ Y                      # (p, 4)
    res = Y - Phin @ theta
    ti = max(tau_int(res[:, r]) for r in range(4))
    Sr = res.T @ res / max(1, Y.shape[0] - Phi.shape[1]) * ti
    coef = theta / scale[:, None]
    M = coef[:4].T                              # (4 rows, 4 cols)
    A = M - np.eye(4)
    b = coef[4] if intercept else np.zeros(4)
    Gs = (G / np.outer(scale, scale))[:4, :4]
    cov = np.kron(Sr, Gs)                       # row-major vec(A)
    A_std = np.sqrt(np.diag(cov)).reshape(4, 4)
    d = Y - Tc
    d_hat = Phi @ coef - Tc
    r2 = []
    for r in range(4):
        tot = float(np.sum((d[:, r] - d[:, r].mean()) ** 2))
        r2.append(1.0 - float(np.sum((d[:, r] - d_hat[:, r]) ** 2)) / tot if tot > 0 else math.nan)
    return A, cov, b, A_std, r2, float(np.linalg.cond(Phin))


def fit_misalignment(
    log: pd.DataFrame,
    estimates: pd.DataFrame,
    vehicle: Vehicle,
    *,
    regressor: str = "auto",
    loss_prefix: str | None = "loss_smooth_",
    smooth_s: float = 2.0,
    skip_s: float = 20.0,
    intercept: bool = False,
    gamma_bound_rad: float = GAMMA_BOUND_RAD,
    l_bound_m: float = L_BOUND_M,
    thrust_scale_sd: float = THRUST_SCALE_SD,
) -> MisalignmentFit:
    """Wrench map A (d = A T_reg) and the identifiable gamma_i / l_i (module docstring).

    log : the replayed log (X, Z, M, N [N, N m]; n_i [rev/s] for the delivered regressor).
    estimates : replay frame with d_hat_1/3/4/5, ``segment`` and ``<loss_prefix>i`` [N].
    vehicle : the vehicle the log was replayed with (C_n, geometry).
    smooth_s : [s] common moving-average window; skip_s : [s] dropped after each restart.
    intercept : also fit a constant wrench (external force). Off by default: at cruise the
        surge force is nearly constant, and a constant is then inseparable from A's X column.
    gamma_bound_rad [rad], l_bound_m [m] : the physical prior's box (|gamma|, |l|).
    thrust_scale_sd : prior sd of each column's thrust scale k_i (C_n and loss errors).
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
    if not (gamma_bound_rad > 0 and l_bound_m > 0 and thrust_scale_sd > 0):
        raise FitError("the prior bounds must be > 0", field="gamma_bound_rad")
    regressor = _regressor_choice(log, regressor)
    Y, X, Tc, notes = _wrench_data(log, estimates, vehicle, regressor, loss_prefix, smooth_s,
                                   skip_s)
    if Y.shape[0] < 50:
        raise FitError(f"only {Y.shape[0]} usable samples for the misalignment fit "
                       "(need >= 50)", field="d_hat")
    A, A_cov, b, A_std, r2, cond = _map_fit(Y, X, Tc, intercept)
    if cond > 1e4:
        notes.append(f"regressors nearly collinear (condition {cond:.3g}): the map is poorly "
                     "determined; a log with more varied commands helps")
    G, info = map_to_columns(A, A_cov, vehicle)
    geo = fit_geometry(G, info, vehicle, gamma_bound_rad=gamma_bound_rad, l_bound_m=l_bound_m,
                       thrust_scale_sd=thrust_scale_sd)
    notes += geo.pop("notes")
    return MisalignmentFit(A=A, A_std=A_std, intercept=b, regressor=regressor,
                           n_samples=int(Y.shape[0]), r2=r2, notes=notes, **geo)


# ----------------------------------------------------------------------------- gamma, l
COLUMN_PARAMS = ((0, 2, 8, 9), (1, 3, 10, 11), (4, 6, 12, 13), (5, 7, 14, 15))
"""Per thruster, where in p = [gamma_1..8, l (L_USED), k_1..4] the two angles and the two
lever arms of its column of eq. (7)-(8) are (gamma_1, gamma_3, l_1, l_2 for thruster 1)."""


def thrust_columns(p: np.ndarray, geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """k_i H_Delta[r, i] (rows X, Z, M, N; eqs. 7-8) for p = [gamma_1..8 rad, l (L_USED) m,
    k_1..4], and its Jacobian d vec(.)/dp (16, 20; vec row-major) in closed form."""
    xm, ym, xf, xb = geometry.main_x_m, geometry.main_y_m, geometry.front_x_m, geometry.back_x_m
    q = p.tolist()
    H = np.empty((4, 4))
    dH = np.zeros((4, 4, 4))  # [row, thruster, local parameter (ga, gb, la, lb)]
    for i, (ia, ib, la, lb) in enumerate(COLUMN_PARAMS):
        ca, sa, cb, sb = math.cos(q[ia]), math.sin(q[ia]), math.cos(q[ib]), math.sin(q[ib])
        l_a, l_b = q[la], q[lb]
        if i < 2:  # mains: yaw angle ga (gamma_1, gamma_2), pitch angle gb (gamma_3, gamma_4)
            arm = xm - l_a
            side = ym - l_b if i == 0 else -(ym + l_b)
            H[:, i] = (cb * ca, sb, arm * sb, side * cb * ca - arm * cb * sa)
            dH[:, i, 0] = (-cb * sa, 0.0, 0.0, -side * cb * sa - arm * cb * ca)
            dH[:, i, 1] = (-sb * ca, cb, arm * cb, -side * sb * ca + arm * sb * sa)
            dH[:, i, 2] = (0.0, 0.0, -sb, cb * sa)
            dH[:, i, 3] = (0.0, 0.0, 0.0, -cb * ca)
        else:  # verticals: tilt ga (gamma_5, gamma_6), its direction gb (gamma_7, gamma_8)
            arm, sgn = (xf + l_a, -1.0) if i == 2 else (xb - l_a, 1.0)
            H[:, i] = (sa * cb, ca, sgn * arm * ca, -l_b * sa * cb - sgn * arm * sa * sb)
            dH[:, i, 0] = (ca * cb, -sa, -sgn * arm * sa, -l_b * ca * cb - sgn * arm * ca * sb)
            dH[:, i, 1] = (-sa * sb, 0.0, 0.0, l_b * sa * sb - sgn * arm * sa * cb)
            dH[:, i, 2] = (0.0, 0.0, -ca, sa * sb)
            dH[:, i, 3] = (0.0, 0.0, 0.0, -sa * cb)
    k = np.asarray(q[16:20])
    J = np.zeros((16, 20))
    for i, idx in enumerate(COLUMN_PARAMS):
        for r in range(4):
            J[r * 4 + i, list(idx)] = k[i] * dH[r, i]
            J[r * 4 + i, 16 + i] = H[r, i]
    return H * k[None, :], J


def map_to_columns(A: np.ndarray, A_cov: np.ndarray, vehicle: Vehicle
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The wrench map as thrust columns G = (A + I) H_r = H_Delta diag(k) (rows X, Z, M, N;
    H_r the X, Z, M, N rows of H, invertible) and the information matrix of vec(G)."""
    Hr = allocation_matrix(vehicle.geometry)[ROWS, :]
    G = (A + np.eye(4)) @ Hr
    K = np.kron(np.eye(4), Hr.T)
    cov = K @ A_cov @ K.T
    return G, np.linalg.inv(cov + np.diag(np.maximum(1e-14, (1e-6 * np.abs(G.ravel())) ** 2)))


def fit_geometry(G: np.ndarray, info: np.ndarray, vehicle: Vehicle, *,
                 gamma_bound_rad: float = GAMMA_BOUND_RAD, l_bound_m: float = L_BOUND_M,
                 thrust_scale_sd: float = THRUST_SCALE_SD, n_starts: int = N_STARTS,
                 seed: int = 0) -> dict[str, Any]:
    """Bounded MAP gamma, l, k from thrust columns ``G`` (4 x 4, rows X, Z, M, N:
    k_i H_Delta[r, i]) with the (16, 16) information matrix ``info`` of vec(G) (row-major;
    zero where the data say nothing). Returns the geometry fields of
    :class:`MisalignmentFit` (and ``notes``)."""
    base_l = np.array(vehicle.misalignment.l_m, dtype=float)
    geometry = vehicle.geometry
    y = G.ravel()
    w, V = np.linalg.eigh(0.5 * (info + info.T))
    keep = w > 1e-12 * max(float(w.max()), 1e-300)
    U = np.sqrt(w[keep])[:, None] * V[:, keep].T
    rank = int(keep.sum())
    sd0 = np.array([gamma_bound_rad / math.sqrt(3.0)] * 8 + [l_bound_m / math.sqrt(3.0)] * 8
                   + [thrust_scale_sd] * 4)
    mu0 = np.concatenate([np.zeros(16), np.ones(4)])
    lo = np.concatenate([np.full(8, -gamma_bound_rad), np.full(8, -l_bound_m), np.full(4, 0.2)])
    hi = np.concatenate([np.full(8, gamma_bound_rad), np.full(8, l_bound_m), np.full(4, 5.0)])

    def r_data(p: np.ndarray) -> np.ndarray:
        return U @ (thrust_columns(p, geometry)[0].ravel() - y)

    def resid(p: np.ndarray) -> np.ndarray:
        return np.concatenate([r_data(p), (p - mu0) / sd0])

    prior_jac = np.diag(1.0 / sd0)

    def resid_jac(p: np.ndarray) -> np.ndarray:
        return np.vstack([U @ thrust_columns(p, geometry)[1], prior_jac])

    # starts: the vehicle file's misalignment, zero, and random sign flips of both
    file_p = np.concatenate([np.asarray(vehicle.misalignment.gamma_rad, dtype=float),
                             [base_l[i - 1] for i in L_USED], np.ones(4)])
    file_p = np.clip(file_p, lo * 0.99, hi * 0.99)
    rng = np.random.default_rng(seed)
    starts = [file_p, mu0.copy()]
    unit = np.r_[np.ones(16), np.zeros(4)]
    for _ in range(max(0, n_starts - 2)):
        flip = np.concatenate([rng.choice([-1.0, 1.0], 16), np.ones(4)])
        starts.append(np.clip(file_p * flip + rng.normal(0, 0.3, 20) * sd0 * unit,
                              lo * 0.99, hi * 0.99))
    sols = []
    for s0 in starts:
        sol = least_squares(resid, s0, jac=resid_jac, bounds=(lo, hi), method="trf",
                            x_scale=sd0, max_nfev=200)
        sols.append((float(sol.fun @ sol.fun), sol.x))
    sols.sort(key=lambda c: c[0])
    best_cost, p = sols[0]
    J = U @ thrust_columns(p, geometry)[1]
    chi2 = float(r_data(p) @ r_data(p))
    info_p = J.T @ J
    Lam0 = np.diag(1.0 / sd0 ** 2)
    notes: list[str] = []
    birge = chi2 / max(rank, 1)
    if birge > 1.0:
        # the columns are not reproduced by any misalignment within their noise: scale the
        # data information down by chi^2 per entry (a fit that explains less claims less)
        info_p = info_p / birge
        notes.append(f"the thrust columns are not reproduced within their noise (chi^2 "
                     f"{chi2:.3g} over {rank} entries): intervals scaled up; loss or C_n "
                     "errors may bias the map")
    cov = np.linalg.inv(info_p + Lam0)
    sd = np.sqrt(np.diag(cov))
    ratio = np.diag(cov) / sd0 ** 2
    # rivals: other optima of comparable cost; a constant they move by > 3 sd is ambiguous
    amb = np.zeros(20, dtype=bool)
    for c, x in sols[1:]:
        if c - best_cost < AMBIGUITY_CHI2:
            amb |= np.abs(x - p) > 3.0 * sd
    names = ([f"gamma_{i}" for i in range(1, 9)] + [f"l_{i}" for i in L_USED]
             + [f"k_{i}" for i in range(1, 5)])
    ident = (ratio < INFO_RATIO) & ~amb
    ambiguous = [names[j] for j in range(16) if amb[j] and ratio[j] < INFO_RATIO]
    if ambiguous:
        notes.append("ambiguous (another solution of comparable fit differs by > 3 sd): "
                     + ", ".join(ambiguous))
    notes.append(f"gamma/l fit: chi^2 {chi2:.3g} over {rank} entries, "
                 f"{int(np.sum(ident[:16]))} of 16 constants identifiable")
    l_full = base_l.copy()
    l_std = np.full(12, math.inf)
    id_l = [False] * 12
    ratio_l = np.ones(12)
    for k, li in enumerate(L_USED):
        l_full[li - 1] = p[8 + k]
        l_std[li - 1] = sd[8 + k]
        id_l[li - 1] = bool(ident[8 + k])
        ratio_l[li - 1] = ratio[8 + k]
    HD = misaligned_allocation_matrix(vehicle.geometry, Misalignment(
        gamma_rad=tuple(p[:8]), l_m=tuple(l_full)))[ROWS, :]
    return {"H_delta": HD, "gamma_rad": p[:8].copy(), "gamma_std": sd[:8].copy(),
            "l_m": l_full, "l_std": l_std, "identifiable_gamma": [bool(x) for x in ident[:8]],
            "identifiable_l": id_l, "thrust_scale": p[16:].copy(), "thrust_scale_std": sd[16:],
            "info_ratio_gamma": ratio[:8].copy(), "info_ratio_l": ratio_l,
            "ambiguous": ambiguous, "chi2": chi2, "notes": notes}


def motion_columns(frames: list[pd.DataFrame], vehicle: Vehicle, priors: Priors | None = None
                   ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Thrust columns G = H_Delta diag(k) (rows X, Z, M, N) and their information from the
    vehicle's motion: the propulsion groups of :mod:`auvlog.fit.propulsion` (u, r; w, q),
    whose off-diagonal H_Delta entries are free (the diagonal ones, with C_n, set each
    column's scale k). The information is the data's alone: the groups' misalignment prior
    is taken out of their posterior."""
    priors = priors or Priors()
    notes: list[str] = []
    segs, _ = segments_from_frames(frames, notes)
    msgs: list[str] = []
    state, results, _, _ = fit_groups(segs, vehicle, priors, ("C_n", "tau", "lam0", "lam1"),
                                      ["horizontal", "vertical"], msgs, repeat=False)
    notes += msgs
    G = state.HD[ROWS, :].copy()
    info = np.zeros((16, 16))
    _, HD_cov = wrench_prior(vehicle, priors)
    for res in results.values():
        est = res.estimate
        idx = [j for j, q in enumerate(est.params) if q.name.startswith("H_Delta")]
        ent = [(ROWS.index("XYZMN".index(est.params[j].name[8])),
                int(est.params[j].name[10]) - 1) for j in idx]
        flat5 = [("XYZMN".index(est.params[j].name[8])) * 4 + int(est.params[j].name[10]) - 1
                 for j in idx]
        post = np.linalg.inv(est.cov_z_data[np.ix_(idx, idx)])
        prior = np.linalg.inv(HD_cov[np.ix_(flat5, flat5)] + 1e-10 * np.eye(len(idx)))
        d = post - prior
        w, V = np.linalg.eigh(0.5 * (d + d.T))
        d = (V * np.maximum(w, 0.0)) @ V.T
        flat = [r * 4 + c for r, c in ent]
        info[np.ix_(flat, flat)] += d
    # model-error floor per entry (MODEL_REL of its column's largest entry)
    eps = 1e-9 * max(float(np.abs(info).max()), 1.0)
    cov = np.linalg.inv(info + eps * np.eye(16))
    floor = (MODEL_REL * np.abs(G).max(axis=0)[None, :].repeat(4, axis=0)).ravel() ** 2
    info = np.linalg.inv(cov + np.diag(floor))
    # the diagonal entries (held in the groups) set the column scales: near-exact data
    for r, c in ((0, 0), (0, 1), (1, 2), (1, 3)):
        info[r * 4 + c, r * 4 + c] += 1e8
    return G, info, notes


MAX_MOTION_ROWS = 120_000
"""Most log rows :func:`misalignment_from_replay` fits (20 min at 100 Hz): a longer log is
fitted on :data:`MOTION_BLOCKS` blocks spread over it (time and memory of the fit grow with
its rows: `auvlog replay` of an hour at 100 Hz peaked at 1.2 GB, most of it this fit)."""
MOTION_BLOCKS = 6


def motion_blocks(rows: int) -> list[tuple[int, int]]:
    """Row spans [a, b) of a log of ``rows`` rows that the misalignment fit reads: all of
    it, or :data:`MOTION_BLOCKS` equal blocks spread evenly, :data:`MAX_MOTION_ROWS` rows."""
    if rows <= MAX_MOTION_ROWS:
        return [(0, rows)]
    size = MAX_MOTION_ROWS // MOTION_BLOCKS
    starts = np.linspace(0, rows - size, MOTION_BLOCKS).round().astype(int)
    return [(int(a), int(a) + size) for a in starts]


def misalignment_from_replay(log: pd.DataFrame, estimates: pd.DataFrame | None,
                             vehicle: Vehicle, *, rows: int | None = None,
                             **options: Any) -> MisalignmentFit:
    """The one misalignment fit of ``auvlog replay --write-vehicle`` and ``auvlog report``.

    With the four shaft speeds and the navigation channels, gamma and l come from the
    vehicle's motion (:func:`motion_columns`: the thrust the log's shaft speeds deliver,
    through H_Delta, must move u, r, w, q as logged; the TD observers' d_hat lag the
    surge disturbance by tens of seconds and bias a map regressed on them). The wrench map A
    (and its disturbance R^2) is still fitted from d_hat when the replay has them, for
    display. Without shaft speeds: :func:`fit_misalignment` on the commanded regressor.
    Those two read the rows of :func:`motion_blocks` (a log longer than
    :data:`MAX_MOTION_ROWS` is fitted on blocks of it, said in the notes); ``rows``: the log
    had that many rows and ``log`` and ``estimates`` hold only those of
    ``motion_blocks(rows)``, one block after the other (:func:`auvlog.table.read_spans`).
    ``options``: the prior bounds and the map-fit settings of :func:`fit_misalignment`.
    """
    geo_keys = ("gamma_bound_rad", "l_bound_m", "thrust_scale_sd")
    geo_opts = {k: options.pop(k) for k in geo_keys if k in options}
    motion = all(c in log.columns for c in (*(f"n_{i}" for i in range(1, 5)),
                                            "u", "w", "q", "r", "theta"))
    if not motion:
        if estimates is None:
            raise MissingChannelError("the misalignment fit needs shaft speeds n_1..n_4 or the "
                                      "TD disturbance estimates", field="n_1")
        return fit_misalignment(log, estimates, vehicle, regressor="commanded", **options,
                                **geo_opts)
    total = len(log) if rows is None else rows
    spans = motion_blocks(total)
    if rows is not None:  # the blocks one after the other
        ends = np.cumsum([b - a for a, b in spans])
        spans = [(int(e - (b - a)), int(e)) for e, (a, b) in zip(ends, spans, strict=True)]
    G, info, notes = motion_columns([log.iloc[a:b] for a, b in spans], vehicle)
    if len(spans) > 1:
        notes.insert(0, f"fitted on {len(spans)} blocks of {spans[0][1] - spans[0][0]} rows "
                        f"spread over the log ({MAX_MOTION_ROWS} of its {total} rows; the "
                        "fit's time and memory grow with the rows it reads)")
    geo = fit_geometry(G, info, vehicle, **geo_opts)
    notes += geo.pop("notes")
    A = np.full((4, 4), np.nan)
    A_std = np.full((4, 4), np.nan)
    b = np.zeros(4)
    r2 = [math.nan] * 4
    if estimates is not None and all(c in estimates.columns for c in D_COLS) and all(
            c in log.columns for c in DOF):
        parts = [_wrench_data(log.iloc[a:b], estimates.iloc[a:b], vehicle, "delivered",
                              options.get("loss_prefix", "loss_smooth_"),
                              options.get("smooth_s", 2.0), options.get("skip_s", 20.0))
                 for a, b in spans]
        Y, X, Tc = (np.vstack([p[j] for p in parts]) for j in range(3))
        more = parts[0][3]
        if Y.shape[0] >= 50:
            A, _, b, A_std, r2, _ = _map_fit(Y, X, Tc, bool(options.get("intercept", False)))
            notes += [f"wrench map A from d_hat: {m}" for m in more]
    notes.insert(0, "gamma, l from the vehicle's motion (u, r, w, q driven by the logged "
                    "shaft speeds through H_Delta)")
    return MisalignmentFit(A=A, A_std=A_std, intercept=b, regressor="motion", n_samples=total,
                           r2=r2, notes=notes, **geo)
