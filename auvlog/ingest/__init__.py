"""Ingest field logs (CSV with a mapping, MCAP with JSON or ROS 2 CDR messages, ArduPilot
DataFlash ``.BIN`` and MAVLink ``.tlog``) into one canonical table: SI units, time ``t`` in s
since the log start, plus a quality report.

>>> result = ingest("field1.csv", mapping="field1.map.toml")     # doctest: +SKIP
>>> result.frame.columns, result.quality.problems                 # doctest: +SKIP
"""

from __future__ import annotations

import csv
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from auvlog import __version__
from auvlog.errors import LogFormatError, MappingError
from auvlog.ingest.csv_reader import read_csv_log, read_header
from auvlog.ingest.mapping import Mapping, header_mapping, load_mapping
from auvlog.ingest.mavlink_reader import (
    DATAFLASH_MAGIC,
    ardupilot_info,
    read_ardupilot_log,
    sniff_ardupilot,
)
from auvlog.ingest.mcap_reader import Progress, mcap_info, read_mcap_log
from auvlog.ingest.quality import QualityReport, range_check
from auvlog.ingest.timebase import assemble
from auvlog.io import check_input
from auvlog.provenance import sha256
from auvlog.table import median_rate, read_metadata, write_table
from auvlog.utc import parse_utc, utc_iso
from auvlog.vehicle import Vehicle, load_vehicle

__all__ = ["IngestResult", "QualityReport", "info", "ingest", "ingest_to_parquet"]

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class IngestResult:
    """A canonical table: ``frame`` (SI, ``t`` in s), its start time, quality and metadata."""

    frame: pd.DataFrame
    start_time_utc: datetime | None
    quality: QualityReport
    metadata: dict[str, Any]
    units: dict[str, str]


def resolve_log(path: str | Path) -> Path:
    """The log file itself; a rosbag2 folder holding one ``.mcap`` resolves to that file."""
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*.mcap"))
        if len(found) != 1:
            raise LogFormatError(f"is a directory with {len(found)} .mcap files, expected a "
                                 f"log file or a bag folder with one", path=path)
        return found[0]
    return path


def sniff_format(path: Path) -> str:
    """``mcap``, ``parquet``, ``dataflash`` (ArduPilot ``.BIN``), ``tlog`` (MAVLink telemetry)
    or ``csv``, from the file's first bytes (and its suffix for a clear error)."""
    check_input(path, LogFormatError)  # a FIFO or a device would block or never end
    with path.open("rb") as f:
        head = f.read(4096)
    if head.startswith(MCAP_MAGIC[:5]):
        return "mcap"
    if head.startswith(b"PAR1"):
        return "parquet"
    ardupilot = sniff_ardupilot(head[:16])
    if ardupilot:
        return ardupilot
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        raise LogFormatError("not an MCAP file (bad magic bytes)" if head else "empty file",
                             path=path)
    if suffix == ".bin":
        if DATAFLASH_MAGIC in head:  # leading bytes before the first FMT: counted as corrupt
            return "dataflash"
        raise LogFormatError("not an ArduPilot DataFlash log (no FMT record at the start)"
                             if head else "empty file", path=path)
    if suffix == ".tlog":
        raise LogFormatError("not a MAVLink telemetry log (no 8-byte timestamp followed by a "
                             "MAVLink packet at the start)" if head else "empty file", path=path)
    return "csv"


def _vehicle(vehicle: Vehicle | str | Path | None) -> Vehicle:
    return vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle)


def ingest(
    log: str | Path,
    mapping: Mapping | str | Path | None = None,
    rate_hz: float | None = None,
    strict: bool = False,
    vehicle: Vehicle | str | Path | None = None,
    progress: Progress | None = None,
) -> IngestResult:
    """Read a CSV, MCAP or ArduPilot (``.BIN``, ``.tlog``) log into the canonical schema.

    ``mapping`` is a TOML mapping file (or a parsed :class:`Mapping`); without one, a CSV
    needs canonical headers (``u[m/s]``) and an MCAP canonical JSON field names; an ArduPilot
    log always needs one (``docs/examples/ardusub-*.map.toml``).
    ``rate_hz`` resamples onto a uniform time base (MCAP and ArduPilot default: the fastest
    mapped message; CSV default: its own timestamps). ``vehicle`` (default: the bundled AUV-R) sets the
    thruster speed limit of the range check. ``progress(done_bytes, total_bytes)`` is called
    on long reads. ``strict`` raises :class:`~auvlog.errors.QualityError` on any problem.
    """
    path = resolve_log(log)
    fmt = sniff_format(path)
    if fmt == "parquet":
        raise LogFormatError("already a Parquet table: use `auvlog info` or `auvlog export`",
                             path=path)
    if mapping is not None and not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    veh = _vehicle(vehicle)
    report = QualityReport(source=str(path))
    with ThreadPoolExecutor(1) as pool:  # hashing releases the GIL: overlap it with parsing
        digest = pool.submit(sha256, path)
        frame, t0, rate_used, mapping, absolute = _read(path, fmt, mapping, rate_hz, report,
                                                        progress)
        sha = digest.result()
    if absolute:
        start_ns: int | None = t0
    else:
        start_ns = parse_utc(mapping.start_utc) if mapping.start_utc else None
    report.out_of_range, report.range_limits = range_check(
        {c: frame[c].to_numpy() for c in frame.columns}, veh)
    report.enforce(strict, str(path))
    units = {"t": "s", **{c: mapping.channels[c].si_unit for c in frame.columns if c != "t"}}
    metadata = {
        "source": path.name,
        "source_format": fmt,
        "source_sha256": sha,
        "mapping": mapping.text or None,
        "mapping_path": mapping.path,
        "mapping_resolved": {
            n: {"column": c.column, "source": c.source, "unit": c.unit, "scale": c.scale,
                "offset": c.offset, "sign": c.sign, "max_gap_s": mapping.gap_of(c)}
            for n, c in mapping.channels.items()
        },
        "start_time_utc": None if start_ns is None else utc_iso(start_ns),
        "rate_hz": rate_used,
        "vehicle": veh.name,
        "auvlog_version": __version__,
        "quality": report.to_dict(),
    }
    start = None if start_ns is None else datetime.fromtimestamp(start_ns / 1e9, tz=UTC)
    return IngestResult(frame, start, report, metadata, units)


def _read(path: Path, fmt: str, mapping: Mapping | None, rate_hz: float | None,
          report: QualityReport, progress: Progress | None):
    stream_info: dict[str, dict] = {}
    if mapping is not None and fmt not in ("dataflash", "tlog"):
        for name, ch in mapping.channels.items():
            if not ch.unit:  # left out for an extra: only a log that declares units fills it
                raise MappingError("an extra column needs a `unit`", path=mapping.path,
                                   field=f"extra.{name}.unit")
    if fmt == "mcap":
        streams, mapping, cut = read_mcap_log(path, mapping, progress)
        report.count_cut(cut)
        report.rows_read = sum(s.count for s in streams)
        absolute = True
    elif fmt in ("dataflash", "tlog"):
        streams, mapping, absolute, stream_info = read_ardupilot_log(path, fmt, mapping, report,
                                                                      progress)
    else:
        stream, mapping, absolute = read_csv_log(path, mapping, report)
        streams = [stream]
    rate = rate_hz if rate_hz is not None else mapping.rate_hz
    if rate is not None and not (np.isfinite(rate) and rate > 0):
        raise LogFormatError(f"rate must be a positive number of Hz, got {rate!r}", path=path,
                             field="rate_hz")
    frame, t0, rate_used = assemble(streams, mapping, rate, str(path), report)
    for name, extra in stream_info.items():  # e.g. the tlog sender used, declared units
        report.streams.setdefault(name, {}).update(extra)
    return frame, t0, rate_used, mapping, absolute


def ingest_to_parquet(log: str | Path, out: str | Path, **kwargs: Any) -> IngestResult:
    """:func:`ingest`, then write the table atomically to Parquet with units and metadata."""
    result = ingest(log, **kwargs)
    write_table(result.frame, out, units=result.units, metadata=result.metadata)
    return result


def _parquet_info(path: Path) -> dict[str, Any]:
    """From the Parquet footer (schema, row counts, column statistics), not the data; only a
    table without a recorded rate or statistics has the columns it needs read."""
    pf, meta = read_metadata(path)
    md = pf.metadata
    units = meta.get("units", {})
    names = pf.schema_arrow.names
    nulls = dict.fromkeys(names, 0)
    t_lo, t_hi = np.inf, -np.inf
    need: set[str] = set()
    for g in range(md.num_row_groups):
        rg = md.row_group(g)
        for k, name in enumerate(names):
            st = rg.column(k).statistics
            if st is None or not st.has_null_count or (
                    name == "t" and rg.num_rows and not st.has_min_max):
                need.add(name)
                continue
            nulls[name] += st.null_count
            if name == "t" and rg.num_rows:
                t_lo, t_hi = min(t_lo, st.min), max(t_hi, st.max)
    quality = meta.get("quality")
    streams = (quality or {}).get("streams") or {}
    rate = meta.get("rate_hz") or (next(iter(streams.values())).get("rate_hz")
                                   if len(streams) == 1 else None)
    if "t" in names and rate is None:
        need.add("t")
    if need:
        cols = pq.read_table(path, columns=sorted(need))
        for name in need:
            nulls[name] = cols[name].null_count
        if "t" in need:
            t = cols["t"].to_numpy(zero_copy_only=False).astype(float)
            t_lo, t_hi = (float(t.min()), float(t.max())) if len(t) else (np.inf, -np.inf)
            rate = rate if rate is not None else median_rate(t)
    return {
        "format": "parquet",
        "path": str(path),
        "rows": md.num_rows,
        "start_time_utc": meta.get("start_time_utc"),
        "duration_s": float(t_hi - t_lo) if t_hi >= t_lo else 0.0,
        "rate_hz": rate or 0.0,
        "source": meta.get("source"),
        "source_sha256": meta.get("source_sha256"),
        "auvlog_version": meta.get("auvlog_version"),
        "channels": [{"name": c, "unit": units.get(c, ""), "valid": md.num_rows - nulls[c],
                      "missing": nulls[c]} for c in names],
        "gaps": (quality or {}).get("gaps", []),
        "quality": quality,
    }


def _csv_info(path: Path) -> dict[str, Any]:
    header = read_header(path, "utf-8", ",")
    with path.open("rb") as f:
        first = [line for _, line in zip(range(6), f, strict=False)]
        rows = len(first) + sum(buf.count(b"\n") for buf in iter(lambda: f.read(1 << 20), b""))
    widths = [len(r) for r in csv.reader(b.decode("utf-8", "replace") for b in first[1:]) if r]
    if len(header) < 2 or not widths or any(w != len(header) for w in widths):
        what = (f"its first line has {len(header)} field" if len(header) < 2 else
                "no data rows" if not widths else
                f"rows of {sorted(set(widths))} fields under a header of {len(header)}")
        raise LogFormatError(f"not a CSV log ({what}); expected a header line and rows of "
                             "comma-separated values, an MCAP, ArduPilot or Parquet file",
                             path=path)
    try:
        channels = {n: c.unit for n, c in header_mapping(header, str(path)).channels.items()}
    except MappingError:  # a foreign header: no canonical channels to report
        channels = {}
    return {"format": "csv", "path": str(path), "bytes": path.stat().st_size,
            "columns": header, "rows": max(rows - 1, 0), "canonical_channels": channels}


def info(log: str | Path) -> dict[str, Any]:
    """Describe a log: MCAP topics, types, counts, rates and dropped messages (from the
    summary section when there is one); ArduPilot message types, counts, rates, drops, fields
    with units, firmware and corrupt records; Parquet channels with units, duration, start
    time, gaps and quality (from the footer); CSV columns and rows."""
    path = resolve_log(log)
    fmt = sniff_format(path)
    if fmt == "mcap":
        return mcap_info(path)
    if fmt in ("dataflash", "tlog"):
        return ardupilot_info(path, fmt)
    if fmt == "parquet":
        return _parquet_info(path)
    return _csv_info(path)
