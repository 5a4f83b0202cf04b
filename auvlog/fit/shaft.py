"""Shaft constants K_1, K_n, J_m (eq. 41) of one thruster by a prediction-error Kalman filter.

Eq. (41), n in rev/s, torques in N m:

.. math::

    2 \\pi J_m \\dot n = Q_m(t, n) - K_1 n|n| - K_2 \\Delta_T - 2 \\pi K_n n

The motor moment is affine in the *true* shaft speed, ``Q_m = a(t) + g(t) n``, clipped at
``lim`` when ``lim > 0``:

* logged current: ``a = K_t I``, ``g = 0`` (the ESC's speed noise is already in the current);
* the ESC's speed loop (docs/model.md), ``n_r = sgn(T_pd) sqrt(|T_pd| / C_n)``:
  ``a = K_1 n_r|n_r| + 2 pi K_n n_r + k_speed n_r``, ``g = -k_speed`` with the vehicle file's
  constants, clipped at the ESC's torque limit;
* voltage: ``a = K_t V / R_a``, ``g = -2 pi K_t K_e / R_a`` (DC motor, K_t = K_e).

Writing the ESC law (or the back-EMF) as a function of the filter's state, not of the logged
speed, is the errors-in-variables treatment: the ESC read its own sensor, so the logged
speed's noise must not enter the torque (at k_speed = 5 N m/(rev/s) a 0.03 rev/s rpm noise
would be 0.15 N m of torque noise, correlated with the measurement noise). What the ESC's
own sensor noise and the torque between log samples do to the shaft is process noise of
the filter: its variance rate ``q`` [(rev/s)^2/s] and the rpm noise variance ``R``
[(rev/s)^2] are maximum-likelihood estimates (innovation likelihood).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import optimize

from auvlog.fit.estimation import Estimate, Param, map_point, solve
from auvlog.fit.priors import Priors

TWO_PI = 2.0 * math.pi


@njit(cache=True)
def _accel(n, a, g, lim, delta, K1, Kn, J, K2):
    """Eq. (41): dn/dt [rev/s^2] and d(dn/dt)/dn [1/s] at shaft speed ``n``."""
    Q = a + g * n
    dQ = g
    if lim > 0.0 and abs(Q) > lim:
        Q = math.copysign(lim, Q)
        dQ = 0.0
    inv = 1.0 / (TWO_PI * J)
    f = (Q - K1 * n * abs(n) - K2 * delta - TWO_PI * Kn * n) * inv
    df = (dQ - 2.0 * K1 * abs(n) - TWO_PI * Kn) * inv
    return f, df


@njit(cache=True)
def shaft_filter(t, y, a, g, lim, delta, theta, q, R, h_max, out_e, out_s, out_n, out_p):
    """Extended Kalman filter of eq. (41) over one log segment.

    ``t`` (N,) [s]; ``y`` (N,) logged shaft speed [rev/s] (NaN: no update); ``a``, ``g``
    (N,) the affine torque model [N m, N m/(rev/s)], ``lim`` [N m] its clip (0: none),
    ``delta`` (N,) thrust loss [N], all linear between samples; ``theta`` = [K_1, K_n,
    J_m, K_2]. The mean is propagated by RK4 (sub-steps <= ``h_max`` s), the variance by
    the linearised flow plus ``q`` dt. Outputs per sample: innovation ``out_e`` [rev/s]
    and its standard deviation ``out_s`` (NaN where y is missing), the filtered speed
    ``out_n`` and its variance ``out_p``. Returns False when the state blows up.
    """
    K1, Kn, J, K2 = theta[0], theta[1], theta[2], theta[3]
    N = t.shape[0]
    n = y[0] if math.isfinite(y[0]) else 0.0
    P = R
    for k in range(N):
        if k > 0:
            dt = t[k] - t[k - 1]
            sub = max(1, math.ceil(dt / h_max - 1e-9))
            h = dt / sub
            lam = 0.0
            for s in range(sub):
                b0 = s / sub
                bh = (s + 0.5) / sub
                b1 = (s + 1.0) / sub
                a0 = a[k - 1] + b0 * (a[k] - a[k - 1])
                ah = a[k - 1] + bh * (a[k] - a[k - 1])
                a1 = a[k - 1] + b1 * (a[k] - a[k - 1])
                g0 = g[k - 1] + b0 * (g[k] - g[k - 1])
                gh = g[k - 1] + bh * (g[k] - g[k - 1])
                g1 = g[k - 1] + b1 * (g[k] - g[k - 1])
                d0 = delta[k - 1] + b0 * (delta[k] - delta[k - 1])
                dh = delta[k - 1] + bh * (delta[k] - delta[k - 1])
                d1 = delta[k - 1] + b1 * (delta[k] - delta[k - 1])
                k1, j1 = _accel(n, a0, g0, lim, d0, K1, Kn, J, K2)
                k2, _ = _accel(n + 0.5 * h * k1, ah, gh, lim, dh, K1, Kn, J, K2)
                k3, _ = _accel(n + 0.5 * h * k2, ah, gh, lim, dh, K1, Kn, J, K2)
                k4, _ = _accel(n + h * k3, a1, g1, lim, d1, K1, Kn, J, K2)
                n += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                lam += j1 * h
            # variance: linearised flow exp(int df dt), plus the process noise
            phi = math.exp(max(lam, -50.0))
            P = phi * phi * P + q * dt
            if not math.isfinite(n) or abs(n) > 1e3:
                for kk in range(k, N):
                    out_e[kk] = math.nan
                    out_s[kk] = math.nan
                    out_n[kk] = math.nan
                    out_p[kk] = math.nan
                return False
        if math.isfinite(y[k]):
            S = max(P + R, 1e-14)
            e = y[k] - n
            out_e[k] = e
            out_s[k] = math.sqrt(S)
            gain = P / S
            n += gain * e
            P *= 1.0 - gain
        else:
            out_e[k] = math.nan
            out_s[k] = math.nan
        out_n[k] = n
        out_p[k] = P
    return True


# ----------------------------------------------------------------------------- fitting
H_MAX = 0.05
"""Longest RK4 sub-step [s]: the speed loop's closed-loop pole is near -6 1/s."""
SHAFT_PARAMS = ("K_1", "K_n", "J_m", "K_2")


@dataclass
class ShaftSegment:
    """Native-rate samples of one thruster without gaps: time [s], logged speed [rev/s],
    torque model ``a`` [N m], ``g`` [N m/(rev/s)] and thrust loss [N]."""

    t: np.ndarray
    y: np.ndarray
    a: np.ndarray
    g: np.ndarray
    delta: np.ndarray


@dataclass
class ShaftResult:
    """The shaft fit of one thruster: estimate, filter noise model, RMSE of the innovations."""

    estimate: Estimate
    q: float
    R: float
    rmse: float
    step_ratio: float
    """sqrt(q dt) / RMS speed: how much of the speed the unlogged torque drives per sample."""


class ShaftModel:
    """Normalised innovations of eq. (41) over the segments of one thruster."""

    def __init__(self, segs: list[ShaftSegment], lim: float) -> None:
        self.segs = segs
        self.lim = lim
        d = np.concatenate([np.diff(s.y[np.isfinite(s.y)]) for s in segs])
        sig = float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0)) if d.size else 0.01
        self.R0 = max(sig, 1e-4) ** 2
        self.dt = float(np.median(np.concatenate([np.diff(s.t) for s in segs])))
        self.q = self.R0 / self.dt
        self.R = self.R0
        self.nfev = 0

    def run(self, theta: np.ndarray, s: float = 0.0, dg: float = 0.0
            ) -> tuple[np.ndarray, np.ndarray]:
        es, ss = [], []
        for sg in self.segs:
            N = sg.t.size
            e, sd, n, p = (np.empty(N) for _ in range(4))
            shaft_filter(sg.t, sg.y, (1.0 + s) * sg.a, sg.g + dg, self.lim, sg.delta, theta,
                         self.q, self.R, H_MAX, e, sd, n, p)
            self.nfev += 1
            es.append(e)
            ss.append(sd)
        return np.concatenate(es), np.concatenate(ss)

    def normalised(self, theta: np.ndarray, s: float = 0.0, dg: float = 0.0) -> np.ndarray:
        e, sd = self.run(theta, s, dg)
        return e / sd

    def tune(self, theta: np.ndarray) -> None:
        """Maximum-likelihood q, R (innovation likelihood, Nelder-Mead in log q, log R)."""
        def nll(z: np.ndarray) -> float:
            self.q, self.R = math.exp(z[0]), math.exp(z[1])
            e, sd = self.run(theta)
            ok = np.isfinite(e) & np.isfinite(sd) & (sd > 0)
            v = float(np.sum(2.0 * np.log(sd[ok]) + (e[ok] / sd[ok]) ** 2))
            return v if math.isfinite(v) else 1e300

        z0 = np.array([math.log(self.q), math.log(self.R)])
        f0 = nll(z0)
        sol = optimize.minimize(nll, z0, method="Nelder-Mead",
                                options={"xatol": 0.05, "fatol": 0.5, "maxfev": 60})
        z = sol.x if sol.fun <= f0 else z0
        self.q = math.exp(z[0])
        # a vanishing measurement variance is a degenerate optimum: floor it
        self.R = max(math.exp(z[1]), 0.01 * self.R0)


def fit_shaft(segs: list[ShaftSegment], lim: float, prior: dict[str, float], priors: Priors,
              fit: tuple[str, ...], *, cal_cov: np.ndarray | None = None,
              start: dict[str, float] | None = None) -> ShaftResult:
    """MAP fit of the constants ``fit`` (of :data:`SHAFT_PARAMS`) of one shaft; the others are
    held at ``prior`` (the vehicle file) with :class:`Priors` sds and, with the torque
    model's calibration covariance ``cal_cov`` (relative scale, slope offset), propagated."""
    model = ShaftModel(segs, lim)
    names = [p for p in SHAFT_PARAMS if p in fit]
    params = [Param(p, prior[p], priors.rel(p), True, 0.05 * prior[p], 20.0 * prior[p])
              for p in names]
    held = [Param(p, prior[p], priors.rel(p), True) for p in SHAFT_PARAMS if p not in fit]
    cal_cov = np.zeros((2, 2)) if cal_cov is None else cal_cov
    cal = [k for k in range(2) if cal_cov[k, k] > 0]
    n_shaft = len(held)
    held += [Param(("torque scale", "torque slope")[k], 0.0, math.sqrt(cal_cov[k, k]), False)
             for k in cal]
    order = list(SHAFT_PARAMS)

    def theta_of(th: np.ndarray, h: np.ndarray | None = None) -> tuple[np.ndarray, float, float]:
        vals = dict(prior)
        vals.update(zip(names, th, strict=True))
        extra = {"torque scale": 0.0, "torque slope": 0.0}
        if h is not None:
            for q, v in zip(held, h, strict=True):
                if q.name in extra:
                    extra[q.name] = float(v)
                else:
                    vals[q.name] = float(v)
        return (np.array([vals[p] for p in order]), extra["torque scale"],
                extra["torque slope"])

    def data(th: np.ndarray) -> np.ndarray:
        return model.normalised(*theta_of(th))

    def data_held(th: np.ndarray, h: np.ndarray) -> np.ndarray:
        return model.normalised(*theta_of(th, h))

    x0 = np.array([(start or prior).get(p, prior[p]) for p in names])
    model.tune(theta_of(x0)[0])
    x1 = map_point(data, params, x0, max_nfev=30)  # a start: its covariance is not needed
    model.tune(theta_of(x1)[0])
    hcov = np.diag([q.sd ** 2 for q in held]) if held else None
    if hcov is not None and cal:
        hcov[n_shaft:, n_shaft:] = cal_cov[np.ix_(cal, cal)]
    est = solve(data, params, x1, held=held, data_held=data_held, held_cov=hcov,
                max_nfev=30)
    e, _ = model.run(theta_of(est.values)[0])
    y = np.concatenate([s.y for s in segs])
    level = float(np.sqrt(np.nanmean(y ** 2)))
    est.nfev = model.nfev
    return ShaftResult(estimate=est, q=model.q, R=model.R,
                       rmse=float(np.sqrt(np.nanmean(e ** 2))),
                       step_ratio=math.sqrt(model.q * model.dt) / max(level, 1e-9))
