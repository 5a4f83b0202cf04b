"""CSV ingest: mapping, units, time formats, headings, quality counts, Parquet metadata."""

from __future__ import annotations

import contextlib
import hashlib
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvlog.errors import AuvlogError, LogFormatError, MappingError, QualityError
from auvlog.ingest import ingest, ingest_to_parquet
from auvlog.ingest.mapping import mapping_from_dict, mapping_from_text
from auvlog.synth_writers import KNOT, write_tank_csv, write_vehicle_logger_csv
from auvlog.table import read_table

START = "2024-06-01T10:00:00Z"


def fake_frame(duration: float = 30.0, rate: float = 50.0) -> pd.DataFrame:
    """A smooth canonical SI frame standing in for a simulator run."""
    t = np.arange(0.0, duration, 1.0 / rate)
    d = {"t": t, "u": 1.0 + 0.2 * np.sin(0.1 * t), "v": 0.01 * np.sin(t),
         "w": 0.02 * np.cos(t), "q": 0.01 * np.sin(0.5 * t), "r": 0.2 * np.cos(0.2 * t),
         "x": t, "y": 0.1 * t, "z": 2 + np.sin(0.05 * t), "theta": 0.05 * np.sin(0.3 * t),
         "psi": np.angle(np.exp(1j * (3.0 + 0.2 * t)))}  # crosses +-pi repeatedly
    for i in range(1, 5):
        d[f"n_{i}"] = 3 + np.sin(0.1 * t + i)
        d[f"T_pd_{i}"] = 5 + np.round(np.sin(0.1 * t + i), 1)
        d[f"V_{i}"] = 24 - 0.01 * t
        d[f"I_{i}"] = 2 + 0.1 * np.sin(t)
    d |= {"X": 10 + np.sin(t), "Z": np.cos(t), "M": 0.1 * np.sin(t), "N": 0.2 * np.cos(t),
          "u_d": np.where(t < duration / 2, 1.0, 1.5), "psi_d": np.where(t < duration / 3, 3.0, -3.0),
          "z_d": np.full_like(t, 2.0), "theta_d": np.zeros_like(t)}
    return pd.DataFrame(d)


def angle_err(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


@pytest.fixture(scope="module")
def logger_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("logger")
    truth = fake_frame()
    csv_path, map_path = write_vehicle_logger_csv(truth, d / "f1.csv", d / "f1.map.toml", START, 3)
    return truth, csv_path, map_path


def test_vehicle_logger_csv_round_trip(logger_csv):
    truth, csv_path, map_path = logger_csv
    header = csv_path.read_text().splitlines()[0]
    assert "spd_kn" in header and "hdg_deg" in header and "rpm_1" in header
    res = ingest(csv_path, map_path)
    f, q = res.frame, res.quality
    assert res.start_time_utc.isoformat() == "2024-06-01T10:00:00+00:00"
    assert q.duplicate_timestamps_removed == 3
    assert sum(q.empty_cells.values()) == 5
    assert len(q.gaps) == 1 and q.gaps[0][1] - q.gaps[0][0] == pytest.approx(2.02, abs=0.03)
    assert q.rows_read == len(f) + 3
    ref = truth.set_index(np.round(truth["t"], 6)).loc[np.round(f["t"], 6)]
    assert np.nanmax(np.abs(f["u"].to_numpy() - ref["u"].to_numpy())) < 1e-4 * KNOT / KNOT + 1e-4
    assert np.nanmax(np.abs(f["n_2"].to_numpy() - ref["n_2"].to_numpy())) < 0.05 / 60 + 1e-9
    assert np.nanmax(np.abs(f["V_3"].to_numpy() - ref["V_3"].to_numpy())) <= 5e-4 + 1e-9
    assert np.nanmax(angle_err(f["psi"], ref["psi"])) < math.radians(0.006)
    psi = f["psi"].dropna()
    assert psi.min() > -math.pi and psi.max() <= math.pi and psi.min() < -3.0


def test_parquet_metadata_has_units_sha_mapping_version_quality(logger_csv, tmp_path):
    _, csv_path, map_path = logger_csv
    out = tmp_path / "f1.parquet"
    ingest_to_parquet(csv_path, out, mapping=map_path)
    frame, meta = read_table(out)
    assert meta["units"]["u"] == "m/s" and meta["units"]["psi"] == "rad"
    assert meta["units"]["n_1"] == "rev/s" and meta["units"]["t"] == "s"
    assert meta["source_sha256"] == hashlib.sha256(csv_path.read_bytes()).hexdigest()
    assert meta["mapping"] == map_path.read_text()
    assert meta["auvlog_version"]
    assert meta["quality"]["duplicate_timestamps_removed"] == 3
    assert meta["start_time_utc"].startswith("2024-06-01T10:00:00")
    assert list(frame.columns)[:3] == ["t", "u", "v"]


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(("fmt", "values"), [
    ("epoch_s", ["1717236000.0", "1717236000.1", "1717236000.25"]),
    ("epoch_ms", ["1717236000000", "1717236000100", "1717236000250"]),
    ("epoch_us", ["1717236000000000", "1717236000100000", "1717236000250000"]),
    ("epoch_ns", ["1717236000000000000", "1717236000100000000", "1717236000250000000"]),
    ("iso8601", ["2024-06-01T10:00:00Z", "2024-06-01T10:00:00.100Z", "2024-06-01T10:00:00.250Z"]),
    ("seconds", ["5.0", "5.1", "5.25"]),
])
def test_time_formats(tmp_path, fmt, values):
    rows = "\n".join(f"{v},{k}" for k, v in enumerate(values))
    log = _write(tmp_path / "a.csv", f"when,d\n{rows}\n")
    m = mapping_from_dict({"time": {"column": "when", "format": fmt},
                           "channels": {"z": {"column": "d", "unit": "ft"}}})
    res = ingest(log, m)
    np.testing.assert_allclose(res.frame["t"], [0.0, 0.1, 0.25], atol=1e-6)  # float64 epoch s
    np.testing.assert_allclose(res.frame["z"], np.arange(3) * 0.3048)
    if fmt == "seconds":
        assert res.start_time_utc is None
    else:
        assert res.start_time_utc.isoformat() == "2024-06-01T10:00:00+00:00"


def test_headings_sign_scale_offset(tmp_path):
    log = _write(tmp_path / "h.csv", "t,hdg,depth_up,u\n0,350,-2,100\n1,10,-3,200\n2,180,-4,300\n")
    m = mapping_from_text("""
[time]
column = "t"
[channels.psi]
column = "hdg"
unit = "deg"
[channels.z]
column = "depth_up"
sign = -1
[channels.u]
column = "u"
unit = "cm/s"
scale = 2.0
offset = -100
""")
    f = ingest(log, m).frame
    np.testing.assert_allclose(f["psi"], np.radians([-10.0, 10.0, 180.0]))
    np.testing.assert_allclose(f["z"], [2.0, 3.0, 4.0])
    np.testing.assert_allclose(f["u"], [1.0, 3.0, 5.0])


def test_small_backward_step_sorted_and_counted_strict_fails(tmp_path):
    log = _write(tmp_path / "b.csv", "t,u\n0.0,0\n0.2,2\n0.1,1\n0.3,3\n")
    m = mapping_from_dict({"time": {"column": "t"}, "channels": {"u": {"column": "u"}}})
    res = ingest(log, m)
    assert res.quality.non_monotonic_time == 1
    np.testing.assert_allclose(res.frame["u"], [0, 1, 2, 3])
    with pytest.raises(QualityError, match="backward time steps"):
        ingest(log, m, strict=True)


def test_time_going_backwards_is_an_error(tmp_path):
    log = _write(tmp_path / "b.csv", "t,u\n10,0\n11,1\n12,2\n3,3\n4,4\n")
    m = mapping_from_dict({"time": {"column": "t"}, "channels": {"u": {"column": "u"}}})
    with pytest.raises(LogFormatError, match=r"time goes backwards by 9 s at row 4"):
        ingest(log, m)


def test_out_of_range_and_clock_jump_counted(tmp_path):
    lines = ["t,pitch,rpm"] + [f"{k * 0.1:.1f},10,100" for k in range(10)]
    lines += ["1.0,95,100", "1.1,10,600", "100.0,10,100", "100.1,-91,-700"]
    log = _write(tmp_path / "r.csv", "\n".join(lines) + "\n")
    m = mapping_from_dict({"time": {"column": "t"},
                           "channels": {"theta": {"column": "pitch", "unit": "deg"},
                                        "n_1": {"column": "rpm", "unit": "rpm"}}})
    q = ingest(log, m).quality
    assert q.out_of_range == {"theta": 2, "n_1": 2}  # |n| limit sqrt(30/0.87) rev/s = 352 rpm
    assert q.range_limits["n_1"] == pytest.approx(math.sqrt(30 / 0.87))
    assert q.clock_jumps == [(pytest.approx(1.1), pytest.approx(98.9))] and q.gaps == []


def test_non_numeric_cells_counted_not_dropped(tmp_path):
    log = _write(tmp_path / "n.csv", "t,u\n0,1\n1,oops\n2,3\n3,\n")
    m = mapping_from_dict({"time": {"column": "t"}, "channels": {"u": {"column": "u"}}})
    q = ingest(log, m).quality
    assert q.bad_cells == {"u": 1} and q.empty_cells == {"u": 1}


def test_resample_csv_on_request(tmp_path):
    log = _write(tmp_path / "s.csv", "t,u,sp\n0,0,1\n1,1,1\n2,2,5\n4,4,5\n")
    m = mapping_from_dict({"time": {"column": "t"}, "resample": {"max_gap_s": 1.5},
                           "channels": {"u": {"column": "u"}, "u_d": {"column": "sp"}}})
    res = ingest(log, m, rate_hz=2.0)
    f = res.frame
    np.testing.assert_allclose(f["t"], np.arange(9) * 0.5)
    np.testing.assert_allclose(f["u"][:5], [0, 0.5, 1, 1.5, 2])
    assert f["u"][5:8].isna().all() and f["u"].iloc[8] == 4  # not across the 2 s gap
    np.testing.assert_allclose(f["u_d"][:5], [1, 1, 1, 1, 5])  # zero-order hold
    assert res.quality.gap_samples == {"u": 3, "u_d": 3}


def test_canonical_header_csv_needs_no_mapping(tmp_path):
    log = _write(tmp_path / "c.csv", "t[ms],u[knot],psi[deg]\n0,1,90\n500,2,270\n")
    f = ingest(log).frame
    np.testing.assert_allclose(f["t"], [0, 0.5])
    np.testing.assert_allclose(f["u"], [KNOT, 2 * KNOT])
    np.testing.assert_allclose(f["psi"], [math.pi / 2, -math.pi / 2])


def test_tank_csv_ingests_with_its_mapping(tmp_path):
    n = np.r_[np.linspace(-5, 5, 11), np.linspace(-5, 5, 11)]
    data = {"thruster": np.r_[[1] * 11, [2] * 11], "n": n, "thrust": 0.87 * n * np.abs(n),
            "V": 24 + 0 * n, "I": 0.1 * n**2, "t": np.arange(22.0)}
    csv_path, map_path = write_tank_csv(data, tmp_path / "tank.csv")
    f = ingest(csv_path, map_path).frame
    np.testing.assert_allclose(f["n_meas"], n, atol=1e-3)
    np.testing.assert_allclose(f["thrust_meas"], data["thrust"], atol=1e-3)
    assert list(f["thruster"]) == list(data["thruster"])


UNITS = {"u": ["m/s", "knot", "km/h", "cm/s"], "z": ["m", "ft", "mm"],
         "psi": ["rad", "deg"], "n_1": ["rev/s", "rpm", "Hz"], "V_1": ["V", "mV"]}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.permutations(list(UNITS)), pick=st.lists(st.integers(0, 3), min_size=5, max_size=5),
       data=st.lists(st.floats(-3, 3, allow_nan=False), min_size=5, max_size=5))
def test_property_random_column_orders_and_units_round_trip(tmp_path, order, pick, data):
    from auvlog.units import conversion

    units = {c: UNITS[c][p % len(UNITS[c])] for c, p in zip(UNITS, pick, strict=True)}
    si = {c: np.array(data) + k for k, c in enumerate(UNITS)}
    cols = {"stamp": np.arange(5) * 100}
    for c in order:
        k, b = conversion(units[c], "rad" if c == "psi" else {"u": "m/s", "z": "m", "n_1": "rev/s",
                                                              "V_1": "V"}[c])
        cols[f"col_{c}"] = (si[c] - b) / k
    log = tmp_path / "p.csv"
    pd.DataFrame(cols).to_csv(log, index=False, float_format="%.17g")
    m = mapping_from_dict({"time": {"column": "stamp", "format": "epoch_ms"},
                           "channels": {c: {"column": f"col_{c}", "unit": units[c]} for c in order}})
    f = ingest(log, m).frame
    for c in UNITS:
        if c == "psi":
            assert np.max(angle_err(f[c], si[c])) < 1e-9
        else:
            np.testing.assert_allclose(f[c], si[c], rtol=1e-9, atol=1e-9)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.one_of(st.binary(max_size=300),
                      st.text(alphabet=st.sampled_from("t,u;\n\r\t 0123456789.-eE\"x"), max_size=300)
                      .map(str.encode)))
def test_property_garbage_raises_only_auvlog_errors(tmp_path, blob):
    log = tmp_path / "g.csv"
    log.write_bytes(blob)
    m = mapping_from_dict({"time": {"column": "t"}, "channels": {"u": {"column": "u"}}})
    with contextlib.suppress(AuvlogError):  # anything else fails the test
        ingest(log, m)


def test_mapping_errors_name_the_key(tmp_path):
    with pytest.raises(MappingError, match=r"channels\.uu: unknown key \(did you mean 'u'\?\)"):
        mapping_from_dict({"channels": {"uu": {"column": "a"}}})
    with pytest.raises(MappingError, match=r"channels\.u\.colum: unknown key"):
        mapping_from_dict({"channels": {"u": {"colum": "a"}}})
    with pytest.raises(MappingError, match=r"channels\.z\.unit: unit 'rpm' is"):
        mapping_from_dict({"channels": {"z": {"column": "a", "unit": "rpm"}}})
    with pytest.raises(MappingError, match=r"channels\.u\.unit: unknown unit 'knotz'"):
        mapping_from_dict({"channels": {"u": {"column": "a", "unit": "knotz"}}})
    with pytest.raises(MappingError, match=r"time\.format: unknown time format 'epoch_sec'"):
        mapping_from_dict({"time": {"format": "epoch_sec"}})


def _rows(n: int) -> list[str]:
    return [f"{k * 0.1:.1f},{k * 0.01:.2f},{k % 360}" for k in range(n)]


@pytest.mark.parametrize("ending", ["", "\n", "\r\n"])
@pytest.mark.parametrize("piece_bytes", [None, 256, 16])  # 16: the cut line is a piece
def test_cut_last_line_dropped_and_counted(tmp_path, monkeypatch, ending, piece_bytes):
    from auvlog.ingest import csv_reader

    rows = _rows(100)
    whole = ingest(_write(tmp_path / "whole.csv", "t,u,psi[deg]\n" + "\n".join(rows) + "\n"))
    if piece_bytes:
        monkeypatch.setattr(csv_reader, "PIECE_BYTES", piece_bytes)
    cut = _write(tmp_path / "cut.csv", "t,u,psi[deg]\n" + "\n".join(rows) + "\n10.0,1.0"
                 + ending)
    res = ingest(cut)
    pd.testing.assert_frame_equal(res.frame, whole.frame)
    q = res.quality
    assert q.rows_read == 100 and q.bad_data == 1
    assert q.bad_data_detail == {
        "truncated CSV: the last line (line 102, 2 of 3 fields) is cut short": 1}
    assert "the log is cut short: its last record is lost, what came before it is read" in \
        q.problems
    with pytest.raises(QualityError, match="cut short"):
        ingest(cut, strict=True)


def test_last_line_without_newline_is_whole(tmp_path):
    rows = _rows(20)
    with_nl = ingest(_write(tmp_path / "a.csv", "t,u\n" + "\n".join(r[:r.rindex(",")]
                                                                  for r in rows) + "\n"))
    without = ingest(_write(tmp_path / "b.csv", "t,u\n" + "\n".join(r[:r.rindex(",")]
                                                                   for r in rows)))
    pd.testing.assert_frame_equal(with_nl.frame, without.frame)
    assert without.quality.bad_data == 0 and not without.quality.problems


@pytest.mark.parametrize("piece_bytes", [None, 256, 16])
def test_malformed_middle_line_names_it(tmp_path, monkeypatch, piece_bytes):
    from auvlog.ingest import csv_reader

    if piece_bytes:
        monkeypatch.setattr(csv_reader, "PIECE_BYTES", piece_bytes)
    rows = _rows(100)
    rows[60] = "6.0,0.6"  # line 62
    log = _write(tmp_path / "m.csv", "t,u,psi[deg]\n" + "\n".join(rows) + "\n9.9,1")
    with pytest.raises(LogFormatError, match=r"m\.csv: line 62: expected 3 fields, got 2$"):
        ingest(log)
    rows[60] = "6.0,0.6,1,2"
    _write(log, "t,u,psi[deg]\n" + "\n".join(rows) + "\n")
    with pytest.raises(LogFormatError, match=r"line 62: expected 3 fields, got 4$"):
        ingest(log)


def test_cut_utf16_file_names_the_line(tmp_path):
    log = tmp_path / "w.csv"
    log.write_bytes("t,u\n0,1\n1,2\n2".encode("utf-16"))
    m = mapping_from_dict({"csv": {"encoding": "utf-16"}, "time": {"column": "t"},
                           "channels": {"u": {"column": "u"}}})
    with pytest.raises(LogFormatError, match=r"line 4: expected 2 fields, got 1"):
        ingest(log, m)


def test_near_canonical_columns_are_problems_others_are_listed(tmp_path):
    rows = ["t[s],u [m/s],Psi[deg],psi_d[deg],z[m],z_d[m],temp_C"] + [
        f"{k * 0.1:.1f},1.0,{(355 + k * 0.2) % 360:.2f},0,2.0,2.0,12" for k in range(100)]
    log = _write(tmp_path / "near.csv", "\n".join(rows) + "\n")
    res = ingest(log)
    assert list(res.frame.columns) == ["t", "u", "z", "psi_d", "z_d"]
    q = res.quality
    assert q.unused_columns == {"Psi[deg]": "psi", "temp_C": None}
    assert q.problems == ["1 columns not read that look like channels: 'Psi[deg]' "
                          "(did you mean 'psi'?)"]
    assert q.to_dict()["unused_columns"] == {"Psi[deg]": "psi", "temp_C": None}
    with pytest.raises(QualityError, match="did you mean 'psi'"):
        ingest(log, strict=True)
    m = mapping_from_dict({"time": {"column": "t[s]"}, "channels": {"u": {"column": "u [m/s]"}}})
    q = ingest(log, m).quality  # a mapping leaves columns out on purpose: listed, no problem
    assert q.unused_columns == dict.fromkeys(
        ["Psi[deg]", "psi_d[deg]", "z[m]", "z_d[m]", "temp_C"])
    assert q.problems == []


def test_near_channel_suggestions():
    from auvlog.ingest.mapping import near_channel

    assert near_channel("PSI", set()) == "psi"
    assert near_channel("n1(rpm)", set()) == "n_1"
    assert near_channel("psi_cmd[deg]", set()) == "psi_d"
    assert near_channel("Psi[deg]", {"psi"}) is None  # psi is read from another column
    assert [near_channel(c, set()) for c in ("depth", "rpm_1", "time_utc", "V_batt",
                                             "z_ekf", "temp")] == [None] * 6


def test_csv_export_round_trip_keeps_the_start(logger_csv, tmp_path):
    from auvlog.ingest.export import export_table

    _, csv_path, map_path = logger_csv
    first = ingest_to_parquet(csv_path, tmp_path / "a.parquet", mapping=map_path)
    export_table(tmp_path / "a.parquet", "csv", tmp_path / "a.csv", layouts=False)
    again = ingest(tmp_path / "a.csv")
    assert again.metadata["start_time_utc"] == first.metadata["start_time_utc"]
    np.testing.assert_array_equal(again.frame["t"], first.frame["t"])
    assert again.quality.unused_columns == {}
    cut = tmp_path / "late.csv"  # rows from t = 1 s on: the start moves with them
    lines = (tmp_path / "a.csv").read_text().splitlines()
    cut.write_text("\n".join(lines[:1] + lines[1 + 50:]) + "\n")
    late = ingest(cut)
    assert pd.Timestamp(late.metadata["start_time_utc"]) == pd.Timestamp(
        first.metadata["start_time_utc"]) + pd.Timedelta(first.frame["t"].iloc[50], "s")


def test_time_utc_checked_against_t(tmp_path):
    head = "t[s],time_utc,u[m/s]\n"
    ok = _write(tmp_path / "ok.csv", head + "5,,1\n6,2024-06-01T10:00:01Z,1\n"
                "7,2024-06-01T10:00:02.0005Z,1\n")  # 0.5 ms: within the rounding allowed
    res = ingest(ok)
    assert res.metadata["start_time_utc"] == "2024-06-01T10:00:00+00:00"
    np.testing.assert_array_equal(res.frame["t"], [0.0, 1.0, 2.0])
    off = _write(tmp_path / "off.csv", head + "0,2024-06-01T10:00:00Z,1\n"
                 "1,2024-06-01T10:00:01.002Z,1\n")
    with pytest.raises(LogFormatError, match=r"time_utc: rows 1 and 2 disagree with t by "
                                             r"0\.002 s"):
        ingest(off)
    bad = _write(tmp_path / "bad.csv", head + "0,2024-06-01T10:00:00Z,1\n1,soon,1\n")
    with pytest.raises(LogFormatError, match=r"time_utc: row 2: not an ISO 8601 time: 'soon'"):
        ingest(bad)
