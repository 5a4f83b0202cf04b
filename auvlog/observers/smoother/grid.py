"""The smoother's data: the log binned onto a uniform grid, measurement variances from
each channel's noise floor, the ESC's torque input per row, and the windows of a segment."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from auvlog.errors import MissingChannelError
from auvlog.model.params import C_N, K_1, K_N, K_SPEED, TORQUE_LIMIT
from auvlog.observers.inputs import LogSource, esc_arrays, missing, motor_torque_rows
from auvlog.observers.smoother.model import MEAS, T4, TWO_PI
from auvlog.vehicle import Vehicle


def noise_floor(y: np.ndarray) -> float:
    """White-noise variance of a sampled channel from its second differences.

    For y = s + e with s smooth and e white of variance sigma^2,
    var(y_{k+1} - 2 y_k + y_{k-1}) = 6 sigma^2; a MAD estimate (1.4826 MAD) keeps
    manoeuvres from inflating it.
    """
    y = y[np.isfinite(y)]
    if y.size < 5:
        return math.nan
    d2 = y[2:] - 2.0 * y[1:-1] + y[:-2]
    mad = 1.4826 * np.median(np.abs(d2 - np.median(d2)))
    return float(mad * mad / 6.0)


def _ffill(a: np.ndarray, default: float = 0.0) -> np.ndarray:
    s = pd.Series(a).ffill().bfill()
    return s.fillna(default).to_numpy()


@dataclass
class _Grid:
    t: np.ndarray          # bin centres (s)
    z: np.ndarray          # (m, 8)
    R: np.ndarray          # (m, 8)
    A: np.ndarray          # (m, 4)
    exo: np.ndarray        # (m, 2)
    seg: np.ndarray        # (m,)


def _esc_inputs(frame: pd.DataFrame, vehicle: Vehicle, esc: str,
                q_m: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, str]:
    """Per-row torque input A0 (N m), per-thruster speed gain KS and torque limit LIM.

    "continuous": the ESC's motor law on the state speed, Q_m = clip(A0 - KS n, +-LIM),
    A0 = K_1e n_r|n_r| + 2 pi K_ne n_r + k_speed n_r (the ESC's constants, logged T_pd);
    "digital": Q_m per row at the logged speed, held (A0 = Q_m, KS = 0, no limit), from
    the motor law or the motor constants; "auto": continuous when T_pd is logged.
    """
    if esc == "auto":
        esc = "continuous" if not missing(frame, [f"T_pd_{i}" for i in T4]) else "digital"
    if esc == "digital":
        Q, source, _ = motor_torque_rows(frame, vehicle, q_m)
        return Q, np.zeros(4), np.zeros(4), source, esc
    if esc != "continuous":
        raise ValueError(f"esc must be 'auto', 'digital' or 'continuous', got {esc!r}")
    miss = missing(frame, [f"T_pd_{i}" for i in T4])
    if miss:
        raise MissingChannelError(
            f"missing channels {', '.join(miss)}: the smoother's continuous ESC model needs "
            "the commanded thrusts T_pd_1..T_pd_4 (use esc='digital' with current/voltage)",
            field=miss[0])
    TH = esc_arrays(vehicle).TH
    T = frame[[f"T_pd_{i}" for i in T4]].to_numpy(dtype=float)
    n_r = np.sign(T) * np.sqrt(np.abs(T) / TH[C_N])
    A0 = TH[K_1] * n_r * np.abs(n_r) + TWO_PI * TH[K_N] * n_r + TH[K_SPEED] * n_r
    return (A0, TH[K_SPEED].copy(), TH[TORQUE_LIMIT].copy(),
            "motor law from T_pd (the ESC's speed loop on the state speed, saturated)", esc)


ROW_COLUMNS = (*MEAS, "v", "theta", *(f"{c}_{i}" for c in ("T_pd", "I", "V") for i in T4))
"""Log columns the grid reads (measurements, exogenous inputs, the ESC's torque inputs)."""


def _make_grid(log: LogSource, esc_rows: Callable[[pd.DataFrame], np.ndarray], h: float,
               max_gap_s: float, used: list[bool], r_min: np.ndarray) -> _Grid:
    """Bin the log onto the grid a chunk of rows at a time (a bin's rows are summed in one
    chunk: the sums are those of the whole log, whatever its chunks); ``esc_rows(part)``
    the torque input A0 (N m) of each row of a chunk (:func:`_esc_inputs`). Measurement
    variances are the white-noise floor of each channel's bin means (at least ``r_min``);
    channels not ``used`` stay NaN. Memory: the grid and a chunk."""
    t = log.t
    seg_rows = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])
    starts = np.array([a for a, _ in _runs(seg_rows)])
    ends = np.array([b for _, b in _runs(seg_rows)])
    nb = np.floor((t[ends - 1] - t[starts]) / h).astype(np.int64) + 1
    off = np.concatenate([[0], np.cumsum(nb)])
    names = [n for c, n in enumerate(MEAS) if used[c]]
    exo_names = [n for n in ("v", "theta") if n in log.columns]
    # the measurements' bins, and the torque inputs' (row k's Q_m acts over (t_k, t_k+1];
    # the transition from bin centre j to j+1 integrates the rows in [c_j, c_j+1), i.e.
    # bins shifted by h/2, so that their mean is the zero-order-hold average)
    groups = {False: [*names, *exo_names], True: [f"A_{i}" for i in T4]}
    total = {c: np.zeros(off[-1]) for g in groups.values() for c in g}
    count = {c: np.zeros(off[-1]) for c in total}
    pending: dict[bool, dict[str, np.ndarray]] = {False: {}, True: {}}
    r0 = {False: 0, True: 0}

    def add(shifted: bool, rows: dict[str, np.ndarray], last: bool) -> None:
        # sums per bin of the rows so far (global bin numbers over the segments); the rows
        # of the last bin wait for the next chunk, so that a bin is summed in one go
        if pending[shifted]:
            rows = {c: np.concatenate([pending[shifted][c], y]) for c, y in rows.items()}
        n = rows["t"].size
        s = seg_rows[r0[shifted]:r0[shifted] + n]
        x = (rows["t"] - t[starts[s]]) / h
        if shifted:
            i = np.clip(np.floor(x - 0.5).astype(np.int64), 0, nb[s] - 1) + off[s]
        else:
            i = np.minimum(x.astype(np.int64), nb[s] - 1) + off[s]
        cut = n if last else int(np.searchsorted(i, i[-1]))
        if cut:
            lo, hi = int(i[0]), int(i[cut - 1]) + 1
            for c in groups[shifted]:
                y = rows[c][:cut]
                ok = np.isfinite(y)
                count[c][lo:hi] += np.bincount(i[:cut][ok] - lo, minlength=hi - lo)
                total[c][lo:hi] += np.bincount(i[:cut][ok] - lo, weights=y[ok],
                                               minlength=hi - lo)
        r0[shifted] += cut
        pending[shifted] = {c: y[cut:] for c, y in rows.items()}

    for part in log.chunks(["t", *ROW_COLUMNS]):
        A = esc_rows(part)
        tp = part["t"].to_numpy(dtype=float)
        add(False, {"t": tp, **{c: part[c].to_numpy(dtype=float) for c in groups[False]}},
            False)
        add(True, {"t": tp, **{f"A_{i}": A[:, i - 1] for i in T4}}, False)
    for shifted in groups:  # the last rows
        add(shifted, {c: y[:0] for c, y in pending[shifted].items()}, True)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = {c: np.where(count[c] > 0, total[c] / np.maximum(count[c], 1), np.nan)
                 for c in total}
    m = int(off[-1])
    Z = np.full((m, 8), np.nan)
    for c, name in enumerate(MEAS):
        if used[c]:
            Z[:, c] = means[name]
    A = np.empty((m, 4))
    exo = np.zeros((m, 2))
    for a, b in itertools.pairwise(off):
        for i in T4:
            A[a:b, i - 1] = _ffill(means[f"A_{i}"][a:b])
        for c, name in enumerate(("v", "theta")):
            if name in means:
                exo[a:b, c] = _ffill(means[name][a:b])
    Rm = np.full_like(Z, np.nan)
    for c in range(8):
        if used[c]:
            Rm[:, c] = max(noise_floor(Z[:, c]), r_min[c])
    tg = np.concatenate([t[a] + (np.arange(k) + 0.5) * h for a, k in zip(starts, nb, strict=True)])
    return _Grid(tg, Z, Rm, A, exo, np.repeat(np.arange(nb.size), nb))


def _runs(seg: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of equal values of a nondecreasing ``seg``, in order (O(n))."""
    cut = (np.flatnonzero(np.diff(seg)) + 1).tolist()
    return list(zip([0, *cut], [*cut, seg.size], strict=True))


def _windows(seg: np.ndarray, win: int, overlap: int) -> list[tuple[int, int, int, int]]:
    """(start, stop, keep_from, keep_to) grid-index windows within each segment; a rest of
    at most ``overlap`` bins joins the window before it (a separate window would start from
    the prior again: a 600.0 s log at h = 0.1 s has 6001 bins, and its last 57 s were
    estimated from 60 s of data)."""
    out = []
    for a, b in _runs(seg):
        start = a
        while True:
            stop = b if b - start <= win + overlap else start + win
            keep_from = a if start == a else start + overlap // 2
            keep_to = b if stop == b else stop - overlap // 2
            out.append((start, stop, keep_from, keep_to))
            if stop == b:
                break
            start = stop - overlap
    return out
