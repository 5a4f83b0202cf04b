"""The quality report: what was wrong with a log, and what ingest did about it.

Nothing is dropped or repaired without a count here. ``strict`` turns any problem into a
:class:`~auvlog.errors.QualityError`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from auvlog.errors import LogFormatError, QualityError
from auvlog.schema import N_THRUSTERS

THETA_LIMIT_RAD = math.pi / 2
DROP_FACTOR = 1.5  # an interval of at least this many nominal periods has dropped samples
# |value| (SI) above this is not a measurement but inf, an overflow or a sentinel such as
# float32 max (3.4e38); it stays below epoch ns (1.7e18) so stamps kept as extras survive
INVALID_ABS = 1e20
UNSURVEYED = {"expected": None, "dropped": None, "drop_intervals": None}


@dataclass
class QualityReport:
    """Data-quality findings of one ingest. Times are s since the log start."""

    source: str = ""
    rows_read: int = 0
    rows_without_time: int = 0
    duplicate_timestamps_removed: int = 0
    non_monotonic_time: int = 0  # backward time steps, repaired by a stable sort
    empty_cells: dict[str, int] = field(default_factory=dict)
    bad_cells: dict[str, int] = field(default_factory=dict)  # not a number: kept as NaN
    invalid_values: dict[str, int] = field(default_factory=dict)  # inf, |x| > 1e20: NaN
    gap_threshold_s: float = 1.0
    gaps: list[tuple[float, float]] = field(default_factory=list)
    clock_jump_threshold_s: float = 60.0
    clock_jumps: list[tuple[float, float]] = field(default_factory=list)  # (t, step s)
    out_of_range: dict[str, int] = field(default_factory=dict)
    range_limits: dict[str, float] = field(default_factory=dict)
    gap_samples: dict[str, int] = field(default_factory=dict)  # left NaN on the time base
    streams: dict[str, dict[str, Any]] = field(default_factory=dict)  # per topic: count, rate
    bad_data: int = 0  # corrupt records: MAVLink BAD_DATA, unframed BIN bytes, a cut last one
    bad_data_detail: dict[str, int] = field(default_factory=dict)  # reason -> count
    unknown_messages: dict[str, int] = field(default_factory=dict)  # types not in the dialect
    # CSV header columns not read -> the canonical channel the name looks like (a problem:
    # "did you mean"), or None (a column the mapping leaves out)
    unused_columns: dict[str, str | None] = field(default_factory=dict)

    def count_cut(self, reason: str | None) -> None:
        """A log cut short (``reason`` says where; None: not cut): its cut record counts as
        one corrupt record, what was read before it is kept."""
        if reason:
            self.bad_data += 1
            self.bad_data_detail[reason] = 1

    @property
    def problems(self) -> list[str]:
        """One short phrase per problem found (empty when the log is clean)."""
        out = []
        if self.rows_without_time:
            out.append(f"{self.rows_without_time} rows without a time removed")
        if self.duplicate_timestamps_removed:
            out.append(f"{self.duplicate_timestamps_removed} duplicated timestamps removed")
        if self.non_monotonic_time:
            out.append(f"{self.non_monotonic_time} backward time steps (sorted)")
        empty = sum(self.empty_cells.values())
        if empty:
            out.append(f"{empty} empty cells")
        bad = sum(self.bad_cells.values())
        if bad:
            out.append(f"{bad} cells that are not numbers (kept as NaN)")
        invalid = sum(self.invalid_values.values())
        if invalid:
            out.append(f"{invalid} invalid values (inf or |x| > {INVALID_ABS:g}) set to missing")
        dropped = {k: s["dropped"] for k, s in self.streams.items() if s.get("dropped")}
        if dropped:
            worst = sorted(dropped, key=lambda k: -dropped[k])
            shown = ", ".join(f"{k} {dropped[k]}" for k in worst[:3]) + (
                ", ..." if len(worst) > 3 else "")
            out.append(f"{sum(dropped.values())} dropped samples (intervals >= "
                       f"{DROP_FACTOR:g} periods: {shown})")
        irregular = [k for k, s in self.streams.items() if s.get("regular") is False]
        if irregular:
            out.append(f"{len(irregular)} streams too irregular to count dropped samples "
                       f"({', '.join(irregular[:3])}{', ...' if len(irregular) > 3 else ''}; "
                       f"max_gap_s = inf if sent on change)")
        if self.gaps:
            out.append(f"{len(self.gaps)} gaps > {self.gap_threshold_s:g} s")
        if self.clock_jumps:
            out.append(f"{len(self.clock_jumps)} clock jumps > {self.clock_jump_threshold_s:g} s")
        cut = sum(1 for k in self.bad_data_detail if k.startswith("truncated"))
        if self.bad_data and self.bad_data == cut:
            out.append("the log is cut short: its last record is lost, what came before it "
                       "is read")
        elif self.bad_data:
            n = self.bad_data
            what = "BAD_DATA: CRC failures or unframed bytes" + (
                "; the last record cut short" if cut else "")
            out.append(f"{n} corrupt record{'' if n == 1 else 's'} ({what}), not decoded")
        unknown = sum(self.unknown_messages.values())
        if unknown:
            out.append(f"{unknown} messages of unknown types, not decoded")
        near = {c: s for c, s in self.unused_columns.items() if s}
        if near:
            shown = ", ".join(f"{c!r} (did you mean {s!r}?)" for c, s in list(near.items())[:3])
            out.append(f"{len(near)} columns not read that look like channels: {shown}"
                       f"{', ...' if len(near) > 3 else ''}")
        for name, n in self.out_of_range.items():
            if n:
                out.append(f"{n} values of {name} out of range (|{name}| > "
                           f"{self.range_limits.get(name, float('nan')):.4g})")
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (gaps as [start, end] lists)."""
        d = asdict(self)
        d["gaps"] = [list(g) for g in self.gaps]
        d["clock_jumps"] = [list(j) for j in self.clock_jumps]
        d["gap_count"] = len(self.gaps)
        d["problems"] = self.problems
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> QualityReport:
        """Inverse of :meth:`to_dict`."""
        names = {f for f in cls.__dataclass_fields__}
        kw = {k: v for k, v in d.items() if k in names}
        kw["gaps"] = [tuple(g) for g in kw.get("gaps", [])]
        kw["clock_jumps"] = [tuple(j) for j in kw.get("clock_jumps", [])]
        return cls(**kw)

    def enforce(self, strict: bool, path: str) -> None:
        """Raise :class:`QualityError` if ``strict`` and any problem was found."""
        if strict and self.problems:
            raise QualityError("; ".join(self.problems) + " (--strict)", path=path,
                               field="quality")


@dataclass
class TimeFix:
    """Result of :func:`clean_time`: the row order to keep and what was found."""

    keep: np.ndarray  # indices into the input, sorted by time, duplicates and NaT removed
    without_time: int
    duplicates: int
    backward: int
    gaps_ns: list[tuple[int, int]]
    jumps_ns: list[tuple[int, int]]


def clean_time(time_ns: np.ndarray, valid: np.ndarray | None, *, max_gap_s: float,
               clock_jump_s: float, path: str, field: str) -> TimeFix:
    """Sort, de-duplicate and survey one time column (int64 ns).

    A backward step longer than ``max_gap_s`` is not a jitter that sorting can repair: it
    raises :class:`LogFormatError` (time going backwards, e.g. a clock reset).
    """
    idx = np.arange(len(time_ns)) if valid is None else np.flatnonzero(valid)
    without = len(time_ns) - len(idx)
    t = time_ns if valid is None else time_ns[idx]
    if len(t) == 0:
        raise LogFormatError("no rows with a valid time", path=path, field=field)
    step = np.diff(t)
    back = np.flatnonzero(step < 0)
    if len(back):
        worst = back[np.argmin(step[back])]
        if -step[worst] > max_gap_s * 1e9:
            raise LogFormatError(
                f"time goes backwards by {-step[worst] / 1e9:.6g} s at row {idx[worst + 1] + 1} "
                f"(clock reset?): split the log there",
                path=path,
                field=field,
            )
        order = np.argsort(t, kind="stable")
        idx, t = idx[order], t[order]
        step = np.diff(t)
    dup = np.flatnonzero(step == 0) + 1
    if len(dup):
        mask = np.ones(len(t), dtype=bool)
        mask[dup] = False
        idx, t = idx[mask], t[mask]
        step = step[step != 0]
    big = np.flatnonzero(step > max_gap_s * 1e9)
    gaps, jumps = [], []
    for k in big:
        if step[k] > clock_jump_s * 1e9:
            jumps.append((int(t[k]), int(step[k])))
        else:
            gaps.append((int(t[k]), int(t[k + 1])))
    return TimeFix(idx, without, len(dup), len(back), gaps, jumps)


def drop_survey(time_ns: np.ndarray, *, clock_jump_s: float,
                period_ns: float | None = None) -> dict[str, Any]:
    """Nominal period, expected and dropped samples of one stream (sorted, unique int64 ns).

    The nominal period P is the median interval (``period_ns``, if the caller has it). An
    interval dt >= 1.5 P (and not a clock jump, longer than ``clock_jump_s``) lost
    round(dt / P) - 1 samples; ``expected`` is the samples received plus those dropped. A
    stream is ``regular`` if at least half its intervals lie within 0.5 P .. 1.5 P and it
    dropped no more samples than it has; an irregular one (bursts, events, a link that lost
    most of it) gets no counts (None).
    """
    n = len(time_ns)
    if n < 2:
        return {"period_s": None, "regular": True, "expected": n, "dropped": 0,
                "drop_intervals": 0}
    step = np.diff(time_ns)
    period = float(np.median(step)) if period_ns is None else period_ns
    late = step >= DROP_FACTOR * period
    long = step[late & (step <= clock_jump_s * 1e9)]
    dropped = int(np.sum(np.floor(long / period + 0.5) - 1))
    in_band = np.count_nonzero(~late & (step >= 0.5 * period))
    if 2 * in_band < len(step) or dropped > n:
        return {"period_s": period / 1e9, "regular": False, **UNSURVEYED}
    return {"period_s": period / 1e9, "regular": True, "expected": n + dropped,
            "dropped": dropped, "drop_intervals": len(long)}


def invalid_to_nan(values: np.ndarray) -> tuple[np.ndarray, int]:
    """``values`` with inf and |x| > :data:`INVALID_ABS` set to NaN (in place if writeable),
    and how many were."""
    if not len(values) or (np.fmax.reduce(values) <= INVALID_ABS
                           and np.fmin.reduce(values) >= -INVALID_ABS):
        return values, 0  # two passes without temporaries: the common case
    with np.errstate(invalid="ignore"):
        bad = np.abs(values) > INVALID_ABS
    n = int(np.count_nonzero(bad))
    if not n:  # all NaN
        return values, 0
    if not values.flags.writeable:
        values = values.copy()
    values[bad] = np.nan
    return values, n


def speed_limits(vehicle: Any) -> dict[str, float]:
    """|n_i| limit, rev/s, per thruster: sqrt(max_thrust_N / C_n)."""
    th = vehicle.thrusters
    return {
        f"n_{i + 1}": math.sqrt(th.max_thrust_N[i] / th.C_n[i]) for i in range(N_THRUSTERS)
    }


def range_check(columns: dict[str, np.ndarray], vehicle: Any) -> tuple[dict[str, int],
                                                                       dict[str, float]]:
    """Count values outside physical ranges: |theta| > 90 deg, |n_i| above the vehicle limit."""
    limits = {"theta": THETA_LIMIT_RAD, **speed_limits(vehicle)}
    counts = {}
    for name, lim in limits.items():
        if name in columns:
            with np.errstate(invalid="ignore"):
                counts[name] = int(np.count_nonzero(np.abs(columns[name]) > lim * (1 + 1e-9)))
    return counts, {k: v for k, v in limits.items() if k in counts}
