"""Offline replay of the paper's observers over a log: TD (29)-(32) and gain observers (43).

The observers run at the log's own sample times, through the very step functions the
simulator calls (:func:`auvlog.observers.td.td_observer_step`,
:func:`auvlog.observers.gain.gain_observer_step`), inside one compiled loop over samples.
Between row ``k-1`` and row ``k`` the observers are advanced over ``dt = t_k - t_{k-1}``
with the command of row ``k-1`` held (X, Z, M, N for the TD observers, T_pd for the gain
observers) and the measurement of row ``k`` (the TD observers) or the shaft speed
interpolated from row ``k-1`` to row ``k`` (the gain observers), exactly as
:func:`auvlog.sim.closed_loop.run_closed_loop` does on board. RK4 sub-steps of at most
``h_max`` keep the stiff observers stable at any sample time (10 Hz logs, irregular dt).

Gaps: when ``dt > max_gap_s`` (or a row lacks a channel an observer needs, the gap then
being measured from the last usable row) the observers stop; at the next usable row they
restart: the TD state starts on the measurement with zero disturbance estimates
(:func:`auvlog.observers.td.td_initial_state`), the gain observer with n_hat = n and
loss_hat = 0. Each run between restarts is a *segment* (column ``segment``, 0, 1, ...;
-1 for rows no observer could use).

Motor command moment Q_m of the gain observers (eq. 43):

- ``"motor law from T_pd"``: the vehicle file's motor law (speed loop or eq. 42,
  :func:`auvlog.model.thruster.motor_torque`) from the logged commanded thrust T_pd_i
  and the measured speed, as on board;
- ``"voltage/current via motor constants"``: Q_m = K_t I (current logged) or
  Q_m = K_t (V - K_e 2 pi n) / R_a (voltage only), K_t = K_e, from the vehicle's
  ``[motor]`` constants. Q_m is then held over each interval (the kernel is driven through
  the eq. 42 branch of ``motor_torque`` with the equivalent thrust Q_m K_T / (D K_Q)).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
from numba import njit

from auvlog.errors import LogFormatError, MissingChannelError, OptionError
from auvlog.model.dynamics import free_accel
from auvlog.model.params import C_N, D_PROP, K_Q, K_T, MOTOR_LAW, ModelArrays, pack
from auvlog.model.thruster import motor_torque
from auvlog.observers.gain import gain_gains, gain_observer_advance
from auvlog.observers.inputs import (
    Q_M_MOTOR_LAW,
    InputIssue,
    LogSource,
    check_inputs,
    check_time,
    gain_inputs,
    loss_truth,
    missing,
    motor_torque_rows,
)
from auvlog.observers.td import TD_STATE, substeps, td_gains, td_observer_advance
from auvlog.table import iter_row_groups, read_metadata, read_times, write_table_chunks
from auvlog.validate import Check
from auvlog.vehicle import Esc, Vehicle

TWO_PI = 2.0 * math.pi
T4 = (1, 2, 3, 4)
TD_NEEDS = ("t", "u", "v", "w", "q", "r", "theta", "psi", "X", "Z", "M", "N")
"""Channels the TD observers (29)-(32) read."""

UNITS: dict[str, str] = {
    "t": "s",
    "segment": "1",
    "d_hat_1": "N", "d_hat_3": "N", "d_hat_4": "N*m", "d_hat_5": "N*m",
    "u_hat": "m/s", "w_hat": "m/s", "theta_hat": "rad", "q_hat": "rad/s",
    "psi_hat": "rad", "r_hat": "rad/s",
    **{f"loss_hat_{i}": "N" for i in T4},
    **{f"F_hat_{i}": "N" for i in T4},
    **{f"n_hat_{i}": "rev/s" for i in T4},
    **{f"Q_m_used_{i}": "N*m" for i in T4},
}

# truth column -> estimate column(s) for RMSE (the loss: :func:`loss_truth`)
_TRUTH = {
    **{f"d_hat_{k}": f"d_true_{k}" for k in (1, 3, 4, 5)},
    **{f"F_hat_{i}": f"F_{i}" for i in T4},
    **{f"F_smooth_{i}": f"F_{i}" for i in T4},
}


@dataclass
class ReplayResult:
    """Replayed estimates; ``frame`` columns are in ``units`` (SI).

    ``rmse`` maps estimate column -> RMSE against the log's truth column (simulator logs:
    ``d_true_*``, ``F_i`` and the loss truth of :func:`auvlog.observers.inputs.loss_truth`,
    named in ``settings["loss_truth"]``), computed over samples at least ``rmse_skip_s``
    after each segment start. ``q_m_source`` says where the gain observers' Q_m came from;
    ``input_issues`` lists channels that cannot be right (the estimates of the thrusters
    they name are untrusted); ``warnings`` are one-line notes (library code never prints);
    ``stats`` maps each column to the (mean, std) of its non-NaN values (filled by
    :func:`replay_file`; :meth:`column_stats` computes it from ``frame`` otherwise).
    """

    frame: pd.DataFrame
    units: dict[str, str]
    rmse: dict[str, float]
    q_m_source: str | None
    warnings: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    smoother: Any = None
    input_issues: list[InputIssue] = field(default_factory=list)
    stats: dict[str, tuple[float, float]] = field(default_factory=dict)

    def to_frame(self) -> pd.DataFrame:
        return self.frame

    def column_stats(self) -> dict[str, tuple[float, float]]:
        """(mean, std) of each column's non-NaN values: ``stats`` (a streamed replay's), else
        computed from ``frame``."""
        if not self.stats:
            moments = _Moments()
            moments.add(self.frame)
            self.stats = moments.summary()
        return self.stats


# ----------------------------------------------------------------------------- kernel
# carry between calls of replay_loop (one per observer family and chunk of rows):
# segments so far, whether a usable row was seen, its time, its held inputs, the states
_SEGS, _SEEN, _T_LAST, _HELD, _XO, _XG = 0, 1, 2, 3, 15, 25
CARRY = 33


def new_carry() -> np.ndarray:
    """The carry of :func:`replay_loop` before the first row of a log."""
    return np.zeros(CARRY)


@njit(cache=True, nogil=True, error_model="numpy")
def replay_loop(t, Y, Tc, Tpd, Nm, ok, run_td, run_g, max_gap, h_max, P, Pg, TH, G, K,
                out, rows_td, rows_g, seg, esc_on_state, carry):
    """Compiled loop over samples; the observers are those of the simulator.

    t (n,) s; ``Y`` the 7 measured columns (u, v, w, q, r, theta, psi), ``Tc`` the 4
    commanded (X, Z, M, N), ``Tpd`` the 4 gain-kernel thrust inputs (N), ``Nm`` the 4 shaft
    speeds (rev/s): tuples of (n,) columns, read in place; ``ok`` (n,) usable rows; ``Pg``
    the parameter array the gain kernel reads (its motor-law flag may differ from ``P``).
    Writes entry j of the TD state (29)-(32) into row ``rows_td[j]`` of ``out`` (m, n) and
    entry j of the gain state (43) into row ``rows_g[j]`` (-1: not written; NaN in unusable
    rows), the segment id into seg (n,) (-1 unused). Each interval is
    :func:`~auvlog.observers.td.td_observer_step` /
    :func:`~auvlog.observers.gain.gain_observer_step` with the held inputs copied into
    fixed buffers (no array view per sample), the nominal terms (12) once per interval.
    ``carry`` (:data:`CARRY`,) holds the states, the last usable row's time and held
    inputs and the segment count from the previous chunk of the same log (zeros:
    :func:`new_carry`, at the start) and is updated in place, so that a log replayed chunk
    by chunk gives the same numbers as in one call. Returns the number of segments so far.
    """
    n = t.shape[0]
    xo = carry[_XO:_XO + 10].copy()
    xg = carry[_XG:_XG + 8].copy()
    held = carry[_HELD:_HELD + 12].copy()  # [X, Z, M, N, Tpd_1..4, n_1..4] of the last row
    y = np.zeros(10)  # [u, v, w, q, r, x, y, z, theta, psi]; x, y, z unused
    T = np.zeros(5)  # [X, 0, Z, M, N]
    f = np.zeros(5)
    k1, k2, k3, k4, tmp = np.empty(10), np.empty(10), np.empty(10), np.empty(10), np.empty(10)
    g1, g2, g3, g4, gt = np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8)
    tpd, n0, n1, Q = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    u, v, w, q, r, th, ps = Y
    X, Z, M, N = Tc
    T1, T2, T3, T4 = Tpd
    N1, N2, N3, N4 = Nm
    seen = carry[_SEEN] != 0.0
    t_last = carry[_T_LAST]
    s = int(carry[_SEGS]) - 1
    for k in range(n):
        if not ok[k]:
            seg[k] = -1
            for j in range(10):
                if rows_td[j] >= 0:
                    out[rows_td[j], k] = math.nan
            for j in range(8):
                if rows_g[j] >= 0:
                    out[rows_g[j], k] = math.nan
            continue
        if run_td:
            y[0], y[1], y[2], y[3], y[4], y[8], y[9] = u[k], v[k], w[k], q[k], r[k], th[k], ps[k]
        if run_g:
            n1[0], n1[1], n1[2], n1[3] = N1[k], N2[k], N3[k], N4[k]
        if not seen or t[k] - t_last > max_gap:
            s += 1
            if run_td:
                for j in range(10):
                    xo[j] = 0.0
                # td_initial_state: started on the measurement, zero disturbances
                xo[0], xo[2], xo[4], xo[5], xo[7], xo[8] = y[0], y[2], y[8], y[3], y[9], y[4]
            if run_g:
                for i in range(4):
                    xg[i] = n1[i]
                    xg[4 + i] = 0.0
        else:
            n_sub, h = substeps(t[k] - t_last, h_max)
            if run_td:
                T[0], T[2], T[3], T[4] = held[0], held[1], held[2], held[3]
                free_accel(y[0], y[1], y[2], y[3], y[4], y[8], P, f)
                td_observer_advance(xo, y, T, f, n_sub, h, P, G, k1, k2, k3, k4, tmp)
            if run_g:
                for i in range(4):
                    tpd[i] = held[4 + i]
                    n0[i] = held[8 + i]
                    Q[i] = motor_torque(tpd[i], n0[i], Pg, TH, i)
                gain_observer_advance(xg, Q, tpd, n0, n1, n_sub, h, Pg, TH, K, g1, g2, g3, g4,
                                      gt, esc_on_state)
        seg[k] = s
        for j in range(10):
            if rows_td[j] >= 0:
                out[rows_td[j], k] = xo[j]
        for j in range(8):
            if rows_g[j] >= 0:
                out[rows_g[j], k] = xg[j]
        if run_td:
            held[0], held[1], held[2], held[3] = X[k], Z[k], M[k], N[k]
        if run_g:
            held[4], held[5], held[6], held[7] = T1[k], T2[k], T3[k], T4[k]
            held[8], held[9], held[10], held[11] = n1[0], n1[1], n1[2], n1[3]
        seen = True
        t_last = t[k]
    carry[_SEGS] = s + 1
    carry[_SEEN] = 1.0 if seen else 0.0
    carry[_T_LAST] = t_last
    carry[_HELD:_HELD + 12] = held
    carry[_XO:_XO + 10] = xo
    carry[_XG:_XG + 8] = xg
    return s + 1


# ----------------------------------------------------------------------------- helpers
def _readonly(a: np.ndarray) -> np.ndarray:
    """A read-only, C-contiguous float view of ``a`` (a copy only if it is not one): the
    kernel only reads its inputs, and one array type compiles one :func:`replay_loop`
    (pandas hands out writable or read-only columns depending on where they came from)."""
    v = np.ascontiguousarray(a, dtype=float).view()
    v.flags.writeable = False
    return v


def _column(frame: pd.DataFrame, name: str) -> np.ndarray:
    return _readonly(frame[name].to_numpy(dtype=float))


def _finite_rows(frame: pd.DataFrame, names: tuple[str, ...] | list[str]) -> np.ndarray:
    ok = np.ones(len(frame), dtype=np.bool_)
    for c in names:
        ok &= np.isfinite(frame[c].to_numpy(dtype=float))
    return ok


def settled_rows(t: np.ndarray, seg: np.ndarray, skip_s: float,
                 start: tuple[int, float] | None = None) -> np.ndarray:
    """Rows of a segment (ids increasing, -1 unused) at least ``skip_s`` (s) after its first
    row: one pass, whatever the number of segments. ``start`` = (id, time of its first row,
    s) of a segment that began in an earlier chunk of the same log."""
    used = np.flatnonzero(seg >= 0)
    out = np.zeros(seg.shape, dtype=np.bool_)
    if not used.size:
        return out
    ids = seg[used]
    new = np.r_[True, ids[1:] != ids[:-1]]
    t0 = t[used[new]]
    if start is not None and ids[0] == start[0]:
        t0[0] = start[1]
    out[used] = t[used] >= t0[np.cumsum(new) - 1] + skip_s
    return out


class _Score:
    """RMSE of each estimate (the observers', the smoother's loss_smooth_i and F_smooth_i)
    against its truth over the settled rows (:func:`settled_rows`),
    accumulated chunk by chunk; ``label`` says which loss truth
    (:func:`~auvlog.observers.inputs.loss_truth`) scored the loss (None: no loss truth)."""

    def __init__(self, vehicle: Vehicle, skip_s: float) -> None:
        self.vehicle, self.skip_s = vehicle, skip_s
        self.label: str | None = None
        self.start: tuple[int, float] | None = None
        self.sums: dict[str, list[float]] = {}

    def add(self, frame: pd.DataFrame, est: pd.DataFrame) -> None:
        t, seg = est["t"].to_numpy(), est["segment"].to_numpy()
        settled = settled_rows(t, seg, self.skip_s, self.start)
        used = seg[seg >= 0]
        if used.size and (self.start is None or self.start[0] != used[-1]):
            self.start = (int(used[-1]), float(t[np.argmax(seg == used[-1])]))
        truths: dict[str, str | np.ndarray] = {e: c for e, c in _TRUTH.items() if c in frame}
        for i in T4:
            x, what = loss_truth(frame, self.vehicle, i)
            if x is not None:
                truths[f"loss_hat_{i}"] = truths[f"loss_smooth_{i}"] = x
                self.label = self.label or what
        for e, truth in truths.items():
            if e in est.columns:
                x = frame[truth].to_numpy(dtype=float) if isinstance(truth, str) else truth
                err = est[e].to_numpy() - x
                ok = settled & np.isfinite(err)
                acc = self.sums.setdefault(e, [0.0, 0.0])
                acc[0] += float(np.sum(err[ok] ** 2))
                acc[1] += float(ok.sum())

    def rmse(self) -> dict[str, float]:
        return {e: math.sqrt(s / k) for e, (s, k) in self.sums.items() if k > 0}


class _Moments:
    """Count, mean and squared deviations of each column's non-NaN values, merged chunk by
    chunk (Chan et al.'s pairwise update); :meth:`summary` gives (mean, std) per column."""

    def __init__(self) -> None:
        self.m: dict[str, tuple[float, float, float]] = {}

    def add(self, est: pd.DataFrame) -> None:
        for c in est.columns:
            x = est[c].to_numpy(dtype=float)
            x = x[~np.isnan(x)]
            if not x.size:
                continue
            nb, mb = float(x.size), float(x.mean())
            sb = float(np.sum((x - mb) ** 2))
            na, ma, sa = self.m.get(c, (0.0, 0.0, 0.0))
            n = na + nb
            d = mb - ma
            self.m[c] = (n, ma + d * nb / n, sa + sb + d * d * na * nb / n)

    def summary(self) -> dict[str, tuple[float, float]]:
        return {c: (m, math.sqrt(s / n)) for c, (n, m, s) in self.m.items()}


ESC_HELD_MAX_DT = 0.02
"""s; logs sampled faster than this replay the motor torque held per sample (as on board)."""

TRUTH_COLUMNS = (*dict.fromkeys(_TRUTH.values()), *(f"loss_true_{i}" for i in T4),
                 *(f"n_true_{i}" for i in T4))
"""Columns a truth table may carry: force/moment errors, delivered thrust, true loss, true
shaft speed (with F_i it gives the truth of the loss estimand, the deficit vs the file)."""


def truth_columns(truth: pd.DataFrame, columns: list[str]) -> list[str]:
    """The columns :func:`attach_truth` joins from ``truth`` to a log with ``columns``;
    :class:`MissingChannelError` if it has no ``t`` or none to join."""
    cols = [c for c in TRUTH_COLUMNS if c in truth.columns and c not in columns]
    if "t" not in truth.columns or not cols:
        raise MissingChannelError(f"the truth table has no t or none of {', '.join(TRUTH_COLUMNS)}",
                                  field="t")
    return cols


def attach_truth(frame: pd.DataFrame, truth: pd.DataFrame, dt: float | None = None
                 ) -> pd.DataFrame:
    """The log with truth columns joined on the nearest time (within half a sample).

    ``truth`` has ``t`` (s, same clock as the log) and any of :data:`TRUTH_COLUMNS`, as the
    ``*.truth.parquet`` files beside the sample logs. Columns the log already has are kept.
    Log rows without a truth sample that close get NaN (and so count in no RMSE). ``dt``
    (s): the sample interval (default: the median of ``frame``'s; give the whole log's when
    ``frame`` is a chunk of it).
    """
    cols = truth_columns(truth, list(frame.columns))
    if dt is None:
        dt = float(np.median(np.diff(frame["t"].to_numpy(dtype=float)))) if len(frame) > 1 else 1.0
    left = frame.assign(t=frame["t"].astype(float))
    right = truth[["t", *cols]].astype(float).sort_values("t")
    return pd.merge_asof(left, right, on="t", direction="nearest", tolerance=0.5 * dt)


def truth_span_warning(t: np.ndarray, dt: float, truth: pd.DataFrame) -> str | None:
    """A warning when the truth table's time span does not match the log's ``t`` (s, sampled
    every ``dt``) within 1 % of the log's span (or two samples): probably another mission's
    truth."""
    tt = truth["t"].to_numpy(dtype=float)
    if not (t.size > 1 and tt.size):
        return None
    tol = max(0.01 * float(t[-1] - t[0]), 2.0 * dt)
    if abs(float(tt.min()) - t[0]) <= tol and abs(float(tt.max()) - t[-1]) <= tol:
        return None
    return (f"the truth table spans {tt.min():g} .. {tt.max():g} s and the log "
            f"{t[0]:g} .. {t[-1]:g} s: is it this mission's truth? (RMSE against it is "
            "computed where the two overlap)")


MAX_SUBSTEPS = 50_000_000
"""Most observer RK4 sub-steps of one replay (a few minutes; 140 h of a 10 Hz log)."""
MAX_SMOOTHER_BINS = 2_000_000
"""Most smoother grid bins of one replay (55 h at the default 0.1 s grid)."""


def check_replay_size(t: np.ndarray, max_gap_s: float, h_max: float, smoother: bool,
                      h_smoother: float) -> None:
    """Refuse, before any work, a replay whose observers would take more than
    :data:`MAX_SUBSTEPS` sub-steps (intervals up to ``max_gap_s`` are integrated in steps
    of ``h_max``) or whose smoother grid would exceed :data:`MAX_SMOOTHER_BINS`."""
    dt = np.diff(t)
    joined = dt <= max_gap_s
    substeps = float(np.ceil(dt[joined] / h_max).sum()) + float((~joined).sum())
    if substeps > MAX_SUBSTEPS:
        raise OptionError(
            f"{substeps:.3g} observer sub-steps of {h_max:g} s (sample intervals up to "
            f"{max_gap_s:g} s are integrated), more than {MAX_SUBSTEPS:.0e}: lower it so that "
            "long gaps restart the observers", field="max_gap_s")
    if smoother:
        starts = np.concatenate([[0], np.flatnonzero(~joined) + 1])
        ends = np.concatenate([np.flatnonzero(~joined), [t.size - 1]])
        bins = float(np.floor((t[ends] - t[starts]) / h_smoother).sum()) + starts.size
        if bins > MAX_SMOOTHER_BINS:
            raise OptionError(
                f"the smoother's {h_smoother:g} s grid over segments joined across gaps up to "
                f"{max_gap_s:g} s has {bins:.3g} bins, more than {MAX_SMOOTHER_BINS:.0e}: "
                "lower it, or run without the smoother", field="max_gap_s")


# ----------------------------------------------------------------------------- replay
@dataclass
class _Plan:
    """What a replay reads and how, fixed from the log's columns and times before any row."""

    run_td: bool
    run_g: bool
    arrays: ModelArrays
    q_m: str
    q_m_source: str | None
    esc_own: bool  # the ESC runs [esc] constants: its torque per row, via eq. (42)
    esc_state: bool
    used: list[str]
    names: list[str]
    args: tuple[Any, ...]
    rows_td: np.ndarray
    rows_g: np.ndarray


def _plan(columns: list[str], t: np.ndarray, vehicle: Vehicle, only: str | None,
          gain_set: str, max_gap_s: float, h_max: float, q_m: str, esc: str,
          smoother: bool, h_smoother: float) -> _Plan:
    """Check the options, channels and times (``t``, the whole log's, s) of a replay."""
    if only not in (None, "td", "gain"):
        raise ValueError(f"only must be None, 'td' or 'gain', got {only!r}")
    opts = Check(OptionError)
    max_gap_s = opts.number(max_gap_s, "max_gap_s", positive=True, allow_inf=True)
    h_max = opts.number(h_max, "h_max", positive=True)
    run_td = only in (None, "td")
    run_g = only in (None, "gain")
    head = pd.DataFrame(columns=columns, dtype=float)
    if "t" not in columns:
        raise MissingChannelError("missing channel t: every estimate needs the time", field="t")
    if run_td:
        miss = missing(head, TD_NEEDS)
        if miss:
            hint = "" if only == "td" else "; use --only gain to run the gain observers alone"
            raise MissingChannelError(
                f"missing channels {', '.join(miss)}: the TD disturbance observers "
                f"(eqs. 29-32, d_hat_1/3/4/5) need them{hint}", field=miss[0])
    arrays = pack(vehicle, misalignment=False, loss=False)
    check_time(t)
    n = t.size
    if n < 2:
        raise LogFormatError(f"the log has {n} row; a replay needs at least 2", field="t")
    check_replay_size(t, max_gap_s, h_max, smoother, h_smoother)
    if esc not in ("auto", "held", "continuous"):
        raise ValueError(f"esc must be auto, held or continuous, got {esc!r}")
    dt_med = float(np.median(np.diff(t)))
    esc_state = esc == "continuous" or (esc == "auto" and dt_med > ESC_HELD_MAX_DT)
    Pg, q_m_source, used, esc_own = arrays.P, None, [], False
    if run_g:
        _, Pg, q_m_source, used = gain_inputs(head, vehicle, arrays, q_m)
        if q_m_source == Q_M_MOTOR_LAW and vehicle.esc_constants() != _plant_constants(vehicle):
            Pg = arrays.P.copy()
            Pg[MOTOR_LAW] = 1.0
            esc_state, esc_own = False, True
    # the estimates, written in place by the kernel: one float block, rows = columns
    names = ["t", *(["d_hat_1", "d_hat_3", "d_hat_4", "d_hat_5"] if run_td else []),
             *([c for i in T4 for c in (f"loss_hat_{i}", f"F_hat_{i}")] if run_g else []),
             *([c for c in TD_STATE if not c.startswith("d_hat")] if run_td else []),
             *([f"n_hat_{i}" for i in T4] if run_g else [])]
    row = {c: j for j, c in enumerate(names)}
    rows_td = np.array([row.get(c, -1) for c in TD_STATE])
    rows_g = np.array([row.get(c, -1) for c in (*(f"n_hat_{i}" for i in T4),
                                                 *(f"loss_hat_{i}" for i in T4))])
    # the step functions take ceil(dt / h_max) sub-steps: a relative tolerance keeps float
    # jitter of logged times (0.01 s read back as 0.010000000000000009) from doubling them
    h_eff = float(h_max) * (1.0 + 1e-9)
    args = (float(max_gap_s), h_eff, arrays.P, Pg, arrays.TH, td_gains(vehicle.observers.td),
            gain_gains(vehicle.observers.gain, gain_set))
    return _Plan(run_td, run_g, arrays, q_m, q_m_source, esc_own, esc_state, used, names, args,
                 rows_td, rows_g)


@dataclass
class _Run:
    """The state of a replay between chunks of its log: kernel carries, counts, scores."""

    plan: _Plan
    vehicle: Vehicle
    score: _Score
    moments: _Moments = field(default_factory=_Moments)
    carry_td: np.ndarray = field(default_factory=new_carry)
    carry_g: np.ndarray = field(default_factory=new_carry)
    bad_td: int = 0
    bad_g: int = 0
    segments: int = 0
    rows: int = 0
    smoother: Any = None  # its estimates joined to each chunk's (SmootherResult.rows)

    def chunk(self, part: pd.DataFrame, pool: ThreadPoolExecutor,
              side: Callable[[], Any] | None = None) -> tuple[pd.DataFrame, Any]:
        """Estimates of the rows of ``part`` (the next chunk of the log), and what ``side``
        returned (run in this thread while the kernels run in two others)."""
        p, n = self.plan, len(part)
        t = _column(part, "t")
        zero = _readonly(np.zeros(n))
        Y = tuple(_column(part, c) if p.run_td else zero
                  for c in ("u", "v", "w", "q", "r", "theta", "psi"))
        Tc = tuple(_column(part, c) if p.run_td else zero for c in ("X", "Z", "M", "N"))
        ok = _finite_rows(part, TD_NEEDS) if p.run_td else np.ones(n, dtype=np.bool_)
        self.bad_td += int((~ok).sum())
        Tpd = Nm = (zero,) * 4
        if p.run_g:
            if p.esc_own:
                # the ESC runs its own constants ([esc]) while the shaft model (41) uses
                # [thrusters]: its torque per row, held, through the eq. (42) branch
                Q, _, _ = motor_torque_rows(part, self.vehicle, "motor-law")
                TH = p.arrays.TH
                T_in = Q * TH[K_T] / (TH[D_PROP] * TH[K_Q])
            elif p.q_m_source == Q_M_MOTOR_LAW:
                T_in = None  # the logged T_pd columns, read in place
            else:
                T_in = gain_inputs(part, self.vehicle, p.arrays, p.q_m)[0]
            Tpd = tuple(_column(part, f"T_pd_{i}") for i in T4) if T_in is None else tuple(
                _readonly(T_in[:, i]) for i in range(4))
            Nm = tuple(_column(part, f"n_{i}") for i in T4)
            ok_g = _finite_rows(part, p.used)
            self.bad_g += int((~ok_g).sum())
            ok &= ok_g
        block = np.empty((len(p.names), n))
        block[0] = t
        seg = np.empty(n, dtype=np.int64)
        none = np.full(10, -1)
        common = (*p.args, block)
        # Two threads (the kernel releases the GIL) over the same usable rows, so that
        # segments are those of one loop: the TD observers, and the gain observers (about
        # equal work); ``side`` (the input checks) meanwhile in this one.
        if p.run_td and p.run_g:
            a = pool.submit(replay_loop, t, Y, Tc, Tpd, Nm, ok, True, False, *common,
                            p.rows_td, none, seg, p.esc_state, self.carry_td)
            b = pool.submit(replay_loop, t, Y, Tc, Tpd, Nm, ok, False, True, *common, none,
                            p.rows_g, np.empty(n, dtype=np.int64), p.esc_state, self.carry_g)
        else:
            a = b = pool.submit(replay_loop, t, Y, Tc, Tpd, Nm, ok, p.run_td, p.run_g,
                                *common, p.rows_td, p.rows_g, seg, p.esc_state, self.carry_td)
        extra = side() if side else None
        self.segments = a.result()
        b.result()
        if p.run_g:
            Cn = p.arrays.TH[C_N]
            for i in T4:
                # eqs. (38), (9): delivered thrust F' = C_n n|n| - Delta_T
                F = block[p.names.index(f"F_hat_{i}")]
                np.multiply(Nm[i - 1], Cn[i - 1], out=F)
                F *= np.abs(Nm[i - 1])
                F -= block[p.names.index(f"loss_hat_{i}")]
        est = pd.DataFrame(block.T, columns=p.names, copy=False)
        est.insert(1, "segment", seg)
        if self.smoother is not None:
            sm = self.smoother.rows(self.rows, self.rows + n)
            est = pd.concat([est, sm.drop(columns="t")], axis=1)
        self.score.add(part, est)
        self.rows += n
        return est, extra

    def warnings(self, max_gap_s: float) -> list[str]:
        out = []
        if self.bad_td:
            out.append(f"{self.bad_td} rows lack a channel the TD observers need; they are "
                       "skipped")
        if self.bad_g:
            out.append(f"{self.bad_g} rows lack a channel the gain observers need; they are "
                       "skipped")
        if self.segments > 1:
            out.append(f"{self.segments - 1} gap(s) longer than {max_gap_s} s: the observers "
                       f"restarted, {self.segments} segments")
        return out

    def settings(self, only: str | None, gain_set: str, max_gap_s: float, h_max: float,
                 smoother: bool, rmse_skip_s: float) -> dict[str, Any]:
        return {"only": only, "gain_set": gain_set, "max_gap_s": max_gap_s, "h_max": h_max,
                "esc": "continuous" if self.plan.esc_state else "held",
                "q_m_source": self.plan.q_m_source, "segments": int(self.segments),
                "smoother": bool(smoother), "rmse_skip_s": rmse_skip_s,
                "loss_truth": self.score.label}


def replay(
    frame: pd.DataFrame,
    vehicle: Vehicle,
    *,
    only: str | None = None,
    gain_set: str = "designed",
    max_gap_s: float = 1.0,
    h_max: float = 0.01,
    q_m: str = "auto",
    esc: str = "auto",
    smoother: bool = False,
    smoother_options: dict[str, Any] | None = None,
    rmse_skip_s: float = 10.0,
    progress: Callable[[str], None] | None = None,
) -> ReplayResult:
    """Replay the TD observers (29)-(32) and gain observers (43) over ``frame``.

    Parameters
    ----------
    frame : canonical log (schema.py names, SI); simulator frames are valid inputs.
    vehicle : the vehicle (nominal model, observer gains, motor law, motor constants).
    only : None (both), "td" or "gain".
    gain_set : "designed" (vehicle file) or "paper" (Table 2) gain-observer gains.
    max_gap_s : [s] a sample interval longer than this stops and restarts the observers.
    h_max : [s] longest RK4 sub-step of the observers (0.01 s, as the simulator).
    q_m : Q_m source of the gain observers: "auto", "motor-law", "motor-constants".
    esc : how the motor law's torque evolves between samples: "held" (a digital ESC at the
        log rate: exact for a log at the control rate), "continuous" (the speed loop acting
        on the observer's own shaft speed: the better model of a fast ESC in a slow log), or
        "auto" (continuous when the median sample interval exceeds ``ESC_HELD_MAX_DT``).
    smoother : also run the offline smoother (:mod:`auvlog.observers.smoother`).
    rmse_skip_s : [s] start transient of each segment left out of the RMSE.
    progress : optional callback receiving one-line progress messages.

    Returns a :class:`ReplayResult`. Raises :class:`MissingChannelError` when a channel an
    estimate needs is absent, :class:`LogFormatError` for non-increasing times or fewer than
    2 rows, :class:`OptionError` for a bad ``max_gap_s`` / ``h_max`` or a replay larger than
    :func:`check_replay_size` allows. :func:`replay_file` does the same over a Parquet
    log in memory bounded by a row group (and the smoother's grid).
    """
    t = _column(frame, "t") if "t" in frame.columns else np.empty(0)
    plan = _plan(list(frame.columns), t, vehicle, only, gain_set, max_gap_s, h_max, q_m, esc,
                 smoother, (smoother_options or {}).get("h", 0.1))
    skipped: list[str] = []
    sm = _smooth(frame, vehicle, max_gap_s, smoother_options, skipped,
                 progress) if smoother else None
    run = _Run(plan, vehicle, _Score(vehicle, rmse_skip_s), smoother=sm)
    if progress:
        progress(f"replaying observers over {len(frame)} samples")
    with ThreadPoolExecutor(max_workers=2) as pool:
        est, issues = run.chunk(frame, pool, lambda: check_inputs(frame, vehicle))
    units = {**UNITS, **(sm.units if sm else {})}
    return ReplayResult(frame=est, units={c: units[c] for c in est.columns},
                        rmse=run.score.rmse(), q_m_source=plan.q_m_source,
                        warnings=_warnings(run, skipped, issues, max_gap_s, t),
                        settings=run.settings(only, gain_set, max_gap_s, h_max, smoother,
                                              rmse_skip_s),
                        smoother=sm, input_issues=issues)


def _smooth(log: pd.DataFrame | LogSource, vehicle: Vehicle, max_gap_s: float,
            options: dict[str, Any] | None, skipped: list[str],
            progress: Callable[[str], None] | None) -> Any:
    """The offline smoother over ``log`` (:func:`auvlog.observers.smoother.smooth`); None,
    its reason appended to ``skipped``, on a log it cannot smooth."""
    from auvlog.observers.smoother import smooth

    if progress:
        progress("running the offline smoother (forward EKF + RTS)")
    try:
        return smooth(log, vehicle, max_gap_s=max_gap_s, **(options or {}))
    except LogFormatError as err:
        skipped.append(f"smoother skipped: {err}")
    return None


def _warnings(run: _Run, skipped: list[str], issues: list[InputIssue], max_gap_s: float,
              t: np.ndarray) -> list[str]:
    """A finished replay's warnings: the observers', the smoother's (``skipped``: why it did
    not run), the slow log's and the input issues."""
    out = run.warnings(max_gap_s) + skipped
    dt = float(np.median(np.diff(t)))
    if run.plan.run_g and dt > ESC_HELD_MAX_DT:
        out.append(_slow_log_warning(dt, run.vehicle, run.smoother))
    out.extend(str(iss) for iss in issues)
    if run.smoother is not None:
        out.extend(w for w in run.smoother.warnings if w not in out)
    return out


def replay_file(
    path: str | Path,
    vehicle: Vehicle,
    out: str | Path | None,
    *,
    truth: pd.DataFrame | None = None,
    only: str | None = None,
    gain_set: str = "designed",
    max_gap_s: float = 1.0,
    h_max: float = 0.01,
    q_m: str = "auto",
    esc: str = "auto",
    smoother: bool = False,
    smoother_options: dict[str, Any] | None = None,
    rmse_skip_s: float = 10.0,
    metadata: dict[str, Any] | Callable[[ReplayResult], dict[str, Any]] | None = None,
    keep: tuple[str, ...] = (),
    each: Callable[[pd.DataFrame, pd.DataFrame], None] | None = None,
    progress: Callable[[str], None] | None = None,
) -> ReplayResult:
    """:func:`replay` of a Parquet log, row group by row group, the estimates written to
    ``out`` (:func:`auvlog.table.write_table_chunks`, atomic; None: not written).

    Memory is a row group's, whatever the length of the log (with the smoother, also its
    grid: a pass over the row groups bins the log, a second replays the observers and
    interpolates the smoother's estimates onto each row group); the numbers are those of
    :func:`replay` of the whole table (the observers' state carries across row groups, the
    RMSE and the column statistics are accumulated). ``smoother``, ``smoother_options``:
    as :func:`replay`'s. ``truth``: a truth table joined to
    each row group as :func:`attach_truth` joins it to the log. ``metadata``: more table
    metadata for ``out`` (whose ``replay`` entry gets the settings, RMSE and warnings), or
    a function of the finished result returning it, called once every row group is written
    and before ``out`` is (warnings it appends to the result go into the file too).
    The result's ``frame`` has only ``t``, ``segment`` and the columns named in ``keep``
    (``stats`` has every column's mean and std). ``each(part, est)`` is called with every
    row group as read (the columns the replay reads) and its estimates, in order (the
    report's whole-log numbers). Raises as :func:`replay`, and
    :class:`~auvlog.errors.TableError` for a file that is not a readable table.
    """
    pf, _ = read_metadata(path)
    columns = pf.schema_arrow.names
    t = read_times(pf, path) if "t" in columns else np.empty(0)
    plan = _plan(columns, t, vehicle, only, gain_set, max_gap_s, h_max, q_m, esc, smoother,
                 (smoother_options or {}).get("h", 0.1))
    dt = float(np.median(np.diff(t)))
    wanted = {"t", *TRUTH_COLUMNS, *(TD_NEEDS if plan.run_td else ()), *plan.used,
              *(f"n_{i}" for i in T4 if plan.run_g)}
    source = LogSource(parquet=(pf, str(path)), t=t)
    issues = check_inputs(source, vehicle)
    skipped: list[str] = []
    sm = _smooth(source, vehicle, max_gap_s, smoother_options, skipped,
                 progress) if smoother else None
    pa.default_memory_pool().release_unused()  # the columns read, back to the system
    run = _Run(plan, vehicle, _Score(vehicle, rmse_skip_s), smoother=sm)
    kept = {"t": t, "segment": np.empty(t.size, dtype=np.int64),
            **{c: np.empty(t.size) for c in keep if c in plan.names}}
    if progress:
        progress(f"replaying observers over {t.size} samples, {pf.num_row_groups} row "
                 "group(s) at a time")

    def chunks() -> Iterator[pd.DataFrame]:
        with ThreadPoolExecutor(max_workers=2) as pool:
            for part in iter_row_groups(pf, path, [c for c in columns if c in wanted]):
                if truth is not None:
                    part = attach_truth(part, truth, dt)
                k = run.rows
                est, _ = run.chunk(part, pool)
                if each is not None:
                    each(part, est)
                run.moments.add(est)
                for c, x in kept.items():
                    if c != "t":
                        x[k:run.rows] = est[c].to_numpy()
                yield est

    def meta() -> dict[str, Any]:
        # once every row group is written: the whole log's warnings, RMSE and settings
        result.warnings = _warnings(run, skipped, issues, max_gap_s, t)
        if truth is not None and (mismatch := truth_span_warning(t, dt, truth)):
            result.warnings.append(mismatch)
        result.rmse = run.score.rmse()
        result.settings = run.settings(only, gain_set, max_gap_s, h_max, smoother, rmse_skip_s)
        result.units = {c: units[c] for c in ["t", "segment", *plan.names[1:], *sm_units]}
        result.frame = pd.DataFrame(kept, copy=False)
        result.stats = run.moments.summary()
        extra = metadata(result) if callable(metadata) else dict(metadata or {})
        return {**extra, "replay": {**extra.get("replay", {}), **result.settings,
                                    "rmse": result.rmse, "warnings": result.warnings}}

    sm_units = sm.units if sm is not None else {}
    units = {**UNITS, **sm_units}
    result = ReplayResult(frame=pd.DataFrame(), units={}, rmse={}, q_m_source=plan.q_m_source,
                          smoother=sm, input_issues=issues)
    if out is None:
        for _ in chunks():
            pass
        meta()
    else:
        write_table_chunks(chunks(), out, units=units, metadata=meta)
    return result


def _plant_constants(vehicle: Vehicle) -> Esc:
    """The motor-law constants of ``[thrusters]`` (what the ESC runs without ``[esc]``)."""
    t = vehicle.thrusters
    return Esc(C_n=t.C_n, K_1=t.K_1, K_n=t.K_n)


def _slow_log_warning(dt: float, vehicle: Vehicle, sm: Any) -> str:
    """The gain observers on a log slower than the ESC, and what to use instead: the
    smoother's loss only where its own verdict trusts it."""
    head = (f"gain observers on a {1 / dt:.3g} Hz log: the motor torque between samples is "
            "not in the log, and the loss reaches the shaft only through K_2 (0.01 N m of "
            f"torque error reads as {0.01 / max(min(vehicle.thrusters.K_2), 1e-12):.2g} N of "
            "loss): loss_hat is not an estimate at this rate")
    if sm is None:
        return head + "; run the smoother (--smoother) for loss_smooth_i"
    o = sm.observability
    groups = (("the smoother's loss_smooth_i is trusted for thruster(s) ", "", o.trusted),
              ("not trusted for thruster(s) ", " (the data's estimate with a band covering zero;"
               " see the smoother's notes)",
               [not tr and not p for tr, p in zip(o.trusted, o.reports_prior, strict=True)]),
              ("not identified for thruster(s) ", " (reports the prior, no deficit; see the "
               "smoother's notes)", o.reports_prior))
    parts = [lead + ", ".join(str(i + 1) for i, x in enumerate(sel) if x) + tail
             for lead, tail, sel in groups if any(sel)]
    return head + "; " + "; ".join(parts)
