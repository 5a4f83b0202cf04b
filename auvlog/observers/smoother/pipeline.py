"""The smoother over a log: grid, noise, readings averaged by likelihood, verdict, and the
estimates back on the log's rows (:func:`smooth`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import pandas as pd

from auvlog.errors import LogFormatError, MissingChannelError
from auvlog.model.params import C_N, pack
from auvlog.observers.inputs import InputIssue, LogSource, check_inputs, check_time, missing
from auvlog.observers.smoother.grid import _esc_inputs, _Grid, _make_grid, _runs, _windows
from auvlog.observers.smoother.kalman import _loglik_windows, _map, _smooth_windows
from auvlog.observers.smoother.model import (
    GROUP_CHANNELS,
    GROUP_OF,
    H_ROWS,
    I_B,
    I_C,
    I_D,
    I_H,
    I_K,
    I_L,
    I_N,
    I_Q,
    MEAS,
    T4,
    SmootherNoise,
    SmootherPrior,
    _Model,
    allocation_prior,
)
from auvlog.observers.smoother.noise import (
    FORCE_SCALE_GRID,
    LOSS_Q_GRID,
    SCALE_Q_GRID,
    TORQUE_BIAS_Q_GRID,
    TORQUE_Q_GRID,
    estimate_noise,
)
from auvlog.observers.smoother.verdict import (
    PRIOR_CONFLICT,
    Observability,
    _apply_verdict,
    _conflict,
    _verdict,
)
from auvlog.vehicle import Vehicle

UNITS = {
    **{f"loss_smooth_{i}": "N" for i in T4},
    **{f"loss_smooth_std_{i}": "N" for i in T4},
    **{f"F_smooth_{i}": "N" for i in T4},
    **{f"F_smooth_std_{i}": "N" for i in T4},
    **{f"n_smooth_{i}": "rev/s" for i in T4},
    "b_X_smooth": "N", "b_Z_smooth": "N", "b_M_smooth": "N*m", "b_N_smooth": "N*m",
}
MIN_SPAN_S = 2.0
"""s; shorter logs have too few grid steps for the noise estimates."""
MIN_WEIGHT = 1e-9
"""Readings whose likelihood weight is below this are left out of the average."""
HELD_ZM = [6, 7, 10, 11]
"""Entries of dH (rows Z, M x the verticals 3, 4) held at the file's values in every pass
(:func:`_main`). The mains' columns of those rows (dH_Z1, dH_Z2, dH_M1, dH_M2) are
estimated: the mains' thrust (5-8 N at 1 m/s, nearly constant) through a misalignment
+-4 deg / 5 cm off the file's puts a near-constant heave force and pitch moment on the
vehicle; held, the verticals' loss took it (dev draw 2119: 0.45 N on vertical 4 against
a 0.17 N deficit) and the pitch channel pulled the mains' split (docs/replay.md)."""
OWN_AXIS = [0, 1]
"""Entries of dH (row X, thrusters 1, 2) along the mains' own axis, held in the second pass
(:func:`smooth`): misalignment moves them by 1 - cos(gamma) (< 0.3 % at 4 deg; their prior
std is 0.007) while c_i carries the thrust's scale. The verticals' own axis (row Z) is
always held (:func:`_main`)."""


@dataclass
class SmootherResult:
    """Smoothed estimates on the grid (``on_grid``: bin centres t (s), segment and the
    :data:`UNITS` columns) and, interpolated linearly within each segment, on the log's rows
    (``frame``, or :meth:`rows` a span at a time); ``t`` (s) the log's times, ``row_segment``
    their segments (gaps longer than the smoother's ``max_gap_s``)."""

    on_grid: pd.DataFrame
    t: np.ndarray
    row_segment: np.ndarray
    units: dict[str, str]
    noise: SmootherNoise
    observability: Observability
    log_likelihood: dict[str, dict[float, float]]
    input_issues: list[InputIssue] = field(default_factory=list)
    parameters: dict[str, tuple[float, float]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)

    def rows(self, a: int, b: int) -> pd.DataFrame:
        """The estimates on log rows [a, b), with their t (s): within each segment the
        grid's linear interpolation, as on the whole log."""
        t, seg = self.t[a:b], self.row_segment[a:b]
        gs = self.on_grid["segment"].to_numpy()
        cols: dict[str, np.ndarray] = {"t": t}
        names = [c for c in self.on_grid.columns if c not in ("t", "segment")]
        for c in names:
            cols[c] = np.empty(t.size)
        tg = self.on_grid["t"].to_numpy()
        for ra, rb in _runs(seg):
            ga, gb = np.searchsorted(gs, [seg[ra], seg[ra] + 1])
            for c in names:
                cols[c][ra:rb] = np.interp(t[ra:rb], tg[ga:gb],
                                           self.on_grid[c].to_numpy()[ga:gb])
        return pd.DataFrame(cols, copy=False)

    @cached_property
    def frame(self) -> pd.DataFrame:
        """The estimates on every row of the log."""
        return self.rows(0, self.t.size)


def required_channels(frame: pd.DataFrame) -> None:
    """Raise :class:`MissingChannelError` when the smoother cannot run on ``frame``.

    It needs t, the shaft speeds n_1..n_4 and a Q_m source (T_pd_i, or I_i / V_i: checked
    by :func:`auvlog.observers.inputs.gain_inputs`); u, w, q, r are used when present.
    """
    miss = missing(frame, ["t", *(f"n_{i}" for i in T4)])
    if miss:
        raise MissingChannelError(
            f"missing channels {', '.join(miss)}: the smoother (loss_smooth_i) needs the "
            "time and the shaft speeds n_1..n_4 (eq. 41)", field=miss[0])


def smooth(
    frame: pd.DataFrame | LogSource,
    vehicle: Vehicle,
    *,
    h: float = 0.1,
    allocation: str = "vehicle",
    max_gap_s: float = 1.0,
    noise: SmootherNoise | None = None,
    prior: SmootherPrior | None = None,
    q_loss_grid: tuple[float, ...] | None = LOSS_Q_GRID,
    scale_grid: tuple[float, ...] | None = SCALE_Q_GRID,
    force_grid: tuple[float, ...] | None = FORCE_SCALE_GRID,
    torque_grid: tuple[tuple[float, ...], tuple[float, ...]] | None = (TORQUE_Q_GRID,
                                                                      TORQUE_BIAS_Q_GRID),
    window_s: float = 600.0,
    overlap_s: float = 60.0,
    use: tuple[str, ...] = MEAS,
    wrench_bias: bool = False,
    esc: str = "auto",
    q_m: str = "auto",
    skip_s: float = 10.0,
) -> SmootherResult:
    """Smooth the thrust loss over a whole log (forward EKF + RTS), with a verdict.

    Parameters
    ----------
    frame : canonical log with t, n_i, T_pd_i (or I_i / V_i) and some of u, w, q, r (SI),
        or a :class:`~auvlog.observers.inputs.LogSource` (a long Parquet log, read a row
        group at a time: the same numbers, in memory bounded by the grid).
    vehicle : nominal model (4), thruster constants (38)-(41), tau_i of (39), the ESC's
        constants (``[esc]``), k_speed and torque limit.
    h : [s] grid step (bins of the log); 0.1 s resolves the ~0.2 s shaft lag.
    allocation : "vehicle" (H_Delta of the file's [misalignment], eqs. 7-8) or "nominal"
        (H, eq. 6); either way dH carries the error of that choice (``prior``).
    max_gap_s : [s] longer gaps split the log into independent segments.
    noise : process/measurement noise; measurement variances come from the data unless
        given (finite ``noise.r``); by likelihood: q_torque / q_torque_bias over
        ``torque_grid``, the model error q_force over ``force_grid`` (factors on
        ``noise.q_force``), q_loss over ``q_loss_grid`` and q_scale over ``scale_grid``
        (a grid of None keeps ``noise``'s value).
    prior : prior std of c_i, k_i, b_Q, and of the misalignment behind dH (0 and 0: the file's
        allocation is exact and only one allocation reading is smoothed).
    window_s, overlap_s : [s] long segments are smoothed in overlapping windows (memory).
    use : measured channels the filter may use (for observability studies).
    esc : "auto" (continuous when T_pd is logged), "continuous" (the ESC's saturated speed
        loop on the state speed) or "digital" (Q_m per row at the logged speed, held: from
        the motor law or, with ``q_m``, the motor constants and I / V).
    q_m : Q_m source for the digital ESC: "auto", "motor-law", "motor-constants".
    wrench_bias : add random-walk wrench-bias states b (currents, model error). They absorb
        the constant part of the loss as well; off by default, as in the paper's model (4).
    skip_s : [s] start of each segment left out of the verdict's statistics.
    """
    log = frame if isinstance(frame, LogSource) else LogSource(frame)
    required_channels(log.head)
    if allocation not in ("vehicle", "nominal"):
        raise ValueError(f"allocation must be 'vehicle' or 'nominal', got {allocation!r}")
    t = log.t
    check_time(t)
    if t[-1] - t[0] < MIN_SPAN_S:
        raise LogFormatError(f"the log spans {t[-1] - t[0]:.3g} s; the smoother needs at least "
                             f"{MIN_SPAN_S:g} s", field="t")
    prior = prior or SmootherPrior()
    arrays = pack(vehicle, misalignment=(allocation == "vehicle"), loss=False)
    P, TH = arrays.P, arrays.TH
    issues = check_inputs(log, vehicle)
    bad_n = {f"n_{i}" for iss in issues for i in iss.thrusters if iss.channel == f"n_{i}"}
    used = [name in log.columns and name in use and name not in bad_n for name in MEAS]
    noise = SmootherNoise(**(noise.__dict__ if noise else {}))
    _, KS, LIM, q_m_source, esc = _esc_inputs(log.head, vehicle, esc, q_m)
    r_min = np.array([(1e-4 if c.startswith("n_") else 1e-5) ** 2 for c in MEAS])
    grid = _make_grid(log, lambda part: _esc_inputs(part, vehicle, esc, q_m)[0], h, max_gap_s,
                      used, r_min)
    if all(math.isfinite(r) for r, u in zip(noise.r, used, strict=True) if u):
        grid.R[:, :] = np.where(used, noise.r, np.nan)
    noise.r = tuple(float(grid.R[0, c]) if used[c] else math.nan for c in range(8))
    md = _Model(P, TH, np.ascontiguousarray(arrays.HD), KS, LIM, _allocation_cov(vehicle, prior),
                prior, wrench_bias, h, max(1, math.ceil(h / 0.025)))
    if not wrench_bias:
        noise.q_bias = 0.0
    win = max(10, round(window_s / h))
    ovl = min(win // 2, round(overlap_s / h))
    wins = _windows(grid.seg, win, ovl)

    loglik, edges = estimate_noise(grid, wins[0], noise, _main(md), used, torque_grid,
                                   force_grid, q_loss_grid, scale_grid)
    m = grid.t.size
    settled = np.ones(m, dtype=bool)
    for a, b in _runs(grid.seg):
        settled[a:b] = grid.t[a:b] >= grid.t[a] + skip_s
    sel = settled if settled.any() else np.ones(m, dtype=bool)
    D, F, sD, sF, Xs, Vs, NUa, Sa, wts, conflict = _readings(grid, wins, noise, md, sel, md.cov_dH)
    second_pass: dict[str, Any] = {}
    groups = sorted({GROUP_OF[i] for i in range(4) if conflict[i][1] > PRIOR_CONFLICT})
    if groups:
        # a prior-data conflict: a constant of the group's columns far out in the file's
        # prior (on harness draws before the dual reading, the mains' surge-row entries
        # dH_X1, dH_X2 at 3-10 prior std: an instantaneous thrust scale, the vehicle's C_n
        # far from the file's, that the lagged reading could not carry and put into the
        # allocation). Smoothed again with the entries along each thruster's own axis
        # (OWN_AXIS) held at the file's values, where c_i and k_i carry the thrust's scale;
        # the group is then judged on that pass
        own = md.cov_dH.copy()
        own[OWN_AXIS, :] = 0.0
        own[:, OWN_AXIS] = 0.0
        second = _readings(grid, wins, noise, dataclasses.replace(md, cov_dH=own), sel,
                           md.cov_dH)
        for i in (i for i in range(4) if GROUP_OF[i] in groups):
            for arr, new in zip((D, F, sD, sF), second[:4], strict=True):
                arr[:, i] = new[:, i]
            cols = [I_N + i, I_D + i, I_L + i, I_C + i, I_Q + i, I_K + i,
                    *range(I_H + i, I_B, 4)]
            Xs[:, cols], Vs[:, cols] = second[4][:, cols], second[5][:, cols]
            conflict[i] = second[9][i]
        for g in groups:
            ch = [*GROUP_CHANNELS[g], *(4 + i for i in range(4) if GROUP_OF[i] == g)]
            NUa[:, ch], Sa[:, ch] = second[6][:, ch], second[7][:, ch]
        second_pass = {"groups": ["mains" if g == 0 else "verticals" for g in groups],
                       "readings": {k: round(w, 4) for k, w in second[8].items()}}
    lag = Xs[:, I_L:I_L + 4]
    obs = _verdict(grid, D, sD, F, lag, NUa, Sa, settled, noise, prior, TH, used, edges,
                   issues, conflict)
    _apply_verdict(obs, D, sD, F, sF, lag, prior, noise, TH)

    cols: dict[str, np.ndarray] = {"t": grid.t, "segment": grid.seg}
    for i in range(4):
        cols[f"loss_smooth_{i + 1}"] = D[:, i]
        cols[f"loss_smooth_std_{i + 1}"] = sD[:, i]
        cols[f"F_smooth_{i + 1}"] = F[:, i]
        cols[f"F_smooth_std_{i + 1}"] = sF[:, i]
        cols[f"n_smooth_{i + 1}"] = Xs[:, I_N + i]
    for j, name in enumerate(("b_X", "b_Z", "b_M", "b_N")):
        cols[f"{name}_smooth"] = Xs[:, I_B + j]
    # the constant unknowns, smoothed (mean, std) at the end of the last window
    names = {**{f"c_{i}": I_C + i - 1 for i in T4}, **{f"k_{i}": I_K + i - 1 for i in T4},
             **{f"b_Q_{i}": I_Q + i - 1 for i in T4},
             **{f"dH_{r}{i}": I_H + 4 * a + i - 1 for a, r in enumerate("XZMN") for i in T4}}
    parameters = {k: (float(Xs[-1, j]), float(math.sqrt(max(Vs[-1, j], 0.0))))
                  for k, j in names.items()}
    warnings = [str(iss) for iss in issues]
    warnings += [f"smoother: {n}" for n, ok in zip(obs.notes, obs.trusted, strict=True)
                 if not ok]
    settings = {"h_s": h, "allocation": allocation, "q_loss": list(noise.q_loss),
                "q_torque": list(noise.q_torque), "q_torque_bias": list(noise.q_torque_bias),
                "wrench_bias": wrench_bias, "esc": esc, "q_m_source": q_m_source,
                "prior": dict(prior.__dict__), "windows": len(wins),
                "readings": {k: round(w, 4) for k, w in wts.items()},
                "second_pass": second_pass,
                "channels": [c for c, u in zip(MEAS, used, strict=True) if u],
                "estimand": "thrust deficit vs the vehicle file's C_n (eq. 38): "
                            "C_n n|n| - F_i"}
    on_grid = pd.DataFrame(cols)
    return SmootherResult(on_grid=on_grid, t=t,
                          row_segment=np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)]),
                          units={c: UNITS[c] for c in cols if c not in ("t", "segment")},
                          noise=noise,
                          observability=obs, log_likelihood=loglik, input_issues=issues,
                          parameters=parameters, warnings=warnings, settings=settings)



def _allocation_cov(vehicle: Vehicle, prior: SmootherPrior) -> np.ndarray:
    """Prior covariance (16, 16) of dH (:func:`allocation_prior`), with a 1e-12 relative
    jitter; zero when ``prior`` takes the file's allocation as exact."""
    cov = allocation_prior(vehicle, prior)
    cov += np.eye(16) * 1e-12 * max(1.0, float(np.max(np.diag(cov))))
    if prior.gamma_rad == 0.0 and prior.l_m == 0.0:
        cov[:] = 0.0
    return cov


def _main(md: _Model, held: list[int] = HELD_ZM) -> _Model:
    """The main pass's model: dH estimated but for the entries ``held`` (index 4 row + i,
    rows X, Z, M, N), which stay at the file's values (their prior in the band,
    :func:`_held_std`)."""
    cov = md.cov_dH.copy()
    cov[held, :] = 0.0
    cov[:, held] = 0.0
    return dataclasses.replace(md, cov_dH=cov)


def _readings(grid: _Grid, wins: list[tuple[int, int, int, int]], noise: SmootherNoise,
              md: _Model, sel: np.ndarray, cov_prior: np.ndarray) -> tuple[Any, ...]:
    """The readings of the model averaged by their marginal likelihoods, with the band.

    The forward innovations integrate the priors of c, k, dH, b_Q (the Occam factor). The
    deficit's thrust-proportional part is instantaneous only (c g: a C_n or column-scale
    error; k held at 0) or also through (39)'s lag (c g + k l, the dual reading: a loss that
    follows thrust), with dH estimated but for :data:`HELD_ZM`; and the dual one with the
    file's allocation exact; the entries of dH a reading holds that ``cov_prior`` (the
    allocation's prior) does not carry their prior into the band (:func:`_held_std`).
    Returns D, F, sD, sF [N] (m, 4), the best reading's smoothed
    means Xs, variances Vs, innovations NU, S, the weights, and the prior conflict per thruster
    (:func:`~auvlog.observers.smoother.verdict._conflict` over rows ``sel``).
    """
    TH, cov_dH = md.TH, md.cov_dH
    main = _main(md)
    readings = {"instant": main, "dual": dataclasses.replace(main, lagged=True)}
    if np.any(cov_dH):
        readings["file allocation"] = dataclasses.replace(readings["dual"], cov_dH=0 * cov_dH)
    lls = dict(zip(readings, _map(lambda r: _loglik_windows(grid, wins, noise, r),
                                  list(readings.values())), strict=True))
    top = max(lls.values())
    wts = {k: math.exp(v - top) for k, v in lls.items()}
    # a reading of negligible weight changes the mean and band by < MIN_WEIGHT x its move:
    # it is not smoothed
    wts = {k: w for k, w in wts.items() if w >= MIN_WEIGHT}
    wts = {k: w / sum(wts.values()) for k, w in wts.items()}
    best = max(wts, key=wts.get)
    runs = dict(zip(wts, _map(lambda k: _smooth_windows(
        grid, wins, noise, readings[k], lambda X, P: _deficit(X, P, TH), k == best),
        list(wts)), strict=True))
    parts = {k: r[0] for k, r in runs.items()}
    D = sum(w * parts[k][0] for k, w in wts.items())
    F = sum(w * parts[k][1] for k, w in wts.items())
    # the entries of dH held at the file's values (the verticals' columns of the heave and
    # pitch rows; on a second pass the mains' own axis too) carried as uncertainty by the
    # readings that take the allocation as uncertain (under "file allocation" it is exact)
    w_dH = sum(w for k, w in wts.items() if np.any(readings[k].cov_dH))
    held = (np.diag(cov_prior) > 0.0) & (np.diag(main.cov_dH) == 0.0)
    s_zm = math.sqrt(w_dH) * _held_std(F, md.HA, cov_prior, held)
    sD = np.sqrt(sum(w * (parts[k][2] ** 2 + (parts[k][0] - D) ** 2) for k, w in wts.items())
                 + s_zm**2)
    sF = np.sqrt(sum(w * (parts[k][3] ** 2 + (parts[k][1] - F) ** 2) for k, w in wts.items())
                 + s_zm**2)
    _, Xs, Vs, NUa, Sa = runs[best]
    conflict = _conflict(Xs, sel, md.prior, readings[best].cov_dH)
    return D, F, sD, sF, Xs, Vs, NUa, Sa, wts, conflict


def _held_std(F: np.ndarray, HA: np.ndarray, cov_dH: np.ndarray,
              held: np.ndarray) -> np.ndarray:
    """Std [N] (m, 4) of the thrusts from the entries of dH held at the file's values
    (``held`` (16,) bool, index 4 row + i, rows X, Z, M, N). Each group's two channels (mains
    u, r: rows X, N; verticals w, q: rows Z, M) pin its wrench there, so with A those rows of
    the file's H_Delta (eqs. 6-8) over the group's columns, the error of the group's thrusts
    is A^-1 sum_(r, j) held dH_rj e_r F_j: linear in the held entries, of prior ``cov_dH``
    (:func:`allocation_prior`); F [N] (m, 4) the delivered thrusts."""
    out = np.zeros_like(F)
    for g, rows in enumerate(GROUP_CHANNELS):
        idx = [4 * a + j for a in rows for j in range(4) if held[4 * a + j]]
        if idx:
            cols = [2 * g, 2 * g + 1]
            A_inv = np.linalg.inv(HA[[H_ROWS[a] for a in rows]][:, cols])
            # J[t, k, e] = A^-1[k, r(e)] F_j(e)(t): d(thrust error k) / d(held entry e)
            J = np.stack([A_inv[:, rows.index(e // 4)] * F[:, [e % 4]] for e in idx], axis=2)
            C = cov_dH[np.ix_(idx, idx)]
            out[:, cols] = np.sqrt(np.maximum(np.einsum("tkc,cd,tkd->tk", J, C, J), 0.0))
    return out


def _deficit(Xs: np.ndarray, Pk: np.ndarray, TH: np.ndarray) -> tuple[np.ndarray, ...]:
    """Loss (deficit) D and delivered thrust F on the grid with their std, from the block of
    [n_i, Delta_i, c_i, l_i, k_i]: D = c g + k l + Delta, F = g - D (eq. 38), g = C_n n|n|,
    l the thrust through (39)'s lag (k_i = 0 when a reading holds it)."""
    m = Xs.shape[0]
    Cn = TH[C_N]
    D = np.empty((m, 4))
    F = np.empty((m, 4))
    sD = np.empty((m, 4))
    sF = np.empty((m, 4))
    one = np.ones(m)
    for i in range(4):
        n, d, c = Xs[:, I_N + i], Xs[:, I_D + i], Xs[:, I_C + i]
        ell, k = Xs[:, I_L + i], Xs[:, I_K + i]
        g = Cn[i] * n * np.abs(n)
        dg = 2 * Cn[i] * np.abs(n)
        D[:, i] = c * g + k * ell + d
        F[:, i] = g - D[:, i]
        # gradients with respect to [n, Delta, c, l, k]
        gD = np.stack([dg * c, one, g, k, ell], axis=1)
        gF = np.stack([dg - gD[:, 0], -one, -g, -k, -ell], axis=1)
        sD[:, i] = np.sqrt(np.maximum(np.einsum("ka,kab,kb->k", gD, Pk[:, i], gD), 0.0))
        sF[:, i] = np.sqrt(np.maximum(np.einsum("ka,kab,kb->k", gF, Pk[:, i], gF), 0.0))
    return D, F, sD, sF
