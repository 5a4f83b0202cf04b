"""The post-mission report: every section, graceful degradation, self-contained HTML."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import needs
from typer.testing import CliRunner

from auvlog.report import SECTIONS, build_report, report_summary, write_report
from auvlog.report.html import render_html
from auvlog.sim import simulate
from auvlog.sim.rerun import detect_steps, itae_comparison, rerun, scenario_from_log
from auvlog.sim.scenario import scenario_from_dict

REPO = Path(__file__).resolve().parents[1]
VEHICLE = REPO / "vehicles" / "auv-r.toml"
SAMPLE_LOGS = REPO / "sample_logs"

SHORT = {
    "name": "short-steps",
    "duration_s": 150.0,
    "initial": {"psi": 2.6179938779914944},
    "setpoints": {
        "u_d": {"value": 0.8},
        "psi_d": {"unit": "deg", "steps": [[0.0, 150.0], [50.0, -100.0], [100.0, -120.0]]},
        "z_d": {"value": 2.0},
        "theta_d": {"value": 0.0},
    },
    "noise": {"seed": 3, "std": {"u": 0.01, "psi": 0.003, "z": 0.02, "theta": 0.002, "n": 0.02}},
}
THRUSTER_PREFIXES = ("n_", "T_pd_", "V_", "I_", "Q_m_", "F_", "loss_", "n_hat_")
EXTERNAL = re.compile(r"""(?:src|href|action|poster|data)\s*=\s*["']?\s*(?:https?:|ftp:|//)"""
                      r"""|url\(\s*["']?\s*(?:https?:|//)|@import|<script[^>]*\bsrc\b|<link"""
                      r"""|<iframe""", re.IGNORECASE)
SCRIPT = re.compile(r"<script[^>]*>.*?</script>", re.DOTALL | re.IGNORECASE)


@pytest.fixture(scope="module")
def log_frame() -> pd.DataFrame:
    """A 150 s simulated mission at 10 Hz with noise, like a decimated field log."""
    sc = scenario_from_dict(SHORT, str(REPO / "scenarios" / "short.toml"))
    frame = simulate(sc, "smc-dob", vehicle=VEHICLE, noise=True).frame
    return frame.iloc[::10].reset_index(drop=True)


@pytest.fixture(scope="module")
def log_path(log_frame: pd.DataFrame, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from auvlog.sim import UNITS
    from auvlog.table import write_table

    p = tmp_path_factory.mktemp("logs") / "short.parquet"
    write_table(log_frame, p, units={c: UNITS[c] for c in log_frame.columns})
    return p


TANK_C_N = 0.85
"""The tank file's thrusters 1 and 2 [N/(rev/s)^2]: 2.3 % off the vehicle file's 0.87, so
the report's constants say which one it used."""


@pytest.fixture(scope="module")
def tank_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    n = np.repeat(np.linspace(-5, 5, 21), 3)
    rng = np.random.default_rng(0)
    tank = pd.DataFrame({"thruster": np.repeat([1, 2], len(n)), "rpm": np.tile(n * 60, 2),
                         "thrust": np.tile(TANK_C_N * n * np.abs(n), 2)
                         + rng.normal(0, 0.05, 2 * len(n))})
    p = tmp_path_factory.mktemp("tank") / "tank.csv"
    tank.to_csv(p, index=False)
    return p


@pytest.fixture(scope="module")
def progress_calls() -> list[tuple[str, int, int]]:
    return []


@pytest.fixture(scope="module")
def report(log_path: Path, tank_path: Path, progress_calls: list[tuple[str, int, int]]):
    """The short mission's report, with a tank test and a progress callback (one build
    shared by the tests that read it)."""
    return build_report(log_path, VEHICLE, tank=tank_path, smoother=False,
                        progress=lambda m, i, k: progress_calls.append((m, i, k)))


@pytest.fixture(scope="module")
def report_html(report, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The fixture report written once as HTML (rendering is most of a report's cost)."""
    return write_report(report, tmp_path_factory.mktemp("html") / "r.html")


def test_every_section_present_with_nonempty_figures(report, report_html: Path) -> None:
    assert [s.key for s in report.sections] == [k for k, _ in SECTIONS]
    for s in report.sections:
        assert s.figures, s.key
        for f in s.figures:
            fig = f.figure
            assert fig.axes or fig.texts, s.key
            assert any(ax.lines or ax.images or ax.collections or ax.patches or ax.texts
                       for ax in fig.axes) or fig.texts, s.key
    html = report_html.read_text(encoding="utf-8")
    for key, title in SECTIONS:
        assert f'id="{key}"' in html
        assert title.split(":")[0] in html
    # the time series are interactive plots, the rest PNG; every figure is one or the other
    plots = sum(f.interactive is not None for s in report.sections for f in s.figures)
    assert plots == 3  # tracking, forces, loss
    assert html.count('<figure class="plot">') == plots
    assert html.count('<img alt="') + plots == sum(len(s.figures) for s in report.sections)


def test_summary_and_tracking_content(report, log_frame: pd.DataFrame) -> None:
    summary = report.section("summary")
    seg = summary.tables[1]
    assert [r[0] for r in seg.rows] == ["S1", "S2", "S3"]
    assert seg.rows[1][5] == "-100.0"  # yaw step across +-180 detected and held
    tracking = report.section("tracking")
    itae_rows = tracking.tables[0].rows
    assert itae_rows[0][0] == "all" and len(itae_rows) == 4
    assert all(c != "–" for c in itae_rows[0][2:])
    rerun_sec = report.section("rerun")
    assert {r[1] for r in rerun_sec.tables[0].rows} == {"log", "smc", "ssc", "smc-dob"}


def test_html_is_self_contained(report_html: Path) -> None:
    html = report_html.read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>")
    # Scripts are inline (BokehJS and the plots' data); the library's source mentions URLs
    # it never loads here (tests/test_report_render.py watches the requests).
    scripts = SCRIPT.findall(html)
    assert len(scripts) >= 2
    assert {re.match(r"<script[^>]*>", s).group(0) for s in scripts} <= {
        "<script>", '<script type="text/javascript">'}  # no src: nothing fetched
    page = SCRIPT.sub("", html)
    assert not EXTERNAL.search(page), EXTERNAL.search(page)
    # No absolute URL anywhere outside the scripts and the embedded images.
    text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", page)
    assert "http://" not in text and "https://" not in text
    assert [p.name for p in report_html.parent.iterdir()] == ["r.html"]  # atomic: no temp left


def test_unknown_format_is_refused(report, tmp_path: Path) -> None:
    # (the PDF itself: test_report_survives_non_finite_and_huge_values)
    with pytest.raises(ValueError):
        write_report(report, tmp_path / "r.doc", format="doc")
    assert not list(tmp_path.iterdir())


def test_log_without_thruster_channels_says_what_is_missing(log_frame: pd.DataFrame,
                                                            tmp_path: Path) -> None:
    keep = [c for c in log_frame.columns if not c.startswith(THRUSTER_PREFIXES)
            and not c.startswith("d_hat_") and not c.startswith("d_true_")]
    bare = log_frame[keep]
    rep = build_report(bare, VEHICLE, smoother=False)
    summary = report_summary(rep)
    assert summary["sections"]["loss"] == "missing"
    text = " ".join(w.message for w in rep.warnings)
    assert "thrust loss cannot be estimated" in text
    assert rep.section("loss").figures  # an explanatory figure, not a failure
    html = write_report(rep, tmp_path / "bare.html").read_text(encoding="utf-8")
    assert "not available" in html and "thruster(s) 1, 2, 3, 4" in html


def test_log_with_only_navigation(log_frame: pd.DataFrame) -> None:
    nav = log_frame[["t", "u", "psi", "z", "theta"]]
    rep = build_report(nav, VEHICLE, smoother=False)
    assert report_summary(rep)["sections"]["forces"] in ("missing", "partial")
    assert any("set-point" in w.message for w in rep.warnings)  # assumed set-points said
    render_html(rep)


def test_progress_and_tank(report, progress_calls: list[tuple[str, int, int]]) -> None:
    assert progress_calls and progress_calls[-1][1] == progress_calls[-1][2]
    assert any("rerun smc" in c[0] for c in progress_calls)
    const = report.section("constants")
    assert const.status == "ok"
    row = const.tables[0].rows[0]
    assert row[0] == "1" and math.isclose(float(row[2]), TANK_C_N, rel_tol=0.01)


def test_scenario_from_log_and_rerun(log_frame: pd.DataFrame) -> None:
    ls = scenario_from_log(log_frame)
    psi = ls.scenario.setpoints["psi_d"].steps
    assert [round(t) for t, _ in psi] == [0, 50, 100]
    assert math.isclose(math.degrees(psi[1][1]), -100.0, abs_tol=1e-6)
    assert ls.scenario.initial["psi"] == pytest.approx(log_frame["psi"].iloc[0])
    runs = rerun(log_frame, VEHICLE, ("smc-dob",), scenario=ls)
    comp = itae_comparison(log_frame, runs, ls.segments)
    assert set(comp["source"]) == {"log", "smc-dob"}
    assert (comp["segment"] == "all").sum() == 2


def test_detect_steps_glitch_and_wrap() -> None:
    t = np.arange(0, 100, 0.1)
    x = np.where(t < 40, math.radians(179.5), math.radians(-179.5))  # 1 deg across +-180
    x[300] = 0.0  # one-sample glitch
    steps = detect_steps(t, x, tol=math.radians(2.0), angle=True)
    assert len(steps) == 1
    y = np.where(t < 40, 1.0, 0.5)
    y[5] = np.nan
    assert [round(s[0]) for s in detect_steps(t, y, tol=0.02)] == [0, 40]


def test_cli_report(log_frame: pd.DataFrame, tmp_path: Path) -> None:
    from auvlog.sim import UNITS
    from auvlog.table import write_table
    from auvlog_cli.app import app

    log = tmp_path / "first-30s.parquet"  # the command's path end to end, on a short log
    write_table(log_frame.iloc[:300], log, units={c: UNITS[c] for c in log_frame.columns})
    out = tmp_path / "cli.html"
    res = CliRunner().invoke(app, ["report", str(log), "--vehicle", str(VEHICLE),
                                   "--out", str(out), "--no-smoother"])
    assert res.exit_code == 0, res.output
    assert str(out) in res.stdout
    assert out.exists() and out.stat().st_size > 10_000
    bad = CliRunner().invoke(app, ["report", str(tmp_path / "missing.csv"), "--out",
                                   str(tmp_path / "x.html")])
    assert bad.exit_code == 2


def _sample_logs() -> list[Path]:
    if not SAMPLE_LOGS.is_dir():
        return []
    return sorted(p for p in SAMPLE_LOGS.iterdir()
                  if p.suffix in (".csv", ".mcap") and p.with_name(p.stem + ".map.toml").exists()
                  and not p.name.startswith("tank"))


@pytest.mark.parametrize("log", _sample_logs() or [pytest.param(None, marks=needs(
    False, "sample_logs/ with mappings"))], ids=lambda p: getattr(p, "name", "none"))
def test_sample_logs(log: Path, tmp_path: Path) -> None:
    tank = SAMPLE_LOGS / "tank-test.csv"
    rep = build_report(log, VEHICLE, tank=tank if tank.exists() else None, smoother=False)
    for s in rep.sections:
        assert s.figures, s.key
    html = write_report(rep, tmp_path / "r.html").read_text(encoding="utf-8")
    assert not EXTERNAL.search(SCRIPT.sub("", html))


def test_rerun_applies_thrust_and_torque_limits(log_frame: pd.DataFrame) -> None:
    """Reruns clip every thrust command at max_thrust_N and every motor torque at
    torque_limit_Nm, and say so in their metadata; without saturation the command goes
    beyond the limit on this mission (so the limit mattered)."""
    from auvlog.vehicle import load_vehicle

    veh = load_vehicle(VEHICLE).with_values(thrusters={"max_thrust_N": (6.0,) * 4,
                                                       "torque_limit_Nm": (1.5,) * 4})
    limited = rerun(log_frame, veh, ("smc",), scenario=scenario_from_log(log_frame))["smc"]
    f = limited.frame
    assert limited.metadata["saturation"] is True
    assert limited.metadata["max_thrust_N"] == [6.0] * 4
    assert limited.metadata["torque_limit_Nm"] == [1.5] * 4
    T = f[[f"T_pd_{i}" for i in range(1, 5)]].abs().to_numpy()
    Q = f[[f"Q_m_{i}" for i in range(1, 5)]].abs().to_numpy()
    assert T.max() == pytest.approx(6.0) and Q.max() == pytest.approx(1.5)
    free = rerun(log_frame, veh, ("smc",),
                 scenario=scenario_from_log(log_frame, saturation=False))["smc"]
    assert free.metadata["max_thrust_N"] is None
    assert free.frame[[f"T_pd_{i}" for i in range(1, 5)]].abs().to_numpy().max() > 6.5


def test_segment_itae_states_coverage_and_lost_control(log_frame: pd.DataFrame) -> None:
    from auvlog.sim.rerun import segment_itae

    ls = scenario_from_log(log_frame)
    gappy = log_frame.copy()
    t = gappy["t"].to_numpy()
    gappy.loc[(t > 60.0) & (t < 70.0), "psi"] = np.nan  # 10 s of S2 (50-100 s)
    tab = segment_itae(gappy, ls.segments).set_index("segment")
    assert tab.loc[2, "coverage_psi"] == pytest.approx(0.8, abs=0.01)
    assert tab.loc["all", "coverage_psi"] == pytest.approx(1 - 10 / 150, abs=0.01)
    assert np.isfinite(tab.loc[2, "psi"]) and tab.loc[1, "coverage_psi"] == 1.0
    assert (tab["coverage_u"] == 1.0).all()
    holed = log_frame[~((log_frame["t"] > 110.0) & (log_frame["t"] < 120.0))]  # rows missing
    tab = segment_itae(holed, ls.segments).set_index("segment")
    assert tab.loc[3, "coverage_u"] == pytest.approx(0.8, abs=0.01)  # S3: 100-150 s
    lost = segment_itae(log_frame, ls.segments, lost_control_at_s=60.0).set_index("segment")
    assert np.isfinite(lost.loc[1, "psi"])  # S1 ended before the loss
    assert lost.loc[[2, 3, "all"], ["u", "psi", "z", "theta"]].isna().all().all()


def test_itae_figure_with_huge_values_does_not_overflow() -> None:
    """An ITAE of 1e289 (a rerun that kept integrating after divergence) made matplotlib's
    log axis raise OverflowError; such values are written, not drawn."""
    from auvlog.report.figures import itae_figure
    from auvlog.report.html import figure_png

    table = pd.DataFrame({"source": ["log", "smc", "ssc"], "segment": ["all"] * 3,
                          "u": [1e289, 2.0, math.inf], "psi": [1.0, np.nan, 3.0],
                          "z": [1.0, 2.0, 3.0], "theta": [1.0, 2.0, 3.0],
                          "lost_control_at_s": [np.nan, 2.18, np.nan]})
    fig = itae_figure(table)
    texts = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    assert "1e+289 (off scale)" in texts and "lost control at 2.18 s" in texts
    assert figure_png(fig)[:4] == b"\x89PNG"


def test_report_survives_non_finite_and_huge_values(log_frame: pd.DataFrame,
                                                    tmp_path: Path) -> None:
    """A replay whose log holds inf, -inf, NaN and 1e300 in navigation, forces, thruster
    and estimate channels: the report is built and written, every figure drawn."""
    bad = log_frame.copy()
    for col, rows, value in (("u", slice(100, 110), math.inf), ("theta", 200, 1e300),
                             ("z", slice(300, 305), -math.inf), ("n_1", 400, np.nan),
                             ("X", 500, 1e300), ("T_pd_2", slice(600, 620), math.inf),
                             ("d_hat_3", 700, -1e300), ("psi", 800, 1e300),
                             ("loss_hat_1", slice(900, 910), 1e300)):
        bad.loc[rows, col] = value
    rep = build_report(bad, VEHICLE, smoother=False, controllers=("smc",))
    for s in rep.sections:
        assert s.figures, s.key
    assert write_report(rep, tmp_path / "bad.html").stat().st_size > 10_000
    assert write_report(rep, tmp_path / "bad.pdf", format="pdf").read_bytes()[:5] == b"%PDF-"
    tracking = rep.section("tracking").tables[0].rows
    assert "% covered" in " ".join(tracking[0])  # gaps said, not skipped silently


def test_report_on_a_log_shorter_than_the_smoothing_window(log_frame: pd.DataFrame,
                                                           tmp_path: Path) -> None:
    """A run that lost control after 2 s is a short log: the 5 s running means of the force
    figures must not outgrow it (np.convolve 'same' returns the longer of the two)."""
    rep = build_report(log_frame.iloc[:30], VEHICLE, smoother=False, controllers=("smc",))
    assert write_report(rep, tmp_path / "short.html").exists()


def test_wrench_map_worse_than_its_mean_is_a_warning() -> None:
    from auvlog.report.sections import wrench_map_notice

    assert wrench_map_notice([0.4, 0.9, 0.59, 0.1]) is None
    note = wrench_map_notice([-0.77, -1.72, 0.59, float("nan")])
    assert note is not None and note.level == "warning" and note.section == "misalignment"
    assert "worse than its mean on X, Z (R² < 0)" in note.message


def test_summary_rate_is_the_median_interval_as_info_says(report) -> None:
    """The short mission is logged at 10 Hz: the summary says 10 Hz, as `auvlog info` (the
    median interval), not the sample count over the span."""
    rows = dict((r[0], r[1]) for r in report.section("summary").tables[0].rows)
    assert rows["samples"] == "1,501 at 10.0 Hz (median interval)"


def test_a_complete_section_with_warnings_shows_their_count() -> None:
    """The dot says whether a section had its inputs; a warning in a complete section is
    counted beside its title, in the section and in the navigation, so that a reader who
    scans the page does not take a green dot for 'nothing to read'."""
    from auvlog.report.document import Notice, Report, Section

    warned = Section("misalignment", "Misalignment", notes=[
        Notice("warning", "wrench map worse than its mean on X", "misalignment"),
        Notice("warning", "second", "misalignment"), Notice("info", "a note", "misalignment")])
    clean = Section("summary", "Summary", notes=[Notice("info", "a note", "summary")])
    html = render_html(Report("t", "log.csv", "2026-12-18T00:00:00+00:00", [], [clean, warned]))
    badge = '<span class="warns" title="2 warning(s)">2</span>'
    assert html.count(badge) == 2  # the nav and the section's heading
    assert '<span class="dot ok"></span>Misalignment' + badge in html
    assert '<span class="dot ok"></span>Summary<' in html  # no badge without a warning


def test_the_top_lists_every_warning_and_missing_input() -> None:
    """A warning or missing input a section noted itself (the wrench map's R² < 0, no tank
    test) is listed at the top with the run's: the top said '1 warning(s), 0 input(s)
    missing' over a page with two warnings and a red section. Infos stay under their
    section; the run's notices go to the section they name, ahead of its own."""
    from auvlog.report.build import gather_notices
    from auvlog.report.document import Notice, Section

    run = [Notice("info", "mapping found", "quality"), Notice("warning", "n_1 out of range",
                                                              "quality"),
           Notice("missing", "no truth", "")]
    quality = Section("quality", "Data quality", notes=[Notice("info", "own info", "quality")])
    mis = Section("misalignment", "Misalignment",
                  notes=[Notice("warning", "wrench map R² < 0", "misalignment")])
    constants = Section("constants", "Constants").mark_missing("no tank test")
    top = gather_notices(run, [quality, mis, constants])
    assert [(n.level, n.message) for n in top] == [
        ("warning", "n_1 out of range"), ("warning", "wrench map R² < 0"),
        ("missing", "no truth"), ("missing", "no tank test"), ("info", "mapping found")]
    assert [n.message for n in quality.notes] == ["n_1 out of range", "mapping found",
                                                  "own info"]
    assert [n.message for n in mis.notes] == ["wrench map R² < 0"]
    assert (quality.status, mis.status, constants.status) == ("ok", "ok", "missing")
