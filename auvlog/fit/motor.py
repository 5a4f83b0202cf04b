"""DC-motor map of a thruster from logged voltage, current and shaft speed.

The simulator's motor truth model (docs/paper-reading.md; :mod:`auvlog.model.thruster`) is

.. math::

    V = R_a I + K_e \\omega, \\qquad \\omega = 2 \\pi n, \\qquad Q_m = K_t I, \\quad K_t = K_e \\ (SI)

with V [V], I [A], n [rev/s], R_a [ohm], K_e [V s/rad] = K_t [N m/A], Q_m [N m].
:func:`fit_motor` fits R_a and K_e (no intercept) with 95 % confidence intervals, by
instrumental variables (default) or ordinary least squares. Least squares is biased on an
ESC log: the ESC's speed loop computes the current from the *measured* speed
(Q_m = ... - k_speed n_meas, docs/model.md), so the speed noise e_k is in both regressors,
I_k (with weight -k_speed / K_t) and n_k (+1), and in the equation error (-K_e 2 pi e_k).
The instruments are the same regressors 0.2 s earlier (two samples at 10 Hz; more on a log
resampled to a faster rate, whose interpolated neighbours share noise): correlated with the
slowly varying current and speed, not with the noise now. Voltage, current and speed
alone determine R_a and K_e but not K_t: a torque measurement would be needed for that,
so K_t = K_e is an assumption (exact for an ideal DC motor in SI units), stated in every
result.

:func:`motor_torque_channel` turns a log into the motor moment Q_m of eq. (41): from the
current (Q_m = K_t I) or, where only voltage is logged, from voltage and speed
(I = (V - K_e omega) / R_a). That is what lets a log without commanded thrust T_pd be
replayed and fitted (:func:`auvlog.fit.thruster.fit_thruster` with the torque as input).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from auvlog.errors import FitError, MissingChannelError
from auvlog.schema import N_THRUSTERS

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class MotorFit:
    """DC-motor constants of one thruster (SI), with 95 % confidence intervals."""

    thruster: int | str
    R_a: float
    K_e: float
    R_a_ci95: tuple[float, float]
    K_e_ci95: tuple[float, float]
    rmse_V: float
    r2: float
    n_points: int
    note: str = "K_t = K_e assumed (SI); V, I and n do not determine K_t by themselves"
    method: str = "iv"

    @property
    def K_t(self) -> float:
        """Torque constant (N m/A), taken equal to K_e."""
        return self.K_e

    def to_dict(self) -> dict[str, float | int | list[float] | str]:
        return {
            "R_a": self.R_a, "R_a_ci95": list(self.R_a_ci95),
            "K_e": self.K_e, "K_e_ci95": list(self.K_e_ci95),
            "K_t": self.K_t, "rmse_V": self.rmse_V, "r2": self.r2,
            "n_points": self.n_points, "note": self.note, "method": self.method,
        }


def _channels(frames: list[pd.DataFrame], names: list[str]) -> list[np.ndarray]:
    out = []
    for name in names:
        parts = []
        for k, f in enumerate(frames):
            if name not in f.columns:
                raise MissingChannelError(f"log {k} has no channel {name!r}", field=name)
            parts.append(np.asarray(f[name], dtype=float))
        out.append(np.concatenate(parts))
    return out


def fit_motor(frames: list[pd.DataFrame] | pd.DataFrame, thruster: int, *,
              method: str = "iv", lag_s: float = 0.2) -> MotorFit:
    """Fit V = R_a I + K_e 2 pi n for ``thruster`` (1..4).

    Needs channels ``V_i`` [V], ``I_i`` [A], ``n_i`` [rev/s] (and ``t`` [s] for ``iv``).
    ``method``: ``"iv"`` instrumental variables, the regressors ``lag_s`` earlier as
    instruments (see the module docstring); ``"ls"`` ordinary least squares (for data
    without a speed loop, e.g. a bench test). Raises :class:`FitError` when current and speed
    do not vary independently enough to separate R_a from K_e (for a thruster that never
    spins, or a log where I is proportional to n).
    """
    if isinstance(frames, pd.DataFrame):
        frames = [frames]
    if not 1 <= thruster <= N_THRUSTERS:
        raise FitError(f"thruster must be 1..{N_THRUSTERS}, got {thruster}", field="thruster")
    if method not in ("iv", "ls"):
        raise FitError(f"unknown method {method!r} (iv, ls)", field="method")
    V, current, n = _channels(frames, [f"V_{thruster}", f"I_{thruster}", f"n_{thruster}"])
    same = np.ones(V.size, dtype=bool)
    lag = 0
    if method == "iv":
        t = _channels(frames, ["t"])[0]
        dt = float(np.median(np.diff(t)[np.diff(t) > 0]))
        lag = max(1, round(lag_s / dt))
        # instrument rows: the same log, ``lag`` rows earlier
        starts = np.cumsum([0] + [len(f) for f in frames])
        same[:] = False
        for a, b in itertools.pairwise(starts):
            same[a + lag:b] = True
    return fit_motor_arrays(V, current, n, thruster, method=method, lag=lag, same=same)


def fit_motor_arrays(V: np.ndarray, current: np.ndarray, n: np.ndarray, thruster: int, *,
                     method: str = "iv", lag: int = 2, same: np.ndarray | None = None
                     ) -> MotorFit:
    """:func:`fit_motor` on arrays: V [V], I [A], n [rev/s] of one log at its native rate;
    ``lag`` [samples] of the instruments; ``same`` marks rows whose instrument row
    (``lag`` earlier) belongs to the same log (default: all but the first ``lag``)."""
    if method not in ("iv", "ls"):
        raise FitError(f"unknown method {method!r} (iv, ls)", field="method")
    V, current, n = (np.asarray(x, dtype=float) for x in (V, current, n))
    ok = np.isfinite(V) & np.isfinite(current) & np.isfinite(n)
    if method == "iv":
        if same is None:
            same = np.ones(V.size, dtype=bool)
            same[:lag] = False
        prev = np.roll(ok, lag)
        ok = ok & same & prev
        Zi = np.roll(current, lag)[ok]
        Zn = TWO_PI * np.roll(n, lag)[ok]
    V, current, omega = V[ok], current[ok], TWO_PI * n[ok]
    if V.size < 10:
        raise FitError(f"thruster {thruster}: {V.size} valid samples of V, I, n; need >= 10",
                       field=f"V_{thruster}")
    if np.max(np.abs(omega)) < TWO_PI * 0.05:
        raise FitError(f"thruster {thruster} never spins (|n| < 0.05 rev/s): no motor map",
                       field=f"n_{thruster}")
    # V = R_a I + K_e omega  (no intercept)
    A = np.column_stack([current, omega])
    scale = np.linalg.norm(A, axis=0)
    if np.any(scale == 0):
        raise FitError(f"thruster {thruster}: current or speed is identically zero",
                       field=f"I_{thruster}")
    An = A / scale
    s = np.linalg.svd(An, compute_uv=False)
    if s[-1] / s[0] < 1e-3:
        raise FitError(
            f"thruster {thruster}: current and speed are collinear (condition {s[0] / s[-1]:.3g}); "
            "R_a and K_e cannot be separated: log a range of loads at each speed",
            field=f"I_{thruster}",
        )
    dof = V.size - 2
    if method == "iv":
        Z = np.column_stack([Zi, Zn])
        ZA = Z.T @ A
        if np.linalg.cond(ZA) > 1e8:
            raise FitError(f"thruster {thruster}: the lagged current and speed are no instruments "
                           "(the log does not vary slowly enough); use method='ls'",
                           field=f"I_{thruster}")
        coef = np.linalg.solve(ZA, Z.T @ V)
        resid = V - A @ coef
        s2 = float(resid @ resid) / dof
        inv = np.linalg.inv(ZA)
        cov = s2 * inv @ (Z.T @ Z) @ inv.T
    else:
        coef, *_ = np.linalg.lstsq(An, V, rcond=None)
        coef = coef / scale
        resid = V - A @ coef
        s2 = float(resid @ resid) / dof
        cov = s2 * np.linalg.inv(A.T @ A)
    half = stats.t.ppf(0.975, dof) * np.sqrt(np.diag(cov))
    ss_tot = float(np.sum((V - V.mean()) ** 2))
    r2 = 1.0 - float(resid @ resid) / ss_tot if ss_tot > 0 else float("nan")
    R_a, K_e = float(coef[0]), float(coef[1])
    if not (R_a > 0 and K_e > 0):
        raise FitError(f"thruster {thruster}: non-physical motor map R_a = {R_a:.4g} ohm, "
                       f"K_e = {K_e:.4g} V s/rad (both must be > 0): is V the motor voltage?",
                       field=f"V_{thruster}")
    return MotorFit(
        thruster=thruster, R_a=R_a, K_e=K_e,
        R_a_ci95=(R_a - half[0], R_a + half[0]), K_e_ci95=(K_e - half[1], K_e + half[1]),
        rmse_V=math.sqrt(float(resid @ resid) / V.size), r2=r2, n_points=int(V.size),
        method=method,
    )


def motor_torque_channel(
    frame: pd.DataFrame, thruster: int, R_a: float, K_e: float, *, source: str = "auto"
) -> tuple[np.ndarray, str]:
    """Motor moment Q_m [N m] of ``thruster`` from a log: ``(Q_m, how)``.

    ``source``: ``"current"`` Q_m = K_t I_i; ``"voltage"`` Q_m = K_t (V_i - K_e 2 pi n_i) / R_a;
    ``"Q_m"`` the logged channel ``Q_m_i``; ``"auto"`` the first of current, Q_m, voltage
    that the log has. K_t = K_e (SI). Raises :class:`MissingChannelError` when none is there.
    """
    i = thruster
    cols = frame.columns
    order = {"auto": ("current", "Q_m", "voltage")}.get(source, (source,))
    for how in order:
        if how == "current" and f"I_{i}" in cols:
            return K_e * np.asarray(frame[f"I_{i}"], dtype=float), "current"
        if how == "Q_m" and f"Q_m_{i}" in cols:
            return np.asarray(frame[f"Q_m_{i}"], dtype=float), "Q_m"
        if how == "voltage" and f"V_{i}" in cols and f"n_{i}" in cols:
            V = np.asarray(frame[f"V_{i}"], dtype=float)
            n = np.asarray(frame[f"n_{i}"], dtype=float)
            # I = (V - K_e omega) / R_a, Q_m = K_t I
            return K_e * (V - K_e * TWO_PI * n) / R_a, "voltage"
        if how not in ("current", "Q_m", "voltage"):
            raise FitError(f"unknown torque source {source!r} (auto, current, Q_m, voltage)",
                           field="torque")
    raise MissingChannelError(
        f"no torque channel for thruster {i}: need I_{i}, Q_m_{i} or V_{i} with n_{i}",
        field=f"I_{i}",
    )


def fit_motor_tank(data: pd.DataFrame, *, method: str = "iv", lag: int = 2,
                   source: str | None = None) -> dict[int | str, MotorFit]:
    """:func:`fit_motor` per thruster of a tank test (:func:`auvlog.fit.tank.load_tank`:
    ``thruster``, ``n`` [rev/s], ``V`` [V], ``I`` [A], optional ``t`` [s]); rows in time
    order, the instruments ``lag`` rows earlier (the rig's speed loop reads a noisy speed)."""
    missing = [c for c in ("thruster", "n", "V", "I") if c not in data.columns]
    if missing:
        raise MissingChannelError(f"the motor map needs columns {', '.join(missing)} "
                                  "(voltage and current)", path=source, field=missing[0])
    out: dict[int | str, MotorFit] = {}
    for tid in pd.unique(data["thruster"]):
        d = data[data["thruster"] == tid]
        if "t" in d.columns:
            d = d.sort_values("t")
        key: int | str = int(tid) if isinstance(tid, int | np.integer) else str(tid)
        try:
            out[key] = fit_motor_arrays(d["V"].to_numpy(float), d["I"].to_numpy(float),
                                        d["n"].to_numpy(float), 1, method=method, lag=lag)
        except FitError as err:
            raise FitError(str(err).replace("thruster 1", f"thruster {tid}"), path=source,
                           field=f"thruster {tid}") from None
        out[key] = dataclasses.replace(out[key], thruster=key)
    return out
