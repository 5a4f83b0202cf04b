"""Thruster identification on an unseen vehicle (issue 10): truth inside the intervals,
held constants propagated, failures held not fatal, the write gate; independent checks of
the filters (eq. 41 and eqs. 4, 39) against scipy's ODE solver and of the MAP solver against
the closed-form Gaussian posterior."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
from conftest import stderr_lines
from fit_draws import short_draw
from scipy.integrate import solve_ivp

from auvlog.errors import FitError
from auvlog.fit import propulsion
from auvlog.fit.estimation import Param, solve
from auvlog.fit.propulsion import group_filter
from auvlog.fit.shaft import shaft_filter
from auvlog.fit.thruster import (
    TANK_CHI2_WARN,
    TANK_TAU_CHI2_WARN,
    fit_thruster,
    native_rows,
    read_log,
    validate,
)
from auvlog.fit.torque import torque_model
from auvlog.model.params import M_R, M_U, N_UR, X_RR, X_UU, X_WW, pack
from auvlog.vehicle import load_vehicle

TWO_PI = 2.0 * math.pi


@pytest.fixture(scope="module")
def draw_fit():
    log, val = short_draw()
    return log, val, fit_thruster([log.frame], log.draw.known)


def _truth(log, label):
    name, _, idx = label.partition("[")
    t = log.draw.truth_dict()["plant"]
    return t[name][int(idx[:-1]) - 1] if idx else t[name]


# ----------------------------------------------------------------------------- unseen vehicle
def test_the_draw_differs_from_the_file_in_K_n_motor_map_and_misalignment(draw_fit):
    """The plant is not the file: the mains' K_n and C_n are further from the file than the
    tolerances the recovery test below allows (the file's value cannot pass it), the motor
    map is 15-20 % off on the mains and every mounting angle is off by > 0.5 deg."""
    log, _, _ = draw_fit
    p, k = log.draw.plant, log.draw.known

    def rel(a: tuple[float, ...], b: tuple[float, ...]) -> list[float]:
        return [abs(x / y - 1) for x, y in zip(a[:2], b[:2], strict=True)]

    assert min(rel(p.thrusters.K_n, k.thrusters.K_n)) > 0.03
    assert min(rel(p.thrusters.C_n, k.thrusters.C_n)) > 0.02
    assert min(rel(p.motor.K_e_Vs_rad, k.motor.K_e_Vs_rad)) > 0.1
    assert min(rel(p.motor.R_a_ohm, k.motor.R_a_ohm)) > 0.05
    assert min(abs(a - b) for a, b in zip(p.misalignment.gamma_rad, k.misalignment.gamma_rad,
                                           strict=True)) > math.radians(0.5)
    assert "V_1" in log.frame.columns and "I_1" not in log.frame.columns


def test_recovers_the_mains_and_the_truth_is_inside_the_intervals(draw_fit):
    log, _, fit = draw_fit
    for i in (1, 2):
        c = fit.thrusters[i].constants
        assert c["C_n"].identified and c["C_n"].value == pytest.approx(_truth(log, f"C_n[{i}]"),
                                                                       rel=0.02)
        assert c["K_n"].identified and c["K_n"].value == pytest.approx(_truth(log, f"K_n[{i}]"),
                                                                       rel=0.03)
    consts = fit.constants()
    inside = [c.ci95[0] <= _truth(log, k) <= c.ci95[1] for k, c in consts.items()]
    assert len(consts) == 18 and sum(inside) >= 15, [k for k, ok in zip(consts, inside,
                                                                         strict=True) if not ok]
    # every constant not identified keeps the vehicle file's value and the prior's interval
    # (its info_ratio says what the data reached)
    for k, c in consts.items():
        if not c.identified:
            name = k.partition("[")[0]
            sd = getattr(fit.priors, name) if name in ("lam0", "lam1") else fit.priors.rel(name)
            half = 1.959964 * sd
            expect = ((max(c.prior - half, 0.0), c.prior + half) if name in ("lam0", "lam1")
                      else (c.prior * math.exp(-half), c.prior * math.exp(half)))
            assert c.value == c.prior and c.ci95 == pytest.approx(expect) and c.note
            assert c.info_ratio > 0.0  # > 1 where held constants' uncertainty adds to it


def test_voltage_torque_is_cross_checked_against_the_esc_law(draw_fit):
    """Voltage with the file's motor map would bias the torque: the map is calibrated
    against the ESC law, or, where that calibration is non-physical, the law is used; the
    fit says which."""
    _, _, fit = draw_fit
    used = {i: fit.thrusters[i].torque for i in (1, 2, 3, 4)}
    calibrated = [i for i, t in used.items() if "calibrated against the ESC law" in t]
    assert calibrated and all({"alpha_file", "alpha_law"} <= set(fit.thrusters[i].torque_check)
                              for i in calibrated)
    msgs = [w.message for w in fit.warnings if w.kind == "torque"]
    assert any("voltage through the vehicle file's motor map would be" in m for m in msgs)
    for i, t in used.items():
        if i not in calibrated:
            assert t.startswith("T_pd through the vehicle file's speed-loop law")
            assert any(f"thruster {i}:" in m and "used the ESC law" in m for m in msgs)


def test_validation_and_the_fitted_vehicle(draw_fit, tmp_path):
    log, val, fit = draw_fit
    v = validate(fit, [val.frame])
    assert set(v["fitted"]) >= {"u", "r", "w", "q", "n_1", "n_2"}
    assert v["score"] < 1.0 and not v["worse"]
    fv = fit.fitted_vehicle({"note": "test"})
    for i, e in fit.thrusters.items():
        for name, c in e.constants.items():
            expect = c.value if c.identified else getattr(log.draw.known.thrusters, name)[i - 1]
            assert getattr(fv.thrusters, name)[i - 1] == pytest.approx(expect)
    from auvlog.vehicle import write_vehicle

    assert load_vehicle(write_vehicle(fv, tmp_path / "v.toml")).thrusters.C_n == fv.thrusters.C_n


def test_a_failing_group_is_held_and_the_other_goes_on(draw_fit, monkeypatch):
    log, _, _ = draw_fit
    real = propulsion.fit_group

    def broken(spec, *a, **k):
        if spec.name == "vertical":
            raise FitError("simulated failure")
        return real(spec, *a, **k)

    monkeypatch.setattr(propulsion, "fit_group", broken)
    fit = fit_thruster([log.frame.iloc[:900]], log.draw.known, fit=("C_n", "tau", "lam0",
                                                                     "lam1"))
    assert any(w.kind == "failed" and "vertical group" in w.message for w in fit.warnings)
    assert fit.thrusters[1].constants["C_n"].identified
    for i in (3, 4):
        c = fit.thrusters[i].constants["C_n"]
        assert not c.identified and c.note == "vertical group failed"


def test_a_thruster_that_never_spins_is_held(draw_fit):
    log, _, _ = draw_fit
    fr = log.frame.iloc[:900].copy()
    fr["n_2"] = 0.0
    fit = fit_thruster([fr], log.draw.known, thrusters=(1, 2), fit=("K_1", "K_n"))
    assert any(w.kind == "spin" for w in fit.warnings)
    assert fit.thrusters[2].constants["K_1"].note == "never spins"


def test_bad_selection_is_an_error(draw_fit):
    log, _, _ = draw_fit
    with pytest.raises(FitError, match="cannot fit"):
        fit_thruster([log.frame], log.draw.known, fit=("bogus",))
    with pytest.raises(FitError, match="unknown torque source"):
        fit_thruster([log.frame], log.draw.known, torque="psychic")
    with pytest.raises(FitError, match="need >= 20"):
        fit_thruster([log.frame.iloc[:5]], log.draw.known)


# ----------------------------------------------------------------------------- tank + lake
@pytest.fixture(scope="module")
def tank_shafts(draw_fit, tmp_path_factory):
    """The draw's tank series through its CSV (as a rig writes it), K_1, K_n per thruster."""
    from auvlog.fit.tank import load_tank
    from auvlog.fit.tank_shaft import tank_shaft
    from auvlog.harness import tank_series
    from auvlog.synth_writers import write_tank_csv

    log = draw_fit[0]
    out = tmp_path_factory.mktemp("tank")
    csv, mapping = write_tank_csv(tank_series(log.draw), out / "tank.csv", out / "tank.map.toml")
    return csv, mapping, tank_shaft(load_tank(csv, mapping=mapping), log.draw.known)


def test_the_tank_separates_K_1_from_K_n(draw_fit, tank_shafts):
    """At the lake's near-constant cruise speed K_1 n|n| and 2 pi K_n n are nearly collinear
    (the lake alone leaves K_1 to +-20-50 %); the tank's holds span 0.7-5 rev/s, so its
    torque balance (eq. 41, K_t from the same series' motor map) splits them."""
    log, _, fit = draw_fit
    _, _, shafts = tank_shafts
    covered = 0
    for i, e in shafts.items():
        assert abs(e.K_1 / _truth(log, f"K_1[{i}]") - 1.0) < 0.05
        assert abs(e.K_n / _truth(log, f"K_n[{i}]") - 1.0) < 0.01
        for name in ("K_1", "K_n"):
            lo, hi = e.ci95(name)
            covered += lo <= _truth(log, f"{name}[{i}]") <= hi
            assert hi / lo < 1.15
    assert sorted(shafts) == [1, 2, 3, 4] and covered >= 7
    # the lake alone: K_1's interval on the mains is far wider than the tank's
    assert all(np.divide(*fit.thrusters[i].constants["K_1"].ci95[::-1]) > 1.3 for i in (1, 2))


def test_the_tank_joined_to_the_lake_identifies_K_1(draw_fit, tank_shafts):
    log, _, _ = draw_fit
    _, _, shafts = tank_shafts
    fit = fit_thruster([log.frame], log.draw.known, fit=("K_1", "K_n"), thrusters=(1, 2),
                       tank=shafts)
    for i in (1, 2):
        for name in ("K_1", "K_n"):
            c = fit.thrusters[i].constants[name]
            lo, hi = c.ci95
            assert c.identified and c.note == "tank + lake" and lo <= _truth(log, f"{name}[{i}]") <= hi
            # the lake adds information: never wider than the tank's alone
            t_lo, t_hi = shafts[i].ci95(name)
            assert hi / lo <= t_hi / t_lo * (1 + 1e-9)
        assert fit.thrusters[i].constants["K_1"].value == pytest.approx(
            _truth(log, f"K_1[{i}]"), rel=0.05)
        assert fit.thrusters[i].torque_check["tank_lake_chi2"] < TANK_CHI2_WARN
    assert not [w for w in fit.warnings if w.kind == "tank"]
    # a tank whose torque model differs from the lake's (K_n 20 % high) is said to disagree
    off = {i: dataclasses.replace(e, K_n=1.2 * e.K_n) for i, e in shafts.items()}
    fit = fit_thruster([log.frame], log.draw.known, fit=("K_1", "K_n"), thrusters=(1, 2),
                       tank=off)
    assert {w.params for w in fit.warnings if w.kind == "tank"} == {("K_1[1]", "K_n[1]"),
                                                                   ("K_1[2]", "K_n[2]")}


def test_the_tanks_loss_time_constant_joins_the_lakes(draw_fit, tank_shafts):
    """The tank's holds carry tau (eq. 39 transients at every step, whatever the mission's
    speed): joined to the lake's in ln tau (precisions add), narrower than either, covering
    the truth; a tank tau 2x off with a tight interval is said to disagree; a tank whose
    loss is too small to bound tau (infinite sd) leaves the lake's tau alone."""
    log, _, _ = draw_fit
    _, _, shafts = tank_shafts
    args = ([log.frame], log.draw.known)
    kw = {"fit": ("C_n", "tau", "lam0", "lam1"), "thrusters": (1, 2)}
    fit = fit_thruster(*args, **kw, tank=shafts)
    for i in (1, 2):
        c, chk = fit.thrusters[i].constants["tau"], fit.thrusters[i].torque_check
        lo, hi = c.ci95
        assert c.identified and c.note == "tank + lake" and lo <= _truth(log, f"tau[{i}]") <= hi
        sd = math.log(hi / lo) / (2 * 1.959964)
        assert sd < min(chk["lake_tau_sd_rel"], shafts[i].tau_sd_z)
        assert chk["tank_tau_chi2"] < TANK_TAU_CHI2_WARN
    assert not [w for w in fit.warnings if w.kind == "tank"]
    off = {i: dataclasses.replace(e, tau=2.0 * e.tau) for i, e in shafts.items()}
    fit = fit_thruster(*args, **kw, tank=off)
    assert {w.params for w in fit.warnings if w.kind == "tank"} == {("tau[1]",), ("tau[2]",)}
    none = {i: dataclasses.replace(e, tau_sd_z=math.inf) for i, e in shafts.items()}
    fit = fit_thruster(*args, **kw, tank=none)
    assert all(fit.thrusters[i].constants["tau"].note != "tank + lake" for i in (1, 2))
    assert all("tank_tau" not in fit.thrusters[i].torque_check for i in (1, 2))


def test_cli_tank_without_current_is_one_line(tmp_path, draw_fit, tank_shafts, monkeypatch):
    runner, app, args, out = _cli(tmp_path, draw_fit, monkeypatch, worse=False)
    bad = tmp_path / "tank-no-I.csv"
    pd.read_csv(tank_shafts[0]).drop(columns=["current_A"]).to_csv(bad, index=False)
    res = runner.invoke(app, [*args, "--tank", str(bad)])
    lines = stderr_lines(res.stderr)
    assert res.exit_code == 2 and len(lines) == 1 and "tank-no-I.csv" in lines[0], res.output
    assert not out.exists()


# ----------------------------------------------------------------------------- CLI gate
def _cli(tmp_path, draw_fit, monkeypatch, worse):
    from typer.testing import CliRunner

    import auvlog.fit.thruster as lib  # the command imports it when it runs
    from auvlog.table import write_table
    from auvlog.vehicle import write_vehicle
    from auvlog_cli.app import app

    log, val, fit = draw_fit
    p = write_table(log.frame, tmp_path / "log.parquet")
    q = write_table(val.frame, tmp_path / "val.parquet")
    veh = write_vehicle(log.draw.known, tmp_path / "known.toml")
    monkeypatch.setattr(lib, "fit_thruster", lambda *a, **k: fit)
    monkeypatch.setattr(lib, "validate", lambda *a, **k: {
        "fitted": {"u": 1.0}, "nominal": {"u": 0.9}, "ratio": {"u": 1.1}, "score": 1.1,
        "worse": worse})
    out = tmp_path / "fitted.toml"
    args = ["fit", "thruster", str(p), "--vehicle", str(veh), "--validate", str(q),
            "--write-vehicle", str(out)]
    return CliRunner(), app, args, out


def test_cli_refuses_a_fit_that_validates_worse(tmp_path, draw_fit, monkeypatch):
    runner, app, args, out = _cli(tmp_path, draw_fit, monkeypatch, worse=True)
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1 and "--force" in lines[0] and "Traceback" not in res.output
    assert not out.exists()
    res = runner.invoke(app, [*args, "--force"])
    assert res.exit_code == 0, res.output
    prov = load_vehicle(out).provenance["thruster_fit"]
    assert prov["validation"]["forced"] is True and prov["written"]


def test_cli_bad_prior_is_one_line(tmp_path, draw_fit, monkeypatch):
    runner, app, args, out = _cli(tmp_path, draw_fit, monkeypatch, worse=False)
    res = runner.invoke(app, [*args, "--prior", "K_9_rel=0.2"])
    assert res.exit_code == 2 and "unknown prior 'K_9_rel'" in res.stderr
    assert not out.exists()


def test_read_log_streams_the_fit_channels_decimated_to_10_hz(tmp_path, monkeypatch):
    """A 100 Hz log in several row groups: every 10th row of the fit's channels only (an
    extra channel is not read), the same values as the whole table's; a 10 Hz log and a
    multi-rate one (thruster rows every 5th, phase 2) keep their own rows."""
    import auvlog.table as table

    monkeypatch.setattr(table, "ROW_GROUP", 700)
    N = 5000
    t = np.arange(N) * 0.01
    rng = np.random.default_rng(3)
    fr = pd.DataFrame({"t": t, "u": rng.normal(size=N), "n_1": rng.normal(size=N),
                       "psi": rng.normal(size=N)})
    got, m = read_log(table.write_table(fr, tmp_path / "a.parquet"))
    assert m == 10 and list(got.columns) == ["t", "u", "n_1"]
    assert np.array_equal(got["u"].to_numpy(), fr["u"].to_numpy()[::10])
    slow = fr.iloc[::10].reset_index(drop=True)
    got, m = read_log(table.write_table(slow, tmp_path / "b.parquet"))
    assert m == 1 and np.array_equal(got["t"].to_numpy(), slow["t"].to_numpy())
    # thruster topic at 20 Hz on a 100 Hz grid: T_pd_1 held 5 rows, n_1 interpolated between
    nat = np.arange(2, N, 5)
    mr = fr.assign(T_pd_1=np.repeat(rng.normal(size=N // 5 + 1), 5)[3:N + 3],
                   n_1=np.interp(np.arange(N), nat, rng.normal(size=nat.size)))
    rows, _ = native_rows(mr, 1)
    assert rows[0] == 2
    got, m = read_log(table.write_table(mr, tmp_path / "c.parquet"))
    assert m == 10 and np.array_equal(got["t"].to_numpy(), t[rows[::2]])


# ----------------------------------------------------------------------------- independent checks
def test_shaft_filter_without_updates_is_eq41_integrated_by_scipy():
    """q = 0 and no measurements: the filter is an open-loop simulation of eq. (41) with the
    ESC law clipped at the limit; compare with solve_ivp."""
    K1, Kn, J, K2, k, lim = 0.03, 0.12, 0.16, 0.0073, 5.0, 4.0
    t = np.linspace(0.0, 6.0, 61)
    nr = 1.5 + np.sin(t)
    a = K1 * nr * np.abs(nr) + TWO_PI * Kn * nr + k * nr
    delta = 0.3 + 0.1 * t
    y = np.full(t.size, np.nan)
    y[0] = 0.0
    e, s, n, p = (np.empty(t.size) for _ in range(4))
    shaft_filter(t, y, a, np.full(t.size, -k), lim, delta, np.array([K1, Kn, J, K2]), 0.0, 1.0,
                 0.01, e, s, n, p)

    def f(tt, x):
        aa, dd = np.interp(tt, t, a), np.interp(tt, t, delta)
        Q = np.clip(aa - k * x[0], -lim, lim)
        return [(Q - K1 * x[0] * abs(x[0]) - K2 * dd - TWO_PI * Kn * x[0]) / (TWO_PI * J)]

    ref = solve_ivp(f, (0, 6), [0.0], t_eval=t, rtol=1e-9, atol=1e-11, max_step=0.01).y[0]
    assert np.max(np.abs(n - ref)) < 1e-5


def test_group_filter_without_updates_is_eqs_4_39_integrated_by_scipy():
    v = load_vehicle()
    arr = pack(v)
    C, tau, lam0, lam1 = np.array([0.9, 0.8, 0.85, 0.95]), np.array([3.0, 4.0, 2.0, 5.0]), 0.03, 0.12
    t = np.linspace(0.0, 20.0, 201)
    n = np.column_stack([2.0 + 0.5 * np.sin(0.3 * t), 1.8 + 0.4 * np.cos(0.2 * t),
                         0.3 * np.sin(t), -0.2 * np.ones(t.size)])
    exo = np.zeros((t.size, 6))
    exo[0, 0] = 0.5
    exo[:, 2] = 0.01
    exo[:, 5] = 0.02
    kf = np.array([[0.0, 1e6], [0.0, 1e6]])  # no process noise, measurements ignored
    e, s, loss = np.empty((t.size, 2)), np.empty((t.size, 2)), np.empty((t.size, 4))
    exo_nan = exo.copy()
    exo_nan[1:, 0] = np.nan
    exo_nan[1:, 4] = np.nan
    group_filter(0, 4, t, exo_nan, n, C, tau, lam0, lam1, arr.HD, arr.P, kf, 0.05, e, s, loss)
    P, HD = arr.P, arr.HD

    def f(tt, x):
        u, r, D = x[0], x[1], np.asarray(x[2:])
        nn = np.array([np.interp(tt, t, n[:, i]) for i in range(4)])
        F0 = C * nn * np.abs(nn)
        F = F0 - D
        # eq. (4) surge and yaw with v = q = 0, w = 0.01 (X_uu, X_rr, X_ww; N_ur), eq. (39)
        du = (P[X_UU] * u * u + P[X_RR] * r * r + P[X_WW] * 0.01 ** 2 + HD[0] @ F) / P[M_U]
        dr = (P[N_UR] * u * r + HD[4] @ F) / P[M_R]
        dD = ((lam0 + lam1 * abs(u)) * F0 - D) / tau
        return [du, dr, *dD]

    x0 = [0.5, 0.0, *((lam0 + lam1 * 0.5) * C * n[0] * np.abs(n[0]))]
    ref = solve_ivp(f, (0, 20), x0, t_eval=t, rtol=1e-9, atol=1e-11, max_step=0.01)
    # the loss depends on the simulated u through lam1 |u|: both integrations agree
    assert np.max(np.abs(loss - ref.y[2:].T)) < 1e-5
    assert np.all(np.isnan(e[1:]))  # no measurement, no innovation


def test_map_solver_matches_the_closed_form_gaussian_posterior():
    """Linear data y = X theta + noise, Gaussian prior: the posterior mean and covariance are
    closed form; the held constant's propagation adds S Sigma_h S^T exactly."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(400, 2))
    xh = rng.normal(size=400)
    theta, h = np.array([1.5, -0.7]), 0.3
    y = X @ theta + xh * h + rng.normal(size=400)
    params = [Param("a", 1.0, 2.0, False), Param("b", 0.0, 2.0, False)]
    held = [Param("h", 0.3, 0.1, False)]
    est = solve(lambda th: y - X @ th - xh * 0.3, params, held=held,
                data_held=lambda th, hh: y - X @ th - xh * hh[0], held_cov=np.array([[0.01]]),
                max_nfev=50)
    r = y - X @ est.values - xh * 0.3
    w = max(float(r @ r) / (400 - 2), 1.0) * est.tau_int
    info = X.T @ X / w + np.diag([0.25, 0.25])
    mean = np.linalg.solve(info, X.T @ (y - xh * 0.3) / w + np.array([0.25, 0.0]))
    assert est.values == pytest.approx(mean, rel=1e-4, abs=1e-6)
    S = -np.linalg.solve(info, X.T @ xh[:, None] / w)
    cov = np.linalg.inv(info) + S @ S.T * 0.01
    assert est.cov_z == pytest.approx(cov, rel=1e-3)


# ----------------------------------------------------------------------------- data handling
def test_native_rows_of_a_resampled_multirate_log():
    """A 10 Hz thruster topic on a 20 Hz grid: interpolated n on odd rows between the
    samples, the held T_pd changing one row after each sample."""
    rng = np.random.default_rng(1)
    N = 400
    n10 = 1.0 + 0.05 * rng.normal(size=N // 2)
    T10 = rng.normal(size=N // 2)
    n = np.empty(N)
    n[1::2] = n10
    n[2::2] = 0.5 * (n10[:-1] + n10[1:])
    n[0] = n10[0]
    T = np.empty(N)
    T[0::2] = np.concatenate([[0.0], T10[:-1]])
    T[1::2] = T10
    T[2::2] = T10[:-1]
    fr = pd.DataFrame({"t": np.arange(N) * 0.05, "n_1": n, "T_pd_1": T})
    rows, shift = native_rows(fr, 1)
    assert rows[0] == 1 and np.all(np.diff(rows) == 2)
    assert np.allclose(fr["n_1"].to_numpy()[rows], n10)
    assert np.allclose(T[np.minimum(rows + shift, N - 1)][:-1], T10[:-1])


def test_torque_calibration_against_the_law_removes_the_errors_in_variables_bias():
    """The ESC reads its own sensor; the logged speed's noise is in the regressor. The IV
    calibration of K_t recovers it; plain least squares on the logged speed would not."""
    v = load_vehicle()
    rng = np.random.default_rng(3)
    N = 6000
    t = np.arange(N) * 0.1
    n_true = 1.5 + 0.8 * np.sin(0.05 * t) + 0.3 * np.sin(0.31 * t)
    T = 0.87 * n_true * np.abs(n_true) * (1 + 0.02 * rng.normal(size=N))
    nr = np.sign(T) * np.sqrt(np.abs(T) / 0.87)
    L = 0.03 * nr * np.abs(nr) + TWO_PI * 0.1167 * nr + 5.0 * nr
    Q = L - 5.0 * (n_true + 0.02 * rng.normal(size=N))
    Kt = 0.42
    tm = torque_model(t, n_true + 0.05 * rng.normal(size=N), v, 0, source="current", T_pd=T,
                      current=Q / Kt)
    assert tm.check["K_t_law"] == pytest.approx(Kt, rel=0.01)
    assert "calibrated against the ESC law" in tm.text
    n_log = n_true + 0.05 * rng.normal(size=N)
    y = L - 5.0 * n_log
    ols = float((Q / Kt) @ y / ((Q / Kt) @ (Q / Kt)))
    assert abs(ols / Kt - 1) > 3 * abs(tm.check["K_t_law"] / Kt - 1)


def test_a_log_repeated_with_gaps_fits_as_its_copies(draw_fit):
    """Issue 12 item 4: the same stretch twice with a 30 s gap between the copies is two
    segments of one log: it fits (no exit 2), to the same values as one copy."""
    log, _, _ = draw_fit
    one = log.frame.iloc[:1200].reset_index(drop=True)
    span = float(one["t"].iloc[-1] - one["t"].iloc[0])
    two = pd.concat([one, one.assign(t=one["t"] + span + 30.0)], ignore_index=True)
    sel = {"fit": ("C_n", "tau"), "thrusters": (1, 2)}
    a = fit_thruster([one], log.draw.known, **sel)
    b = fit_thruster([two], log.draw.known, **sel)
    assert not any(w.kind == "failed" for w in b.warnings)
    for i in (1, 2):
        ca, cb = a.thrusters[i].constants["C_n"], b.thrusters[i].constants["C_n"]
        assert cb.value == pytest.approx(ca.value, rel=0.01)
