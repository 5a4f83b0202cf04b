"""The report of an ArduPilot log: parameters, modes, messages, battery and outputs sections.

Checked against the shared ArduSub logs' SOURCE.md (counts, voltages, the armed window, the
PWM range), directly from the .BIN/.tlog and after `auvlog ingest`, and on a truncated copy.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import require

from auvlog.ingest import ingest_to_parquet
from auvlog.ingest.mavlink_reader import ardupilot_events
from auvlog.report import build_report, report_summary, write_report
from auvlog.report.ardupilot import SECTIONS as AP_SECTIONS
from auvlog.report.ardupilot import parameter_diff

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real" / "ardusub-bluerov2-logs"
MAPS = {"small.BIN": REPO / "docs" / "examples" / "ardusub-bin.map.toml",
        "small.tlog": REPO / "docs" / "examples" / "ardusub-tlog.map.toml"}
AP_KEYS = [k for k, _ in AP_SECTIONS]


@pytest.fixture(scope="module")
def real() -> Path:
    require((REAL / "small.BIN").exists(), "shared ArduSub logs")
    return REAL


def _report(log: Path, mapping: Path | None = None, **kw):
    return build_report(log, mapping=mapping, controllers=(), smoother=False, **kw)


@pytest.fixture(scope="module")
def reports(real: Path) -> dict:
    """The report of each shared log, built once (the parametrized tests share them): the
    .BIN with no mapping (the bundled one is used) and its parameters compared with the
    .tlog's, the .tlog with its mapping."""
    return {"small.BIN": _report(real / "small.BIN", compare_params=real / "small.tlog"),
            "small.tlog": _report(real / "small.tlog", MAPS["small.tlog"])}


def test_parameter_diff_by_hand() -> None:
    this = {"A": 1.0, "B": 2.0, "C": 3.0}
    other = {"A": 1.0 + 1e-9, "B": 2.5, "D": 4.0}
    assert parameter_diff(this, other) == [("B", 2.0, 2.5), ("C", 3.0, None), ("D", None, 4.0)]
    assert parameter_diff(this, this) == []


def test_bin_without_mapping_and_parameters_against_another_log(reports: dict,
                                                                real: Path) -> None:
    rep = reports["small.BIN"]
    top = [w.message for w in rep.warnings if w.level == "warning"]
    assert any("no mapping given" in m and "ardusub-bin.map.toml" in m for m in top), top
    assert rep.section("tracking").status != "missing"  # the bundled mapping read psi, z
    bin_p = ardupilot_events(real / "small.BIN").parameters
    tlog_p = ardupilot_events(real / "small.tlog").parameters
    expected = sorted(k for k in bin_p.keys() | tlog_p.keys()
                      if k not in bin_p or k not in tlog_p or abs(bin_p[k] - tlog_p[k])
                      > 1e-6 * abs(tlog_p[k]) + 1e-9)
    sec = rep.section("parameters")
    (diff,) = [t for t in sec.tables if t.columns == ["parameter", "this log", "small.tlog"]]
    assert [r[0] for r in diff.rows] == expected and expected
    assert f"{len(expected)} parameter(s) differ from small.tlog." in sec.text


def test_events_of_the_bin_match_source_md(real: Path) -> None:
    ap = ardupilot_events(real / "small.BIN")
    assert ap.firmware == "ArduSub V4.1.0 (89639005)"
    assert 860 <= len(ap.parameters) <= 876  # 876 PARM records, a few names twice
    assert ap.parameters["BARO_PRIMARY"] == 1.0  # the external depth sensor (the mapping)
    assert [m[2] for m in ap.modes] == ["MANUAL"] and ap.modes[0][1] == 19
    assert [a for _, a in ap.armed] == [False]
    assert len(ap.messages) == 9 and ap.messages[0][2] == "ArduSub V4.1.0 (89639005)"
    b = ap.battery
    assert len(b["t"]) == 237 and np.nanmedian(b["voltage"]) == pytest.approx(17.38, abs=0.03)
    assert np.nanmedian(b["current"]) == pytest.approx(-11.2, abs=0.2)  # the sign quirk
    # charge drawn (C) grows as the (negative) current integrates: -11.2 A over 23.6 s
    drawn = b["consumed"][-1] - b["consumed"][0]
    assert drawn == pytest.approx(np.trapezoid(b["current"], b["t"]), rel=0.05)
    o = ap.outputs
    assert [np.nanmedian(o[c]) * 1e6 for c in "123456"] == pytest.approx([1500.0] * 6, abs=1)
    assert np.allclose(o["13"] * 1e6, 1100) and np.allclose(o["14"] * 1e6, 1100)
    assert ap.truncated is None


def test_events_of_the_tlog_match_source_md(real: Path) -> None:
    ap = ardupilot_events(real / "small.tlog")
    assert ap.firmware.startswith("ArduSub V4.1.1 BETA5")
    assert 880 <= len(ap.parameters) <= 888  # 888 PARAM_VALUE, one per name and a re-send
    arm = [t for t, a in ap.armed if a]
    disarm = [t for t, a in ap.armed if not a and t > arm[0]]
    assert len(arm) == 1 and disarm[0] - arm[0] == pytest.approx(15.0, abs=1.5)  # ~15 s armed
    assert {m[2] for m in ap.modes} == {"MANUAL"}
    assert any(text == "Frame: VECTORED_6DOF" for _, _, text in ap.messages)
    assert {sev for _, sev, _ in ap.messages} <= {"info", "notice", "warning", "error",
                                                    "critical", "alert", "emergency", "debug"}
    b = ap.battery
    assert np.nanmin(b["voltage"]) == pytest.approx(15.49, abs=0.01)
    assert np.nanmax(b["voltage"]) == pytest.approx(16.23, abs=0.01)
    assert np.nanmin(b["current"]) == pytest.approx(0.35, abs=0.01)
    assert np.nanmax(b["current"]) == pytest.approx(3.39, abs=0.01)
    pwm = np.stack([ap.outputs[c] for c in "12345"]) * 1e6  # servo6 reaches 1300 (6..8 do)
    assert pwm.min() == pytest.approx(1423) and pwm.max() == pytest.approx(1723)
    t = ap.outputs["t"]
    driven = t[(np.abs(pwm - 1500) > 1).any(axis=0)]
    assert arm[0] - 1.0 <= driven.min() and driven.max() <= disarm[0] + 1.0  # only when armed


@pytest.mark.parametrize("name", ["small.BIN", "small.tlog"])
def test_report_has_the_ardupilot_sections(reports: dict, name: str, tmp_path: Path) -> None:
    rep = reports[name]
    keys = [s.key for s in rep.sections]
    assert keys[2:7] == AP_KEYS and keys[:2] == ["summary", "quality"]
    for k in AP_KEYS:
        assert rep.section(k).status == "ok", k
    params = rep.section("parameters").tables[-1]
    assert params.collapsed and len(params.rows) > 800
    assert rep.section("messages").tables[0].rows[0][-1].startswith("ArduSub V4.1")
    for k in ("modes", "battery", "outputs"):
        (fig,) = rep.section(k).figures
        assert fig.interactive is not None and fig.figure.axes
    battery = rep.section("battery")
    assert (any("current is negative" in n.message for n in battery.notes)
            == (name == "small.BIN"))  # the BIN's sign quirk is said, the tlog's is fine
    html = write_report(rep, tmp_path / "r.html").read_text(encoding="utf-8")
    for k, title in AP_SECTIONS:
        assert f'id="{k}"' in html and title in html
    assert "<details><summary>All " in html  # the long parameter list is folded
    if name == "small.BIN":  # the static figures: one PDF is enough
        assert write_report(rep, tmp_path / "r.pdf", format="pdf").read_bytes()[:5] == b"%PDF-"


def test_report_of_an_ingested_table_finds_the_raw_log_beside_it(real: Path,
                                                                  tmp_path: Path) -> None:
    shutil.copy(real / "small.BIN", tmp_path / "small.BIN")
    table = tmp_path / "dive.parquet"
    ingest_to_parquet(tmp_path / "small.BIN", table, mapping=MAPS["small.BIN"])
    rep = _report(table)
    assert [s.key for s in rep.sections][2:7] == AP_KEYS
    (tmp_path / "small.BIN").unlink()
    rep = _report(table)
    assert not set(AP_KEYS) & {s.key for s in rep.sections}
    assert any("small.BIN" in w["message"] and "not beside it" in w["message"]
               for w in report_summary(rep)["warnings"])


def test_truncated_log_is_reported_up_to_the_cut(real: Path, tmp_path: Path) -> None:
    for name in MAPS:
        data = (real / name).read_bytes()
        cut = tmp_path / f"cut-{name}"
        cut.write_bytes(data[: int(len(data) * 0.6) + 5])
        whole, part = ardupilot_events(real / name), ardupilot_events(cut)
        assert part.truncated and "truncated" in part.truncated and whole.truncated is None
        assert 0 < len(part.outputs["t"]) < len(whole.outputs["t"])
        assert part.parameters  # read before the cut
    rep = _report(tmp_path / "cut-small.BIN", MAPS["small.BIN"])  # the report: one is enough
    top = [w.message for w in rep.warnings if w.level == "warning"]
    assert any("truncated" in m and "before the cut" in m for m in top), top
    assert rep.section("outputs").status == "ok"
    quality = rep.section("quality")
    assert dict(quality.tables[0].rows)["corrupt records (not decoded)"] != "0"
    assert any("truncated" in t and "read up to the cut" in t for t in quality.text)
