"""The motor moment Q_m of eq. (41) from a log, with its uncertainty and a cross-check.

Every source is written as an affine function of the *true* shaft speed n [rev/s],
``Q_m = (1 + s) a(t) + (g + dg) n`` [N m] (:mod:`auvlog.fit.shaft`), with ``s`` and ``dg``
the source's calibration errors (zero mean, covariance ``cal_cov``), held in the shaft fit
and propagated into its intervals:

* ``current``: Q_m = K_t I (``a = K_t I``, ``g = 0``). K_t = K_e (SI) from the motor map
  fitted to this log's V and I (:func:`auvlog.fit.motor.fit_motor`), else from the ESC law
  (below), else the vehicle file's K_e with its prior;
* ``voltage``: Q_m = K_t (V - K_e 2 pi n) / R_a (``a = V / alpha``, ``g = -beta / alpha``,
  alpha = R_a / K_t, beta = 2 pi K_e), the map calibrated against the ESC law, else the file's
  with its prior;
* ``law``: the ESC's speed loop with the vehicle file's constants (docs/model.md),
  n_r = sgn(T_pd) sqrt(|T_pd| / C_n), Q_m = K_1 n_r|n_r| + 2 pi K_n n_r + k_speed (n_r - n)
  clipped at the torque limit (``a = K_1 n_r|n_r| + 2 pi K_n n_r + k_speed n_r``,
  ``g = -k_speed``), evaluated at the filter's speed, not the logged one;
* ``Q_m``: a logged motor moment.

**Calibration against the law.** The ESC computed Q_m = L - k (n + e) from its own sensor
(L = K_1 n_r|n_r| + 2 pi K_n n_r + k n_r, e its sensor noise). With the logged speed
n_log = n + e_log, the regressions K_t I = L - k n_log and V = alpha (L - k n_log) + beta n_log
have regressor noise correlated with the equation error; instrumental variables (the
regressors two samples earlier) remove that bias. Rows where the law clips are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from auvlog.errors import FitError
from auvlog.fit.priors import Priors
from auvlog.vehicle import Vehicle

TWO_PI = 2.0 * math.pi
SOURCES = ("auto", "current", "voltage", "law", "Q_m")
IV_LAG = 2
"""Instrument lag [samples] of the calibrations against the law."""
DISAGREE_REL = 0.03
"""A calibration that differs from the other by more than this (and 3 sd) is reported."""


@dataclass
class TorqueModel:
    """Q_m = (1 + s) a + (g + dg) n, clipped at ``lim`` (0: none), per native sample."""

    source: str
    a: np.ndarray
    g: np.ndarray
    lim: float
    cal_cov: np.ndarray
    """(2, 2) covariance of (s, dg): relative scale of ``a``, offset of ``g`` [N m/(rev/s)]."""
    text: str
    check: dict[str, float | str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def law_affine(T_pd: np.ndarray, vehicle: Vehicle, i: int) -> tuple[np.ndarray, float, float]:
    """The ESC law of thruster ``i`` (0..3) as ``a`` [N m], ``g`` [N m/(rev/s)], limit [N m]."""
    th = vehicle.thrusters
    C, K1, Kn, k = th.C_n[i], th.K_1[i], th.K_n[i], th.k_speed[i]
    nr = np.sign(T_pd) * np.sqrt(np.abs(T_pd) / C)
    a = K1 * nr * np.abs(nr) + TWO_PI * Kn * nr + k * nr
    return a, -float(k), float(th.torque_limit_Nm[i])


def _iv(y: np.ndarray, X: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Instrumental-variable solution of y = X b with the rows ``lag`` earlier as instruments;
    returns b and its covariance (residual variance from the equation)."""
    Z = X[:-lag]
    Xc, yc = X[lag:], y[lag:]
    ZX = Z.T @ Xc
    if Xc.shape[0] < 20 or not np.all(np.isfinite(ZX)) or np.linalg.cond(ZX) > 1e10:
        raise FitError("the instruments do not determine the calibration", field="torque")
    b = np.linalg.solve(ZX, Z.T @ yc)
    res = yc - Xc @ b
    s2 = float(res @ res) / max(yc.size - X.shape[1], 1)
    inv = np.linalg.inv(ZX)
    cov = s2 * inv @ (Z.T @ Z) @ inv.T
    return b, cov


def _unclipped(a: np.ndarray, g: float, lim: float, n_log: np.ndarray, other: np.ndarray
               ) -> np.ndarray:
    """Rows where the law is well inside its limit and every channel is finite, as are
    those of their ``IV_LAG`` predecessors."""
    ok = np.isfinite(a) & np.isfinite(n_log) & np.isfinite(other)
    if lim > 0:
        ok &= np.abs(a + g * n_log) < 0.9 * lim
    keep = ok.copy()
    for k in range(1, IV_LAG + 1):
        keep[k:] &= ok[:-k]
    keep[:IV_LAG] = False
    return keep


def _law_Kt(I: np.ndarray, a: np.ndarray, g: float, lim: float, n_log: np.ndarray
            ) -> tuple[float, float]:
    """K_t [N m/A] and its sd from K_t I = L - k n_log (IV; unclipped rows)."""
    keep = _unclipped(a, g, lim, n_log, I)
    idx = np.flatnonzero(keep)
    rows = np.unique(np.concatenate([idx - k for k in range(IV_LAG + 1)]))
    y = (a + g * n_log)[rows]
    X = I[rows][:, None]
    b, cov = _iv(y, X, IV_LAG)
    return float(b[0]), float(math.sqrt(cov[0, 0]))


def _law_map(V: np.ndarray, a: np.ndarray, g: float, lim: float, n_log: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """(alpha, beta) and covariance from V = alpha (L - k n_log) + beta n_log (IV)."""
    keep = _unclipped(a, g, lim, n_log, V)
    idx = np.flatnonzero(keep)
    rows = np.unique(np.concatenate([idx - k for k in range(IV_LAG + 1)]))
    X = np.column_stack([(a + g * n_log)[rows], n_log[rows]])
    return _iv(V[rows], X, IV_LAG)


def _law_model(law: tuple[np.ndarray, float, float], N: int, notes: list[str]) -> TorqueModel:
    a, g, lim = law
    return TorqueModel("law", a, np.full(N, g), lim, np.zeros((2, 2)),
                       "T_pd through the vehicle file's speed-loop law at the filter's speed",
                       notes=notes)


def torque_model(t: np.ndarray, n_log: np.ndarray, vehicle: Vehicle, i: int, *,
                 source: str = "auto", T_pd: np.ndarray | None = None,
                 current: np.ndarray | None = None, voltage: np.ndarray | None = None,
                 Q_m: np.ndarray | None = None, priors: Priors | None = None) -> TorqueModel:
    """The motor moment model of thruster ``i`` (0..3) from native-rate channels (SI).

    ``source`` in :data:`SOURCES`; ``auto`` takes current, else voltage, else the law, else
    a logged Q_m. Raises :class:`FitError` when the source's channels are absent.
    """
    del t
    priors = priors or Priors()
    mo = vehicle.motor
    Ke_file, Ra_file = float(mo.K_e_Vs_rad[i]), float(mo.R_a_ohm[i])
    law = law_affine(T_pd, vehicle, i) if T_pd is not None else None
    auto = source == "auto"
    if auto:
        order = [s for s, have in (("current", current is not None),
                                   ("voltage", voltage is not None and law is not None),
                                   ("law", law is not None), ("voltage", voltage is not None),
                                   ("Q_m", Q_m is not None)) if have]
        if not order:
            raise FitError(f"thruster {i + 1}: no motor moment: need current I_{i + 1}, "
                           f"voltage V_{i + 1}, commanded thrust T_pd_{i + 1} or Q_m_{i + 1}",
                           field=f"I_{i + 1}")
        source = order[0]
    N = n_log.size
    zeros = np.zeros(N)
    notes: list[str] = []
    check: dict[str, float | str] = {}
    if source == "law":
        if law is None:
            raise FitError(f"thruster {i + 1}: the ESC law needs T_pd_{i + 1}", field=f"T_pd_{i + 1}")
        return _law_model(law, N, notes)
    if source == "Q_m":
        if Q_m is None:
            raise FitError(f"thruster {i + 1}: no channel Q_m_{i + 1}", field=f"Q_m_{i + 1}")
        return TorqueModel("Q_m", Q_m, zeros, 0.0, np.zeros((2, 2)), "logged Q_m")
    if source == "current":
        if current is None:
            raise FitError(f"thruster {i + 1}: no current channel I_{i + 1}", field=f"I_{i + 1}")
        Kt, sd, how = Ke_file, priors.K_e_rel * Ke_file, "the vehicle file's K_t = K_e (prior)"
        if voltage is not None:
            try:
                from auvlog.fit.motor import fit_motor_arrays  # scipy: only when it fits

                mf = fit_motor_arrays(voltage, current, n_log, i + 1)
                Kt, sd = mf.K_e, (mf.K_e_ci95[1] - mf.K_e_ci95[0]) / (2 * 1.96)
                how = (f"K_t = K_e = {Kt:.4g} V s/rad from this log's motor map "
                       f"(R_a = {mf.R_a:.4g} ohm)")
                check["motor_map_R_a"] = mf.R_a
                check["motor_map_K_e"] = mf.K_e
            except FitError as err:
                notes.append(f"thruster {i + 1}: motor map from V and I failed ({err})")
        if law is not None:
            try:
                Kt_law, sd_law = _law_Kt(current, law[0], law[1], law[2], n_log)
                check["K_t_law"] = Kt_law
                check["K_t_law_sd"] = sd_law
                if how.startswith("the vehicle file"):
                    Kt, sd = Kt_law, sd_law
                    how = f"K_t = {Kt:.4g} N m/A calibrated against the ESC law"
                elif abs(Kt_law - Kt) > max(3 * math.hypot(sd, sd_law), DISAGREE_REL * Kt):
                    notes.append(
                        f"thruster {i + 1}: K_t from the motor map ({Kt:.4g}) and from the ESC "
                        f"law ({Kt_law:.4g} +- {sd_law:.2g}) disagree: the ESC may not run the "
                        "vehicle file's law; used the motor map")
            except FitError as err:
                notes.append(f"thruster {i + 1}: no cross-check against the law ({err})")
        check["K_t_file"] = Ke_file
        check["K_t_used"] = Kt
        if abs(Kt / Ke_file - 1) > 0.05 and not how.startswith("the vehicle file"):
            notes.append(f"thruster {i + 1}: current through the vehicle file's K_t "
                         f"({Ke_file:.4g}) would bias the torque by {100 * (Ke_file / Kt - 1):+.0f}%; "
                         f"used {how}")
        return TorqueModel("current", Kt * current, zeros, 0.0, np.diag([(sd / Kt) ** 2, 0.0]),
                           f"current, {how}", check, notes)
    if source == "voltage":
        if voltage is None:
            raise FitError(f"thruster {i + 1}: no voltage channel V_{i + 1}", field=f"V_{i + 1}")
        alpha, beta = Ra_file / Ke_file, TWO_PI * Ke_file
        # alpha = R_a / K_e, beta = 2 pi K_e: relative sds from the priors, correlated via K_e
        ab_cov = np.array([[priors.R_a_rel ** 2 + priors.K_e_rel ** 2, -priors.K_e_rel ** 2],
                           [-priors.K_e_rel ** 2, priors.K_e_rel ** 2]]) * np.outer(
                               [alpha, beta], [alpha, beta])
        how = "the vehicle file's motor map (prior)"
        if law is not None:
            try:
                b, cov = _law_map(voltage, law[0], law[1], law[2], n_log)
                if b[0] > 0 and b[1] > 0:
                    check.update(alpha_file=alpha, beta_file=beta, alpha_law=float(b[0]),
                                 beta_law=float(b[1]))
                    bias = (alpha / b[0] - 1.0)
                    notes.append(
                        f"thruster {i + 1}: voltage through the vehicle file's motor map would be "
                        f"{100 * bias:+.0f}% off the ESC law's torque; used the map calibrated "
                        f"against the law (R_a = {b[0] * b[1] / TWO_PI:.4g} ohm, "
                        f"K_e = {b[1] / TWO_PI:.4g} V s/rad)")
                    alpha, beta = float(b[0]), float(b[1])
                    ab_cov = cov
                    how = "the motor map calibrated against the ESC law"
                elif auto:
                    notes.append(f"thruster {i + 1}: the law calibration of the motor map is "
                                 "non-physical; used the ESC law instead of the voltage")
                    return _law_model(law, N, notes)
                else:
                    notes.append(f"thruster {i + 1}: the law calibration of the motor map is "
                                 "non-physical; kept the vehicle file's map")
            except FitError as err:
                if auto:
                    notes.append(f"thruster {i + 1}: no calibration of the motor map against "
                                 f"the law ({err}); used the ESC law instead of the voltage")
                    return _law_model(law, N, notes)
                notes.append(f"thruster {i + 1}: no calibration against the law ({err})")
        # a = V / alpha, g = -beta / alpha: s = -d alpha / alpha, dg = beta d alpha / alpha^2
        # - d beta / alpha (first order)
        Jc = np.array([[-1.0 / alpha, 0.0], [beta / alpha ** 2, -1.0 / alpha]])
        return TorqueModel("voltage", voltage / alpha, np.full(N, -beta / alpha), 0.0,
                           Jc @ ab_cov @ Jc.T, f"voltage and the filter's speed through {how}",
                           check, notes)
    raise FitError(f"unknown torque source {source!r}; choose from {', '.join(SOURCES)}",
                   field="torque")
