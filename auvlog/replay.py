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
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numba import njit

from auvlog.errors import LogFormatError, MissingChannelError, OptionError
from auvlog.model.dynamics import free_accel
from auvlog.model.params import C_N, D_PROP, K_Q, K_T, MOTOR_LAW, pack
from auvlog.model.thruster import motor_torque
from auvlog.observers.gain import gain_gains, gain_observer_advance
from auvlog.observers.inputs import (
    Q_M_MOTOR_LAW,
    InputIssue,
    check_inputs,
    check_time,
    gain_inputs,
    loss_truth,
    missing,
    motor_torque_rows,
)
from auvlog.observers.td import TD_STATE, substeps, td_gains, td_observer_advance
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
}


@dataclass
class ReplayResult:
    """Replayed estimates; ``frame`` columns are in ``units`` (SI).

    ``rmse`` maps estimate column -> RMSE against the log's truth column (simulator logs:
    ``d_true_*``, ``F_i`` and the loss truth of :func:`auvlog.observers.inputs.loss_truth`,
    named in ``settings["loss_truth"]``), computed over samples at least ``rmse_skip_s``
    after each segment start. ``q_m_source`` says where the gain observers' Q_m came from;
    ``input_issues`` lists channels that cannot be right (the estimates of the thrusters
    they name are untrusted); ``warnings`` are one-line notes (library code never prints).
    """

    frame: pd.DataFrame
    units: dict[str, str]
    rmse: dict[str, float]
    q_m_source: str | None
    warnings: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    smoother: Any = None
    input_issues: list[InputIssue] = field(default_factory=list)

    def to_frame(self) -> pd.DataFrame:
        return self.frame


# ----------------------------------------------------------------------------- kernel
@njit(cache=True, nogil=True, error_model="numpy")
def replay_loop(t, Y, Tc, Tpd, Nm, ok, run_td, run_g, max_gap, h_max, P, Pg, TH, G, K,
                out, rows_td, rows_g, seg, esc_on_state):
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
    Returns the number of segments.
    """
    n = t.shape[0]
    xo = np.zeros(10)
    xg = np.zeros(8)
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
    last = -1
    s = -1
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
        if last < 0 or t[k] - t[last] > max_gap:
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
            n_sub, h = substeps(t[k] - t[last], h_max)
            if run_td:
                T[0], T[2], T[3], T[4] = X[last], Z[last], M[last], N[last]
                free_accel(y[0], y[1], y[2], y[3], y[4], y[8], P, f)
                td_observer_advance(xo, y, T, f, n_sub, h, P, G, k1, k2, k3, k4, tmp)
            if run_g:
                tpd[0], tpd[1], tpd[2], tpd[3] = T1[last], T2[last], T3[last], T4[last]
                n0[0], n0[1], n0[2], n0[3] = N1[last], N2[last], N3[last], N4[last]
                for i in range(4):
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
        last = k
    return s + 1


# ----------------------------------------------------------------------------- helpers
def _column(frame: pd.DataFrame, name: str) -> np.ndarray:
    return np.ascontiguousarray(frame[name].to_numpy(dtype=float))


def _finite_rows(frame: pd.DataFrame, names: tuple[str, ...] | list[str]) -> np.ndarray:
    ok = np.ones(len(frame), dtype=np.bool_)
    for c in names:
        ok &= np.isfinite(frame[c].to_numpy(dtype=float))
    return ok


def settled_rows(t: np.ndarray, seg: np.ndarray, skip_s: float) -> np.ndarray:
    """Rows of a segment (ids 0, 1, ... in order, -1 unused) at least ``skip_s`` (s) after
    its first row: one pass, whatever the number of segments."""
    used = np.flatnonzero(seg >= 0)
    ids = seg[used]
    first = used[np.r_[True, ids[1:] != ids[:-1]]] if used.size else used
    out = np.zeros(seg.shape, dtype=np.bool_)
    out[used] = t[used] >= t[first][ids] + skip_s
    return out


def _rmse(frame: pd.DataFrame, est: pd.DataFrame, vehicle: Vehicle,
          skip_s: float) -> tuple[dict[str, float], str | None]:
    """RMSE of each estimate against its truth over the settled rows, and which loss truth
    (:func:`~auvlog.observers.inputs.loss_truth`) scored the loss (None: no loss truth)."""
    settled = settled_rows(est["t"].to_numpy(), est["segment"].to_numpy(), skip_s)
    truths = {e: c for e, c in _TRUTH.items() if c in frame}
    label = None
    out: dict[str, float] = {}
    for i in T4:
        x, what = loss_truth(frame, vehicle, i)
        if x is not None:
            truths[f"loss_hat_{i}"] = x
            label = label or what
    for e, truth in truths.items():
        if e in est.columns:
            x = frame[truth].to_numpy(dtype=float) if isinstance(truth, str) else truth
            err = est[e].to_numpy() - x
            ok = settled & np.isfinite(err)
            if ok.any():
                out[e] = float(np.sqrt(np.mean(err[ok] ** 2)))
    return out, label


ESC_HELD_MAX_DT = 0.02
"""s; logs sampled faster than this replay the motor torque held per sample (as on board)."""

TRUTH_COLUMNS = (*_TRUTH.values(), *(f"loss_true_{i}" for i in T4),
                 *(f"n_true_{i}" for i in T4))
"""Columns a truth table may carry: force/moment errors, delivered thrust, true loss, true
shaft speed (with F_i it gives the truth of the loss estimand, the deficit vs the file)."""


def attach_truth(frame: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    """The log with truth columns joined on the nearest time (within half a sample).

    ``truth`` has ``t`` (s, same clock as the log) and any of :data:`TRUTH_COLUMNS`, as the
    ``*.truth.parquet`` files beside the sample logs. Columns the log already has are kept.
    Log rows without a truth sample that close get NaN (and so count in no RMSE).
    """
    cols = [c for c in TRUTH_COLUMNS if c in truth.columns and c not in frame.columns]
    if "t" not in truth.columns or not cols:
        raise MissingChannelError(f"the truth table has no t or none of {', '.join(TRUTH_COLUMNS)}",
                                  field="t")
    dt = float(np.median(np.diff(frame["t"].to_numpy(dtype=float)))) if len(frame) > 1 else 1.0
    left = frame.assign(t=frame["t"].astype(float))
    right = truth[["t", *cols]].astype(float).sort_values("t")
    return pd.merge_asof(left, right, on="t", direction="nearest", tolerance=0.5 * dt)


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
    :func:`check_replay_size` allows.
    """
    if only not in (None, "td", "gain"):
        raise ValueError(f"only must be None, 'td' or 'gain', got {only!r}")
    opts = Check(OptionError)
    max_gap_s = opts.number(max_gap_s, "max_gap_s", positive=True, allow_inf=True)
    h_max = opts.number(h_max, "h_max", positive=True)
    run_td = only in (None, "td")
    run_g = only in (None, "gain")
    if "t" not in frame.columns:
        raise MissingChannelError("missing channel t: every estimate needs the time", field="t")
    if run_td:
        miss = missing(frame, TD_NEEDS)
        if miss:
            hint = "" if only == "td" else "; use --only gain to run the gain observers alone"
            raise MissingChannelError(
                f"missing channels {', '.join(miss)}: the TD disturbance observers "
                f"(eqs. 29-32, d_hat_1/3/4/5) need them{hint}", field=miss[0])
    arrays = pack(vehicle, misalignment=False, loss=False)
    t = _column(frame, "t")
    check_time(t)
    n = len(frame)
    if n < 2:
        raise LogFormatError(f"the log has {n} row; a replay needs at least 2", field="t")
    check_replay_size(t, max_gap_s, h_max, smoother, (smoother_options or {}).get("h", 0.1))
    warnings: list[str] = []

    zero = np.zeros(n)
    Y = tuple(_column(frame, c) if run_td else zero
              for c in ("u", "v", "w", "q", "r", "theta", "psi"))
    Tc = tuple(_column(frame, c) if run_td else zero for c in ("X", "Z", "M", "N"))
    ok = _finite_rows(frame, TD_NEEDS) if run_td else np.ones(n, dtype=np.bool_)
    if run_td and not ok.all():
        warnings.append(f"{int((~ok).sum())} rows lack a channel the TD observers need; "
                        "they are skipped")
    Tpd = Nm = (zero,) * 4
    Pg = arrays.P
    q_m_source = None
    if esc not in ("auto", "held", "continuous"):
        raise ValueError(f"esc must be auto, held or continuous, got {esc!r}")
    dt_med = float(np.median(np.diff(t))) if n > 1 else 0.0
    esc_state = esc == "continuous" or (esc == "auto" and dt_med > ESC_HELD_MAX_DT)
    slow = run_g and dt_med > ESC_HELD_MAX_DT
    if run_g:
        T_in, Pg, q_m_source, used = gain_inputs(frame, vehicle, arrays, q_m)
        if q_m_source == Q_M_MOTOR_LAW and vehicle.esc_constants() != _plant_constants(vehicle):
            # the ESC runs its own constants ([esc]) while the shaft model (41) uses
            # [thrusters]: its torque per row, held, through the eq. (42) branch
            Q, _, _ = motor_torque_rows(frame, vehicle, "motor-law")
            TH = arrays.TH
            T_in = Q * TH[K_T] / (TH[D_PROP] * TH[K_Q])
            Pg = arrays.P.copy()
            Pg[MOTOR_LAW] = 1.0
            esc_state = False
        elif q_m_source == Q_M_MOTOR_LAW:
            T_in = None  # the logged T_pd columns, read in place
        Tpd = tuple(_column(frame, f"T_pd_{i}") for i in T4) if T_in is None else tuple(
            np.ascontiguousarray(T_in[:, i]) for i in range(4))
        Nm = tuple(_column(frame, f"n_{i}") for i in T4)
        ok_g = _finite_rows(frame, used)
        if not ok_g.all():
            warnings.append(f"{int((~ok_g).sum())} rows lack a channel the gain observers "
                            "need; they are skipped")
        ok &= ok_g
    G = td_gains(vehicle.observers.td)
    K = gain_gains(vehicle.observers.gain, gain_set)
    # the estimates, written in place by the kernel: one float block, rows = columns
    names = ["t", *(["d_hat_1", "d_hat_3", "d_hat_4", "d_hat_5"] if run_td else []),
             *([c for i in T4 for c in (f"loss_hat_{i}", f"F_hat_{i}")] if run_g else []),
             *([c for c in TD_STATE if not c.startswith("d_hat")] if run_td else []),
             *([f"n_hat_{i}" for i in T4] if run_g else [])]
    row = {c: j for j, c in enumerate(names)}
    rows_td = np.array([row.get(c, -1) for c in TD_STATE])
    rows_g = np.array([row.get(c, -1) for c in (*(f"n_hat_{i}" for i in T4),
                                                 *(f"loss_hat_{i}" for i in T4))])
    block = np.empty((len(names), n))
    block[0] = t
    seg = np.empty(n, dtype=np.int64)
    if progress:
        progress(f"replaying observers over {n} samples")
    # the step functions take ceil(dt / h_max) sub-steps: a relative tolerance keeps float
    # jitter of logged times (0.01 s read back as 0.010000000000000009) from doubling them
    h_eff = float(h_max) * (1.0 + 1e-9)
    args = (float(max_gap_s), h_eff, arrays.P, Pg, arrays.TH, G, K, block)
    none = np.full(10, -1)
    # Two threads (the kernel releases the GIL) over the same usable rows, so that segments
    # are those of one loop: the TD observers, and the gain observers with the input
    # checks (about equal work).
    with ThreadPoolExecutor(max_workers=2) as pool:
        if run_td and run_g:
            a = pool.submit(replay_loop, t, Y, Tc, Tpd, Nm, ok, True, False, *args, rows_td,
                            none, seg, esc_state)
            b = pool.submit(replay_loop, t, Y, Tc, Tpd, Nm, ok, False, True, *args, none,
                            rows_g, np.empty(n, dtype=np.int64), esc_state)
        else:
            a = b = pool.submit(replay_loop, t, Y, Tc, Tpd, Nm, ok, run_td, run_g, *args,
                                rows_td, rows_g, seg, esc_state)
        issues = check_inputs(frame, vehicle)
        n_seg = a.result()
        b.result()
    if n_seg > 1:
        warnings.append(f"{n_seg - 1} gap(s) longer than {max_gap_s} s: the observers "
                        f"restarted, {n_seg} segments")
    if run_g:
        Cn = arrays.TH[C_N]
        for i in T4:
            # eqs. (38), (9): delivered thrust F' = C_n n|n| - Delta_T
            F = block[row[f"F_hat_{i}"]]
            np.multiply(Nm[i - 1], Cn[i - 1], out=F)
            F *= np.abs(Nm[i - 1])
            F -= block[row[f"loss_hat_{i}"]]
    est = pd.DataFrame(block.T, columns=names, copy=False)
    est.insert(1, "segment", seg)
    units = {c: UNITS[c] for c in est.columns}
    sm = None
    if smoother:
        from auvlog.observers.smoother import smooth

        if progress:
            progress("running the offline smoother (forward EKF + RTS)")
        try:
            sm = smooth(frame, vehicle, max_gap_s=max_gap_s, **(smoother_options or {}))
        except LogFormatError as err:
            warnings.append(f"smoother skipped: {err}")
        else:
            for c in sm.frame.columns:
                if c != "t":
                    est[c] = sm.frame[c].to_numpy()
                    units[c] = sm.units[c]
    if slow:
        warnings.append(_slow_log_warning(dt_med, vehicle, sm))
    warnings.extend(str(iss) for iss in issues)
    if sm is not None:
        warnings.extend(w for w in sm.warnings if w not in warnings)
    rmse, truth_used = _rmse(frame, est, vehicle, rmse_skip_s)
    if sm is not None:
        rmse.update(sm.rmse_against(frame, vehicle, est["segment"].to_numpy(), t, rmse_skip_s))
    settings = {"only": only, "gain_set": gain_set, "max_gap_s": max_gap_s, "h_max": h_max,
                "esc": "continuous" if esc_state else "held",
                "q_m_source": q_m_source, "segments": int(n_seg), "smoother": bool(smoother),
                "rmse_skip_s": rmse_skip_s,
                "loss_truth": truth_used}
    return ReplayResult(frame=est, units=units, rmse=rmse, q_m_source=q_m_source,
                        warnings=warnings, settings=settings, smoother=sm, input_issues=issues)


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
    ok = [i + 1 for i, tr in enumerate(sm.observability.trusted) if tr]
    bad = [i + 1 for i, tr in enumerate(sm.observability.trusted) if not tr]
    parts = []
    if ok:
        parts.append("the smoother's loss_smooth_i is trusted for thruster(s) "
                     + ", ".join(map(str, ok)))
    if bad:
        parts.append("not identified for thruster(s) " + ", ".join(map(str, bad))
                     + " (see the smoother's notes)")
    return head + "; " + "; ".join(parts)
