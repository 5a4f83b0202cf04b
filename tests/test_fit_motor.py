"""DC-motor map V = R_a I + K_e 2 pi n (issue 5, item 4)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from auvlog.errors import FitError, MissingChannelError
from auvlog.fit.motor import fit_motor, motor_torque_channel


def synthetic(R_a=0.8, K_e=0.45, seed=0, N=2000):
    rng = np.random.default_rng(seed)
    n = rng.uniform(-5, 5, N)
    current = rng.uniform(-10, 10, N)
    V = R_a * current + K_e * 2 * np.pi * n + 0.05 * rng.standard_normal(N)
    return pd.DataFrame({"V_1": V, "I_1": current, "n_1": n})


def test_recovers_constants_with_ci():
    hits = 0
    for seed in range(20):
        f = fit_motor(synthetic(seed=seed), 1, method="ls")
        assert f.R_a == pytest.approx(0.8, rel=0.01)
        assert f.K_e == pytest.approx(0.45, rel=0.01)
        hits += f.R_a_ci95[0] <= 0.8 <= f.R_a_ci95[1]
    assert hits >= 16


def test_on_simulator_log():
    from conftest import SCENARIOS

    from auvlog.sim import simulate

    r = simulate(SCENARIOS / "field-test-1.toml", duration_s=60, noise=True, seed=3)
    f = fit_motor(r.frame.iloc[::10], 1)
    assert f.R_a == pytest.approx(1.0, rel=0.02)
    assert f.K_e == pytest.approx(0.5, rel=0.02)
    Q, how = motor_torque_channel(r.frame, 1, f.R_a, f.K_e)
    assert how == "current"
    np.testing.assert_allclose(Q, f.K_t * r.frame["I_1"])


def test_voltage_only_torque():
    df = synthetic().drop(columns="I_1")
    Q, how = motor_torque_channel(df, 1, 0.8, 0.45)
    assert how == "voltage"
    ref = synthetic()
    np.testing.assert_allclose(Q, 0.45 * ref["I_1"], atol=0.2)


def test_collinear_is_an_error():
    n = np.linspace(0, 5, 100)
    df = pd.DataFrame({"V_1": 3 * n, "I_1": 2 * n, "n_1": n})
    with pytest.raises(FitError, match="collinear"):
        fit_motor(df, 1, method="ls")


def test_never_spins_and_missing():
    df = pd.DataFrame({"V_1": np.ones(50), "I_1": np.ones(50), "n_1": np.zeros(50)})
    with pytest.raises(FitError, match="never spins"):
        fit_motor(df, 1, method="ls")
    with pytest.raises(MissingChannelError):
        fit_motor(df.drop(columns="V_1"), 1, method="ls")
    with pytest.raises(MissingChannelError):
        fit_motor(df, 1)  # instrumental variables need the time channel t
    with pytest.raises(FitError, match="unknown method"):
        fit_motor(df, 1, method="svd")


@pytest.fixture(scope="module")
def sample_log():
    from conftest import REPO

    from auvlog.ingest import ingest

    logs = REPO / "sample_logs"
    return ingest(logs / "field-test-1.csv", mapping=logs / "field-test-1.map.toml").frame


def test_on_sample_log_instrumental_variables(sample_log):
    """sample_logs/field-test-1 (true R_a = 1 ohm, K_e = 0.5 V s/rad): instrumental variables
    within 2 % with the truth inside the interval for the mains; least squares is biased by
    the speed noise the ESC's speed loop put into the current (outside its interval)."""
    for i in (1, 2):
        iv = fit_motor(sample_log, i)
        assert iv.R_a == pytest.approx(1.0, rel=0.02)
        assert iv.K_e == pytest.approx(0.5, rel=0.02)
        assert iv.R_a_ci95[0] <= 1.0 <= iv.R_a_ci95[1]
        assert iv.K_e_ci95[0] <= 0.5 <= iv.K_e_ci95[1]
    ls = fit_motor(sample_log, 1, method="ls")
    assert not ls.R_a_ci95[0] <= 1.0 <= ls.R_a_ci95[1]
    assert abs(ls.R_a - 1.0) > abs(fit_motor(sample_log, 1).R_a - 1.0)


# ----------------------------------------------------------------------------- fit motor
def _tank_csv(tmp_path, seed=11):
    from auvlog.harness import draw, tank_series
    from auvlog.synth_writers import write_tank_csv

    d = draw(seed)
    return d, write_tank_csv(tank_series(d, hold_s=4.0), tmp_path / "tank.csv")[0]


def test_cli_fit_motor_from_a_tank_series_writes_the_motor_map(tmp_path):
    import json

    from typer.testing import CliRunner

    from auvlog.vehicle import load_vehicle
    from auvlog_cli.app import app

    d, path = _tank_csv(tmp_path)
    out = tmp_path / "v.toml"
    res = CliRunner().invoke(app, ["fit", "motor", str(path), "--json", "--write-vehicle",
                                   str(out)])
    assert res.exit_code == 0, res.output
    fits = json.loads(res.stdout)["thrusters"]
    truth = d.plant.motor
    for k, f in fits.items():
        i = int(k) - 1
        assert f["R_a"] == pytest.approx(truth.R_a_ohm[i], rel=0.01)
        assert f["K_e"] == pytest.approx(truth.K_e_Vs_rad[i], rel=0.01)
    v = load_vehicle(out)
    assert v.motor.K_e_Vs_rad == pytest.approx(tuple(fits[str(i)]["K_e"] for i in range(1, 5)))
    assert "motor_map" in v.provenance


def test_cli_fit_motor_without_current_is_one_line(tmp_path):
    from typer.testing import CliRunner

    from auvlog_cli.app import app

    p = tmp_path / "t.csv"
    pd.DataFrame({"thruster": 1, "rpm": [60.0, 120.0, 180.0], "thrust": [1.0, 4.0, 9.0]}).to_csv(
        p, index=False)
    out = tmp_path / "v.toml"
    res = CliRunner().invoke(app, ["fit", "motor", str(p), "--write-vehicle", str(out)])
    assert res.exit_code == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "voltage and current" in res.stderr
    assert not out.exists()
