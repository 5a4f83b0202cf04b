"""The fast paths of the readers against plain reads of the same files: CSV in pieces vs one
piece, MCAP records vs mcap's own reader (zstd, lz4, uncompressed, CRCs), Parquet info from
the footer vs the whole table."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import REPO
from mcap.reader import make_reader
from mcap.records import DataEnd
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from auvlog.errors import LogFormatError
from auvlog.ingest import csv_reader, info, ingest, ingest_to_parquet
from auvlog.ingest.mapping import load_mapping, mapping_from_dict
from auvlog.ingest.mcap_reader import Messages, iter_records

LOGS = REPO / "sample_logs"


def _same_ingest(a, b) -> None:
    pd.testing.assert_frame_equal(a.frame, b.frame)
    qa, qb = a.quality.to_dict(), b.quality.to_dict()
    qa.pop("source"), qb.pop("source")
    assert qa == qb


def test_csv_in_many_pieces_equals_one_piece(tmp_path, monkeypatch):
    mapping = load_mapping(LOGS / "field-test-1.map.toml")
    whole = ingest(LOGS / "field-test-1.csv", mapping)
    monkeypatch.setattr(csv_reader, "PIECE_BYTES", 1 << 16)  # 24 pieces
    _same_ingest(ingest(LOGS / "field-test-1.csv", mapping), whole)


def test_csv_oddities_in_a_later_piece(tmp_path, monkeypatch):
    rows = [f"{1_717_236_000_000 + 100 * k},{k * 0.01},{k % 360}" for k in range(400)]
    rows[350] = "1717236035000.5,oops,10"  # a fractional stamp and a text cell, late
    rows[360] = ",0.5,10"  # no time
    path = tmp_path / "odd.csv"
    path.write_text("stamp_ms,spd,hdg\n" + "\n".join(rows) + "\n")
    m = mapping_from_dict({"time": {"column": "stamp_ms", "format": "epoch_ms"},
                           "channels": {"u": {"column": "spd"},
                                        "psi": {"column": "hdg", "unit": "deg"}}})
    whole = ingest(path, m)
    monkeypatch.setattr(csv_reader, "PIECE_BYTES", 2048)
    pieces = ingest(path, m)
    _same_ingest(pieces, whole)
    monkeypatch.setattr(csv_reader, "PIECE_BYTES", 16)  # shorter than a line: grown
    _same_ingest(ingest(path, m), whole)
    q = pieces.quality
    assert q.bad_cells == {"u": 1} and q.rows_without_time == 1 and q.rows_read == 400
    assert pieces.frame["t"].iloc[350] == pytest.approx(35.0005)


def test_csv_in_utf16_is_read_whole(tmp_path):
    path = tmp_path / "w.csv"
    path.write_text("t[s],u[m/s]\n0,1.5\n0.1,1.6\n", encoding="utf-16")
    m = mapping_from_dict({"csv": {"encoding": "utf-16"},
                           "time": {"column": "t[s]", "format": "seconds"},
                           "channels": {"u": {"column": "u[m/s]"}}})
    assert ingest(path, m).frame["u"].tolist() == [1.5, 1.6]


def _ours(path: Path) -> list[tuple[int, int, int, bytes]]:
    out = []
    for rec in iter_records(path):
        if isinstance(rec, Messages):
            out += [(int(c), int(t), int(p), rec.payload(k)) for k, (c, t, p) in enumerate(
                zip(rec.channel, rec.log_time, rec.publish_time, strict=True))]
    return out


def _mcaps(path: Path) -> list[tuple[int, int, int, bytes]]:
    with path.open("rb") as f:
        return [(m.channel_id, m.log_time, m.publish_time, m.data)
                for _, _, m in make_reader(f).iter_messages(log_time_order=False)]


def _write(path: Path, **kw) -> Path:
    with path.open("wb") as f:
        w = Writer(f, **kw)
        w.start()
        a = w.register_channel("/a", "json", w.register_schema("a", "jsonschema", b"{}"))
        b = w.register_channel("/b", "json", w.register_schema("b", "jsonschema", b"{}"))
        for k in range(3000):
            w.add_message(a if k % 3 else b, log_time=10**18 + k * 10**7,
                          publish_time=10**18 + k * 10**7 + 5, sequence=k,
                          data=json.dumps({"x": k, "s": "\n" * (k % 2)}).encode())
        w.finish()
    return path


@pytest.mark.parametrize("kw", [{}, {"compression": CompressionType.LZ4},
                                {"compression": CompressionType.NONE},
                                {"use_chunking": False}, {"chunk_size": 200}])
def test_mcap_records_equal_mcaps_own_reader(tmp_path, kw):
    path = _write(tmp_path / "m.mcap", **kw)
    assert _ours(path) == _mcaps(path)


def test_mcap_sample_records_equal_mcaps_own_reader():
    assert _ours(LOGS / "field-test-2.mcap") == _mcaps(LOGS / "field-test-2.mcap")


def _with_data_crc(src: Path, dst: Path) -> bytes:
    """``src`` with its data end record's CRC filled in (writers leave it 0)."""
    data = bytearray(src.read_bytes())
    with src.open("rb") as f:
        pos = 8
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, DataEnd):
                break
            pos = f.tell()
    assert data[pos] == 0x0F  # the data end record
    struct.pack_into("<I", data, pos + 9, zlib.crc32(bytes(data[:pos])))
    dst.write_bytes(bytes(data))
    return bytes(data)


def test_mcap_data_section_crc_is_checked(tmp_path):
    src = _write(tmp_path / "m.mcap")
    good = _with_data_crc(src, tmp_path / "crc.mcap")
    assert len(_ours(tmp_path / "crc.mcap")) == 3000
    with (tmp_path / "crc.mcap").open("rb") as f:
        ci = make_reader(f).get_summary().chunk_indexes[0]
    bad = bytearray(good)
    bad[ci.chunk_start_offset + ci.chunk_length + 30] ^= 0xFF  # in a message index: no CRC
    (tmp_path / "bad.mcap").write_bytes(bytes(bad))
    with pytest.raises(LogFormatError, match=r"corrupt MCAP file .*data section CRC"):
        _ours(tmp_path / "bad.mcap")
    with pytest.raises(LogFormatError, match="data section CRC"):  # a damaged index: scanned
        info(tmp_path / "bad.mcap")


def test_parquet_info_from_the_footer_equals_the_table(tmp_path):
    out = tmp_path / "f1.parquet"
    res = ingest_to_parquet(LOGS / "field-test-1.csv", out,
                            mapping=LOGS / "field-test-1.map.toml")
    d = info(out)
    f = res.frame
    assert d["rows"] == len(f) and d["duration_s"] == pytest.approx(f["t"].iloc[-1])
    assert d["rate_hz"] == 10.0
    assert {c["name"]: c["missing"] for c in d["channels"]} == f.isna().sum().to_dict()
    plain = tmp_path / "plain.parquet"  # not written by auvlog, no statistics
    pq.write_table(pa.table({"t": np.arange(5) * 0.5, "u": [1.0, None, 2.0, 3.0, None]}),
                   plain, write_statistics=False)
    d = info(plain)
    assert (d["rows"], d["rate_hz"], d["duration_s"]) == (5, 2.0, 2.0)
    assert [c["missing"] for c in d["channels"]] == [0, 2]
