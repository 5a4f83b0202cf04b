"""Thruster fit (issue 5, items 2, 3, 5, 7): truth recovery on simulator logs, warnings, bad
input, the bundled sample logs through the CLI.

Every simulated log is made as ``sample_logs/`` is: the controller, the ESC's speed loop and
the observers use the nominal vehicle file, the plant the true vehicle of
:func:`auvlog.synth.true_vehicle` (C_n, K_1, K_2, tau and the loss scale off the nominal), and
the 100 Hz run is point-sampled to a 10 Hz log. docs/fit.md has the per-seed numbers.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import REPO, SCENARIOS

from auvlog.errors import FitError
from auvlog.fit.thruster import fit_thruster, validate
from auvlog.sim import simulate
from auvlog.synth import true_vehicle
from auvlog.vehicle import load_vehicle

SEEDS = (1, 2, 3)
MAINS = (1, 2)


def point_sampled(frame: pd.DataFrame, factor: int = 10) -> pd.DataFrame:
    """A 10 Hz log of a 100 Hz run, every channel point-sampled (as ``auvlog synth`` does)."""
    return frame.iloc[::factor].reset_index(drop=True)


def mean_current(frame: pd.DataFrame, factor: int = 10) -> pd.DataFrame:
    """A 10 Hz log whose current is the mean over each sample interval (an ESC that reports
    averaged current), stamped at the interval's middle and interpolated to the sample times."""
    out = point_sampled(frame, factor)
    N = len(out)
    for i in range(1, 5):
        x = frame[f"I_{i}"].to_numpy()
        x = np.concatenate([x, np.repeat(x[-1:], factor)])[: N * factor]
        a = x.reshape(N, factor).mean(axis=1)
        out[f"I_{i}"] = np.concatenate([a[:1], 0.5 * (a[1:] + a[:-1])])
    return out


@pytest.fixture(scope="module")
def nominal():
    return load_vehicle()


@pytest.fixture(scope="module")
def truth(nominal):
    return true_vehicle(nominal)


@pytest.fixture(scope="module")
def step_runs(nominal, truth):
    return {s: simulate(SCENARIOS / "thruster-id-steps.toml", vehicle=nominal, plant=truth,
                        noise=True, seed=s).frame for s in SEEDS}


@pytest.fixture(scope="module")
def step_fits(step_runs, nominal):
    return {s: fit_thruster([point_sampled(f)], nominal, thrusters=MAINS)
            for s, f in step_runs.items()}


@pytest.fixture(scope="module")
def field_log(nominal, truth):
    r = simulate(SCENARIOS / "field-test-1.toml", vehicle=nominal, plant=truth, noise=True,
                 seed=1)
    return point_sampled(r.frame)


@pytest.fixture(scope="module")
def field_fit(field_log, nominal):
    return fit_thruster([field_log], nominal, thrusters=MAINS)


def _err(est, truth, name, i):
    return est.values[name] / getattr(truth.thrusters, name)[i - 1] - 1.0


def _covers(est, truth, name, i):
    lo, hi = est.ci95[name]
    return lo <= getattr(truth.thrusters, name)[i - 1] <= hi


def test_K1_tau_C_n_loss_scale_recovered_from_speed_steps(step_fits, truth):
    """Thruster 1, three seeds: K_1 within 5 %, tau within 15 %, C_n within 3 %, the loss
    slope lam1 within 10 %; K_1's interval holds the truth in most seeds."""
    covered = 0
    for fit in step_fits.values():
        e = fit.thrusters[1]
        assert abs(_err(e, truth, "K_1", 1)) < 0.05
        assert abs(_err(e, truth, "tau", 1)) < 0.15
        assert abs(_err(e, truth, "C_n", 1)) < 0.03
        assert fit.shared["lam1"] == pytest.approx(truth.loss_truth.lam1, rel=0.10)
        covered += _covers(e, truth, "K_1", 1)
    assert covered >= 2


def test_K2_not_identifiable_from_point_sampled_torque(step_fits, nominal):
    """A 10 Hz sample of the ESC's torque misses the nine ticks between samples (0.2-1 N m of
    chatter against a loss torque K_2 Delta of 0.02 N m): K_2 is held, with a warning."""
    for fit in step_fits.values():
        for i in MAINS:
            e = fit.thrusters[i]
            assert "K_2" in e.held
            assert e.values["K_2"] == nominal.thrusters.K_2[i - 1]
        held = [w for w in fit.warnings if w.kind == "held"]
        assert {w.params[0] for w in held} == {"K_2[1]", "K_2[2]"}


def test_K2_recovered_with_interval_mean_current(step_runs, nominal, truth):
    """With the current averaged over each sample interval, K_2 of thruster 1 is within 15 %
    in every seed and inside its interval in most (tau's interval is too narrow, docs/fit.md)."""
    covered = 0
    for f in step_runs.values():
        fit = fit_thruster([mean_current(f)], nominal, thrusters=MAINS)
        e = fit.thrusters[1]
        assert "K_2" not in e.held
        assert abs(_err(e, truth, "K_2", 1)) < 0.15
        assert abs(_err(e, truth, "K_1", 1)) < 0.05
        assert abs(_err(e, truth, "tau", 1)) < 0.15
        covered += _covers(e, truth, "K_2", 1) and _covers(e, truth, "K_1", 1)
    assert covered >= 2


def test_K1_recovered_from_field_log(field_fit, truth, nominal):
    for i in MAINS:
        e = field_fit.thrusters[i]
        assert abs(_err(e, truth, "K_1", i)) < 0.05
        # it moved from the nominal value towards the truth
        true = truth.thrusters.K_1[i - 1]
        assert abs(e.values["K_1"] - true) < abs(nominal.thrusters.K_1[i - 1] - true)


def test_identifiability_warning_fires_on_cruise_log(field_fit):
    """In steady cruise C_n and the bollard loss lam0 only appear as C_n (1 - lam0 - lam1 |u|):
    a correlation warning names them; K_2 is held."""
    corr = [w for w in field_fit.warnings if w.kind == "correlation"]
    assert any({"C_n[1]", "lam0"} <= set(w.params) or {"C_n[2]", "lam0"} <= set(w.params)
               or {"lam0", "lam1"} <= set(w.params) for w in corr)
    assert any(w.kind == "held" and w.params[0].startswith("K_2") for w in field_fit.warnings)
    g = field_fit.groups["surge"]
    np.testing.assert_allclose(np.diag(g.correlation), 1.0)
    assert g.correlation.shape == (len(g.params), len(g.params))


def test_torque_from_the_motor_law_without_current(field_log, nominal, truth):
    """Without current, Q_m is the vehicle file's speed-loop law at the logged speed: it is
    exactly the ESC's torque, so the fit is the same."""
    log = field_log.drop(columns=[f"{p}_{i}" for p in ("I", "V", "Q_m") for i in range(1, 5)])
    fit = fit_thruster([log], nominal, thrusters=(1,))
    assert "motor law" in fit.groups["surge"].input
    assert abs(_err(fit.thrusters[1], truth, "K_1", 1)) < 0.05


def test_validate_scores_fitted_against_nominal(field_fit, field_log):
    val = validate(field_fit, [field_log])
    assert set(val) == {"fitted", "nominal", "improvement"}
    assert val["fitted"]["u"] < val["nominal"]["u"]
    assert val["fitted"]["u"] < 0.02


def test_fitted_vehicle_roundtrip(field_fit, tmp_path):
    from auvlog.vehicle import write_vehicle

    veh = field_fit.fitted_vehicle({"thruster_fit": {"note": "test"}})
    path = write_vehicle(veh, tmp_path / "fitted.toml")
    back = load_vehicle(path)
    assert back.thrusters.K_1[0] == pytest.approx(field_fit.thrusters[1].values["K_1"])
    assert back.loss_truth.lam1 == pytest.approx(field_fit.shared["lam1"])
    assert back.provenance["thruster_fit"]["note"] == "test"


def test_never_spinning_thruster_is_an_error(field_log, nominal):
    bad = field_log.copy()
    bad["n_1"] = 0.0
    with pytest.raises(FitError, match="never spins"):
        fit_thruster([bad], nominal, thrusters=(1,))


def test_runoff_is_an_error(field_log, nominal):
    bad = field_log.copy()
    bad["I_1"] = -bad["I_1"]  # current with the wrong sign convention
    bad["I_2"] = -bad["I_2"]
    with pytest.raises(FitError, match=r"ran off|non-physical"):
        fit_thruster([bad], nominal, thrusters=MAINS, fit=("K_1", "tau"))


def test_unknown_parameter_and_torque_source(field_log, nominal):
    with pytest.raises(FitError, match="cannot fit"):
        fit_thruster([field_log], nominal, fit=("K_9",))
    with pytest.raises(FitError, match="torque source"):
        fit_thruster([field_log], nominal, torque="pwm")


# ----------------------------------------------------------------------------- sample logs
@pytest.fixture(scope="module")
def sample_parquet(tmp_path_factory):
    from auvlog.ingest import ingest_to_parquet

    d = tmp_path_factory.mktemp("sample")
    logs = REPO / "sample_logs"
    ingest_to_parquet(logs / "field-test-1.csv", d / "ft1.parquet",
                      mapping=logs / "field-test-1.map.toml")
    ingest_to_parquet(logs / "field-test-2.mcap", d / "ft2.parquet",
                      mapping=logs / "field-test-2.map.toml")
    return d


@pytest.fixture(scope="module")
def sample_cli(sample_parquet):
    from typer.testing import CliRunner

    from auvlog_cli.app import app

    out = sample_parquet / "fitted.toml"
    res = CliRunner().invoke(app, [
        "fit", "thruster", str(sample_parquet / "ft1.parquet"),
        "--vehicle", str(REPO / "vehicles" / "auv-r.toml"),
        "--validate", str(sample_parquet / "ft2.parquet"),
        "--write-vehicle", str(out), "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout), out


def test_sample_logs_fit_recovers_main_thrusters(sample_cli):
    """Fit on field test 1, validate on field test 2 (docs/fit.md has the table)."""
    out, _ = sample_cli
    truth = json.loads((REPO / "sample_logs" / "truth.json").read_text())["constants"]
    t1, t2 = out["thrusters"]["1"], out["thrusters"]["2"]
    assert t1["K1"] == pytest.approx(truth["K_1"][0], rel=0.05)
    assert t1["tau"] == pytest.approx(truth["tau"][0], rel=0.15)
    assert t2["tau"] == pytest.approx(truth["tau"][1], rel=0.15)
    for i, t in ((0, t1), (1, t2)):
        assert t["C_n"] == pytest.approx(truth["C_n"][i], rel=0.03)
        assert t["K2_held"]
    assert out["shared"]["lam1"] == pytest.approx(truth["lam1"], rel=0.15)
    # the verticals chatter about zero: flagged, not trusted
    flagged = {w["params"][0] for w in out["warnings"] if w["kind"] == "prediction"}
    assert {"n_3", "n_4"} <= flagged
    val = out["validation"]
    assert val["fitted"]["u"] < val["nominal"]["u"]


def test_sample_logs_fitted_vehicle_file(sample_cli):
    _, path = sample_cli
    veh = load_vehicle(path)
    prov = veh.provenance["thruster_fit"]
    assert len(prov["source_sha256"][0]) == 64
    assert veh.thrusters.tau[0] != load_vehicle().thrusters.tau[0]
    # the flagged verticals keep the vehicle file's constants
    nominal = load_vehicle().thrusters
    assert veh.thrusters.K_1[2:] == nominal.K_1[2:] and veh.thrusters.C_n[2:] == nominal.C_n[2:]
    assert len(prov["not_written"]) == 2
    r = simulate(SCENARIOS / "field-test-1.toml", vehicle=path, duration_s=5)
    assert len(r.frame) > 0
