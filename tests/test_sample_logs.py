"""The bundled sample logs: every file ingests, quality counts are what was planted,
the logs match the truth beside them, and `auvlog synth` regenerates them."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import REPO
from mcap.reader import make_reader

from auvlog.ingest import info, ingest
from auvlog.table import read_table
from auvlog.vehicle import vehicle_from_dict

LOGS = REPO / "sample_logs"


@pytest.fixture(scope="module")
def ft1():
    return ingest(LOGS / "field-test-1.csv", mapping=LOGS / "field-test-1.map.toml")


def test_field_test_1_quality_counts_what_was_planted(ft1):
    q = ft1.quality.to_dict()
    text = json.dumps(q)
    assert q["duplicate_timestamps_removed"] == 3, text
    assert sum(q["empty_cells"].values()) == 5, text
    assert len(q["gaps"]) == 1 and q["gaps"][0][1] - q["gaps"][0][0] == pytest.approx(2.1, abs=0.15)


def test_field_test_1_matches_truth_and_schema(ft1):
    """Shaft speeds logged in rpm, converted by ingest, reproduce the true delivered thrust
    F_i = C_n n_i|n_i| - loss_i with the true constants (truth.json), to the speed noise."""
    f = ft1.frame
    assert f["psi"].dropna().between(-np.pi, np.pi).all()
    assert ft1.start_time_utc.isoformat().startswith("2021-06-14T09:30:00")
    truth, _ = read_table(LOGS / "field-test-1.truth.parquet")
    c_n = json.loads((LOGS / "truth.json").read_text())["constants"]["C_n"]
    j = f.assign(key=f["t"].round(3)).merge(truth.assign(key=truth["t"].round(3)), on="key")
    assert len(j) > 0.95 * len(f)
    for i in range(1, 5):
        n = j[f"n_{i}"].to_numpy()
        pred = c_n[i - 1] * n * np.abs(n) - j[f"loss_true_{i}"].to_numpy()
        resid = pred - j[f"F_{i}"].to_numpy()
        bound = 2 * c_n[i - 1] * np.abs(n) * 0.02 * 3 + 0.02  # 3 sigma of 0.02 rev/s noise
        assert np.nanmean(np.abs(resid) < bound) > 0.95, i


def test_field_test_2_mcap_ingests_on_one_time_base():
    res = ingest(LOGS / "field-test-2.mcap", mapping=LOGS / "field-test-2.map.toml")
    f = res.frame
    dt = np.diff(f["t"].to_numpy())
    assert np.allclose(dt, dt[0])
    for ch in ("u", "psi", "n_1", "T_pd_4", "X", "psi_d"):
        assert f[ch].notna().mean() > 0.99, ch
    assert f["u_d"].iloc[-1] == pytest.approx(0.5)


def _mapped(map_path: Path) -> tuple[set[str], set[str]]:
    """(CSV columns, MCAP topics) a mapping reads."""
    m = tomllib.loads(map_path.read_text())
    chans = [*m.get("channels", {}).values(), *m.get("extra", {}).values()]
    columns = {c["column"] for c in chans if "column" in c} | {m.get("time", {}).get("column")}
    return columns - {None}, {c["source"].split(":")[0] for c in chans if "source" in c}


def test_info_on_every_sample_log(ft1):
    """info against what the logs are known to hold (truth.json, the mappings, the writers)."""
    truth = json.loads((LOGS / "truth.json").read_text())
    csv = info(LOGS / "field-test-1.csv")
    assert csv["format"] == "csv" and csv["columns"][0] == "stamp_ms"
    assert set(csv["columns"]) == _mapped(LOGS / "field-test-1.map.toml")[0]
    # 600 s at 10 Hz, 20 rows cut out for the 2 s gap, 3 rows duplicated
    assert truth["field-test-1"]["duration_s"] == 600.0
    assert csv["rows"] == 6001 - 20 + 3 == ft1.quality.rows_read
    mcap = info(LOGS / "field-test-2.mcap")
    duration = truth["field-test-2"]["duration_s"]
    assert mcap["format"] == "mcap"
    assert mcap["start_time_utc"] == truth["field-test-2"]["start_utc"].replace("Z", "+00:00")
    assert mcap["duration_s"] == pytest.approx(duration, abs=0.01)
    topics = {t["topic"]: t for t in mcap["topics"]}
    assert set(topics) == _mapped(LOGS / "field-test-2.map.toml")[1]
    for topic, rate in (("/nav/state", 20.0), ("/thrusters/rpm", 10.0), ("/thrusters/cmd", 10.0),
                        ("/thrusters/power", 10.0), ("/control/wrench", 10.0)):
        assert topics[topic]["rate_hz"] == pytest.approx(rate, rel=1e-3), topic
        assert topics[topic]["messages"] == round(duration * rate) + 1, topic
        assert topics[topic]["message_encoding"] == "json"
    assert topics["/setpoint"]["messages"] == 4  # published on change: start + 3 yaw steps
    assert mcap["messages"] == sum(t["messages"] for t in topics.values())
    tank = info(LOGS / "tank-test.csv")
    assert set(tank["columns"]) == _mapped(LOGS / "tank-test.map.toml")[0]
    assert tank["rows"] == 4 * 26 * 5  # thrusters x commanded thrusts x samples per step


def _unit(x: np.ndarray) -> float:
    """The rounding unit of a CSV column: the largest 10^-k (k >= 0) all its values are
    multiples of (1 for millivolts written as 52349.0, 0.001 for three decimals)."""
    x = x[np.isfinite(x)]
    for k in range(10):
        u = 10.0 ** -k
        if np.allclose(np.round(x / u) * u, x, rtol=0, atol=u * 1e-6):
            return u
    return 0.0


def _messages(path: Path) -> list[tuple[str, int, list[float]]]:
    def numbers(x: object) -> list[float]:
        if isinstance(x, dict):
            return [v for k in sorted(x) for v in numbers(x[k])]
        if isinstance(x, list):
            return [v for e in x for v in numbers(e)]
        return [math.nan if x is None else float(x)]

    with path.open("rb") as f:
        return [(ch.topic, m.log_time, numbers(json.loads(m.data)))
                for _, ch, m in make_reader(f).iter_messages()]


def test_synth_regenerates_the_sample_logs(tmp_path):
    """Every file again, to the last written digit (one rounding unit of slack for another
    machine's floating point): CSVs cell by cell, the MCAP message by message."""
    from auvlog.synth import make_sample_logs

    written = {p.name for p in make_sample_logs(tmp_path)}
    assert written == {p.name for p in LOGS.iterdir() if p.name != "README.md"}
    for name in ("field-test-1.csv", "tank-test.csv"):
        new = pd.read_csv(tmp_path / name, dtype=str)
        old = pd.read_csv(LOGS / name, dtype=str)
        assert list(new.columns) == list(old.columns) and new.shape == old.shape, name
        for col in old.columns:
            a, b = new[col].astype(float).to_numpy(), old[col].astype(float).to_numpy()
            assert np.array_equal(np.isnan(a), np.isnan(b)), (name, col)
            diff = np.abs(a - b)[~np.isnan(b)]
            assert diff.max(initial=0.0) <= 1.01 * _unit(b), (name, col)
            assert (diff == 0).mean() > 0.99, (name, col)
    new_msgs, old_msgs = _messages(tmp_path / "field-test-2.mcap"), _messages(
        LOGS / "field-test-2.mcap")
    assert [m[:2] for m in new_msgs] == [m[:2] for m in old_msgs]
    a = np.array([v for m in new_msgs for v in m[2]])
    b = np.array([v for m in old_msgs for v in m[2]])
    np.testing.assert_allclose(a, b, rtol=0, atol=1.01e-6)  # written with 6 decimals
    for name in ("field-test-1.map.toml", "field-test-2.map.toml", "tank-test.map.toml"):
        assert (tmp_path / name).read_text() == (LOGS / name).read_text(), name
    assert vehicle_from_dict(tomllib.loads((tmp_path / "true-vehicle.toml").read_text())) == \
        vehicle_from_dict(tomllib.loads((LOGS / "true-vehicle.toml").read_text()))
    for name in ("field-test-1.truth.parquet", "field-test-2.truth.parquet"):
        a, _ = read_table(tmp_path / name)
        b, _ = read_table(LOGS / name)
        assert list(a.columns) == list(b.columns), name
        np.testing.assert_allclose(a.to_numpy(), b.to_numpy(), rtol=1e-4, atol=1e-5)
