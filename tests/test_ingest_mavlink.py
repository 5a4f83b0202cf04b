"""ArduPilot ingest: DataFlash .BIN and MAVLink .tlog.

The real files are three ArduSub logs nobody here wrote (clydemcqueen/ardusub_log_tools,
see their SOURCE.md); the counts checked below are the ones SOURCE.md reports. A small
DataFlash log written here covers what the real ones lack: GPS time, instances, FMTU
multipliers.
"""

from __future__ import annotations

import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import require, stderr_lines
from typer.testing import CliRunner

from auvlog.errors import AuvlogError, LogFormatError, MappingError, QualityError
from auvlog.ingest import info, ingest, ingest_to_parquet
from auvlog.ingest.mapping import mapping_from_dict
from auvlog.table import read_table
from auvlog_cli.app import app

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real" / "ardusub-bluerov2-logs"
BIN_MAP = REPO / "docs" / "examples" / "ardusub-bin.map.toml"
TLOG_MAP = REPO / "docs" / "examples" / "ardusub-tlog.map.toml"
BAD_TLOG = "2023-04-18 11-03-34.tlog"
runner = CliRunner()


@pytest.fixture(scope="module")
def real() -> Path:
    require((REAL / "small.BIN").exists(), "shared ArduSub logs")
    return REAL


def _types(d: dict) -> dict[str, int]:
    return {t["name"]: t["messages"] for t in d["message_types"]}


def _fields(d: dict, name: str) -> dict[str, str | None]:
    t = next(t for t in d["message_types"] if t["name"] == name)
    return {f["name"]: f["unit"] for f in t["fields"]}


# ----------------------------------------------------------------------------- info
def test_info_small_bin_matches_source_md(real):
    d = info(real / "small.BIN")
    assert d["format"] == "dataflash" and d["firmware"] == "ArduSub V4.1.0 (89639005)"
    assert d["messages"] == 7510 and d["types"] == 39 and d["bad_data"] == 0
    counts = _types(d)
    assert {k: counts[k] for k in ("PARM", "IMU", "MAG", "BARO")} == {
        "PARM": 876, "IMU": 594, "MAG": 474, "BARO": 474}
    ten_hz = ["BAT", "CTUN", "ATT", "XKF1", "XKF2", "XKF3", "XKF4", "XKF5", "XKFS", "XKQ",
              "AHR2", "RATE", "MOTB", "RCIN", "RCI2", "RCOU", "VIBE", "CTRL"]
    assert {counts[k] for k in ten_hz} == {237}
    assert {k: counts[k] for k in ("FMT", "FMTU", "MAV", "XKV1", "XKV2", "UNIT", "DU32", "DSF",
                                   "MULT", "MSG", "XKT", "MAVC", "PM", "EV", "MODE", "ARM")} == {
        "FMT": 152, "FMTU": 152, "MAV": 69, "XKV1": 48, "XKV2": 48, "UNIT": 34, "DU32": 24,
        "DSF": 23, "MULT": 14, "MSG": 9, "XKT": 5, "MAVC": 5, "PM": 2, "EV": 2, "MODE": 1,
        "ARM": 1}
    att = next(t for t in d["message_types"] if t["name"] == "ATT")
    assert att["first_s"] == pytest.approx(265.74, abs=0.01)
    assert att["last_s"] == pytest.approx(289.34, abs=0.01)
    assert att["rate_hz"] == pytest.approx(10.0, rel=1e-3)
    baro = next(t for t in d["message_types"] if t["name"] == "BARO")
    assert baro["instances"] == {"0": 237, "1": 237}
    # units from the log's FMTU/UNIT/MULT records
    assert _fields(d, "ATT")["Yaw"] == "deg" and _fields(d, "BAT")["Volt"] == "V"
    assert _fields(d, "RCOU")["C1"] == "us" and _fields(d, "BARO")["Press"] == "Pa"
    assert _fields(d, "XKF1")["VN"] == "m/s" and _fields(d, "CTUN")["CRt"] == "cm/s"
    assert d["start_time_utc"] is None  # no GPS on this vehicle
    # the data span 265.68-289.40 s (IMU first); PARM and MSG records written up to 401 s do not count
    assert d["duration_s"] == pytest.approx(289.398 - 265.679, abs=0.01)
    assert {t["name"]: t["rate_hz"] for t in d["message_types"]
            if t["name"] in ("PARM", "MULT", "UNIT", "MSG")} == dict.fromkeys(
        ("PARM", "MULT", "UNIT", "MSG"))  # event records have no rate (MULT was 393,939 Hz)


def test_info_small_tlog_matches_source_md(real):
    d = info(real / "small.tlog")
    assert d["format"] == "tlog" and d["firmware"].startswith("ArduSub V4.1.1 BETA5")
    assert d["frame"] == "VECTORED_6DOF"
    assert d["messages"] == 35916 and d["types"] + 1 == 47  # + BAD_DATA, as pymavlink counts
    assert d["bad_data"] == 4
    counts = _types(d)
    assert {k: counts[k] for k in ("ATTITUDE", "AHRS2", "NAMED_VALUE_FLOAT", "VFR_HUD",
                                   "MANUAL_CONTROL", "HEARTBEAT", "GPS_INPUT", "PARAM_VALUE",
                                   "SYSTEM_TIME", "SCALED_PRESSURE2")} == {
        "ATTITUDE": 5245, "AHRS2": 5245, "NAMED_VALUE_FLOAT": 4224, "VFR_HUD": 3060,
        "MANUAL_CONTROL": 1450, "HEARTBEAT": 1056, "GPS_INPUT": 1011, "PARAM_VALUE": 888,
        "SYSTEM_TIME": 794, "SCALED_PRESSURE2": 635}
    assert {counts[k] for k in ("GLOBAL_POSITION_INT", "AHRS", "HWSTATUS", "MOUNT_STATUS",
                                "EKF_STATUS_REPORT", "LOCAL_POSITION_NED", "VIBRATION",
                                "BATTERY_STATUS")} == {792}
    assert {counts[k] for k in ("SYS_STATUS", "POWER_STATUS", "MEMINFO", "NAV_CONTROLLER_OUTPUT",
                                "MISSION_CURRENT", "SERVO_OUTPUT_RAW", "RC_CHANNELS", "RAW_IMU",
                                "SCALED_IMU2", "SCALED_PRESSURE", "GPS_RAW_INT")} == {528}
    assert d["start_time_utc"].startswith("2023-05-04T17:15:41.05")  # 1683220541.05
    assert d["duration_s"] == pytest.approx(1683220804.49 - 1683220541.05, abs=0.02)  # 263.4 s
    assert _fields(d, "ATTITUDE")["yaw"] == "rad" and _fields(d, "VFR_HUD")["heading"] == "deg"
    assert _fields(d, "SCALED_PRESSURE2")["press_abs"] == "hPa"
    assert _fields(d, "SERVO_OUTPUT_RAW")["servo1_raw"] == "us"
    nvf = next(t for t in d["message_types"] if t["name"] == "NAMED_VALUE_FLOAT")
    assert set(nvf["instances"]) == {"CamPan", "CamTilt", "InputHold", "Lights1", "Lights2",
                                     "PilotGain", "RollPitch", "TetherTrn"}


def test_info_bad_data_tlog(real):
    d = info(real / BAD_TLOG)
    assert d["messages"] == 52103 and d["types"] + 1 == 45 and d["bad_data"] == 1967
    assert d["firmware"] == "ArduSub V4.1.0 (89639005)"
    counts = _types(d)
    assert {k: counts[k] for k in ("MANUAL_CONTROL", "ATTITUDE", "AHRS2", "NAMED_VALUE_FLOAT",
                                   "PARAM_VALUE", "VFR_HUD", "HEARTBEAT", "DISTANCE_SENSOR")} == {
        "MANUAL_CONTROL": 7463, "ATTITUDE": 6210, "AHRS2": 6210, "NAMED_VALUE_FLOAT": 5016,
        "PARAM_VALUE": 4443, "VFR_HUD": 3117, "HEARTBEAT": 1257, "DISTANCE_SENSOR": 919}
    assert d["duration_s"] == pytest.approx(1681841014.11 - 1681840697.68, abs=0.02)  # 316.4 s
    # BlueOS DISTANCE_SENSOR messages with bad CRCs are most of them
    assert d["bad_data_detail"]["bad CRC: DISTANCE_SENSOR"] > 1900


def test_info_cli_lists_types_and_units(real):
    res = runner.invoke(app, ["info", str(real / "small.BIN")])
    assert res.exit_code == 0, res.output
    assert "ArduSub V4.1.0" in res.stdout and "7510 messages of 39 types" in res.stdout
    att = next(line for line in res.stdout.splitlines() if line.split()[:1] == ["ATT"])
    assert "237 msgs" in att and "Yaw[deg]" in att
    res = runner.invoke(app, ["info", str(real / BAD_TLOG), "--json"])
    assert res.exit_code == 0 and '"bad_data": 1967' in res.stdout


def test_decoded_values_agree_with_pymavlink(real):
    """The numpy DataFlash decoder against pymavlink's own DFReader, value by value."""
    from pymavlink.DFReader import DFReader_binary

    from auvlog.ingest.mavlink_reader import scan_dataflash

    ref = DFReader_binary(str(real / "small.BIN"))
    want: dict[str, list[float]] = {"Yaw": [], "Alt1": [], "C13": [], "Volt": []}
    while (m := ref.recv_match(type=["ATT", "BARO", "RCOU", "BAT"])) is not None:
        kind = m.get_type()
        if kind == "ATT":
            want["Yaw"].append(m.Yaw)
        elif kind == "BARO" and m.I == 1:
            want["Alt1"].append(m.Alt)
        elif kind == "RCOU":
            want["C13"].append(m.C13)
        elif kind == "BAT":
            want["Volt"].append(m.Volt)
    log = scan_dataflash(real / "small.BIN")
    (att,), (baro,) = log.by_name("ATT"), log.by_name("BARO")
    rows = log.rows(baro)
    np.testing.assert_array_equal(log.column(att, "Yaw"), want["Yaw"])
    np.testing.assert_array_equal(log.column(baro, "Alt", rows[rows["I"] == 1]), want["Alt1"])
    np.testing.assert_array_equal(log.column(log.by_name("RCOU")[0], "C13"), want["C13"])
    np.testing.assert_allclose(log.column(log.by_name("BAT")[0], "Volt"), want["Volt"])
    assert set(want["C13"]) == {1100.0}


# ----------------------------------------------------------------------------- ingest
def test_ingest_small_bin_with_example_mapping(real):
    res = ingest(real / "small.BIN", BIN_MAP)
    f, q = res.frame, res.quality
    assert res.metadata["source_format"] == "dataflash" and res.start_time_utc is None
    assert f["t"].iloc[-1] == pytest.approx(23.6, abs=0.15)  # ATT TimeUS 265.74 .. 289.34
    psi = f["psi"].dropna()
    assert ((psi > -math.pi) & (psi <= math.pi)).all()
    # ATT.Yaw 213.8..213.9 deg (FMTU: deg) -> rad, wrapped: near -146.1 deg
    assert psi.min() >= math.radians(213.75 - 360) and psi.max() <= math.radians(213.95 - 360)
    assert f["theta"].dropna().between(math.radians(-0.66), math.radians(-0.57)).all()
    assert res.metadata["mapping_resolved"]["psi"]["unit"] == "deg"
    # depth, down positive, from the external sensor (BARO[1].Alt is -0.016..0 m); the
    # internal baro (BARO[0], about -10 m) is not mixed in
    assert f["z"].dropna().between(0.0, 0.02).all()
    assert f["V_batt"].dropna().between(17.3, 17.45).all()
    assert f["I_batt"].dropna().between(-11.4, -11.0).all()  # the logged sign quirk, as is
    assert f["pwm_1"].dropna().between(1500, 1506).all() and res.units["pwm_1"] == "us"
    assert q.rows_read == 5 * 237 + 594 and q.problems == []
    assert q.streams["BARO[1]"]["messages"] == 237 and q.streams["ATT"]["time"] == "TimeUS"


def test_ingest_small_tlog_with_example_mapping(real, tmp_path):
    out = tmp_path / "small.parquet"
    res = ingest_to_parquet(real / "small.tlog", out, mapping=TLOG_MAP)
    f, q = res.frame, res.quality
    assert res.start_time_utc.isoformat().startswith("2023-05-04T17:15:41")
    assert f["t"].iloc[-1] == pytest.approx(263.4, abs=0.2)
    psi = f["psi"].dropna()
    assert ((psi > -math.pi) & (psi <= math.pi)).all() and len(psi) > 5000
    assert f["theta"].abs().max() <= math.radians(3.2)
    assert f["V_batt"].dropna().between(15.48, 16.24).all()  # mV -> V
    assert f["I_batt"].dropna().between(0.34, 3.40).all()  # cA -> A
    pwm = f[[f"pwm_{i}" for i in range(1, 6)]].to_numpy()
    assert np.nanmin(pwm) >= 1423 - 1e-9 and np.nanmax(pwm) <= 1723 + 1e-9
    assert q.bad_data == 4 and q.streams["ATTITUDE"]["sender"] == "1/1"
    assert res.metadata["mapping_resolved"]["V_batt"]["unit"] == "mV"
    _, meta = read_table(out)
    assert meta["quality"]["bad_data"] == 4 and meta["units"]["psi"] == "rad"


def test_heading_in_degrees_wraps_like_attitude_yaw(real):
    """VFR_HUD.heading (integer deg, 192..241) -> psi in (-pi, pi], against ATTITUDE.yaw."""
    m = mapping_from_dict({"resample": {"rate_hz": 10},
                           "channels": {"psi": {"source": "VFR_HUD:heading"}},
                           "extra": {"yaw": {"source": "ATTITUDE:yaw"}}})
    f = ingest(real / "small.tlog", m).frame.dropna()
    assert f["psi"].max() < -2.0 and f["psi"].min() > -math.pi  # 192..241 deg
    diff = np.angle(np.exp(1j * (f["psi"] - f["yaw"])))
    assert np.median(np.abs(diff)) < math.radians(1.0)


def test_bad_data_counted_in_quality(real):
    res = ingest(real / BAD_TLOG, TLOG_MAP)
    q = res.quality
    assert q.bad_data == 1967 and q.bad_data_detail["bad CRC: DISTANCE_SENSOR"] == 1949
    assert any("1967 corrupt records" in p for p in q.problems)
    assert res.metadata["quality"]["bad_data"] == 1967
    with pytest.raises(QualityError, match="1967 corrupt records"):
        ingest(real / BAD_TLOG, TLOG_MAP, strict=True)


def test_truncated_copies_are_read_up_to_the_cut(real, tmp_path):
    """A log cut mid-record (power loss, copy while written) is read as far as it goes; the
    cut is one corrupt record in the quality report, and --strict refuses it in one line."""
    cases = [("small.BIN", BIN_MAP, "truncated DataFlash log", 23.6),
             ("small.tlog", TLOG_MAP, "truncated MAVLink telemetry log", 263.4)]
    for name, mapping, expected, full_s in cases:
        data = (real / name).read_bytes()
        cut = tmp_path / f"cut {name}"
        cut.write_bytes(data[: len(data) // 2 + 7])
        whole, half = ingest(real / name, mapping), ingest(cut, mapping)
        q = half.quality
        assert [k for k in q.bad_data_detail if expected in k] and q.bad_data == \
            whole.quality.bad_data + 1
        said = "the log is cut short" if not whole.quality.bad_data else "the last record cut short"
        assert any(said in p for p in q.problems), q.problems
        assert 0 < q.rows_read < whole.quality.rows_read
        assert 0.1 * full_s < half.frame["t"].iloc[-1] < 0.9 * full_s
        assert info(cut)["truncated"].startswith(expected)
        assert info(real / name)["truncated"] is None
        out = tmp_path / f"{name}.parquet"
        res = runner.invoke(app, ["ingest", str(cut), "--map", str(mapping), "--out", str(out),
                                  "--strict"])
        assert res.exit_code == 2, res.output
        lines = stderr_lines(res.stderr)
        assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
        assert said in lines[0] and cut.name in lines[0]
        assert "Traceback" not in res.output and not out.exists()
        res = runner.invoke(app, ["ingest", str(cut), "--map", str(mapping), "--out", str(out)])
        assert res.exit_code == 0, res.output
        assert read_table(out)[1]["quality"]["bad_data"] == q.bad_data


def test_corrupt_bytes_are_counted_and_random_damage_only_raises_auvlog_errors(real, tmp_path,
                                                                                 capsys):
    data = (real / "small.BIN").read_bytes()
    bad = bytearray(data)
    bad[150_000:150_200] = b"\x55" * 200  # 200 bytes of garbage mid-file
    (tmp_path / "bad.BIN").write_bytes(bytes(bad))
    res = ingest(tmp_path / "bad.BIN", BIN_MAP)
    assert res.quality.bad_data >= 1 and res.quality.problems
    assert res.quality.rows_read < 5 * 237 + 594  # the messages in the garbage are gone
    rng = np.random.default_rng(3)
    fuzz = tmp_path / "fuzz.BIN"
    cuts = 0
    for k in range(12):
        b = bytearray(data)
        if k % 3 == 0:
            pos = int(rng.integers(0, len(b) - 16))
            b[pos:pos + 16] = rng.bytes(16)
        elif k % 3 == 1:
            b = b[: int(rng.integers(1, len(b)))]
        else:
            b[int(rng.integers(0, 20_000))] ^= 0xFF  # inside the FMT/UNIT/FMTU preamble
        fuzz.write_bytes(bytes(b))
        try:
            res = ingest(fuzz, BIN_MAP)
        except AuvlogError:  # anything else fails the test
            continue
        cuts += k % 3 == 1 and any("truncated" in r for r in res.quality.bad_data_detail)
    assert cuts >= 3  # a cut at a random byte is almost never a record boundary
    tlog = (real / "small.tlog").read_bytes()
    first = 8 + 8 + tlog[9] + (4 if tlog[8] == 0xFD else 0)  # one record: time + packet
    (tmp_path / "junk.tlog").write_bytes(tlog[:first] + b"\x00junk" + tlog[first:])
    d = info(tmp_path / "junk.tlog")  # resynchronised on the next timestamp + marker
    assert d["bad_data_detail"] == {"bad prefix (bytes skipped)": 1, **info(
        real / "small.tlog")["bad_data_detail"]}
    assert _types(d)["ATTITUDE"] == 5245
    assert capsys.readouterr() == ("", "")  # the library never prints, even on bad bytes


# ----------------------------------------------------------------------------- mapping
def test_mapping_errors_name_the_problem(real):
    bin_, tlog = real / "small.BIN", real / "small.tlog"
    cases = [
        (bin_, {"channels": {"z": {"source": "BARO:Alt", "sign": -1}}},
         r"BARO has 2 instances \(I = 0, 1\).*BARO\[0\]"),
        (bin_, {"channels": {"z": {"source": "BARO[3]:Alt"}}}, r"no instance I = 3"),
        (bin_, {"channels": {"psi": {"source": "ATTX:Yaw"}}}, r"'ATTX' not in the log \(types:"),
        (bin_, {"channels": {"psi": {"source": "ATT:Yawn"}}}, r"no field 'Yawn'.*DesYaw"),
        (bin_, {"channels": {"psi": {"source": "ATT:Yaw", "unit": "rad"}}},
         r"channels\.psi\.unit: ATT\.Yaw is logged in 'deg'"),
        (bin_, {"extra": {"thr": {"source": "CTUN:ThO"}}}, r"extra\.thr\.unit: CTUN\.ThO has no "
                                                          r"unit in the log's FMTU: give `unit`"),
        (bin_, {"channels": {"z": {"source": "ATT:Yaw"}}}, r"channels\.z\.unit"),
        (tlog, {"extra": {"l": {"source": "NAMED_VALUE_FLOAT.value", "unit": "1"}}},
         r"NAMED_VALUE_FLOAT has 8 instances \(name = CamPan"),
        (tlog, {"channels": {"psi": {"source": "ATTITUDE.yaw", "unit": "deg"}}},
         r"ATTITUDE\.yaw is logged in 'rad'"),
        (tlog, {"time": {"source": "time_boot_ms"}, "channels": {"psi": {"source": "ATTITUDE.yaw"}}},
         r"time\.source"),
    ]
    for log, table, pattern in cases:
        with pytest.raises(MappingError, match=pattern):
            ingest(log, mapping_from_dict(table))
    with pytest.raises(MappingError, match=r"needs a mapping.*ardusub-bin\.map\.toml"):
        ingest(bin_)


def test_instances_dotted_sources_and_explicit_units(real):
    m = mapping_from_dict({"channels": {"psi": {"source": "ATT.Yaw"}},
                           "extra": {"lights": {"source": "NAMED_VALUE_FLOAT[Lights1]:value",
                                                "unit": "1"}}})
    with pytest.raises(MappingError, match="NAMED_VALUE_FLOAT"):  # not in a BIN
        ingest(real / "small.BIN", m)
    m = mapping_from_dict({"resample": {"rate_hz": 2},
                           "extra": {"lights": {"source": "NAMED_VALUE_FLOAT[Lights1]:value",
                                                "unit": "1"},
                                     "press": {"source": "SCALED_PRESSURE2.press_abs",
                                               "si_unit": "hPa"}}})
    res = ingest(real / "small.tlog", m)
    assert res.quality.streams["NAMED_VALUE_FLOAT[Lights1]"]["messages"] == 528
    assert res.frame["press"].dropna().between(1015.4, 1018.0).all()  # hPa kept, SOURCE.md
    # a unit of another dimension with scale/offset is a deliberate conversion: depth from
    # pressure (fresh water), z = (p - 1015.4 hPa) * 100 / (rho g)
    k = 100 / (997.0 * 9.80665)
    m = mapping_from_dict({"channels": {"z": {"source": "SCALED_PRESSURE2.press_abs",
                                              "unit": "m", "scale": k, "offset": -1015.4 * k}}})
    z = ingest(real / "small.tlog", m).frame["z"].dropna()
    assert z.between(-1e-3, 0.03).all()  # "< 0.03 m of water"


def test_mcap_extra_without_unit_still_fails(tmp_path):
    from test_ingest_mcap import _json_mcap

    path = _json_mcap(tmp_path / "x.mcap", {"/a": [(0.0, {"val": 1.0}), (0.1, {"val": 2.0})]})
    with pytest.raises(MappingError, match=r"extra\.val\.unit: an extra column needs a `unit`"):
        ingest(path, mapping_from_dict({"extra": {"val": {"source": "/a:val"}}}))


# ----------------------------------------------------------------------------- synthetic
def _rec(tid: int, fmt: str, *values) -> bytes:
    return b"\xa3\x95" + bytes([tid]) + struct.pack("<" + fmt, *values)


def _fmt(tid: int, name: str, fmt: str, cols: str) -> bytes:
    from pymavlink.DFReader import FORMAT_TO_STRUCT

    size = 3 + struct.calcsize("<" + "".join(FORMAT_TO_STRUCT[c][0] for c in fmt))
    return _rec(0x80, "BB4s16s64s", tid, size, name.encode(), fmt.encode(), cols.encode())


def _dataflash(path: Path, *, gps: bool) -> Path:
    """TST (two instances, depth in cm via MULT, heading in deg) at 10 Hz for 2 s, GPS at 5 Hz."""
    utc0 = 1_717_236_000  # 2024-06-01T10:00:00Z at TimeUS = 5 s
    gps_s = utc0 - 315_964_800 + 18
    b = _fmt(0x80, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    b += _fmt(1, "UNIT", "QbZ", "TimeUS,Id,Label") + _fmt(2, "MULT", "Qbd", "TimeUS,Id,Mult")
    b += _fmt(3, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
    b += _fmt(10, "TST", "QBhf", "TimeUS,I,D,Hdg") + _fmt(11, "GPS", "QBBIH",
                                                          "TimeUS,I,Status,GMS,GWk")
    for i, label in [("s", "s"), ("m", "m"), ("#", "instance"), ("h", "degheading"), ("-", "")]:
        b += _rec(1, "Qb64s", 0, ord(i), label.encode())
    for i, k in [("F", 1e-6), ("B", 0.01), ("-", 0.0), ("0", 1.0)]:
        b += _rec(2, "Qbd", 0, ord(i), k)
    b += _rec(3, "QB16s16s", 0, 10, b"s#mh", b"F-B0") + _rec(3, "QB16s16s", 0, 11, b"s#---",
                                                               b"F----")
    b += b"\x07\x07\x07"  # three stray bytes: counted as corrupt
    for k in range(21):
        us = 5_000_000 + k * 100_000
        for inst in (0, 1):
            b += _rec(10, "QBhf", us, inst, 250 + 10 * k + 1000 * inst, (350.0 + 2 * k) % 360)
        if gps and k % 2 == 0:
            ms = (gps_s % 604_800) * 1000 + k * 100
            b += _rec(11, "QBBIH", us, 0, 3, ms, gps_s // 604_800)
    path.write_bytes(b)
    return path


def test_synthetic_dataflash_gps_time_instances_and_multipliers(tmp_path):
    path = _dataflash(tmp_path / "syn.BIN", gps=True)
    d = info(path)
    assert _types(d)["TST"] == 42 and d["bad_data"] == 1 and d["bad_bytes"] == 3
    assert _fields(d, "TST") == {"TimeUS": "us", "I": None, "D": "cm", "Hdg": "deg"}
    assert d["start_time_utc"] == "2024-06-01T10:00:00+00:00"  # first data record (UNIT at 0 s is an event)
    m = mapping_from_dict({"channels": {"z": {"source": "TST[1]:D"},
                                        "psi": {"source": "TST[1]:Hdg"}}})
    res = ingest(path, m)
    f = res.frame
    assert res.start_time_utc.isoformat() == "2024-06-01T10:00:00+00:00"
    np.testing.assert_allclose(f["z"], (1250 + 10 * np.arange(21)) / 100)  # cm (MULT) -> m
    want = np.radians((350.0 + 2 * np.arange(21)) % 360)
    np.testing.assert_allclose(np.angle(np.exp(1j * (f["psi"] - want))), 0, atol=1e-9)
    assert f["psi"].max() <= math.pi and f["psi"].min() > -math.pi
    assert res.quality.bad_data == 1 and res.metadata["mapping_resolved"]["z"]["scale"] == 0.01
    no_gps = ingest(_dataflash(tmp_path / "nogps.BIN", gps=False), m)
    assert no_gps.start_time_utc is None
    start = mapping_from_dict({"time": {"start_utc": "2024-06-01T11:00:00Z"},
                               "channels": {"z": {"source": "TST[0]:D"}}})
    assert ingest(tmp_path / "nogps.BIN", start).start_time_utc.hour == 11


def test_not_an_ardupilot_file(tmp_path):
    (tmp_path / "x.bin").write_bytes(b"hello world, not a log\n" * 10)
    (tmp_path / "x.tlog").write_bytes(b"t,u\n1,2\n")
    for name, text in (("x.bin", "not an ArduPilot DataFlash log"),
                       ("x.tlog", "not a MAVLink telemetry log")):
        with pytest.raises(LogFormatError, match=text):
            info(tmp_path / name)


def test_import_auvlog_does_not_import_pymavlink():
    code = ("import sys, auvlog, auvlog.ingest; "
            "sys.exit(any(m.startswith('pymavlink') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
