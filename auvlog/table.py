"""Canonical tables on disk: Parquet with the unit of every column in the file metadata.

``write_table`` writes atomically; ``read_table`` returns the frame and its metadata.
The metadata key ``auvlog`` holds a JSON object with ``units`` (column -> unit) and
whatever else the producer recorded (source SHA-256, mapping, quality report, version).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from auvlog import __version__
from auvlog.errors import LogFormatError
from auvlog.io import atomic_write
from auvlog.schema import CHANNELS

META_KEY = b"auvlog"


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
    meta = {
        "auvlog_version": __version__,
        **(metadata or {}),
        "units": column_units(list(frame.columns), units),
    }
    table = pa.Table.from_pandas(frame, preserve_index=False)
    table = table.replace_schema_metadata(
        {**(table.schema.metadata or {}), META_KEY: json.dumps(meta, default=str).encode()}
    )
    return atomic_write(path, lambda tmp: pq.write_table(table, tmp))


def read_table(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read a table written by :func:`write_table`: ``(frame, metadata)``."""
    path = Path(path)
    if not path.exists():
        raise LogFormatError("file not found", path=path)
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as err:
        raise LogFormatError(f"not a readable Parquet file ({err})", path=path) from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    meta: dict[str, Any] = json.loads(raw) if raw else {}
    return table.to_pandas(), meta
