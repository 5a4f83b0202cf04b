"""``auvlog dump`` (tables without a mapping: ArduPilot types, MCAP JSON topics, Parquet) and
``auvlog plot`` (a quick look as HTML, PNG or SVG), with their errors and --json."""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pytest
from conftest import REPO, SHARED, needs, stderr_lines
from mcap.writer import Writer
from test_ingest_mavlink import REAL, _dataflash
from test_json_schemas import check
from typer.testing import CliRunner

from auvlog.dump import flatten, message_tables
from auvlog.table import write_table
from auvlog_cli.app import app

runner = CliRunner()
CDR = SHARED / "data" / "real" / "rosbag2-mcap-fixtures" / "cdr_test" / "cdr_test_0.mcap"


def _one_line_error(args, expected):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1 and expected in lines[0], lines


@pytest.fixture
def json_mcap(tmp_path):
    path = tmp_path / "bag.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("nav", "jsonschema", b"{}")
        nav = w.register_channel("/nav/state", "json", sid)
        raw = w.register_channel("/raw", "cdr", w.register_schema("x", "ros2msg", b""))
        for k in range(5):
            ns = 1_717_236_000_000_000_000 + k * 100_000_000
            w.add_message(nav, log_time=ns, publish_time=ns, data=json.dumps(
                {"twist": {"u": 0.1 * k}, "data": [k, 2 * k], "mode": "auto"}).encode())
            w.add_message(raw, log_time=ns, publish_time=ns, data=b"\x00")
        w.finish()
    return path


def test_flatten():
    assert flatten({"a": {"b": 1, "c": [2, {"d": None}]}, "e": "x"}) == {
        "a.b": 1, "a.c[0]": 2, "a.c[1].d": None, "e": "x"}


def test_dump_mcap_json_topics_flattened(json_mcap, tmp_path):
    res = runner.invoke(app, ["dump", str(json_mcap), "-o", str(tmp_path / "out"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    check("auvlog dump", out)
    assert [t["name"] for t in out["tables"]] == ["/nav/state"]  # the CDR topic is not JSON
    back = pd.read_csv(tmp_path / "out" / "nav.state.csv")
    assert list(back.columns) == ["timestamp[s]", "twist.u", "data[0]", "data[1]", "mode"]
    np.testing.assert_allclose(back["timestamp[s]"] - 1_717_236_000, 0.1 * np.arange(5), atol=1e-6)
    _one_line_error(["dump", str(json_mcap), "--msg", "/raw", "-o", str(tmp_path / "r")],
                    "not JSON-encoded")


def test_dump_dataflash_one_table_per_type_with_units(tmp_path):
    log = _dataflash(tmp_path / "syn.BIN", gps=True)
    res = runner.invoke(app, ["dump", str(log), "-o", str(tmp_path / "d")])
    assert res.exit_code == 0, res.output
    assert {p.name for p in (tmp_path / "d").iterdir()} >= {"TST.csv", "GPS.csv", "FMT.csv"}
    tst = pd.read_csv(tmp_path / "d" / "TST.csv")
    assert list(tst.columns) == ["timestamp[s]", "TimeUS[us]", "I", "D[cm]", "Hdg[deg]"]
    assert len(tst) == 42 and tst["timestamp[s]"].iloc[0] == 5.0
    np.testing.assert_allclose(tst[tst["I"] == 1]["D[cm]"], 1250 + 10 * np.arange(21))
    res = runner.invoke(app, ["dump", str(log), "--msg", "TST", "--to", "parquet", "-o",
                              str(tmp_path / "tst.parquet")])
    assert res.exit_code == 0 and len(pd.read_parquet(tmp_path / "tst.parquet")) == 42


def test_dump_errors_write_nothing(tmp_path):
    log = _dataflash(tmp_path / "syn.BIN", gps=False)
    _one_line_error(["dump", str(log), "--msg", "TSTX", "-o", str(tmp_path / "x")],
                    "no message type or topic 'TSTX' in the log; did you mean TST?")
    _one_line_error(["dump", str(log), "-o", str(tmp_path / "all.csv")], "do not fit in one file")
    (tmp_path / "a.csv").write_text("t,u\n0,1\n")
    _one_line_error(["dump", str(tmp_path / "a.csv"), "-o", str(tmp_path / "x")],
                    "a CSV is already a table")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "syn.BIN"]


def test_dump_parquet_is_the_table(tmp_path):
    src = write_table(pd.DataFrame({"t": [0.0, 0.5], "u": [1.0, 1.1]}), tmp_path / "a.parquet")
    (table,), _ = message_tables(src)
    assert list(table.frame.columns) == ["timestamp", "u"] and table.units["u"] == "m/s"


def test_plot_formats_and_json(tmp_path):
    src = write_table(pd.DataFrame({"t": np.arange(0, 10, 0.1), "u": np.linspace(0, 1, 100),
                                    "psi": np.zeros(100)}), tmp_path / "a.parquet")
    res = runner.invoke(app, ["plot", str(src), "u", "psi", "-o", str(tmp_path / "a.html"),
                              "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    check("auvlog plot", out)
    assert out["channels"][0] == {"name": "u", "unit": "m/s", "samples": 100, "min": 0.0,
                                  "max": 1.0}
    page = (tmp_path / "a.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and "<svg" in page and "http" not in page.split(
        "<svg")[0]
    for suffix, magic in ((".png", b"\x89PNG"), (".svg", b"<?xml")):
        res = runner.invoke(app, ["plot", str(src), "u", "-o", str(tmp_path / f"a{suffix}")])
        assert res.exit_code == 0 and (tmp_path / f"a{suffix}").read_bytes().startswith(magic)
    _one_line_error(["plot", str(src), "uu", "-o", str(tmp_path / "b.html")], "did you mean u?")
    _one_line_error(["plot", str(src), "u", "-o", str(tmp_path / "b.pdf")], "unknown plot format")
    assert not list(tmp_path.glob("b.*"))


def test_plot_instances_must_be_picked(tmp_path):
    log = _dataflash(tmp_path / "syn.BIN", gps=False)
    _one_line_error(["plot", str(log), "TST.D", "-o", str(tmp_path / "p.png")],
                    "TST has instances 0, 1: pick one, e.g. TST[1].D")
    res = runner.invoke(app, ["plot", str(log), "TST[1]:D", "TST[0].Hdg", "-o",
                              str(tmp_path / "p.png"), "--json"])
    assert res.exit_code == 0, res.output
    d = {c["name"]: c for c in json.loads(res.stdout)["channels"]}
    assert d["TST[1]:D"]["min"] == 1250 and d["TST[1]:D"]["unit"] == "cm"
    assert d["TST[0].Hdg"]["samples"] == 21


def test_real_ardusub_logs(tmp_path):
    if not (REAL / "small.BIN").exists():
        pytest.skip("shared ArduSub logs not present")
    (att,), _ = message_tables(REAL / "small.BIN", ["ATT"])
    assert len(att.frame) == 237 and att.units["Roll"] == "deg"
    (bat,), _ = message_tables(REAL / "small.tlog", ["BATTERY_STATUS"])
    assert bat.units["voltages[0]"] == "mV" and bat.instance == "id"


def test_dump_and_plot_of_an_mcap_cut_short(tmp_path):
    src = REPO / "sample_logs" / "field-test-2.mcap"
    data = src.read_bytes()
    half = tmp_path / "half.mcap"
    half.write_bytes(data[: len(data) // 2])
    res = runner.invoke(app, ["dump", str(half), "--msg", "/nav/state", "-o",
                              str(tmp_path / "h.csv")])
    assert res.exit_code == 0, res.output
    (line,) = stderr_lines(res.stderr)
    assert line.startswith(f"warning: {half}: truncated MCAP: the file ends inside a chunk at "
                           f"byte {len(data) // 2}") and line.endswith("before the cut were dumped")
    cut = pd.read_csv(tmp_path / "h.csv")
    (full,), _ = message_tables(src, ["/nav/state"])
    assert 0 < len(cut) < len(full.frame) / 2
    pd.testing.assert_frame_equal(cut, pd.read_csv(io.StringIO(full.frame.rename(
        columns={"timestamp": "timestamp[s]"}).head(len(cut)).to_csv(index=False))))
    res = runner.invoke(app, ["plot", str(half), "/nav/state.twist.u", "-o",
                              str(tmp_path / "h.html"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    check("auvlog plot", out)
    assert out["truncated"].startswith("truncated MCAP") and out["channels"][0]["samples"] == len(cut)
    (tmp_path / "tiny.mcap").write_bytes(data[:100])
    _one_line_error(["dump", str(tmp_path / "tiny.mcap"), "-o", str(tmp_path / "td")],
                    "tiny.mcap: truncated MCAP file (cut at byte 100 inside its first record")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.csv", "h.html", "half.mcap",
                                                          "tiny.mcap"]


@needs(CDR.exists(), "shared MCAP fixtures")
def test_dump_and_plot_of_cdr_topics_say_ingest_map(tmp_path):
    said = ("cdr_test_0.mcap: 7 messages, all CDR-encoded (/test_topic, /array_topic): dump and "
            "plot read JSON topics; use `auvlog ingest --map`")
    _one_line_error(["dump", str(CDR), "-o", str(tmp_path / "cd")], said)
    _one_line_error(["plot", str(CDR), "/test_topic.int32_value", "-o", str(tmp_path / "c.html")],
                    said)
    assert not list(tmp_path.iterdir())
