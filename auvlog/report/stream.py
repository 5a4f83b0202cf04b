"""The report's whole-log numbers, accumulated a chunk of rows at a time.

A log in memory is one chunk; a long Parquet log is streamed row group by row group
(:func:`stream_log`: the observer replay and the smoother of
:func:`auvlog.replay.replay_file`, nothing written). Either way the report's numbers read
every row (ITAE, loss medians, slopes, distance, the misalignment fit's blocks); only its
figures read the display frames, every ``every``-th row ("figures decimated for display,
never the numerics"). Memory: the loss estimates until reduced, the fit's blocks and the
display frames while the log streams; the few
columns read whole afterwards (:data:`FULL_COLUMNS`).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from auvlog.fit.misalignment import D_COLS, FIT_COLUMNS
from auvlog.replay import ReplayResult, replay_file
from auvlog.report.figures import FORCE_ROWS, plottable
from auvlog.sim.rerun import TRACKING_COLUMNS
from auvlog.sim.scenario import INITIAL
from auvlog.table import TableError, iter_row_groups, read_columns

LOSS = re.compile(r"loss_([A-Za-z]+)_([1-9])")
"""A thrust-loss estimate column (loss_hat_i, loss_smooth_i, ...; not the truth loss_true_i)."""
BAND = re.compile(r"loss_smooth_std_[1-9]")
"""The smoother's loss std column (the loss table's typical band)."""
FULL_COLUMNS = TRACKING_COLUMNS
"""Log columns a streamed report reads whole (:func:`read_full`): t and the tracked channels
with their set-points (ITAE per segment, gaps, depth range, mean speed, the scenario)."""

DISPLAY_ROWS = 50_000
"""Rows of a streamed log's display frames (the figures thin them further)."""

FORCE_PAIRS = tuple((cmd, dh) for cmd, dh, _, _ in FORCE_ROWS)
"""(command, TD-observer error estimate): the misalignment figure's slopes."""


class LogNumbers:
    """Whole-log numbers of the report, merged chunk by chunk (:meth:`add`).

    Every row of the estimates' loss columns (:data:`LOSS`) and the smoother's band
    (:data:`BAND`) is kept until :meth:`finish` turns it into ``loss`` (the loss table's
    median and 95th percentile), and the losses' least-squares slopes against |T_pd_i| are
    summed. ``spans``: row spans [a, b) of the
    log (:func:`~auvlog.fit.misalignment.motion_blocks`) whose
    :data:`~auvlog.fit.misalignment.FIT_COLUMNS` and d_hat are kept for the misalignment
    fit. ``every``: the stride of the display frames.
    """

    def __init__(self, every: int = 1, spans: list[tuple[int, int]] | None = None) -> None:
        self.every, self.spans = every, spans or []
        self.rows = 0
        self.present: set[str] = set()
        self.first: dict[str, float | None] = {}
        self.sums: dict[tuple[str, str], list[float]] = {}
        self.path_xy = 0.0
        self.abs_u = 0.0
        self.last: pd.DataFrame | None = None  # the previous chunk's last row
        self._loss: dict[str, list[np.ndarray]] = {}
        self.loss: dict[str, tuple[float, float] | None] = {}
        self._shown: list[pd.DataFrame] = []
        self._shown_est: list[pd.DataFrame] = []
        self._fit: list[tuple[pd.DataFrame, pd.DataFrame | None]] = []

    def add(self, part: pd.DataFrame, est: pd.DataFrame | None) -> None:
        """The next ``len(part)`` rows of the log and their estimates (None: none)."""
        r0, n = self.rows, len(part)
        for c in part.columns:
            x = part[c].to_numpy(dtype=float)
            if c not in self.present and np.isfinite(x).any():
                self.present.add(c)
            if c in INITIAL and self.first.get(c) is None:
                ok = np.flatnonzero(np.isfinite(x))
                self.first[c] = float(x[ok[0]]) if len(ok) else None
        self._distance(part)  # sets self.last
        if est is not None:
            for c in est.columns:
                if ((m := LOSS.fullmatch(c)) and m.group(1) != "true") or BAND.fullmatch(c):
                    self._loss.setdefault(c, []).append(np.array(est[c], dtype=float))
                if m and m.group(1) != "true":
                    self._sum(est, c, part, f"T_pd_{m.group(2)}", loss=True)
            for cmd, d in FORCE_PAIRS:
                self._sum(est, d, part, cmd, loss=False)
        # copies (a view would hold the whole row group), none for a log shown whole
        shown = slice((-r0) % self.every, None, self.every)
        self._shown.append(part if self.every == 1 else part.iloc[shown].copy())
        if est is not None:
            self._shown_est.append(est if self.every == 1 else est.iloc[shown].copy())
        for a, b in self.spans:
            a, b = max(a - r0, 0), min(b - r0, n)
            if a < b:
                # copies: a view would hold the row group's whole block
                self._fit.append((part.iloc[a:b][[c for c in FIT_COLUMNS if c in part]].copy(),
                                  None if est is None else est.iloc[a:b][
                                      [c for c in D_COLS if c in est]].copy()))
        self.rows += n

    def _sum(self, est: pd.DataFrame, y_col: str, part: pd.DataFrame, x_col: str, *,
             loss: bool) -> None:
        """Sums of a slope (:meth:`slope`): of y |x| for a loss, else of y x over the samples
        a figure draws (:func:`~auvlog.report.figures.plottable`)."""
        if y_col not in est or x_col not in part:
            return
        y, x = est[y_col].to_numpy(dtype=float), part[x_col].to_numpy(dtype=float)
        if not loss:
            y, x = plottable(y), plottable(x)
        ok = np.isfinite(y) & np.isfinite(x)
        acc = self.sums.setdefault((y_col, x_col), [0.0, 0.0, 0.0])
        acc[0] += float(np.sum(y[ok] * (np.abs(x[ok]) if loss else x[ok])))
        acc[1] += float(np.sum(x[ok] ** 2))
        acc[2] += float(ok.sum())

    def _distance(self, part: pd.DataFrame) -> None:
        part = part[[c for c in ("t", "x", "y", "u") if c in part]]
        both = part if self.last is None else pd.concat([self.last, part])
        if "x" in both and "y" in both:
            xy = both[["x", "y"]].to_numpy(dtype=float)
            self.path_xy += float(np.nansum(np.hypot(*np.diff(xy, axis=0).T)))
        if "u" in both:
            t, u = both["t"].to_numpy(dtype=float), both["u"].to_numpy(dtype=float)
            ok = np.isfinite(u[:-1]) & np.isfinite(u[1:])
            self.abs_u += float(np.sum(0.5 * np.abs(u[:-1][ok] + u[1:][ok]) * np.diff(t)[ok]))
        self.last = part.iloc[-1:]

    def finish(self) -> None:
        """After the last chunk: the median and 95th percentile of each loss and band column
        (None: no finite value); its rows are dropped."""
        for c, parts in self._loss.items():
            y = parts[0] if len(parts) == 1 else np.concatenate(parts)
            self.loss[c] = ((float(np.nanmedian(y)), float(np.nanpercentile(y, 95)))
                            if np.isfinite(y).any() else None)
        self._loss.clear()

    # ------------------------------------------------------------------ results
    def has(self, col: str) -> bool:
        """``col`` is in the log with at least one finite value."""
        return col in self.present

    def distance(self) -> tuple[float | None, str]:
        """Distance travelled (m) and how it was measured (None, "": no x, y nor u)."""
        if self.has("x") and self.has("y"):
            return self.path_xy, "path length of x, y"
        if self.has("u"):
            return self.abs_u, "integral of |u|"
        return None, ""

    def slope(self, y_col: str, x_col: str, min_rows: int) -> float | None:
        """Least-squares slope through the origin, sum(y x) / sum(x^2) (sum(y |x|) for the
        loss), over the rows where both are finite; None under ``min_rows`` rows."""
        sxy, sxx, k = self.sums.get((y_col, x_col), (0.0, 0.0, 0.0))
        return sxy / sxx if k > min_rows and sxx > 0 else None

    def shown(self) -> tuple[pd.DataFrame, pd.DataFrame | None]:
        """The display frames of the log and of the estimates (every ``every``-th row)."""
        log = self._shown[0] if len(self._shown) == 1 else pd.concat(self._shown,
                                                                    ignore_index=True)
        est = (None if not self._shown_est else self._shown_est[0] if len(self._shown_est) == 1
               else pd.concat(self._shown_est, ignore_index=True))
        return log, est

    def fit_rows(self) -> tuple[pd.DataFrame, pd.DataFrame | None]:
        """The rows of ``spans`` (one after the other) the misalignment fit reads."""
        log = pd.concat([p for p, _ in self._fit], ignore_index=True)
        ests = [e for _, e in self._fit if e is not None]
        return log, (pd.concat(ests, ignore_index=True) if len(ests) == len(self._fit)
                     else None)


def long_parquet(log: Any, min_rows: int) -> Path | None:
    """``log`` if it is the path of a Parquet file with more than ``min_rows`` rows (the
    report streams it), else None."""
    if not isinstance(log, str | Path):
        return None
    path = Path(log)
    if not path.is_file():  # a FIFO would block the read below: the in-memory path says so
        return None
    try:
        with path.open("rb") as fh:
            if fh.read(4) != b"PAR1":
                return None
        rows = pq.read_metadata(path).num_rows
    except (OSError, pa.ArrowException):
        return None  # the in-memory path says what is wrong with it
    return path if rows > min_rows else None


def stream_log(pf: pq.ParquetFile, path: Path, numbers: LogNumbers,
               replay: dict[str, Any] | None = None) -> ReplayResult | None:
    """Feed every row group of ``pf`` and its estimates to ``numbers``: those of the observer
    replay :func:`~auvlog.replay.replay_file` with the arguments ``replay`` (nothing
    written; the result's ``frame`` is empty), else the log's own columns (its on-board
    estimates, if any)."""
    columns = pf.schema_arrow.names
    if replay is None:
        for part in iter_row_groups(pf, path, columns):
            numbers.add(part, part)
        numbers.finish()
        return None
    k = 0

    def each(part: pd.DataFrame, est: pd.DataFrame) -> None:
        nonlocal k
        rest = [c for c in columns if c not in part]
        try:
            more = pf.read_row_group(k, columns=rest).to_pandas()
        except (pa.ArrowException, OSError, ValueError) as err:
            raise TableError(f"not a readable Parquet file ({err})", path=path) from None
        k += 1
        numbers.add(pd.concat([part, more], axis=1)[columns], est)

    res = replay_file(path, out=None, each=each, **replay)
    numbers.finish()
    res.frame = res.frame.iloc[:0]  # t and segment of every row: not used
    release_memory()
    return res


def read_full(pf: pq.ParquetFile, path: Path) -> pd.DataFrame:
    """Every row of the log's :data:`FULL_COLUMNS` (its times were checked as they
    streamed)."""
    return read_columns(pf, path, [c for c in FULL_COLUMNS if c in pf.schema_arrow.names])


def release_memory() -> None:
    """Hand the memory freed by Arrow and by the C heap back to the system (glibc keeps
    freed blocks of the heap for reuse: the next phase's peak would stack on them)."""
    pa.default_memory_pool().release_unused()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)


def display_every(rows: int) -> int:
    """Stride of the display frames of a log of ``rows`` rows."""
    return max(1, math.ceil(rows / DISPLAY_ROWS))
