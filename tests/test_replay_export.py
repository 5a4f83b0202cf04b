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
