"""Thruster constants from lake logs: C_n, tau, the loss scale, K_1, K_n (J_m, K_2 on request).

Two stages (docs/fit.md), each a bounded maximum-a-posteriori fit with the vehicle file's
values as priors (:mod:`auvlog.fit.priors`, :mod:`auvlog.fit.estimation`):

1. **Delivered thrust** (:mod:`auvlog.fit.propulsion`): the loss (39) and the thrust (9),
   (38) of all four thrusters, driven by the logged shaft speeds, move the vehicle by eq. (4).
   Surge and yaw together (u, r) identify C_n, tau of the mains and the loss scale
   lam0, lam1; heave and pitch (w, q) those of the verticals. The off-diagonal entries of
   H_Delta (eq. 7) are nuisance constants with the misalignment prior; the diagonal ones
   (cos gamma_3 cos gamma_1 ..., within a few per cent of 1) are held and their uncertainty
   propagated. The order is horizontal, vertical, horizontal, so each group sees the other's
   estimates and uncertainty.
2. **Shaft** (:mod:`auvlog.fit.shaft`): eq. (41) of each thruster, K_1 and K_n (by default;
   J_m, K_2 on request), by a prediction-error Kalman filter at the log's native rate, the
   motor moment from :mod:`auvlog.fit.torque` (current, voltage, or the ESC law at the
   filter's speed: errors in variables), the loss from stage 1.

A constant the data do not determine (:data:`auvlog.fit.estimation.INFO_RATIO`,
:data:`auvlog.fit.estimation.REL_CI`) is *not identified*: it keeps the vehicle file's value
with the prior's interval, the rest of its group is refitted with it held, and it is never
written into a vehicle file. A group or shaft whose fit fails is held and reported in a
warning; the others go on. :func:`validate` scores a fit on other logs against the input
vehicle.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from auvlog.errors import FitError, MissingChannelError
from auvlog.fit.estimation import INFO_RATIO, REL_CI, Z95, Estimate
from auvlog.fit.priors import DEFAULT_FIT, Priors, wrench_prior
from auvlog.fit.propulsion import (
    GAP_SAMPLES,
    GROUP_SPECS,
    H_MAX,
    GroupResult,
    PropulsionState,
    Segment,
    fit_groups,
    group_filter,
    initial_state,
    segments_from_frames,
)
from auvlog.fit.shaft import SHAFT_PARAMS, ShaftModel, ShaftSegment, fit_shaft
from auvlog.fit.torque import SOURCES, TorqueModel, torque_model
from auvlog.model.params import pack
from auvlog.vehicle import Vehicle

if TYPE_CHECKING:
    from auvlog.fit.tank_shaft import TankShaft

PER_THRUSTER = ("C_n", "tau", "K_1", "K_n", "J_m", "K_2")
SHARED = ("lam0", "lam1")
FITTABLE = (*PER_THRUSTER, *SHARED)
UNITS = {"K_1": "N*m/(rev/s)^2", "K_2": "N*m/N", "tau": "s", "K_n": "N*m*s", "J_m": "kg*m^2",
         "C_n": "N/(rev/s)^2", "lam0": "1", "lam1": "s/m", "H_Delta": "1 or m"}
TORQUE_SOURCES = SOURCES
SPIN_MIN = 0.05
"""A thruster whose |n| never exceeds this (rev/s) is not spinning: its constants are held."""
TANK_CHI2_WARN = 13.8
"""chi^2 (2 dof, 0.1 % false alarms) above which the tank's and the lake's K_1, K_n disagree."""
TANK_TAU_CHI2_WARN = 10.8
"""chi^2 (1 dof, 0.1 % false alarms) above which the tank's and the lake's tau disagree."""
PREDICT_WARN = 0.1
"""Per-sample shaft-speed change driven by the unlogged torque (sqrt(q dt)), relative to the
RMS speed, above which a shaft's constants are not identified (a thruster chattering about
zero thrust)."""


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class FitWarning:
    """Something the user must know about a fit (kind, constants concerned, message)."""

    kind: str
    params: tuple[str, ...]
    value: float
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "params": list(self.params),
                "value": None if not math.isfinite(self.value) else self.value,
                "message": self.message}


@dataclass(frozen=True)
class Constant:
    """One estimated constant (SI) with its 95 % interval and where it came from."""

    name: str
    value: float
    ci95: tuple[float, float]
    prior: float
    identified: bool
    info_ratio: float
    """Posterior over prior variance the fit reached, also when the constant is not identified
    (1: nothing estimated)."""
    held_share: float = 0.0
    """Fraction of the variance from held constants (misalignment, motor map, ...)."""
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "ci95": list(self.ci95), "vehicle": self.prior,
                "identified": self.identified, "info_ratio": self.info_ratio,
                "held_share": self.held_share, **({"note": self.note} if self.note else {})}


@dataclass(frozen=True)
class ThrusterEstimate:
    """One thruster's constants, the group that saw its thrust and the torque it used."""

    thruster: int
    group: str
    constants: dict[str, Constant]
    torque: str = ""
    torque_check: dict[str, Any] = field(default_factory=dict)

    @property
    def values(self) -> dict[str, float]:
        return {k: c.value for k, c in self.constants.items()}

    @property
    def ci95(self) -> dict[str, tuple[float, float]]:
        return {k: c.ci95 for k, c in self.constants.items()}

    @property
    def held(self) -> tuple[str, ...]:
        """Constants not identified (the vehicle file's value is kept)."""
        return tuple(k for k, c in self.constants.items() if not c.identified)

    def to_dict(self) -> dict[str, Any]:
        return {"group": self.group, "torque": self.torque, "torque_check": self.torque_check,
                **{k: c.to_dict() for k, c in self.constants.items()}}


@dataclass(frozen=True)
class GroupSummary:
    """One stage-1 group or shaft fit: what it fitted, noise, RMSE, evaluations."""

    name: str
    params: tuple[str, ...]
    correlation: np.ndarray
    condition: float
    rmse: dict[str, float]
    noise: dict[str, float]
    tau_int: float
    evaluations: int
    failed: str = ""


@dataclass(frozen=True)
class ThrusterFit:
    """Result of :func:`fit_thruster`."""

    thrusters: dict[int, ThrusterEstimate]
    shared: dict[str, Constant]
    wrench: dict[str, Constant]
    """Nuisance H_Delta entries (eq. 7) seen by the groups: information for the misalignment
    fit, never written by this one."""
    groups: dict[str, GroupSummary]
    warnings: tuple[FitWarning, ...]
    evaluations: int
    vehicle: Vehicle
    fitted: tuple[str, ...]
    priors: Priors
    torque: str

    def constants(self) -> dict[str, Constant]:
        """Every reported constant by label (``K_1[1]``, ``lam0``, ...)."""
        out = {f"{k}[{i}]": c for i, e in self.thrusters.items() for k, c in e.constants.items()}
        out.update(self.shared)
        return out

    def fitted_vehicle(self, provenance: dict[str, Any] | None = None) -> Vehicle:
        """The input vehicle with the *identified* constants written in (the others keep the
        vehicle file's values), and ``provenance`` merged."""
        th = self.vehicle.thrusters
        changes: dict[str, Any] = {}
        for name in PER_THRUSTER:
            vals = list(getattr(th, name))
            touched = False
            for i, e in self.thrusters.items():
                c = e.constants.get(name)
                if c is not None and c.identified:
                    vals[i - 1] = c.value
                    touched = True
            if touched:
                changes[name] = tuple(vals)
        sections: dict[str, Any] = {"thrusters": changes}
        loss = {k: c.value for k, c in self.shared.items() if c.identified}
        if loss:
            sections["loss_truth"] = loss
        if provenance:
            sections["provenance"] = provenance
        return self.vehicle.with_values(**sections)

    def to_dict(self) -> dict[str, Any]:
        return {
            "thrusters": {str(i): e.to_dict() for i, e in sorted(self.thrusters.items())},
            "shared": {k: c.to_dict() for k, c in self.shared.items()},
            "wrench": {k: c.to_dict() for k, c in self.wrench.items()},
            "groups": {
                g.name: {"params": list(g.params), "correlation": g.correlation.round(4).tolist(),
                         "condition": g.condition, "rmse": g.rmse, "noise": g.noise,
                         "tau_int": g.tau_int, "evaluations": g.evaluations,
                         **({"failed": g.failed} if g.failed else {})}
                for g in self.groups.values()},
            "warnings": [w.to_dict() for w in self.warnings],
            "evaluations": self.evaluations,
            "fitted": list(self.fitted),
            "torque": self.torque,
        }


# ----------------------------------------------------------------------------- data
def _col(fr: pd.DataFrame, name: str, k: int) -> np.ndarray:
    if name not in fr.columns:
        raise MissingChannelError(f"log {k} has no channel {name!r}", field=name)
    return np.asarray(fr[name], dtype=float)


def native_rows(fr: pd.DataFrame, i: int) -> tuple[np.ndarray, int]:
    """Rows of thruster ``i``'s own samples in a frame resampled to a faster grid (a
    multi-rate MCAP), and the offset of its held command channel.

    The decimation m is the median run length of the held ``T_pd_i``; the phase is the one
    whose ``n_i`` is roughest (interpolated rows average two samples, so their noise is
    smaller); ``T_pd_i`` belongs to the sample nearest its change, ``shift`` rows later."""
    N = len(fr)
    if f"T_pd_{i}" not in fr.columns:
        return np.arange(N), 0
    T = np.asarray(fr[f"T_pd_{i}"], dtype=float)
    ch = np.flatnonzero(np.diff(T) != 0) + 1
    m = int(np.median(np.diff(ch))) if ch.size > 10 else 1
    if m <= 1:
        return np.arange(N), 0
    n = np.asarray(fr[f"n_{i}"], dtype=float)
    rough = [np.nanvar(np.diff(n[p::m], 2)) for p in range(m)]
    phase = int(np.argmax(rough))
    shift = (int(np.bincount(ch % m, minlength=m).argmax()) - phase) % m
    return np.arange(phase, N, m), shift


def _shaft_inputs(frames: list[pd.DataFrame], i: int, vehicle: Vehicle, source: str,
                  priors: Priors, loss_of: list[tuple[np.ndarray, np.ndarray]]
                  ) -> tuple[list[ShaftSegment], TorqueModel]:
    """Native-rate shaft segments of thruster ``i`` (1..4) and the torque model used."""
    parts: dict[str, list[np.ndarray]] = {c: [] for c in ("t", "n", "T_pd", "I", "V", "Q_m")}
    frame_of: list[np.ndarray] = []
    for k, fr in enumerate(frames):
        rows, shift = native_rows(fr, i)
        parts["t"].append(_col(fr, "t", k)[rows])
        parts["n"].append(_col(fr, f"n_{i}", k)[rows])
        for key, name in (("T_pd", f"T_pd_{i}"), ("I", f"I_{i}"), ("V", f"V_{i}"),
                          ("Q_m", f"Q_m_{i}")):
            if all(name in f.columns for f in frames):
                x = np.asarray(fr[name], dtype=float)
                r = np.minimum(rows + (shift if key == "T_pd" else 0), len(fr) - 1)
                parts[key].append(x[r])
        frame_of.append(np.full(rows.size, k))
    cat = {k: np.concatenate(v) if v else None for k, v in parts.items()}
    owner = np.concatenate(frame_of)
    tm = torque_model(cat["t"], cat["n"], vehicle, i - 1, source=source, T_pd=cat["T_pd"],
                      current=cat["I"], voltage=cat["V"], Q_m=cat["Q_m"], priors=priors)
    t, y = cat["t"], cat["n"]
    delta = np.zeros(t.size)
    for k in range(len(frames)):
        m = owner == k
        tl, loss = loss_of[k]
        if tl.size:
            delta[m] = np.interp(t[m], tl, loss[:, i - 1])
    ok = np.isfinite(t) & np.isfinite(y) & np.isfinite(tm.a) & np.isfinite(tm.g)
    segs: list[ShaftSegment] = []
    for k in range(len(frames)):
        idx = np.flatnonzero((owner == k) & ok)
        if idx.size < 20:
            continue
        dt = np.diff(t[idx])
        cuts = [0, *list(np.flatnonzero(dt > GAP_SAMPLES * float(np.median(dt))) + 1), idx.size]
        for a, b in itertools.pairwise(cuts):
            if b - a >= 20:
                j = idx[a:b]
                segs.append(ShaftSegment(t[j], y[j], tm.a[j], tm.g[j], delta[j]))
    if not segs:
        raise FitError(f"thruster {i}: no stretch of >= 20 samples with speed and torque",
                       field=f"n_{i}")
    return segs, tm


def _loss_trajectories(segs: list[Segment], owner: list[int], n_frames: int, P: np.ndarray,
                       state: PropulsionState) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per frame: (t, loss (N, 4)) of eq. (39) at the state's constants."""
    out: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(n_frames)]
    kf = np.array([[1e-6, 1e-4], [1e-6, 1e-4]])
    for sg, k in zip(segs, owner, strict=True):
        N = sg.t.size
        e, s, loss = np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 4))
        group_filter(0, 4, sg.t, sg.exo, sg.n, state.C, state.tau, float(state.lam[0]),
                     float(state.lam[1]), state.HD, P, kf, H_MAX, e, s, loss)
        out[k].append((sg.t, loss))
    res = []
    for parts in out:
        if parts:
            res.append((np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])))
        else:
            res.append((np.zeros(0), np.zeros((0, 4))))
    return res


FIT_RATE_HZ = 10.0
"""Rate a log is decimated to on reading (:func:`read_log`): the loss (tau >= 2 s) and the
motion are resolved at 10 Hz, and the fit's cost is linear in the rows it sees."""
FIT_CHANNELS = ("t", "u", "v", "w", "q", "r", "theta",
                *(f"{c}_{i}" for c in ("n", "T_pd", "I", "V", "Q_m") for i in range(1, 5)))
"""The channels :func:`fit_thruster` and :func:`validate` read."""


def read_log(path: str | Path, max_rate_hz: float = FIT_RATE_HZ) -> tuple[pd.DataFrame, int]:
    """A canonical Parquet log as :func:`fit_thruster` reads it, in one streamed pass, a
    row group and a column at a time: only :data:`FIT_CHANNELS`, and every m-th row, m the
    largest whole number with rate / m >= ``max_rate_hz`` (rate from the first row group's
    median step; m a multiple of a multi-rate log's thruster decimation, on its own rows:
    :func:`native_rows`). Returns the frame and m. A 10 h 100 Hz log holds 360,000 rows of
    27 columns (78 MB); Arrow holds one column of one row group (2 MB) at a time."""
    from auvlog.table import check_times, read_group_column, read_metadata

    pf, _ = read_metadata(path)
    cols = [c for c in FIT_CHANNELS if c in pf.schema_arrow.names]
    m, phase = 1, 0
    parts: dict[str, list[np.ndarray]] = {c: [] for c in cols}
    row0 = 0

    def column(k: int, c: str) -> np.ndarray:
        return read_group_column(pf, path, k, c)

    for k in range(pf.num_row_groups):
        rows_k = pf.metadata.row_group(k).num_rows
        t_k = column(k, "t") if "t" in cols else None
        if t_k is not None:
            check_times(t_k, path, row0)
        if row0 == 0 and rows_k > 1 and t_k is not None:
            i = next((i for i in range(1, 5) if f"T_pd_{i}" in cols and f"n_{i}" in cols), 0)
            head = pd.DataFrame({"t": t_k, **({c: column(k, c) for c in (f"T_pd_{i}", f"n_{i}")}
                                              if i else {})})
            rows, _ = native_rows(head, i) if i else (np.arange(rows_k), 0)
            step = int(rows[1] - rows[0]) if rows.size > 1 else 1
            phase = int(rows[0]) if rows.size else 0
            rate = 1.0 / (step * float(np.median(np.diff(head["t"].to_numpy(dtype=float)))))
            m = step * max(1, math.floor(rate / max_rate_hz + 1e-9))
            del head
        keep = np.flatnonzero((np.arange(row0, row0 + rows_k) - phase) % m == 0)
        for c in cols:
            parts[c].append((t_k if c == "t" else column(k, c))[keep])
        row0 += rows_k
    return pd.DataFrame({c: np.concatenate(v) if v else np.zeros(0) for c, v in parts.items()}), m


# ----------------------------------------------------------------------------- main
def fit_thruster(
    frames: list[pd.DataFrame] | pd.DataFrame,
    vehicle: Vehicle,
    *,
    fit: tuple[str, ...] = DEFAULT_FIT,
    thrusters: tuple[int, ...] | None = None,
    torque: str = "auto",
    priors: Priors | None = None,
    tank: dict[int, TankShaft] | None = None,
) -> ThrusterFit:
    """Fit thruster constants from lake logs (see the module docstring and docs/fit.md).

    Parameters
    ----------
    frames
        Logs in canonical channels (SI): ``t`` [s]; ``u``, ``w`` [m/s], ``q``, ``r`` [rad/s],
        ``theta`` [rad] (``v`` optional, taken as 0); ``n_1``..``n_4`` [rev/s]; per fitted
        thruster a torque channel (``I_i`` [A], ``V_i`` [V], ``Q_m_i`` [N m]) or ``T_pd_i`` [N].
    vehicle
        The vehicle file the ESC and the controller ran: the priors' centres, the ESC law
        and motor map, hydrodynamics (taken as exact), misalignment prior.
    fit
        Constants to fit, from :data:`FITTABLE` (default :data:`DEFAULT_FIT`): per thruster
        ``C_n`` [N/(rev/s)^2], ``tau`` [s], ``K_1`` [N m/(rev/s)^2], ``K_n`` [N m s],
        ``J_m`` [kg m^2], ``K_2`` [N m/N]; shared ``lam0`` [-], ``lam1`` [s/m]. The others
        are held at the vehicle file's values with the prior's uncertainty propagated.
    thrusters
        Which of 1..4 (default: all whose ``n_i`` every log has); a group (1, 2 or 3, 4) is
        fitted when any of its thrusters is selected.
    torque
        Source of Q_m, :data:`TORQUE_SOURCES` (``auto``: current, else voltage, else the ESC
        law, else a logged Q_m; :mod:`auvlog.fit.torque`).
    priors
        Prior uncertainty of the vehicle file's constants (:class:`Priors`).
    tank
        K_1, K_n and tau per thruster from a tank test
        (:func:`auvlog.fit.tank_shaft.tank_shaft`), joined to the lake's estimates as an
        independent measurement (:func:`_join_tank`, :func:`_join_tank_tau`).

    Raises :class:`FitError` (bad selection, too few rows, non-increasing time) or
    :class:`MissingChannelError`; a fit that cannot determine a constant holds it instead.
    """
    if isinstance(frames, pd.DataFrame):
        frames = [frames]
    if not frames:
        raise FitError("no logs given")
    priors = priors or Priors()
    fit = tuple(dict.fromkeys(fit))
    unknown = [p for p in fit if p not in FITTABLE]
    if unknown or not fit:
        raise FitError(f"cannot fit {unknown or 'nothing'}; choose from {', '.join(FITTABLE)}",
                       field="fit")
    if torque not in TORQUE_SOURCES:
        raise FitError(f"unknown torque source {torque!r}; choose from "
                       f"{', '.join(TORQUE_SOURCES)}", field="torque")
    for p in ("C_n", "K_1", "K_n", "J_m", "K_2", "tau"):
        bad = [i + 1 for i, v in enumerate(getattr(vehicle.thrusters, p)) if not v > 0]
        if bad:
            raise FitError(f"vehicle file {p} of thruster(s) {bad} is not > 0: no prior to "
                           "fit around; set a positive value", field=f"thrusters.{p}")
    if thrusters is None:
        thrusters = tuple(i for i in range(1, 5) if all(f"n_{i}" in fr.columns for fr in frames))
    thrusters = tuple(sorted(set(thrusters)))
    if not thrusters or any(not 1 <= i <= 4 for i in thrusters):
        raise FitError(f"thrusters must be among 1..4, got {thrusters}", field="thrusters")
    notes: list[str] = []
    segs, owner = segments_from_frames(frames, notes)
    warnings = [FitWarning("data", (), math.nan, n) for n in notes]
    groups = [g for g, spec in GROUP_SPECS.items() if any(i + 1 in thrusters for i in spec.members)]
    members = sorted(i + 1 for g in groups for i in GROUP_SPECS[g].members)
    spinning = {i: max(float(np.max(np.abs(s.n[:, i - 1]))) for s in segs) > SPIN_MIN
                for i in members}
    for i, ok in spinning.items():
        if not ok:
            warnings.append(FitWarning("spin", (f"n_{i}",), math.nan,
                                       f"thruster {i} never spins (|n| <= {SPIN_MIN} rev/s): its "
                                       "constants keep the vehicle file's values"))
    stage1 = [p for p in fit if p in ("C_n", "tau", *SHARED)]
    state = initial_state(vehicle, priors)
    results: dict[str, GroupResult] = {}
    failed: dict[str, str] = {}
    nfev = 0
    if stage1:
        messages: list[str] = []
        state, results, failed, nfev = fit_groups(segs, vehicle, priors, tuple(stage1), groups,
                                                  messages)
        warnings += [FitWarning("failed", (), math.nan, m) for m in messages]
    P = pack(vehicle).P
    loss_of = _loss_trajectories(segs, owner, len(frames), P, state)
    summaries: dict[str, GroupSummary] = {}
    consts: dict[int, dict[str, Constant]] = {i: {} for i in members}
    torque_check: dict[int, dict[str, Any]] = {}
    shared: dict[str, Constant] = {}
    wrench: dict[str, Constant] = {}
    ratios: dict[str, float] = {}  # posterior / prior variance by label (not identified too)
    for g, res in results.items():
        est = res.estimate
        summaries[g] = GroupSummary(
            g, tuple(q.name for q in est.params), est.correlation, est.condition, res.rmse,
            {f"{ch}_{k}": float(res.kf[j, c]) for j, ch in enumerate(res.spec.channels)
             for c, k in enumerate(("q", "R"))}, est.tau_int, est.nfev)
        for j, q in enumerate(est.params):
            c = Constant(q.name, float(est.values[j]), est.ci95(j), q.prior,
                         bool(est.identified[j]), float(est.info_ratio[j]),
                         float(est.held_share[j]) if est.held_share.size else 0.0)
            if not c.identified and not q.name.startswith("H_Delta"):
                ratios[q.name] = c.info_ratio
                continue  # reported below at the prior
            if q.name.startswith("H_Delta"):
                wrench[q.name] = c
            elif q.name in SHARED:
                shared[q.name] = c
            else:
                name, i = q.name.split("[")
                consts[int(i[:-1])][name] = c
    for g in groups:
        spec = GROUP_SPECS[g]
        for i in spec.members:
            for p in ("C_n", "tau"):
                if p in fit and p not in consts[i + 1]:
                    consts[i + 1][p] = _prior_constant(
                        p, float(getattr(vehicle.thrusters, p)[i]), priors.rel(p), True,
                        f"{g} group failed" if g in failed else "not identified",
                        ratios.get(f"{p}[{i + 1}]", 1.0))
    if tank and "tau" in fit:
        for i in members:
            if i in tank and math.isfinite(tank[i].tau_sd_z):
                consts[i]["tau"], check = _join_tank_tau(tank[i], consts[i]["tau"], priors)
                torque_check.setdefault(i, {}).update(check)
                if check["tank_tau_chi2"] > TANK_TAU_CHI2_WARN:
                    warnings.append(FitWarning(
                        "tank", (f"tau[{i}]",), check["tank_tau_chi2"],
                        f"thruster {i}: the tank's loss time constant ({tank[i].tau:.3g} s) and "
                        f"the lake's ({check['lake_tau']:.3g} s) disagree (chi^2 = "
                        f"{check['tank_tau_chi2']:.1f} on 1 dof): a loss model that differs "
                        "between tank and lake"))
    for p in SHARED:
        if p in fit and p not in shared:
            shared[p] = _prior_constant(p, float(getattr(vehicle.loss_truth, p)),
                                        getattr(priors, p), False, "not identified",
                                        ratios.get(p, 1.0))
    # stage 2: shafts
    shaft_fit = tuple(p for p in SHAFT_PARAMS if p in fit)
    torque_text: dict[int, str] = {}
    for i in members:
        prior_vals = {p: float(getattr(vehicle.thrusters, p)[i - 1]) for p in SHAFT_PARAMS}
        if not shaft_fit:
            continue
        reason = "" if spinning[i] else "never spins"
        res_s = None
        if not reason:
            try:
                ssegs, tm = _shaft_inputs(frames, i, vehicle, torque, priors, loss_of)
                torque_text[i] = tm.text
                torque_check.setdefault(i, {}).update(tm.check)
                for n_ in tm.notes:
                    warnings.append(FitWarning("torque", (f"Q_m_{i}",), math.nan, n_))
                res_s = fit_shaft(ssegs, tm.lim, prior_vals, priors, shaft_fit,
                                  cal_cov=tm.cal_cov)
                nfev += res_s.estimate.nfev
                if res_s.step_ratio > PREDICT_WARN:
                    warnings.append(FitWarning(
                        "prediction", (f"n_{i}",), res_s.step_ratio,
                        f"shaft {i}: the torque between log samples, which the log does not "
                        f"have, moves n_{i} by {100 * res_s.step_ratio:.0f}% of its RMS per "
                        "sample (a thruster chattering about zero): its shaft constants are "
                        "not identified"))
            except (FitError, np.linalg.LinAlgError, FloatingPointError, ValueError) as err:
                reason = f"fit failed ({err})"
                warnings.append(FitWarning("failed", (f"shaft {i}",), math.nan,
                                           f"shaft {i}: {reason}; its shaft constants keep the "
                                           "vehicle file's values"))
                res_s = None
        if res_s is not None:
            est = res_s.estimate
            summaries[f"shaft {i}"] = GroupSummary(
                f"shaft {i}", tuple(q.name for q in est.params), est.correlation,
                est.condition, {f"n_{i}": res_s.rmse}, {"q": res_s.q, "R": res_s.R},
                est.tau_int, est.nfev)
            for j, q in enumerate(est.params):
                ident = bool(est.identified[j]) and res_s.step_ratio <= PREDICT_WARN
                ratios[f"{q.name}[{i}]"] = float(est.info_ratio[j])
                if ident:
                    consts[i][q.name] = Constant(q.name, float(est.values[j]), est.ci95(j),
                                                 q.prior, True, float(est.info_ratio[j]),
                                                 float(est.held_share[j]))
        if tank and i in tank and {"K_1", "K_n"} <= set(shaft_fit):
            lake = res_s.estimate if res_s is not None and res_s.step_ratio <= PREDICT_WARN \
                else None
            joined, check = _join_tank(tank[i], lake, prior_vals, priors)
            consts[i].update(joined)
            torque_check.setdefault(i, {}).update(check)
            if check.get("tank_lake_chi2", 0.0) > TANK_CHI2_WARN:
                warnings.append(FitWarning(
                    "tank", (f"K_1[{i}]", f"K_n[{i}]"), check["tank_lake_chi2"],
                    f"shaft {i}: the tank's K_1, K_n and the lake's disagree (chi^2 = "
                    f"{check['tank_lake_chi2']:.1f} on 2 dof; lake K_1 {check['lake_K_1']:.4g}, "
                    f"tank {tank[i].K_1:.4g}): a torque model that differs between tank and "
                    "lake (motor map, ESC law, loss torque)"))
        for p in shaft_fit:
            if p not in consts[i]:
                consts[i][p] = _prior_constant(p, prior_vals[p], priors.rel(p), True,
                                               reason or "not identified",
                                               ratios.get(f"{p}[{i}]", 1.0))
    for w in _correlation_warnings(summaries):
        warnings.append(w)
    estimates = {i: ThrusterEstimate(i, next(g for g in groups if i - 1 in GROUP_SPECS[g].members),
                                     consts[i], torque_text.get(i, ""), torque_check.get(i, {}))
                 for i in members}
    return ThrusterFit(thrusters=estimates, shared=shared, wrench=wrench, groups=summaries,
                       warnings=tuple(warnings), evaluations=nfev, vehicle=vehicle, fitted=fit,
                       priors=priors, torque=torque)


def _join_tank(tk: TankShaft, lake: Estimate | None, prior: dict[str, float], priors: Priors
               ) -> tuple[dict[str, Constant], dict[str, float]]:
    """K_1, K_n of a tank test joined to the lake's (Gaussian in z = ln: precisions add,
    C = (C_L^-1 + C_T^-1)^-1, z = C (C_L^-1 z_L + C_T^-1 z_T)); the lake's posterior already
    holds the vehicle file's prior, or is that prior when the lake's shaft fit is missing or
    not trusted. Identified against the vehicle file's prior (:data:`INFO_RATIO`, :data:`REL_CI`).
    Also returns the two estimates and their consistency, chi^2 = d^T (C_L + C_T)^-1 d with
    d = z_L - z_T (2 dof; a lake posterior without data is the prior, also a fair test)."""
    names = ("K_1", "K_n")
    sd0 = np.array([priors.rel(p) for p in names])
    if lake is None:
        z_l, c_l = np.log([prior[p] for p in names]), np.diag(sd0 ** 2)
    else:
        jj = [[q.name for q in lake.params].index(p) for p in names]
        z_l, c_l = lake.z[jj], lake.cov_z[np.ix_(jj, jj)]
    p_l, p_t = np.linalg.inv(c_l), np.linalg.inv(tk.cov_z)
    cov = np.linalg.inv(p_l + p_t)
    z = cov @ (p_l @ z_l + p_t @ np.log([tk.K_1, tk.K_n]))
    out = {}
    for j, p in enumerate(names):
        sd, ratio = math.sqrt(float(cov[j, j])), float(cov[j, j]) / sd0[j] ** 2
        half = math.exp(Z95 * sd) - 1.0
        out[p] = Constant(p, math.exp(z[j]), (math.exp(z[j] - Z95 * sd), math.exp(z[j] + Z95 * sd)),
                          prior[p], bool(ratio < INFO_RATIO and half < REL_CI), ratio, 0.0,
                          "tank + lake" if lake is not None else "tank (lake shaft not used)")
    d = z_l - np.log([tk.K_1, tk.K_n])
    check = {"tank_K_1": tk.K_1, "tank_K_n": tk.K_n, "lake_K_1": math.exp(z_l[0]),
             "lake_K_n": math.exp(z_l[1]), "lake_K_1_sd_rel": math.sqrt(float(c_l[0, 0])),
             "tank_lake_chi2": float(d @ np.linalg.solve(c_l + tk.cov_z, d))}
    return out, check


def _join_tank_tau(tk: TankShaft, lake: Constant, priors: Priors
                   ) -> tuple[Constant, dict[str, float]]:
    """tau of a tank test's loss transients joined to the lake's (Gaussian in ln tau,
    precisions add); a lake tau not identified is the vehicle file's prior. Identified
    against that prior (:data:`INFO_RATIO`, :data:`REL_CI`). Also returns both estimates and
    their consistency, chi^2 = d^2 / (s_L^2 + s_T^2), d = ln tau_L - ln tau_T (1 dof)."""
    sd0 = priors.tau_rel
    if lake.identified:
        z_l, s_l = math.log(lake.value), math.log(lake.ci95[1] / lake.ci95[0]) / (2.0 * Z95)
    else:
        z_l, s_l = math.log(lake.prior), sd0
    z_t, s_t = math.log(tk.tau), tk.tau_sd_z
    var = 1.0 / (s_l ** -2 + s_t ** -2)
    z = var * (z_l / s_l ** 2 + z_t / s_t ** 2)
    sd, ratio = math.sqrt(var), var / sd0 ** 2
    ident = ratio < INFO_RATIO and math.exp(Z95 * sd) - 1.0 < REL_CI
    note = "tank + lake" if lake.identified else "tank (lake tau not identified)"
    if ident:
        c = Constant("tau", math.exp(z), (math.exp(z - Z95 * sd), math.exp(z + Z95 * sd)),
                     lake.prior, True, ratio, 0.0, note)
    else:
        c = _prior_constant("tau", lake.prior, sd0, True, "not identified (tank + lake)", ratio)
    check = {"tank_tau": tk.tau, "tank_tau_sd_rel": s_t, "lake_tau": math.exp(z_l),
             "lake_tau_sd_rel": s_l, "tank_tau_chi2": (z_l - z_t) ** 2 / (s_l ** 2 + s_t ** 2)}
    return c, check


def _prior_constant(name: str, value: float, sd: float, log: bool, note: str,
                    info_ratio: float = 1.0) -> Constant:
    """A constant kept at the vehicle file's value with the prior's 95 % interval (a loss
    fraction's clipped at 0). ``info_ratio``: what the fit that did not identify it reached
    (posterior / prior variance; 1 when nothing was estimated): the data's 95 % half-width
    is 1.96 sd sqrt(info_ratio) (relative for a positive constant)."""
    z = 1.959964 * sd
    ci = (value * math.exp(-z), value * math.exp(z)) if log else (max(value - z, 0.0), value + z)
    return Constant(name, value, ci, value, False, info_ratio, 0.0, note)


def _correlation_warnings(summaries: dict[str, GroupSummary]) -> list[FitWarning]:
    out = []
    for g in summaries.values():
        names = [p for p in g.params if not p.startswith("H_Delta")]
        idx = [g.params.index(p) for p in names]
        for a, b in itertools.combinations(range(len(idx)), 2):
            c = float(g.correlation[idx[a], idx[b]])
            if abs(c) > 0.95:
                out.append(FitWarning(
                    "correlation", (names[a], names[b]), c,
                    f"{g.name}: {names[a]} and {names[b]} are correlated {c:+.3f} in these logs: "
                    "their sum or ratio is known better than each (intervals include it)"))
    return out


# ----------------------------------------------------------------------------- validation
def validate(fit: ThrusterFit, frames: list[pd.DataFrame] | pd.DataFrame) -> dict[str, Any]:
    """Score the fitted vehicle and the input vehicle on other logs: RMSE of the one-step
    predictions (innovations) of u, r (w, q) and of each fitted shaft's speed, both with
    the fit's noise models and torque sources.

    Returns ``{"fitted": {channel: rmse}, "nominal": {...}, "ratio": {...},
    "score": geometric-mean ratio, "worse": bool}``; ``worse`` when the fitted vehicle
    predicts the other logs worse than the input one (score > 1).
    """
    if isinstance(frames, pd.DataFrame):
        frames = [frames]
    notes: list[str] = []
    segs, owner = segments_from_frames(frames, notes)
    fitted_vehicle = fit.fitted_vehicle()
    out: dict[str, dict[str, float]] = {"fitted": {}, "nominal": {}}
    P = pack(fit.vehicle).P
    HD, _ = wrench_prior(fit.vehicle, fit.priors)
    for key, veh in (("fitted", fitted_vehicle), ("nominal", fit.vehicle)):
        th = veh.thrusters
        C, tau = np.array(th.C_n, dtype=float), np.array(th.tau, dtype=float)
        lam = (veh.loss_truth.lam0, veh.loss_truth.lam1)
        for g, spec in GROUP_SPECS.items():
            summ = fit.groups.get(g)
            if summ is None:
                continue
            kf = np.array([[summ.noise[f"{ch}_q"], summ.noise[f"{ch}_R"]] for ch in spec.channels])
            es = []
            for sg in segs:
                N = sg.t.size
                e, s, loss = np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 4))
                group_filter(spec.dofs[0], spec.dofs[1], sg.t, sg.exo, sg.n, C, tau, lam[0],
                             lam[1], HD, P, kf, H_MAX, e, s, loss)
                es.append(e)
            e = np.concatenate(es)
            for j, ch in enumerate(spec.channels):
                out[key][ch] = float(np.sqrt(np.nanmean(e[:, j] ** 2)))
    state = initial_state(fitted_vehicle, fit.priors)
    loss_of = _loss_trajectories(segs, owner, len(frames), P, state)
    for i, est in fit.thrusters.items():
        summ = fit.groups.get(f"shaft {i}")
        if summ is None:
            continue
        try:
            ssegs, tm = _shaft_inputs(frames, i, fit.vehicle, fit.torque, fit.priors, loss_of)
        except (FitError, MissingChannelError):
            continue
        for key, veh in (("fitted", fitted_vehicle), ("nominal", fit.vehicle)):
            model = ShaftModel(ssegs, tm.lim)
            model.q, model.R = summ.noise["q"], summ.noise["R"]
            theta = np.array([float(getattr(veh.thrusters, p)[i - 1]) for p in SHAFT_PARAMS])
            e, _ = model.run(theta)
            out[key][f"n_{i}"] = float(np.sqrt(np.nanmean(e ** 2)))
        del est
    ratio = {ch: out["fitted"][ch] / out["nominal"][ch] for ch in out["fitted"]
             if out["nominal"].get(ch, 0) > 0}
    score = float(np.exp(np.mean(np.log(list(ratio.values()))))) if ratio else 1.0
    return {**out, "ratio": ratio, "score": score, "worse": bool(score > 1.0)}
