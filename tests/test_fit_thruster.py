"""Thruster fit (issue 5, items 2, 5, 7): truth recovery on simulator logs, warnings, bad input."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import SCENARIOS

from auvlog.errors import FitError
from auvlog.fit.thruster import fit_thruster, validate
from auvlog.sim import SimResult, simulate
from auvlog.vehicle import load_vehicle

STEPS_TOML = """
name = "thruster-id-steps"
description = "surge steps 0.3 <-> 1.5 m/s every 40 s, constant heading, 2 m depth"
duration_s = 600.0
[uncertainty]
enabled = true
[setpoints.u_d]
steps = [{steps}]
[setpoints.psi_d]
value = 0.0
[setpoints.z_d]
value = 2.0
[setpoints.theta_d]
value = 0.0
[noise]
seed = 1
std = {{ u = 0.01, w = 0.005, q = 0.002, r = 0.002, z = 0.02, theta = 0.002, psi = 0.003, n = 0.02 }}
"""


def decimate(frame: pd.DataFrame, factor: int = 10) -> pd.DataFrame:
    """A 10 Hz log of a 100 Hz run: states point-sampled, commanded thrust averaged per sample."""
    out = frame.iloc[::factor].reset_index(drop=True)
    N = len(out)
    for i in range(1, 5):
        x = frame[f"T_pd_{i}"].to_numpy()
        x = np.concatenate([x, np.repeat(x[-1:], factor)])[: N * factor]
        out[f"T_pd_{i}"] = x.reshape(N, factor).mean(axis=1)
    return out


@pytest.fixture(scope="module")
def nominal():
    return load_vehicle()


@pytest.fixture(scope="module")
def truth(nominal):
    t = nominal.thrusters
    return nominal.with_values(thrusters={
        "K_1": tuple(1.2 * x for x in t.K_1),
        "K_2": tuple(1.5 * x for x in t.K_2),
        "tau": tuple(0.75 * x for x in t.tau),
    })


@pytest.fixture(scope="module")
def field_log(truth):
    r = simulate(SCENARIOS / "field-test-1.toml", vehicle=truth, uncertainty=True,
                 duration_s=600, noise=True, seed=1)
    return decimate(r.frame)


@pytest.fixture(scope="module")
def field_fit(field_log, nominal):
    return fit_thruster([field_log], nominal, thrusters=(1, 2))


@pytest.fixture(scope="module")
def steps_log(truth, tmp_path_factory):
    steps = ", ".join(f"[{40.0 * k}, {0.3 if k % 2 == 0 else 1.5}]" for k in range(15))
    path = tmp_path_factory.mktemp("sc") / "steps.toml"
    path.write_text(STEPS_TOML.format(steps=steps))
    r = simulate(path, vehicle=truth, uncertainty=True, duration_s=600, noise=True, seed=1)
    return decimate(r.frame)


def test_K1_recovered_from_field_log(field_fit, truth):
    e = field_fit.thrusters[1]
    true = truth.thrusters.K_1[0]
    assert abs(e.values["K_1"] / true - 1) < 0.05
    lo, hi = e.ci95["K_1"]
    assert lo <= true <= hi
    # it moved away from the nominal value (0.03) towards the truth (0.036)
    assert abs(e.values["K_1"] - true) < 0.2 * abs(e.vehicle_values["K_1"] - true)


def test_identifiability_warning_fires_on_cruise_log(field_fit):
    """In steady cruise the loss torque K_2 Delta is ~0.01 N m: a warning names K_2."""
    msgs = [w for w in field_fit.warnings if w.kind in ("correlation", "interval", "condition")]
    assert any(any(p.startswith("K_2") for p in w.params) for w in msgs)
    corr = field_fit.groups["surge"].correlation
    assert corr.shape == (6, 6)
    np.testing.assert_allclose(np.diag(corr), 1.0)


def test_loss_constants_recovered_from_speed_steps(steps_log, nominal, truth):
    """Large surge steps make K_2 and tau visible (thruster 1; see docs/fit.md)."""
    fit = fit_thruster([steps_log], nominal, thrusters=(1, 2))
    e = fit.thrusters[1]
    assert abs(e.values["K_1"] / truth.thrusters.K_1[0] - 1) < 0.05
    assert abs(e.values["K_2"] / truth.thrusters.K_2[0] - 1) < 0.15
    assert abs(e.values["tau"] / truth.thrusters.tau[0] - 1) < 0.15


def test_validate_scores_fitted_against_nominal(field_fit, field_log):
    val = validate(field_fit, [field_log])
    assert set(val) == {"fitted", "nominal", "improvement"}
    assert val["fitted"]["n_1"] <= val["nominal"]["n_1"]
    assert val["fitted"]["u"] < 0.05


def test_fitted_vehicle_roundtrip(field_fit, tmp_path):
    from auvlog.vehicle import write_vehicle

    veh = field_fit.fitted_vehicle({"thruster_fit": {"note": "test"}})
    path = write_vehicle(veh, tmp_path / "fitted.toml")
    back = load_vehicle(path)
    assert back.thrusters.K_1[0] == pytest.approx(field_fit.thrusters[1].values["K_1"])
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
        fit_thruster([bad], nominal, thrusters=(1, 2))


def test_unknown_parameter(field_log, nominal):
    with pytest.raises(FitError, match="cannot fit"):
        fit_thruster([field_log], nominal, fit=("K_9",))


def test_cli_json(field_log, tmp_path):
    from typer.testing import CliRunner

    from auvlog_cli.app import app

    log = tmp_path / "log.parquet"
    SimResult(field_log, {}).write(log)
    res = CliRunner().invoke(app, ["fit", "thruster", str(log), "--vehicle",
                                   str(SCENARIOS.parent / "vehicles" / "auv-r.toml"),
                                   "--thruster", "1", "--json",
                                   "--write-vehicle", str(tmp_path / "v.toml")])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    t1 = out["thrusters"]["1"]
    assert {"K1", "K2", "tau", "K1_ci95", "K2_ci95", "tau_ci95"} <= set(t1)
    assert "validation" in out
    prov = load_vehicle(tmp_path / "v.toml").provenance["thruster_fit"]
    assert len(prov["source_sha256"][0]) == 64
