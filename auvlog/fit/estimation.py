"""Bounded maximum-a-posteriori least squares with honest intervals (shared by the fits).

Each constant has a prior (the vehicle file's value and how well such a value is known,
:mod:`auvlog.fit.priors`) and is estimated in a transformed coordinate z: ``z = ln(theta)``
for a positive constant (its prior sd is then relative), ``z = theta`` otherwise. The
objective is

.. math::

    \\sum_k r_k(z)^2 / w + (z - z_0)^T \\Lambda_0 (z - z_0)

with r the normalised data residuals, w = s^2 tau_int their variance scale times the
integrated autocorrelation time (an effective sample size N / tau_int), Lambda_0 the prior
precision. The posterior covariance is (J^T J / w + Lambda_0)^-1: every eigenvalue of the
information is at least the prior's, so no direction is truncated or given zero variance.
The uncertainty of constants *held* at their prior (not fitted) is propagated:
dz/dh = -(J^T J / w + Lambda_0)^-1 J^T J_h / w, cov += (dz/dh) Sigma_h (dz/dh)^T.

A constant is *identified* when the data, not the prior, set its interval: posterior
variance below :data:`INFO_RATIO` of the prior variance and a 95 % interval narrower than
:data:`REL_CI` of the value.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import fft as sfft
from scipy import optimize

Z95 = 1.959964
INFO_RATIO = 0.25
"""Identified: posterior variance < this fraction of the prior's (the data at least halve the sd)."""
REL_CI = 0.5
"""Identified: 95 % half-width below this fraction of the value."""


@dataclass(frozen=True)
class Param:
    """One constant: name, prior mean and sd (relative when ``log``), bounds (physical)."""

    name: str
    prior: float
    sd: float
    log: bool = True
    lo: float = -math.inf
    hi: float = math.inf

    def to_z(self, v: float) -> float:
        return math.log(v) if self.log else v

    def from_z(self, z: float) -> float:
        return math.exp(z) if self.log else z

    def interval(self, z: float, sd_z: float) -> tuple[float, float]:
        """95 % interval in physical units (multiplicative for a log constant)."""
        return (self.from_z(z - Z95 * sd_z), self.from_z(z + Z95 * sd_z))


@dataclass
class Estimate:
    """Result of :func:`solve`: values, intervals and where the information came from."""

    params: list[Param]
    values: np.ndarray
    z: np.ndarray
    cov_z: np.ndarray
    """Posterior covariance in z, held constants' uncertainty included."""
    cov_z_data: np.ndarray
    """The same without the held constants' contribution."""
    identified: np.ndarray
    info_ratio: np.ndarray
    """Posterior / prior variance per constant (1: the data say nothing)."""
    correlation: np.ndarray
    condition: float
    tau_int: float
    scale2: float
    nfev: int
    cost: float
    held_share: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Per constant: fraction of its posterior variance that comes from held constants."""

    def sd_z(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.cov_z), 0.0))

    def ci95(self, j: int) -> tuple[float, float]:
        return self.params[j].interval(float(self.z[j]), float(self.sd_z()[j]))

    def value(self, name: str) -> float:
        return float(self.values[[p.name for p in self.params].index(name)])


def tau_int(r: np.ndarray, max_lag: int = 200) -> float:
    """Integrated autocorrelation time of ``r`` (samples): 1 + 2 sum rho_k up to the first
    rho_k < 0.05; the effective sample size is N / tau_int."""
    r = np.asarray(r, dtype=float)
    r = r[np.isfinite(r)]
    if r.size < 20:
        return 1.0
    r = r - r.mean()
    n = r.size
    lags = min(n, max_lag)
    # zero-padded to a fast length >= n + lags: the circular correlation is the linear one
    m = sfft.next_fast_len(n + lags, real=True)
    f = sfft.rfft(r, m)
    ac = sfft.irfft(f * np.conj(f), m)[:lags]
    if ac[0] <= 0:
        return 1.0
    ac = ac / ac[0]
    small = np.flatnonzero(ac < 0.05)
    stop = int(small[0]) if small.size else ac.size
    return float(max(1.0, 1.0 + 2.0 * ac[1:stop].sum()))


def _jacobian(fun: Callable[[np.ndarray], np.ndarray], z: np.ndarray, step: float = 1e-3
              ) -> np.ndarray:
    J = np.zeros((0, 0))
    for j in range(z.size):
        zp, zm = z.copy(), z.copy()
        zp[j] += step
        zm[j] -= step
        col = (fun(zp) - fun(zm)) / (2.0 * step)
        if j == 0:  # filled in place: one (rows, p) array, not p columns and their stack
            J = np.empty((col.size, z.size))
        J[:, j] = col
    return J if z.size else np.zeros((fun(z).size, 0))


def _corr(cov: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    return cov / np.outer(d, d)


CACHE = 24
"""Residual vectors :func:`solve` keeps (most recent first out): a point scipy evaluates again
(the start, the solution, a Jacobian's base and steps at a reweighting round's start) is
not recomputed."""


@dataclass
class _Map:
    """The MAP point of :func:`solve` and what its covariance needs."""

    z: np.ndarray
    w: np.ndarray
    r: np.ndarray
    scale2: float
    tau_int: float
    nfev: int
    P0: np.ndarray
    phys: Callable[[np.ndarray], np.ndarray]
    r_data: Callable[[np.ndarray], np.ndarray]


def _map(data: Callable[[np.ndarray], np.ndarray], params: list[Param],
         start: np.ndarray | None, prior_cov: np.ndarray | None, max_nfev: int,
         blocks: list[np.ndarray] | None) -> _Map:
    """Minimise the objective of the module docstring (trf, 2-point Jacobian), the data
    weights w re-estimated from the residuals of the first solution."""
    p = len(params)
    z0 = np.array([q.to_z(q.prior) for q in params])
    zs = z0.copy() if start is None else np.array([q.to_z(v) for q, v in zip(params, start,
                                                                             strict=True)])
    lo = np.array([q.to_z(q.lo) if (q.lo > 0 or not q.log) else -np.inf for q in params])
    hi = np.array([q.to_z(q.hi) if np.isfinite(q.hi) else np.inf for q in params])
    zs = np.clip(zs, np.where(np.isfinite(lo), lo + 1e-9, lo), np.where(np.isfinite(hi), hi - 1e-9,
                                                                          hi))
    P0 = prior_cov if prior_cov is not None else np.diag([q.sd ** 2 for q in params])
    L0 = np.linalg.cholesky(np.linalg.inv(P0) + 1e-12 * np.eye(p)) if p else np.zeros((0, 0))
    seen: dict[bytes, np.ndarray] = {}

    def phys(z: np.ndarray) -> np.ndarray:
        return np.array([q.from_z(float(v)) for q, v in zip(params, z, strict=True)])

    def r_data(z: np.ndarray) -> np.ndarray:
        key = np.asarray(z, dtype=float).tobytes()
        r = seen.get(key)
        if r is None:
            r = np.nan_to_num(np.asarray(data(phys(z)), dtype=float), nan=30.0, posinf=30.0,
                              neginf=-30.0)
            seen[key] = r
            if len(seen) > CACHE:
                del seen[next(iter(seen))]
        return r

    def r_all(z: np.ndarray, w: np.ndarray) -> np.ndarray:
        return np.concatenate([r_data(z) / np.sqrt(w), L0.T @ (z - z0)])

    r = r_data(zs)
    w = np.ones(r.size)
    z = zs
    nfev = 0
    for it in range(2):
        sol = optimize.least_squares(lambda zz, ww=w: r_all(zz, ww), z, bounds=(lo, hi),
                                     method="trf", x_scale=1.0,
                                     max_nfev=max_nfev if it == 0 else max(5, max_nfev // 4),
                                     xtol=1e-5, ftol=1e-7)
        nfev += int(sol.nfev)
        if np.all(np.isfinite(sol.x)):
            z = sol.x
        r = r_data(z)
        w_new, scale2, ti = _weights(r, blocks, p)
        converged = bool(np.all(np.abs(w_new / w - 1.0) < 0.1))
        w = w_new
        if converged:
            break
    return _Map(z, w, r, scale2, ti, nfev, P0, phys, r_data)


def map_point(data: Callable[[np.ndarray], np.ndarray], params: list[Param],
              start: np.ndarray | None = None, *, prior_cov: np.ndarray | None = None,
              max_nfev: int = 60, blocks: list[np.ndarray] | None = None) -> np.ndarray:
    """The values (physical) of :func:`solve`'s estimate without its covariance (which costs
    2 p more evaluations of ``data``): a start point for a later :func:`solve`."""
    m = _map(data, params, start, prior_cov, max_nfev, blocks)
    return m.phys(m.z)


def solve(
    data: Callable[[np.ndarray], np.ndarray],
    params: list[Param],
    start: np.ndarray | None = None,
    *,
    prior_cov: np.ndarray | None = None,
    held: list[Param] | None = None,
    data_held: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    held_cov: np.ndarray | None = None,
    max_nfev: int = 60,
    blocks: list[np.ndarray] | None = None,
) -> Estimate:
    """MAP fit of ``params`` (see the module docstring).

    ``data(theta)`` returns the normalised data residuals for physical values ``theta``
    (non-finite entries are treated as large residuals; a pure function of ``theta``: a
    point evaluated again is taken from a cache of :data:`CACHE`). ``prior_cov`` (p, p)
    overrides the diagonal prior (sd^2) in z. ``held``, ``data_held(theta, h)`` and
    ``held_cov`` (in the held constants' z) describe constants held at their prior whose
    uncertainty is propagated. ``blocks`` (index arrays into the data residual): each
    block's own autocorrelation time and scale (channels of different kinds); default one
    block. Never raises on a failed optimisation: the best point found is returned.
    """
    p = len(params)
    m = _map(data, params, start, prior_cov, max_nfev, blocks)
    z, w, r, P0, phys, r_data = m.z, m.w, m.r, m.P0, m.phys, m.r_data
    J = _jacobian(r_data, z)
    J /= np.sqrt(w)[:, None]
    Lam0 = np.linalg.inv(P0)
    info = J.T @ J + Lam0
    cov = np.linalg.inv(info)
    cov = 0.5 * (cov + cov.T)
    cov_data = cov.copy()
    share = np.zeros(p)
    if held and data_held is not None and held_cov is not None and len(held):
        h0 = np.array([q.to_z(q.prior) for q in held])

        def r_h(hz: np.ndarray) -> np.ndarray:
            hv = np.array([q.from_z(float(v)) for q, v in zip(held, hz, strict=True)])
            rr = np.asarray(data_held(phys(z), hv), dtype=float)
            return np.nan_to_num(rr, nan=30.0, posinf=30.0, neginf=-30.0)

        Jh = _jacobian(r_h, h0)
        Jh /= np.sqrt(w)[:, None]
        S = -cov @ (J.T @ Jh)
        add = S @ held_cov @ S.T
        cov = cov + 0.5 * (add + add.T)
        share = np.diag(add) / np.maximum(np.diag(cov), 1e-300)
    ratio = np.diag(cov) / np.maximum(np.diag(P0), 1e-300)
    sdz = np.sqrt(np.maximum(np.diag(cov), 0.0))
    values = phys(z)
    ident = np.zeros(p, dtype=bool)
    for j, q in enumerate(params):
        lo95, hi95 = q.interval(float(z[j]), float(sdz[j]))
        half = 0.5 * (hi95 - lo95)
        ident[j] = ratio[j] < INFO_RATIO and half < REL_CI * max(abs(values[j]), 1e-300)
    Jn = J / np.maximum(np.linalg.norm(J, axis=0), 1e-300) if J.size else J
    sv = np.linalg.svd(Jn, compute_uv=False) if Jn.size else np.array([1.0])
    cond = float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else math.inf
    return Estimate(params=params, values=values, z=z, cov_z=cov, cov_z_data=cov_data,
                    identified=ident, info_ratio=ratio, correlation=_corr(cov), condition=cond,
                    tau_int=m.tau_int, scale2=m.scale2, nfev=m.nfev, cost=float(r @ r),
                    held_share=share)


def _weights(r: np.ndarray, blocks: list[np.ndarray] | None, p: int
             ) -> tuple[np.ndarray, float, float]:
    """Per residual: the variance scale w = s^2 tau_int of its block (s^2 >= 1); also the
    largest s^2 and tau_int over the blocks (for the record)."""
    w = np.ones(r.size)
    s2_max, ti_max = 1.0, 1.0
    for idx in blocks or [np.arange(r.size)]:
        rb = r[idx]
        if rb.size <= p + 2:
            continue
        s2 = max(float(rb @ rb) / (rb.size - p), 1.0)
        ti = tau_int(rb)
        w[idx] = s2 * ti
        s2_max, ti_max = max(s2_max, s2), max(ti_max, ti)
    return w, s2_max, ti_max
