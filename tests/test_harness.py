"""Robustness harness: draws respect their ranges, logs carry their truth, the ESC is real."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from auvlog.harness import LOST_PITCH_RAD, Ranges, another_mission, draw, fly, run_draw, tank_series
from auvlog.vehicle import load_vehicle

SEEDS = (71, 72)  # not used in developing any estimator


def test_draws_are_reproducible_and_differ_from_the_file():
    a, b = draw(5), draw(5)
    assert a.plant == b.plant and a.logger == b.logger and a.mission == b.mission
    assert draw(6).plant != a.plant
    nom = load_vehicle()
    assert a.known.thrusters.C_n == nom.thrusters.C_n  # the team's file is the nominal one
    assert a.known.misalignment == nom.misalignment
    assert a.plant.thrusters.C_n != nom.thrusters.C_n


def test_draws_respect_the_documented_ranges():
    r = Ranges()
    nom = load_vehicle()
    for seed in range(40):
        d = draw(seed)
        t, n = d.plant.thrusters, nom.thrusters
        for name, frac in (("C_n", r.C_n), ("K_1", r.K_1), ("K_2", r.K_2), ("K_n", r.K_n),
                           ("J_m", r.J_m)):
            ratio = np.array(getattr(t, name)) / np.array(getattr(n, name))
            assert np.all(np.abs(ratio - 1) <= frac + 1e-12), name
        assert all(r.tau_s[0] <= x <= r.tau_s[1] for x in t.tau)
        dg = np.degrees(np.array(d.plant.misalignment.gamma_rad) - nom.misalignment.gamma_rad)
        assert np.all(np.abs(dg) <= r.gamma_deg + 1e-9)
        dl = np.array(d.plant.misalignment.l_m) - nom.misalignment.l_m
        assert np.all(np.abs(dl) <= r.l_m + 1e-12)
        assert r.torque_limit_Nm[0] <= d.known.thrusters.torque_limit_Nm[0] <= r.torque_limit_Nm[1]
        assert d.known.thrusters.torque_limit_Nm == d.plant.thrusters.torque_limit_Nm
        assert d.logger.rate_hz in r.log_rates_hz
        assert d.mission.saturation


def test_over_many_draws_every_logger_and_mission_kind_occurs():
    ds = [draw(s) for s in range(40)]
    assert {d.logger.format for d in ds} == {"csv", "mcap"}
    assert {d.logger.current for d in ds} == {True, False}
    assert {d.mission.setpoints["u_d"].value for d in ds} == {0.5, 1.0}


@pytest.mark.parametrize("seed", SEEDS)
def test_a_written_draw_ingests_and_its_truth_lines_up(tmp_path, seed):
    log = run_draw(draw(seed), tmp_path / "d")
    d, frame, truth = log.draw, log.frame, log.truth
    assert {"log", "mapping", "vehicle", "true_vehicle", "truth", "draw"} <= set(log.files)
    assert load_vehicle(log.files["vehicle"]) == load_vehicle(log.files["vehicle"])
    assert load_vehicle(log.files["true_vehicle"]).thrusters == d.plant.thrusters
    # the logged speed is the true speed plus the logger's noise, on the same clock
    t = frame["t"].to_numpy()
    for i in (1, 3):
        err = frame[f"n_{i}"].to_numpy() - log.truth_at(t, f"n_true_{i}")
        ok = np.isfinite(err)
        assert ok.mean() > 0.9
        assert np.std(err[ok]) < 3 * d.logger.rpm_noise + 0.02
    assert ("I_1" in frame) == d.logger.current
    # the mission was flown (a lost one is redrawn)
    assert np.nanmax(np.abs(frame["theta"])) < LOST_PITCH_RAD
    # the delivered thrust is eq. (38) of the plant minus the loss
    n1 = truth["n_true_1"].to_numpy()
    F = d.plant.thrusters.C_n[0] * n1 * np.abs(n1) - truth["loss_true_1"]
    assert np.allclose(F, truth["F_1"], atol=1e-6)


def test_the_esc_reads_its_own_sensor_and_its_torque_limit_binds():
    d, run, meta = fly(draw(SEEDS[0]))
    assert meta["esc_speed_sensor"].startswith("own")
    lim = d.known.thrusters.torque_limit_Nm[0]
    Q = np.abs(run[[f"Q_m_{i}" for i in range(1, 5)]].to_numpy())
    assert Q.max() <= lim + 1e-9
    spin_up = run["t"].to_numpy() < 2.0
    assert (Q[spin_up] >= lim - 1e-9).any()  # binds at spin-up
    assert (Q[~spin_up] >= lim - 1e-9).any()  # and later, at set-point steps
    F = run[[f"T_pd_{i}" for i in range(1, 5)]].abs().to_numpy()
    assert F.max() <= d.known.thrusters.max_thrust_N[0] + 1e-9


def test_tank_series_settles_at_the_bollard_constant():
    d = draw(SEEDS[1])
    tk = tank_series(d, hold_s=40.0, thrusts_N=np.array([10.0, -8.0]))
    lam0, Cn = d.plant.loss_truth.lam0, np.array(d.plant.thrusters.C_n)
    for i in range(1, 5):
        rows = tk[tk["thruster"] == i]
        hold = rows[(rows["t"] - rows["t"].iloc[0]) > 30.0].iloc[:50]  # last 10 s of the first hold
        n = hold["n"].to_numpy()
        bollard = (1 - lam0) * Cn[i - 1] * np.mean(n * np.abs(n))
        assert math.isclose(hold["thrust"].mean(), bollard, rel_tol=0.01)
    assert isinstance(tk, pd.DataFrame) and set(tk.columns) == {"t", "thruster", "n", "thrust",
                                                                 "V", "I"}


def test_another_mission_keeps_the_vehicle():
    d = draw(SEEDS[0])
    v, run, _ = fly(another_mission(d))
    assert v.plant == d.plant and v.known == d.known and v.variant >= 1
    assert v.mission.setpoints != d.mission.setpoints
    assert np.nanmax(np.abs(run["theta"])) < LOST_PITCH_RAD
