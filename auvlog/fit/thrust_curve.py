"""Thrust curve F = C_n n|n| (eq. 38) from bollard (tank) data, by weighted least squares.

Units: shaft speed n in rev/s (signed, + forward), thrust F in N, C_n in N/(rev/s)^2,
dead zone n_0 in rev/s.

Models (per thruster), fitted to the same rows with the same weights:

* ``symmetric``:  F = C_n n|n|  (eq. 38): the **headline**, and what a vehicle file gets;
* ``asymmetric``: F = C_fwd n|n| for n > 0, C_rev n|n| for n < 0: eq. (38) per direction,
  the headline with ``asymmetric=True``; fitted whenever both directions have enough
  speed steps, so its per-direction intervals are always reported;
* an **extra** ``+dead-zone`` model (n|n| replaced by sign(n) max(|n| - n_0, 0)^2, one n_0
  for both directions), reported with its label and never the headline: its coefficient is
  that of (|n| - n_0)^2, not of eq. (38), and a vehicle's thrust law has no dead zone.

The information criterion (AICc by default, or BIC; Gaussian likelihood of the weighted
residuals, k = p + 1) of every model is reported, and ``preferred`` names the lowest; it
informs, it never changes the headline. On a time series with holds (:func:`steady_holds`)
the rows are the holds' steady thrusts, so the criterion counts effective samples.

Weights. Bollard thrust noise grows with thrust (load-cell nonlinearity, turbulence and
tank recirculation scale with the flow, and the ESC speed ripple enters through F ~ n^2),
while a force floor (resolution, tare drift) remains at low thrust. So each row gets
``w_i = 1 / sigma_i^2`` with ``sigma_i = a + b |F_hat_i|``: a two-stage (feasible) WLS.
Stage 1 is an ordinary least-squares fit of the fwd/rev curve; a, b >= 0 come from a
non-negative regression of |r_i| on [1, |F_hat_i|]; sigma_i is floored at 5 % of its
largest value so that no row dominates. The weights use the *fitted* thrust F_hat, not the
measured F, because weights built from noisy measurements are correlated with the noise and
bias C_n low. Only the relative weights matter: the noise scale is estimated from the
weighted residuals (s^2 = sum w r^2 / (N - p)), and the 95 % intervals are
t(0.975, N - p) standard errors from s^2 (J^T W J)^-1, J the model Jacobian (it includes
n_0 when a dead zone is fitted). A column ``F_sd`` (N) in the data, e.g. the standard
deviation of the samples averaged into each speed step, replaces the variance model
(``w = 1/F_sd^2``); ``weighting="uniform"`` gives ordinary least squares. Columns
``F_sys_*`` (N) are errors shared by all rows (one sd; e.g. the loss transient's beta and
tau of :func:`steady_holds`): with theta = G F, G = (J^T W J)^-1 J^T W, each adds
(G f)(G f)^T to the covariance: they do not average out over rows.

R^2 is 1 - sum (F - F_hat)^2 / sum (F - mean F)^2, unweighted, over the rows used.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd
from scipy import optimize, stats

from auvlog.errors import FitError, MappingError

Criterion = Literal["aicc", "bic"]
Weighting = Literal["auto", "uniform"]

MIN_SPEED_STEPS = 3
"""Fewest distinct non-zero |n| values a thruster needs (per direction for fwd/rev)."""

_SIGMA_FLOOR = 0.05


@dataclass(frozen=True)
class ThrustCurveFit:
    """Fit of eq. (38) for one thruster. C in N/(rev/s)^2, dead zone in rev/s.

    ``C_n`` (and its interval) is the single coefficient for both directions: for an
    asymmetric model, the fit of the symmetric model with the same dead-zone choice.
    ``C_n_eq38`` is the fit of eq. (38) exactly (symmetric, no dead zone), the value for a
    vehicle file, whose thrust law has neither. ``r2``, ``rmse`` and ``residuals`` are those
    of the chosen ``model``; ``r2_fwd``/``r2_rev`` are its R^2 over each direction's rows.
    """

    thruster: int | str
    model: str
    C_n: float
    C_n_ci95: tuple[float, float]
    r2: float
    n_points: int
    n_excluded: int
    aic: dict[str, float]
    criterion: str = "aicc"
    C_n_fwd: float | None = None
    C_n_fwd_ci95: tuple[float, float] | None = None
    C_n_rev: float | None = None
    C_n_rev_ci95: tuple[float, float] | None = None
    dead_zone: float | None = None
    dead_zone_ci95: tuple[float, float] | None = None
    C_n_eq38: float = math.nan
    C_n_eq38_ci95: tuple[float, float] = (math.nan, math.nan)
    r2_fwd: float = math.nan
    r2_rev: float = math.nan
    rmse: float = math.nan
    preferred: str = ""
    """The model the criterion prefers (information only; the headline is ``model``)."""
    dead_zone_model: str = ""
    """Label of the extra dead-zone model (``dead_zone`` is its n_0 [rev/s])."""
    dead_zone_C_n: float | None = None
    """Coefficient of (|n| - n_0)^2 in the extra dead-zone model (not eq. 38's C_n)."""
    n_holds: int = 0
    """Steady holds the rows came from (0: rows are independent points)."""
    n_unsettled: int | None = 0  # None: tau not identified, so no settling verdict
    """Holds shorter than three loss time constants (extrapolated to steady state)."""
    n: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False, compare=False)
    F: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False, compare=False)
    residuals: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False, compare=False)

    @property
    def asymmetric(self) -> bool:
        return self.model == "asymmetric"

    def predict(self, n: np.ndarray) -> np.ndarray:
        """Thrust (N) of the headline model (eq. 38, per direction when asymmetric) at shaft
        speeds ``n`` (rev/s)."""
        n = np.asarray(n, dtype=float)
        u = n * np.abs(n)
        if self.asymmetric and self.C_n_fwd is not None and self.C_n_rev is not None:
            return np.where(n > 0, self.C_n_fwd, self.C_n_rev) * u
        return self.C_n * u

    def to_dict(self, *, full: bool = False) -> dict[str, Any]:
        """The ``--json`` entry: the headline model and C_n (eq. 38) with its interval, the
        per-direction coefficients with intervals, the extra dead-zone model, R^2.

        ``full=True`` adds the criterion values, R^2 per direction, RMSE and point counts.
        """
        out: dict[str, Any] = {"model": self.model, "C_n": self.C_n,
                               "C_n_ci95": list(self.C_n_ci95), "r2": self.r2}
        if self.C_n_fwd is not None:
            out.update(C_n_fwd=self.C_n_fwd, C_n_fwd_ci95=list(self.C_n_fwd_ci95 or ()),
                       C_n_rev=self.C_n_rev, C_n_rev_ci95=list(self.C_n_rev_ci95 or ()))
        if self.dead_zone is not None:
            out["extra_model"] = {"name": self.dead_zone_model, "dead_zone": self.dead_zone,
                                  "dead_zone_ci95": list(self.dead_zone_ci95 or ()),
                                  "C_dz": self.dead_zone_C_n,
                                  "note": "coefficient of (|n| - n0)^2, not eq. 38's C_n"}
        if self.n_holds:
            out.update(n_holds=self.n_holds, n_unsettled=self.n_unsettled)
        if full:
            out.update(
                C_n_eq38=self.C_n_eq38,
                C_n_eq38_ci95=list(self.C_n_eq38_ci95),
                r2_fwd=self.r2_fwd,
                r2_rev=self.r2_rev,
                preferred=self.preferred,
                criterion=self.criterion,
                aic=dict(self.aic),
                rmse=self.rmse,
                n_points=self.n_points,
                n_excluded=self.n_excluded,
            )
        return out


# ----------------------------------------------------------------------------- numerics
def _basis(n: np.ndarray, n0: float = 0.0) -> np.ndarray:
    """sign(n) max(|n| - n0, 0)^2; n|n| for n0 = 0 (eq. 38)."""
    a = np.maximum(np.abs(n) - n0, 0.0)
    return np.sign(n) * a * a


def _dead_zone_max(speeds: np.ndarray) -> float:
    """Largest dead zone tried (rev/s): half the top speed, leaving >= 3 speed steps above it."""
    return float(min(0.5 * speeds[-1], speeds[-4]))


def wls_through_origin(u: np.ndarray, F: np.ndarray, w: np.ndarray) -> float:
    """Weighted least squares of F = C u: C = sum(w u F) / sum(w u^2)."""
    return float(np.sum(w * u * F) / np.sum(w * u * u))


@dataclass
class _Candidate:
    name: str
    params: np.ndarray  # C (sym) or C_fwd, C_rev; then n0 if dead zone
    cov: np.ndarray
    fitted: np.ndarray
    ssw: float  # sum w r^2
    p: int
    dead_zone: bool
    asymmetric: bool
    ic: float = math.nan


def _design(n: np.ndarray, n0: float, asymmetric: bool) -> np.ndarray:
    u = _basis(n, n0)
    if asymmetric:
        return np.column_stack([np.where(n > 0, u, 0.0), np.where(n < 0, u, 0.0)])
    return u[:, None]


def _linear(n: np.ndarray, F: np.ndarray, w: np.ndarray, n0: float, asymmetric: bool):
    """Closed-form WLS of F on the (fwd/rev) basis at a fixed dead zone n0."""
    X = _design(n, n0, asymmetric)
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(X * sw[:, None], F * sw, rcond=None)
    fitted = X @ coef
    return coef, fitted, float(np.sum(w * (F - fitted) ** 2))


def _fit_candidate(
    n: np.ndarray, F: np.ndarray, w: np.ndarray, *, asymmetric: bool, dead_zone: bool,
    modes: np.ndarray | None = None,
) -> _Candidate:
    name = ("asymmetric" if asymmetric else "symmetric") + ("+dead-zone" if dead_zone else "")
    n0 = 0.0
    if dead_zone:
        # Profile the dead zone: a grid over [0, n0_max], then a bounded refinement.
        speeds = np.unique(np.abs(n[n != 0]))
        n0_max = _dead_zone_max(speeds)

        def profile(x: float) -> float:
            return _linear(n, F, w, x, asymmetric)[2]

        grid = np.linspace(0.0, n0_max, 41)
        vals = np.array([profile(x) for x in grid])
        i = int(np.argmin(vals))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        res = optimize.minimize_scalar(
            profile, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6 * max(n0_max, 1e-12)}
        )
        n0 = float(res.x) if res.fun <= vals[i] else float(grid[i])
    coef, fitted, ssw = _linear(n, F, w, n0, asymmetric)
    # Jacobian of the model in all parameters (C's, then n0): covariance s^2 (J^T W J)^-1.
    J = _design(n, n0, asymmetric)
    params = coef
    if dead_zone:
        a = np.maximum(np.abs(n) - n0, 0.0)
        C_row = np.where(n > 0, coef[0], coef[-1]) if asymmetric else coef[0]
        dn0 = -2.0 * C_row * np.sign(n) * a
        J = np.column_stack([J, dn0])
        params = np.append(coef, n0)
    p = J.shape[1]
    dof = len(F) - p
    s2 = ssw / dof if dof > 0 else math.nan
    JtWJ = J.T @ (J * w[:, None])
    try:
        inv = np.linalg.inv(JtWJ)
    except np.linalg.LinAlgError:
        inv = np.full((p, p), math.nan)
    cov = s2 * inv
    if modes is not None:  # errors shared by all rows: the parameters move by G f_m
        G = inv @ (J * w[:, None]).T @ modes
        cov = cov + G @ G.T
    return _Candidate(name, params, cov, fitted, ssw, p, dead_zone, asymmetric)


def _information(c: _Candidate, w: np.ndarray, criterion: Criterion) -> float:
    """AICc or BIC from the Gaussian log-likelihood with relative weights, k = p + 1."""
    N = len(w)
    sigma2 = max(c.ssw / N, np.finfo(float).tiny)
    loglik = -0.5 * N * (math.log(2 * math.pi * sigma2) + 1.0) + 0.5 * float(np.sum(np.log(w)))
    k = c.p + 1
    if criterion == "bic":
        return -2.0 * loglik + k * math.log(N)
    if N - k - 1 <= 0:
        return math.inf
    return -2.0 * loglik + 2.0 * k + 2.0 * k * (k + 1) / (N - k - 1)


def _variance_weights(
    n: np.ndarray, F: np.ndarray, asymmetric: bool, dead_zone: bool
) -> np.ndarray:
    """Stage-1 OLS of the most general candidate, then sigma_i = a + b |F_hat_i| (nnls on |r|)."""
    ones = np.ones_like(F)
    fitted = _fit_candidate(n, F, ones, asymmetric=asymmetric, dead_zone=dead_zone).fitted
    r = np.abs(F - fitted)
    A = np.column_stack([ones, np.abs(fitted)])
    (a, b), _ = optimize.nnls(A, r)
    sigma = a + b * np.abs(fitted)
    top = float(np.max(sigma))
    if not np.isfinite(top) or top <= 0:
        return ones
    sigma = np.maximum(sigma, _SIGMA_FLOOR * top)
    w = 1.0 / sigma**2
    return w / np.mean(w)


def _ci(value: float, var: float, t: float) -> tuple[float, float]:
    half = t * math.sqrt(var) if var >= 0 else math.nan
    return (value - half, value + half)


def _r2(F: np.ndarray, fitted: np.ndarray) -> float:
    ss_tot = float(np.sum((F - F.mean()) ** 2))
    ss_res = float(np.sum((F - fitted) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan


def _fit_one(
    tid: int | str,
    n: np.ndarray,
    F: np.ndarray,
    w_given: np.ndarray | None,
    modes: np.ndarray | None,
    n_excluded: int,
    *,
    asymmetric: bool,
    dead_zone: bool | None,
    criterion: Criterion,
    weighting: Weighting,
    where: str | None,
) -> ThrustCurveFit:
    field_ = f"thruster {tid}"
    if len(n) == 0:
        raise FitError("no usable rows (all excluded or not finite)", path=where, field=field_)
    spinning = n != 0
    if not np.any(spinning):
        raise FitError(
            f"never spins: all {len(n)} shaft speeds are 0, nothing to fit",
            path=where,
            field=field_,
        )
    speeds = np.unique(np.abs(n[spinning]))
    if len(speeds) < MIN_SPEED_STEPS:
        steps = ", ".join(f"{s:.4g}" for s in speeds)
        raise FitError(
            f"only {len(speeds)} distinct shaft speed(s) ({steps} rev/s); the n|n| curve needs "
            f"at least {MIN_SPEED_STEPS} speed steps",
            path=where,
            field=field_,
        )
    fwd_steps = len(np.unique(n[n > 0]))
    rev_steps = len(np.unique(n[n < 0]))
    can_asym = fwd_steps >= MIN_SPEED_STEPS and rev_steps >= MIN_SPEED_STEPS
    if asymmetric and not can_asym:
        raise FitError(
            f"separate forward/reverse coefficients need {MIN_SPEED_STEPS} speed steps in each "
            f"direction; got {fwd_steps} forward and {rev_steps} reverse",
            path=where,
            field=field_,
        )
    can_dz = len(speeds) >= MIN_SPEED_STEPS + 2
    if dead_zone is True and not can_dz:
        raise FitError(
            f"a dead zone needs at least {MIN_SPEED_STEPS + 2} speed steps, got {len(speeds)}",
            path=where,
            field=field_,
        )

    if w_given is not None:
        w = w_given / np.mean(w_given)
    elif weighting == "uniform":
        w = np.ones_like(F)
    else:
        w = _variance_weights(n, F, can_asym, can_dz and dead_zone is not False)

    cands: dict[str, _Candidate] = {}
    for a in [False, True] if can_asym else [False]:
        for d in [False, True] if (can_dz and dead_zone is not False) else [False]:
            c = _fit_candidate(n, F, w, asymmetric=a, dead_zone=d, modes=modes)
            c.ic = _information(c, w, criterion)
            cands[c.name] = c

    def physical(c: _Candidate) -> str | None:
        ncoef = 2 if c.asymmetric else 1
        labels = ["C_n_fwd", "C_n_rev"] if c.asymmetric else ["C_n"]
        for lab, val in zip(labels, c.params[:ncoef], strict=True):
            if not np.isfinite(val) or val <= 0:
                return (
                    f"fitted {lab} = {val:.4g} N/(rev/s)^2 is not positive (non-physical); "
                    "is the thrust sign reversed, or does the thrust not follow the speed?"
                )
        if c.dead_zone:
            n0 = float(c.params[-1])
            if n0 >= 0.999 * _dead_zone_max(speeds):
                return f"dead zone ran to its bound ({n0:.4g} rev/s): the data do not support it"
        return None

    def t_of(c: _Candidate) -> float:
        return float(stats.t.ppf(0.975, max(len(F) - c.p, 1)))

    head = cands["asymmetric" if asymmetric else "symmetric"]
    for c in [cands["symmetric"], head]:
        msg = physical(c)
        if msg:
            raise FitError(f"{c.name} model: {msg}", path=where, field=field_)
    sym = cands["symmetric"]
    C_n = float(sym.params[0])
    C_ci = _ci(C_n, float(sym.cov[0, 0]), t_of(sym))
    if not C_ci[0] > 0:
        raise FitError(
            f"C_n = {C_n:.4g} N/(rev/s)^2 with 95 % interval [{C_ci[0]:.4g}, {C_ci[1]:.4g}] "
            "includes 0: the thrust is not distinguishable from noise",
            path=where,
            field=field_,
        )
    ok = {name: c for name, c in cands.items() if physical(c) is None}
    preferred = min(ok.values(), key=lambda c: c.ic).name
    resid = F - head.fitted
    extra: dict[str, Any] = {}
    if "asymmetric" in cands and physical(cands["asymmetric"]) is None:
        c = cands["asymmetric"]
        extra.update(
            C_n_fwd=float(c.params[0]),
            C_n_fwd_ci95=_ci(float(c.params[0]), float(c.cov[0, 0]), t_of(c)),
            C_n_rev=float(c.params[1]),
            C_n_rev_ci95=_ci(float(c.params[1]), float(c.cov[1, 1]), t_of(c)),
        )
    dz = cands.get(head.name + "+dead-zone")
    if dz is not None and physical(dz) is None:
        extra.update(
            dead_zone=float(dz.params[-1]),
            dead_zone_ci95=_ci(float(dz.params[-1]), float(dz.cov[-1, -1]), t_of(dz)),
            dead_zone_model=dz.name,
            dead_zone_C_n=float(dz.params[0]),
        )
    return ThrustCurveFit(
        thruster=tid,
        model=head.name,
        C_n=C_n,
        C_n_ci95=C_ci,
        r2=_r2(F, head.fitted),
        r2_fwd=_r2(F[n > 0], head.fitted[n > 0]) if np.sum(n > 0) > 1 else math.nan,
        r2_rev=_r2(F[n < 0], head.fitted[n < 0]) if np.sum(n < 0) > 1 else math.nan,
        C_n_eq38=C_n,
        C_n_eq38_ci95=C_ci,
        preferred=preferred,
        n_points=len(F),
        n_excluded=n_excluded,
        aic={name: c.ic for name, c in cands.items()},
        criterion=criterion,
        rmse=float(np.sqrt(np.mean(resid**2))),
        n=n.copy(),
        F=F.copy(),
        residuals=resid,
        **extra,
    )


def fit_thrust_curve(
    data: pd.DataFrame,
    *,
    asymmetric: bool | None = False,
    dead_zone: bool | None = None,
    criterion: Criterion = "aicc",
    weighting: Weighting = "auto",
    source: str | None = None,
) -> dict[int | str, ThrustCurveFit]:
    """Fit F = C_n n|n| (eq. 38) per thruster; see the module docstring for the weights.

    ``data`` has columns ``thruster`` (id), ``n`` (rev/s, signed), ``F`` (N), and optionally
    ``F_sd`` (N, per-row thrust standard deviation, gives w = 1/F_sd^2), ``excluded``
    (bool: rows a reader flagged, e.g. a zeroed dead band; counted in ``n_excluded``) and
    ``t`` (s): a time series, reduced first to its steady holds
    (:func:`auvlog.fit.tank.steady_holds`; without such holds the rows are independent
    points). Rows with non-finite n or F are excluded and counted.

    ``asymmetric``: the headline is eq. (38) per direction (default: one C_n; the
    per-direction fit is reported either way when both directions have the steps).
    ``dead_zone``: ``False`` skips the extra dead-zone model (never the headline).
    ``criterion``: ``"aicc"`` or ``"bic"``, reported. ``source`` names the file in errors.
    Raises :class:`FitError` for a single speed step, a thruster that never spins, or a
    non-positive C_n; :class:`MappingError` for a missing column.
    """
    for col in ("thruster", "n", "F"):
        if col not in data.columns:
            raise MappingError(
                f"missing column (have {', '.join(map(str, data.columns))})", path=source, field=col
            )
    if criterion not in ("aicc", "bic"):
        raise FitError(f"unknown criterion {criterion!r}, expected 'aicc' or 'bic'", path=source)
    if weighting not in ("auto", "uniform"):
        raise FitError(
            f"unknown weighting {weighting!r}, expected 'auto' or 'uniform'", path=source
        )
    if len(data) == 0:
        raise FitError("no rows", path=source)
    holds: dict[Any, tuple[int, int]] = {}
    if "t" in data.columns and "F_sd" not in data.columns:
        from auvlog.fit.tank import steady_holds

        try:
            data = steady_holds(data, source=source)
            holds = data.attrs["holds"]
        except FitError:
            data = data.drop(columns="t")  # no holds of >= 5 samples: independent points
    n_all = pd.to_numeric(data["n"], errors="coerce").to_numpy(dtype=float)
    F_all = pd.to_numeric(data["F"], errors="coerce").to_numpy(dtype=float)
    keep = np.isfinite(n_all) & np.isfinite(F_all)
    sd_all: np.ndarray | None = None
    if "F_sd" in data.columns:
        sd_all = pd.to_numeric(data["F_sd"], errors="coerce").to_numpy(dtype=float)
        keep &= np.isfinite(sd_all) & (sd_all > 0)
    sys_cols = [c for c in data.columns if str(c).startswith("F_sys_")]
    modes_all = data[sys_cols].to_numpy(dtype=float) if sys_cols else None
    if modes_all is not None:
        keep &= np.all(np.isfinite(modes_all), axis=1)
    if "excluded" in data.columns:
        keep &= ~data["excluded"].fillna(False).to_numpy(dtype=bool)
    ids = data["thruster"].to_numpy()
    out: dict[int | str, ThrustCurveFit] = {}
    for tid in pd.unique(ids):
        rows = ids == tid
        use = rows & keep
        key: int | str = int(tid) if isinstance(tid, int | np.integer) else str(tid)
        out[key] = _fit_one(
            key,
            n_all[use],
            F_all[use],
            None if sd_all is None else 1.0 / sd_all[use] ** 2,
            None if modes_all is None else modes_all[use],
            int(np.sum(rows & ~keep)),
            asymmetric=bool(asymmetric),
            dead_zone=dead_zone,
            criterion=criterion,
            weighting=weighting,
            where=source,
        )
        if tid in holds:
            out[key] = dataclasses.replace(out[key], n_holds=holds[tid][0],
                                           n_unsettled=holds[tid][1])
    return out


def fits_to_json(fits: dict[int | str, ThrustCurveFit], *, full: bool = False) -> dict[str, Any]:
    """``{"thrusters": {"1": {...}, ...}}`` (see :meth:`ThrustCurveFit.to_dict`)."""
    return {"thrusters": {str(k): f.to_dict(full=full) for k, f in fits.items()}}
