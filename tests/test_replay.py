"""Replay of the observers and the misalignment fit, the replay CLI, layering (docs/replay.md).

Accuracy tests run on simulator logs with seeds that were NOT used while developing or
tuning (development used seeds 5, 7, 11, 21, 22, 31); the bounds are stated per test. The
smoother's own tests are in test_replay_smoother.py.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import stderr_lines

from auvlog.errors import LogFormatError, MissingChannelError
from auvlog.fit.misalignment import fit_misalignment, true_map
from auvlog.observers.inputs import Q_M_MOTOR_CONSTANTS, Q_M_MOTOR_LAW
from auvlog.replay import replay
from auvlog.sim import simulate
from auvlog.vehicle import load_vehicle

FRESH_SEEDS = (1103, 2207)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="module")
def clean_log():
    """Noise-free field test 1, 60 s at the simulator's own 100 Hz ticks."""
    return simulate("scenarios/field-test-1.toml", duration_s=60.0, noise=False).frame


@pytest.fixture(scope="module")
def fresh_runs(vehicle):
    """Fresh-seed noisy runs of both field tests (300 s), the observers replayed."""
    out = {}
    for sc, seed in zip(("field-test-1", "field-test-2"), FRESH_SEEDS, strict=True):
        log = simulate(f"scenarios/{sc}.toml", duration_s=300.0, noise=True, seed=seed).frame
        out[sc] = (log, replay(log, vehicle))
    return out


# ----------------------------------------------------------------------------- observers
def test_compiled_loop_reproduces_the_simulator(clean_log, vehicle):
    """Same step functions, same held inputs, same tick times: equal to round-off."""
    res = replay(clean_log, vehicle)
    for c in ("d_hat_1", "d_hat_3", "d_hat_4", "d_hat_5", *(f"loss_hat_{i}" for i in range(1, 5)),
              *(f"n_hat_{i}" for i in range(1, 5))):
        err = np.max(np.abs(res.frame[c].to_numpy() - clean_log[c].to_numpy()))
        scale = max(1.0, np.max(np.abs(clean_log[c].to_numpy())))
        assert err < 1e-9 * scale, (c, err)
    assert res.q_m_source == Q_M_MOTOR_LAW
    assert res.settings["segments"] == 1


def test_q_m_from_current_matches_motor_law(clean_log, vehicle):
    """The simulator logs I = Q_m / K_t of the torque it holds: both Q_m sources agree."""
    a = replay(clean_log, vehicle, only="gain")
    b = replay(clean_log.drop(columns=[f"T_pd_{i}" for i in range(1, 5)]), vehicle, only="gain")
    assert b.q_m_source == Q_M_MOTOR_CONSTANTS
    for i in range(1, 5):
        np.testing.assert_allclose(b.frame[f"loss_hat_{i}"], a.frame[f"loss_hat_{i}"],
                                   atol=1e-6)


def test_irregular_and_slow_sampling_stays_stable(clean_log, vehicle):
    """Random row drops (dt 0.01..0.1 s) and a 10 Hz log: finite, close to the full rate."""
    full = replay(clean_log, vehicle)
    rng = np.random.default_rng(0)
    keep = np.sort(np.r_[0, rng.choice(np.arange(1, len(clean_log)), len(clean_log) // 3,
                                       replace=False)])
    irr = clean_log.iloc[keep].reset_index(drop=True)
    assert np.ptp(np.diff(irr["t"])) > 0.03
    res = replay(irr, vehicle)
    assert res.settings["segments"] == 1
    late = irr["t"].to_numpy() > 20.0
    for c in ("d_hat_1", "d_hat_3", "d_hat_4", "d_hat_5"):
        x = res.frame[c].to_numpy()
        assert np.all(np.isfinite(x))
        ref = np.interp(irr["t"], full.frame["t"], full.frame[c])
        assert np.max(np.abs(x[late] - ref[late])) < 0.5, c
    # 10 Hz: stable, but the gain observer holds Q_m(T_pd, n) for 0.1 s while the real ESC
    # updated it every 0.01 s; during the spin-up that torque error, amplified by 1/K_2,
    # reads as tens of newtons of "loss". After the start it settles.
    slow = clean_log.iloc[::10].reset_index(drop=True)
    res10 = replay(slow, vehicle)
    assert all(np.isfinite(res10.frame[c]).all() for c in res10.frame.columns)
    settled = slow["t"].to_numpy() > 30.0
    assert np.max(np.abs(res10.frame["loss_hat_1"].to_numpy()[settled])) < 2.0


def test_gap_stops_and_restarts_the_observers(clean_log, vehicle):
    t = clean_log["t"].to_numpy()
    cut = clean_log[(t < 20.0) | (t > 25.0)].reset_index(drop=True)
    res = replay(cut, vehicle, max_gap_s=1.0)
    assert res.settings["segments"] == 2
    assert any("gap" in w for w in res.warnings)
    seg = res.frame["segment"].to_numpy()
    first = int(np.argmax(seg == 1))
    assert res.frame["t"].iloc[first] > 25.0
    for c in ("d_hat_1", "d_hat_3", "d_hat_4", "d_hat_5", "loss_hat_1", "loss_hat_4"):
        assert res.frame[c].iloc[first] == 0.0
    assert res.frame["n_hat_2"].iloc[first] == cut["n_2"].iloc[first]
    # with a longer max gap the observers run straight through
    assert replay(cut, vehicle, max_gap_s=10.0).settings["segments"] == 1


def test_rows_with_nan_are_skipped(clean_log, vehicle):
    log = clean_log.copy()
    log.loc[100:105, "q"] = np.nan
    res = replay(log, vehicle)
    assert res.frame["segment"].iloc[102] == -1
    assert np.isnan(res.frame["d_hat_4"].iloc[102])
    assert res.settings["segments"] == 1  # 0.07 s hole < max_gap_s
    assert any("skipped" in w for w in res.warnings)


def test_missing_channels_name_the_channel_and_the_estimate(clean_log, vehicle):
    with pytest.raises(MissingChannelError, match=r"n_3.*gain observers"):
        replay(clean_log.drop(columns=["n_3"]), vehicle)
    res = replay(clean_log.drop(columns=["n_3"]), vehicle, only="td")
    assert "d_hat_1" in res.frame and "loss_hat_1" not in res.frame
    with pytest.raises(MissingChannelError, match=r"X.*TD disturbance observers"):
        replay(clean_log.drop(columns=["X"]), vehicle)
    assert "loss_hat_3" in replay(clean_log.drop(columns=["X"]), vehicle, only="gain").frame
    no_q = clean_log.drop(columns=[f"{p}_{i}" for p in ("T_pd", "V", "I") for i in range(1, 5)])
    with pytest.raises(MissingChannelError, match="Q_m"):
        replay(no_q, vehicle, only="gain")
    msg = ""
    try:
        replay(clean_log.drop(columns=["psi", "r"]), vehicle)
    except MissingChannelError as err:
        msg = str(err)
    assert "\n" not in msg and "r, psi" in msg


def test_non_increasing_time_is_rejected(clean_log, vehicle):
    log = clean_log.copy()
    log.loc[10, "t"] = log.loc[9, "t"]
    with pytest.raises(LogFormatError, match="increase"):
        replay(log, vehicle)


# ----------------------------------------------------------------------------- misalignment
def test_misalignment_map_from_fresh_logs(fresh_runs, vehicle):
    """Bound: the surge column of the wrench map (how the surge command leaks into Z, M, N
    through the tilted main thrusters; true entries about 0.09-0.11) within 0.05 of the
    truth. Its X row (the surge diagonal, true -0.011) absorbs the thrust-loss fraction
    lam = 0.07-0.12 whenever the controller's loss compensation does not cancel it: a loss
    proportional to thrust and a scale error of H_Delta are the same thing to the vehicle
    (docs/replay.md), so that entry is only held to 0.15 (measured: 0.068 on field test 2
    when the smoother's loss absorbed the whole deficit; 0.127 since the smoother also
    estimates the error of the file's allocation, which leaves part of the deficit to this
    entry). The standard errors cover noise only, not that bias. The Z, M, N columns
    are not excited enough by these closed-loop logs and are not held to a bound.
    """
    At = true_map(vehicle)
    for sc, (log, res) in fresh_runs.items():
        fit = fit_misalignment(log, res.frame, vehicle)
        err = np.abs(fit.A[:, 0] - At[:, 0])
        assert np.all(err[1:] < 0.05), (sc, err)
        assert err[0] < 0.15, (sc, err)
        assert np.all(np.isfinite(fit.A_std)) and np.all(fit.A_std > 0)


def test_misalignment_vehicle_round_trip(fresh_runs, vehicle, tmp_path):
    from auvlog.vehicle import write_vehicle

    log, res = fresh_runs["field-test-1"]
    fit = fit_misalignment(log, res.frame, vehicle)
    v2 = fit.vehicle(vehicle, source="test")
    path = write_vehicle(v2, tmp_path / "v.toml")
    back = load_vehicle(path)
    for i in range(8):
        expect = fit.gamma_rad[i] if fit.identifiable_gamma[i] else vehicle.misalignment.gamma_rad[i]
        assert back.misalignment.gamma_rad[i] == pytest.approx(expect)
    assert "misalignment" in back.provenance


# ----------------------------------------------------------------------------- CLI, layering
def test_cli_replay(tmp_path, vehicle):
    from typer.testing import CliRunner

    from auvlog.table import read_table, write_table
    from auvlog_cli.app import app

    log = simulate("scenarios/paper-eq53.toml", duration_s=60.0, noise=True, seed=3303)
    # at 10 Hz, as field loggers record
    p = write_table(log.frame.iloc[::10].reset_index(drop=True), tmp_path / "log.parquet",
                    units=log.units)
    out = tmp_path / "est.parquet"
    r = CliRunner().invoke(app, ["replay", str(p), "--vehicle", "vehicles/auv-r.toml", "--out",
                                 str(out), "--json", "--write-vehicle", str(tmp_path / "v.toml")])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["rmse"]["loss_smooth_1"] < data["rmse"]["loss_hat_1"]
    _frame, meta = read_table(out)
    assert meta["units"]["loss_smooth_1"] == "N" and meta["units"]["d_hat_4"] == "N*m"
    assert (tmp_path / "v.toml").exists()
    r = CliRunner().invoke(app, ["replay", str(p), "--vehicle", "vehicles/auv-r.toml", "--out",
                                 str(out), "--no-smoother", "--only", "gain"])
    assert r.exit_code == 0 and "RMSE vs truth" in r.stdout
    bad = tmp_path / "bad.parquet"
    f = log.frame.drop(columns=["n_2"])
    write_table(f, bad, units={c: u for c, u in log.units.items() if c in f.columns})
    r = CliRunner().invoke(app, ["replay", str(bad), "--vehicle", "vehicles/auv-r.toml",
                                 "--out", str(out)])
    assert r.exit_code == 2
    assert "n_2" in r.stderr and len(stderr_lines(r.stderr)) == 1


def test_cli_reports_inputs_that_cannot_be_right(tmp_path, clean_log):
    """A shaft speed stuck at zero while thrust is commanded: in --json's input_issues and
    warnings, exit 0 (the estimates say 'not identified'; nothing is an error)."""
    from typer.testing import CliRunner

    from auvlog.sim import UNITS
    from auvlog.table import write_table
    from auvlog_cli.app import app

    bad = clean_log.assign(n_2=0.0)
    p = write_table(bad, tmp_path / "bad.parquet", units={c: u for c, u in UNITS.items() if c in bad})
    # the gain observer's inputs (the TD observers and the misalignment fit add nothing here)
    r = CliRunner().invoke(app, ["replay", str(p), "--vehicle", "vehicles/auv-r.toml", "--out",
                                 str(tmp_path / "est.parquet"), "--json", "--no-smoother",
                                 "--only", "gain"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert len(data["input_issues"]) == 1 and data["input_issues"][0].startswith("input n_2")
    assert data["input_issues"][0] in data["warnings"]


def test_library_does_not_import_typer():
    code = ("import sys, auvlog.replay, auvlog.observers.smoother, auvlog.fit.misalignment;"
            "print('typer' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_smoother_sits_below_replay():
    """One-way layering: replay -> smoother -> observers.inputs; the smoother never imports
    replay (what both need, check_time and the motor torque rows, is in observers.inputs)."""
    code = ("import sys, auvlog.observers.smoother;"
            "print('auvlog.replay' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_result_frame_columns(clean_log, vehicle):
    res = replay(clean_log, vehicle)
    assert isinstance(res.frame, pd.DataFrame)
    assert set(res.units) == set(res.frame.columns)
    for c in ("t", "segment", "d_hat_1", "loss_hat_1", "F_hat_1", "u_hat", "n_hat_1"):
        assert c in res.frame
