"""The replay streamed by Parquet row group equals the replay of the whole table."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from auvlog import table
from auvlog.fit.misalignment import MAX_MOTION_ROWS, motion_blocks
from auvlog.replay import TRUTH_COLUMNS, attach_truth, replay, replay_file
from auvlog.sim import UNITS, simulate
from auvlog.vehicle import load_vehicle

VEHICLE = load_vehicle("vehicles/auv-r.toml")


@pytest.fixture(scope="module")
def log() -> pd.DataFrame:
    """30 s of field test 1 with a gap, rows missing a TD channel and a shaft speed."""
    f = simulate("scenarios/field-test-1.toml", duration_s=30.0, noise=True, seed=5150).frame
    f = f.drop(index=range(1200, 1350)).reset_index(drop=True)  # a 1.5 s gap: 2 segments
    f.loc[1700:1705, "u"] = np.nan
    f.loc[2000:2002, "n_2"] = np.nan
    return f


def _cut(frame: pd.DataFrame, path, rows: int, monkeypatch) -> None:
    """``frame`` (simulator columns) written in row groups of ``rows``."""
    with monkeypatch.context() as m:
        m.setattr(table, "ROW_GROUP", rows)
        table.write_table(frame, path, units={c: UNITS[c] for c in frame.columns})


@pytest.mark.parametrize("only", [None, "gain"])
def test_streamed_equals_in_memory(log, tmp_path, monkeypatch, only):
    src = tmp_path / "log.parquet"
    _cut(log, src, 700, monkeypatch)  # 5 row groups; the gap and the NaN rows inside some
    assert table.read_metadata(src)[0].num_row_groups == 5
    want = replay(log, VEHICLE, only=only)
    got = replay_file(src, VEHICLE, tmp_path / "est.parquet", only=only, keep=("d_hat_1",),
                      metadata={"extra": 1})
    est, meta = table.read_table(tmp_path / "est.parquet")
    assert list(est.columns) == list(want.frame.columns)
    assert est["segment"].max() == 1 and (est["segment"] == -1).any()
    np.testing.assert_allclose(est.to_numpy(float), want.frame.to_numpy(float), rtol=1e-12,
                               atol=1e-12)
    assert got.settings == want.settings and got.warnings == want.warnings
    assert got.rmse.keys() == want.rmse.keys() and got.rmse
    for k, v in want.rmse.items():
        assert got.rmse[k] == pytest.approx(v, rel=1e-12)
    assert list(got.units) == list(want.units) and meta["units"] == want.units
    assert meta["extra"] == 1 and meta["replay"]["rmse"] == got.rmse
    for c, (m, s) in want.column_stats().items():
        assert got.stats[c] == pytest.approx((m, s), rel=1e-9)
    assert list(got.frame.columns) == ["t", "segment"] + (["d_hat_1"] if only is None else [])
    assert len(got.frame) == len(log)


def test_streamed_truth_joined_per_row_group(tmp_path, monkeypatch):
    """A truth table joined to each row group scores as joined to the whole log."""
    f = simulate("scenarios/field-test-1.toml", duration_s=25.0, noise=True, seed=77).frame
    truth_cols = [c for c in TRUTH_COLUMNS if c in f.columns]
    log, truth = f.drop(columns=truth_cols), f[["t", *truth_cols]]
    _cut(log, tmp_path / "log.parquet", 600, monkeypatch)
    want = replay(attach_truth(log, truth), VEHICLE)
    got = replay_file(tmp_path / "log.parquet", VEHICLE, tmp_path / "est.parquet", truth=truth)
    assert want.rmse and got.rmse.keys() == want.rmse.keys()
    for k, v in want.rmse.items():
        assert got.rmse[k] == pytest.approx(v, rel=1e-12)
    assert got.settings["loss_truth"] == want.settings["loss_truth"] is not None
    assert not any("truth table spans" in w for w in got.warnings)
    # another mission's truth (a longer run): scored where they overlap, and said
    longer = truth.assign(t=truth["t"] * 1.5)
    other = replay_file(tmp_path / "log.parquet", VEHICLE, tmp_path / "est2.parquet",
                        truth=longer)
    assert any(w.startswith("the truth table spans 0 .. 37.5 s and the log 0 .. 25 s")
               for w in other.warnings), other.warnings


def test_motion_blocks_bound_the_rows_fitted():
    assert motion_blocks(MAX_MOTION_ROWS) == [(0, MAX_MOTION_ROWS)]
    rows = 10 * MAX_MOTION_ROWS + 7
    spans = motion_blocks(rows)
    sizes = {b - a for a, b in spans}
    assert len(spans) > 1 and len(sizes) == 1 and sum(b - a for a, b in spans) <= MAX_MOTION_ROWS
    assert spans[0][0] == 0 and spans[-1][1] == rows
    assert all(b1 <= a2 for (_, b1), (a2, _) in itertools.pairwise(spans))


def test_long_log_fitted_on_blocks(log, monkeypatch):
    """Past MAX_MOTION_ROWS the misalignment fit reads blocks of the log and says so."""
    import auvlog.fit.misalignment as mis

    est = replay(log, VEHICLE).frame
    monkeypatch.setattr(mis, "MAX_MOTION_ROWS", 1200)
    fit = mis.misalignment_from_replay(log, est, VEHICLE)
    assert any(n.startswith("fitted on 6 blocks of 200 rows") for n in fit.notes)
    assert np.isfinite(fit.gamma_rad).all() and np.isfinite(fit.gamma_std).all()


def test_read_spans_reads_rows_across_row_groups(log, tmp_path, monkeypatch):
    _cut(log, tmp_path / "log.parquet", 700, monkeypatch)
    pf, _ = table.read_metadata(tmp_path / "log.parquet")
    spans = [(0, 10), (650, 1500), (len(log) - 3, len(log))]
    got = table.read_spans(pf, tmp_path / "log.parquet", ["t", "u"], spans)
    want = pd.concat([log[["t", "u"]].iloc[a:b] for a, b in spans], ignore_index=True)
    pd.testing.assert_frame_equal(got, want)


def test_streamed_smoother_equals_in_memory(log, tmp_path, monkeypatch):
    """With the smoother, the replay of a log cut into row groups whose boundaries fall inside
    the smoother's 0.1 s bins writes the estimates, RMSE and verdict of the whole table's."""
    src = tmp_path / "log.parquet"
    _cut(log, src, 333, monkeypatch)
    want = replay(log, VEHICLE, smoother=True)
    got = replay_file(src, VEHICLE, tmp_path / "est.parquet", smoother=True)
    est, meta = table.read_table(tmp_path / "est.parquet")
    assert list(est.columns) == list(want.frame.columns) and "loss_smooth_4" in est
    np.testing.assert_array_equal(est.to_numpy(float), want.frame.to_numpy(float))
    assert got.rmse.keys() == want.rmse.keys() and "loss_smooth_1" in got.rmse
    for k, v in want.rmse.items():
        assert got.rmse[k] == pytest.approx(v, rel=1e-12)
    assert got.settings == want.settings and got.warnings == want.warnings
    assert meta["units"] == want.units and got.smoother.settings == want.smoother.settings
    assert got.smoother.observability.notes == want.smoother.observability.notes


def test_smoother_grid_binned_by_row_groups(log, tmp_path, monkeypatch):
    """The grid binned a row group at a time (groups of 7 rows: shorter than a bin) is the
    grid of the whole log, bit for bit."""
    from auvlog.observers.inputs import LogSource
    from auvlog.observers.smoother import _esc_inputs, _make_grid

    log = log.iloc[:1600]  # both segments
    _cut(log, tmp_path / "log.parquet", 7, monkeypatch)
    pf, _ = table.read_metadata(tmp_path / "log.parquet")

    def grid(src: LogSource):
        return _make_grid(src, lambda p: _esc_inputs(p, VEHICLE, "continuous", "auto")[0], 0.1,
                          1.0, [True] * 8, np.full(8, 1e-10))

    want = grid(LogSource(log))
    got = grid(LogSource(parquet=(pf, str(tmp_path / "log.parquet"))))
    assert want.seg.max() == 1
    for name in ("t", "z", "R", "A", "exo", "seg"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
