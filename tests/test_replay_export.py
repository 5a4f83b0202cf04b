"""Replay results export to MCAP beside the raw log: same absolute start time."""

from __future__ import annotations

from conftest import REPO
from mcap.reader import make_reader
from typer.testing import CliRunner

from auvlog_cli.app import app

runner = CliRunner()
LOGS = REPO / "sample_logs"


def test_replay_results_export_to_mcap_on_the_log_clock(tmp_path):
    log = tmp_path / "ft1.parquet"
    est = tmp_path / "est.parquet"
    out = tmp_path / "est.mcap"
    for args in (
        ["ingest", str(LOGS / "field-test-1.csv"), "--map", str(LOGS / "field-test-1.map.toml"),
         "--out", str(log)],
        ["replay", str(log), "--vehicle", str(REPO / "vehicles" / "auv-r.toml"), "--out", str(est),
         "--no-smoother"],
        ["export", str(est), "--to", "mcap", "--out", str(out)],
    ):
        res = runner.invoke(app, args)
        assert res.exit_code == 0, (args, res.output)
    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    start_s = summary.statistics.message_start_time / 1e9
    assert abs(start_s - 1623663000.0) < 1.0  # 2021-06-14T09:30:00Z, the log's start
    assert summary.statistics.message_count > 5000


def test_smoother_on_the_resampled_mcap_sample_log(tmp_path):
    """Field test 2 is a multi-rate MCAP put on a 20 Hz time base: its 10 Hz thruster topics
    are interpolated, so rows are not independent samples. The smoother's noise, estimated on
    its own grid, must not be fooled into overconfidence (it was: 17-24 N RMSE before)."""
    from auvlog.ingest import ingest
    from auvlog.replay import attach_truth, replay
    from auvlog.table import read_table
    from auvlog.vehicle import load_vehicle

    log = ingest(LOGS / "field-test-2.mcap", mapping=LOGS / "field-test-2.map.toml").frame
    truth, _ = read_table(LOGS / "field-test-2.truth.parquet")
    res = replay(attach_truth(log, truth), load_vehicle(), smoother=True)
    for i in range(1, 5):
        assert res.rmse[f"loss_smooth_{i}"] < 0.25, (i, res.rmse)
        assert res.rmse[f"loss_smooth_{i}"] < 0.5 * res.rmse[f"loss_hat_{i}"]
    assert res.settings["esc"] == "continuous"
    assert any("trust the smoother" in w for w in res.warnings)
