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


def test_smoother_on_the_resampled_mcap_sample_log():
    """Field test 2 is a multi-rate MCAP put on a 20 Hz time base: its 10 Hz thruster topics
    are interpolated, so rows are not independent samples. The smoother's noise, estimated on
    its own grid, must not be fooled into overconfidence (it was: 17-24 N RMSE before).

    Scored against the loss estimand's truth, C_n,file n_true|n_true| - F_i (n_true from the
    truth table and the sample's true C_n): every thruster at most 0.5 x the gain observer's
    RMSE; each trusted one within half the truth's rms (a zero estimate scores 1) and inside
    its 2-sigma band on >= 80 % of the rows; the two mains (losses ~0.2 N) trusted; the slow-
    log warning names the trusted thrusters and no other. Measured at writing: smoother
    0.015-0.04 N, truth rms 0.014-0.2 N, gain observer 6-64 N."""
    import numpy as np

    from auvlog.ingest import ingest
    from auvlog.observers.inputs import loss_truth
    from auvlog.replay import attach_truth, replay
    from auvlog.table import read_table
    from auvlog.vehicle import load_vehicle

    vehicle = load_vehicle()
    true_cn = load_vehicle(LOGS / "true-vehicle.toml").thrusters.C_n
    log = ingest(LOGS / "field-test-2.mcap", mapping=LOGS / "field-test-2.map.toml").frame
    truth, _ = read_table(LOGS / "field-test-2.truth.parquet")
    for i in range(1, 5):
        gross = truth[f"F_{i}"] + truth[f"loss_true_{i}"]
        truth[f"n_true_{i}"] = np.sign(gross) * np.sqrt(np.abs(gross) / true_cn[i - 1])
    log = attach_truth(log, truth)
    res = replay(log, vehicle, smoother=True)
    assert res.settings["loss_truth"].startswith("deficit")
    ok = log["t"].to_numpy() > 10.0
    trusted = res.smoother.observability.trusted
    for i in range(1, 5):
        D, _ = loss_truth(log, vehicle, i)
        e = res.frame[f"loss_smooth_{i}"].to_numpy() - D
        m = ok & np.isfinite(e)
        rms = float(np.sqrt(np.mean(D[m] ** 2)))
        assert res.rmse[f"loss_smooth_{i}"] < 0.5 * res.rmse[f"loss_hat_{i}"], i
        if trusted[i - 1]:
            assert res.rmse[f"loss_smooth_{i}"] <= 0.5 * rms, (i, res.rmse, rms)
            std = res.frame[f"loss_smooth_std_{i}"].to_numpy()[m]
            assert np.mean(np.abs(e[m]) <= 2 * std) >= 0.8, i
    assert trusted[0] and trusted[1]
    assert res.settings["esc"] == "continuous"
    w = next(x for x in res.warnings if x.startswith("gain observers on a"))
    names = ", ".join(str(i + 1) for i, ok_ in enumerate(trusted) if ok_)
    assert f"trusted for thruster(s) {names};" in w or w.endswith(f"thruster(s) {names}")
