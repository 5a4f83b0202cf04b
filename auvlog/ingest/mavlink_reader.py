"""ArduPilot logs: DataFlash ``.BIN`` (written onboard) and MAVLink telemetry ``.tlog`` (QGC).

Both are read with pymavlink's definitions, imported lazily so ``import auvlog`` stays light:

* DataFlash: the records are framed here (``0xA3 0x95 id``, lengths from the log's own FMT
  messages) and each mapped message type is decoded in one ``numpy.frombuffer`` with the
  format table of :mod:`pymavlink.DFReader` (its format multipliers applied, as pymavlink
  does). Units come from the log's FMTU/UNIT/MULT messages. pymavlink's ``DFReader`` itself
  is not used: it prints to stdout/stderr on corrupt bytes and stops quietly at a cut
  message, and neither may happen in a library that counts what it drops.
* tlog: records are an 8-byte big-endian time (us since the epoch, the receive time of the
  ground station) followed by one MAVLink 1 or 2 packet; each packet is decoded (and its CRC
  checked) by the ``ardupilotmega`` dialect of :mod:`pymavlink.dialects.v20`. Units come
  from the dialect's message definitions.

A mapping names a message and a field: ``"ATT:Yaw"``, ``"BARO[1]:Alt"`` (instance 1 of a
multi-instance message), ``"ATTITUDE.yaw"`` or ``"ATTITUDE:yaw"``, ``"BATTERY_STATUS:voltages[0]"``.
Sample times are ``TimeUS`` (BIN: us since boot; absolute only when a GPS message with a
fix gives the week and ms) or the tlog's own timestamps (absolute). Corrupt records
(MAVLink BAD_DATA such as CRC failures, unframed bytes in a BIN) and messages of unknown
types are counted in the quality report; a file cut inside a record (a power loss, a
copy made while the log was written) is read up to the cut, and the cut record counted
there as one corrupt record whose reason says "truncated" (``--strict`` refuses it).
:func:`ardupilot_events` reads what the report shows beyond the mapped channels:
parameters, modes, arming, messages, battery and servo outputs.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from auvlog.errors import LogFormatError, MappingError
from auvlog.ingest.mapping import (
    DEFAULT_CLOCK_JUMP_S,
    ChannelMap,
    Mapping,
    parse_field_path,
    si_base_unit,
)
from auvlog.ingest.quality import UNSURVEYED, drop_survey
from auvlog.ingest.timebase import Stream
from auvlog.schema import CHANNELS
from auvlog.units import conversion, registry
from auvlog.utc import utc_iso
from auvlog.vehicle import REPO_ROOT

Progress = Callable[[int, int], None]

DATAFLASH_HEAD = b"\xa3\x95"
DATAFLASH_MAGIC = b"\xa3\x95\x80"  # every DataFlash log starts with the FMT of FMT
FMT_ID, FMT_LEN = 0x80, 89
MAVLINK_MARKERS = (0xFE, 0xFD)  # MAVLink 1, MAVLink 2
_TLOG_MIN_US, _TLOG_MAX_US = 946_684_800 * 10**6, 4_102_444_800 * 10**6  # 2000 .. 2100
_RESYNC_WINDOW_US = 3 * 86_400 * 10**6  # as pymavlink: a timestamp within 3 days of the last
GPS_EPOCH_S = 315_964_800  # 1980-01-06T00:00:00Z
GPS_LEAP_S = 18  # GPS - UTC since 2017-01-01 (as pymavlink)
_PROGRESS_STEP = 1 << 22

_TOPIC = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[([^\[\]]+)\])?$")
_FIRMWARE = re.compile(r"^(ArduSub|ArduCopter|ArduPlane|ArduRover|Rover|AntennaTracker|Blimp|"
                       r"ArduHeli|APM:\w+)\b.*\bV?\d+\.\d+")
_CRC_REASON = re.compile(r"invalid MAVLink CRC in msgID (\d+)")

# struct codes of pymavlink's DataFlash format table -> numpy (little-endian, packed)
_NUMPY = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "f": "<f4",
          "d": "<f8", "q": "<i8", "Q": "<u8", "e": "<f2"}
# DataFlash UNIT labels and MAVLink XML units that pint does not read (or reads wrongly:
# "d%" would be day-percent) -> (pint unit, factor); None: no physical unit
_UNIT_ALIASES: dict[str, tuple[str, float] | None] = {
    "": None, "instance": None, "UNKNOWN": None, "satellites": None,
    "degheading": ("deg", 1.0), "deglatitude": ("deg", 1.0), "deglongitude": ("deg", 1.0),
    "µs": ("us", 1.0), "Gauss": ("gauss", 1.0), "mGauss": ("gauss", 1e-3),
    "mgauss": ("gauss", 1e-3), "mG": ("gauss", 1e-3), "Ohm": ("ohm", 1.0), "Watt": ("W", 1.0),
    "W.h": ("W*h", 1.0), "W.s": ("W*s", 1.0), "A.s": ("A*s", 1.0), "Ah": ("A*h", 1.0),
    "%": ("percent", 1.0), "d%": ("percent", 0.1), "c%": ("percent", 0.01),
    "m/s/s": ("m/s**2", 1.0), "deg/s/s": ("deg/s**2", 1.0), "rad/s/s": ("rad/s**2", 1.0),
    "degE7": ("deg", 1e-7), "degE5": ("deg", 1e-5), "cdeg": ("deg", 0.01),
    "cdeg/s": ("deg/s", 0.01), "cdegC": ("degC", 0.01), "B": ("byte", 1.0),
    "bytes": ("byte", 1.0), "KiB": ("kibibyte", 1.0), "MiB": ("mebibyte", 1.0),
    "mAh": ("mA*h", 1.0), "hJ": ("hJ", 1.0), "dB": None, "dBm": None, "rpm": ("rpm", 1.0),
}
_PREFIX = {1e-1: "d", 1e-2: "c", 1e-3: "m", 1e-6: "u", 1e-9: "n", 1e2: "h", 1e3: "k"}

Unit = tuple[str, float]  # (pint unit, factor): value in unit = factor * logged value


def pint_unit(label: str) -> Unit | None:
    """A unit label of a log (DataFlash UNIT, MAVLink XML) as ``(pint unit, factor)``, or None."""
    if label in _UNIT_ALIASES:
        return _UNIT_ALIASES[label]
    try:
        registry().Unit(label)
    except Exception:  # pint raises several error types for strings it cannot read
        return None
    return label, 1.0


def show_unit(unit: Unit | None) -> str | None:
    """``("m", 0.01)`` -> ``"cm"``; ``("deg", 1e-7)`` -> ``"1e-07 deg"``; None stays None."""
    if unit is None:
        return None
    name, k = unit
    if k == 1.0:
        return name
    prefix = _PREFIX.get(k)
    return f"{prefix}{name}" if prefix else f"{k:g} {name}"  # a prefix scales the first symbol


def sniff_ardupilot(head: bytes) -> str | None:
    """``"dataflash"``, ``"tlog"`` or None from a file's first bytes (16 are enough)."""
    if head.startswith(DATAFLASH_MAGIC):
        return "dataflash"
    if len(head) >= 10 and head[8] in MAVLINK_MARKERS:
        us = int.from_bytes(head[:8], "big")
        if _TLOG_MIN_US <= us <= _TLOG_MAX_US:
            return "tlog"
    return None


def _topic(topic: str, where: str, file: str) -> tuple[str, str | None]:
    m = _TOPIC.match(topic)
    if not m:
        raise MappingError(f"{topic!r} is not a message name like 'ATT' or 'BARO[1]'",
                           path=file, field=where)
    return m.group(1), m.group(2)


def _instance_error(name: str, field_: str, values: list[Any], where: str, file: str
                    ) -> MappingError:
    shown = ", ".join(map(str, values[:12]))
    return MappingError(
        f"{name} has {len(values)} instances ({field_} = {shown}) and they must not be mixed: "
        f"choose one, e.g. '{name}[{values[0]}]:...'", path=file, field=where)


def _field_error(name: str, field_: str, fields: list[str], ch: ChannelMap, file: str
                 ) -> MappingError:
    return MappingError(f"{name} has no field {field_!r} (fields: {', '.join(fields)})",
                        path=file, field=f"{_section(ch)}.{ch.name}.source")


@dataclass
class _Request:
    """The mapped channels read from one message (and instance)."""

    key: str  # "ATT", "BARO[1]"
    name: str
    instance: str | None
    channels: list[tuple[ChannelMap, list[str | int]]] = field(default_factory=list)


def _requests(mapping: Mapping, kind: str) -> dict[str, _Request]:
    out: dict[str, _Request] = {}
    for ch in mapping.channels.values():
        where = f"{_section(ch)}.{ch.name}.source"
        if ch.source is None:
            raise MappingError(f"an ArduPilot mapping needs `source = \"MSG:Field\"` (e.g. "
                               f"{'ATT:Yaw' if kind == 'dataflash' else 'ATTITUDE.yaw'})",
                               path=mapping.path, field=where)
        msg, inst = _topic(ch.topic, where, mapping.path)
        ops = parse_field_path(ch.field_path, where=where, file=mapping.path)
        if any(isinstance(o, str) and o.startswith("@") for o in ops):
            raise MappingError("quaternion angles (@yaw) are for MCAP; map the log's own "
                               "angle fields (ATT:Yaw, ATTITUDE.yaw)", path=mapping.path,
                               field=where)
        if kind == "dataflash" and len(ops) != 1:
            raise MappingError(f"a DataFlash field is one column name, got {ch.field_path!r}",
                               path=mapping.path, field=where)
        key = msg if inst is None else f"{msg}[{inst}]"
        out.setdefault(key, _Request(key, msg, inst)).channels.append((ch, ops))
    return out


def _resolve(ch: ChannelMap, declared: Unit | None, what: str, source: str, mapping: Mapping
             ) -> ChannelMap:
    """The channel with the log's declared unit filled in (or checked against the mapping's)."""
    where = f"{_section(ch)}.{ch.name}.unit"
    if not ch.unit_given:
        if declared is None:
            raise MappingError(f"{what} has no unit in the {source}: give `unit`",
                               path=mapping.path, field=where)
        unit, k = declared
        si_unit = ch.si_unit or si_base_unit(unit, mapping.path, where)
        conversion(unit, si_unit, path=mapping.path, field=f"{where} ({what} is in {unit!r})")
        return replace(ch, unit=unit, si_unit=si_unit, scale=ch.scale * k, offset=ch.offset * k)
    if declared is not None:
        ureg = registry()
        unit, k = declared
        mine = ureg.Unit(ch.unit)
        if mine.dimensionality == ureg.Unit(unit).dimensionality:
            # same dimension: must be the declared unit (a different dimension, like m for a
            # pressure with scale and offset, is taken as a deliberate conversion)
            a, b = conversion(ch.unit, unit)
            if abs(a - k) > 1e-9 * abs(k) or b != 0.0:
                raise MappingError(
                    f"{what} is logged in {show_unit(declared)!r} ({source}) but the mapping "
                    f"says unit = {ch.unit!r}: leave `unit` out to use the log's, or use "
                    f"`scale` to correct a wrong declaration", path=mapping.path, field=where)
    return ch


def _check_time_source(mapping: Mapping, kind: str) -> None:
    ok = ("log_time", "TimeUS") if kind == "dataflash" else ("log_time", "_timestamp")
    if mapping.time_source not in ok:
        what = "TimeUS (us since boot)" if kind == "dataflash" else \
            "the tlog's own timestamps (_timestamp)"
        raise MappingError(f"time of an ArduPilot {kind} log is {what}; "
                           f"[time] source {mapping.time_source!r} is not supported",
                           path=mapping.path, field="time.source")


def _read_bytes(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise LogFormatError("file not found", path=path) from None
    except IsADirectoryError:
        raise LogFormatError("is a directory, not a log file", path=path) from None
    if not data:
        raise LogFormatError("empty file", path=path)
    return data


# ============================================================================ DataFlash
@dataclass
class _DFType:
    """One FMT definition and the offsets of its messages."""

    type_id: int
    name: str
    length: int  # bytes, with the 3-byte header
    format: str
    columns: list[str]
    dtype: np.dtype | None  # None: a format the table does not know (counted, not decoded)
    mults: list[float | None]
    offsets: list[int] = field(default_factory=list)
    unit_ids: str = ""
    mult_ids: str = ""

    @property
    def instance_field(self) -> str | None:
        """The column FMTU marks as the instance (``#``), e.g. BARO ``I``, XKF1 ``C``; in a
        log without FMTU the usual instance column names (``I``, ``Instance``, ``C``)."""
        if not self.unit_ids:
            return next((c for c in ("I", "Instance", "C") if c in self.columns), None)
        i = self.unit_ids.find("#")
        return self.columns[i] if 0 <= i < len(self.columns) else None


def _df_type(type_id: int, name: str, length: int, fmt: str, columns: list[str]) -> _DFType:
    from pymavlink.DFReader import FORMAT_TO_STRUCT

    fields, mults = [], []
    ok = len(fmt) == len(columns) and len(set(columns)) == len(columns)
    for c, col in zip(fmt, columns, strict=False):
        spec = FORMAT_TO_STRUCT.get(c)
        if spec is None:
            ok = False
            break
        code, mult, _ = spec
        fields.append((col, _NUMPY.get(code) or f"S{int(code[:-1])}"))
        mults.append(mult)
    dtype = None
    if ok:
        dtype = np.dtype(fields)
        if dtype.itemsize != length - 3:
            dtype = None  # FMT Length disagrees with its format: frame it, never decode it
    return _DFType(type_id, name, length, fmt, columns, dtype, mults)


@dataclass
class _DataFlash:
    """A scanned DataFlash log: message types, offsets, units, corruption counts."""

    path: Path
    data: bytes
    types: list[_DFType]
    unit_lookup: dict[str, str]
    mult_lookup: dict[str, float]
    bad_regions: int  # runs of bytes outside any record (skipped)
    bad_bytes: int
    padding_bytes: int  # 0x00 / 0xFF at the end (block-log padding)
    unknown: Counter  # header with a type id no FMT defined
    truncated: str | None = None  # the file ends inside this record (what was read is kept)

    def by_name(self, name: str) -> list[_DFType]:
        return [t for t in self.types if t.name == name and t.offsets]

    def rows(self, t: _DFType) -> np.ndarray:
        """The messages of one definition as a structured array."""
        if t.dtype is None:
            raise LogFormatError(f"{t.name} has format {t.format!r} with {len(t.columns)} "
                                 f"columns and length {t.length}, which do not agree: cannot "
                                 f"decode it", path=self.path)
        d, n = self.data, t.length
        body = b"".join([d[o + 3:o + n] for o in t.offsets])
        return np.frombuffer(body, dtype=t.dtype)

    def column(self, t: _DFType, col: str, rows: np.ndarray | None = None) -> np.ndarray:
        """One numeric column in float64, format multipliers applied (as pymavlink)."""
        rows = self.rows(t) if rows is None else rows
        raw = rows[col]
        if raw.dtype.kind == "S":
            raise TypeError(col)
        out = raw.astype(np.float64)
        mult = t.mults[t.columns.index(col)]
        if mult is not None:
            # dividing by 100 or 1e7 is what pymavlink does (more exact than * 0.01)
            out = out / round(1.0 / mult) if 0.0 < mult < 1.0 else out * mult
        return out

    def text(self, t: _DFType, col: str) -> list[str]:
        return [v.split(b"\0", 1)[0].decode("utf-8", "replace") for v in self.rows(t)[col]]

    def unit(self, t: _DFType, col: str) -> Unit | None:
        """Declared unit of a column from FMTU/UNIT/MULT, as (pint unit, factor)."""
        i = t.columns.index(col)
        if i >= len(t.unit_ids):
            return None
        label = self.unit_lookup.get(t.unit_ids[i])
        base = pint_unit(label) if label is not None else None
        if base is None:
            return None
        if t.mults[i] is not None:  # the format char carries the multiplier: already applied
            return base
        mid = t.mult_ids[i] if i < len(t.mult_ids) else "-"
        if mid == "?":
            return None  # "unknown multiplier"
        k = self.mult_lookup.get(mid, 0.0)
        return base if k in (0.0, 1.0) else (base[0], base[1] * k)

    def time_us(self, t: _DFType, rows: np.ndarray) -> np.ndarray | None:
        if "TimeUS" in t.columns:
            return rows["TimeUS"].astype(np.int64)
        if "TimeMS" in t.columns:  # logs before 2015
            return rows["TimeMS"].astype(np.int64) * 1000
        return None


def _padding(tail: bytes) -> bool:
    return tail.count(0) == len(tail) or tail.count(0xFF) == len(tail)


def scan_dataflash(path: Path, progress: Progress | None = None) -> _DataFlash:
    """Frame every record of a DataFlash log; a file cut inside a record is read up to the
    cut (``truncated`` says where)."""
    import struct

    data = _read_bytes(path)
    n = len(data)
    fmt_t = _df_type(FMT_ID, "FMT", FMT_LEN, "BBnNZ", ["Type", "Length", "Name", "Format",
                                                       "Columns"])
    current: dict[int, _DFType] = {FMT_ID: fmt_t}
    types = [fmt_t]
    unknown: Counter = Counter()
    bad_regions = bad_bytes = padding = 0
    unpack_fmt = struct.Struct("<BB4s16s64s").unpack_from
    pos, next_progress = 0, _PROGRESS_STEP
    truncated = None
    while pos < n:
        if progress and pos >= next_progress:
            progress(pos, n)
            next_progress = pos + _PROGRESS_STEP
        if data[pos] != 0xA3 or pos + 2 >= n or data[pos + 1] != 0x95:
            nxt = data.find(DATAFLASH_HEAD, pos + 1)
            nxt = n if nxt < 0 else nxt
            if nxt == n and _padding(data[pos:]):
                padding += n - pos
            else:
                bad_regions += 1
                bad_bytes += nxt - pos
            pos = nxt
            continue
        t = current.get(data[pos + 2])
        if t is None:
            unknown[f"type id {data[pos + 2]}"] += 1
            nxt = data.find(DATAFLASH_HEAD, pos + 3)
            pos = n if nxt < 0 else nxt
            continue
        if pos + t.length > n:
            truncated = (f"truncated DataFlash log: the last {t.name} message at byte {pos} "
                         f"needs {t.length} bytes, the file has {n - pos} left")
            break
        t.offsets.append(pos)
        if t is fmt_t:
            tid, length, name, fmt, cols = unpack_fmt(data, pos + 3)
            name_s = name.split(b"\0", 1)[0].decode("ascii", "replace")
            fmt_s = fmt.split(b"\0", 1)[0].decode("ascii", "replace")
            cols_s = cols.split(b"\0", 1)[0].decode("ascii", "replace")
            old = current.get(tid)
            if tid != FMT_ID and length >= 3 and (
                    old is None or (old.name, old.length, old.format) != (name_s, length, fmt_s)):
                new = _df_type(tid, name_s, length, fmt_s, cols_s.split(",") if cols_s else [])
                current[tid] = new
                types.append(new)
        pos += t.length
    if progress:
        progress(n, n)
    log = _DataFlash(path, data, types, {}, {}, bad_regions, bad_bytes, padding, unknown,
                     truncated)
    _units(log)
    return log


def _units(log: _DataFlash) -> None:
    """Fill the unit tables from UNIT, MULT and FMTU messages (ids -> labels, multipliers)."""
    for t in log.by_name("UNIT"):
        if t.dtype is not None and {"Id", "Label"} <= set(t.columns):
            rows = log.rows(t)
            for i, label in zip(rows["Id"], log.text(t, "Label"), strict=True):
                log.unit_lookup[chr(int(i))] = label
    for t in log.by_name("MULT"):
        if t.dtype is not None and {"Id", "Mult"} <= set(t.columns):
            rows = log.rows(t)
            for i, k in zip(rows["Id"], rows["Mult"], strict=True):
                log.mult_lookup[chr(int(i))] = float(f"{float(k):.7g}")  # floats logged as double
    by_id: dict[int, list[_DFType]] = {}
    for t in log.types:
        by_id.setdefault(t.type_id, []).append(t)
    for t in log.by_name("FMTU"):
        if t.dtype is None or not {"FmtType", "UnitIds", "MultIds"} <= set(t.columns):
            continue
        rows = log.rows(t)
        for tid, uids, mids in zip(rows["FmtType"], log.text(t, "UnitIds"),
                                   log.text(t, "MultIds"), strict=True):
            for target in by_id.get(int(tid), []):
                target.unit_ids, target.mult_ids = uids, mids


def _gps_offset_ns(log: _DataFlash) -> int | None:
    """UTC ns minus TimeUS ns from GPS messages with a fix (median over them), or None."""
    offsets = []
    for t in log.by_name("GPS"):
        if t.dtype is None or not {"GWk", "GMS", "TimeUS"} <= set(t.columns):
            continue
        rows = log.rows(t)
        ok = rows["GWk"] > 0
        if "Status" in t.columns:
            ok &= rows["Status"] >= 3  # 3D fix
        inst = t.instance_field
        if inst is not None:
            ok &= rows[inst] == 0
        if ok.any():
            gps_ms = (GPS_EPOCH_S - GPS_LEAP_S) * 1000 + rows["GWk"][ok].astype(
                np.int64) * 604_800_000 + rows["GMS"][ok].astype(np.int64)
            offsets.append(gps_ms * 10**6 - rows["TimeUS"][ok].astype(np.int64) * 1000)
    if not offsets:
        return None
    return int(np.median(np.concatenate(offsets)))


def _read_dataflash(path: Path, mapping: Mapping, report: Any, progress: Progress | None
                    ) -> tuple[list[Stream], dict[str, ChannelMap], bool, dict[str, dict]]:
    log = scan_dataflash(path, progress)
    _report_corruption_df(log, report)
    offset = _gps_offset_ns(log)
    streams, resolved, info = [], {}, {}
    for req in _requests(mapping, "dataflash").values():
        defs = log.by_name(req.name)
        first_ch = req.channels[0][0]
        where = f"{_section(first_ch)}.{first_ch.name}.source"
        if not defs:
            names = sorted({t.name for t in log.types if t.offsets})
            raise MappingError(f"message {req.name!r} not in the log (types: "
                               f"{', '.join(names)})", path=path, field=where)
        times, cols, count = [], {ch.name: [] for ch, _ in req.channels}, 0
        for t in defs:
            rows = log.rows(t)
            inst = t.instance_field
            if req.instance is not None:
                if inst is None:
                    raise MappingError(f"{req.name} has no instance field in this log: map "
                                       f"'{req.name}:...'", path=path, field=where)
                vals = rows[inst]
                try:
                    want = req.instance.encode() if vals.dtype.kind == "S" else float(
                        req.instance)
                except ValueError:
                    raise MappingError(f"instance {req.instance!r} of {req.name} is not a "
                                       f"number", path=path, field=where) from None
                keep = vals == want
                if not keep.any():
                    raise MappingError(f"{req.name} has no instance {inst} = {req.instance} "
                                       f"(instances: {_uniq(vals)})", path=path, field=where)
                rows = rows[keep]
            elif inst is not None and len(np.unique(rows[inst])) > 1:
                raise _instance_error(req.name, inst, _uniq(rows[inst]), where, mapping.path)
            tus = log.time_us(t, rows)
            if tus is None:
                raise MappingError(f"{req.name} has no TimeUS column: it cannot be put on a "
                                   f"time base", path=path, field=where)
            times.append(tus)
            count += len(rows)
            for ch, ops in req.channels:
                col = str(ops[0])
                if col not in t.columns:
                    raise _field_error(req.name, col, list(t.columns), ch, path)
                try:
                    raw = log.column(t, col, rows)
                except TypeError:
                    raise MappingError(f"{req.name}.{col} is text, not a number", path=path,
                                       field=f"{_section(ch)}.{ch.name}.source") from None
                if ch.name not in resolved:
                    resolved[ch.name] = _resolve(ch, log.unit(t, col), f"{req.name}.{col}",
                                                 "log's FMTU", mapping)
                cols[ch.name].append(raw)
        time_ns = np.concatenate(times) * 1000
        if offset is not None:
            time_ns = time_ns + offset
        columns = {}
        for ch, _ in req.channels:
            a, b = resolved[ch.name].si_scale_offset
            columns[ch.name] = np.concatenate(cols[ch.name]) * a + b
        streams.append(Stream(req.key, time_ns, columns, f"{req.key}:TimeUS", count, "TimeUS"))
        info[req.key] = {"units": {ch.name: show_unit(log.unit(defs[0], str(ops[0])))
                                   for ch, ops in req.channels}}
    report.rows_read = sum(s.count for s in streams)
    return streams, resolved, offset is not None, info


def _section(ch: ChannelMap) -> str:
    return "channels" if ch.name in CHANNELS else "extra"


def _uniq(values: np.ndarray) -> list[Any]:
    out = []
    for v in np.unique(values):
        out.append(v.decode("utf-8", "replace") if isinstance(v, bytes) else v.item())
    return out


def _report_corruption_df(log: _DataFlash, report: Any) -> None:
    report.count_cut(log.truncated)
    if log.bad_regions:
        report.bad_data += log.bad_regions
        report.bad_data_detail["unframed bytes skipped (runs)"] = log.bad_regions
        report.bad_data_detail["unframed bytes skipped (bytes)"] = log.bad_bytes
    for k, v in log.unknown.items():
        report.unknown_messages[k] = report.unknown_messages.get(k, 0) + v


def _firmware(texts: list[str]) -> str | None:
    return next((s for s in texts if _FIRMWARE.match(s)), None)


def _survey(time_ns: np.ndarray, interleaved: bool) -> dict[str, Any]:
    """Dropped messages of one message type; not surveyed when several instances or senders
    interleave (``ingest`` surveys each mapped instance)."""
    if interleaved:
        return {"period_s": None, "regular": None, **UNSURVEYED}
    return drop_survey(np.unique(time_ns), clock_jump_s=DEFAULT_CLOCK_JUMP_S)


EVENT_TYPES = frozenset({"FMT", "FMTU", "UNIT", "MULT", "PARM", "MSG", "EV", "MODE", "ARM",
                         "ERR", "VER", "FILE", "CMD", "ORGN"})
"""DataFlash records written on events (format, units, parameters, messages, modes): no rate,
and they do not set the log's duration (ArduPilot writes PARM and MSG long after the last data)."""


def dataflash_info(path: Path) -> dict[str, Any]:
    """Message types of a DataFlash log: counts, rates, fields with units, firmware, time."""
    log = scan_dataflash(path)
    per: dict[str, dict[str, Any]] = {}
    t_all: list[np.ndarray] = []
    for t in log.types:
        if not t.offsets:
            continue
        e = per.setdefault(t.name, {"name": t.name, "messages": 0, "times": [], "fields": [],
                                    "instances": None, "format": t.format})
        e["messages"] += len(t.offsets)
        if not e["fields"]:
            e["fields"] = [{"name": c, "unit": show_unit(log.unit(t, c))} for c in t.columns]
        if t.dtype is None:
            continue
        rows = log.rows(t)
        tus = log.time_us(t, rows)
        if tus is not None:
            e["times"].append(tus)
            if t.name not in EVENT_TYPES:
                t_all.append(tus)
        inst = t.instance_field
        if inst is not None:
            counts = e["instances"] or {}
            vals, n = np.unique(rows[inst], return_counts=True)
            for v, k in zip(_uniq(vals), n, strict=True):
                counts[str(v)] = counts.get(str(v), 0) + int(k)
            e["instances"] = counts
    texts = [s for t in log.by_name("MSG") if t.dtype is not None and "Message" in t.columns
             for s in log.text(t, "Message")]
    t0 = min(int(a.min()) for a in t_all) if t_all else None
    t1 = max(int(a.max()) for a in t_all) if t_all else None
    types = []
    for e in per.values():
        ts = np.sort(np.concatenate(e.pop("times"))) if e["times"] else np.empty(0, np.int64)
        span = (ts[-1] - ts[0]) / 1e6 if len(ts) > 1 else 0.0
        rate = None if e["name"] in EVENT_TYPES else round((len(ts) - 1) / span, 6) if span > 0 else 0.0
        types.append({**e, "rate_hz": rate,
                      "first_s": None if not len(ts) else ts[0] / 1e6,
                      "last_s": None if not len(ts) else ts[-1] / 1e6,
                      **_survey(ts * 1000, len(e["instances"] or {}) > 1)})
    offset = _gps_offset_ns(log)
    messages = sum(e["messages"] for e in types)
    return {
        "format": "dataflash",
        "path": str(path),
        "bytes": len(log.data),
        "firmware": _firmware(texts),
        "frame": next((s[7:] for s in texts if s.startswith("Frame: ")), None),
        "messages": messages + sum(log.unknown.values()),
        "types": len(types),
        "time": "TimeUS (s since boot)",
        "start_time_utc": None if offset is None or t0 is None else utc_iso(t0 * 1000 + offset),
        "first_s": None if t0 is None else t0 / 1e6,
        "last_s": None if t1 is None else t1 / 1e6,
        "duration_s": 0.0 if t0 is None else (t1 - t0) / 1e6,  # data records only
        "bad_data": log.bad_regions + bool(log.truncated),
        "truncated": log.truncated,
        "bad_bytes": log.bad_bytes,
        "padding_bytes": log.padding_bytes,
        "unknown_messages": dict(log.unknown),
        "message_types": sorted(types, key=lambda e: e["name"]),
    }


# ============================================================================ tlog
@dataclass
class _Tlog:
    """A scanned telemetry log: per message type its times, senders and (wanted) messages."""

    records: int = 0
    counts: Counter = field(default_factory=Counter)
    times: dict[str, list[int]] = field(default_factory=dict)  # us since the epoch
    senders: dict[str, Counter] = field(default_factory=dict)  # "sys/comp" -> messages
    messages: dict[str, list[tuple[int, str, Any]]] = field(default_factory=dict)  # wanted
    classes: dict[str, Any] = field(default_factory=dict)
    instances: dict[str, Counter] = field(default_factory=dict)  # multi-instance types
    bad_data: Counter = field(default_factory=Counter)  # reason -> count
    unknown: Counter = field(default_factory=Counter)
    truncated: str | None = None  # the file ends inside a record (what was read is kept)


def _dialect() -> Any:
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


def _bad_reason(reason: str, dialect: Any) -> str:
    m = _CRC_REASON.match(reason)
    if m:
        cls = dialect.mavlink_map.get(int(m.group(1)))
        return f"bad CRC: {cls.msgname if cls else 'msgid ' + m.group(1)}"
    return reason.split(":")[0][:60]


def scan_tlog(path: Path, wanted: set[str] | None = None, progress: Progress | None = None
              ) -> _Tlog:
    """Decode every record of a tlog (CRC-checked); keep the messages of ``wanted`` types
    (all if None). A file that ends inside a record is read up to it (``truncated``)."""
    dia = _dialect()
    parser = dia.MAVLink(None)
    data = _read_bytes(path)
    n = len(data)
    out = _Tlog()
    last_us: int | None = None
    pos, next_progress = 0, _PROGRESS_STEP
    markers = re.compile(b"[\xfe\xfd]")
    while pos < n:
        if progress and pos >= next_progress:
            progress(pos, n)
            next_progress = pos + _PROGRESS_STEP
        p = pos + 8
        if p + 3 > n:
            out.truncated = _cut(pos, n, 11)
            break
        marker, plen = data[p], data[p + 1]
        if marker not in MAVLINK_MARKERS:
            pos = _resync(data, pos, last_us, markers)
            out.records += 1
            out.bad_data["bad prefix (bytes skipped)"] += 1
            continue
        size = 8 + plen if marker == 0xFE else 12 + plen + (13 if data[p + 2] & 1 else 0)
        if p + size > n:
            out.truncated = _cut(pos, n, 8 + size)
            break
        us = int.from_bytes(data[pos:p], "big")
        pos = p + size
        out.records += 1
        try:
            msg = parser.decode(bytearray(data[p:pos]))
        except dia.MAVError as err:
            out.bad_data[_bad_reason(err.message, dia)] += 1
            continue
        name = msg.get_type()
        if isinstance(msg, dia.MAVLink_unknown):
            out.unknown[name] += 1
            continue
        last_us = us
        out.counts[name] += 1
        out.times.setdefault(name, []).append(us)
        sender = f"{msg.get_srcSystem()}/{msg.get_srcComponent()}"
        out.senders.setdefault(name, Counter())[sender] += 1
        if name not in out.classes:
            out.classes[name] = type(msg)
        inst = msg.instance_field
        if inst is not None:
            out.instances.setdefault(name, Counter())[_instance_value(getattr(msg, inst))] += 1
        if wanted is None or name in wanted:
            out.messages.setdefault(name, []).append((us, sender, msg))
    if progress:
        progress(n, n)
    return out


def _cut(pos: int, n: int, need: int) -> str:
    return (f"truncated MAVLink telemetry log: the last record at byte {pos} is cut short "
            f"({n - pos} of {need} bytes)")


def _resync(data: bytes, pos: int, last_us: int | None, markers: re.Pattern) -> int:
    """Next record start after unframed bytes: a packet marker after a plausible timestamp."""
    for m in markers.finditer(data, pos + 9):
        q = m.start() - 8
        us = int.from_bytes(data[q:q + 8], "big")
        if (abs(us - last_us) <= _RESYNC_WINDOW_US if last_us is not None
                else _TLOG_MIN_US <= us <= _TLOG_MAX_US):
            return q
    return len(data)


def _mav_label(cls: Any, fname: str) -> str | None:
    """The unit of a MAVLink field as its XML definition spells it (``"cdegC"``), or None."""
    return (getattr(cls, "fieldunits_by_name", None) or {}).get(fname)


def _mav_unit(cls: Any, fname: str) -> Unit | None:
    label = _mav_label(cls, fname)
    return None if label is None else pint_unit(label)


def _value(msg: Any, ops: list[str | int]) -> float:
    obj: Any = msg
    try:
        for op in ops:
            obj = obj[op] if isinstance(op, int) else getattr(obj, op)
        return float(obj)
    except (IndexError, TypeError, ValueError, AttributeError):
        return np.nan


def _instance_value(v: Any) -> str:
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    return str(v).rstrip("\0")


def _pick_sender(senders: Counter) -> str:
    """The autopilot (component 1) if it sent the message, else the busiest sender."""
    auto = [s for s in senders if s.endswith("/1")]
    return max(auto or senders, key=lambda s: senders[s])


def _read_tlog(path: Path, mapping: Mapping, report: Any, progress: Progress | None
               ) -> tuple[list[Stream], dict[str, ChannelMap], bool, dict[str, dict]]:
    reqs = _requests(mapping, "tlog")
    log = scan_tlog(path, {r.name for r in reqs.values()}, progress)
    _report_corruption_tlog(log, report)
    streams, resolved, info = [], {}, {}
    for req in reqs.values():
        first_ch = req.channels[0][0]
        where = f"{_section(first_ch)}.{first_ch.name}.source"
        msgs = log.messages.get(req.name)
        if not msgs:
            raise MappingError(f"message {req.name!r} not in the log (types: "
                               f"{', '.join(sorted(log.counts))})", path=path, field=where)
        cls = log.classes[req.name]
        sender = _pick_sender(log.senders[req.name])
        others = sum(1 for _, s, _ in msgs if s != sender)
        msgs = [m for m in msgs if m[1] == sender]
        inst = getattr(cls, "instance_field", None)
        if req.instance is not None:
            if inst is None:
                raise MappingError(f"{req.name} is not a multi-instance message: map "
                                   f"'{req.name}:...'", path=path, field=where)
            msgs = [m for m in msgs if _instance_value(getattr(m[2], inst)) == req.instance]
            if not msgs:
                vals = sorted({_instance_value(getattr(m[2], inst))
                               for m in log.messages[req.name]})
                raise MappingError(f"{req.name} has no instance {inst} = {req.instance} "
                                   f"(instances: {', '.join(vals)})", path=path, field=where)
        elif inst is not None:
            vals = sorted({_instance_value(getattr(m[2], inst)) for m in msgs})
            if len(vals) > 1:
                raise _instance_error(req.name, inst, vals, where, mapping.path)
        time_ns = np.array([m[0] for m in msgs], dtype=np.int64) * 1000
        columns = {}
        for ch, ops in req.channels:
            fname = str(ops[0])
            if fname not in cls.fieldnames:
                raise _field_error(req.name, fname, list(cls.fieldnames), ch, path)
            raw = np.array([_value(m[2], ops) for m in msgs], dtype=np.float64)
            if np.isnan(raw).all():
                raise MappingError(f"{req.name}.{ch.field_path} is not a number in any of "
                                   f"{len(msgs)} messages", path=path,
                                   field=f"{_section(ch)}.{ch.name}.source")
            if ch.name not in resolved:
                resolved[ch.name] = _resolve(ch, _mav_unit(cls, fname),
                                             f"{req.name}.{fname}", "MAVLink definition",
                                             mapping)
            a, b = resolved[ch.name].si_scale_offset
            columns[ch.name] = raw * a + b
        streams.append(Stream(req.key, time_ns, columns, f"{req.key}:_timestamp", len(msgs),
                              "tlog timestamp"))
        info[req.key] = {"sender": sender, "units": {
            ch.name: _mav_label(cls, str(ops[0])) for ch, ops in req.channels}}
        if others:
            info[req.key]["other_senders_ignored"] = others
    report.rows_read = sum(s.count for s in streams)
    return streams, resolved, True, info


def _report_corruption_tlog(log: _Tlog, report: Any) -> None:
    report.count_cut(log.truncated)
    for k, v in log.bad_data.items():
        report.bad_data += v
        report.bad_data_detail[k] = report.bad_data_detail.get(k, 0) + v
    for k, v in log.unknown.items():
        report.unknown_messages[k] = report.unknown_messages.get(k, 0) + v


def _version(v: int) -> str:
    kind = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}.get(v & 0xFF, "")
    return f"V{v >> 24}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF} {kind}".strip()


def tlog_info(path: Path) -> dict[str, Any]:
    """Message types of a tlog: counts, rates, senders, fields with units, firmware, time."""
    log = scan_tlog(path, {"STATUSTEXT", "AUTOPILOT_VERSION"})
    texts = [_instance_value(m[2].text) for m in log.messages.get("STATUSTEXT", [])]
    firmware = _firmware(texts)
    if firmware is None and log.messages.get("AUTOPILOT_VERSION"):
        firmware = _version(int(log.messages["AUTOPILOT_VERSION"][0][2].flight_sw_version))
    starts = [t[0] for t in log.times.values()]
    t0 = min(starts) if starts else None
    t1 = max(t[-1] for t in log.times.values()) if starts else None
    types = []
    for name, count in log.counts.items():
        ts = np.sort(np.array(log.times[name], dtype=np.int64))
        span = (ts[-1] - ts[0]) / 1e6 if len(ts) > 1 else 0.0
        cls = log.classes[name]
        types.append({
            "name": name,
            "messages": count,
            "rate_hz": round((count - 1) / span, 6) if span > 0 else 0.0,
            "first_s": (ts[0] - t0) / 1e6,
            "last_s": (ts[-1] - t0) / 1e6,
            "senders": dict(log.senders[name].most_common()),
            "instance_field": getattr(cls, "instance_field", None),
            "instances": dict(sorted(log.instances[name].items())) if name in log.instances
            else None,
            "fields": [{"name": f, "unit": _mav_label(cls, f)} for f in cls.fieldnames],
            **_survey(ts * 1000, len(log.instances.get(name, ())) > 1
                      or len(log.senders[name]) > 1),
        })
    return {
        "format": "tlog",
        "path": str(path),
        "bytes": path.stat().st_size,
        "firmware": firmware,
        "frame": next((s[7:] for s in texts if s.startswith("Frame: ")), None),
        "messages": log.records,
        "types": len(types),
        "time": "tlog timestamps (UTC receive time)",
        "start_time_utc": None if t0 is None else utc_iso(t0 * 1000),
        "duration_s": 0.0 if t0 is None else (t1 - t0) / 1e6,
        "bad_data": sum(log.bad_data.values()) + bool(log.truncated),
        "truncated": log.truncated,
        "bad_data_detail": dict(log.bad_data.most_common()),
        "unknown_messages": dict(log.unknown),
        "message_types": sorted(types, key=lambda e: -e["messages"]),
    }


# ============================================================================ entry points
EXAMPLE_MAPPINGS = {"dataflash": "ardusub-bin.map.toml", "tlog": "ardusub-tlog.map.toml"}
"""The bundled mappings of a BlueROV2's ArduSub logs (in docs/examples/), per format."""


def example_mapping(fmt: str) -> Path:
    """The bundled ArduSub mapping of a ``"dataflash"`` or ``"tlog"`` log."""
    return REPO_ROOT / "docs" / "examples" / EXAMPLE_MAPPINGS[fmt]


def read_ardupilot_log(path: Path, fmt: str, mapping: Mapping | None, report: Any,
                       progress: Progress | None = None
                       ) -> tuple[list[Stream], Mapping, bool, dict[str, dict]]:
    """Read the mapped messages of a ``.BIN`` (``fmt="dataflash"``) or ``.tlog``.

    Returns ``(streams, mapping with the log's units filled in, absolute_time, stream info)``;
    ``report`` gets ``rows_read``, ``bad_data`` and ``unknown_messages``.
    """
    if mapping is None:
        raise MappingError(f"an ArduPilot log needs a mapping: give --map MAPPING.toml (e.g. "
                           f"docs/examples/{EXAMPLE_MAPPINGS[fmt]}, see docs/log-schema.md)",
                           path=path)
    _check_time_source(mapping, fmt)
    reader = _read_dataflash if fmt == "dataflash" else _read_tlog
    streams, resolved, absolute, info = reader(path, mapping, report, progress)
    channels = {n: resolved.get(n, c) for n, c in mapping.channels.items()}
    return streams, replace(mapping, channels=channels), absolute, info


def ardupilot_info(path: Path, fmt: str) -> dict[str, Any]:
    """:func:`dataflash_info` or :func:`tlog_info`."""
    return dataflash_info(path) if fmt == "dataflash" else tlog_info(path)


# ============================================================================ events
_MAV_TYPE = {"ArduSub": 12, "ArduCopter": 2, "ArduHeli": 4, "ArduPlane": 1, "ArduRover": 10,
             "Rover": 10, "AntennaTracker": 5, "Blimp": 31}
"""Firmware name -> MAV_TYPE (for the mode names of a DataFlash log, which has no HEARTBEAT)."""
SEVERITY = ("emergency", "alert", "critical", "error", "warning", "notice", "info", "debug")
"""MAVLink MAV_SEVERITY 0..7."""
_EV_ARMED, _EV_DISARMED = 10, 11  # DataFlash EV ids (AP_Logger LogEvent)


@dataclass
class ArduPilotLog:
    """What an ArduPilot log holds besides the mapped channels: what Flight Review shows.

    Times are s since ``t0_us`` (the first battery, output or attitude record, which is
    where an ingested table's time starts), so events before it are negative.
    ``battery``: ``t`` [s], ``voltage`` [V], ``current`` [A], ``consumed`` [C] (charge
    drawn, as logged; NaN where the log does not give it). ``outputs``: ``t`` [s] and one
    array per output channel ``"1"``, ``"2"``, ... [s] (PWM pulse widths in seconds, SI).
    ``truncated``: why the file ends inside a record, or None.
    """

    format: str
    firmware: str | None
    parameters: dict[str, float]
    defaults: dict[str, float]
    modes: list[tuple[float, int, str]]  # (t, mode number, name)
    armed: list[tuple[float, bool]]
    messages: list[tuple[float, str, str]]  # (t, severity, text)
    battery: dict[str, np.ndarray]
    outputs: dict[str, np.ndarray]
    t0_us: int
    truncated: str | None = None


def _mode_names(mav_type: int | None) -> dict[int, str]:
    from pymavlink import mavutil

    return dict(mavutil.mode_mapping_bynumber(mav_type) or {}) if mav_type is not None else {}


def _mode_name(names: dict[int, str], number: int) -> str:
    return names.get(number, f"mode {number}")


def _fw_type(firmware: str | None) -> int | None:
    m = _FIRMWARE.match(firmware or "")
    return _MAV_TYPE.get(m.group(1)) if m else None


def _dataflash_events(path: Path) -> ArduPilotLog:
    log = scan_dataflash(path)

    def rows(name: str, *need: str) -> list[tuple[_DFType, np.ndarray]]:
        return [(t, log.rows(t)) for t in log.by_name(name)
                if t.dtype is not None and set(need) <= set(t.columns)]

    texts = [(int(r["TimeUS"]), s) for t, rr in rows("MSG", "TimeUS", "Message")
             for r, s in zip(rr, log.text(t, "Message"), strict=True)]
    firmware = _firmware([s for _, s in texts])
    starts = [int(rr["TimeUS"].min()) for n in ("BAT", "RCOU", "ATT")
              for _, rr in rows(n, "TimeUS") if len(rr)]
    t0 = min(starts) if starts else min((u for u, _ in texts), default=0)

    def sec(us: Any) -> Any:
        return (np.asarray(us, dtype=np.int64) - t0) / 1e6

    params: dict[str, float] = {}
    defaults: dict[str, float] = {}
    for t, rr in rows("PARM", "Name", "Value"):
        for name, r in zip(log.text(t, "Name"), rr, strict=True):
            params[name] = float(r["Value"])
            if "Default" in t.columns and np.isfinite(r["Default"]):
                defaults[name] = float(r["Default"])
    names = _mode_names(_fw_type(firmware))
    modes = sorted((float(sec(r["TimeUS"])), int(r["Mode"]), _mode_name(names, int(r["Mode"])))
                   for _, rr in rows("MODE", "TimeUS", "Mode") for r in rr)
    armed = [(float(sec(r["TimeUS"])), bool(r["ArmState"]))
             for _, rr in rows("ARM", "TimeUS", "ArmState") for r in rr]
    if not armed:
        armed = [(float(sec(r["TimeUS"])), int(r["Id"]) == _EV_ARMED)
                 for _, rr in rows("EV", "TimeUS", "Id") for r in rr
                 if int(r["Id"]) in (_EV_ARMED, _EV_DISARMED)]
    battery: dict[str, np.ndarray] = {}
    for t, rr in rows("BAT", "TimeUS", "Volt"):
        inst = t.instance_field
        if inst is not None:
            rr = rr[rr[inst] == np.min(rr[inst])]  # the first battery monitor
        battery = {"t": sec(rr["TimeUS"])}
        for key, col, si, usual in (("voltage", "Volt", "V", ("V", 1.0)),
                                    ("current", "Curr", "A", ("A", 1.0)),
                                    ("consumed", "CurrTot", "C", ("mA*h", 1.0))):
            if col not in t.columns:
                battery[key] = np.full(len(rr), np.nan)
                continue
            unit, k = log.unit(t, col) or usual  # FMTU's, else ArduPilot's usual unit
            a, b = conversion(unit, si)
            battery[key] = log.column(t, col, rr) * k * a + b
        break
    outputs: dict[str, np.ndarray] = {}
    for t, rr in rows("RCOU", "TimeUS"):
        outputs = {"t": sec(rr["TimeUS"])}
        for c in t.columns:
            if re.fullmatch(r"C\d+", c):
                outputs[c[1:]] = log.column(t, c, rr) * 1e-6  # us -> s
        break
    return ArduPilotLog("dataflash", firmware, params, defaults, modes, armed,
                        [(float(sec(u)), "", s) for u, s in sorted(texts)], battery, outputs,
                        t0, log.truncated)


def _tlog_events(path: Path) -> ArduPilotLog:
    wanted = {"PARAM_VALUE", "HEARTBEAT", "STATUSTEXT", "SYS_STATUS", "BATTERY_STATUS",
              "SERVO_OUTPUT_RAW", "AUTOPILOT_VERSION"}
    log = scan_tlog(path, wanted)
    msgs = log.messages

    def auto(name: str) -> list[tuple[int, Any]]:
        """The autopilot's messages of one type: (us, message)."""
        got = msgs.get(name, [])
        if not got:
            return []
        sender = _pick_sender(Counter(s for _, s, _ in got))
        return [(us, m) for us, s, m in got if s == sender]

    starts = [v[0][0] for v in (auto("SYS_STATUS"), auto("SERVO_OUTPUT_RAW"), auto("HEARTBEAT"))
              if v]
    t0 = min(starts) if starts else 0

    def sec(us: Any) -> Any:
        return (np.asarray(us, dtype=np.int64) - t0) / 1e6

    texts = [(us, int(m.severity), _instance_value(m.text)) for us, m in auto("STATUSTEXT")]
    firmware = _firmware([s for *_, s in texts])
    if firmware is None and auto("AUTOPILOT_VERSION"):
        firmware = _version(int(auto("AUTOPILOT_VERSION")[0][1].flight_sw_version))
    params = {_instance_value(m.param_id): float(m.param_value) for _, m in auto("PARAM_VALUE")}
    modes: list[tuple[float, int, str]] = []
    armed: list[tuple[float, bool]] = []
    for us, m in auto("HEARTBEAT"):
        names = _mode_names(int(m.type))
        num, arm = int(m.custom_mode), bool(m.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED
        if not modes or modes[-1][1] != num:
            modes.append((float(sec(us)), num, _mode_name(names, num)))
        if not armed or armed[-1][1] != arm:
            armed.append((float(sec(us)), arm))
    battery: dict[str, np.ndarray] = {}
    sys = auto("SYS_STATUS")
    if sys:
        us = np.array([u for u, _ in sys])
        volt = np.array([m.voltage_battery for _, m in sys], dtype=float)
        curr = np.array([m.current_battery for _, m in sys], dtype=float)
        battery = {"t": sec(us), "voltage": np.where(volt == 65535, np.nan, volt * 1e-3),
                   "current": np.where(curr < 0, np.nan, curr * 1e-2)}  # mV, cA; -1: none
        bs = [(u, m) for u, m in auto("BATTERY_STATUS") if int(m.id) == 0]
        if bs:
            used = np.array([m.current_consumed for _, m in bs], dtype=float)
            used = np.where(used < 0, np.nan, used * 3.6)  # mAh -> C; -1: not measured
            battery["consumed"] = np.interp(battery["t"], sec([u for u, _ in bs]), used,
                                            left=np.nan, right=np.nan)
        else:
            battery["consumed"] = np.full(len(us), np.nan)
    outputs: dict[str, np.ndarray] = {}
    srv = [(u, m) for u, m in auto("SERVO_OUTPUT_RAW") if int(m.port) == 0]
    if srv:
        outputs = {"t": sec([u for u, _ in srv])}
        for k in range(1, 17):
            f = f"servo{k}_raw"
            if f in srv[0][1].fieldnames:
                outputs[str(k)] = np.array([getattr(m, f) for _, m in srv], dtype=float) * 1e-6
    return ArduPilotLog("tlog", firmware, params, {}, modes, armed,
                        [(float(sec(u)), SEVERITY[s] if 0 <= s < 8 else str(s), x)
                         for u, s, x in texts], battery, outputs, t0, log.truncated)


def ardupilot_events(path: str | Path) -> ArduPilotLog:
    """Parameters, flight modes, arming, messages (STATUSTEXT / MSG), battery and servo
    outputs of a ``.BIN`` or ``.tlog`` (a file cut inside a record: what is before the cut).
    Raises :class:`LogFormatError` if it is neither."""
    path = Path(path)
    with path.open("rb") as fh:
        fmt = sniff_ardupilot(fh.read(16))
    if fmt is None:
        raise LogFormatError("not an ArduPilot DataFlash (.BIN) or telemetry (.tlog) log",
                             path=path)
    return _dataflash_events(path) if fmt == "dataflash" else _tlog_events(path)
