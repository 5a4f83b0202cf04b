"""Shaft constants K_1, K_n (eq. 41) from a tank test's steady holds, logged V and I.

In a hold the shaft speed is steady, so eq. (41) is a balance of torques:

.. math::

    K_t I = K_1 n|n| + K_2 \\Delta + 2 \\pi K_n n

Over the holds of a tank staircase n runs from ~0.7 to ~5 rev/s, so n|n| and n are far from
collinear (at a lake log's near-constant cruise speed they are: the lake alone splits the
torque between K_1 and K_n to +-20-50 %). K_t = K_e from the same series' motor map
(:func:`auvlog.fit.motor.fit_motor_tank`, V = R_a I + K_e 2 pi n); the loss Delta = beta L_tau x
(eq. 39 at u = 0) from the thrust fit of :func:`auvlog.fit.tank.steady_holds`. K_t and K_2
(the vehicle file's, prior sd) are held and propagated. The same fit's loss time constant tau
(with its profile interval) is the tank's measurement of tau. The result is an independent
measurement that :func:`auvlog.fit.thruster.fit_thruster` (``tank=``) joins to the lake data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from auvlog.errors import FitError, MissingChannelError
from auvlog.fit.estimation import Z95
from auvlog.fit.motor import fit_motor_tank
from auvlog.fit.priors import Priors
from auvlog.fit.tank import TAU_GRID, _hold_drive, _hold_runs, _lowpass, steady_holds
from auvlog.vehicle import Vehicle

TWO_PI = 2.0 * math.pi
SETTLE_S = 1.0
"""Seconds dropped at the start of each hold: the rig's speed loop (integral action) settles
the shaft within ~0.5 s, and 2 pi J_m dn/dt is ~0.2 N m before it does."""
END_S = 0.3
"""Seconds dropped at the end of each hold (the next step's first sample may fall inside)."""


@dataclass(frozen=True)
class TankShaft:
    """K_1 [N m/(rev/s)^2], K_n [N m s] of one thruster from a tank test, with the covariance
    of (ln K_1, ln K_n) (held K_t and K_2 included), the holds used and K_t [N m/A]."""

    thruster: int
    K_1: float
    K_n: float
    cov_z: np.ndarray
    holds: int
    K_t: float
    rmse: float
    """RMS torque residual over the holds [N m]."""
    tau: float
    """Loss time constant [s] of the holds' thrust transients (eq. 39, :func:`steady_holds`)."""
    tau_sd_z: float
    """sd of ln tau from its 95 % profile interval; inf when the interval reaches the profile
    grid's end (a loss too small to bound tau: no information)."""

    def ci95(self, name: str) -> tuple[float, float]:
        j = ("K_1", "K_n").index(name)
        v, sd = getattr(self, name), math.sqrt(float(self.cov_z[j, j]))
        return (v * math.exp(-Z95 * sd), v * math.exp(Z95 * sd))


def tank_shaft(data: pd.DataFrame, vehicle: Vehicle, priors: Priors | None = None, *,
               source: str | None = None) -> dict[int, TankShaft]:
    """K_1, K_n per thruster of a tank time series (:func:`auvlog.fit.tank.load_tank`:
    ``thruster`` (1..4), ``t`` [s], ``n`` [rev/s], ``F`` [N], ``V`` [V], ``I`` [A]) by least
    squares over the steady holds' means (one point per hold; covariance from their scatter,
    chi^2 / dof, widened to Student's t). ``vehicle`` gives K_2 (held, sd ``priors.K_2_rel``). Raises
    :class:`MissingChannelError` without t, V, I and :class:`FitError` with < 4 holds."""
    for col in ("t", "V", "I"):
        if col not in data.columns:
            raise MissingChannelError(f"the tank's shaft constants need column {col} (a time "
                                      "series with motor voltage and current)", path=source,
                                      field=col)
    priors = priors or Priors()
    motor = fit_motor_tank(data, source=source)
    loss = steady_holds(data, source=source).attrs["loss"]
    out: dict[int, TankShaft] = {}
    for tid in pd.unique(data["thruster"]):
        try:
            i = int(tid)
        except ValueError:
            raise FitError(f"thruster id {tid!r} is not 1..4: cannot join a lake log",
                           path=source, field="thruster") from None
        d = data[data["thruster"] == tid].sort_values("t")
        t, n, cur = (d[c].to_numpy(dtype=float) for c in ("t", "n", "I"))
        ok = np.isfinite(t) & np.isfinite(n) & np.isfinite(cur)
        t, n, cur = t[ok], n[ok], cur[ok]
        runs = _hold_runs(t, n)
        x, xh = _hold_drive(n, runs)
        beta, tau, tau_lo, tau_hi = loss[tid]
        delta = beta * _lowpass(t, xh, tau)  # eq. (39) at u = 0 [N]
        mf = motor[i]
        rows = []
        for r in runs:
            r = r[(t[r] >= t[r[0]] + SETTLE_S) & (t[r] <= t[r[-1]] - END_S)]
            if r.size >= 3:
                rows.append((float(np.mean(x[r])), TWO_PI * float(np.mean(n[r])),
                             mf.K_e * float(np.mean(cur[r])), float(np.mean(delta[r]))))
        if len(rows) < 4:
            raise FitError(f"{len(rows)} steady holds longer than {SETTLE_S + END_S:g} s; "
                           "need >= 4 for K_1 and K_n", path=source, field=f"thruster {tid}")
        A = np.array(rows)
        X = A[:, :2]
        K2 = float(vehicle.thrusters.K_2[i - 1])
        y = A[:, 2] - K2 * A[:, 3]
        G = np.linalg.solve(X.T @ X, X.T)
        theta = G @ y
        res = y - X @ theta
        dof = max(len(y) - 2, 1)
        # the scatter's variance has dof degrees of freedom: Student's t 95 % quantile, carried
        # in the covariance so that +-1.96 sd is the t interval
        t_scale = (stats.t.ppf(0.975, dof) / Z95) ** 2
        cov = (G @ G.T) * float(res @ res) / dof * t_scale
        d_K2 = -(G @ A[:, 3]) * K2 * priors.K_2_rel  # one sd of the held K_2
        sd_Kt = (mf.K_e_ci95[1] - mf.K_e_ci95[0]) / (2.0 * Z95 * mf.K_e)
        d_Kt = (G @ A[:, 2]) * sd_Kt  # one sd of the held K_t (relative)
        cov = cov + np.outer(d_K2, d_K2) + np.outer(d_Kt, d_Kt)
        if not (theta[0] > 0 and theta[1] > 0):
            raise FitError(f"thruster {tid}: non-physical K_1 = {theta[0]:.4g}, K_n = "
                           f"{theta[1]:.4g} from the tank's holds (both must be > 0)",
                           path=source, field=f"thruster {tid}")
        inv = np.diag(1.0 / theta)
        out[i] = TankShaft(i, float(theta[0]), float(theta[1]), inv @ cov @ inv, len(rows),
                           mf.K_e, math.sqrt(float(res @ res) / len(y)), tau,
                           math.log(tau_hi / tau_lo) / (2.0 * Z95)
                           if TAU_GRID[0] < tau_lo and tau_hi < TAU_GRID[-1] else math.inf)
    return out
