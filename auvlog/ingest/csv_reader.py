"""CSV logs: the file is read in pieces of whole lines (pyarrow's CSV reader on each, only
the mapped columns), each converted to SI straight into the output arrays: memory stays flat
(the output plus one piece) and nothing is copied twice."""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pcsv

from auvlog.errors import LogFormatError, MappingError
from auvlog.ingest.mapping import EPOCH_NS_PER_UNIT, UTC_COLUMN, Mapping, header_mapping, near_channel
from auvlog.ingest.quality import QualityReport
from auvlog.ingest.timebase import Stream
from auvlog.units import conversion

_HEAD_BYTES = 1 << 16
_OTHER_DELIMITERS = (",", ";", "\t", "|", " ")
PIECE_BYTES = 1 << 24  # about 16 MB of the file per pyarrow read
_WIDTH = re.compile(r"Expected (\d+) columns, got (\d+)")
_MAX_NS = 2.0**62  # |time| in ns beyond this (year 2116) is not a time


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


def _ascii_compatible(encoding: str) -> bool:
    """True if the encoding writes newlines and delimiters as ASCII bytes (utf-8, latin-1,
    cp1252, ...; not utf-16): such a file can be cut into pieces at b"\\n"."""
    try:
        return "\n,;\t| ".encode(encoding) == b"\n,;\t| "
    except LookupError:
        return False


def _pieces(path: Path, encoding: str) -> Iterator[tuple[int, pa.Buffer | Path]]:
    """The file in pieces of whole lines of about :data:`PIECE_BYTES` (the first one with
    the header), each with its byte offset, or the path itself for an encoding that cannot be
    cut at newline bytes."""
    if not _ascii_compatible(encoding):
        yield 0, path
        return
    size = PIECE_BYTES
    with path.open("rb") as f:
        while True:
            start = f.tell()
            buf = f.read(size)
            if not buf:
                return
            cut = len(buf)
            if cut == size:  # not the end of the file: stop after the last whole line
                cut = buf.rfind(b"\n") + 1
                if cut == 0:  # one line longer than a piece
                    size *= 2
                    f.seek(start)
                    continue
                f.seek(start + cut)
            yield start, pa.py_buffer(memoryview(buf)[:cut])


def _read_table(source: pa.Buffer | Path, mapping: Mapping, columns: list[str], types: dict,
                names: list[str] | None, path: Path) -> pa.Table:
    """One piece (``names``: the header's column names, for pieces after the first)."""
    try:
        return pcsv.read_csv(
            pa.BufferReader(source) if isinstance(source, pa.Buffer) else source,
            read_options=pcsv.ReadOptions(encoding=mapping.encoding, block_size=1 << 22,
                                          column_names=names),
            parse_options=pcsv.ParseOptions(delimiter=mapping.delimiter),
            convert_options=pcsv.ConvertOptions(include_columns=columns, column_types=types,
                                                strings_can_be_null=True),
        )
    except pa.ArrowInvalid as err:
        msg = str(err).splitlines()[0]
        if "conversion error" in msg and "invalid UTF8" not in msg:
            raise
        width = _WIDTH.search(msg)
        if width:
            raise _RowWidthError(int(width[1]), msg) from None
        raise LogFormatError(f"cannot parse: {msg}", path=path) from None


class _RowWidthError(Exception):
    """pyarrow found a row with another number of fields than the header (``expected``)."""

    def __init__(self, expected: int, message: str) -> None:
        super().__init__(message)
        self.expected = expected


def _parse(piece: pa.Buffer | Path, mapping: Mapping, columns: list[str], types: dict,
           text: dict, names: list[str] | None, header: list[str], path: Path) -> pa.Table:
    """One piece; a time column of fractional epoch stamps is read as float (``types`` is
    updated), a piece with a cell that is not a number as text (counted, NaN)."""
    try:
        return _read_table(piece, mapping, columns, types, names, path)
    except pa.ArrowInvalid as err:
        failed = re.search(r"column #(\d+)", str(err))
        k = int(failed[1]) if failed else -1
        if 0 <= k < len(header) and header[k] == mapping.time_column and (
                types[mapping.time_column] == pa.int64()):
            types[mapping.time_column] = pa.float64()  # fractional epoch stamps
        try:
            return _read_table(piece, mapping, columns, types, names, path)
        except pa.ArrowInvalid:  # a cell that is not a number: read as text, count, NaN
            return _read_table(piece, mapping, columns, text, names, path)


def _lines_before(path: Path, offset: int) -> int:
    """Newlines in the file's first ``offset`` bytes."""
    n = 0
    with path.open("rb") as f:
        while offset > 0:
            buf = f.read(min(offset, 1 << 20))
            if not buf:
                break
            n += buf.count(b"\n")
            offset -= len(buf)
    return n


def _cut_last_line(piece: pa.Buffer, offset: int, width: int, mapping: Mapping
                   ) -> tuple[pa.Buffer, int, int] | None:
    """``(piece without it, its line in the piece (0-based), its fields)`` if the piece's last
    line (the file's) has fewer than ``width`` fields: written up to a power loss."""
    data = memoryview(piece)
    body = bytes(data).rstrip(b"\r\n")
    start = body.rfind(b"\n") + 1
    if start == 0 and offset == 0:  # the header
        return None
    line = body[start:].decode(mapping.encoding, errors="replace")
    try:
        fields = len(next(csv.reader([line], delimiter=mapping.delimiter), []))
    except csv.Error:  # a field beyond the csv module's limit: not a short line
        return None
    if fields >= width:
        return None
    return pa.py_buffer(data[:start]), body.count(b"\n", 0, start), fields


def _row_error(piece: pa.Buffer | Path, offset: int, err: _RowWidthError, mapping: Mapping,
               path: Path) -> LogFormatError:
    """The error naming the first line of the piece with another number of fields."""
    data = piece.read_bytes() if isinstance(piece, Path) else bytes(memoryview(piece))
    rows = csv.reader(io.StringIO(data.decode(mapping.encoding, errors="replace"), newline=""),
                      delimiter=mapping.delimiter)
    try:
        for row in rows:
            if row and len(row) != err.expected:
                line = _lines_before(path, offset) + rows.line_num
                return LogFormatError(f"expected {err.expected} fields, got {len(row)}",
                                      path=path, field=f"line {line}")
    except csv.Error:
        pass
    return LogFormatError(f"cannot parse: {err}", path=path)


def _numbers(arr: pa.ChunkedArray) -> tuple[np.ndarray, np.ndarray]:
    """Float values of a column read as text (nulls and non-numbers -> NaN) and the mask of
    the cells that are not numbers."""
    values = pd.to_numeric(pd.Series(arr.to_numpy(zero_copy_only=False)), errors="coerce")
    bad = values.isna().to_numpy() & ~np.asarray(pc.is_null(arr))
    return values.to_numpy(dtype=float), bad


def _text_to_number(arr: pa.ChunkedArray, fmt: str, path: Path, where: str) -> pa.ChunkedArray:
    """A time column read as text (beside a bad cell elsewhere) as int64 or float64."""
    for typ in (pa.int64(), pa.float64()):
        try:
            return pc.cast(arr, typ)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            continue
    values = arr.drop_null().to_numpy(zero_copy_only=False)
    bad = values[pd.to_numeric(pd.Series(values), errors="coerce").isna().to_numpy()]
    raise LogFormatError(f"expected numbers for format {fmt!r}, found text "
                         f"(e.g. {bad[0] if len(bad) else values[0]!r})", path=path, field=where)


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
        arr = _text_to_number(arr, fmt, path, where)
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


class _Columns:
    """The time (int64 ns) and the channels (float64 SI) filled piece by piece into arrays
    allocated once (grown, one column at a time, if the row estimate was short)."""

    def __init__(self, names: list[str], rows: int) -> None:
        self.n, self.cap = 0, rows
        self.time = np.empty(rows, np.int64)
        self.cols = {k: np.empty(rows) for k in names}

    def take(self, m: int) -> slice:
        """The next ``m`` rows."""
        if self.n + m > self.cap:
            self.cap = max(2 * self.cap, self.n + m)
            self.time = _grown(self.time, self.n, self.cap)
            for k in self.cols:
                self.cols[k] = _grown(self.cols[k], self.n, self.cap)
        self.n += m
        return slice(self.n - m, self.n)


def _grown(a: np.ndarray, n: int, cap: int) -> np.ndarray:
    out = np.empty(cap, a.dtype)
    out[:n] = a[:n]
    return out


def _fill(out: np.ndarray, arr: pa.ChunkedArray, a: float, b: float,
          rows: np.ndarray | None) -> np.ndarray | None:
    """Write ``arr * a + b`` (SI) into ``out``, only the ``rows`` (a mask) if given; returns
    the mask of cells that are not numbers if ``arr`` was read as text."""
    if pa.types.is_floating(arr.type) or pa.types.is_integer(arr.type):
        if rows is None:  # chunk by chunk, straight from the Arrow buffers
            i = 0
            for chunk in arr.chunks:
                src = chunk.to_numpy(zero_copy_only=False)
                dst = out[i:i + len(src)]
                if (a, b) == (1.0, 0.0):
                    dst[:] = src
                else:
                    np.multiply(src, a, out=dst)
                    if b:
                        dst += b
                i += len(src)
            return None
        values, bad = arr.to_numpy(zero_copy_only=False).astype(float), None
    else:
        values, bad = _numbers(arr)
    if rows is not None:
        values = values[rows]
    np.multiply(values, a, out=out)
    if b:
        out += b
    return bad


class _UtcOffset:
    """``time_utc - t`` (int64 ns) over a canonical CSV's rows: its start, if they agree."""

    TOLERANCE_NS = 1_000_000  # t is written with 10 digits, time_utc to the microsecond

    def __init__(self) -> None:
        self.lo = (2**63, 0)  # (least time_utc - t, its row)
        self.hi = (-(2**63), 0)  # (greatest, its row)
        self.first: tuple[int, int] | None = None  # (t, time_utc - t) of the earliest t

    def add(self, arr: pa.ChunkedArray, time_ns: np.ndarray, valid: np.ndarray, first_row: int,
            path: Path) -> None:
        """One piece's ``time_utc`` cells (empty ones are skipped) beside its times."""
        cells = pd.Series(arr.to_numpy(zero_copy_only=False))
        ts = pd.to_datetime(cells, utc=True, format="ISO8601", errors="coerce")
        bad = ts.isna().to_numpy() & cells.notna().to_numpy()
        if bad.any():
            k = int(np.argmax(bad))
            raise LogFormatError(f"row {first_row + k + 1}: not an ISO 8601 time: "
                                 f"{cells.iloc[k]!r}", path=path, field=UTC_COLUMN)
        both = np.flatnonzero(valid & ts.notna().to_numpy())
        if not len(both):
            return
        d = ts.to_numpy(dtype="datetime64[ns]").astype(np.int64)[both] - time_ns[both]
        lo, hi, early = int(np.argmin(d)), int(np.argmax(d)), int(np.argmin(time_ns[both]))
        self.lo = min(self.lo, (int(d[lo]), first_row + int(both[lo]) + 1))
        self.hi = max(self.hi, (int(d[hi]), first_row + int(both[hi]) + 1))
        if self.first is None or time_ns[both[early]] < self.first[0]:
            self.first = (int(time_ns[both[early]]), int(d[early]))

    def offset(self, path: Path) -> int | None:
        """``time_utc - t`` at the earliest ``t`` (None without cells); an error if the rows
        disagree by more than :attr:`TOLERANCE_NS`."""
        if self.hi[0] - self.lo[0] > self.TOLERANCE_NS:
            raise LogFormatError(
                f"rows {self.lo[1]} and {self.hi[1]} disagree with t by "
                f"{(self.hi[0] - self.lo[0]) / 1e9:.6g} s: expected time_utc = start + t "
                f"(remove the column to ingest without a start)", path=path, field=UTC_COLUMN)
        return None if self.first is None else self.first[1]


def read_csv_log(path: Path, mapping: Mapping | None, report: QualityReport) -> tuple[
        Stream, Mapping, bool]:
    """Read a CSV log into one :class:`Stream`; returns ``(stream, mapping, absolute_time)``.

    A last line with fewer fields than the header (the logger lost power) is dropped and
    counted as one corrupt record; a canonical CSV's ``time_utc`` gives its start."""
    enc, delim = (mapping.encoding, mapping.delimiter) if mapping else ("utf-8", ",")
    header = read_header(path, enc, delim)
    canonical = mapping is None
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
    time_type = {"iso8601": pa.string(), "seconds": pa.float64(), "epoch_s": pa.float64()}.get(
        mapping.time_format, pa.int64())
    types = {**chan_cols, mapping.time_column: time_type}
    utc = _UtcOffset() if canonical and UTC_COLUMN in header else None
    if utc is not None:
        wanted.append(UTC_COLUMN)
        types[UTC_COLUMN] = pa.string()
    text = dict.fromkeys(types, pa.string())
    columns = list(dict.fromkeys(wanted))
    taken = set(mapping.channels)
    report.unused_columns = {c: near_channel(c, taken) if canonical else None
                             for c in header if c not in columns}
    store: _Columns | None = None
    names: list[str] | None = None  # after the first piece: the header's names
    size = path.stat().st_size
    si = {name: ch.si_scale_offset for name, ch in mapping.channels.items()}
    for offset, piece in _pieces(path, mapping.encoding):
        try:
            table = _parse(piece, mapping, columns, types, text, names, header, path)
        except _RowWidthError as err:
            cut = None
            if isinstance(piece, pa.Buffer) and offset + piece.size == size:
                cut = _cut_last_line(piece, offset, err.expected, mapping)
            if cut is None:
                raise _row_error(piece, offset, err, mapping, path) from None
            line = _lines_before(path, offset) + cut[1] + 1
            report.count_cut(f"truncated CSV: the last line (line {line}, {cut[2]} of "
                             f"{err.expected} fields) is cut short")
            if not cut[0].size:  # the cut line was the whole piece
                continue
            try:
                table = _parse(cut[0], mapping, columns, types, text, names, header, path)
            except _RowWidthError:
                raise _row_error(piece, offset, err, mapping, path) from None
        names = header
        first_row = report.rows_read
        report.rows_read += table.num_rows
        if not table.num_rows:
            continue
        time_ns, valid = _time_ns(table, mapping, path)
        if utc is not None:
            utc.add(table[UTC_COLUMN], time_ns, valid, first_row, path)
        m = int(np.count_nonzero(valid))
        report.rows_without_time += table.num_rows - m
        if store is None:  # rows of the whole file, from the bytes per row of this piece
            per_row = (piece.size if isinstance(piece, pa.Buffer) else size) / table.num_rows
            store = _Columns(list(mapping.channels), int(size / per_row * 1.05) + 64)
        rows = None if m == table.num_rows else valid
        at = store.take(m)
        store.time[at] = time_ns if rows is None else time_ns[rows]
        for name, ch in mapping.channels.items():
            a, b = si[name]
            bad = _fill(store.cols[name][at], table[ch.column], a, b, rows)  # type: ignore[index]
            if bad is not None and bad[valid].any():
                report.bad_cells[name] = report.bad_cells.get(name, 0) + int(
                    np.count_nonzero(bad[valid]))
    if store is None:
        raise LogFormatError("no data rows after the header", path=path)
    n = store.n
    start = None if utc is None else utc.offset(path)
    if start is not None:
        store.time[:n] += start
    stream = Stream(path.name, store.time[:n], {k: v[:n] for k, v in store.cols.items()},
                    f"time.column {mapping.time_column!r}", n)
    return stream, mapping, mapping.time_format != "seconds" or start is not None
