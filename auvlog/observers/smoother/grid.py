"""The smoother's data: the log binned onto a uniform grid, measurement variances from
each channel's noise floor, the ESC's torque input per row, and the windows of a segment."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from auvlog.errors import MissingChannelError
from auvlog.model.params import C_N, K_1, K_N, K_SPEED, TORQUE_LIMIT
from auvlog.observers.inputs import esc_arrays, missing, motor_torque_rows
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


def _bin_means(idx: np.ndarray, y: np.ndarray, nb: int) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(y)
    cnt = np.bincount(idx[ok], minlength=nb).astype(float)
    s = np.bincount(idx[ok], weights=y[ok], minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)
    return mean, cnt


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


def _make_grid(frame: pd.DataFrame, t: np.ndarray, A_rows: np.ndarray, h: float,
               max_gap_s: float, used: list[bool], r_min: np.ndarray) -> _Grid:
    """Bin the log onto the grid; measurement variances are the white-noise floor of each
    channel's bin means (at least ``r_min``); channels not ``used`` stay NaN."""
    seg_rows = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])
    ts, zs, As, es, ss = [], [], [], [], []
    data = {name: frame[name].to_numpy(dtype=float) for name in (*MEAS, "v", "theta")
            if name in frame.columns}
    for s, (a, b) in enumerate(_runs(seg_rows)):
        m = slice(a, b)
        tt = t[m]
        nb = math.floor((tt[-1] - tt[0]) / h) + 1
        idx = np.minimum(((tt - tt[0]) / h).astype(np.int64), nb - 1)
        z = np.full((nb, 8), np.nan)
        for c, name in enumerate(MEAS):
            if used[c]:
                z[:, c] = _bin_means(idx, data[name][m], nb)[0]
        # torque inputs: row k's Q_m acts over (t_k, t_k+1]; the transition from bin centre
        # j to j+1 integrates the rows in [c_j, c_j+1), i.e. bins shifted by h/2, so that
        # their mean is the zero-order-hold average
        idx_in = np.clip(np.floor((tt - tt[0]) / h - 0.5).astype(np.int64), 0, nb - 1)
        A = np.empty((nb, 4))
        for i in range(4):
            A[:, i] = _ffill(_bin_means(idx_in, A_rows[m, i], nb)[0])
        exo = np.empty((nb, 2))
        for c, name in enumerate(("v", "theta")):
            if name in data:
                exo[:, c] = _ffill(_bin_means(idx, data[name][m], nb)[0])
            else:
                exo[:, c] = 0.0
        ts.append(tt[0] + (np.arange(nb) + 0.5) * h)
        zs.append(z)
        As.append(A)
        es.append(exo)
        ss.append(np.full(nb, s))
    Z = np.vstack(zs)
    Rm = np.full_like(Z, np.nan)
    for c in range(8):
        if used[c]:
            Rm[:, c] = max(noise_floor(Z[:, c]), r_min[c])
    return _Grid(np.concatenate(ts), Z, Rm, np.vstack(As), np.vstack(es), np.concatenate(ss))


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
