"""MCAP logs, read as a stream: JSON channels and ROS 2 CDR channels (mcap-ros2-support).

The records are read here, not by mcap's StreamReader (which parses every message index
entry and builds an object per message): chunks are decompressed and CRC-checked, the
data section CRC is checked, and the message headers of a chunk are parsed in bulk with
numpy. Raw payloads are buffered per topic in batches and decoded in bulk: JSON with
pyarrow's JSON reader into columns, CDR through :class:`mcap_ros2.decoder.DecoderFactory`.
Only numeric columns are kept, so memory grows with the mapped samples, not with the file.

A file cut short (no closing magic: the logger lost power) is read up to its last complete
record, and :func:`iter_records` ends with a :class:`Cut` saying where; a record that runs past
the end of a complete file (closing magic there), or a cut inside the first two records (the
header and the first after it: nothing to read), is an error.
"""

from __future__ import annotations

import io
import json
import math
import struct
import zlib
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
from mcap.records import Channel, Schema
from mcap_ros2.decoder import DecoderFactory
from numba import njit

from auvlog.errors import LogFormatError, MappingError
from auvlog.ingest.mapping import (
    DEFAULT_CLOCK_JUMP_S,
    EPOCH_NS_PER_UNIT,
    ChannelMap,
    Mapping,
    mapping_from_dict,
    parse_field_path,
)
from auvlog.ingest.quality import drop_survey
from auvlog.ingest.timebase import Stream
from auvlog.schema import CHANNELS
from auvlog.utc import utc_iso

BATCH = 1 << 15  # messages buffered per topic before bulk decoding
Progress = Callable[[int, int], None]
MAGIC = b"\x89MCAP0\r\n"
_LEN = struct.Struct("<Q").unpack_from
_CRC = struct.Struct("<I").unpack_from
_CHUNK_HEAD = struct.Struct("<QQQI").unpack_from  # start, end, uncompressed size and CRC
_MAX_S = 2.0**62 / 1e9  # a time in s beyond this (year 2116) is not a time
_INDEX_HEAD = struct.Struct("<HI").unpack_from  # message index: channel id, records length
Leaf = tuple[str | int, ...]


def _corrupt(path: Path, err: Exception) -> LogFormatError:
    kind = "truncated" if "EndOfFile" in type(err).__name__ or isinstance(
        err, EOFError | struct.error) else "corrupt"
    detail = str(err).splitlines()[0] if str(err) else type(err).__name__
    return LogFormatError(f"{kind} MCAP file ({detail})", path=path)


@dataclass(frozen=True)
class Cut:
    """The file ends before its data end record: ``reason`` says at which byte and what was
    lost. The last record :func:`iter_records` yields for a file cut short."""

    reason: str


@dataclass
class Messages:
    """The message records of one chunk (or one message outside chunks): per message its
    channel id, log and publish time (uint64 ns, as MCAP stores them) and where its
    payload lies in ``buf``."""

    buf: bytes
    channel: np.ndarray
    log_time: np.ndarray
    publish_time: np.ndarray
    start: np.ndarray
    end: np.ndarray

    def payloads(self, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The payloads of the messages at indices ``sel`` joined by newlines (uint8), and
        where each starts."""
        return _gather(np.frombuffer(self.buf, np.uint8), self.start[sel], self.end[sel])

    def payload(self, k: int) -> bytes:
        """The payload of message ``k``."""
        return self.buf[int(self.start[k]):int(self.end[k])]


@njit(cache=True, nogil=True)
def _gather(raw: np.ndarray, start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    total = 0
    for i in range(len(start)):
        total += end[i] - start[i] + 1
    out = np.empty(total, np.uint8)
    at = np.empty(len(start), np.int64)
    p = 0
    for i in range(len(start)):
        at[i] = p
        n = end[i] - start[i]
        out[p:p + n] = raw[start[i]:end[i]]
        out[p + n] = 10  # b"\n"
        p += n + 1
    return out, at


@njit(cache=True, nogil=True)
def _scan(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Opcodes, offsets and lengths of the records in a chunk, and the offset where the
    scan stopped (``len(raw)`` unless a record runs past the end)."""
    n = len(raw)
    cap = n // 64 + 16
    ops = np.empty(cap, np.uint8)
    offs = np.empty(cap, np.int64)
    lens = np.empty(cap, np.int64)
    k = off = 0
    while off + 9 <= n:
        length = 0
        for b in range(8):
            length |= np.int64(raw[off + 1 + b]) << (8 * b)
        if length < 0 or length > n - off - 9:
            break
        if k == cap:
            cap *= 2
            ops, offs, lens = _grow(ops, cap), _grow(offs, cap), _grow(lens, cap)
        ops[k], offs[k], lens[k] = raw[off], off, length
        k += 1
        off += 9 + length
    return ops[:k], offs[:k], lens[:k], off


@njit(cache=True)
def _grow(a: np.ndarray, cap: int) -> np.ndarray:
    out = np.empty(cap, a.dtype)
    out[:len(a)] = a
    return out


def iter_records(path: Path, progress: Progress | None = None
                 ) -> Iterator[Schema | Channel | Messages | Cut]:
    """Stream an MCAP file's Schema and Channel records and its messages, one
    :class:`Messages` batch per chunk, and a :class:`Cut` last if the file was cut short.
    Chunks are decompressed and CRC-checked, as is the data section; message indexes and the
    summary are not parsed."""
    total = path.stat().st_size
    with path.open("rb") as f:
        f.seek(max(total - len(MAGIC), 0))
        complete = f.read() == MAGIC
        f.seek(0)
        try:
            yield from _records(f, total, progress, complete)
        except (McapError, struct.error, EOFError, ValueError, UnicodeDecodeError,
                MemoryError) as err:
            raise _corrupt(path, err) from None
        except Exception as err:  # zstd/lz4 raise their own error types on corrupt chunks
            if type(err).__module__.split(".")[0] in ("zstandard", "lz4", "_zstd"):
                raise _corrupt(path, err) from None
            raise
    if progress:
        progress(total, total)


def _records(f: Any, total: int, progress: Progress | None, complete: bool
             ) -> Iterator[Schema | Channel | Messages | Cut]:
    magic = f.read(8)
    if magic != MAGIC:
        if total < len(MAGIC) and MAGIC.startswith(magic):
            raise EOFError(f"cut inside its magic bytes at byte {total}: nothing to read")
        raise McapError("bad magic bytes")
    crc = zlib.crc32(magic)
    header_end = None  # where the first record after the header starts
    while True:
        at = f.tell()
        head = f.read(9)
        cut = len(head) < 9 or _LEN(head, 1)[0] > total - at - 9
        if cut and complete:
            raise EOFError("ends before its data end record" if len(head) < 9 else
                           f"a record of {_LEN(head, 1)[0]} bytes runs past the end")
        if cut and at in (len(MAGIC), header_end):
            raise EOFError(f"cut at byte {total} inside its first record: nothing to read")
        if cut:
            yield Cut(_cut_reason(head, at, total))
            return
        op, (length,) = head[0], _LEN(head, 1)
        header_end = at + 9 + length if at == len(MAGIC) else header_end
        body = f.read(length)
        if op == Opcode.DATA_END:
            (want,) = _CRC(body, 0) if len(body) >= 4 else (0,)
            if want and want != crc:
                raise McapError(f"data section CRC {crc:#010x}, expected {want:#010x}")
            return
        if op == Opcode.FOOTER:
            return
        crc = zlib.crc32(body, zlib.crc32(head, crc))
        if op == Opcode.CHUNK:
            yield from _chunk(body)
            if progress:
                progress(f.tell(), total)
        elif op == Opcode.MESSAGE:
            yield _messages(body, np.array([-9]), np.array([len(body)]))
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            yield _schema_or_channel(op, body)


def _cut_reason(head: bytes, at: int, total: int) -> str:
    """Where a file cut short ends (``head``: what is left of the record at byte ``at``)."""
    if not head:
        return (f"truncated MCAP: the file ends at byte {total}, between records, without its "
                f"data end record (anything after it lost)")
    if len(head) < 9:
        return (f"truncated MCAP: the file ends at byte {total} inside the header of a record "
                f"(it and anything after it lost)")
    try:
        name = Opcode(head[0]).name.lower().replace("_", " ")
    except ValueError:
        name = f"record (opcode {head[0]:#04x})"
    what = "its messages" if head[0] in (Opcode.CHUNK, Opcode.MESSAGE) else "it"
    return (f"truncated MCAP: the file ends inside a {name} at byte {total} (the {name} from "
            f"byte {at}, {_LEN(head, 1)[0] + 9} bytes: {what} and anything after it lost)")


def _schema_or_channel(op: int, body: bytes) -> Schema | Channel:
    rd = ReadDataStream(io.BytesIO(body))
    return Schema.read(rd) if op == Opcode.SCHEMA else Channel.read(rd)


def _chunk(body: bytes) -> Iterator[Schema | Channel | Messages]:
    _, _, size, want = _CHUNK_HEAD(body, 0)
    (n,) = _CRC(body, 28)
    compression = body[32:32 + n].decode()
    (length,) = _LEN(body, 32 + n)
    data = body[40 + n:40 + n + length]
    if len(data) != length:
        raise EOFError("chunk shorter than its length")
    if compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(data)
    elif compression:
        raise McapError(f"unsupported chunk compression {compression!r}")
    if len(data) != size or (want and zlib.crc32(data) != want):
        raise McapError("chunk CRC or size check failed")
    ops, offsets, lengths, stop = _scan(np.frombuffer(data, np.uint8))
    if stop != len(data):
        raise McapError("a record runs past the end of its chunk")
    for k in np.flatnonzero((ops == Opcode.SCHEMA) | (ops == Opcode.CHANNEL)).tolist():
        yield _schema_or_channel(int(ops[k]), data[offsets[k] + 9:offsets[k] + 9 + lengths[k]])
    msg = ops == Opcode.MESSAGE
    if msg.any():
        yield _messages(data, offsets[msg], lengths[msg])


def _messages(buf: bytes, offsets: np.ndarray, lengths: np.ndarray) -> Messages:
    """Parse the message headers of the records at ``offsets`` (of ``lengths``) in bulk."""
    o = np.asarray(offsets, dtype=np.int64) + 9
    length = np.asarray(lengths, dtype=np.int64)
    if len(length) and length.min() < 22:
        raise McapError("a message record shorter than its header")
    raw = np.frombuffer(buf, np.uint8)

    def field(at: int, dtype: str) -> np.ndarray:
        width = np.dtype(dtype).itemsize
        return raw[(o + at)[:, None] + np.arange(width)].view(dtype).ravel()

    return Messages(buf, field(0, "<u2"), field(6, "<u8"), field(14, "<u8"), o + 22, o + length)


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


_OBJ, _ARR, _NUM = 0, 1, 2  # kinds of a node of the mapped leaves' tree
_POW10 = np.array([10.0**k for k in range(23)])  # exact in float64


def _powers_of_five() -> np.ndarray:
    """5^q for q = -342..308 as 128-bit fractions (high, low uint64 words), the top bit set: the
    table of Eisel-Lemire (Lemire 2021, "Number parsing at a gigabyte per second"; fast_float's
    table_generation.py), truncated for q >= 0, one above the truncation for q < 0."""
    out = []
    for q in range(-342, 309):
        if q < 0:
            p5 = 5 ** -q
            z = p5.bit_length()  # 2^z > 5^-q
            c = 2 ** (z + 127) // p5 + 1 if q >= -27 else 2 ** (2 * z + 128) // p5 + 1
            c >>= max(c.bit_length() - 128, 0)
        else:
            c = 5 ** q
            c = c << (128 - c.bit_length()) if c.bit_length() <= 128 else c >> (c.bit_length() - 128)
        out.append((c >> 64, c & (2**64 - 1)))
    return np.array(out, np.uint64)


_POW5 = _powers_of_five()


@njit(cache=True, nogil=True, inline="always")
def _mul128(a: np.uint64, b: np.uint64) -> tuple[np.uint64, np.uint64]:
    """The 128-bit product of two uint64 as (high, low) words."""
    m32, s32 = np.uint64(0xFFFFFFFF), np.uint64(32)
    a0, a1, b0, b1 = a & m32, a >> s32, b & m32, b >> s32
    p00, p01, p10 = a0 * b0, a0 * b1, a1 * b0
    mid = (p00 >> s32) + (p01 & m32) + (p10 & m32)
    return a1 * b1 + (p01 >> s32) + (p10 >> s32) + (mid >> s32), (mid << s32) | (p00 & m32)


@njit(cache=True, nogil=True)
def _eisel_lemire(w: int, q: int, pow5: np.ndarray, bits: np.ndarray) -> float:
    """w 10^q correctly rounded to float64 for 0 < w < 2^63 (Lemire 2021, fast_float's
    ``compute_float``; exact for any such w: Mushtak & Lemire 2023), or -1.0 for what it
    leaves out (subnormal, overflow, |q| beyond the table). ``bits``: a uint64 scratch."""
    if q < -342 or q > 308:
        return -1.0
    x = np.uint64(w)
    one = np.uint64(1)
    lz = 0
    while x < np.uint64(1) << np.uint64(63):
        x <<= one
        lz += 1
    k = q + 342
    hi, lo = _mul128(x, pow5[k, 0])
    if hi & np.uint64(0x1FF) == np.uint64(0x1FF):  # the low words can carry into the 55 bits
        hi2, _ = _mul128(x, pow5[k, 1])
        lo += hi2
        if hi2 > lo:
            hi += one
    if lo == np.uint64(0xFFFFFFFFFFFFFFFF) and not -27 <= q <= 55:
        return -1.0  # proved not to happen; left to the other decoders all the same
    upper = int(hi >> np.uint64(63))
    shift = np.uint64(upper + 9)
    mant = hi >> shift
    power2 = (((152170 + 65536) * q) >> 16) + 63 + upper - lz + 1023
    if power2 <= 0:
        return -1.0
    if lo <= one and -4 <= q <= 23 and mant & np.uint64(3) == one and (mant << shift) == hi:
        mant &= ~one  # exactly halfway: round to even
    mant += mant & one
    mant >>= one
    if mant >= one << np.uint64(53):
        mant = one << np.uint64(52)
        power2 += 1
    if power2 >= 2047:
        return -1.0
    bits[0] = (mant & ~(one << np.uint64(52))) | (np.uint64(power2) << np.uint64(52))
    return bits.view(np.float64)[0]


@dataclass(frozen=True)
class _Tree:
    """The mapped leaves as a tree for :func:`_json_columns`: per node its kind, its leaf
    (column) index and its children ``first[k]:first[k + 1]``, each named by a key
    (``keys[at:at + size]``) or an array index (``index``)."""

    kind: np.ndarray
    leaf: np.ndarray
    first: np.ndarray
    at: np.ndarray
    size: np.ndarray
    index: np.ndarray
    child: np.ndarray
    keys: np.ndarray


def _tree(leaves: list[Leaf]) -> _Tree | None:
    """The tree of ``leaves``, or None if no fast decoding can take them (a field used both as
    a number and a container, as an array and an object, a non-ASCII key, a top-level array)."""
    nodes: list[dict] = [{}]  # per node: op -> child node
    kinds = [_OBJ]
    leaf_of = [-1]
    for i, leaf in enumerate(leaves):
        node = 0
        for j, op in enumerate(leaf):
            kind = _ARR if isinstance(op, int) else _OBJ
            if kinds[node] != kind or (isinstance(op, str) and not op.isascii()):
                return None
            if op not in nodes[node]:
                nodes[node][op] = len(nodes)
                nodes.append({})
                last = j == len(leaf) - 1
                kinds.append(_NUM if last else (_ARR if isinstance(leaf[j + 1], int) else _OBJ))
                leaf_of.append(i if last else -1)
            node = nodes[node][op]
        if kinds[node] != _NUM or leaf_of[node] != i:
            return None
    first, at, size, index, child, keys = [0], [], [], [], [], b""
    for children in nodes:
        for op, c in children.items():
            key = op.encode() if isinstance(op, str) else b""
            at.append(len(keys))
            size.append(len(key))
            keys += key
            index.append(op if isinstance(op, int) else -1)
            child.append(c)
        first.append(len(child))
    ints = [np.array(a, np.int64) for a in (kinds, leaf_of, first, at, size, index, child)]
    return _Tree(*ints, np.frombuffer(keys or b" ", np.uint8).copy())


@njit(cache=True, nogil=True)
def _json_columns(raw: np.ndarray, start: np.ndarray, end: np.ndarray, n_leaves: int,
                  kind: np.ndarray, leaf: np.ndarray, first: np.ndarray, at: np.ndarray,
                  size: np.ndarray, index: np.ndarray, child: np.ndarray, keys: np.ndarray,
                  pow5: np.ndarray) -> tuple[np.ndarray, bool]:
    """The mapped numbers of the JSON objects ``raw[start[m]:end[m]]`` as ``(n_leaves, n)``
    float64 columns (NaN where missing or null, or under a null container) in one pass over the
    bytes, the tree of :class:`_Tree` naming the mapped leaves; ``ok`` is False for anything
    this fast path does not take, and the caller decodes the batch another way. It takes
    strict ASCII JSON (no escapes in keys) whose mapped numbers have at most 18 significant
    digits and are normal doubles, and whose mapped containers come once, as the container the
    mapping expects. Numbers are correctly rounded, what any correct parser gives: exact on
    Clinger's fast path (an integer up to 2^53 times or over a power of ten up to 10^22, one
    rounding), else by :func:`_eisel_lemire` (``pow5``: :data:`_POW5`)."""
    n = len(start)
    out = np.full((n_leaves, n), np.nan)
    seen = np.full(len(kind), -1, np.int64)
    bits = np.empty(1, np.uint64)
    stack_node = np.empty(64, np.int64)
    stack_arr = np.empty(64, np.bool_)
    stack_count = np.empty(64, np.int64)
    for m in range(n):
        p, e = start[m], end[m]
        depth = 0
        cur = 0  # node of the value to read next (-1: not mapped)
        state = 0  # 0 a value, 1 after a value, 2 a key
        while True:
            while p < e and (raw[p] == 32 or raw[p] == 10 or raw[p] == 13 or raw[p] == 9):
                p += 1
            if state == 1 and depth == 0:
                if p != e:
                    return out, False
                break
            if p >= e:
                return out, False
            c = raw[p]
            if state == 2:  # a key and its colon, then its value
                if c != 34:
                    return out, False
                p += 1
                k0 = p
                while p < e and raw[p] != 34:
                    if raw[p] < 32 or raw[p] >= 128 or raw[p] == 92:
                        return out, False
                    p += 1
                if p >= e:
                    return out, False
                node = stack_node[depth - 1]
                cur = -1
                if node >= 0:
                    for q in range(first[node], first[node + 1]):
                        if size[q] == p - k0:
                            same = True
                            for t in range(size[q]):
                                if keys[at[q] + t] != raw[k0 + t]:
                                    same = False
                                    break
                            if same:
                                cur = child[q]
                                break
                p += 1
                while p < e and (raw[p] == 32 or raw[p] == 10 or raw[p] == 13 or raw[p] == 9):
                    p += 1
                if p >= e or raw[p] != 58:
                    return out, False
                p += 1
                state = 0
            elif state == 1:  # a comma or the end of the container
                arr = stack_arr[depth - 1]
                if c == 44:
                    p += 1
                    if arr:
                        stack_count[depth - 1] += 1
                        node = stack_node[depth - 1]
                        cur = -1
                        if node >= 0:
                            for q in range(first[node], first[node + 1]):
                                if index[q] == stack_count[depth - 1]:
                                    cur = child[q]
                                    break
                        state = 0
                    else:
                        state = 2
                elif (c == 93 and arr) or (c == 125 and not arr):
                    p += 1
                    depth -= 1
                else:
                    return out, False
            elif c == 123 or c == 91:  # { or [
                is_arr = c == 91
                if cur >= 0:
                    if kind[cur] != (_ARR if is_arr else _OBJ) or seen[cur] == m:
                        return out, False
                    seen[cur] = m
                if depth == 64 or (depth == 0 and is_arr):
                    return out, False
                stack_node[depth], stack_arr[depth], stack_count[depth] = cur, is_arr, 0
                depth += 1
                p += 1
                while p < e and (raw[p] == 32 or raw[p] == 10 or raw[p] == 13 or raw[p] == 9):
                    p += 1
                if p < e and raw[p] == (93 if is_arr else 125):
                    p += 1
                    depth -= 1
                    state = 1
                elif is_arr:
                    node = cur
                    cur = -1
                    if node >= 0:
                        for q in range(first[node], first[node + 1]):
                            if index[q] == 0:
                                cur = child[q]
                                break
                else:
                    state = 2
            elif depth == 0:
                return out, False
            elif c == 34:  # a string, not mapped
                if cur >= 0:
                    return out, False
                p += 1
                while p < e and raw[p] != 34:
                    if raw[p] < 32 or raw[p] >= 128:
                        return out, False
                    if raw[p] == 92:
                        p += 1
                        if p >= e:
                            return out, False
                        b = raw[p]
                        if b == 117:  # \uXXXX
                            if p + 4 >= e:
                                return out, False
                            for h in range(1, 5):
                                d = raw[p + h]
                                if not (48 <= d <= 57 or 65 <= d <= 70 or 97 <= d <= 102):
                                    return out, False
                            p += 4
                        elif not (b == 34 or b == 92 or b == 47 or b == 98 or b == 102
                                  or b == 110 or b == 114 or b == 116):
                            return out, False
                    p += 1
                if p >= e:
                    return out, False
                p += 1
                state = 1
            elif c == 45 or 48 <= c <= 57:  # a number: -?(0|[1-9][0-9]*)(.[0-9]+)?([eE][+-]?[0-9]+)?
                neg = c == 45
                if neg:
                    p += 1
                if p >= e or not 48 <= raw[p] <= 57:
                    return out, False
                mant = 0
                digits = 0  # significant digits
                exp10 = 0
                if raw[p] == 48:
                    p += 1
                    if p < e and 48 <= raw[p] <= 57:
                        return out, False
                else:
                    while p < e and 48 <= raw[p] <= 57:
                        if digits < 18:
                            mant = mant * 10 + (raw[p] - 48)
                        else:
                            exp10 += 1
                        digits += 1
                        p += 1
                if p < e and raw[p] == 46:
                    p += 1
                    if p >= e or not 48 <= raw[p] <= 57:
                        return out, False
                    while p < e and 48 <= raw[p] <= 57:
                        if digits < 18:
                            mant = mant * 10 + (raw[p] - 48)
                            exp10 -= 1
                        if mant:
                            digits += 1
                        p += 1
                if p < e and (raw[p] == 101 or raw[p] == 69):
                    p += 1
                    sign = 1
                    if p < e and (raw[p] == 43 or raw[p] == 45):
                        sign = -1 if raw[p] == 45 else 1
                        p += 1
                    if p >= e or not 48 <= raw[p] <= 57:
                        return out, False
                    x = 0
                    while p < e and 48 <= raw[p] <= 57:
                        if x < 100000:
                            x = x * 10 + (raw[p] - 48)
                        p += 1
                    exp10 += sign * x
                if cur >= 0:
                    if kind[cur] != _NUM or seen[cur] == m or digits > 18 or (neg and mant == 0):
                        return out, False
                    seen[cur] = m
                    if mant == 0:
                        v = 0.0
                    elif mant <= 9007199254740992 and -22 <= exp10 <= 22:
                        v = (np.float64(mant) * _POW10[exp10] if exp10 >= 0
                             else np.float64(mant) / _POW10[-exp10])
                    else:
                        v = _eisel_lemire(mant, exp10, pow5, bits)
                        if v < 0:
                            return out, False
                    out[leaf[cur], m] = -v if neg else v
                state = 1
            elif c == 110 or c == 116 or c == 102:  # null, true, false
                word = 4 if c != 102 else 5
                if p + word > e:
                    return out, False
                b1, b2, b3 = raw[p + 1], raw[p + 2], raw[p + 3]
                if c == 110:
                    good = b1 == 117 and b2 == 108 and b3 == 108
                elif c == 116:
                    good = b1 == 114 and b2 == 117 and b3 == 101
                else:
                    good = b1 == 97 and b2 == 108 and b3 == 115 and raw[p + 4] == 101
                if not good or (cur >= 0 and (c != 110 or seen[cur] == m)):  # null: NaN
                    return out, False
                if cur >= 0:
                    seen[cur] = m
                p += word
                state = 1
            else:
                return out, False
    return out, True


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
    times: list[np.ndarray] = field(default_factory=list)
    blobs: list[np.ndarray] = field(default_factory=list)  # payloads, newline-separated
    starts: list[np.ndarray] = field(default_factory=list)  # where each payload starts
    buffered: int = 0
    size: int = 0  # bytes in blobs
    parts: list[dict[Leaf | str, np.ndarray]] = field(default_factory=list)
    sample: Any = None
    count: int = 0
    path: str = ""
    tree: _Tree | None = field(init=False)

    def __post_init__(self) -> None:
        self.tree = _tree(self.leaves + self.time_leaves) if self.encoding == "json" else None

    def add(self, batch: Messages, sel: np.ndarray) -> None:
        """Decode the messages ``sel`` of ``batch`` straight from the chunk when the fast JSON
        path takes them, else buffer them and decode when a batch is full."""
        times = (batch.publish_time if self.use_publish else batch.log_time)[sel]
        if self.sample is None and self.tree is not None:
            self.sample = _loads(batch.payload(int(sel[0])))
        cols = self._fast(np.frombuffer(batch.buf, np.uint8), batch.start[sel], batch.end[sel])
        if cols is not None:
            self.flush()  # messages buffered before these first
            cols["log_time"] = self._ns(times)
            self.parts.append(cols)
            self.count += len(sel)
            return
        self.times.append(times)
        blob, at = batch.payloads(sel)
        self.starts.append(at + self.size)
        self.blobs.append(blob)
        self.size += len(blob)
        self.buffered += len(sel)
        if self.buffered >= BATCH:
            self.flush()

    def _fast(self, raw: np.ndarray, start: np.ndarray, end: np.ndarray
              ) -> dict[Leaf | str, np.ndarray] | None:
        """The mapped leaves of the JSON payloads ``raw[start:end]`` by :func:`_json_columns`,
        or None where it does not take them."""
        if self.tree is None:
            return None
        wanted, tr = self.leaves + self.time_leaves, self.tree
        out, ok = _json_columns(raw, start, end, len(wanted), tr.kind, tr.leaf, tr.first, tr.at,
                                tr.size, tr.index, tr.child, tr.keys, _POW5)
        return dict(zip(wanted, out, strict=True)) if ok else None

    def flush(self) -> None:
        if not self.buffered:
            return
        wanted = self.leaves + self.time_leaves
        blob = np.concatenate(self.blobs)
        starts = np.concatenate(self.starts)
        cols = (self._json(blob, starts, wanted) if self.encoding == "json"
                else self._python(self._split(blob, starts), wanted))
        cols["log_time"] = self._ns(np.concatenate(self.times))
        self.parts.append(cols)
        self.count += self.buffered
        self.times, self.blobs, self.starts, self.buffered, self.size = [], [], [], 0, 0

    def _ns(self, times: np.ndarray) -> np.ndarray:
        """Message times (uint64 ns) as int64."""
        if times.dtype != np.int64:
            if times.size and int(times.max()) >= 2**63:
                raise LogFormatError("a message time is at or beyond 2^63 ns (year 2262)",
                                     path=self.path, field=self.topic)
            times = times.astype(np.int64)
        return times

    @staticmethod
    def _split(blob: np.ndarray, starts: np.ndarray) -> list[bytes]:
        data = blob.tobytes()
        ends = [*(starts[1:] - 1).tolist(), len(data) - 1]
        return [data[a:b] for a, b in zip(starts.tolist(), ends, strict=True)]

    def _json(self, blob: np.ndarray, starts: np.ndarray, wanted: list[Leaf]
              ) -> dict[Leaf | str, np.ndarray]:
        n = len(starts)
        if self.sample is None:
            first = blob[:starts[1] - 1] if n > 1 else blob[:-1]
            self.sample = _loads(first.tobytes())
        datas = None
        text = pa.py_buffer(blob)
        if np.count_nonzero(blob == 10) != n or not (blob[starts] == 123).all():
            # pretty-printed JSON: one line per message; a top-level null as {} (the same
            # row of nulls: pyarrow 26 crashes on a block that starts with a null)
            datas = self._split(blob, starts)
            text = pa.py_buffer(b"\n".join(b"{}" if d.strip(b" \t\n\r") == b"null" else
                                           d.replace(b"\n", b" ") for d in datas))
        try:
            table = pj.read_json(
                pa.BufferReader(text),
                parse_options=pj.ParseOptions(explicit_schema=_arrow_schema(wanted),
                                              unexpected_field_behavior="ignore"),
            )
            if table.num_rows != n:
                raise ValueError("row count")
            return {leaf: _arrow_leaf(table, leaf) for leaf in wanted}
        except (pa.ArrowException, ValueError, IndexError, KeyError):
            # odd messages (text, nulls, short arrays): one at a time
            return self._python(datas or self._split(blob, starts), wanted)

    def _python(self, datas: list[bytes], wanted: list[Leaf]) -> dict[Leaf | str, np.ndarray]:
        out = np.full((len(wanted), len(datas)), np.nan)
        for j, data in enumerate(datas):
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
        elif isinstance(rec, Messages):
            ids, at = np.unique(rec.channel, return_index=True)
            for cid, k in zip(ids.tolist(), at.tolist(), strict=True):
                ch = channels.get(cid)
                if cid not in first:
                    first[cid] = _loads(rec.payload(k)) if (
                        ch is not None and ch.message_encoding == "json") else None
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
                  ) -> tuple[list[Stream], Mapping, str | None]:
    """Read the mapped topics of an MCAP into one :class:`Stream` per topic (SI units); the
    last item says where a file cut short ends (None if complete)."""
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
    cut = None
    for rec in iter_records(path, progress):
        if isinstance(rec, Cut):
            cut = rec.reason
        elif isinstance(rec, Messages):
            for cid, t in topics.items():
                sel = np.flatnonzero(rec.channel == cid)
                if len(sel):
                    t.add(rec, sel)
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
    return [_stream(ts, by_topic[topic], mapping, path) for topic, ts in merged.items()
            ], mapping, cut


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
            ok = (np.abs(sec) < _MAX_S) & (np.abs(nsec) < _MAX_S)  # no NaN, inf or 1e308
            time_ns = np.where(ok, np.nan_to_num(sec), 0).astype(np.int64) * 10**9 + np.where(
                ok, np.nan_to_num(nsec), 0).astype(np.int64)
        else:
            raw = col(first.time_leaves[0])
            factor = EPOCH_NS_PER_UNIT[mapping.time_format]
            ok = np.abs(raw) < _MAX_S * 1e9 / factor
            time_ns = np.round(np.nan_to_num(raw) * factor).astype(np.int64)
        if count and not ok.any():  # a message type without it (Float64MultiArray)
            time_ns, ok, time_from = col("log_time"), np.ones(len(ok), bool), "log_time"
        if not ok.all():
            raise LogFormatError(f"{np.count_nonzero(~ok)} messages without a valid time field",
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
def _indexed_times(f: Any, summary: Any) -> dict[int, np.ndarray] | None:
    """Log times per channel from the message index records after each chunk (read, not a
    message decompressed), or None if the index does not cover every message."""
    stats = summary.statistics if summary is not None else None
    if stats is None or not summary.chunk_indexes:
        return None
    parts: dict[int, list[np.ndarray]] = {}
    for ci in summary.chunk_indexes:
        if not ci.message_index_offsets:
            return None
        f.seek(ci.chunk_start_offset + ci.chunk_length)
        buf = f.read(ci.message_index_length)
        off = 0
        while off + 9 <= len(buf):
            (length,) = _LEN(buf, off + 1)
            if buf[off] == Opcode.MESSAGE_INDEX and length >= 6:
                cid, size = _INDEX_HEAD(buf, off + 9)
                if size % 16 or size > length - 6:
                    return None
                records = np.frombuffer(buf, "<u8", count=size // 8, offset=off + 15)
                stamp, where = records[::2], records[1::2]
                if len(stamp) and (stamp.min() < ci.message_start_time or stamp.max() >
                                   ci.message_end_time or where.max() >= ci.uncompressed_size):
                    return None  # the index is not CRC-checked: a damaged one is not trusted
                parts.setdefault(cid, []).append(stamp)  # uint64: >= 2^63 refused by the caller
            off += 9 + length
        if off != len(buf) or len(buf) != ci.message_index_length:
            return None
    times = {cid: np.sort(np.concatenate(p)) for cid, p in parts.items()}
    counts = stats.channel_message_counts or {}
    if sum(len(t) for t in times.values()) != stats.message_count or any(
            counts.get(cid, len(t)) != len(t) for cid, t in times.items()):
        return None  # messages outside chunks, or an index that disagrees with the statistics
    return times


def _scanned(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], dict[int, np.ndarray],
                                  str | None]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    stamps: dict[int, list[np.ndarray]] = {}
    cut = None
    for rec in iter_records(path):
        if isinstance(rec, Cut):
            cut = rec.reason
        elif isinstance(rec, Messages):
            order = np.argsort(rec.channel, kind="stable")
            ids, at = np.unique(rec.channel[order], return_index=True)
            for cid, part in zip(ids.tolist(), np.split(rec.log_time[order], at[1:]),
                                 strict=True):
                stamps.setdefault(cid, []).append(part)
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        else:
            channels[rec.id] = rec
    return schemas, channels, {c: np.sort(np.concatenate(a)) for c, a in stamps.items()}, cut


def mcap_info(path: Path) -> dict[str, Any]:
    """Topics, message types, counts, rates and dropped messages of any MCAP file.

    With a summary section the counts and times come from the statistics and message indexes
    (nothing decompressed); a file without one (or with an incomplete index) is scanned, and
    ``truncated`` says where a file cut short ends (what is before the cut is described).
    """
    if not path.exists():
        raise LogFormatError("file not found", path=path)
    if path.stat().st_size == 0:
        raise LogFormatError("empty file", path=path)
    with path.open("rb") as f:
        try:
            reader = make_reader(f)
            header = reader.get_header()
        except (McapError, struct.error, ValueError, EOFError) as err:
            next(iter_records(path), None)  # a cut file: the reader says where
            raise _corrupt(path, err) from None
        try:
            summary = reader.get_summary()
            times = _indexed_times(f, summary)
        except (McapError, struct.error, ValueError, EOFError, OSError):
            summary, times = None, None  # a broken summary: the scan below says what is wrong
    cut = None
    if times is not None:
        schemas, channels, source = summary.schemas, summary.channels, "summary"
    else:
        schemas, channels, times, cut = _scanned(path)
        source = "scan"
    starts = [int(t[0]) for t in times.values() if len(t)]
    t0 = min(starts) if starts else None
    t1 = max(int(t[-1]) for t in times.values() if len(t)) if starts else None
    if t1 is not None and t1 >= 2**63:
        raise LogFormatError(f"a message log_time ({t1}) is at or beyond 2^63 ns (year 2262)",
                             path=path)
    topics = []
    for cid, ch in sorted(channels.items()):
        ts = times.get(cid, np.empty(0, np.int64))
        count = len(ts)
        sc = schemas.get(ch.schema_id)
        span = (ts[-1] - ts[0]) / 1e9 if count > 1 else 0.0
        survey = drop_survey(np.unique(ts), clock_jump_s=DEFAULT_CLOCK_JUMP_S)
        topics.append({
            "topic": ch.topic,
            "type": sc.name if sc else "",
            "schema_encoding": sc.encoding if sc else "",
            "message_encoding": ch.message_encoding,
            "messages": count,
            "rate_hz": round((count - 1) / span, 6) if span > 0 else 0.0,
            "first_s": None if not count else (int(ts[0]) - t0) / 1e9,
            "last_s": None if not count else (int(ts[-1]) - t0) / 1e9,
            **survey,
        })
    return {
        "format": "mcap",
        "path": str(path),
        "bytes": path.stat().st_size,
        "profile": header.profile,
        "library": header.library,
        "read_from": source,
        "truncated": cut,
        "start_time_utc": None if t0 is None else utc_iso(t0),
        "duration_s": 0.0 if t0 is None else (t1 - t0) / 1e9,
        "messages": sum(len(t) for t in times.values()),
        "topics": topics,
    }
