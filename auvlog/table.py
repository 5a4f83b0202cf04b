"""Canonical tables on disk: Parquet with the unit of every column in the file metadata.

``write_table`` writes atomically; ``read_table`` returns the frame and its metadata.
``write_table_chunks`` / ``iter_row_groups`` do the same a row group at a time (logs
longer than memory).
The metadata key ``auvlog`` holds a JSON object with ``units`` (column -> unit) and
whatever else the producer recorded (source SHA-256, mapping, quality report, version).
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from auvlog import __version__
from auvlog.errors import MappingError, TableError, first_line
from auvlog.io import atomic_write, check_input, load_json
from auvlog.schema import CHANNELS
from auvlog.utc import parse_utc
from auvlog.validate import Check

META_KEY = b"auvlog"
ROW_GROUP = 1 << 18
"""Rows per Parquet row group that :func:`write_table` writes (2 MB a float column)."""


def column_units(columns: list[str], extra: dict[str, str] | None = None) -> dict[str, str]:
    """Units of ``columns``: canonical channels from the schema, others from ``extra``."""
    extra = extra or {}
    units: dict[str, str] = {}
    for c in columns:
        if c in extra:
            units[c] = extra[c]
        elif c in CHANNELS:
            units[c] = CHANNELS[c].unit
        else:
            raise KeyError(f"column {c!r} has no unit: give it in `units`")
    return units


def write_table(
    frame: pd.DataFrame,
    path: str | Path,
    *,
    units: dict[str, str] | None = None,
    metadata: dict[str, Any] | None = None,
) -> Path:
    """Write ``frame`` to Parquet atomically, with units and metadata in the file."""
    schema = _schema(frame, units, metadata or {})

    def write(tmp: Path) -> None:
        # one row group at a time: memory of one group beside the frame, not a copy of it
        with pq.ParquetWriter(tmp, schema) as out:
            for k in range(0, max(len(frame), 1), ROW_GROUP):
                out.write_table(pa.Table.from_pandas(frame.iloc[k:k + ROW_GROUP],
                                                     schema=schema, preserve_index=False))

    return atomic_write(path, write)


def _schema(frame: pd.DataFrame, units: dict[str, str] | None,
            meta: dict[str, Any]) -> pa.Schema:
    """The Arrow schema of ``frame`` with the ``auvlog`` metadata (``meta`` and the units)."""
    meta = {"auvlog_version": __version__, **meta,
            "units": column_units(list(frame.columns), units)}
    schema = pa.Schema.from_pandas(frame.iloc[:0], preserve_index=False)
    return schema.with_metadata(
        {**(schema.metadata or {}), META_KEY: json.dumps(meta, default=str).encode()})


def write_table_chunks(chunks: Iterable[pd.DataFrame], path: str | Path, *,
                       units: dict[str, str] | None = None,
                       metadata: Callable[[], dict[str, Any]] | None = None) -> Path:
    """:func:`write_table` of the frames ``chunks`` yields (the same columns each), one row
    group each: memory of one chunk. ``metadata()`` is called once every chunk is written,
    so it may hold what only the whole log gives; the file (atomic) then has it as
    :func:`write_table`'s. The rows go to a scratch file beside ``path`` first and are
    copied once the metadata is known (Parquet keeps the schema's metadata in the header
    of its footer, fixed when the writer opens)."""

    def write(tmp: Path) -> None:
        part = tmp.with_name(tmp.name + ".part")
        try:
            writer = None
            for chunk in chunks:
                table = pa.Table.from_pandas(chunk, preserve_index=False)
                if writer is None:
                    writer = pq.ParquetWriter(part, table.schema)
                    first = chunk.iloc[:0]
                writer.write_table(table)
            if writer is None:
                raise ValueError("write_table_chunks: no chunk to write")
            writer.close()
            src = pq.ParquetFile(part)
            with pq.ParquetWriter(tmp, _schema(first, units, metadata() if metadata
                                               else {})) as out:
                for k in range(src.num_row_groups):
                    out.write_table(src.read_row_group(k).replace_schema_metadata(
                        out.schema.metadata))
        finally:
            with contextlib.suppress(OSError):
                part.unlink()

    return atomic_write(path, write)


def read_table(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read a table written by :func:`write_table`: ``(frame, metadata)``.

    Every column must hold numbers (``t``, if present, finite ones) and the ``auvlog``
    metadata must have the types :func:`check_metadata` expects; anything else raises
    :class:`~auvlog.errors.TableError` naming the file and the column or key.
    """
    pf, meta = read_metadata(path)
    try:
        table = pf.read()
    except (pa.ArrowException, OSError, ValueError) as err:
        raise TableError(f"not a readable Parquet file ({first_line(err)})", path=path) from None
    # one column at a time, each freed from Arrow once in pandas: the peak is the frame
    frame = table.to_pandas(split_blocks=True, self_destruct=True)
    del table
    for name in frame.columns:  # zero-copy columns are read-only views of Arrow memory
        values = frame[name].to_numpy()
        if not values.flags.writeable:
            frame[name] = values.copy()  # one column at a time: the peak stays the frame
    if "t" in frame:
        check_times(frame["t"].to_numpy(dtype=float), path)
    return frame, meta


def check_times(t: np.ndarray, path: str | Path, row0: int = 0) -> None:
    """Every time ``t`` (s) finite, else :class:`TableError` naming the row (``row0`` + k)."""
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.argmax(bad))
        raise TableError(f"row {row0 + k}: t = {float(t[k])!r}, expected finite times (s)",
                         path=path, field="t")


def median_rate(t: np.ndarray) -> float:
    """Sample rate [Hz] of times ``t`` (s) from their median positive interval, to 6
    significant digits (0.0 with fewer than two distinct times): what ``info`` reports."""
    dt = np.diff(t)
    dt = dt[dt > 0]
    return float(f"{1.0 / float(np.median(dt)):.6g}") if len(dt) else 0.0


def read_columns(pf: pq.ParquetFile, path: str | Path, columns: list[str]) -> pd.DataFrame:
    """The ``columns`` of the open table ``pf`` (:func:`read_metadata`) as a frame."""
    try:
        return pf.read(columns=columns).to_pandas(split_blocks=True, self_destruct=True)
    except (pa.ArrowException, OSError, ValueError) as err:
        raise TableError(f"not a readable Parquet file ({first_line(err)})", path=path) from None


def read_times(pf: pq.ParquetFile, path: str | Path) -> np.ndarray:
    """Column ``t`` (s) of the open table ``pf``, checked finite as :func:`read_table` does."""
    t = np.ascontiguousarray(read_columns(pf, path, ["t"])["t"].to_numpy(dtype=float))
    check_times(t, path)
    return t


def read_spans(pf: pq.ParquetFile, path: str | Path, columns: list[str],
               spans: list[tuple[int, int]]) -> pd.DataFrame:
    """Rows [a, b) of each span of the open table ``pf``, one span after the other (index
    0, 1, ...): only the row groups that hold them are read."""
    sizes = [pf.metadata.row_group(k).num_rows for k in range(pf.num_row_groups)]
    first = np.concatenate([[0], np.cumsum(sizes)])
    parts = []
    for a, b in spans:
        ks = [k for k in range(len(sizes)) if first[k] < b and first[k + 1] > a]
        try:
            tab = pf.read_row_groups(ks, columns=columns)
        except (pa.ArrowException, OSError, ValueError) as err:
            raise TableError(f"not a readable Parquet file ({first_line(err)})",
                             path=path) from None
        parts.append(tab.slice(a - int(first[ks[0]]), b - a).to_pandas())
    return pd.concat(parts, ignore_index=True)


def read_group_column(pf: pq.ParquetFile, path: str | Path, k: int, name: str) -> np.ndarray:
    """Column ``name`` of row group ``k`` of the open table ``pf`` as float64 (unchecked:
    :func:`check_times` for ``t``)."""
    try:
        arr = pf.read_row_group(k, columns=[name]).column(0)
    except (pa.ArrowException, OSError, ValueError) as err:
        raise TableError(f"not a readable Parquet file ({first_line(err)})", path=path) from None
    return np.asarray(arr.to_numpy(), dtype=float)


def iter_row_groups(pf: pq.ParquetFile, path: str | Path, columns: list[str]
                    ) -> Iterator[pd.DataFrame]:
    """The ``columns`` of the open table ``pf``, one frame per Parquet row group (their
    times checked as :func:`read_table` checks them)."""
    row0 = 0
    for k in range(pf.num_row_groups):
        try:
            frame = pf.read_row_group(k, columns=columns).to_pandas()
        except (pa.ArrowException, OSError, ValueError) as err:
            raise TableError(f"not a readable Parquet file ({first_line(err)})",
                             path=path) from None
        if "t" in frame:
            check_times(frame["t"].to_numpy(dtype=float), path, row0)
        row0 += len(frame)
        yield frame


def check_schema(schema: pa.Schema, path: str | Path) -> None:
    """Every column once and numeric (integer, float or boolean), else :class:`TableError`."""
    names = schema.names
    for name in names:
        if names.count(name) > 1:
            raise TableError("column appears twice", path=path, field=name)
    for column in schema:
        ty = column.type
        if not (pa.types.is_integer(ty) or pa.types.is_floating(ty) or pa.types.is_boolean(ty)):
            raise TableError(f"expected a column of numbers, got {ty}", path=path,
                             field=column.name)


def read_metadata(path: str | Path) -> tuple[pq.ParquetFile, dict[str, Any]]:
    """The open Parquet file and its validated ``auvlog`` metadata (:func:`check_metadata`),
    from the footer only: no column is read."""
    path = check_input(path, TableError)
    try:
        pf = pq.ParquetFile(path)
    except (pa.ArrowException, OSError, ValueError) as err:
        raise TableError(f"not a readable Parquet file ({first_line(err)})", path=path) from None
    check_schema(pf.schema_arrow, path)
    raw = (pf.schema_arrow.metadata or {}).get(META_KEY)
    return pf, check_metadata(load_json(raw, TableError, path, "metadata") if raw else {}, path)


_META_STRINGS = ("auvlog_version", "source", "source_format", "source_sha256", "mapping",
                 "mapping_path", "vehicle", "truth", "truth_of", "truth_file")
_META_TABLES = ("mapping_resolved", "replay", "simulation")
_QUALITY_COUNTS = ("rows_read", "rows_without_time", "duplicate_timestamps_removed",
                   "non_monotonic_time", "gap_count", "bad_data")
_QUALITY_COUNT_MAPS = ("empty_cells", "bad_cells", "out_of_range", "gap_samples",
                       "bad_data_detail", "unknown_messages")
_QUALITY_PAIRS = ("gaps", "clock_jumps")


def check_metadata(meta: Any, path: str | Path | None = None) -> dict[str, Any]:
    """Validate a table's ``auvlog`` metadata: a JSON object whose ``units`` map columns to
    unit strings, ``start_time_utc`` is an ISO 8601 time, ``rate_hz`` a positive number,
    ``quality`` a quality report (counts, gaps as [start, end] pairs, problems as strings)
    and the other known keys strings or tables. Unknown keys are kept."""
    c = Check(TableError, path)
    meta = c.table(meta, "metadata")
    for unit_of, unit in c.table(meta.get("units", {}), "metadata.units").items():
        c.string(unit, f"metadata.units.{unit_of}")
    for key in _META_STRINGS:
        c.optional_string(meta.get(key), f"metadata.{key}")
    for key in _META_TABLES:
        if meta.get(key) is not None:
            c.table(meta[key], f"metadata.{key}")
    start = c.optional_string(meta.get("start_time_utc"), "metadata.start_time_utc")
    if start is not None:
        try:
            parse_utc(start)
        except (MappingError, OverflowError, ValueError):
            c.fail(f"expected an ISO 8601 time, got {start!r}", "metadata.start_time_utc")
    if meta.get("rate_hz") is not None:
        c.number(meta["rate_hz"], "metadata.rate_hz", positive=True)
    if meta.get("quality") is not None:
        _check_quality(c, meta["quality"])
    return meta


def _check_quality(c: Check, q: Any) -> None:
    q = c.table(q, "metadata.quality")
    for key in _QUALITY_COUNTS:
        if key in q:
            c.integer(q[key], f"metadata.quality.{key}", lo=0)
    for key in _QUALITY_COUNT_MAPS:
        for name, n in c.table(q.get(key, {}), f"metadata.quality.{key}").items():
            c.integer(n, f"metadata.quality.{key}.{name}", lo=0)
    for name, x in c.table(q.get("range_limits", {}), "metadata.quality.range_limits").items():
        c.number(x, f"metadata.quality.range_limits.{name}", allow_inf=True)
    for key in ("gap_threshold_s", "clock_jump_threshold_s"):
        if key in q:
            c.number(q[key], f"metadata.quality.{key}", positive=True, allow_inf=True)
    for key in _QUALITY_PAIRS:
        pairs = q.get(key, [])
        if not isinstance(pairs, list):
            c.fail("expected a list of [start_s, end_s] pairs", f"metadata.quality.{key}")
        for i, pair in enumerate(pairs):
            c.numbers(pair, f"metadata.quality.{key}[{i}]", 2)
    problems = q.get("problems", [])
    if not isinstance(problems, list):
        c.fail("expected a list of strings", "metadata.quality.problems")
    for i, text in enumerate(problems):
        c.string(text, f"metadata.quality.problems[{i}]")
    c.table(q.get("streams", {}), "metadata.quality.streams")
