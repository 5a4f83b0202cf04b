"""CSV logs: one vectorized pyarrow read of the mapped columns, then unit conversion to SI."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pcsv

from auvlog.errors import LogFormatError, MappingError
from auvlog.ingest.mapping import EPOCH_NS_PER_UNIT, Mapping, header_mapping
from auvlog.ingest.quality import QualityReport
from auvlog.ingest.timebase import Stream
from auvlog.units import conversion

_HEAD_BYTES = 1 << 16
_OTHER_DELIMITERS = (",", ";", "\t", "|", " ")
_MAX_NS = 2.0**62  # |time| in ns beyond this (year 2116) is not a time


def parse_utc(text: str, *, path: str | None = None, field: str | None = None) -> int:
    """An ISO 8601 date-time (UTC if no zone given) -> int ns since the epoch."""
    try:
        ts = pd.Timestamp(text)
    except (ValueError, TypeError):
        raise MappingError(f"not an ISO 8601 time: {text!r}", path=path, field=field) from None
    if ts is pd.NaT:
        raise MappingError(f"not an ISO 8601 time: {text!r}", path=path, field=field)
    ts = ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")
    return int(ts.value)


def read_header(path: Path, encoding: str, delimiter: str) -> list[str]:
    """Column names of a CSV; a clear error for an empty, binary or mis-encoded file."""
    try:
        with path.open("rb") as f:
            head = f.read(_HEAD_BYTES)
    except FileNotFoundError:
        raise LogFormatError("file not found", path=path) from None
    except IsADirectoryError:
        raise LogFormatError("is a directory, not a CSV file", path=path) from None
    if not head.strip():
        raise LogFormatError("empty file", path=path)
    if encoding.lower().replace("-", "") in ("utf8", "ascii") and (
        head[:2] in (b"\xff\xfe", b"\xfe\xff") or b"\x00" in head
    ):
        raise LogFormatError(
            f"not {encoding} text (NUL bytes: binary or UTF-16?): set [csv] encoding",
            path=path, field="encoding",
        )
    try:
        text = head.decode(encoding, errors="strict")
    except UnicodeDecodeError as err:
        if err.start < len(head) - 8:  # not just a multi-byte character cut by the read size
            raise LogFormatError(
                f"not valid {encoding} text (byte {head[err.start]:#04x} at offset {err.start}): "
                f"set [csv] encoding",
                path=path, field="encoding",
            ) from None
        text = head[:err.start].decode(encoding)
    lines = text.lstrip("\ufeff").splitlines()
    if not lines or not lines[0].strip():
        raise LogFormatError("no header line", path=path)
    try:
        return [c.strip() for c in next(csv.reader([lines[0]], delimiter=delimiter))]
    except csv.Error as err:
        raise LogFormatError(f"unreadable header ({err})", path=path) from None


def _delimiter_hint(path: Path, mapping: Mapping, wanted: list[str]) -> str:
    """Suggest a delimiter if the header splits into the wanted columns with another one."""
    for d in _OTHER_DELIMITERS:
        if d == mapping.delimiter:
            continue
        try:
            cols = read_header(path, mapping.encoding, d)
        except LogFormatError:
            return ""
        if all(w in cols for w in wanted):
            return f"; wrong delimiter? the header splits on {d!r}: set [csv] delimiter = {d!r}"
    return ""


def _read_table(path: Path, mapping: Mapping, columns: list[str], types: dict) -> pa.Table:
    try:
        return pcsv.read_csv(
            path,
            read_options=pcsv.ReadOptions(encoding=mapping.encoding, block_size=1 << 22),
            parse_options=pcsv.ParseOptions(delimiter=mapping.delimiter),
            convert_options=pcsv.ConvertOptions(include_columns=columns, column_types=types,
                                                strings_can_be_null=True),
        )
    except pa.ArrowInvalid as err:
        msg = str(err).splitlines()[0]
        if "conversion error" in msg and "invalid UTF8" not in msg:
            raise
        raise LogFormatError(f"cannot parse: {msg}", path=path) from None


def _numbers(table: pa.Table, col: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Float values of a column (nulls -> NaN) and, if it was text, the mask of non-numbers."""
    arr = table[col]
    if pa.types.is_floating(arr.type) or pa.types.is_integer(arr.type):
        return arr.to_numpy().astype(float, copy=False), None
    values = pd.to_numeric(pd.Series(arr.to_numpy(zero_copy_only=False)), errors="coerce")
    bad = values.isna().to_numpy() & ~np.asarray(pc.is_null(arr))
    return values.to_numpy(dtype=float), bad


def _time_ns(table: pa.Table, mapping: Mapping, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(int64 ns, valid mask) of the time column."""
    col = mapping.time_column
    arr = table[col]
    where = f"time.column {col!r}"
    fmt = mapping.time_format
    if fmt == "iso8601":
        try:
            ts = pd.to_datetime(pd.Series(arr.to_numpy(zero_copy_only=False)), utc=True,
                                format="ISO8601")
        except (ValueError, TypeError) as err:
            raise LogFormatError(f"not ISO 8601 times: {err}", path=path, field=where) from None
        valid = ts.notna().to_numpy()
        return ts.to_numpy(dtype="datetime64[ns]").astype(np.int64), valid
    if pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type):
        raise LogFormatError(f"expected numbers for format {fmt!r}, found text "
                             f"(e.g. {arr.drop_null()[0].as_py()!r})", path=path, field=where)
    valid = ~np.asarray(pc.is_null(arr, nan_is_null=True))
    if fmt in EPOCH_NS_PER_UNIT:
        factor = EPOCH_NS_PER_UNIT[fmt]
    else:
        factor = conversion(mapping.time_unit, "s")[0] * 1e9
    as_float = arr.to_numpy(zero_copy_only=False).astype(float)
    out = valid & ~(np.abs(as_float * factor) < 9.2e18)  # int64 ns: 1970 +- 292 years
    if out.any():
        k = int(np.argmax(out))
        raise LogFormatError(f"row {k + 1}: time {float(as_float[k])!r} ({fmt}) is out of range (int64 "
                             "ns: within 292 years of 1970)", path=path, field=where)
    if pa.types.is_integer(arr.type) and float(factor).is_integer():
        ns = arr.fill_null(0).to_numpy().astype(np.int64) * int(factor)
    else:
        raw = arr.to_numpy(zero_copy_only=False).astype(float)
        with np.errstate(invalid="ignore", over="ignore"):
            valid &= np.abs(raw * factor) < _MAX_NS  # inf or beyond int64 ns: no time
        raw = np.where(valid, raw, 0.0)
        ref = float(raw[np.argmax(valid)])  # scale differences: epoch seconds * 1e9 loses ns
        ns = np.where(valid, np.round((raw - ref) * factor), 0).astype(np.int64) + round(
            ref * factor)
    return ns, valid


def read_csv_log(path: Path, mapping: Mapping | None, report: QualityReport) -> tuple[
        Stream, Mapping, bool]:
    """Read a CSV log into one :class:`Stream`; returns ``(stream, mapping, absolute_time)``."""
    enc, delim = (mapping.encoding, mapping.delimiter) if mapping else ("utf-8", ",")
    header = read_header(path, enc, delim)
    if mapping is None:
        mapping = header_mapping(header, str(path))
    if mapping.time_column is None:
        raise MappingError("a CSV mapping needs [time] column", path=mapping.path,
                           field="time.column")
    wanted = [mapping.time_column] + [c.column for c in mapping.channels.values() if c.column]
    for name, ch in mapping.channels.items():
        if ch.column is None:
            raise MappingError("a CSV mapping needs `column` (not `source`)", path=mapping.path,
                               field=f"channels.{name}.column")
    missing = [w for w in wanted if w not in header]
    if missing:
        field = "time.column" if missing[0] == mapping.time_column else next(
            f"channels.{n}.column" for n, c in mapping.channels.items() if c.column == missing[0]
        )
        shown = ", ".join(header[:12]) + (", ..." if len(header) > 12 else "")
        raise MappingError(
            f"column {missing[0]!r} not in the header (columns: {shown})"
            f"{_delimiter_hint(path, mapping, wanted)}",
            path=path, field=field,
        )
    chan_cols = {c.column: pa.float64() for c in mapping.channels.values()}
    types = {**chan_cols, **({mapping.time_column: pa.string()}
                             if mapping.time_format == "iso8601" else {})}
    columns = list(dict.fromkeys(wanted))
    try:
        table = _read_table(path, mapping, columns, types)
    except pa.ArrowInvalid:  # a cell that is not a number: read as text, count, keep NaN
        table = _read_table(path, mapping, columns,
                            {**types, **dict.fromkeys(chan_cols, pa.string())})
    if table.num_rows == 0:
        raise LogFormatError("no data rows after the header", path=path)
    report.rows_read = table.num_rows
    time_ns, valid = _time_ns(table, mapping, path)
    report.rows_without_time = int(np.count_nonzero(~valid))
    keep = slice(None) if valid.all() else valid  # a slice keeps views, no copies
    cols: dict[str, np.ndarray] = {}
    for name, ch in mapping.channels.items():
        a, b = ch.si_scale_offset
        raw, bad = _numbers(table, ch.column)  # type: ignore[arg-type]
        if bad is not None and bad[keep].any():
            report.bad_cells[name] = int(np.count_nonzero(bad[keep]))
        cols[name] = (raw * a + b if (a, b) != (1.0, 0.0) else raw)[keep]
    stream = Stream(path.name, time_ns[keep], cols, f"time.column {mapping.time_column!r}",
                    int(np.count_nonzero(valid)))
    return stream, mapping, mapping.time_format != "seconds"
