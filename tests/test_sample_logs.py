"""The bundled sample logs: every file ingests, quality counts are what was planted,
the logs match the truth beside them, and `auvlog synth` regenerates them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO

from auvlog.ingest import info, ingest
from auvlog.table import read_table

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


def test_info_on_every_sample_log():
    for name in ("field-test-1.csv", "field-test-2.mcap", "tank-test.csv"):
        d = info(LOGS / name)
        assert d, name


def test_synth_regenerates_the_sample_logs(tmp_path):
    from auvlog.synth import make_sample_logs

    make_sample_logs(tmp_path)
    for name in ("field-test-1.csv", "tank-test.csv"):
        new = (tmp_path / name).read_text().splitlines()
        old = (LOGS / name).read_text().splitlines()
        assert new[0] == old[0] and len(new) == len(old), name
    a, _ = read_table(tmp_path / "field-test-2.truth.parquet")
    b, _ = read_table(LOGS / "field-test-2.truth.parquet")
    np.testing.assert_allclose(a.to_numpy(), b.to_numpy(), rtol=1e-4, atol=1e-5)
