"""A log's messages as plain tables, without a mapping (like mavlogdump or ulog2csv).

One table per message type of an ArduPilot log (``.BIN``: every field as logged, format
multipliers applied; ``.tlog``: the MAVLink fields, arrays as ``name[k]``, and the sender), per
JSON topic of an MCAP (fields flattened: ``twist.linear.x``, ``data[2]``), or the table of a
Parquet file. Every table starts with ``timestamp`` in s: since boot for a ``.BIN``
(``TimeUS``), since the epoch for a ``.tlog`` (receive time) and an MCAP (log time), ``t`` for
a Parquet table. A log cut short gives the messages before the cut (:func:`message_tables`
says where it was cut). :func:`dump_tables` writes them as CSV or Parquet.
"""

from __future__ import annotations

import contextlib
import re
from dataclasses import dataclass, field
from difflib import get_close_matches
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from auvlog.errors import AuvlogError, LogFormatError
from auvlog.io import atomic_path

DUMP_FORMATS = ("csv", "parquet")


@dataclass
class MessageTable:
    """One message type (or topic) of a log: ``frame`` starts with ``timestamp`` (s)."""

    name: str
    frame: pd.DataFrame
    units: dict[str, str] = field(default_factory=dict)
    instance: str | None = None
    """The column telling instances apart (ArduPilot ``BARO.I``, ``BATTERY_STATUS.id``)."""

    def instance_keys(self) -> pd.Series | None:
        """Each row's instance as a string (``1.0`` -> ``"1"``), None if not multi-instance."""
        if self.instance is None or self.instance not in self.frame:
            return None
        return self.frame[self.instance].map(
            lambda v: str(int(v)) if isinstance(v, float) and v.is_integer() else str(v))

    def instances(self) -> list[str]:
        """The instances present (empty for a single-instance table)."""
        keys = self.instance_keys()
        return [] if keys is None else sorted(set(keys))


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Nested JSON -> ``{"a.b": 1, "c[0]": 2}``; numbers, strings, booleans and None kept."""
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k, v in obj.items():
            out |= flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    if isinstance(obj, list | tuple):
        out = {}
        for i, v in enumerate(obj):
            out |= flatten(v, f"{prefix}[{i}]")
        return out
    return {prefix: obj}


def _pick(names: list[str], wanted: list[str] | None, path: Path) -> list[str]:
    if not wanted:
        return names
    for w in wanted:
        if w not in names:
            near = get_close_matches(w, names, n=3)
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise AuvlogError(f"no message type or topic {w!r} in the log{hint}", path=path)
    return wanted


Read = tuple[list[MessageTable], str | None]  # the tables, and where a cut log ends


def _dataflash(path: Path, wanted: list[str] | None) -> Read:
    from auvlog.ingest.mavlink_reader import scan_dataflash, show_unit

    log = scan_dataflash(path)
    names = sorted({t.name for t in log.types if t.offsets and t.dtype is not None})
    out = []
    for name in _pick(names, wanted, path):
        parts, units = [], {}
        for t in log.by_name(name):
            if t.dtype is None:
                continue
            rows = log.rows(t)
            cols: dict[str, Any] = {}
            for c in t.columns:
                if rows[c].dtype.kind == "S":
                    cols[c] = log.text(t, c)
                else:
                    cols[c] = log.column(t, c, rows)
                    unit = show_unit(log.unit(t, c))
                    if unit:
                        units[c] = unit
            us = log.time_us(t, rows)
            parts.append(pd.DataFrame({"timestamp": np.nan if us is None else us / 1e6, **cols}))
        frame = pd.concat(parts, ignore_index=True).sort_values("timestamp", kind="stable")
        out.append(MessageTable(name, frame.reset_index(drop=True), {"timestamp": "s", **units},
                                log.by_name(name)[0].instance_field))
    return out, log.truncated


def _tlog(path: Path, wanted: list[str] | None) -> Read:
    from auvlog.ingest.mavlink_reader import scan_tlog

    log = scan_tlog(path, set(wanted) if wanted else None)
    out = []
    for name in _pick(sorted(log.counts), wanted, path):
        rows = []
        for us, sender, msg in log.messages.get(name, []):
            d = msg.to_dict()
            d.pop("mavpackettype", None)
            rows.append({"timestamp": us / 1e6, "sender": sender, **flatten(d)})
        declared = getattr(log.classes[name], "fieldunits_by_name", None) or {}
        frame = pd.DataFrame(rows)
        units = {c: u for c in frame.columns if (u := declared.get(c.split("[")[0]))}
        out.append(MessageTable(name, frame, {"timestamp": "s", **units},
                                getattr(log.classes[name], "instance_field", None)))
    return out, log.truncated


def _mcap(path: Path, wanted: list[str] | None) -> Read:
    import json

    from mcap.records import Channel

    from auvlog.ingest.mcap_reader import Cut, Messages, iter_records

    channels: dict[int, Channel] = {}
    rows: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    other: dict[str, int] = {}  # messages per topic not JSON-encoded
    cut = None
    for rec in iter_records(path):
        if isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Cut):
            cut = rec.reason
        elif isinstance(rec, Messages):
            for k, cid in enumerate(rec.channel.tolist()):
                channel = channels.get(cid)
                if channel is None:
                    raise LogFormatError(f"a message on channel {cid}, which no channel record "
                                         f"defines", path=path)
                if channel.message_encoding != "json":
                    other[channel.topic] = other.get(channel.topic, 0) + 1
                    continue
                if wanted and channel.topic not in wanted:
                    continue
                try:
                    data = json.loads(rec.payload(k))
                except ValueError:
                    raise LogFormatError(f"topic {channel.topic}: a message is not valid JSON",
                                         path=path) from None
                log_time = int(rec.log_time[k])
                rows.setdefault(channel.topic, []).append(
                    (log_time, {"timestamp": log_time / 1e9, **flatten(data)}))
    for w in wanted or []:
        if w in other:
            raise AuvlogError(f"topic {w!r} is not JSON-encoded: dump and plot read JSON "
                              f"topics; map it with `auvlog ingest --map`", path=path,
                              field="--msg")
    if not rows and not wanted and other:
        encodings = "/".join(sorted({c.message_encoding.upper() for c in channels.values()
                                     if c.topic in other}))
        raise AuvlogError(f"{sum(other.values())} messages, all {encodings}-encoded "
                          f"({', '.join(other)}): dump and plot read JSON topics; use "
                          f"`auvlog ingest --map`", path=path)
    names = _pick(sorted(rows), wanted, path)
    return [MessageTable(n, pd.DataFrame([r for _, r in sorted(rows[n], key=lambda r: r[0])]),
                         {"timestamp": "s"}) for n in names], cut


def _parquet(path: Path, wanted: list[str] | None) -> Read:
    from auvlog.table import read_table

    frame, meta = read_table(path)
    _pick(["table"], wanted, path)
    units = meta.get("units", {})
    if "t" in frame:
        frame = frame.rename(columns={"t": "timestamp"})
        units = {"timestamp": units.get("t", "s"), **units}
    return [MessageTable("table", frame, units)], None


def message_tables(path: str | Path, msg: list[str] | None = None) -> Read:
    """The tables of the log at ``path``: every message type / JSON topic, or those in
    ``msg``, and where the log was cut if it was cut short (None if complete: the tables hold
    the messages before the cut). An unknown type, a log without any, or a CSV (already a
    table) is an error."""
    from auvlog.ingest import sniff_format

    path = Path(path)
    fmt = sniff_format(path)
    readers = {"dataflash": _dataflash, "tlog": _tlog, "mcap": _mcap, "parquet": _parquet}
    if fmt not in readers:
        raise LogFormatError("a CSV is already a table: nothing to dump (dump reads MCAP, "
                             "ArduPilot .BIN / .tlog and Parquet)", path=path)
    tables, cut = readers[fmt](path, msg)
    tables = [t for t in tables if len(t.frame)]
    if not tables:
        raise AuvlogError("no messages" + (f" of {', '.join(msg)}" if msg else "") + (
            f" before the cut: {cut}" if cut else " in the log"), path=path)
    return tables, cut


def file_name(name: str) -> str:
    """A message type or topic as a file name: ``/nav/state`` -> ``nav.state``."""
    return re.sub(r"[^A-Za-z0-9_.\-\[\]]+", ".", name.strip("/")) or "table"


def dump_tables(tables: list[MessageTable], out: str | Path, to: str = "csv") -> list[Path]:
    """Write ``tables`` as ``to`` (csv or parquet): to ``out`` itself if it has that suffix
    and there is one table, else one file per table in the folder ``out``. All files or
    none (atomic). CSV headers carry the unit when known (``Roll[deg]``)."""
    if to not in DUMP_FORMATS:
        raise AuvlogError(f"unknown dump format {to!r}: use csv or parquet", field="--to")
    out = Path(out)
    single = out.suffix.lower() == f".{to}"
    if single and len(tables) != 1:
        raise AuvlogError(f"{len(tables)} tables ({', '.join(t.name for t in tables[:5])}, ...) "
                          f"do not fit in one file: give a folder, or one --msg", path=out)
    paths = [out] if single else [out / f"{file_name(t.name)}.{to}" for t in tables]
    with contextlib.ExitStack() as stack:
        for t, p in zip(tables, paths, strict=True):
            tmp = stack.enter_context(atomic_path(p))
            if to == "csv":
                frame = t.frame.rename(columns={c: f"{c}[{t.units[c]}]" for c in t.frame
                                                if t.units.get(c)})
                frame.to_csv(tmp, index=False)  # shortest repr: epoch seconds keep their us
            else:
                t.frame.to_parquet(tmp, index=False)
    return paths
