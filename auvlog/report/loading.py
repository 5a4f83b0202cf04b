"""The report's input: a canonical log from a table, a raw log (ingested with the mapping
found beside it) or a frame, joined with a simulated log's truth; its gaps."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from auvlog.errors import LogFormatError
from auvlog.ingest.mavlink_reader import example_mapping, sniff_ardupilot
from auvlog.io import check_input
from auvlog.metrics import gap_threshold_s
from auvlog.table import read_table
from auvlog.vehicle import Vehicle


@dataclass
class LoadedLog:
    """A log in the canonical schema, with whatever ingest recorded about it."""

    frame: pd.DataFrame
    source: str
    metadata: dict[str, Any]
    quality: dict[str, Any] | None
    start_time_utc: str | None


MAPPING_SUFFIXES = (".map.toml", ".mapping.toml", "_mapping.toml", "-mapping.toml")


def find_mapping(path: Path) -> Path | None:
    """A mapping file beside ``path``: ``<stem>.map.toml`` (or .mapping.toml, _mapping.toml)."""
    for suf in MAPPING_SUFFIXES:
        cand = path.with_name(path.stem + suf)
        if cand.exists():
            return cand
    return None


def load_log(log: Any, *, mapping: str | Path | None = None,
             vehicle: Vehicle | None = None) -> LoadedLog:
    """A canonical log from a Parquet table, a raw CSV/MCAP/ArduPilot log (ingested with its
    mapping, found beside it if not given; an ArduPilot log without one gets the bundled
    ArduSub mapping), an ``IngestResult`` or a DataFrame with a ``t`` column."""
    if isinstance(log, pd.DataFrame):
        return LoadedLog(log, "<frame>", dict(log.attrs), log.attrs.get("quality"),
                         log.attrs.get("start_time_utc"))
    if hasattr(log, "frame") and hasattr(log, "quality"):
        q = log.quality.to_dict() if hasattr(log.quality, "to_dict") else log.quality
        start = getattr(log, "start_time_utc", None)
        meta = dict(getattr(log, "metadata", {}) or {})
        return LoadedLog(log.frame, str(meta.get("source", "<ingest>")), meta, q,
                         None if start is None else str(start))
    path = check_input(log, LogFormatError)  # a FIFO or a device would block the read
    with path.open("rb") as fh:
        head = fh.read(16)
    if head[:4] == b"PAR1":
        frame, meta = read_table(path)
        return LoadedLog(frame, path.name, meta, meta.get("quality"), meta.get("start_time_utc"))
    try:
        from auvlog.ingest import ingest
    except ImportError:  # pragma: no cover - ingest is part of the package
        raise LogFormatError("cannot read raw logs: auvlog.ingest is not available; give a "
                             "Parquet table", path=path) from None
    found = None if mapping else find_mapping(path)
    ardupilot = sniff_ardupilot(head)
    default = None
    if not mapping and found is None and ardupilot is not None:
        default = example_mapping(ardupilot)  # a Flight Review-like report needs no mapping
    res = ingest(path, mapping=mapping or found or default, vehicle=vehicle)
    start = res.start_time_utc.isoformat() if res.start_time_utc is not None else None
    frame, meta = res.frame, dict(res.metadata)
    if found is not None:
        meta["mapping_found"] = found.name
    if default is not None:
        meta["mapping_default"] = f"docs/examples/{default.name}"
    truth = path.with_name(path.stem + ".truth.parquet")
    if truth.exists():
        frame = with_truth(frame, read_table(truth)[0])
        meta["truth_file"] = truth.name
    return LoadedLog(frame, path.name, meta, res.quality.to_dict(), start)


TRUTH_PREFIXES = ("loss_true_", "F_", "d_true_", "X_act", "Y_act", "Z_act", "M_act", "N_act")


def with_truth(frame: pd.DataFrame, truth: pd.DataFrame, tol_s: float = 0.06) -> pd.DataFrame:
    """``frame`` with a simulated log's truth columns (loss_true_i, F_i, d_true_*) joined on
    the nearest time within ``tol_s`` (s); delivered X_act.. = commanded + d_true."""
    cols = [c for c in truth.columns if c.startswith(TRUTH_PREFIXES) and c not in frame]
    if not cols or "t" not in truth:
        return frame
    right = truth[["t", *cols]].astype(float).sort_values("t")
    out = pd.merge_asof(frame.sort_values("t"), right, on="t", direction="nearest",
                        tolerance=tol_s)
    for cmd, k in (("X", 1), ("Z", 3), ("M", 4), ("N", 5)):
        if f"{cmd}_act" not in out and f"d_true_{k}" in out and cmd in out:
            out[f"{cmd}_act"] = out[cmd] + out[f"d_true_{k}"]
    return out


def infer_gaps(frame: pd.DataFrame) -> list[tuple[float, float]]:
    """Gaps (s) in a time base: steps longer than :func:`~auvlog.metrics.gap_threshold_s`
    (5 x the median step and 1 s), the same steps the ITAE does not bridge."""
    t = frame["t"].to_numpy(dtype=float)
    t = t - t[0]
    if len(t) < 3:
        return []
    d = np.diff(t)
    return [(float(t[k]), float(t[k + 1])) for k in np.flatnonzero(d > gap_threshold_s(t))]


def nan_runs(frame: pd.DataFrame, channels: tuple[str, ...], min_s: float = 1.0) -> list[
        tuple[float, float]]:
    """Spans (s) where every present channel of ``channels`` is NaN for at least ``min_s``."""
    cols = [c for c in channels if c in frame]
    if not cols:
        return []
    t = frame["t"].to_numpy(dtype=float)
    t = t - t[0]
    bad = ~np.isfinite(frame[cols].to_numpy(dtype=float)).any(axis=1)
    out = []
    edges = np.flatnonzero(np.diff(np.r_[0, bad.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if t[b - 1] - t[a] >= min_s:
            out.append((float(t[a]), float(t[b - 1])))
    return out
