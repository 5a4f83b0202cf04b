"""Export a Parquet table (canonical, or any ``write_table`` output such as replay results)
as CSV with unit-suffixed headers (``u[m/s]``) and an absolute UTC time column, or as
JSON-encoded MCAP for Foxglove and PlotJuggler, with layouts for both written beside it.

MCAP topics are grouped by meaning under a prefix (default ``/auvlog``, ``--topic-prefix``
so that two trials open side by side): ``nav``, ``thrusters``, ``control``, ``setpoints``
(canonical fields: ``auvlog ingest`` reads them back without a mapping), ``replay/loss``,
``replay/thrust``, ``replay/wrench``, ``replay/state``, ``replay/motor``, ``truth`` and
``extra``; the track as Foxglove's ``foxglove.PoseInFrame`` (``pose``) and
``foxglove.FrameTransform`` (``tf``); warnings as ``foxglove.Log`` (``log``). Each channel's
metadata names the source and the producer (ingest, replay, simulate). See docs/log-schema.md.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from mcap.writer import Writer

from auvlog import __version__
from auvlog.errors import LogFormatError, OptionError, TableError
from auvlog.ingest.layouts import base_link, foxglove_layout, plotjuggler_layout
from auvlog.io import atomic_path
from auvlog.schema import N_THRUSTERS
from auvlog.table import read_table
from auvlog.units import display_unit
from auvlog.utc import parse_utc

FORMATS = ("csv", "mcap")
DEFAULT_PREFIX = "/auvlog"
_T = range(1, N_THRUSTERS + 1)
GROUPS: dict[str, tuple[str, ...]] = {
    "nav": ("u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi"),
    "thrusters": tuple(f"{k}_{i}" for i in _T for k in ("n", "T_pd", "V", "I")),
    "control": ("X", "Z", "M", "N"),
    "setpoints": ("u_d", "psi_d", "z_d", "theta_d"),
}
"""Canonical channel groups: topic suffix -> channels (the fields of its messages)."""
PATTERNS: dict[str, str] = {
    "truth": r".*_true(_.*)?|F_\d",
    "replay/loss": r"loss_(hat|smooth|smooth_std)_\d",
    "replay/thrust": r"F_(hat|smooth)_\d",
    "replay/wrench": r"d_hat_\d|b_[XZMN]_smooth",
    "replay/state": r"(u|w|theta|q|psi|r)_hat|n_(hat|smooth)_\d|segment",
    "replay/motor": r"Q_m_used_\d",
}
"""Derived columns: topic suffix -> column-name pattern; anything else goes to ``extra``."""
LOG_LEVEL_WARNING = 3  # foxglove.LogLevel
_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "pose": {"type": "object", "properties": {"position": _VEC3,
                                                                 "orientation": _QUAT}}}},
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": _VEC3,
                       "rotation": _QUAT}},
    "foxglove.Log": {
        "title": "foxglove.Log", "type": "object",
        "properties": {"timestamp": _TIME, "level": {"type": "integer"},
                       "message": {"type": "string"}, "name": {"type": "string"},
                       "file": {"type": "string"}, "line": {"type": "integer"}}},
}
WORLD_FRAME = "ned"
"""Frame of the track: x north, y east, z down (the canonical table's axes)."""


@dataclass
class ExportResult:
    """What :func:`export_table` wrote: the file, its topics (MCAP) or columns (CSV), layouts."""

    out: Path
    format: str
    rows: int
    topics: list[dict[str, Any]] = field(default_factory=list)
    columns: list[str] = field(default_factory=list)
    layouts: list[Path] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (the ``export --json`` object)."""
        return {"out": str(self.out), "format": self.format, "rows": self.rows,
                "topics": self.topics, "columns": self.columns,
                "layouts": [str(p) for p in self.layouts]}


def csv_header(column: str, unit: str | None) -> str:
    """``u`` + ``m/s`` -> ``u[m/s]``; ``V_batt`` + ``kg * m ** 2 / A / s ** 3`` -> ``V_batt[V]``."""
    return f"{column}[{display_unit(unit)}]" if unit else column


def check_prefix(prefix: str) -> str:
    """A topic prefix such as ``/trial2`` (a leading ``/`` is added; no trailing ``/``)."""
    p = "/" + prefix.strip().lstrip("/")
    if not re.fullmatch(r"(/[A-Za-z0-9_.\-]+)+", p):
        raise OptionError(f"not a topic prefix: {prefix!r} (like /trial2 or /lake/day1)",
                          field="--topic-prefix")
    return p


def topic_groups(columns: list[str], prefix: str = DEFAULT_PREFIX) -> dict[str, list[str]]:
    """Topic -> columns (``t`` excluded) in table order, by :data:`GROUPS` and :data:`PATTERNS`."""
    out: dict[str, list[str]] = {}
    for c in columns:
        if c == "t":
            continue
        suffix = next((g for g, cols in GROUPS.items() if c in cols), None) or next(
            (g for g, pat in PATTERNS.items() if re.fullmatch(pat, c)), "extra")
        out.setdefault(f"{prefix}/{suffix}", []).append(c)
    return out


def producer(meta: dict[str, Any], table: str | Path) -> tuple[str, str]:
    """``(producer, source)`` of a table: ingest and its log, replay and its log, simulate and
    its scenario, else ``table`` and the table itself."""
    if meta.get("replay") is not None:
        return "replay", str(meta["replay"].get("log", table))
    if meta.get("simulation") is not None:
        return "simulate", str(meta["simulation"].get("scenario_file", table))
    if meta.get("source"):
        return "ingest", str(meta["source"])
    return "table", str(table)


def warnings_of(meta: dict[str, Any]) -> list[tuple[float, str]]:
    """``(t, message)`` of the table's warnings: quality problems and gaps, replay warnings."""
    quality = meta.get("quality") or {}
    out = [(0.0, f"quality: {p}") for p in quality.get("problems", [])]
    out += [(float(a), f"gap {a:.3f} .. {b:.3f} s") for a, b in quality.get("gaps", [])]
    out += [(0.0, f"replay: {w}") for w in (meta.get("replay") or {}).get("warnings", [])]
    return sorted(out, key=lambda x: x[0])


def euler_quaternion(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (rad) -> quaternions ``(x, y, z, w)``, one row per sample."""
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    return np.column_stack([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def _json_value(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, int | np.integer | bool | np.bool_):
        return v.item() if isinstance(v, np.generic) else v
    return None if v is None else str(v)


def _log_times(frame: pd.DataFrame, meta: dict[str, Any], path: str | Path) -> tuple[
        np.ndarray, np.ndarray]:
    """``(t, log_ns)``: MCAP log times (uint64 ns, start time + t) of the rows; times
    before 1970 or past 2262 raise :class:`LogFormatError`."""
    start = meta.get("start_time_utc")
    start_ns = parse_utc(start) if start else 0
    t = frame["t"].to_numpy(dtype=float) if "t" in frame else np.arange(len(frame), dtype=float)
    ns = start_ns + t * 1e9
    bad = ~((ns >= 0) & (ns < 9.2e18))
    if bad.any():
        k = int(np.argmax(bad))
        raise LogFormatError(f"row {k}: t = {float(t[k])!r} s after the start "
                             f"{start or '1970-01-01'} is not an MCAP log time (1970..2262)",
                             path=path, field="t")
    return t, start_ns + np.round(t * 1e9).astype(np.int64)


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _column(frame: pd.DataFrame, name: str) -> np.ndarray:
    return frame[name].to_numpy(dtype=float) if name in frame else np.zeros(len(frame))


class _Mcap:
    """A JSON MCAP writer that records what it wrote (topic, schema, fields, messages)."""

    def __init__(self, f: Any, channel_meta: dict[str, str]) -> None:
        self.w = Writer(f)
        self.w.start(profile="", library=f"auvlog {__version__}")
        self.meta = channel_meta
        self.topics: list[dict[str, Any]] = []
        self._ids: dict[str, int] = {}

    def channel(self, topic: str, schema_name: str, schema: dict[str, Any], fields: list[str],
                units: dict[str, str]) -> int:
        sid = self.w.register_schema(schema_name, "jsonschema", json.dumps(schema).encode())
        cid = self.w.register_channel(topic, "json", sid, {**self.meta, "units": json.dumps(units)})
        self.topics.append({"topic": topic, "schema": schema_name, "fields": fields, "messages": 0})
        self._ids[topic] = len(self.topics) - 1
        return cid

    def message(self, cid: int, topic: str, ns: int, seq: int, msg: dict[str, Any]) -> None:
        self.w.add_message(cid, log_time=ns, publish_time=ns, sequence=seq,
                           data=json.dumps(msg, allow_nan=False).encode())
        self.topics[self._ids[topic]]["messages"] += 1


def _foxglove(m: _Mcap, topic: str, schema: str) -> int:
    props = FOXGLOVE_SCHEMAS[schema]["properties"]
    return m.channel(topic, schema, FOXGLOVE_SCHEMAS[schema], list(props), {})


def _write_mcap(frame: pd.DataFrame, meta: dict[str, Any], units: dict[str, str], tmp: Path,
                prefix: str, table: str | Path) -> list[dict[str, Any]]:
    start = meta.get("start_time_utc")
    start_ns = parse_utc(start) if start else 0
    t, log_ns = _log_times(frame, meta, table)
    kind, source = producer(meta, table)
    with tmp.open("wb") as f:
        m = _Mcap(f, {"producer": kind, "source": source, "table": str(table)})
        m.w.add_metadata("auvlog", {"units": json.dumps(units), "producer": kind,
                                    "source": source, "start_time_utc": str(start or ""),
                                    "topic_prefix": prefix})
        groups = []
        for topic, cols in topic_groups(list(frame.columns), prefix).items():
            props = {"t": {"type": "number", "description": "time since the log start [s]"}}
            props |= {c: {"type": ["number", "null"], "description": f"[{units.get(c, '')}]"}
                      for c in cols}
            schema = {"title": topic, "type": "object", "properties": props}
            name = "auvlog." + topic.removeprefix(prefix + "/").replace("/", ".")
            cid = m.channel(topic, name, schema, ["t", *cols],
                            {c: units.get(c, "") for c in cols})
            groups.append((cid, topic, cols, frame[cols].to_numpy(dtype=object)))
        pose = None
        if "x" in frame and "y" in frame:
            pose = (_foxglove(m, f"{prefix}/pose", "foxglove.PoseInFrame"),
                    _foxglove(m, f"{prefix}/tf", "foxglove.FrameTransform"),
                    np.column_stack([_column(frame, c) for c in "xyz"]),
                    euler_quaternion(*(_column(frame, c) for c in ("phi", "theta", "psi"))))
        notes = warnings_of(meta)
        log_cid = _foxglove(m, f"{prefix}/log", "foxglove.Log") if notes else None

        def emit_notes(until: float) -> None:
            """The warnings up to ``until`` (s), in time order."""
            while notes and notes[0][0] <= until:
                note_t, text = notes.pop(0)
                note_ns = start_ns + round(note_t * 1e9)
                m.message(log_cid, f"{prefix}/log", note_ns, 0, {
                    "timestamp": _stamp(note_ns), "level": LOG_LEVEL_WARNING, "message": text,
                    "name": f"auvlog {kind}", "file": source, "line": 0})

        for k in range(len(frame)):  # interleaved, in time order
            ns = int(log_ns[k])
            emit_notes(float(t[k]))
            for cid, topic, cols, values in groups:
                row = {"t": float(t[k]), **{c: _json_value(v) for c, v in
                                           zip(cols, values[k], strict=True)}}
                m.message(cid, topic, ns, k, row)
            if pose is not None and np.isfinite(pose[2][k, :2]).all():
                xyz = {a: float(v) if math.isfinite(v) else 0.0
                       for a, v in zip("xyz", pose[2][k], strict=True)}
                q = pose[3][k] if np.isfinite(pose[3][k]).all() else (0.0, 0.0, 0.0, 1.0)
                quat = {a: float(v) for a, v in zip("xyzw", q, strict=True)}
                m.message(pose[0], f"{prefix}/pose", ns, k, {
                    "timestamp": _stamp(ns), "frame_id": WORLD_FRAME,
                    "pose": {"position": xyz, "orientation": quat}})
                m.message(pose[1], f"{prefix}/tf", ns, k, {
                    "timestamp": _stamp(ns), "parent_frame_id": WORLD_FRAME,
                    "child_frame_id": base_link(prefix), "translation": xyz,
                    "rotation": quat})
        emit_notes(math.inf)
        m.w.finish()
    return m.topics


def _csv_frame(frame: pd.DataFrame, meta: dict[str, Any], units: dict[str, str]) -> pd.DataFrame:
    out = frame.rename(columns={c: csv_header(c, units.get(c)) for c in frame})
    start = meta.get("start_time_utc")
    if start and "t" in frame:
        ns = parse_utc(start) + np.round(frame["t"].to_numpy(dtype=float) * 1e9).astype(np.int64)
        utc = np.char.add(np.datetime_as_string(ns.astype("datetime64[ns]"), unit="us"), "Z")
        out.insert(1, "time_utc", utc)
    return out


def layout_paths(out: str | Path, to: str) -> list[Path]:
    """Where the layouts of an export to ``out`` go: ``<stem>.foxglove.json`` (MCAP only) and
    ``<stem>.plotjuggler.xml``, beside it."""
    out = Path(out)
    names = ([f"{out.stem}.foxglove.json"] if to == "mcap" else []) + [f"{out.stem}.plotjuggler.xml"]
    return [out.with_name(n) for n in names]


def export_table(parquet: str | Path, to: str, out: str | Path, *,
                 topic_prefix: str = DEFAULT_PREFIX, layouts: bool = True) -> ExportResult:
    """Write the table at ``parquet`` as ``to`` = ``csv`` or ``mcap`` to ``out``, and (with
    ``layouts``) a Foxglove and a PlotJuggler layout beside it. All files appear together or
    not at all (atomic). An empty table is an error."""
    if to not in FORMATS:
        raise OptionError(f"unknown export format {to!r}: use csv or mcap", field="to")
    prefix = check_prefix(topic_prefix)
    frame, meta = read_table(parquet)
    if to == "mcap":
        _log_times(frame, meta, parquet)  # refuse before anything is written
    if frame.empty or list(frame.columns) in ([], ["t"]):
        raise TableError("no data to export (no rows or no channels besides t)", path=parquet)
    units = {c: display_unit(u) for c, u in meta.get("units", {}).items()}
    result = ExportResult(Path(out), to, len(frame))
    extra = layout_paths(out, to) if layouts else []
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(atomic_path(out))
        if to == "csv":
            table = _csv_frame(frame, meta, units)
            table.to_csv(tmp, index=False, na_rep="", float_format="%.10g")
            result.columns = list(table.columns)
        else:
            result.topics = _write_mcap(frame, meta, units, tmp, prefix, parquet)
        fields = topic_groups(list(frame.columns), prefix)
        headers = {c: csv_header(c, units.get(c)) for c in frame} if to == "csv" else None
        for path in extra:
            text = (foxglove_layout(result.topics, prefix) if path.suffix == ".json"
                    else plotjuggler_layout(Path(out).name, fields, prefix, headers))
            stack.enter_context(atomic_path(path)).write_text(text, encoding="utf-8")
    result.layouts = extra
    return result
