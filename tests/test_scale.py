"""Long-log paths: one pass per log whatever the number of segments, row-group writes, and
reruns bounded in rows and columns (benchmarks/bench_scale.py measures the 10 h case)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from auvlog import table
from auvlog.metrics import gap_threshold_s, itae_over_finite, tracking_errors
from auvlog.replay import settled_rows
from auvlog.sim import simulate
from auvlog.sim.rerun import TRACKING_COLUMNS, rerun, scenario_from_log, segment_itae


def test_settled_rows_equal_a_mask_per_segment():
    rng = np.random.default_rng(3)
    n = 5000
    t = np.cumsum(rng.uniform(0.005, 0.02, n))
    seg = np.cumsum(rng.random(n) < 0.01)  # 0, 1, ... in order
    seg[rng.random(n) < 0.05] = -1  # unusable rows
    seg[: 3] = -1
    # the definition: rows of segment s at least skip_s after its first row
    want = seg >= 0
    for s in np.unique(seg[seg >= 0]):
        m = seg == s
        want &= ~(m & (t < t[m][0] + 0.7))
    assert np.array_equal(settled_rows(t, seg, 0.7), want)
    assert not settled_rows(t, np.full(n, -1), 0.7).any()


@pytest.fixture(scope="module")
def short_log() -> pd.DataFrame:
    return simulate("scenarios/field-test-1.toml", duration_s=40.0, noise=True, seed=1301).frame


def test_segment_itae_slices_equal_masks(short_log):
    ls = scenario_from_log(short_log)
    got = segment_itae(short_log, ls.segments)
    t = short_log["t"].to_numpy() - short_log["t"].iloc[0]
    errs = tracking_errors(short_log)
    spans = [(0.0, t[-1])] + [(s.start_s, s.end_s) for s in ls.segments]
    for (start, stop), (_, row) in zip(spans, got.iterrows(), strict=True):
        m = (t >= start) & (t <= stop)
        for x, e in errs.items():
            scale = np.degrees(1.0) if x in ("psi", "theta") else 1.0
            want = itae_over_finite(t[m], e[m] * scale, max_step_s=gap_threshold_s(t))
            assert row[x] == pytest.approx(want.value, rel=1e-12, nan_ok=True)


def test_rerun_bounded_rows_and_columns(short_log):
    full = rerun(short_log, controllers=("smc",))["smc"]
    small = rerun(short_log, controllers=("smc",), max_rows=1000,
                  columns=TRACKING_COLUMNS)["smc"]
    every = small.metadata["log_every_ticks"]
    assert full.metadata["log_every_ticks"] == 1
    assert every == 5 and len(small.frame) <= 1000  # 4001 ticks -> every 5th
    assert list(small.frame.columns) == [c for c in TRACKING_COLUMNS if c in full.frame]
    # the same run, logged every 5th tick
    sub = full.frame.iloc[::every].reset_index(drop=True)
    for c in small.frame.columns:
        np.testing.assert_allclose(small.frame[c].to_numpy(), sub[c].to_numpy(), rtol=0,
                                   atol=1e-9)


def test_write_table_in_row_groups_round_trips(tmp_path, monkeypatch):
    monkeypatch.setattr(table, "ROW_GROUP", 7)
    rng = np.random.default_rng(5)
    frame = pd.DataFrame({"t": np.arange(30) * 0.1, "u": rng.normal(size=30),
                          "segment": np.arange(30) // 10})
    frame.loc[4, "u"] = np.nan
    path = table.write_table(frame, tmp_path / "x.parquet", units={"segment": "1"},
                             metadata={"source": "test"})
    import pyarrow.parquet as pq

    assert pq.ParquetFile(path).num_row_groups == 5
    back, meta = table.read_table(path)
    pd.testing.assert_frame_equal(back, frame)
    assert meta["source"] == "test" and meta["units"]["u"] == "m/s"
