"""Put one or more streams (CSV rows, MCAP topics) on one time base.

Continuous signals are linearly interpolated, command channels (set-points, controller
outputs, commanded thrust) are held (zero-order hold), angles are interpolated on the
unwrapped signal and rewrapped to (-pi, pi]. Nothing is interpolated or held across a gap
longer than the channel's ``max_gap_s``: those samples stay NaN and are counted. Each
stream's intervals of 1.5 nominal periods or more are counted as dropped samples, and values
that are inf or absurdly large are counted as invalid and set to NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from auvlog.angles import wrap_angles_in_place
from auvlog.errors import LogFormatError
from auvlog.ingest.mapping import Mapping
from auvlog.ingest.quality import (
    UNSURVEYED,
    QualityReport,
    clean_time,
    drop_survey,
    invalid_to_nan,
)
from auvlog.schema import CHANNELS

_MAX_RUNS_IN_PLACE = 1000  # more runs between removed rows: a plain gather is faster


@dataclass
class Stream:
    """Samples of one source (a CSV file or an MCAP topic), already in SI units. The arrays
    belong to the stream: :func:`assemble` may modify them in place or release them."""

    name: str
    time_ns: np.ndarray  # int64, absolute (epoch) or relative ns
    columns: dict[str, np.ndarray]  # channel -> float64 SI values, NaN where empty
    time_field: str  # named in errors
    count: int  # rows or messages read
    time_from: str = ""  # MCAP: log_time, publish_time or the field path used


def _where(ts: np.ndarray, grid: np.ndarray, j: np.ndarray, *, hold: bool, max_gap: float
           ) -> tuple[np.ndarray, np.ndarray, int]:
    """For samples at ``ts`` (``j = searchsorted(ts, grid, "right")``): the grid points that
    get a value, the sample each is held from, and the grid samples lost to gaps."""
    has_left, has_right = j > 0, j < len(ts)
    li, ri = np.maximum(j - 1, 0), np.minimum(j, len(ts) - 1)
    exact = has_left & (grid == ts[li])
    if hold:
        span = np.where(has_right, ts[ri] - ts[li], grid - ts[li])
        valid = (has_left & (span <= max_gap)) | exact
    else:
        span = ts[ri] - ts[li]
        valid = (has_left & has_right & (span <= max_gap)) | exact
    lost = int(np.count_nonzero(has_left & has_right & ~valid))
    return valid, li[valid], lost


def _resample(ts: np.ndarray, ys: np.ndarray, grid: np.ndarray, j_all: np.ndarray,
              shared: dict, *, hold: bool, angle: bool, max_gap: float
              ) -> tuple[np.ndarray, int]:
    """Values of one channel on ``grid`` and the number of grid samples lost to gaps.
    ``j_all`` is ``searchsorted(ts, grid, "right")``, and ``shared`` the :func:`_where` of the
    channels of a stream without NaN, by ``(hold, max_gap)``."""
    ok = ~np.isnan(ys)
    out = np.full(len(grid), np.nan)
    if ok.all():
        if len(ts) == 0:
            return out, 0
        key = (hold, max_gap)
        if key not in shared:
            shared[key] = _where(ts, grid, j_all, hold=hold, max_gap=max_gap)
        valid, left, lost = shared[key]
    else:
        ts, ys = ts[ok], ys[ok]
        if len(ts) == 0:
            return out, 0
        j = np.searchsorted(ts, grid, side="right")  # ts[j-1] <= grid < ts[j]
        valid, left, lost = _where(ts, grid, j, hold=hold, max_gap=max_gap)
    if hold:
        out[valid] = ys[left]
    else:
        out[valid] = np.interp(grid[valid], ts, np.unwrap(ys) if angle else ys)
    return out, lost


def _taker(keep: np.ndarray, *, ordered: bool):
    """``a -> a[keep]``. For ``keep`` in increasing order (duplicates removed, nothing
    reordered) the kept runs are moved down in place, without a copy of the column."""
    breaks = np.flatnonzero(np.diff(keep) != 1) + 1
    runs = list(zip(np.r_[0, breaks].tolist(), np.r_[breaks, len(keep)].tolist(), strict=True))
    in_place = ordered and len(runs) <= _MAX_RUNS_IN_PLACE

    def take(a: np.ndarray) -> np.ndarray:
        if not (in_place and a.flags.writeable):
            return a[keep]
        for lo, hi in runs:
            src = int(keep[lo])
            if src != lo:
                a[lo:hi] = a[src:src + hi - lo]  # 1-D, forward: numpy copies overlaps safely
        return a[:len(keep)]

    return take


def assemble(streams: list[Stream], mapping: Mapping, rate_hz: float | None, path: str,
             report: QualityReport) -> tuple[pd.DataFrame, int, float | None]:
    """Clean each stream's time, survey it into ``report`` and build the canonical frame.

    Returns ``(frame, t0_ns, rate_hz)``; ``rate_hz`` is None when a single stream is kept on
    its own timestamps (no resampling asked for).
    """
    cleaned: list[tuple[Stream, np.ndarray]] = []
    rates: list[float] = []  # median rate of each cleaned stream
    gaps_ns: list[tuple[int, int]] = []
    jumps_ns: list[tuple[int, int]] = []
    for s in streams:
        for name, col in s.columns.items():
            s.columns[name], invalid = invalid_to_nan(col)
            if invalid:
                report.invalid_values[name] = report.invalid_values.get(name, 0) + invalid
            empty = int(np.count_nonzero(np.isnan(s.columns[name]))) - invalid - \
                report.bad_cells.get(name, 0)
            report.empty_cells[name] = report.empty_cells.get(name, 0) + empty
        if s.count == 0:
            report.streams[s.name] = {"messages": 0, "rate_hz": 0.0}
            continue
        gap = min((mapping.gap_of(mapping.channels[c]) for c in s.columns), default=np.inf)
        fix = clean_time(s.time_ns, None, max_gap_s=min(gap, mapping.clock_jump_s),
                         clock_jump_s=mapping.clock_jump_s, path=path, field=s.time_field)
        report.duplicate_timestamps_removed += fix.duplicates
        report.non_monotonic_time += fix.backward
        if np.isfinite(gap):  # on-change topics (max_gap_s = inf) have no gaps
            gaps_ns += fix.gaps_ns
            jumps_ns += fix.jumps_ns
        if len(fix.keep) < len(s.time_ns) or fix.backward:
            take = _taker(fix.keep, ordered=fix.backward == 0)
            s.time_ns = take(s.time_ns)
            for c in s.columns:  # one column at a time: memory grows by one column at most
                s.columns[c] = take(s.columns[c])
        t = s.time_ns
        cleaned.append((s, t))
        period_ns = float(np.median(np.diff(t))) if len(t) > 1 else None  # t is increasing
        rates.append(float(f"{1e9 / period_ns:.6g}") if period_ns else 0.0)
        survey = drop_survey(t, clock_jump_s=mapping.clock_jump_s, period_ns=period_ns) \
            if np.isfinite(gap) else {"period_s": None, "regular": None, **UNSURVEYED}
        report.streams[s.name] = {"messages": s.count, "rate_hz": rates[-1], **survey,
                                  **({"time": s.time_from} if s.time_from else {})}
    if not cleaned:
        raise LogFormatError("no samples in the mapped channels", path=path)
    t0 = min(int(t[0]) for _, t in cleaned)
    report.gap_threshold_s = mapping.max_gap_s
    report.clock_jump_threshold_s = mapping.clock_jump_s
    report.gaps = _union(sorted(((a - t0) / 1e9, (b - t0) / 1e9) for a, b in gaps_ns))
    report.clock_jumps = sorted(((a - t0) / 1e9, d / 1e9) for a, d in jumps_ns)

    order = [c for c in CHANNELS if c in mapping.channels] + [
        c for c in mapping.channels if c not in CHANNELS
    ]
    if rate_hz is None and len(cleaned) == 1:
        s, t = cleaned.pop()
        s.time_ns = np.subtract(t, t0, out=t if t.flags.writeable else None)
        s.time_ns = t = s.time_ns / 1e9  # the int64 stamps are released
        data = _wrap({"t": t, **{c: s.columns.pop(c) for c in order if c in s.columns}},
                     mapping)
        return pd.DataFrame(data, copy=False), t0, None

    rate = rate_hz or float(f"{max(rates):.3g}")
    if not rate:
        raise LogFormatError("cannot infer a rate (one sample per topic): give --rate",
                             path=path)
    t_end = max(int(t[-1]) for _, t in cleaned) - t0
    n = int(np.floor(t_end / 1e9 * rate + 1e-9)) + 1
    total = sum(len(t) for _, t in cleaned)
    if n > 10 * total + 1_000_000:
        raise LogFormatError(
            f"a {t_end / 1e9:.6g} s time base at {rate:g} Hz needs {n} rows for {total} samples "
            f"(clock jump?): lower --rate or split the log",
            path=path,
            field="time",
        )
    grid = np.arange(n) / rate
    data = {"t": grid}
    for s, t in cleaned:
        ts = (t - t0) / 1e9
        j_all = np.searchsorted(ts, grid, side="right")
        shared: dict = {}
        for c, col in s.columns.items():
            ch = mapping.channels[c]
            data[c], lost = _resample(ts, col, grid, j_all, shared, hold=ch.kind == "command",
                                      angle=ch.angle, max_gap=mapping.gap_of(ch))
            report.gap_samples[c] = lost
    data = _wrap({k: data[k] for k in ["t", *order] if k in data}, mapping)
    return pd.DataFrame(data, copy=False), t0, rate


def _union(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Merge overlapping (start, end) intervals (the same gap seen on several topics)."""
    out: list[tuple[float, float]] = []
    for a, b in intervals:
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def _wrap(columns: dict[str, np.ndarray], mapping: Mapping) -> dict[str, np.ndarray]:
    """Angles wrapped to (-pi, pi] in place (no column-sized temporaries)."""
    for c, a in columns.items():
        if c in mapping.channels and mapping.channels[c].angle:
            if not a.flags.writeable:
                a = columns[c] = a.copy()
            wrap_angles_in_place(a)
    return columns
