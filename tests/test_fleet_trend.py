"""Thruster trends: the change test on synthetic series, and the trend page."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from auvlog.fleet.catalog import Catalog
from auvlog.fleet.errors import CatalogError
from auvlog.fleet.trend import detect_change, thruster_trends
from auvlog_cli.app import app


def test_change_found_at_the_known_mission():
    rng = np.random.default_rng(3)
    x = np.r_[rng.normal(0.90, 0.02, 14), rng.normal(0.84, 0.02, 10)]
    t = detect_change(x)
    assert t.start == 14 and t.p_value < 0.001 and t.shift == pytest.approx(-0.06, abs=0.02)


def test_false_alarm_rate_is_the_stated_level():
    rng = np.random.default_rng(5)
    p = np.array([detect_change(rng.normal(size=12), n_permutations=199, seed=i).p_value
                  for i in range(300)])
    assert 0.02 <= float(np.mean(p < 0.1)) <= 0.16  # binomial(300, 0.1): +-3 sigma
    assert detect_change(np.ones(4)) is None


def _fleet(tmp_path, n=20, change_at=13):
    """A catalogue of ``n`` missions of one vehicle whose thruster 2 loses 8 % of C_n and
    gains loss from mission ``change_at`` on (recorded as fit and replay results)."""
    rng = np.random.default_rng(11)
    folder = tmp_path / "logs"
    folder.mkdir()
    for k in range(n):
        (folder / f"m{k:02d}.csv").write_text(f"t[s],u[m/s]\n0,{k}\n")
    cat = Catalog(tmp_path / "c.duckdb")
    cat.add([folder])
    for m in cat.missions().itertuples():
        k = int(m.name[1:])
        start = (pd.Timestamp("2026-01-01") + pd.Timedelta(days=k)).isoformat()
        cat.record(m.mission_id, "ingest", "i", status="ok", path="x", error=None, elapsed_s=0,
                   summary={"mission": {"start_utc": start, "duration_s": 600.0,
                                        "distance_m": 600.0, "rows": 6000, "rate_hz": 10.0,
                                        "quality_problems": 0, "quality": "ok"}})
        est = []
        for th in (1, 2, 3, 4):
            bad = th == 2 and k >= change_at
            for q, v, s in (("C_n", 0.9 * (0.92 if bad else 1.0), 0.01), ("K_1", 0.03, 0.002),
                            ("tau", 3.0, 0.3), ("loss_per_thrust", 0.12 if bad else 0.05, 0.01)):
                x = v + rng.normal(0, s)
                est.append({"thruster": th, "quantity": q, "value": x, "ci_lo": x - 2 * s,
                            "ci_hi": x + 2 * s, "held": False})
        for kind in ("fit", "replay"):
            cat.record(m.mission_id, kind, "c", status="ok", path="x", error=None, elapsed_s=0,
                       summary={"estimates": [e for e in est if (e["quantity"] ==
                                "loss_per_thrust") == (kind == "replay")]})
    return cat


def test_trend_flags_the_degrading_thruster_and_mission(tmp_path):
    with _fleet(tmp_path) as cat:
        res = thruster_trends(cat, "AUV-R")
        assert res.series["mission_id"].nunique() == 20 and len(res.changes) == 16
        bad = res.degrading
        assert set(zip(bad["thruster"], bad["quantity"], strict=True)) == {
            (2, "C_n"), (2, "loss_per_thrust")}
        assert set(bad["start_mission"]) == {"m13"}
        with pytest.raises(CatalogError, match="vehicles in the catalogue: AUV-R"):
            thruster_trends(cat, "Other AUV")


def test_cli_trend_page(tmp_path):
    _fleet(tmp_path).close()
    out = tmp_path / "fleet.html"
    res = CliRunner().invoke(app, ["fleet", "trend", "--vehicle", "AUV-R", "--out", str(out),
                                   "--catalog", str(tmp_path / "c.duckdb"), "--json"])
    assert res.exit_code == 0, res.output
    changes = json.loads(res.output)["changes"]
    assert [c["start_mission"] for c in changes if c["degrading"]] == ["m13", "m13"]
    page = out.read_text()
    assert page.count("data:image/png;base64,") == 1 and "<script" not in page
    res = CliRunner().invoke(app, ["fleet", "trend", "--vehicle", "X", "--out", str(out),
                                   "--catalog", str(tmp_path / "c.duckdb")])
    assert res.exit_code == 2 and "--vehicle: no fitted" in res.output
