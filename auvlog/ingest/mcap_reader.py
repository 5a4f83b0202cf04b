"""MCAP logs, read as a stream: JSON channels and ROS 2 CDR channels (mcap-ros2-support).

Records come from mcap's :class:`~mcap.stream_reader.StreamReader` one at a time (chunks
are decompressed and CRC-checked by mcap); message records inside a chunk are split with
``struct`` (mcap's per-record objects cap throughput near 200k msgs/s). Raw payloads are
buffered per topic in batches and decoded in bulk: JSON with pyarrow's JSON reader into
columns, CDR through :class:`mcap_ros2.decoder.DecoderFactory`. Only numeric columns are
kept, so memory grows with the mapped samples, not with the file.
"""

from __future__ import annotations

import io
import json
import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.json as pj
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, get_chunk_data_stream
from mcap_ros2.decoder import DecoderFactory

from auvlog.errors import LogFormatError, MappingError
from auvlog.ingest.mapping import EPOCH_NS_PER_UNIT, ChannelMap, Mapping, parse_field_path
from auvlog.ingest.timebase import Stream
from auvlog.schema import CHANNELS

BATCH = 1 << 15  # messages buffered per topic before bulk decoding
Progress = Callable[[int, int], None]
_LEN = struct.Struct("<Q").unpack_from
_MSG = struct.Struct("<HIQQ").unpack_from  # channel id, sequence, log time, publish time
_MSG_HEAD = 9 + 22
Leaf = tuple[str | int, ...]


def _corrupt(path: Path, err: Exception) -> LogFormatError:
    kind = "truncated" if "EndOfFile" in type(err).__name__ or isinstance(
        err, EOFError | struct.error) else "corrupt"
    detail = str(err).splitlines()[0] if str(err) else type(err).__name__
    return LogFormatError(f"{kind} MCAP file ({detail})", path=path)


def iter_records(path: Path, progress: Progress | None = None) -> Iterator[Any]:
    """Stream the records of an MCAP file: Schema, Channel and ``(channel_id, log_time,
    publish_time, data)`` tuples for messages (chunks are opened and CRC-checked)."""
    total = path.stat().st_size
    with path.open("rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
                if isinstance(rec, Chunk):
                    stream, size = get_chunk_data_stream(rec, validate_crc=True)
                    yield from _chunk_records(stream.read(size), path)
                    if progress:
                        progress(f.tell(), total)
                elif isinstance(rec, Message):
                    yield (rec.channel_id, rec.log_time, rec.publish_time, rec.data)
                elif isinstance(rec, Schema | Channel):
                    yield rec
        except (McapError, CRCValidationError, struct.error, EOFError, ValueError,
                UnicodeDecodeError, MemoryError) as err:
            raise _corrupt(path, err) from None
        except Exception as err:  # zstd/lz4 raise their own error types on corrupt chunks
            if type(err).__module__.split(".")[0] in ("zstandard", "lz4", "_zstd"):
                raise _corrupt(path, err) from None
            raise
    if progress:
        progress(total, total)


def _chunk_records(buf: bytes, path: Path) -> Iterator[Any]:
    off, n = 0, len(buf)
    while off < n:
        op = buf[off]
        (length,) = _LEN(buf, off + 1)
        end = off + 9 + length
        if end > n:
            raise LogFormatError("corrupt MCAP file (record runs past its chunk)", path=path)
        if op == Opcode.MESSAGE:
            cid, _, log_time, pub_time = _MSG(buf, off + 9)
            yield (cid, log_time, pub_time, buf[off + _MSG_HEAD:end])
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            rd = ReadDataStream(io.BytesIO(buf[off + 9:end]))
            yield Schema.read(rd) if op == Opcode.SCHEMA else Channel.read(rd)
        off = end


# ----------------------------------------------------------------------------- extraction
def _leaves(ops: list[str | int]) -> list[Leaf]:
    """Numeric leaves a path needs: one, or x, y, z, w for a quaternion angle."""
    if ops and isinstance(ops[-1], str) and ops[-1].startswith("@"):
        return [(*ops[:-1], k) for k in ("x", "y", "z", "w")]
    return [tuple(ops)]


def quaternion_angle(x, y, z, w, which: str) -> np.ndarray:
    """Roll, pitch or yaw (rad, ZYX convention) of unit quaternions."""
    if which == "roll":
        return np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    if which == "pitch":
        return np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _get(obj: Any, leaf: Leaf) -> float:
    try:
        for op in leaf:
            obj = obj[op] if isinstance(op, int) or isinstance(obj, dict) else getattr(obj, op)
        return math.nan if obj is None else float(obj)
    except (KeyError, IndexError, TypeError, ValueError, AttributeError):
        return math.nan


def _arrow_schema(leaves: list[Leaf]) -> pa.Schema:
    tree: dict = {}
    for leaf in leaves:
        node = tree
        for i, op in enumerate(leaf):
            key = "[]" if isinstance(op, int) else op
            last = i == len(leaf) - 1
            node = node.setdefault(key, None if last else {})
            if (node is None) != last:
                raise ValueError("a field is used both as a number and as a container")

    def typ(node: dict | None) -> pa.DataType:
        if node is None:
            return pa.float64()
        if "[]" in node:
            if len(node) > 1:
                raise ValueError("a field is used both as an array and as an object")
            return pa.list_(typ(node["[]"]))
        return pa.struct([(k, typ(v)) for k, v in node.items()])

    return pa.schema([(k, typ(v)) for k, v in tree.items()])


def _arrow_leaf(table: pa.Table, leaf: Leaf) -> np.ndarray:
    arr: Any = table[leaf[0]].combine_chunks()
    for op in leaf[1:]:
        if isinstance(op, int):
            lengths = pc.fill_null(pc.list_value_length(arr), 0)
            if pc.min(lengths).as_py() <= op:
                raise IndexError(op)
            arr = pc.list_element(arr, op)
        else:
            arr = pc.struct_field(arr, op)
    return arr.to_numpy(zero_copy_only=False).astype(float)


@dataclass
class _Topic:
    """Buffers and decodes the messages of one mapped topic."""

    topic: str
    encoding: str  # json | cdr
    decoder: Callable[[bytes], Any] | None
    leaves: list[Leaf]
    time_leaves: list[Leaf]  # [] for log/publish time
    use_publish: bool
    times: list[int] = field(default_factory=list)
    datas: list[bytes] = field(default_factory=list)
    parts: list[dict[Leaf | str, np.ndarray]] = field(default_factory=list)
    sample: Any = None
    count: int = 0
    path: str = ""

    def add(self, log_time: int, pub_time: int, data: bytes) -> None:
        self.times.append(pub_time if self.use_publish else log_time)
        self.datas.append(data)
        if len(self.datas) >= BATCH:
            self.flush()

    def flush(self) -> None:
        if not self.datas:
            return
        wanted = self.leaves + self.time_leaves
        cols = self._json(wanted) if self.encoding == "json" else self._python(wanted)
        try:
            cols["log_time"] = np.array(self.times, dtype=np.int64)
        except OverflowError:
            raise LogFormatError("a message time is at or beyond 2^63 ns (year 2262)",
                                 path=self.path, field=self.topic) from None
        self.parts.append(cols)
        self.count += len(self.datas)
        self.times, self.datas = [], []

    def _json(self, wanted: list[Leaf]) -> dict[Leaf | str, np.ndarray]:
        blob = b"\n".join(self.datas)
        if blob.count(b"\n") != len(self.datas) - 1:  # pretty-printed JSON
            blob = b"\n".join(d.replace(b"\n", b" ") for d in self.datas)
        if self.sample is None:
            self.sample = _loads(self.datas[0])
        try:
            table = pj.read_json(
                io.BytesIO(blob),
                parse_options=pj.ParseOptions(explicit_schema=_arrow_schema(wanted),
                                              unexpected_field_behavior="ignore"),
            )
            if table.num_rows != len(self.datas):
                raise ValueError("row count")
            return {leaf: _arrow_leaf(table, leaf) for leaf in wanted}
        except (pa.ArrowException, ValueError, IndexError, KeyError):
            return self._python(wanted)  # odd messages (text, nulls, short arrays): per message

    def _python(self, wanted: list[Leaf]) -> dict[Leaf | str, np.ndarray]:
        out = np.full((len(wanted), len(self.datas)), np.nan)
        for j, data in enumerate(self.datas):
            obj = self._decode(data, j)
            if self.sample is None:
                self.sample = obj
            for i, leaf in enumerate(wanted):
                out[i, j] = _get(obj, leaf)
        return dict(zip(wanted, out, strict=True))

    def _decode(self, data: bytes, j: int) -> Any:
        if self.encoding == "json":
            return _loads(data)
        try:
            return self.decoder(data)  # type: ignore[misc]
        except Exception as err:  # the generated CDR decoders raise anything on bad bytes
            raise LogFormatError(f"cannot decode message {self.count + j + 1} ({err})",
                                 field=self.topic) from None

    def column(self, leaf: Leaf | str) -> np.ndarray:
        return np.concatenate([p[leaf] for p in self.parts]) if self.parts else np.empty(0)


def _loads(data: bytes) -> Any:
    try:
        return json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):  # not JSON, or nested absurdly deep
        return None


def _fields_of(sample: Any) -> list[str]:
    if isinstance(sample, dict):
        return list(sample)
    return list(getattr(sample, "__slots__", ()) or getattr(sample, "__dict__", {}))


def _decoder_for(channel: Channel, schema: Schema | None, path: Path, factory: DecoderFactory):
    if channel.message_encoding == "json":
        return "json", None
    if channel.message_encoding == "cdr" and schema is not None:
        try:
            dec = factory.decoder_for("cdr", schema)
        except Exception as err:  # schema text the ros2msg parser cannot read
            raise LogFormatError(f"cannot parse schema {schema.name!r} ({err})", path=path,
                                 field=channel.topic) from None
        if dec is not None:
            return "cdr", dec
    raise LogFormatError(
        f"message encoding {channel.message_encoding!r} (schema "
        f"{getattr(schema, 'encoding', None)!r}) is not supported: use json or ROS 2 cdr",
        path=path, field=channel.topic,
    )


# ----------------------------------------------------------------------------- reading
def auto_mapping(path: Path) -> Mapping:
    """Mapping for an MCAP whose JSON topics use canonical field names (as auvlog export writes)."""
    from auvlog.ingest.mapping import mapping_from_dict

    first: dict[int, Any] = {}
    channels: dict[int, Channel] = {}
    with path.open("rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except (McapError, struct.error, ValueError, EOFError):
            summary = None  # no usable summary: scan the whole stream
    expected = len(summary.channels) if summary and summary.channels else None
    for rec in iter_records(path):
        if isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, tuple) and rec[0] not in first:
            ch = channels.get(rec[0])
            first[rec[0]] = _loads(rec[3]) if ch is not None and ch.message_encoding == "json" \
                else None
            if expected is not None and len(first) >= expected:
                break
    found: dict[str, dict[str, str]] = {}
    for cid, sample in sorted(first.items()):
        if isinstance(sample, dict):
            for key, value in sample.items():
                if key in CHANNELS and key != "t" and key not in found and (
                        isinstance(value, int | float) or value is None):
                    found[key] = {"source": f"{channels[cid].topic}:{key}"}
    if not found:
        raise MappingError(
            "no mapping given and no JSON topic with canonical field names: give --map "
            "MAPPING.toml (see docs/log-schema.md)",
            path=path,
        )
    return mapping_from_dict({"channels": found}, f"{path} (canonical fields)")


def read_mcap_log(path: Path, mapping: Mapping | None, progress: Progress | None = None
                  ) -> tuple[list[Stream], Mapping]:
    """Read the mapped topics of an MCAP into one :class:`Stream` per topic (SI units)."""
    if not path.exists():
        raise LogFormatError("file not found", path=path)
    if path.stat().st_size == 0:
        raise LogFormatError("empty file", path=path)
    if mapping is None:
        mapping = auto_mapping(path)
    by_topic: dict[str, list[ChannelMap]] = {}
    for name, ch in mapping.channels.items():
        if ch.source is None:
            raise MappingError("an MCAP mapping needs `source = \"/topic:field\"`",
                               path=mapping.path, field=f"channels.{name}.source")
        by_topic.setdefault(ch.topic, []).append(ch)
    time_src = mapping.time_source
    time_leaves: list[Leaf] = []
    if time_src not in ("log_time", "publish_time"):
        ops = parse_field_path(time_src, where="time.source", file=mapping.path)
        stamp = mapping.time_format not in EPOCH_NS_PER_UNIT
        time_leaves = [(*ops, "sec"), (*ops, "nanosec")] if stamp else [tuple(ops)]

    schemas: dict[int, Schema] = {}
    seen: dict[str, Channel] = {}
    topics: dict[int, _Topic] = {}
    factory = DecoderFactory()
    for rec in iter_records(path, progress):
        if isinstance(rec, tuple):
            t = topics.get(rec[0])
            if t is not None:
                t.add(rec[1], rec[2], rec[3])
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif rec.topic in by_topic and rec.id not in topics:
            seen[rec.topic] = rec
            enc, dec = _decoder_for(rec, schemas.get(rec.schema_id), path, factory)
            leaves = list(dict.fromkeys(
                leaf for ch in by_topic[rec.topic]
                for leaf in _leaves(parse_field_path(ch.field_path, file=mapping.path))))
            topics[rec.id] = _Topic(rec.topic, enc, dec, leaves, time_leaves,
                                    time_src == "publish_time", path=str(path))
        else:
            seen.setdefault(rec.topic, rec)
    for name, ch in mapping.channels.items():
        if ch.topic not in seen:
            shown = ", ".join(sorted(seen)) or "none"
            raise MappingError(f"topic {ch.topic!r} not in the file (topics: {shown})",
                               path=path, field=f"channels.{name}.source")
    merged: dict[str, list[_Topic]] = {}
    for t in topics.values():
        t.flush()
        merged.setdefault(t.topic, []).append(t)
    return [_stream(ts, by_topic[topic], mapping, path) for topic, ts in merged.items()], mapping


def _stream(parts: list[_Topic], chans: list[ChannelMap], mapping: Mapping, path: Path) -> Stream:
    """One topic's samples (possibly from several channel records) as SI columns."""
    first = parts[0]

    def col(leaf: Leaf | str) -> np.ndarray:
        return np.concatenate([p.column(leaf) for p in parts])

    count = sum(p.count for p in parts)
    time_ns = col("log_time")
    where = f"{first.topic}:{mapping.time_source}"
    time_from = mapping.time_source
    if first.time_leaves:
        if len(first.time_leaves) == 2:
            sec, nsec = col(first.time_leaves[0]), col(first.time_leaves[1])
            ok = ~(np.isnan(sec) | np.isnan(nsec))
            time_ns = np.where(ok, np.nan_to_num(sec), 0).astype(np.int64) * 10**9 + np.where(
                ok, np.nan_to_num(nsec), 0).astype(np.int64)
        else:
            raw = col(first.time_leaves[0])
            ok = ~np.isnan(raw)
            factor = EPOCH_NS_PER_UNIT[mapping.time_format]
            time_ns = np.round(np.nan_to_num(raw) * factor).astype(np.int64)
        if count and not ok.any():  # a message type without it (Float64MultiArray)
            time_ns, ok, time_from = col("log_time"), np.ones(len(ok), bool), "log_time"
        if not ok.all():
            raise LogFormatError(f"{np.count_nonzero(~ok)} messages without a time field",
                                 path=path, field=where)
    columns: dict[str, np.ndarray] = {}
    for ch in chans:
        ops = parse_field_path(ch.field_path)
        leaves = _leaves(ops)
        if isinstance(ops[-1], str) and ops[-1].startswith("@"):
            raw = quaternion_angle(*(col(leaf) for leaf in leaves), ops[-1][1:])
        else:
            raw = col(leaves[0])
        if count and np.isnan(raw).all():
            raise MappingError(
                f"field {ch.field_path!r} not found in {count} messages on {ch.topic} "
                f"(fields: {', '.join(_fields_of(first.sample)) or 'none'})",
                path=path, field=f"channels.{ch.name}.source",
            )
        a, b = ch.si_scale_offset
        columns[ch.name] = raw * a + b
    return Stream(first.topic, time_ns, columns, where, count, time_from)


# ----------------------------------------------------------------------------- info
def mcap_info(path: Path) -> dict[str, Any]:
    """Topics, message types, counts and rates of any MCAP file (nothing decoded)."""
    if not path.exists():
        raise LogFormatError("file not found", path=path)
    if path.stat().st_size == 0:
        raise LogFormatError("empty file", path=path)
    with path.open("rb") as f:
        try:
            header = make_reader(f).get_header()
        except (McapError, struct.error, ValueError, EOFError) as err:
            raise _corrupt(path, err) from None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    stats: dict[int, list[int]] = {}  # count, first, last
    for rec in iter_records(path):
        if isinstance(rec, tuple):
            s = stats.get(rec[0])
            if s is None:
                stats[rec[0]] = [1, rec[1], rec[1]]
            else:
                s[0] += 1
                s[1] = min(s[1], rec[1])
                s[2] = max(s[2], rec[1])
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        else:
            channels[rec.id] = rec
    starts = [s[1] for s in stats.values()]
    t0 = min(starts) if starts else None
    t1 = max(s[2] for s in stats.values()) if starts else None
    if t1 is not None and t1 >= 2**63:
        raise LogFormatError(f"a message log_time ({t1}) is at or beyond 2^63 ns (year 2262)",
                             path=path)
    topics = []
    for cid, ch in sorted(channels.items()):
        count, first, last = stats.get(cid, [0, None, None])
        sc = schemas.get(ch.schema_id)
        span = (last - first) / 1e9 if count > 1 else 0.0
        topics.append({
            "topic": ch.topic,
            "type": sc.name if sc else "",
            "schema_encoding": sc.encoding if sc else "",
            "message_encoding": ch.message_encoding,
            "messages": count,
            "rate_hz": round((count - 1) / span, 6) if span > 0 else 0.0,
            "first_s": None if first is None else (first - t0) / 1e9,
            "last_s": None if last is None else (last - t0) / 1e9,
        })
    from auvlog.ingest import utc_iso

    return {
        "format": "mcap",
        "path": str(path),
        "bytes": path.stat().st_size,
        "profile": header.profile,
        "library": header.library,
        "start_time_utc": None if t0 is None else utc_iso(t0),
        "duration_s": 0.0 if t0 is None else (t1 - t0) / 1e9,
        "messages": sum(s[0] for s in stats.values()),
        "topics": topics,
    }
