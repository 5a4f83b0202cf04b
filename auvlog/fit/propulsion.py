"""Delivered thrust from the vehicle's motion: C_n, tau and the loss scale (eqs. 4, 9, 38, 39).

One *group* of two degrees of freedom is simulated at a time: surge and yaw (u, r; main
thrusters 1, 2) or heave and pitch (w, q; vertical thrusters 3, 4). Per thruster i (SI, n in
rev/s from the log):

* delivered thrust, eqs. (9), (38): F_i = C_n,i n_i|n_i| - Delta_i;
* loss, eq. (39) with its lowest-order forcing: tau_i dDelta_i/dt = lam(u) C_n,i n_i|n_i| -
  Delta_i, lam(u) = lam0 + lam1 |u| (zero at zero thrust, growing with thrust and speed);
* motion, eq. (4): nu_dot = f(nu, theta) + (H_Delta F) / m, H_Delta (eq. 7) taken as free
  entries (the wrench gains), the group's two velocities the states, the other body rates and
  the pitch angle from the log.

The two velocities are the outputs of a scalar Kalman filter each (prediction-error form):
its process noise (variance rate ``q``) covers the force the model lacks, its measurement
variance ``R`` the navigation noise; both are maximum-likelihood estimates.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numba import njit
from scipy import optimize

from auvlog.errors import FitError, MissingChannelError
from auvlog.fit.estimation import Estimate, Param, map_point, solve
from auvlog.fit.priors import Priors, wrench_prior
from auvlog.model.params import (
    BUOYANCY,
    M_Q,
    M_QQ,
    M_R,
    M_U,
    M_UQ,
    M_UW,
    M_W,
    MASS,
    N_UR,
    N_UV,
    N_VV,
    WEIGHT,
    X_QQ,
    X_RR,
    X_UU,
    X_VV,
    X_WW,
    Z_B,
    Z_G,
    Z_UQ,
    Z_UW,
    Z_WW,
    pack,
)
from auvlog.vehicle import Vehicle


@njit(cache=True, inline="always")
def _exo_at(exo, k, k1, b, horiz):
    """Logged [u, v, w, q, r, sin(theta)] at sample k + b (b in 0..1), linear in between
    (the sine only for the vertical group, the one that reads it)."""
    u = exo[k, 0] + b * (exo[k1, 0] - exo[k, 0])
    v = exo[k, 1] + b * (exo[k1, 1] - exo[k, 1])
    w = exo[k, 2] + b * (exo[k1, 2] - exo[k, 2])
    q = exo[k, 3] + b * (exo[k1, 3] - exo[k, 3])
    r = exo[k, 4] + b * (exo[k1, 4] - exo[k, 4])
    s = 0.0 if horiz else math.sin(exo[k, 5] + b * (exo[k1, 5] - exo[k, 5]))
    return u, v, w, q, r, s


@njit(cache=True, inline="always")
def _thrust_at(n_in, k, k1, b, C):
    """Eq. (38) C_n n|n| [N] of the four thrusters at sample k + b."""
    n0 = n_in[k, 0] + b * (n_in[k1, 0] - n_in[k, 0])
    n1 = n_in[k, 1] + b * (n_in[k1, 1] - n_in[k, 1])
    n2 = n_in[k, 2] + b * (n_in[k1, 2] - n_in[k, 2])
    n3 = n_in[k, 3] + b * (n_in[k1, 3] - n_in[k, 3])
    return (C[0] * n0 * abs(n0), C[1] * n1 * abs(n1), C[2] * n2 * abs(n2),
            C[3] * n3 * abs(n3))


@njit(cache=True, inline="always")
def _rhs(horiz, x, ex, F0, lam0, lam1, tau, hda, hdb, P):
    """d/dt of x = (nu_a, nu_b, Delta_1..Delta_4): the group's two rows of eq. (4), i.e. the
    terms of :func:`auvlog.model.dynamics.free_accel` for its velocities in the same order
    (``ex`` from :func:`_exo_at`, ``F0`` from :func:`_thrust_at` at the stage's time), and
    eq. (39); ``hda``, ``hdb``: the two rows of H_Delta (eq. 7)."""
    m = P[MASS]
    if horiz:
        u, v, w, q, r = x[0], ex[1], ex[2], ex[3], x[1]
        # (m - X_udot) du = X_uu u|u| + X_vv v^2 + X_ww w^2 + X_qq q^2 + X_rr r^2
        fa0 = (P[X_UU] * u * abs(u) + P[X_VV] * v * v + P[X_WW] * w * w + P[X_QQ] * q * q
               + P[X_RR] * r * r) / P[M_U]
        # (I_z - N_rdot) dr = N_uv u v + N_v|v| v|v| + N_ur u r
        fb0 = (P[N_UV] * u * v + P[N_VV] * v * abs(v) + P[N_UR] * u * r) / P[M_R]
        ma, mb = P[M_U], P[M_R]
    else:
        u, v, w, q, r = ex[0], ex[1], x[0], x[1], ex[4]
        # (m - Z_wdot) dw = -(m - Z_uq) u q + Z_uw u w + Z_w|w| w|w| + m z_g q^2
        fa0 = (-(m - P[Z_UQ]) * u * q + P[Z_UW] * u * w + P[Z_WW] * w * abs(w)
               + m * P[Z_G] * q * q) / P[M_W]
        # (I_y - M_qdot) dq = M_q|q| q|q| - M_uq u q - M_uw u w - (z_g W - z_b B) sin(theta)
        #                     - m z_g (w q - v r)
        fb0 = (P[M_QQ] * q * abs(q) - P[M_UQ] * u * q - P[M_UW] * u * w
               - (P[Z_G] * P[WEIGHT] - P[Z_B] * P[BUOYANCY]) * ex[5]
               - m * P[Z_G] * (w * q - v * r)) / P[M_Q]
        ma, mb = P[M_W], P[M_Q]
    lam = lam0 + lam1 * abs(u)
    fa = 0.0
    fb = 0.0
    for i in range(4):
        # eqs. (9), (38): F = C_n n|n| - Delta, through H_Delta (eq. 7)
        fa += hda[i] * (F0[i] - x[2 + i])
        fb += hdb[i] * (F0[i] - x[2 + i])
    # eq. (39): tau dDelta/dt = lam(u) C_n n|n| - Delta
    return (fa0 + fa / ma, fb0 + fb / mb, (lam * F0[0] - x[2]) / tau[0],
            (lam * F0[1] - x[3]) / tau[1], (lam * F0[2] - x[4]) / tau[2],
            (lam * F0[3] - x[5]) / tau[3])


@njit(cache=True, inline="always")
def _axpy(x, a, d):
    """x + a d for 6-tuples."""
    return (x[0] + a * d[0], x[1] + a * d[1], x[2] + a * d[2], x[3] + a * d[3],
            x[4] + a * d[4], x[5] + a * d[5])


@njit(cache=True, inline="always")
def _decay(horiz, x, exo, k, P):
    """d(nu_dot_j)/d(nu_j) [1/s] of eq. (4) for the group's two velocities at sample k."""
    if horiz:
        u = x[0]
        return 2.0 * P[X_UU] * abs(u) / P[M_U], P[N_UR] * u / P[M_R]
    u, w, q = exo[k, 0], x[0], x[1]
    return ((P[Z_UW] * u + 2.0 * P[Z_WW] * abs(w)) / P[M_W],
            (2.0 * P[M_QQ] * abs(q) - P[M_UQ] * u - P[MASS] * P[Z_G] * w) / P[M_Q])


@njit(cache=True, inline="always")
def _measure(x, P, R, y):
    """Scalar Kalman update of state ``x`` (variance ``P``) by measurement ``y`` (variance
    ``R``): (x, P, innovation, its sd); a missing ``y`` leaves x, P and gives NaN, NaN."""
    if not math.isfinite(y):
        return x, P, math.nan, math.nan
    S = max(P + R, 1e-30)
    e = y - x
    g = P / S
    return x + g * e, P * (1.0 - g), e, math.sqrt(S)


@njit(cache=True)
def group_filter(da, db, t, exo, n_in, C, tau, lam0, lam1, HD, P, kf, h_max, out_e, out_s,
                 out_loss):
    """Prediction-error filter of one group over one segment.

    ``da``, ``db``: the group's velocities as indices of nu = [u, v, w, q, r] (0, 4 or 2, 3);
    ``t`` (N,) [s]; ``exo`` (N, 6) logged [u, v, w, q, r, theta] [m/s, rad/s, rad];
    ``n_in`` (N, 4) logged shaft speeds [rev/s]; ``C`` (4,) [N/(rev/s)^2], ``tau`` (4,) [s],
    ``lam0`` [-], ``lam1`` [s/m]; ``HD`` (5, 4) wrench gains; ``P`` eq. (4) parameters;
    ``kf`` (2, 2) [q, R] per output [(m/s)^2/s or (rad/s)^2/s, (m/s)^2 or (rad/s)^2].
    Writes innovations ``out_e`` (N, 2), their sd ``out_s`` (N, 2; NaN where the log has no
    value) and the loss ``out_loss`` (N, 4) [N]. Returns False if the state blows up.
    The state is integrated by RK4 sub-steps of at most ``h_max`` [s]; the inputs at a
    sub-step's middle (stages 2 and 3) are interpolated once.
    """
    N = t.shape[0]
    horiz = da == 0
    hda = (HD[da, 0], HD[da, 1], HD[da, 2], HD[da, 3])
    hdb = (HD[db, 0], HD[db, 1], HD[db, 2], HD[db, 3])
    tau4 = (tau[0], tau[1], tau[2], tau[3])
    lam = lam0 + lam1 * abs(exo[0, 0])
    x = (exo[0, da], exo[0, db], lam * C[0] * n_in[0, 0] * abs(n_in[0, 0]),
         lam * C[1] * n_in[0, 1] * abs(n_in[0, 1]), lam * C[2] * n_in[0, 2] * abs(n_in[0, 2]),
         lam * C[3] * n_in[0, 3] * abs(n_in[0, 3]))
    Pa, Pb = kf[0, 1], kf[1, 1]
    qa, qb, Ra, Rb = kf[0, 0], kf[1, 0], kf[0, 1], kf[1, 1]
    for k in range(N):
        if k > 0:
            dt = t[k] - t[k - 1]
            sub = max(1, math.ceil(dt / h_max - 1e-9))
            h = dt / sub
            kk = k - 1
            # linearised decay of each output over the interval (for its variance)
            aa, ab = _decay(horiz, x, exo, kk, P)
            ex1 = _exo_at(exo, kk, k, 0.0, horiz)
            F1 = _thrust_at(n_in, kk, k, 0.0, C)
            for s in range(sub):
                bh = (s + 0.5) / sub
                b1 = (s + 1.0) / sub
                ex0, F0 = ex1, F1  # at b0 = s / sub: the last sub-step's end
                exh = _exo_at(exo, kk, k, bh, horiz)
                Fh = _thrust_at(n_in, kk, k, bh, C)
                ex1 = _exo_at(exo, kk, k, b1, horiz)
                F1 = _thrust_at(n_in, kk, k, b1, C)
                r1 = _rhs(horiz, x, ex0, F0, lam0, lam1, tau4, hda, hdb, P)
                r2 = _rhs(horiz, _axpy(x, 0.5 * h, r1), exh, Fh, lam0, lam1, tau4, hda, hdb, P)
                r3 = _rhs(horiz, _axpy(x, 0.5 * h, r2), exh, Fh, lam0, lam1, tau4, hda, hdb, P)
                r4 = _rhs(horiz, _axpy(x, h, r3), ex1, F1, lam0, lam1, tau4, hda, hdb, P)
                c = h / 6.0
                x = (x[0] + c * (r1[0] + 2.0 * r2[0] + 2.0 * r3[0] + r4[0]),
                     x[1] + c * (r1[1] + 2.0 * r2[1] + 2.0 * r3[1] + r4[1]),
                     x[2] + c * (r1[2] + 2.0 * r2[2] + 2.0 * r3[2] + r4[2]),
                     x[3] + c * (r1[3] + 2.0 * r2[3] + 2.0 * r3[3] + r4[3]),
                     x[4] + c * (r1[4] + 2.0 * r2[4] + 2.0 * r3[4] + r4[4]),
                     x[5] + c * (r1[5] + 2.0 * r2[5] + 2.0 * r3[5] + r4[5]))
            phi = math.exp(min(max(aa * dt, -50.0), 5.0))
            Pa = phi * phi * Pa + qa * dt
            phi = math.exp(min(max(ab * dt, -50.0), 5.0))
            Pb = phi * phi * Pb + qb * dt
            bad = False
            for j in range(6):
                if not math.isfinite(x[j]) or abs(x[j]) > 1e4:
                    bad = True
            if bad:
                out_e[k:] = math.nan
                out_s[k:] = math.nan
                out_loss[k:] = math.nan
                return False
        # measurement update of each output (scalar Kalman filter)
        xa, Pa, out_e[k, 0], out_s[k, 0] = _measure(x[0], Pa, Ra, exo[k, da])
        xb, Pb, out_e[k, 1], out_s[k, 1] = _measure(x[1], Pb, Rb, exo[k, db])
        x = (xa, xb, x[2], x[3], x[4], x[5])
        out_loss[k, 0] = x[2]
        out_loss[k, 1] = x[3]
        out_loss[k, 2] = x[4]
        out_loss[k, 3] = x[5]
    return True


# ----------------------------------------------------------------------------- fitting
H_MAX = 0.1
"""Longest RK4 sub-step [s]: the fastest mode is the loss (tau >= 0.3 s) or pitch (~2 1/s)."""
TAU_BOUNDS = (0.3, 30.0)
"""Physical range of a loss time constant [s]; the prior keeps it near the file's value."""


@dataclass(frozen=True)
class GroupSpec:
    """A group: its two velocities (nu indices), channels, thrusters, and the H_Delta
    entries (row, thruster) it estimates (nuisance) or holds (``held``, near 1)."""

    name: str
    dofs: tuple[int, int]
    channels: tuple[str, str]
    members: tuple[int, int]
    nuisance: tuple[tuple[int, int], ...]
    held: tuple[tuple[int, int], ...]


GROUP_SPECS = {
    "horizontal": GroupSpec("horizontal", (0, 4), ("u", "r"), (0, 1),
                            ((0, 2), (0, 3), (4, 0), (4, 1), (4, 2), (4, 3)), ((0, 0), (0, 1))),
    "vertical": GroupSpec("vertical", (2, 3), ("w", "q"), (2, 3),
                          ((2, 0), (2, 1), (3, 0), (3, 1), (3, 2), (3, 3)), ((2, 2), (2, 3))),
}
HD_ROWS = "XYZMN"


@dataclass
class Segment:
    """A stretch of log without gaps: time [s], [u, v, w, q, r, theta], shaft speeds [rev/s]."""

    t: np.ndarray
    exo: np.ndarray
    n: np.ndarray


@dataclass
class PropulsionState:
    """Current values of everything the groups share: per-thruster C_n, tau; the loss scale;
    the wrench gains H_Delta (5, 4); and the z-space sd of each (for propagation)."""

    C: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    HD: np.ndarray
    sd_C: np.ndarray
    sd_tau: np.ndarray
    sd_lam: np.ndarray
    HD_cov: np.ndarray


@dataclass
class GroupResult:
    """One group's estimate and the filter's noise model."""

    spec: GroupSpec
    estimate: Estimate
    kf: np.ndarray
    rmse: dict[str, float]
    loss: list[np.ndarray]
    fitted_lam: bool
    held: list[Param]


def _rmse_robust(x: np.ndarray) -> float:
    d = np.diff(x[np.isfinite(x)])
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0)) if d.size else 1.0


class GroupModel:
    """Parameter vector <-> filter inputs, and the normalised innovations of one group."""

    def __init__(self, spec: GroupSpec, segs: list[Segment], P: np.ndarray,
                 state: PropulsionState) -> None:
        self.spec = spec
        self.segs = segs
        self.P = P
        self.state = state
        self.kf = np.zeros((2, 2))
        for j, d in enumerate(spec.dofs):
            col = d  # exo columns u, v, w, q, r match nu indices 0..4
            s = max(np.median([_rmse_robust(sg.exo[:, col]) for sg in segs]), 1e-6)
            self.kf[j] = (s * s / 0.1, s * s)
        self.nfev = 0

    def inputs(self, C: np.ndarray, tau: np.ndarray, lam: np.ndarray, HD: np.ndarray
               ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """Innovations, their sd and the loss per segment."""
        es, ss, ls = [], [], []
        for sg in self.segs:
            N = sg.t.size
            e = np.empty((N, 2))
            s = np.empty((N, 2))
            loss = np.empty((N, 4))
            group_filter(self.spec.dofs[0], self.spec.dofs[1], sg.t, sg.exo, sg.n, C, tau,
                         float(lam[0]), float(lam[1]), HD, self.P, self.kf, H_MAX, e, s, loss)
            self.nfev += 1
            es.append(e)
            ss.append(s)
            ls.append(loss)
        return es, ss, ls

    def normalised(self, C, tau, lam, HD) -> np.ndarray:
        es, ss, _ = self.inputs(C, tau, lam, HD)
        e = np.concatenate(es)
        s = np.concatenate(ss)
        r = e / s
        return np.concatenate([r[:, 0], r[:, 1]])

    def tune(self, C, tau, lam, HD) -> None:
        """Maximum-likelihood [q, R] of both outputs (innovation likelihood, Nelder-Mead)."""
        def nll(zz: np.ndarray) -> float:
            self.kf[:, 0] = np.exp(zz[:2])
            self.kf[:, 1] = np.exp(zz[2:])
            es, ss, _ = self.inputs(C, tau, lam, HD)
            e = np.concatenate(es)
            s = np.concatenate(ss)
            ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
            v = float(np.sum(2.0 * np.log(s[ok]) + (e[ok] / s[ok]) ** 2))
            return v if math.isfinite(v) else 1e300

        z0 = np.log(np.maximum(np.concatenate([self.kf[:, 0], self.kf[:, 1]]), 1e-300))
        sol = optimize.minimize(nll, z0, method="Nelder-Mead",
                                options={"xatol": 0.1, "fatol": 1.0, "maxfev": 50})
        zz = sol.x  # Nelder-Mead never loses its best vertex: nll(zz) <= nll(z0)
        # a measurement variance below 1 % of the robust noise estimate is a degenerate
        # optimum (the process noise takes everything): keep R at that floor
        floor = 0.01 * np.exp(z0[2:])
        self.kf[:, 0] = np.exp(zz[:2])
        self.kf[:, 1] = np.maximum(np.exp(zz[2:]), floor)


def _own(spec: GroupSpec, prior: PropulsionState, priors: Priors, fit_lam: bool
         ) -> list[Param]:
    """The group's own constants: C_n, tau of its members; the loss scale when ``fit_lam``."""
    ps = [Param(f"C_n[{i + 1}]", float(prior.C[i]), priors.C_n_rel, True,
                0.2 * float(prior.C[i]), 5.0 * float(prior.C[i])) for i in spec.members]
    ps += [Param(f"tau[{i + 1}]", float(prior.tau[i]), priors.tau_rel, True, *TAU_BOUNDS)
           for i in spec.members]
    if fit_lam:
        ps.append(Param("lam0", float(prior.lam[0]), priors.lam0, False, 0.0, 0.5))
        ps.append(Param("lam1", float(prior.lam[1]), priors.lam1, False, 0.0, 1.0))
    return ps


def _param_list(spec: GroupSpec, prior: PropulsionState, priors: Priors, fit_lam: bool,
                hold: frozenset[str]) -> tuple[list[Param], np.ndarray]:
    """The group's fitted constants (its own, but those in ``hold``, and the nuisance wrench
    gains) and their prior covariance in z."""
    ps = [q for q in _own(spec, prior, priors, fit_lam) if q.name not in hold]
    idx = [r * 4 + c for r, c in spec.nuisance]
    for r, c in spec.nuisance:
        ps.append(Param(f"H_Delta[{HD_ROWS[r]},{c + 1}]", float(prior.HD[r, c]),
                        math.sqrt(prior.HD_cov[r * 4 + c, r * 4 + c]), False, -1.5, 1.5))
    k = len(ps) - len(idx)
    cov = np.diag([q.sd ** 2 for q in ps])
    cov[k:, k:] = prior.HD_cov[np.ix_(idx, idx)] + 1e-10 * np.eye(len(idx))
    return ps, cov


def _held_list(spec: GroupSpec, prior: PropulsionState, state: PropulsionState,
               priors: Priors, fit_lam: bool, hold: frozenset[str]
               ) -> tuple[list[Param], np.ndarray]:
    """Constants the group holds whose uncertainty it propagates: its members' diagonal
    wrench gains (eq. 7, near 1), the other group's C_n and tau, the loss scale if another
    group fitted it, and its own constants in ``hold`` (at the prior)."""
    ps: list[Param] = []
    idx = [r * 4 + c for r, c in spec.held]
    for r, c in spec.held:
        ps.append(Param(f"H_Delta[{HD_ROWS[r]},{c + 1}]", float(state.HD[r, c]),
                        math.sqrt(state.HD_cov[r * 4 + c, r * 4 + c]), False))
    others = [i for i in range(4) if i not in spec.members]
    for i in others:
        ps.append(Param(f"C_n[{i + 1}]", float(state.C[i]), float(state.sd_C[i]), True))
    for i in others:
        ps.append(Param(f"tau[{i + 1}]", float(state.tau[i]), float(state.sd_tau[i]), True))
    if not fit_lam:
        ps.append(Param("lam0", float(state.lam[0]), float(state.sd_lam[0]), False))
        ps.append(Param("lam1", float(state.lam[1]), float(state.sd_lam[1]), False))
    ps += [q for q in _own(spec, prior, priors, fit_lam) if q.name in hold]
    cov = np.diag([q.sd ** 2 for q in ps])
    cov[: len(idx), : len(idx)] = state.HD_cov[np.ix_(idx, idx)]
    return ps, cov


def _apply(names: list[str], values: np.ndarray, C: np.ndarray, tau: np.ndarray,
           lam: np.ndarray, HD: np.ndarray) -> None:
    """Write named values (``C_n[1]``, ``tau[3]``, ``lam0``, ``H_Delta[N,2]``) in place."""
    for name, v in zip(names, values, strict=True):
        if name.startswith("C_n["):
            C[int(name[4]) - 1] = v
        elif name.startswith("tau["):
            tau[int(name[4]) - 1] = v
        elif name == "lam0":
            lam[0] = v
        elif name == "lam1":
            lam[1] = v
        else:
            HD[HD_ROWS.index(name[8]), int(name[10]) - 1] = v


def _read(name: str, C: np.ndarray, tau: np.ndarray, lam: np.ndarray, HD: np.ndarray
          ) -> float:
    if name.startswith("C_n["):
        return float(C[int(name[4]) - 1])
    if name.startswith("tau["):
        return float(tau[int(name[4]) - 1])
    if name in ("lam0", "lam1"):
        return float(lam[int(name[3])])
    return float(HD[HD_ROWS.index(name[8]), int(name[10]) - 1])


def fit_group(spec: GroupSpec, segs: list[Segment], P: np.ndarray, prior: PropulsionState,
              state: PropulsionState, priors: Priors, *, fit_lam: bool,
              hold: frozenset[str] | set[str] = frozenset(), tune: bool = True,
              kf: np.ndarray | None = None) -> GroupResult:
    """MAP fit of one group (:func:`auvlog.fit.estimation.solve`), started from ``state``,
    the constants in ``hold`` kept at the prior; every held constant's uncertainty is
    propagated. ``tune``: re-estimate the filter noise (else ``kf``, or the robust start).
    Never raises on a poor fit: the caller judges the estimate (identified, bounds)."""
    hold = frozenset(hold)
    params, pcov = _param_list(spec, prior, priors, fit_lam, hold)
    held, hcov = _held_list(spec, prior, state, priors, fit_lam, hold)
    names = [q.name for q in params]
    hnames = [q.name for q in held]
    model = GroupModel(spec, segs, P, state)
    if kf is not None:
        model.kf[:] = kf
    base = (state.C.copy(), state.tau.copy(), state.lam.copy(), state.HD.copy())
    for q in held:
        if q.name in hold:
            _apply([q.name], np.array([q.prior]), *base)

    def arrays(theta: np.ndarray, h: np.ndarray | None = None):
        C, tau, lam, HD = (a.copy() for a in base)
        _apply(names, theta, C, tau, lam, HD)
        if h is not None:
            _apply(hnames, h, C, tau, lam, HD)
        return C, tau, lam, HD

    start = np.array([_read(q.name, *base) for q in params])
    n_rows = sum(sg.t.size for sg in segs)
    blocks = [np.arange(n_rows), np.arange(n_rows, 2 * n_rows)]

    def data(theta: np.ndarray) -> np.ndarray:
        return model.normalised(*arrays(theta))

    def data_held(theta: np.ndarray, h: np.ndarray) -> np.ndarray:
        return model.normalised(*arrays(theta, h))

    if tune:
        model.tune(*arrays(start))
        start = map_point(data, params, start, prior_cov=pcov, max_nfev=40, blocks=blocks)
        model.tune(*arrays(start))
    est = solve(data, params, start, prior_cov=pcov, held=held, data_held=data_held,
                held_cov=hcov, max_nfev=40, blocks=blocks)
    es, _, loss = model.inputs(*arrays(est.values))
    e = np.concatenate(es)
    rmse = {ch: float(np.sqrt(np.nanmean(e[:, j] ** 2))) for j, ch in enumerate(spec.channels)}
    est.nfev = model.nfev
    return GroupResult(spec=spec, estimate=est, kf=model.kf.copy(), rmse=rmse, loss=loss,
                       fitted_lam=fit_lam, held=held)


# ----------------------------------------------------------------------------- the stage
NAV = ("u", "v", "w", "q", "r", "theta")
GAP_SAMPLES = 5.0
"""A time step longer than this many median steps splits a log into segments."""
SHARED = ("lam0", "lam1")


def _col(fr: pd.DataFrame, name: str, k: int) -> np.ndarray:
    if name not in fr.columns:
        raise MissingChannelError(f"log {k} has no channel {name!r}", field=name)
    return np.asarray(fr[name], dtype=float)


def segments_from_frames(frames: list[pd.DataFrame], notes: list[str]
                         ) -> tuple[list[Segment], list[int]]:
    """Frames -> gap-free segments of nav and shaft speeds (rows with a missing value
    dropped and counted in ``notes``); also the frame index of each segment."""
    segs: list[Segment] = []
    owner: list[int] = []
    for k, fr in enumerate(frames):
        if len(fr) < 20:
            raise FitError(f"log {k} has {len(fr)} rows; need >= 20", field="t")
        t = _col(fr, "t", k)
        exo = np.column_stack([np.asarray(fr[c], dtype=float) if c in fr.columns
                               else (np.zeros(len(fr)) if c == "v" else _col(fr, c, k))
                               for c in NAV])
        n = np.column_stack([_col(fr, f"n_{i}", k) for i in range(1, 5)])
        ok = np.isfinite(t) & np.isfinite(exo).all(axis=1) & np.isfinite(n).all(axis=1)
        dropped = int(np.sum(~ok))
        if dropped > 0.05 * len(fr):
            raise FitError(f"log {k}: {dropped} of {len(fr)} rows lack a navigation or shaft-speed "
                           "value; interpolate or drop them first", field="t")
        if dropped:
            notes.append(f"log {k}: {dropped} rows with a missing value dropped")
        t, exo, n = t[ok], exo[ok], n[ok]
        dt = np.diff(t)
        if np.any(dt <= 0):
            raise FitError(f"log {k}: time is not strictly increasing", field="t")
        cuts = [0, *list(np.flatnonzero(dt > GAP_SAMPLES * float(np.median(dt))) + 1), t.size]
        for a, b in itertools.pairwise(cuts):
            if b - a >= 20:
                segs.append(Segment(t[a:b], exo[a:b], n[a:b]))
                owner.append(k)
    if not segs:
        raise FitError("no log segment of >= 20 rows without time gaps", field="t")
    return segs, owner


def initial_state(vehicle: Vehicle, priors: Priors) -> PropulsionState:
    """The vehicle file's C_n, tau, loss scale and H_Delta with the priors' sds."""
    HD, HD_cov = wrench_prior(vehicle, priors)
    t = vehicle.thrusters
    return PropulsionState(
        C=np.array(t.C_n, dtype=float), tau=np.array(t.tau, dtype=float),
        lam=np.array([vehicle.loss_truth.lam0, vehicle.loss_truth.lam1], dtype=float),
        HD=HD, sd_C=np.full(4, priors.C_n_rel), sd_tau=np.full(4, priors.tau_rel),
        sd_lam=np.array([priors.lam0, priors.lam1]), HD_cov=HD_cov)


def _update_state(state: PropulsionState, est: Estimate) -> None:
    sd = est.sd_z()
    for j, q in enumerate(est.params):
        v = float(est.values[j])
        if q.name.startswith("C_n["):
            i = int(q.name[4]) - 1
            state.C[i], state.sd_C[i] = v, float(sd[j])
        elif q.name.startswith("tau["):
            i = int(q.name[4]) - 1
            state.tau[i], state.sd_tau[i] = v, float(sd[j])
        elif q.name in SHARED:
            k = SHARED.index(q.name)
            state.lam[k], state.sd_lam[k] = v, float(sd[j])
        else:
            r, c = HD_ROWS.index(q.name[8]), int(q.name[10]) - 1
            state.HD[r, c] = v


def fit_groups(segs: list[Segment], vehicle: Vehicle, priors: Priors, fit: tuple[str, ...],
               groups: list[str], warnings: list[str], *, repeat: bool = True
               ) -> tuple[PropulsionState, dict[str, GroupResult], dict[str, str], int]:
    """The stage: the groups in order horizontal, vertical, horizontal (as selected; the
    second horizontal pass only with ``repeat``), the loss scale fitted in the first; a group
    whose fit fails keeps the prior (a message in ``warnings``) and the others go on. The
    constants are estimated jointly; the caller reports those not identified at the prior.
    ``fit``: which of C_n, tau, lam0, lam1 to fit. Returns the final state, the group
    results, the failures and the model evaluations."""
    P = pack(vehicle).P
    prior = initial_state(vehicle, priors)
    state = initial_state(vehicle, priors)
    order = list(groups)
    if repeat and len(groups) == 2:
        order = ["horizontal", "vertical", "horizontal"]
    results: dict[str, GroupResult] = {}
    failed: dict[str, str] = {}
    nfev = 0
    lam_group = order[0]
    kfs: dict[str, np.ndarray] = {}
    for g in order:
        spec = GROUP_SPECS[g]
        fit_lam = g == lam_group and any(p in fit for p in SHARED)
        hold = {f"{p}[{i + 1}]" for i in spec.members for p in ("C_n", "tau") if p not in fit}
        hold |= {p for p in SHARED if p not in fit}
        try:
            res = fit_group(spec, segs, P, prior, state, priors, fit_lam=fit_lam, hold=hold,
                            tune=g not in kfs, kf=kfs.get(g))
            nfev += res.estimate.nfev
            kfs[g] = res.kf
        except (FitError, np.linalg.LinAlgError, FloatingPointError, ValueError) as err:
            failed[g] = str(err)
            warnings.append(f"{g} group: the fit failed ({err}); its constants keep the "
                            "vehicle file's values and the other group goes on")
            continue
        results[g] = res
        failed.pop(g, None)
        _update_state(state, res.estimate)
    return state, results, failed, nfev
