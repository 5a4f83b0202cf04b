"""The ingest / info / export commands and their bad-input contract: one line, exit 2, no
traceback, no output file."""

from __future__ import annotations

import json

import pytest
from conftest import stderr_lines
from test_ingest_csv import START, fake_frame
from typer.testing import CliRunner

from auvlog.synth_writers import write_multirate_mcap, write_vehicle_logger_csv
from auvlog.table import read_table
from auvlog_cli.app import app

runner = CliRunner()


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    truth = fake_frame(duration=12.0, rate=20.0)
    csv_path, csv_map = write_vehicle_logger_csv(truth, d / "f1.csv", d / "f1.map.toml", START)
    mcap_path, mcap_map = write_multirate_mcap(truth, d / "f2.mcap", START)
    return {"csv": csv_path, "csv_map": csv_map, "mcap": mcap_path, "mcap_map": mcap_map}


def test_ingest_info_export(logs, tmp_path):
    out = tmp_path / "f1.parquet"
    res = runner.invoke(app, ["ingest", str(logs["csv"]), "--map", str(logs["csv_map"]),
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "3 duplicated timestamps removed" in res.stdout and "gap" in res.stdout
    frame, meta = read_table(out)
    assert meta["quality"]["gap_count"] == 1 and len(frame) == 240 - 40  # 2 s gap at 20 Hz
    res = runner.invoke(app, ["info", str(out), "--json"])
    assert res.exit_code == 0
    d = json.loads(res.stdout)
    assert d["format"] == "parquet" and d["rate_hz"] == 20.0
    assert {"name": "u", "unit": "m/s"}.items() <= d["channels"][1].items()
    res = runner.invoke(app, ["export", str(out), "--to", "mcap", "--out", str(tmp_path / "e.mcap")])
    assert res.exit_code == 0
    res = runner.invoke(app, ["info", str(tmp_path / "e.mcap")])
    assert res.exit_code == 0 and "/auvlog/nav" in res.stdout


def test_ingest_mcap_with_rate_and_info_text(logs, tmp_path):
    out = tmp_path / "f2.parquet"
    res = runner.invoke(app, ["ingest", str(logs["mcap"]), "-m", str(logs["mcap_map"]),
                              "--rate", "50", "-o", str(out), "--strict"])
    assert res.exit_code == 0, res.output
    assert read_table(out)[1]["rate_hz"] == 50.0
    res = runner.invoke(app, ["info", str(logs["mcap"])])
    assert res.exit_code == 0 and "/thrusters/rpm" in res.stdout and "10.0" in res.stdout


def test_help_is_clear():
    res = runner.invoke(app, ["ingest", "--help"])
    assert res.exit_code == 0 and "--map" in res.stdout and "--strict" in res.stdout


def _bad_cases(tmp, logs):
    """(name, argv, expected text in the error line)."""
    mcap = logs["mcap"].read_bytes()
    (tmp / "cut.mcap").write_bytes(mcap[: len(mcap) // 2])
    corrupt = bytearray(mcap)
    corrupt[len(mcap) // 3: len(mcap) // 3 + 40] = b"\x00" * 40
    (tmp / "corrupt.mcap").write_bytes(bytes(corrupt))
    (tmp / "semi.csv").write_text(logs["csv"].read_text().replace(",", ";"))
    (tmp / "u16.csv").write_bytes(logs["csv"].read_text().encode("utf-16"))
    (tmp / "empty.csv").write_bytes(b"")
    text = logs["csv_map"].read_text()
    (tmp / "typo.toml").write_text(text.replace("[channels.u]", "[channels.uu]"))
    (tmp / "unit.toml").write_text(text.replace('unit = "knot"', 'unit = "knots_per_fortnight"', 1))
    (tmp / "dim.toml").write_text(text.replace('column = "depth_m"\nunit = "m"',
                                               'column = "depth_m"\nunit = "rpm"'))
    (tmp / "col.toml").write_text(text.replace('"spd_kn"', '"speed_kn"'))
    (tmp / "back.csv").write_text("t,u\n10,1\n11,1\n2,1\n")
    (tmp / "back.toml").write_text('[time]\ncolumn = "t"\n[channels.u]\ncolumn = "u"\n')
    m = str(logs["csv_map"])
    return [
        ("truncated mcap", [str(tmp / "cut.mcap"), "--map", str(logs["mcap_map"])], "truncated MCAP"),
        ("corrupt mcap", [str(tmp / "corrupt.mcap"), "--map", str(logs["mcap_map"])], "MCAP"),
        ("wrong delimiter", [str(tmp / "semi.csv"), "--map", m], "wrong delimiter? the header splits on ';'"),
        ("wrong encoding", [str(tmp / "u16.csv"), "--map", m], "encoding"),
        ("empty file", [str(tmp / "empty.csv"), "--map", m], "empty file"),
        ("mapping typo", [str(logs["csv"]), "--map", str(tmp / "typo.toml")], "channels.uu: unknown key"),
        ("unknown unit", [str(logs["csv"]), "--map", str(tmp / "unit.toml")], "unknown unit"),
        ("wrong dimension", [str(logs["csv"]), "--map", str(tmp / "dim.toml")], "channels.z.unit"),
        ("missing column", [str(logs["csv"]), "--map", str(tmp / "col.toml")], "channels.u.column"),
        ("time backwards", [str(tmp / "back.csv"), "--map", str(tmp / "back.toml")], "time goes backwards"),
        ("strict", [str(logs["csv"]), "--map", m, "--strict"], "duplicated timestamps"),
        ("missing file", [str(tmp / "nope.csv")], "file not found"),
        ("bad rate", [str(logs["csv"]), "--map", m, "--rate", "-5"], "rate"),
    ]


def test_bad_input_is_one_line_exit_2_no_output(logs, tmp_path):
    for name, argv, expected in _bad_cases(tmp_path, logs):
        out = tmp_path / f"{name.replace(' ', '_')}.parquet"
        res = runner.invoke(app, ["ingest", *argv, "--out", str(out)])
        assert res.exit_code == 2, (name, res.output)
        lines = stderr_lines(res.stderr)
        assert len(lines) == 1 and lines[0].startswith("error: "), (name, res.stderr)
        assert expected in lines[0], (name, lines[0])
        assert "Traceback" not in res.output, name
        assert res.exception is None or isinstance(res.exception, SystemExit), name
        assert not out.exists(), name
        assert not list(tmp_path.glob(f".{out.name}.*")), name  # no temp file left


def test_bad_input_to_info_and_export(logs, tmp_path):
    (tmp_path / "cut.mcap").write_bytes(logs["mcap"].read_bytes()[:200])
    res = runner.invoke(app, ["info", str(tmp_path / "cut.mcap")])
    assert res.exit_code == 2 and "MCAP" in res.stderr
    res = runner.invoke(app, ["export", str(logs["csv"]), "--to", "mcap", "--out",
                              str(tmp_path / "x.mcap")])
    assert res.exit_code == 2 and "Parquet" in res.stderr and not (tmp_path / "x.mcap").exists()
    pq = tmp_path / "ok.parquet"
    runner.invoke(app, ["ingest", str(logs["csv"]), "-m", str(logs["csv_map"]), "-o", str(pq)])
    res = runner.invoke(app, ["export", str(pq), "--to", "xlsx", "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "'xlsx' is not one of 'csv', 'mcap'" in res.stderr
