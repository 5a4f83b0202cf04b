"""UTC wall-clock times: ISO 8601 text <-> int nanoseconds since the Unix epoch."""

from __future__ import annotations

import pandas as pd

from auvlog.errors import MappingError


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


def utc_iso(ns: int) -> str:
    """Epoch ns -> ISO 8601 UTC string."""
    return pd.Timestamp(int(ns), tz="UTC").isoformat()
