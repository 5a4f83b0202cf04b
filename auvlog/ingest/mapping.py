"""TOML channel mappings: which source column or MCAP field feeds each canonical channel.

A mapping file (see docs/log-schema.md)::

    [csv]                      # optional, CSV only
    delimiter = ","
    encoding = "utf-8"

    [time]
    column = "stamp_ms"        # CSV: the time column
    format = "epoch_ms"        # epoch_s|epoch_ms|epoch_us|epoch_ns|iso8601|seconds
    # unit = "s"               # format = "seconds" only: unit of the elapsed time
    # start_utc = "2024-06-01T10:00:00Z"   # format = "seconds" only
    # source = "log_time"      # MCAP: log_time | publish_time | a field path like header.stamp

    [resample]
    rate_hz = 20               # optional; MCAP default: the fastest mapped topic
    max_gap_s = 1.0            # never interpolate across a longer gap

    [quality]
    clock_jump_s = 60          # a forward time step longer than this is a clock jump

    [channels.u]
    column = "speed_kn"        # CSV; MCAP: source = "/nav/state:twist.linear.x"
                               # ArduPilot .BIN/.tlog: source = "ATT:Yaw", "BARO[1]:Alt",
                               # "ATTITUDE.yaw" (unit default: the log's own declaration)
    unit = "knot"              # any pint unit of the channel's dimension
    scale = 1.0                # value = sign * to_SI(raw * scale + offset)
    offset = 0.0
    sign = 1
    # max_gap_s = inf          # per channel, e.g. set-points published on change

    [extra.thrust_meas]        # a non-canonical column, converted to SI base units
    column = "thrust_N"
    unit = "N"
"""

from __future__ import annotations

import codecs
import difflib
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from auvlog.errors import MappingError
from auvlog.io import read_toml
from auvlog.schema import ANGLE_CHANNELS, CHANNELS
from auvlog.units import conversion, display_unit, registry
from auvlog.utc import parse_utc
from auvlog.validate import Check

TIME_FORMATS = ("epoch_s", "epoch_ms", "epoch_us", "epoch_ns", "iso8601", "seconds")
EPOCH_NS_PER_UNIT = {"epoch_s": 10**9, "epoch_ms": 10**6, "epoch_us": 10**3, "epoch_ns": 1}
DEFAULT_MAX_GAP_S = 1.0
DEFAULT_CLOCK_JUMP_S = 60.0

_SECTIONS = ("csv", "time", "resample", "quality", "channels", "extra")
_KEYS = {
    "csv": ("delimiter", "encoding"),
    "time": ("column", "format", "unit", "start_utc", "source"),
    "resample": ("rate_hz", "max_gap_s"),
    "quality": ("clock_jump_s",),
    "channel": ("column", "source", "unit", "scale", "offset", "sign", "max_gap_s"),
    "extra": ("column", "source", "unit", "si_unit", "scale", "offset", "sign", "max_gap_s"),
}
_PATH_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
QUATERNION_ANGLES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class ChannelMap:
    """One mapped channel: source, unit conversion to SI (value = sign*(raw*scale+offset)->SI)."""

    name: str
    column: str | None  # CSV column
    source: str | None  # MCAP "topic:field.path"
    unit: str
    si_unit: str
    kind: str  # continuous | command
    angle: bool
    scale: float = 1.0
    offset: float = 0.0
    sign: float = 1.0
    max_gap_s: float | None = None  # None: the mapping's [resample] max_gap_s
    unit_given: bool = True  # False: `unit` left out (SI, or the unit an ArduPilot log declares)

    @property
    def si_scale_offset(self) -> tuple[float, float]:
        """``(a, b)`` with ``value_SI = a * raw + b`` (scale, offset, unit and sign folded)."""
        k, c = conversion(self.unit, self.si_unit)
        return self.sign * k * self.scale, self.sign * (k * self.offset + c)

    @property
    def topic(self) -> str:
        """MCAP topic (or ArduPilot message, ``BARO[1]``) of ``source``."""
        return split_source(self.source or "", self.name)[0]

    @property
    def field_path(self) -> str:
        """MCAP field path of ``source`` (may end in ``@roll|@pitch|@yaw`` for a quaternion)."""
        return split_source(self.source or "", self.name)[1]


@dataclass(frozen=True)
class Mapping:
    """A parsed, validated mapping."""

    channels: dict[str, ChannelMap]
    time_column: str | None = None
    time_format: str = "seconds"
    time_unit: str = "s"
    time_source: str = "log_time"
    start_utc: str | None = None
    rate_hz: float | None = None
    max_gap_s: float = DEFAULT_MAX_GAP_S
    clock_jump_s: float = DEFAULT_CLOCK_JUMP_S
    delimiter: str = ","
    encoding: str = "utf-8"
    text: str = ""
    path: str = "<mapping>"
    raw: dict[str, Any] = field(default_factory=dict)

    def gap_of(self, ch: ChannelMap) -> float:
        """Longest gap (s) ``ch`` may be interpolated or held across."""
        return self.max_gap_s if ch.max_gap_s is None else ch.max_gap_s


_DOTTED_MESSAGE = re.compile(r"^([A-Z][A-Z0-9_]*(?:\[[^\[\]]+\])?)\.(.+)$")


def split_source(source: str, name: str = "", file: str | None = None) -> tuple[str, str]:
    """``"/topic:field.path"`` -> ``("/topic", "field.path")``.

    ArduPilot messages may also be written ``"MSG.field"`` (``"ATTITUDE.yaw"``,
    ``"BARO[1].Alt"``): a source without ``:`` whose first part is an upper-case name.
    """
    topic, sep, path = source.rpartition(":")
    if not sep:
        m = _DOTTED_MESSAGE.match(source)
        if m:
            return m.group(1), m.group(2)
    if not sep or not topic or not path:
        raise MappingError(f"source {source!r} must look like '/topic:field.path' (MCAP) or "
                           f"'MSG:Field' / 'MSG.field' (ArduPilot)", path=file,
                           field=f"channels.{name}.source")
    return topic, path


def parse_field_path(path: str, *, where: str = "", file: str | None = None) -> list[str | int]:
    """``"a.b[2].c"`` -> ``["a", "b", 2, "c"]``; an ``@yaw`` suffix is kept as a last string."""
    body, at, angle = path.partition("@")
    if at and angle not in QUATERNION_ANGLES:
        raise MappingError(
            f"unknown quaternion angle {'@' + angle!r} (use @roll, @pitch or @yaw)",
            path=file,
            field=where,
        )
    out: list[str | int] = []
    for seg in body.split("."):
        m = _PATH_SEGMENT.match(seg)
        if not m:
            raise MappingError(f"bad field path {path!r} at {seg!r}", path=file, field=where)
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    if at:
        out.append("@" + angle)
    return out


def _suggest(word: str, options: list[str] | tuple[str, ...]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_keys(table: Any, allowed: tuple[str, ...], where: str, path: str) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise MappingError("expected a table", path=path, field=where)
    for key in table:
        if key not in allowed:
            raise MappingError(
                f"unknown key{_suggest(key, allowed)}", path=path, field=f"{where}.{key}"
            )
    return table


def _number(table: dict, key: str, where: str, path: str, default: float | None, *,
            positive: bool = False, allow_inf: bool = False) -> float | None:
    if key not in table:
        return default
    return Check(MappingError, path).number(table[key], f"{where}.{key}", positive=positive,
                                            allow_inf=allow_inf)


def _string(table: dict, key: str, where: str, path: str, default: str | None) -> str | None:
    if key not in table:
        return default
    return Check(MappingError, path).string(table[key], f"{where}.{key}", nonempty=True)


def si_base_unit(unit: str, path: str | None, where: str) -> str:
    """SI units of a pint unit as people write them (``"mAh"`` -> ``"A*s"``, ``"mV"`` -> ``"V"``,
    ``"hPa"`` -> ``"Pa"``), ``"dimensionless"`` for none."""
    try:
        q = registry().Quantity(1.0, unit).to_base_units()
    except Exception:
        raise MappingError(f"unknown unit {unit!r}", path=path, field=where) from None
    base = f"{q.units:~}"
    return display_unit(base) if base else "dimensionless"


def _channel(name: str, table: Any, path: str, extra: bool) -> ChannelMap:
    where = f"{'extra' if extra else 'channels'}.{name}"
    table = _check_keys(table, _KEYS["extra" if extra else "channel"], where, path)
    column = _string(table, "column", where, path, None)
    source = _string(table, "source", where, path, None)
    if column is None and source is None:
        raise MappingError("needs `column` (CSV) or `source` (MCAP)", path=path, field=where)
    if source is not None:
        _, fpath = split_source(source, name, path)
        parse_field_path(fpath, where=f"{where}.source", file=path)
    unit_given = "unit" in table
    if extra:
        unit = _string(table, "unit", where, path, None)
        si_given = _string(table, "si_unit", where, path, None)
        if unit is None and source is None:
            raise MappingError("an extra column needs a `unit`", path=path, field=f"{where}.unit")
        if unit is None:  # a log that declares its units (ArduPilot) fills it in; MCAP fails
            unit, si_unit = "", si_given or ""
        else:
            si_unit = si_given or si_base_unit(unit, path, f"{where}.unit")
        kind, angle = "continuous", False
    else:
        spec = CHANNELS[name]
        si_unit, kind, angle = spec.unit, spec.kind, name in ANGLE_CHANNELS
        unit = _string(table, "unit", where, path, si_unit) or si_unit
    if unit:
        conversion(unit, si_unit, path=path, field=f"{where}.unit")
    sign = _number(table, "sign", where, path, 1.0)
    if sign not in (1.0, -1.0):
        raise MappingError(f"must be 1 or -1, got {sign!r}", path=path, field=f"{where}.sign")
    scale = _number(table, "scale", where, path, 1.0)
    if scale == 0:
        raise MappingError("must not be 0", path=path, field=f"{where}.scale")
    return ChannelMap(
        name=name,
        column=column,
        source=source,
        unit=unit,
        si_unit=si_unit,
        kind=kind,
        angle=angle,
        scale=float(scale),  # type: ignore[arg-type]
        offset=float(_number(table, "offset", where, path, 0.0)),  # type: ignore[arg-type]
        sign=float(sign),  # type: ignore[arg-type]
        max_gap_s=_number(table, "max_gap_s", where, path, None, positive=True, allow_inf=True),
        unit_given=unit_given,
    )


def mapping_from_dict(data: dict[str, Any], path: str = "<mapping>", text: str = "") -> Mapping:
    """Validate a parsed mapping table. Raises :class:`MappingError` naming the key."""
    for key in data:
        if key not in _SECTIONS:
            raise MappingError(f"unknown section{_suggest(key, _SECTIONS)}", path=path, field=key)
    csv = _check_keys(data.get("csv", {}), _KEYS["csv"], "csv", path)
    time = _check_keys(data.get("time", {}), _KEYS["time"], "time", path)
    res = _check_keys(data.get("resample", {}), _KEYS["resample"], "resample", path)
    qual = _check_keys(data.get("quality", {}), _KEYS["quality"], "quality", path)
    channels_t = _check_keys(data.get("channels", {}), tuple(CHANNELS), "channels", path)
    extra_t = data.get("extra", {})
    if not isinstance(extra_t, dict):
        raise MappingError("expected a table", path=path, field="extra")
    if "t" in channels_t:
        raise MappingError("time is given in [time], not as a channel", path=path,
                           field="channels.t")
    channels = {n: _channel(n, t, path, extra=False) for n, t in channels_t.items()}
    for n, t in extra_t.items():
        if n in CHANNELS:
            raise MappingError("is a canonical channel: map it under [channels]", path=path,
                               field=f"extra.{n}")
        channels[n] = _channel(n, t, path, extra=True)
    fmt = _string(time, "format", "time", path, "seconds")
    if fmt not in TIME_FORMATS:
        raise MappingError(f"unknown time format {fmt!r}{_suggest(fmt or '', TIME_FORMATS)}; "
                           f"expected one of {', '.join(TIME_FORMATS)}", path=path,
                           field="time.format")
    tunit = _string(time, "unit", "time", path, "s") or "s"
    conversion(tunit, "s", path=path, field="time.unit")
    start = _string(time, "start_utc", "time", path, None)
    if start is not None:
        parse_utc(start, path=path, field="time.start_utc")
    delimiter = _string(csv, "delimiter", "csv", path, ",") or ","
    if len(delimiter) != 1:
        raise MappingError(f"must be one character, got {delimiter!r}", path=path,
                           field="csv.delimiter")
    encoding = _string(csv, "encoding", "csv", path, "utf-8") or "utf-8"
    try:
        text_codec = codecs.lookup(encoding)._is_text_encoding
        "".encode(encoding)
        b"".decode(encoding)
    except (LookupError, UnicodeError):
        text_codec = False
    if not text_codec:
        raise MappingError(f"unknown text encoding {encoding!r} (e.g. utf-8, latin-1, cp1252)",
                           path=path, field="csv.encoding")
    if not channels:
        raise MappingError("maps no channel: give [channels.NAME] (docs/log-schema.md) or "
                           "[extra.NAME]", path=path, field="channels")
    return Mapping(
        channels=channels,
        time_column=_string(time, "column", "time", path, None),
        time_format=fmt,  # type: ignore[arg-type]
        time_unit=tunit,
        time_source=_string(time, "source", "time", path, "log_time") or "log_time",
        start_utc=start,
        rate_hz=_number(res, "rate_hz", "resample", path, None, positive=True),
        max_gap_s=_number(res, "max_gap_s", "resample", path, DEFAULT_MAX_GAP_S, positive=True,
                          allow_inf=True),  # type: ignore[arg-type]
        clock_jump_s=_number(qual, "clock_jump_s", "quality", path, DEFAULT_CLOCK_JUMP_S,
                             positive=True),  # type: ignore[arg-type]
        delimiter=delimiter,
        encoding=encoding,
        text=text,
        path=path,
        raw=data,
    )


def load_mapping(path: str | Path) -> Mapping:
    """Read and validate a TOML mapping file."""
    data, text = read_toml(path, MappingError)
    return mapping_from_dict(data, str(path), text)


def mapping_from_text(text: str, path: str = "<mapping>") -> Mapping:
    """Parse a mapping from TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise MappingError(f"not valid TOML: {err}", path=path) from None
    return mapping_from_dict(data, path, text)


_HEADER_UNIT = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[(.*)\])?\s*$")
_HEADER_NAME = re.compile(r"^\s*([^\[(]*)")
_BY_LOWER = {k: [c for c in CHANNELS if c.lower() == k]  # lower case -> channels (x and X)
             for k in dict.fromkeys(c.lower() for c in CHANNELS)}
UTC_COLUMN = "time_utc"  # ISO 8601 UTC beside ``t`` in a canonical CSV (``auvlog export``)


def near_channel(column: str, taken: set[str]) -> str | None:
    """The canonical channel a header cell which is none seems meant to be (``Psi[deg]`` ->
    ``psi``, ``n1`` -> ``n_1``, ``psi_cmd`` -> ``psi_d``), or None: no channel is close, or
    the closest is already read from another column (``taken``)."""
    name = _HEADER_NAME.match(column)[1].strip().lower()  # type: ignore[index]
    close = difflib.get_close_matches(name, list(_BY_LOWER), n=1, cutoff=0.75)
    free = [c for c in _BY_LOWER[close[0]] if c not in taken] if close else []
    return free[0] if free else None


def header_mapping(columns: list[str], path: str) -> Mapping:
    """Mapping for a canonical CSV: headers ``name`` or ``name[unit]`` (``auvlog export`` output).

    The time column is ``t`` (seconds since start, any time unit in brackets).
    """
    channels: dict[str, dict[str, Any]] = {}
    time: dict[str, Any] = {}
    for col in columns:
        m = _HEADER_UNIT.match(col)
        if not m:
            continue
        name, unit = m.group(1), m.group(2)
        if name == "t":
            time = {"column": col, "format": "seconds", **({"unit": unit} if unit else {})}
        elif name in CHANNELS:
            channels[name] = {"column": col, **({"unit": unit} if unit else {})}
    if not time:
        raise MappingError(
            "no mapping given and no `t` column: give --map MAPPING.toml (see docs/log-schema.md)",
            path=path,
            field="t",
        )
    if not channels:
        raise MappingError(
            "no mapping given and no canonical channel in the header (names like u[m/s], "
            "docs/log-schema.md): give --map MAPPING.toml", path=path, field="header")
    return mapping_from_dict({"time": time, "channels": channels}, f"{path} (header)")
