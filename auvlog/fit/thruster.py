"""Thruster constants K_1, K_2, tau, C_n and the loss scale (optionally K_n, J_m) from lake logs.

Identification of the plant as the simulator runs it (issue 5, item 2; docs/fit.md). Per
thruster i (SI; n in rev/s):

* motor moment Q_m [N m]: an *input*. A digital ESC computes it once per control tick from
  the commanded thrust and the measured speed and holds it (docs/model.md), so a logged
  current gives it directly, Q_m = K_t I (:mod:`auvlog.fit.motor`; or a logged ``Q_m_i``, or
  voltage and speed); without current it is the vehicle file's (nominal) motor law at the
  logged speed, :func:`auvlog.model.thruster.motor_torque` (T_pd, n_log), which is exactly
  what the ESC computed at that tick. The fitted constants never enter the ESC law: the ESC
  runs the vehicle file, the plant the true constants;
* shaft, eq. (41): 2 pi J_m dn/dt = Q_m - K_1 n|n| - K_2 Delta_T - 2 pi K_n n, fitted in
  K_1, K_2 (J_m, K_n) given Q_m, in prediction-error form: a scalar Kalman filter per shaft
  whose process noise is the speed change driven by the torque between log samples, which
  a 10 Hz log does not have (the ESC changes it at 100 Hz by 0.2-1 N m); its variance and
  the speed-measurement variance are maximum-likelihood estimates. The innovations are
  white, so the Jacobian intervals mean what they say (an output-error fit of the same
  data has residuals 10x the speed noise and autocorrelated over seconds);
* loss, eq. (39) with its forcing written out: dDelta_T/dt = (lam(u) C_n n|n| - Delta_T) / tau,
  lam(u) = lam0 + lam1 |u| [lam1 in s/m] (:func:`auvlog.model.thruster.loss_truth_rate`),
  the lowest-order law with the paper's qualitative loss (zero at zero thrust, growing with
  thrust and speed), driven by the *logged* shaft speed, for all four thrusters;
* delivered thrust, eqs. (9), (38): F_i = C_n n_i|n_i| - Delta_T,i (logged n), which drives
  surge (group 1, 2) or heave (group 3, 4) through eq. (4),
  :func:`auvlog.model.dynamics.free_accel`, with the misaligned H_Delta (eq. 7) and the other
  body rates and the pitch angle from the log: an output-error problem in C_n, tau and the
  loss scale. This is where C_n, lam0, lam1 and tau are seen; the loss torque K_2 Delta_T in
  (41) is only ~1 % of the shaft torque.

scipy's ``least_squares`` minimises the weighted innovations and speed errors, started from
the equation-error (regression) solution. The loss scale is shared: fitted in the first group
(surge), held there for the next. Confidence intervals come from the Jacobian (inflated for
any remaining residual autocorrelation) and, optionally, from a bootstrap over log segments.
Identifiability is judged from the data: correlations > 0.95, the condition number of the
scaled Jacobian, over the fitted constants and the constants held at the vehicle's values
(C_n, the loss scale, the drag coefficient), the width of each interval; a per-thruster
constant whose interval is wider than its value, or a significantly negative K_2, is held at
the vehicle value (with a warning) and the rest refitted.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numba import njit
from scipy import optimize, signal

from auvlog.errors import FitError, MissingChannelError
from auvlog.fit.motor import motor_torque_channel
from auvlog.model.dynamics import free_accel
from auvlog.model.params import (
    C_N,
    J_M,
    K_1,
    K_2,
    K_N,
    LAM0,
    LAM1,
    M_U,
    M_W,
    TAU,
    X_UU,
    Z_WW,
    pack,
)
from auvlog.model.thruster import loss_truth_rate, motor_torque, shaft_accel, thrust
from auvlog.vehicle import Vehicle

TWO_PI = 2.0 * math.pi

PER_THRUSTER = {"K_1": K_1, "K_2": K_2, "tau": TAU, "K_n": K_N, "J_m": J_M, "C_n": C_N}
"""Per-thruster constants that can be fitted, and their TH row."""
SHARED = {"lam0": LAM0, "lam1": LAM1}
"""Constants shared by a group (loss scale lam(u) = lam0 + lam1 |u|), and their P index."""
UNITS = {"K_1": "N*m/(rev/s)^2", "K_2": "N*m/N", "tau": "s", "K_n": "N*m*s", "J_m": "kg*m^2",
         "C_n": "N/(rev/s)^2", "lam0": "1", "lam1": "s/m", "X_uu": "kg/m", "Z_ww": "kg/m"}
POSITIVE = {"K_1", "tau", "K_n", "J_m", "C_n"}
GROUPS = {"surge": ((0, 1), 0, "u"), "heave": ((2, 3), 2, "w")}
"""Group name -> (thruster indices 0..3, degree of freedom in nu, speed channel)."""
DRAG = {0: ("X_uu", X_UU), 2: ("Z_ww", Z_WW)}

H_MAX = 0.1
"""Longest RK4 sub-step (s) of the model. With the torque as input the fastest pole is the
open-loop shaft's, (2 K_1 |n| + 2 pi K_n) / (2 pi J_m), about -1 1/s."""
SPIN_MIN = 0.05
"""A thruster whose |n| never exceeds this (rev/s) is taken as not spinning."""
CORR_WARN = 0.95
COND_WARN = 1e3
REL_CI_WARN = 0.5
DEFAULT_FIT = ("K_1", "K_2", "tau", "C_n", "lam0", "lam1")
"""Fitted by default: the loss scale and C_n as well, since K_2 Delta and tau are only as good
as the loss Delta the model computes (docs/fit.md)."""
PREDICT_WARN = 0.1
"""Per-sample shaft-speed change driven by the unlogged torque (sqrt(q dt) of the Kalman
filter), relative to the RMS shaft speed, above which a thruster's fit is flagged."""
HOLD_REL = 1.0
"""A per-thruster constant whose 95% half-width exceeds this fraction of its value (its sign
is not even known) is held at the vehicle value and the rest refitted (``hold_unidentified``)."""
RUNOFF = (0.02, 50.0)
"""Bounds of a positive constant relative to its vehicle value; reaching one is a FitError."""
EXO = ("u", "v", "w", "q", "r", "theta")


# ----------------------------------------------------------------------------- kernel
@njit(cache=True)
def _rhs(y, k, a, members, dof, TH, P, HD, qin, exo, n_log, f, dy):
    """d/dt of the group state y = [n_j..., Delta_1..Delta_4, speed] at sample k + a (0..1).

    Shaft (41) of each member j: the motor moment Q_m (N m) is the input, interpolated
    linearly between samples, n_j the model's speed. Loss (39) of every thruster and the
    delivered thrust (9), (38) that drives the speed through (4) use the *logged* shaft
    speed (a measurement 10x more precise than the model's open-loop speed, whose error is
    driven by the unlogged torque between samples); the verticals' loss (several N at
    1.5 m/s) reaches surge through the misalignment (eq. 7), so all four losses are states.
    """
    m = members.shape[0]
    k1 = min(k + 1, exo.shape[0] - 1)
    u = exo[k, 0] + a * (exo[k1, 0] - exo[k, 0])
    v = exo[k, 1] + a * (exo[k1, 1] - exo[k, 1])
    w = exo[k, 2] + a * (exo[k1, 2] - exo[k, 2])
    q = exo[k, 3] + a * (exo[k1, 3] - exo[k, 3])
    r = exo[k, 4] + a * (exo[k1, 4] - exo[k, 4])
    th = exo[k, 5] + a * (exo[k1, 5] - exo[k, 5])
    if dof == 0:
        u = y[m + 4]
    else:
        w = y[m + 4]
    free_accel(u, v, w, q, r, th, P, f)
    force = 0.0
    for i in range(4):
        loss = y[m + i]
        nl = n_log[k, i] + a * (n_log[k1, i] - n_log[k, i])
        # eq. (39), forcing lam(u) C_n n|n| / tau
        dy[m + i] = loss_truth_rate(loss, nl, u, P, TH, i)
        force += HD[dof, i] * (thrust(nl, TH, i) - loss)
    for j in range(m):
        i = members[j]
        Q = qin[k, i] + a * (qin[k1, i] - qin[k, i])
        # eq. (41)
        dy[j] = shaft_accel(Q, y[j], y[m + i], TH, i)
    mass = P[M_U] if dof == 0 else P[M_W]
    # eq. (4) for the group's degree of freedom, with (9), (38): F_i = C_n n|n| - Delta_T
    dy[m + 4] = f[dof] + force / mass


@njit(cache=True)
def group_response(members, dof, TH, P, HD, t, qin, exo, n_log, y0, h_max, kf, out_n, out_sd,
                   out_s):
    """Simulate one group over one log segment (RK4, sub-steps <= ``h_max`` s).

    ``qin`` (N, 4) is the motor moment Q_m [N m] (logged torque, or the ESC's law at the
    logged speed), ``n_log`` (N, 4) the logged shaft speeds [rev/s], ``exo`` (N, 6) the
    logged [u, v, w, q, r, theta]; all are interpolated linearly between samples.

    ``kf`` (m, 2) = [q_j, R_j] per member: with q_j > 0 the shaft speed is a scalar
    (extended) Kalman filter, the prediction-error form of (41): q_j [(rev/s)^2 per s] is the
    variance rate of the speed error that the unlogged torque between samples drives, R_j
    [(rev/s)^2] the speed-measurement variance; after each step the model speed is updated
    with the logged one. ``out_n`` (N, m) gets the one-step predictions [rev/s] and
    ``out_sd`` (N, m) their standard deviations sqrt(P + R); with q_j = 0 it is pure output
    error (``out_sd`` = sqrt(R_j)). ``out_s`` (N,) is the simulated speed [m/s] (output
    error). Returns False when the state blows up.
    """
    m = members.shape[0]
    ns = m + 5
    y = y0.copy()
    k1 = np.empty(ns)
    k2 = np.empty(ns)
    k3 = np.empty(ns)
    k4 = np.empty(ns)
    tmp = np.empty(ns)
    f = np.empty(5)
    Pk = np.zeros(m)
    N = t.shape[0]
    for k in range(N):
        for j in range(m):
            out_n[k, j] = y[j]
            out_sd[k, j] = math.sqrt(Pk[j] + kf[j, 1])
            if kf[j, 0] > 0.0:
                # measurement update with the logged speed
                g = Pk[j] / (Pk[j] + kf[j, 1])
                y[j] += g * (n_log[k, members[j]] - y[j])
                Pk[j] *= 1.0 - g
        out_s[k] = y[m + 4]
        if k == N - 1:
            break
        dt = t[k + 1] - t[k]
        sub = max(1, math.ceil(dt / h_max - 1e-9))
        h = dt / sub
        for j in range(m):
            if kf[j, 0] > 0.0:
                # covariance prediction, linearised (41): d(dn)/dt = -a dn
                i = members[j]
                rate = (2.0 * TH[K_1, i] * abs(y[j]) + TWO_PI * TH[K_N, i]) / (TWO_PI * TH[J_M, i])
                phi = math.exp(-rate * dt)
                Pk[j] = phi * phi * Pk[j] + kf[j, 0] * dt
        for s in range(sub):
            a0 = s / sub
            ah = (s + 0.5) / sub
            a1 = (s + 1.0) / sub
            _rhs(y, k, a0, members, dof, TH, P, HD, qin, exo, n_log, f, k1)
            for j in range(ns):
                tmp[j] = y[j] + 0.5 * h * k1[j]
            _rhs(tmp, k, ah, members, dof, TH, P, HD, qin, exo, n_log, f, k2)
            for j in range(ns):
                tmp[j] = y[j] + 0.5 * h * k2[j]
            _rhs(tmp, k, ah, members, dof, TH, P, HD, qin, exo, n_log, f, k3)
            for j in range(ns):
                tmp[j] = y[j] + h * k3[j]
            _rhs(tmp, k, a1, members, dof, TH, P, HD, qin, exo, n_log, f, k4)
            for j in range(ns):
                y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        for j in range(ns):
            if not math.isfinite(y[j]) or abs(y[j]) > 1e4:
                for kk in range(k + 1, N):
                    for jj in range(m):
                        out_n[kk, jj] = math.nan
                        out_sd[kk, jj] = 1.0
                    out_s[kk] = math.nan
                return False
    return True


@njit(cache=True)
def esc_torque(tpd, n_log, P, TH, out):
    """The ESC's motor moment at each sample: Q_m = motor_torque(T_pd, n) (N m), with the
    nominal (vehicle-file) constants ``P``, ``TH`` and the logged speed ``n_log`` [rev/s],
    as the digital ESC computes it from the measured speed (docs/model.md)."""
    for k in range(tpd.shape[0]):
        for i in range(4):
            out[k, i] = motor_torque(tpd[k, i], n_log[k, i], P, TH, i)


# ----------------------------------------------------------------------------- data
@dataclass
class _Segment:
    """One contiguous stretch of log, arrays ready for the kernel."""

    t: np.ndarray
    qin: np.ndarray
    exo: np.ndarray
    n_log: np.ndarray
    source: tuple[str, ...]

    def slice(self, a: int, b: int) -> _Segment:
        return _Segment(self.t[a:b], self.qin[a:b], self.exo[a:b], self.n_log[a:b], self.source)


TORQUE_SOURCES = ("auto", "current", "Q_m", "voltage", "law")
"""Where Q_m comes from: ``law`` is the nominal speed-loop law at the logged speed (needs T_pd)."""
_SOURCE_TEXT = {"current": "current (K_t I)", "Q_m": "logged Q_m", "voltage": "voltage and speed",
                "law": "T_pd through the vehicle file's motor law at the logged speed"}


def _col(frame: pd.DataFrame, name: str, k: int) -> np.ndarray:
    if name not in frame.columns:
        raise MissingChannelError(f"log {k} has no channel {name!r}", field=name)
    return np.asarray(frame[name], dtype=float)


def _torque_input(fr: pd.DataFrame, i: int, vehicle: Vehicle, torque: str
                  ) -> tuple[np.ndarray, np.ndarray, str]:
    """Motor moment Q_m [N m] of thruster ``i`` (1..4) and the rows it needs to be finite."""
    mo = vehicle.motor
    order = ("current", "Q_m", "voltage", "law") if torque == "auto" else (torque,)
    for how in order:
        if how == "law":
            if f"T_pd_{i}" not in fr.columns or f"n_{i}" not in fr.columns:
                continue
            arrays = pack(vehicle, misalignment=False, loss=False)
            tpd = np.zeros((len(fr), 4))
            nl = np.zeros((len(fr), 4))
            tpd[:, i - 1] = np.nan_to_num(np.asarray(fr[f"T_pd_{i}"], dtype=float))
            nl[:, i - 1] = np.nan_to_num(np.asarray(fr[f"n_{i}"], dtype=float))
            out = np.empty_like(tpd)
            esc_torque(tpd, nl, arrays.P, arrays.TH, out)
            ok = np.isfinite(np.asarray(fr[f"T_pd_{i}"], dtype=float)) & np.isfinite(
                np.asarray(fr[f"n_{i}"], dtype=float))
            return out[:, i - 1], ok, "law"
        try:
            q, how_used = motor_torque_channel(fr, i, mo.R_a_ohm[i - 1], mo.K_e_Vs_rad[i - 1],
                                               source=how)
        except MissingChannelError:
            continue
        return q, np.isfinite(q), how_used
    raise MissingChannelError(
        f"thruster {i}: no motor moment: need current I_{i}, Q_m_{i}, voltage V_{i} with n_{i}, "
        f"or commanded thrust T_pd_{i} (torque={torque!r})", field=f"I_{i}")


def _prepare(frames: list[pd.DataFrame], vehicle: Vehicle, thrusters: tuple[int, ...],
             torque: str, notes: list[str] | None = None) -> list[_Segment]:
    """Frames -> segments (split at time gaps), SI arrays for the kernel.

    Rows where a channel the fit uses is missing (NaN) are dropped and counted in ``notes``;
    the model integrates across them, and a hole longer than 5 sample intervals splits the
    log into segments.
    """
    if torque not in TORQUE_SOURCES:
        raise FitError(f"unknown torque source {torque!r}; choose from {', '.join(TORQUE_SOURCES)}",
                       field="torque")
    if not frames:
        raise FitError("no logs given")
    segs: list[_Segment] = []
    for k, fr in enumerate(frames):
        if len(fr) < 20:
            raise FitError(f"log {k} has {len(fr)} rows; need >= 20", field="t")
        t = _col(fr, "t", k)
        N = t.size
        ok = np.isfinite(t)
        exo = np.zeros((N, 6))
        for j, name in enumerate(EXO):
            if name in fr.columns:
                exo[:, j] = np.asarray(fr[name], dtype=float)
                ok &= np.isfinite(exo[:, j])
            elif name not in ("v", "r"):
                raise MissingChannelError(f"log {k} has no channel {name!r}", field=name)
        n_log = np.zeros((N, 4))
        qin = np.zeros((N, 4))
        source = ["", "", "", ""]
        for i in range(4):
            if f"n_{i + 1}" in fr.columns:
                n_log[:, i] = np.asarray(fr[f"n_{i + 1}"], dtype=float)
                ok &= np.isfinite(n_log[:, i])
            elif i + 1 in thrusters:
                raise MissingChannelError(f"log {k} has no channel 'n_{i + 1}'", field=f"n_{i + 1}")
            if i + 1 in thrusters:
                qin[:, i], good, source[i] = _torque_input(fr, i + 1, vehicle, torque)
                ok &= good
        dropped = int(np.sum(~ok))
        if dropped:
            if notes is not None:
                notes.append(f"log {k}: {dropped} rows with a missing value dropped")
            if dropped > 0.05 * N:
                raise FitError(f"log {k}: {dropped} of {N} rows have missing or non-finite values "
                               "in the channels the fit needs; interpolate or drop them first",
                               field="t")
            t, exo, n_log, qin = t[ok], exo[ok], n_log[ok], qin[ok]
            N = t.size
        dt = np.diff(t)
        if np.any(dt <= 0):
            raise FitError(f"log {k}: time is not strictly increasing", field="t")
        gap = 5.0 * float(np.median(dt))
        cuts = [0, *list(np.flatnonzero(dt > gap) + 1), N]
        seg = _Segment(t, qin, exo, n_log, tuple(source))
        for a, b in itertools.pairwise(cuts):
            if b - a >= 20:
                segs.append(seg.slice(a, b))
    if not segs:
        raise FitError("no log segment of >= 20 rows without time gaps")
    return segs


def _robust_sigma(y: np.ndarray) -> float:
    """White-noise level of a smooth signal: 1.4826 MAD of the first difference / sqrt(2)."""
    d = np.diff(y)
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class FitWarning:
    """A combination of constants the data cannot pin down (computed from the data)."""

    kind: str  # "correlation", "condition", "interval", "sensitivity", "sign", "start"
    params: tuple[str, ...]
    value: float
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "params": list(self.params), "value": self.value,
                "message": self.message}


@dataclass(frozen=True)
class ThrusterEstimate:
    """One thruster's fitted constants (SI; see :data:`UNITS`)."""

    thruster: int
    group: str
    values: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    vehicle_values: dict[str, float]
    start: dict[str, float]
    ci95_bootstrap: dict[str, tuple[float, float]] = field(default_factory=dict)
    held: tuple[str, ...] = ()
    """Constants the logs could not determine: reported at the vehicle value, with the 95%
    interval of the fit that tried (see :data:`HOLD_REL`)."""

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, val in self.values.items():
            key = name.replace("_", "") if name in ("K_1", "K_2") else name
            out[key] = val
            out[f"{key}_ci95"] = list(self.ci95[name])
            if name in self.ci95_bootstrap:
                out[f"{key}_ci95_bootstrap"] = list(self.ci95_bootstrap[name])
            out[f"{key}_vehicle"] = self.vehicle_values[name]
            out[f"{key}_held"] = name in self.held
            out[f"{key}_start"] = self.start[name]
        out["group"] = self.group
        return out


@dataclass(frozen=True)
class GroupFit:
    """The joint fit of the thrusters that drive one degree of freedom."""

    name: str
    thrusters: tuple[int, ...]
    params: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    extended_params: tuple[str, ...]
    extended_correlation: np.ndarray
    condition: float
    channel_sigma: dict[str, float]
    rmse: dict[str, float]
    evaluations: int
    input: str
    kalman_q: dict[str, float] = field(default_factory=dict)
    """Per shaft: variance rate [(rev/s)^2/s] of the speed error driven by the torque between
    samples (prediction-error filter); 0 for a pure output-error fit."""


@dataclass(frozen=True)
class ThrusterFit:
    """Result of :func:`fit_thruster`: per-thruster estimates, group fits and warnings."""

    thrusters: dict[int, ThrusterEstimate]
    groups: dict[str, GroupFit]
    warnings: tuple[FitWarning, ...]
    evaluations: int
    vehicle: Vehicle
    fitted: tuple[str, ...]
    shared: dict[str, float]
    bootstrap: int = 0

    @property
    def unreliable(self) -> tuple[int, ...]:
        """Thrusters whose speed is driven mostly by torque the log does not have (the
        "prediction" warning): their constants are not written into a vehicle file."""
        return tuple(sorted({int(w.params[0].split("_")[1]) for w in self.warnings
                             if w.kind == "prediction"}))

    def fitted_vehicle(self, provenance: dict[str, Any] | None = None) -> Vehicle:
        """The vehicle with the fitted constants written in (and ``provenance`` merged).

        Thrusters in :attr:`unreliable` keep the vehicle file's constants."""
        th = self.vehicle.thrusters
        changes: dict[str, Any] = {}
        skip = set(self.unreliable)
        for name in PER_THRUSTER:
            vals = list(getattr(th, name))
            touched = False
            for idx, est in self.thrusters.items():
                if name in est.values and idx not in skip:
                    vals[idx - 1] = est.values[name]
                    touched = True
            if touched:
                changes[name] = tuple(vals)
        sections: dict[str, Any] = {"thrusters": changes}
        if self.shared:
            sections["loss_truth"] = dict(self.shared)
        if provenance:
            sections["provenance"] = provenance
        return self.vehicle.with_values(**sections)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "thrusters": {str(i): e.to_dict() for i, e in sorted(self.thrusters.items())},
            "groups": {
                g.name: {
                    "thrusters": list(g.thrusters),
                    "params": list(g.params),
                    "correlation": g.correlation.round(4).tolist(),
                    "condition": g.condition,
                    "rmse": g.rmse,
                    "channel_sigma": g.channel_sigma,
                    "kalman_q": g.kalman_q,
                    "input": g.input,
                    "evaluations": g.evaluations,
                }
                for g in self.groups.values()
            },
            "warnings": [w.to_dict() for w in self.warnings],
            "evaluations": self.evaluations,
            "bootstrap": self.bootstrap,
        }
        if self.shared:
            out["shared"] = self.shared
        return out


# ----------------------------------------------------------------------------- the model
class _GroupModel:
    """Parameter vector <-> (TH, P) and the weighted residual of one group."""

    def __init__(self, vehicle: Vehicle, name: str, members: tuple[int, ...],
                 segs: list[_Segment], params: list[tuple[str, int | None]],
                 misalignment: bool) -> None:
        arrays = pack(vehicle, misalignment=misalignment, loss=True)
        self.TH0 = arrays.TH.copy()
        self.P0 = arrays.P.copy()
        self.HD = arrays.HD
        self.name = name
        self.members = np.array(members, dtype=np.int64)
        self.dof = GROUPS[name][1]
        self.speed = GROUPS[name][2]
        self.segs = segs
        self.params = params
        self.nfev = 0
        # n channels: a scale on the Kalman innovation sd; speed: the noise sd [m/s]
        self.sigma = np.ones(len(members) + 1)
        # per member [q, R] of the shaft-speed Kalman filter; q = 0: output error
        self.kf = np.zeros((len(members), 2))
        self.kf[:, 1] = 1.0
        self.infl = np.ones_like(self.sigma)

    def label(self, p: tuple[str, int | None]) -> str:
        return p[0] if p[1] is None else f"{p[0]}[{p[1] + 1}]"

    def base_value(self, p: tuple[str, int | None]) -> float:
        name, i = p
        if i is None:
            if name in SHARED:
                return float(self.P0[SHARED[name]])
            return float(self.P0[DRAG[self.dof][1]])
        return float(self.TH0[PER_THRUSTER[name], i])

    def arrays(self, theta: np.ndarray, params: list[tuple[str, int | None]] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        TH, P = self.TH0.copy(), self.P0.copy()
        for (name, i), val in zip(params or self.params, theta, strict=True):
            if i is not None:
                TH[PER_THRUSTER[name], i] = val
            elif name in SHARED:
                P[SHARED[name]] = val
            else:
                P[DRAG[self.dof][1]] = val
        return TH, P

    def simulate(self, TH: np.ndarray, P: np.ndarray, seg: _Segment
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """One segment: shaft-speed predictions and their sd (N, m), speed (N,), ok."""
        m = len(self.members)
        N = seg.t.size
        y0 = np.empty(m + 5)
        n0 = seg.n_log[: min(3, N)].mean(axis=0)
        u0 = abs(float(seg.exo[0, 0]))
        for j, i in enumerate(self.members):
            y0[j] = n0[i]
        for i in range(4):
            # quasi-steady initial loss, eq. (39) forcing
            y0[m + i] = (P[LAM0] + P[LAM1] * u0) * TH[C_N, i] * n0[i] * abs(n0[i])
        col = 0 if self.dof == 0 else 2
        y0[m + 4] = float(seg.exo[: min(3, N), col].mean())
        out_n = np.empty((N, m))
        out_sd = np.empty((N, m))
        out_s = np.empty(N)
        ok = group_response(self.members, self.dof, TH, P, self.HD, seg.t, seg.qin, seg.exo,
                            seg.n_log, y0, H_MAX, self.kf, out_n, out_sd, out_s)
        self.nfev += 1
        return out_n, out_sd, out_s, bool(ok)

    def channels(self) -> list[str]:
        return [*(f"n_{i + 1}" for i in self.members), self.speed]

    def outputs(self, TH: np.ndarray, P: np.ndarray, segs: list[_Segment] | None = None
                ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per channel (n_j..., speed): model minus log, and the predicted sd of each
        residual (the Kalman innovation sd for n_j; 1 for the speed), over all segments."""
        m = len(self.members)
        parts: list[list[np.ndarray]] = [[] for _ in range(m + 1)]
        sds: list[list[np.ndarray]] = [[] for _ in range(m + 1)]
        col = 0 if self.dof == 0 else 2
        for seg in segs or self.segs:
            out_n, out_sd, out_s, _ = self.simulate(TH, P, seg)
            for j, i in enumerate(self.members):
                parts[j].append(out_n[:, j] - seg.n_log[:, i])
                sds[j].append(out_sd[:, j])
            parts[m].append(out_s - seg.exo[:, col])
            sds[m].append(np.ones(seg.t.size))
        return ([np.concatenate(p) for p in parts], [np.concatenate(p) for p in sds])

    def raw_residuals(self, TH: np.ndarray, P: np.ndarray, segs: list[_Segment] | None = None
                      ) -> list[np.ndarray]:
        """Per channel (n_j..., speed): model minus log [rev/s, m/s], concatenated."""
        return self.outputs(TH, P, segs)[0]

    def normalized(self, TH: np.ndarray, P: np.ndarray, segs: list[_Segment] | None = None
                   ) -> list[np.ndarray]:
        """Per channel: residual / its predicted sd / the channel's scale ``sigma``."""
        parts, sds = self.outputs(TH, P, segs)
        return [p / (sd * sg) for p, sd, sg in zip(parts, sds, self.sigma, strict=True)]

    def residual(self, x: np.ndarray, scale: np.ndarray, segs: list[_Segment] | None = None,
                 params: list[tuple[str, int | None]] | None = None) -> np.ndarray:
        TH, P = self.arrays(x * scale, params)
        parts = self.normalized(TH, P, segs)
        r = np.concatenate([p / math.sqrt(fi) for p, fi in zip(parts, self.infl, strict=True)])
        return np.nan_to_num(r, nan=1e3, posinf=1e3, neginf=-1e3)

    def tune_kalman(self, TH: np.ndarray, P: np.ndarray) -> None:
        """Maximum-likelihood q_j, R_j of the shaft-speed filters (innovation likelihood
        sum log S + e^2 / S, Nelder-Mead in log q, log R), at the constants ``TH``, ``P``."""
        m = len(self.members)
        kf0 = self.kf.copy()

        def nll(z: np.ndarray) -> float:
            self.kf[:, 0] = np.exp(z[:m])
            self.kf[:, 1] = np.exp(z[m:])
            parts, sds = self.outputs(TH, P)
            tot = 0.0
            for j in range(m):
                e, sd = parts[j], sds[j]
                good = np.isfinite(e)
                tot += float(np.sum(2.0 * np.log(sd[good]) + (e[good] / sd[good]) ** 2))
            return tot if math.isfinite(tot) else 1e300

        z0 = np.log(np.concatenate([np.maximum(kf0[:, 0], 1e-8), np.maximum(kf0[:, 1], 1e-10)]))
        sol = optimize.minimize(nll, z0, method="Nelder-Mead",
                                options={"xatol": 0.05, "fatol": 0.5, "maxfev": 40 * m})
        self.kf[:, 0] = np.exp(sol.x[:m])
        self.kf[:, 1] = np.exp(sol.x[m:])


# ----------------------------------------------------------------------------- regression start
def _savgol(y: np.ndarray, dt: float, deriv: int) -> np.ndarray:
    win = max(5, round(1.0 / dt) | 1)
    win = min(win, (y.size - 1) | 1 if y.size % 2 == 0 else y.size)
    if win < 5:
        return np.gradient(y, dt) if deriv else y.copy()
    return signal.savgol_filter(y, win, 2, deriv=deriv, delta=dt)


def _first_order(x: np.ndarray, t: np.ndarray, tau: float, x0: float) -> np.ndarray:
    """Exact ZOH discretisation of tau dy/dt = x - y."""
    y = np.empty_like(x)
    y[0] = x0
    a = np.exp(-np.diff(t) / tau)
    for k in range(1, x.size):
        y[k] = a[k - 1] * y[k - 1] + (1.0 - a[k - 1]) * x[k - 1]
    return y


Key = tuple[str, int | None]


def _regression_start(model: _GroupModel, fit: tuple[str, ...]) -> tuple[dict[Key, float], list[str]]:
    """Equation-error solution of eq. (41) (and the speed equation for tau).

    For each candidate tau (grid), the loss is the forcing lam(u) C_n n|n| filtered by eq. (39);
    K_1, K_2 solve eq. (41) by linear least squares, given the motor moment Q_m, with
    Savitzky-Golay n, dn/dt and Q_m (one filter for all, so that they are not shifted against
    each other); tau is the grid value with the least equation error of the speed equation
    (eq. 4 with the delivered thrust).
    """
    TH, P = model.TH0, model.P0
    notes: list[str] = []
    taus = np.geomspace(0.3, 30.0, 13)
    score = np.zeros(taus.size)
    sols: list[dict[int, tuple[float, float]]] = [dict() for _ in taus]
    col = 0 if model.dof == 0 else 2
    mass = P[M_U] if model.dof == 0 else P[M_W]
    f = np.empty(5)
    for it, tau in enumerate(taus):
        rows: dict[int, list[np.ndarray]] = {i: [] for i in model.members}
        rhs: dict[int, list[np.ndarray]] = {i: [] for i in model.members}
        speed_res: list[np.ndarray] = []
        losses: dict[int, list[np.ndarray]] = {i: [] for i in model.members}
        for seg in model.segs:
            dt = float(np.median(np.diff(seg.t)))
            u = seg.exo[:, 0]
            lam = P[LAM0] + P[LAM1] * np.abs(u)
            force = np.zeros(seg.t.size)
            for i in range(4):
                ns = _savgol(seg.n_log[:, i], dt, 0)
                F0 = TH[C_N, i] * ns * np.abs(ns)
                loss = _first_order(lam * F0, seg.t, tau, lam[0] * F0[0])
                force += model.HD[model.dof, i] * (F0 - loss)
                if i not in model.members:
                    continue
                losses[i].append(loss)
                nd = _savgol(seg.n_log[:, i], dt, 1)
                # the same smoothing on the torque input as on n (no relative lag)
                Qs = _savgol(seg.qin[:, i], dt, 0)
                # eq. (41): K_1 n|n| + K_2 Delta = Q_m - 2 pi J_m dn/dt - 2 pi K_n n
                rows[i].append(np.column_stack([ns * np.abs(ns), loss]))
                rhs[i].append(Qs - TWO_PI * TH[J_M, i] * nd - TWO_PI * TH[K_N, i] * ns)
            sd = _savgol(seg.exo[:, col], dt, 1)
            ss = _savgol(seg.exo[:, col], dt, 0)
            fd = np.empty(seg.t.size)
            for k in range(seg.t.size):
                ex = seg.exo[k]
                uu = ss[k] if model.dof == 0 else ex[0]
                ww = ss[k] if model.dof == 2 else ex[2]
                free_accel(uu, ex[1], ww, ex[3], ex[4], ex[5], P, f)
                fd[k] = f[model.dof]
            speed_res.append(sd - fd - force / mass)
        sr = np.concatenate(speed_res)
        score[it] = float(sr @ sr)
        for i in model.members:
            A = np.concatenate(rows[i])
            b = np.concatenate(rhs[i])
            if np.linalg.norm(A[:, 1]) < 1e-12:
                A = A[:, :1]
            coef, *_ = np.linalg.lstsq(A, b, rcond=None)
            k2 = float(coef[1]) if coef.size > 1 else float("nan")
            sols[it][i] = (float(coef[0]), k2)
    best = int(np.argmin(score))
    start: dict[tuple[str, int | None], float] = {}
    for i in model.members:
        k1, k2 = sols[best][i]
        start[("K_1", i)] = k1
        start[("K_2", i)] = k2
        start[("tau", i)] = float(taus[best])
    out: dict[tuple[str, int | None], float] = {}
    for p in model.params:
        base = model.base_value(p)
        val = start.get(p, base)
        lo, hi = RUNOFF
        ok = math.isfinite(val)
        if p[0] in POSITIVE or p[0] == "K_2":
            ok = ok and val > 0 and (base <= 0 or lo * 2 < val / base < hi / 2)
        if p[0] == "tau" and best in (0, taus.size - 1):
            ok = False
        if not ok:
            if p in start:
                notes.append(f"{model.label(p)}: regression gave {val:.4g}; started from the "
                             f"vehicle value {base:.4g}")
            val = base
        out[p] = val
    return out, notes


# ----------------------------------------------------------------------------- fitting
def _check_spins(segs: list[_Segment], thrusters: tuple[int, ...]) -> None:
    for i in thrusters:
        peak = max(float(np.max(np.abs(s.n_log[:, i - 1]))) for s in segs)
        if peak <= SPIN_MIN:
            raise FitError(
                f"thruster {i} never spins (|n| <= {peak:.3g} rev/s in every log): nothing to fit; "
                f"leave it out (thrusters=...)", field=f"n_{i}")


def _scales(model: _GroupModel, params: list[tuple[str, int | None]]) -> np.ndarray:
    out = []
    for p in params:
        b = abs(model.base_value(p))
        out.append(b if b > 0 else {"K_2": 1e-3, "lam0": 0.01, "lam1": 0.01}.get(p[0], 1.0))
    return np.array(out)


def _bounds(model: _GroupModel, params: list[tuple[str, int | None]], scale: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = [], []
    for p, s in zip(params, scale, strict=True):
        base = model.base_value(p)
        if p[0] in POSITIVE and base > 0:
            lo.append(RUNOFF[0] * base / s)
            hi.append(RUNOFF[1] * base / s)
        elif p[0] in SHARED:
            # a loss fraction: >= 0 (eq. 39 forcing lam(u) C_n n|n|, loss only shrinks thrust)
            lo.append(0.0)
            hi.append(max(1.0 / s, 1.0))
        else:
            lo.append(-RUNOFF[1])
            hi.append(RUNOFF[1])
    return np.array(lo), np.array(hi)


def _autocorr_inflation(r: np.ndarray) -> float:
    """(1 + rho) / (1 - rho) for the lag-1 autocorrelation rho of a residual (>= 1, <= 100)."""
    if r.size < 3 or not np.any(r):
        return 1.0
    r = r - r.mean()
    rho = float(r[1:] @ r[:-1] / (r @ r))
    rho = min(max(rho, 0.0), 0.99)
    return min((1.0 + rho) / (1.0 - rho), 100.0)


def _jacobian(fun, x: np.ndarray, rel: float = 1e-4) -> np.ndarray:
    """Central-difference Jacobian of ``fun`` at ``x`` (scaled parameters, step ``rel``)."""
    cols = []
    for j in range(x.size):
        h = rel * max(abs(x[j]), 1.0)
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        cols.append((fun(xp) - fun(xm)) / (2 * h))
    return np.column_stack(cols)


def _corr(cov: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov / np.outer(d, d)
    return np.nan_to_num(c)


def _fit_group(vehicle: Vehicle, name: str, members: tuple[int, ...], segs: list[_Segment],
               fit: tuple[str, ...], misalignment: bool, warnings: list[FitWarning],
               kalman: bool = True, held: frozenset[Key] = frozenset(),
               strict_sign: bool = True, kf0: np.ndarray | None = None,
               warm: dict[Key, float] | None = None
               ) -> tuple[GroupFit, dict[Key, float], dict[Key, float], _GroupModel, np.ndarray]:
    params: list[tuple[str, int | None]] = [(p, i) for i in members for p in fit
                                            if p in PER_THRUSTER and (p, i) not in held]
    params += [(p, None) for p in fit if p in SHARED]
    model = _GroupModel(vehicle, name, members, segs, params, misalignment)
    m = len(members)
    # channel noise: robust first-difference estimate, then ML re-estimate from residuals
    chans = model.channels()
    col = 0 if model.dof == 0 else 2
    data = ([np.concatenate([s.n_log[:, i] for s in segs]) for i in members]
            + [np.concatenate([s.exo[:, col] for s in segs])])
    dt_med = float(np.median(np.concatenate([np.diff(s.t) for s in segs])))
    for c, y in enumerate(data):
        sg = max(_robust_sigma(y), 1e-3 * float(np.std(y)) + 1e-9)
        if c < m:
            model.kf[c] = (sg ** 2 / dt_med if kalman else 0.0, sg ** 2)
        else:
            model.sigma[c] = sg
    if kf0 is not None:
        model.kf[:] = kf0
    start, notes = _regression_start(model, fit)
    for note in notes:
        warnings.append(FitWarning("start", (), float("nan"), f"{name}: {note}"))
    scale = _scales(model, params)
    x0 = np.array([(warm or start).get(p, start[p]) for p in params]) / scale
    lo, hi = _bounds(model, params, scale)
    x0 = np.clip(x0, lo + 1e-6 * (hi - lo), hi - 1e-6 * (hi - lo))

    def fun(x: np.ndarray) -> np.ndarray:
        return model.residual(x, scale)

    def rescale(x: np.ndarray, tune: bool = True) -> None:
        """Noise model at ``x``: Kalman q, R by ML, then each channel's residual scale."""
        TH, P = model.arrays(x * scale)
        if kalman and tune and kf0 is None:
            model.tune_kalman(TH, P)
        model.sigma[:] = 1.0
        for c, r in enumerate(model.normalized(TH, P)):
            model.sigma[c] = max(float(np.sqrt(np.nanmean(r ** 2))), 1e-12)

    rescale(x0)
    base_cost = float(np.sum(fun(x0) ** 2))
    if not math.isfinite(base_cost):
        raise FitError(f"{name}: the model cannot be simulated from the start values")
    x = x0
    for tol in ((1e-4, 1e-8) if warm is None else (1e-8,)):
        sol = optimize.least_squares(fun, x, bounds=(lo, hi), x_scale=1.0, method="trf",
                                     xtol=tol, ftol=tol, max_nfev=100)
        if sol.status <= 0 or not np.all(np.isfinite(sol.x)):
            raise FitError(f"{name}: output-error fit failed ({sol.message})")
        x = sol.x
        rescale(x, tune=tol > 1e-6 or warm is not None)
    # run-off to non-physical values
    for p, xv, a, b in zip(params, x, lo, hi, strict=True):
        if p[0] in POSITIVE and (xv <= a * 1.01 or xv >= b * 0.99):
            raise FitError(
                f"{name}: {model.label(p)} ran off to {xv * scale[params.index(p)]:.4g} "
                f"{UNITS[p[0]]} (vehicle value {model.base_value(p):.4g}, allowed "
                f"{RUNOFF[0]}x..{RUNOFF[1]}x): non-physical; check the channels and units, or "
                f"hold {p[0]} at the vehicle value", field=p[0])
    TH, P = model.arrays(x * scale)
    model.infl = np.array([_autocorr_inflation(r) for r in model.normalized(TH, P)])
    parts = model.raw_residuals(TH, P)
    rmse = {ch: float(np.sqrt(np.mean(r ** 2))) for ch, r in zip(chans, parts, strict=True)
            if r.size}
    for j, ch in enumerate(chans[:m]):
        # speed change per sample that the unlogged torque drives, against the speed itself
        step = math.sqrt(float(model.kf[j, 0]) * dt_med)
        level = float(np.sqrt(np.mean(data[j] ** 2)))
        ratio = step / max(level, 1e-9)
        if ratio > PREDICT_WARN:
            warnings.append(FitWarning(
                "prediction", (ch,), ratio,
                f"{name}: the torque between log samples, which the log does not have, moves "
                f"{ch} by {step:.2g} rev/s per sample, {100 * ratio:.0f}% of its RMS "
                f"{level:.2g} rev/s (a thruster chattering about zero): its constants are not "
                "reliable, whatever their intervals say"))
    # extended set: fitted + constants held at vehicle values (C_n, loss scale, drag)
    extra: list[tuple[str, int | None]] = [("C_n", i) for i in members if ("C_n", i) not in params]
    extra += [(p, None) for p in SHARED if (p, None) not in params]
    extra.append((DRAG[model.dof][0], None))
    ext = params + extra
    ext_scale = np.concatenate([scale, _scales(model, extra)])
    x_ext = np.concatenate([x, np.array([model.base_value(p) for p in extra]) / ext_scale[len(x):]])

    def fun_ext(xe: np.ndarray) -> np.ndarray:
        return model.residual(xe, ext_scale, params=ext)

    J_ext = _jacobian(fun_ext, x_ext)
    J = J_ext[:, : len(params)]
    r = fun(x)
    dof = max(r.size - len(params), 1)
    s2 = float(r @ r) / dof
    colnorm = np.linalg.norm(J, axis=0)
    dead = colnorm < 1e-8 * max(float(colnorm.max()), 1e-300)
    cov_s = s2 * np.linalg.pinv(J.T @ J)
    cov_s[dead, :] = 0.0
    cov_s[:, dead] = 0.0
    cov_s[dead, dead] = np.inf
    cov = cov_s * np.outer(scale, scale)
    corr = _corr(np.where(np.isfinite(cov), cov, 0.0))
    Jn = J[:, ~dead] / colnorm[~dead] if np.any(~dead) else J
    sv = np.linalg.svd(Jn, compute_uv=False) if Jn.size else np.array([1.0])
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    e_norm = np.linalg.norm(J_ext, axis=0)
    e_ok = e_norm > 1e-8 * max(float(e_norm.max()), 1e-300)
    corr_ext = np.zeros((len(ext), len(ext)))
    if np.any(e_ok):
        cov_e = np.linalg.pinv(J_ext[:, e_ok].T @ J_ext[:, e_ok])
        corr_ext[np.ix_(e_ok, e_ok)] = _corr(cov_e)
    labels = [model.label(p) for p in params]
    ext_labels = [model.label(p) for p in ext]
    values = x * scale
    # identifiability warnings, from the data
    for j, p in enumerate(params):
        if dead[j]:
            warnings.append(FitWarning(
                "sensitivity", (labels[j],), 0.0,
                f"{name}: {labels[j]} has no effect on the logged outputs: not identifiable from "
                "these logs (kept at its start value)"))
            continue
        half = 1.96 * math.sqrt(cov[j, j])
        rel = half / abs(values[j]) if values[j] != 0 else float("inf")
        if rel > REL_CI_WARN:
            warnings.append(FitWarning(
                "interval", (labels[j],), rel,
                f"{name}: {labels[j]} = {values[j]:.4g} +- {half:.3g} (95%, +-{100 * rel:.0f}%): "
                "poorly identified by these logs"))
        if p[0] == "K_2" and values[j] + half < 0 and strict_sign:
            raise FitError(f"{name}: {labels[j]} = {values[j]:.4g} is significantly negative "
                           f"(95% CI upper {values[j] + half:.3g}): non-physical", field="K_2")
    for a in range(len(ext)):
        for b in range(a + 1, len(ext)):
            if a >= len(params) and b >= len(params):
                continue
            # the larger of: correlation among the fitted constants (the held ones at their
            # values), and in the extended set (the held ones free too)
            c = corr_ext[a, b]
            if b < len(params) and abs(corr[a, b]) > abs(c):
                c = corr[a, b]
            if abs(c) > CORR_WARN:
                held = [ext_labels[k] for k in (a, b) if k >= len(params)]
                tail = (f"; the fit holds {held[0]} at the vehicle value, so the estimate of the "
                        "other is only as good as that value") if held else ""
                warnings.append(FitWarning(
                    "correlation", (ext_labels[a], ext_labels[b]), float(c),
                    f"{name}: {ext_labels[a]} and {ext_labels[b]} are correlated {c:+.3f} in these "
                    f"logs: the data cannot separate them{tail}"))
    if cond > COND_WARN:
        warnings.append(FitWarning(
            "condition", tuple(labels), cond,
            f"{name}: condition number {cond:.3g} of the scaled Jacobian: the fitted constants "
            "are nearly dependent in these logs"))
    gf = GroupFit(
        name=name, thrusters=tuple(i + 1 for i in members), params=tuple(labels), values=values,
        covariance=cov, correlation=corr, extended_params=tuple(ext_labels),
        extended_correlation=corr_ext, condition=cond,
        channel_sigma={**{c: math.sqrt(float(model.kf[j, 1])) * float(model.sigma[j])
                          for j, c in enumerate(chans[:m])}, chans[m]: float(model.sigma[m])},
        kalman_q={c: float(model.kf[j, 0]) for j, c in enumerate(chans[:m])},
        rmse=rmse, evaluations=model.nfev,
        input="; ".join(f"Q_m[{i + 1}] from " + "/".join(sorted({_SOURCE_TEXT[s.source[i]]
                                                               for s in segs}))
                        for i in members),
    )
    return gf, {p: float(v) for p, v in zip(params, values, strict=True)}, start, model, scale


def _bootstrap(model: _GroupModel, x: np.ndarray, scale: np.ndarray, n_boot: int,
               segment_s: float, rng: np.random.Generator) -> np.ndarray:
    """Refit on resampled log segments (with replacement); returns (n_boot, p) values."""
    pieces: list[_Segment] = []
    for seg in model.segs:
        dt = float(np.median(np.diff(seg.t)))
        L = max(20, round(segment_s / dt))
        for a in range(0, seg.t.size - 19, L):
            pieces.append(seg.slice(a, min(a + L, seg.t.size)))
    if len(pieces) < 4:
        raise FitError(f"bootstrap needs >= 4 log segments of {segment_s:g} s; got {len(pieces)}")
    lo, hi = _bounds(model, model.params, scale)
    out = np.empty((n_boot, x.size))
    for b in range(n_boot):
        pick = [pieces[k] for k in rng.integers(0, len(pieces), len(pieces))]
        sol = optimize.least_squares(lambda xx, pk=pick: model.residual(xx, scale, pk), x,
                                     bounds=(lo, hi), method="trf", max_nfev=60)
        out[b] = sol.x * scale
    return out


def fit_thruster(
    frames: list[pd.DataFrame] | pd.DataFrame,
    vehicle: Vehicle,
    *,
    fit: tuple[str, ...] = DEFAULT_FIT,
    thrusters: tuple[int, ...] | None = None,
    bootstrap: int = 0,
    segment_s: float = 60.0,
    torque: str = "auto",
    misalignment: bool = True,
    seed: int = 0,
    kalman: bool = True,
    hold_unidentified: bool = True,
) -> ThrusterFit:
    """Fit thruster constants from lake logs (prediction error for the shafts, output error
    for the vehicle speed; see the module docstring).

    Parameters
    ----------
    frames
        Logs in canonical channels (SI): ``t`` [s], ``u``, ``w`` [m/s], ``q`` [rad/s],
        ``theta`` [rad] (``v``, ``r`` optional, taken as 0), ``n_i`` [rev/s], and a torque
        channel (``I_i`` [A], ``Q_m_i`` [N m], ``V_i`` [V]) or ``T_pd_i`` [N]. Rows with a
        missing value in a channel the fit uses are dropped (a warning counts them).
    vehicle
        The vehicle file the ESC and controller ran (nominal): its motor law and motor map
        turn T_pd or current into Q_m; start and held values, drag, loss scale.
    fit
        Constants to fit: per thruster ``K_1`` [N m/(rev/s)^2], ``K_2`` [N m/N], ``tau`` [s],
        ``K_n`` [N m s], ``J_m`` [kg m^2], ``C_n`` [N/(rev/s)^2]; shared ``lam0`` [-],
        ``lam1`` [s/m] (default :data:`DEFAULT_FIT`). The others are held at the vehicle's
        values.
    thrusters
        Which of 1..4 (default: those of each group that the logs have); a group is fitted when
        any of its thrusters is selected, the rest of the group joins it.
    bootstrap
        Number of bootstrap refits over ``segment_s``-long log segments (0: none).
    torque
        Source of Q_m (:data:`TORQUE_SOURCES`): ``auto`` (the first of current, Q_m, voltage,
        law that the log has), ``current``, ``Q_m``, ``voltage``, or ``law`` (T_pd through
        the vehicle file's motor law at the logged speed).
    misalignment
        Use the vehicle file's misaligned allocation H_Delta (eq. 7) for the delivered force.
    seed
        Seed of the bootstrap resampling.
    kalman
        Prediction-error shaft fit (default); ``False``: pure output error.
    hold_unidentified
        Hold a per-thruster constant the logs cannot determine (95 % half-width > its value,
        or K_2 significantly negative) at the vehicle value and refit the rest; ``False``:
        keep it (a significantly negative K_2 is then a :class:`FitError`).

    Raises :class:`FitError` for a thruster that never spins, a fit that runs off to
    non-physical values, or logs too short; :class:`MissingChannelError` for missing channels.
    """
    if isinstance(frames, pd.DataFrame):
        frames = [frames]
    fit = tuple(fit)
    unknown = [p for p in fit if p not in PER_THRUSTER and p not in SHARED]
    if unknown or not fit:
        raise FitError(f"cannot fit {unknown or 'nothing'}; choose from "
                       f"{', '.join([*PER_THRUSTER, *SHARED])}", field="fit")
    if bootstrap < 0:
        raise FitError(f"bootstrap must be >= 0, got {bootstrap}", field="bootstrap")
    if thrusters is None:
        thrusters = tuple(i for i in range(1, 5) if all(f"n_{i}" in fr.columns for fr in frames))
    thrusters = tuple(sorted(set(thrusters)))
    if not thrusters or any(not 1 <= i <= 4 for i in thrusters):
        raise FitError(f"thrusters must be among 1..4, got {thrusters}", field="thrusters")
    groups = {g: tuple(i for i in members) for g, (members, _, _) in GROUPS.items()
              if any(i + 1 in thrusters for i in members)}
    all_members = tuple(sorted(i + 1 for ms in groups.values() for i in ms))
    notes: list[str] = []
    segs = _prepare(frames, vehicle, all_members, torque, notes)
    _check_spins(segs, all_members)
    warnings: list[FitWarning] = [FitWarning("data", (), float("nan"), n) for n in notes]
    estimates: dict[int, ThrusterEstimate] = {}
    group_fits: dict[str, GroupFit] = {}
    shared: dict[str, float] = {}
    rng = np.random.default_rng(seed)
    total = 0
    group_vehicle = vehicle
    for gname, members in groups.items():
        # the loss scale is shared: fitted in the first group (surge, where the loss is
        # large), held at that value in the next
        gfit = fit if not shared else tuple(p for p in fit if p not in SHARED)
        held: frozenset[Key] = frozenset()
        held_ci: dict[Key, tuple[float, float]] = {}
        first_start: dict[Key, float] = {}
        kf_first: np.ndarray | None = None
        vals: dict[Key, float] = {}
        for attempt in range(2):
            group_warnings: list[FitWarning] = []
            gf, vals, start, model, scale = _fit_group(
                group_vehicle, gname, members, segs, gfit, misalignment, group_warnings, kalman,
                held,
                strict_sign=attempt > 0 or not hold_unidentified, kf0=kf_first,
                warm=vals if attempt else None)
            kf_first = model.kf.copy()
            total += model.nfev
            new: dict[Key, tuple[float, float]] = {}
            for k, p in enumerate(model.params):
                half = 1.96 * math.sqrt(gf.covariance[k, k])
                wide = not math.isfinite(half) or half > HOLD_REL * abs(vals[p])
                negative = p[0] == "K_2" and vals[p] + half < 0
                if p[1] is not None and (wide or negative):
                    new[p] = (vals[p] - half, vals[p] + half)
            if not hold_unidentified or not new or attempt:
                break
            held = frozenset(new)
            held_ci = new
            first_start = start
        warnings += group_warnings
        for p, (lo_, hi_) in held_ci.items():
            warnings.append(FitWarning(
                "held", (model.label(p),), float("nan"),
                f"{gname}: {model.label(p)} is not identifiable from these logs (fitted 95% CI "
                f"[{lo_:.3g}, {hi_:.3g}] {UNITS[p[0]]}: wider than +-{100 * HOLD_REL:.0f}% of the "
                f"value, or non-physical): held at the vehicle value {model.base_value(p):.4g} "
                "and the others refitted"))
        boot_ci: dict[tuple[str, int | None], tuple[float, float]] = {}
        if bootstrap:
            x = np.array([vals[p] for p in model.params]) / scale
            draws = _bootstrap(model, x, scale, bootstrap, segment_s, rng)
            for j, p in enumerate(model.params):
                lo, hi = np.percentile(draws[:, j], [2.5, 97.5])
                boot_ci[p] = (float(lo), float(hi))
        group_fits[gname] = gf
        for p, v in vals.items():
            if p[1] is None:
                shared[p[0]] = v
        if shared:
            group_vehicle = vehicle.with_values(loss_truth=dict(shared))
        for i in members:
            names = [p for p in fit if p in PER_THRUSTER]
            idx = {p: k for k, p in enumerate(model.params)}
            ci: dict[str, tuple[float, float]] = {}
            value: dict[str, float] = {}
            begin: dict[str, float] = {}
            for name in names:
                if (name, i) in held_ci:
                    value[name] = model.base_value((name, i))
                    ci[name] = held_ci[(name, i)]
                    begin[name] = first_start[(name, i)]
                    continue
                k = idx[(name, i)]
                half = 1.96 * math.sqrt(gf.covariance[k, k])
                value[name] = vals[(name, i)]
                ci[name] = (vals[(name, i)] - half, vals[(name, i)] + half)
                begin[name] = start[(name, i)]
            estimates[i + 1] = ThrusterEstimate(
                thruster=i + 1, group=gname, values=value, ci95=ci,
                vehicle_values={name: model.base_value((name, i)) for name in names},
                start=begin,
                ci95_bootstrap={name: boot_ci[(name, i)] for name in names if (name, i) in boot_ci},
                held=tuple(name for name in names if (name, i) in held_ci),
            )
    return ThrusterFit(thrusters=estimates, groups=group_fits, warnings=tuple(warnings),
                       evaluations=total, vehicle=vehicle, fitted=fit, shared=shared,
                       bootstrap=bootstrap)


def validate(fit: ThrusterFit, frames: list[pd.DataFrame] | pd.DataFrame, *,
             torque: str = "auto", misalignment: bool = True) -> dict[str, Any]:
    """Score the fitted model on other logs: RMSE of shaft speeds [rev/s] and vehicle speed [m/s].

    Returns ``{"fitted": {channel: rmse}, "nominal": {channel: rmse}, "improvement": {...}}``
    where the nominal model is the vehicle the fit started from and ``improvement`` is
    1 - fitted / nominal per channel (positive: the fit predicts better).
    """
    if isinstance(frames, pd.DataFrame):
        frames = [frames]
    members_all = tuple(t for g in fit.groups.values() for t in g.thrusters)
    segs = _prepare(frames, fit.vehicle, members_all, torque)
    fitted_vehicle = fit.fitted_vehicle()
    out: dict[str, dict[str, float]] = {"fitted": {}, "nominal": {}, "improvement": {}}
    for g in fit.groups.values():
        members = tuple(i - 1 for i in g.thrusters)
        for key, veh in (("fitted", fitted_vehicle), ("nominal", fit.vehicle)):
            model = _GroupModel(veh, g.name, members, segs, [], misalignment)
            parts = model.raw_residuals(model.TH0, model.P0)
            for ch, r in zip(model.channels(), parts, strict=True):
                if r.size:
                    out[key][ch] = float(np.sqrt(np.nanmean(r ** 2)))
    for ch, v in out["fitted"].items():
        nom = out["nominal"][ch]
        out["improvement"][ch] = 1.0 - v / nom if nom > 0 else 0.0
    return out
