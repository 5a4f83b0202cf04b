"""Quality report: dropped samples per stream (CSV, MCAP topics) and invalid values (inf,
1e308, JSON 1e999) counted and set to missing, in ingest and in `info --json`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.writer import Writer
from typer.testing import CliRunner

from auvlog.errors import QualityError
from auvlog.ingest import info, ingest
from auvlog.ingest.mapping import mapping_from_dict
from auvlog.ingest.quality import drop_survey
from auvlog_cli.app import app

T0_MS = 1_717_236_000_000
T0_NS = T0_MS * 1_000_000


def _stamps(rate: float, n: int, drops: np.ndarray, jitter: float, seed: int) -> np.ndarray:
    """Times (s) of ``n`` samples at ``rate`` with the samples at index ``drops`` removed and
    a uniform +-``jitter`` (s) on every stamp."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate + rng.uniform(-jitter, jitter, n)
    return np.delete(t, drops)


DROPS = np.arange(40, 1600, 48)[:32]  # 32 single drops, never two in a row


def test_drop_survey_counts_intervals_of_1_5_periods_and_more():
    ns = np.cumsum([0, *[100] * 10, 149, 100, 150, 100, 300, 100, 10**6, *[100] * 5]) * 10**6
    s = drop_survey(ns, clock_jump_s=60.0)
    assert s["period_s"] == pytest.approx(0.1)
    # 149 ms: jitter; 150 ms: one dropped; 300 ms: two; 1000 s: a clock jump, not drops
    assert (s["dropped"], s["drop_intervals"], s["regular"]) == (3, 2, True)
    assert s["expected"] == len(ns) + 3
    bursts = np.concatenate([k * 10**10 + np.arange(20) * 10**6 for k in range(5)])
    assert drop_survey(bursts, clock_jump_s=60.0)["regular"] is False


def _csv(path: Path, t: np.ndarray) -> Path:
    frame = pd.DataFrame({"stamp_ms": np.round(T0_MS + t * 1e3).astype(np.int64),
                          "seq": np.arange(len(t)),  # contiguous, as recorders number them
                          "spd": np.linspace(0, 1, len(t)),
                          "hdg": np.linspace(0, 359, len(t))})
    frame.to_csv(path, index=False)
    return path


CSV_MAP = {"time": {"column": "stamp_ms", "format": "epoch_ms"},
           "channels": {"u": {"column": "spd"}, "psi": {"column": "hdg", "unit": "deg"}}}


def test_csv_single_drops_with_jitter_are_counted(tmp_path):
    t = _stamps(20.0, 1600, DROPS, 0.01, seed=1)
    q = ingest(_csv(tmp_path / "d.csv", t), mapping_from_dict(CSV_MAP)).quality
    s = q.streams["d.csv"]
    assert (s["messages"], s["dropped"], s["drop_intervals"]) == (1568, 32, 32)
    assert s["expected"] == 1600 and s["period_s"] == pytest.approx(0.05, rel=0.02)
    assert "32 dropped samples (intervals >= 1.5 periods: d.csv 32)" in q.problems
    assert q.gaps == []  # every interval is far below max_gap_s
    with pytest.raises(QualityError, match="32 dropped samples"):
        ingest(tmp_path / "d.csv", mapping_from_dict(CSV_MAP), strict=True)


def test_csv_with_jitter_only_has_no_drops(tmp_path):
    t = _stamps(20.0, 1600, np.array([], int), 0.012, seed=2)
    q = ingest(_csv(tmp_path / "j.csv", t), mapping_from_dict(CSV_MAP)).quality
    assert q.streams["j.csv"]["dropped"] == 0 and q.problems == []


def _mcap(path: Path, topics: dict[str, list[tuple[float, bytes]]], **writer) -> Path:
    with path.open("wb") as fh:
        w = Writer(fh, **writer)
        w.start()
        ids = {t: w.register_channel(t, "json", w.register_schema(t, "jsonschema", b"{}"))
               for t in topics}
        for ts, topic, data in sorted((ts, t, d) for t, msgs in topics.items() for ts, d in msgs):
            ns = T0_NS + round(ts * 1e9)
            w.add_message(ids[topic], log_time=ns, publish_time=ns, data=data)
        w.finish()
    return path


def _dropped_mcap(path: Path, **writer) -> Path:
    nav = _stamps(20.0, 1600, DROPS, 0.01, seed=3)
    rpm = _stamps(10.0, 800, np.array([100, 101, 300, 301, 500, 501, 600, 601, 700, 701]),
                  0.01, seed=4)  # 5 double drops
    return _mcap(path, {
        "/nav": [(t, json.dumps({"u": 1.0, "seq": k}).encode()) for k, t in enumerate(nav)],
        "/rpm": [(t, json.dumps({"n": [3.0]}).encode()) for t in rpm],
        "/sp": [(t, b'{"u": 1.0}') for t in (0.0, 20.0, 55.0)],  # on change
    }, **writer)


MCAP_MAP = {"channels": {"u": {"source": "/nav:u"}, "n_1": {"source": "/rpm:n[0]"},
                         "u_d": {"source": "/sp:u", "max_gap_s": float("inf")}}}


def test_mcap_drops_per_topic_in_ingest_and_info(tmp_path):
    path = _dropped_mcap(tmp_path / "d.mcap")
    q = ingest(path, mapping_from_dict(MCAP_MAP)).quality
    nav, rpm, sp = (q.streams[k] for k in ("/nav", "/rpm", "/sp"))
    assert (nav["messages"], nav["expected"], nav["dropped"]) == (1568, 1600, 32)
    assert (rpm["messages"], rpm["expected"], rpm["dropped"], rpm["drop_intervals"]) == (
        790, 800, 10, 5)
    assert sp["regular"] is None and sp["dropped"] is None  # on change: no period
    assert "42 dropped samples (intervals >= 1.5 periods: /nav 32, /rpm 10)" in q.problems
    indexed = {t["topic"]: t for t in info(path)["topics"]}
    assert info(path)["read_from"] == "summary"
    assert indexed["/nav"]["dropped"] == 32 and indexed["/rpm"]["expected"] == 800
    raw = _dropped_mcap(tmp_path / "raw.mcap", use_chunking=False, use_summary_offsets=False,
                        use_statistics=False)
    d = info(raw)
    assert d["read_from"] == "scan"
    scanned = {t["topic"]: t for t in d["topics"]}
    for topic in ("/nav", "/rpm"):
        assert scanned[topic] == indexed[topic]


def test_info_json_of_the_table_reports_drops(tmp_path):
    runner = CliRunner()
    out = tmp_path / "d.parquet"
    res = runner.invoke(app, ["ingest", str(_dropped_mcap(tmp_path / "d.mcap")), "--out",
                              str(out), "--map", str(_map_file(tmp_path, MCAP_MAP))])
    assert res.exit_code == 0, res.output
    assert "42 dropped samples" in res.stdout
    res = runner.invoke(app, ["info", str(out), "--json"])
    streams = json.loads(res.stdout)["quality"]["streams"]
    assert streams["/nav"]["dropped"] == 32 and streams["/rpm"]["dropped"] == 10
    res = runner.invoke(app, ["info", str(tmp_path / "d.mcap")])
    assert "32 dropped" in res.stdout and "10 dropped" in res.stdout


def _map_file(tmp_path: Path, mapping: dict) -> Path:
    lines = []
    for name, ch in mapping["channels"].items():
        lines.append(f"[channels.{name}]")
        lines += [f"{k} = {json.dumps(v) if isinstance(v, str) else 'inf'}" for k, v in ch.items()]
    path = tmp_path / "m.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_irregular_stream_is_a_problem_not_a_silent_zero(tmp_path):
    times = np.concatenate([k * 5.0 + np.arange(10) * 0.01 for k in range(6)])  # bursts
    q = ingest(_mcap(tmp_path / "b.mcap", {"/b": [(t, b'{"z": 1.0}') for t in times]}),
               mapping_from_dict({"channels": {"z": {"source": "/b:z"}}})).quality
    assert q.streams["/b"]["regular"] is False and q.streams["/b"]["dropped"] is None
    assert any("too irregular" in p and "/b" in p for p in q.problems)


def test_inf_and_absurd_values_are_invalid_and_missing(tmp_path):
    csv = tmp_path / "v.csv"
    csv.write_text("stamp_ms,spd,hdg\n"
                   f"{T0_MS},1.0,10\n{T0_MS + 100},inf,20\n{T0_MS + 200},1e308,-Infinity\n"
                   f"{T0_MS + 300},,1e999\n{T0_MS + 400},1.5,3.4e38\n{T0_MS + 500},2.0,50\n")
    res = ingest(csv, mapping_from_dict(CSV_MAP))
    q, f = res.quality, res.frame
    assert q.invalid_values == {"u": 2, "psi": 3} and q.empty_cells == {"u": 1, "psi": 0}
    assert f["u"].isna().tolist() == [False, True, True, True, False, False]
    assert f["psi"].notna().sum() == 3
    assert "5 invalid values (inf or |x| > 1e+20) set to missing" in q.problems

    msgs = [(0.0, b'{"u": 1.0}'), (0.1, b'{"u": 1e999}'), (0.2, b'{"u": -1e999}'),
            (0.3, b'{"u": 1e308}'), (0.4, b'{"u": 2.0}'), (0.5, b'{"u": 3.0}')]
    res = ingest(_mcap(tmp_path / "v.mcap", {"/nav": msgs}),
                 mapping_from_dict({"resample": {"rate_hz": 10}, "channels": {
                     "u": {"source": "/nav:u", "max_gap_s": 1.0}}}))
    assert res.quality.invalid_values == {"u": 3}
    np.testing.assert_allclose(res.frame["u"], [1.0, 1.25, 1.5, 1.75, 2.0, 3.0])


def test_bundled_and_real_logs_drop_what_they_should():
    from conftest import REPO, SHARED

    logs = REPO / "sample_logs"
    f1 = ingest(logs / "field-test-1.csv", logs / "field-test-1.map.toml").quality
    s = f1.streams["field-test-1.csv"]  # the planted 2 s gap at 240 s: one 2.1 s interval
    assert (s["dropped"], s["drop_intervals"], s["expected"]) == (20, 1, 6001)
    f2 = ingest(logs / "field-test-2.mcap", logs / "field-test-2.map.toml").quality
    assert all(s["dropped"] == 0 for k, s in f2.streams.items() if k != "/setpoint")
    assert f2.streams["/setpoint"]["regular"] is None and f2.problems == []
    real = SHARED / "data" / "real" / "ardusub-bluerov2-logs"
    if not real.exists():
        pytest.skip("shared ArduSub logs not present")
    tlog = ingest(real / "small.tlog", REPO / "docs" / "examples" / "ardusub-tlog.map.toml")
    assert tlog.quality.streams["ATTITUDE"]["dropped"] == 59  # receive times: an upper bound
    bin_streams = ingest(real / "small.BIN",
                         REPO / "docs" / "examples" / "ardusub-bin.map.toml").quality.streams
    assert {k: s["dropped"] for k, s in bin_streams.items()} == dict.fromkeys(
        ["ATT", "IMU[0]", "BARO[1]", "XKF1[0]", "BAT[0]", "RCOU"], 0)  # the autopilot's clock
