"""Export a Parquet table (canonical, or any ``write_table`` output such as replay results)
as CSV with unit-suffixed headers (``u[m/s]``) or as JSON-encoded MCAP for Foxglove and
PlotJuggler (one topic per channel group, a JSON schema per topic)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from mcap.writer import Writer

from auvlog import __version__
from auvlog.errors import AuvlogError
from auvlog.ingest.csv_reader import parse_utc
from auvlog.io import atomic_path
from auvlog.schema import N_THRUSTERS
from auvlog.table import read_table
from auvlog.units import display_unit

FORMATS = ("csv", "mcap")
GROUPS: dict[str, list[str]] = {
    "/auvlog/nav": ["u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi"],
    "/auvlog/thrusters": [f"{k}_{i}" for i in range(1, N_THRUSTERS + 1)
                          for k in ("n", "T_pd", "V", "I")],
    "/auvlog/control": ["X", "Z", "M", "N"],
    "/auvlog/setpoints": ["u_d", "psi_d", "z_d", "theta_d"],
}
EXTRA_TOPIC = "/auvlog/extra"


def csv_header(column: str, unit: str | None) -> str:
    """``u`` + ``m/s`` -> ``u[m/s]``; ``V_batt`` + ``kg * m ** 2 / A / s ** 3`` -> ``V_batt[V]``."""
    return f"{column}[{display_unit(unit)}]" if unit else column


def _groups(columns: list[str]) -> dict[str, list[str]]:
    known = {c for cols in GROUPS.values() for c in cols} | {"t"}
    out = {topic: [c for c in cols if c in columns] for topic, cols in GROUPS.items()}
    out[EXTRA_TOPIC] = [c for c in columns if c not in known]
    return {k: v for k, v in out.items() if v}


def _json_value(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, int | np.integer | bool | np.bool_):
        return v.item() if isinstance(v, np.generic) else v
    return None if v is None else str(v)


def _write_mcap(frame: pd.DataFrame, meta: dict[str, Any], units: dict[str, str],
                tmp: Path) -> None:
    start = meta.get("start_time_utc")
    start_ns = parse_utc(start) if start else 0
    t = frame["t"].to_numpy(dtype=float) if "t" in frame else np.arange(len(frame), dtype=float)
    log_ns = start_ns + np.round(t * 1e9).astype(np.int64)
    with tmp.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library=f"auvlog {__version__}")
        w.add_metadata("auvlog", {"units": json.dumps(units),
                                  "source": str(meta.get("source", "")),
                                  "start_time_utc": str(start or "")})
        topics = []
        for topic, cols in _groups(list(frame.columns)).items():
            props = {"t": {"type": "number", "description": "time since the log start [s]"}}
            for c in cols:
                props[c] = {"type": ["number", "null"], "description": f"[{units.get(c, '')}]"}
            schema = {"title": topic, "type": "object", "properties": props}
            sid = w.register_schema(topic.strip("/").replace("/", "."), "jsonschema",
                                    json.dumps(schema).encode())
            cid = w.register_channel(topic, "json", sid, {"units": json.dumps(
                {c: units.get(c, "") for c in cols})})
            topics.append((cid, cols, frame[cols].to_numpy(dtype=object)))
        for k in range(len(frame)):  # interleaved, in time order
            ns = int(log_ns[k])
            for cid, cols, values in topics:
                row = {"t": float(t[k]), **{c: _json_value(v) for c, v in
                                           zip(cols, values[k], strict=True)}}
                w.add_message(cid, log_time=ns, publish_time=ns, sequence=k,
                              data=json.dumps(row, allow_nan=False).encode())
        w.finish()


def export_table(parquet: str | Path, to: str, out: str | Path) -> Path:
    """Write the table at ``parquet`` as ``to`` = ``csv`` or ``mcap`` to ``out`` (atomic)."""
    if to not in FORMATS:
        raise AuvlogError(f"unknown export format {to!r}: use csv or mcap", field="to")
    frame, meta = read_table(parquet)
    units = {c: display_unit(u) for c, u in meta.get("units", {}).items()}
    with atomic_path(out) as tmp:
        if to == "csv":
            renamed = frame.rename(columns={c: csv_header(c, units.get(c)) for c in frame})
            renamed.to_csv(tmp, index=False, na_rep="", float_format="%.10g")
        else:
            _write_mcap(frame, meta, units, tmp)
    return Path(out)
