"""Closed-loop simulation: trim, compiled == plain, the paper's qualitative claims."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, SCENARIOS

from auvlog.metrics import gap_threshold_s, itae, itae_over_finite, itae_table, tracking_errors
from auvlog.sim import simulate
from auvlog.sim.scenario import scenario_from_dict

EQ53 = SCENARIOS / "paper-eq53.toml"


def test_itae_of_known_signals():
    t = np.linspace(0.0, 10.0, 100001)
    assert itae(t, np.ones_like(t)) == pytest.approx(50.0, rel=1e-9)  # int t dt = T^2 / 2
    assert itae(t, -t) == pytest.approx(1000.0 / 3.0, rel=1e-6)  # int t^2 dt = T^3 / 3
    assert itae(t + 5.0, np.ones_like(t)) == pytest.approx(50.0, rel=1e-9)  # time from t[0]
    full = itae_over_finite(t, np.ones_like(t))
    assert full.complete and full.coverage == 1.0 and full.value == pytest.approx(50.0)


def test_itae_of_a_signal_with_nan_is_nan_with_its_coverage():
    """A gap (or a diverged run) makes eq. (54) NaN, never smaller; over the finite part the
    integral is 50 - int_4^6 t dt = 40 and covers 8 s of the 10 s."""
    t = np.linspace(0.0, 10.0, 100001)
    gap = np.ones_like(t)
    gap[(t > 4.0) & (t < 6.0)] = np.nan
    assert np.isnan(itae(t, gap))
    part = itae_over_finite(t, gap)
    assert part.value == pytest.approx(40.0, rel=1e-3)
    assert part.coverage == pytest.approx(0.8, abs=1e-3)
    assert not part.complete
    one = np.ones_like(t)
    one[-1] = np.inf
    assert np.isnan(itae(t, one))
    assert np.isnan(itae(t[:1], one[:1]))
    assert np.isnan(itae_over_finite(t, np.full_like(t, np.nan)).value)
    # rows missing (a gap in the time base) are not bridged when max_step_s says so
    rows = ~((t > 4.0) & (t < 6.0))
    bridged = itae_over_finite(t[rows], np.ones(rows.sum()))
    assert bridged.complete and bridged.value == pytest.approx(50.0, rel=1e-3)
    cut = itae_over_finite(t[rows], np.ones(rows.sum()), max_step_s=gap_threshold_s(t[rows]))
    assert cut.value == pytest.approx(40.0, rel=1e-3) and cut.coverage == pytest.approx(0.8, abs=1e-3)


def test_trim_thrust_balances_drag():
    """At constant speed with no uncertainty, F_1 + F_2 = -X_uu u^2 (eq. 4, v = w = q = r = 0)."""
    sc = scenario_from_dict({"duration_s": 200.0, "setpoints": {"u_d": {"value": 0.8}},
                             "uncertainty": {"enabled": False}})
    f = simulate(sc, "smc").frame.iloc[-1]
    assert f["u"] == pytest.approx(0.8, abs=1e-4)
    assert f["F_1"] + f["F_2"] == pytest.approx(6.44 * 0.8**2, rel=1e-3)
    assert abs(f["d_true_1"]) < 1e-3


@pytest.fixture(scope="module")
def eq53():
    runs = {}
    for name, (c, unc) in {"nominal": ("smc", False), "smc": ("smc", True),
                           "dob": ("smc-dob", True)}.items():
        runs[name] = simulate(EQ53, c, uncertainty=unc).frame
    return runs


def test_dual_observer_beats_plain_smc_under_uncertainty(eq53):
    smc, dob = itae_table(eq53["smc"]), itae_table(eq53["dob"])
    for ch in ("psi", "theta", "z"):
        assert dob[ch] < 0.5 * smc[ch], ch


def test_plain_smc_shows_section2_symptoms(eq53):
    """Under uncertainty plain SMC keeps a yaw error of degrees; without, it tracks."""
    last = eq53["smc"]["t"] > 500
    e_unc = np.degrees(np.abs(tracking_errors(eq53["smc"][last])["psi"])).mean()
    e_nom = np.degrees(np.abs(tracking_errors(eq53["nominal"][last])["psi"])).mean()
    assert e_unc > 1.0
    assert e_nom < 0.1


def test_td_observer_converges_to_true_disturbance(eq53):
    f = eq53["dob"][eq53["dob"]["t"] > 400]
    for j in (1, 3, 4, 5):
        err = (f[f"d_hat_{j}"] - f[f"d_true_{j}"]).abs().mean()
        assert err < 0.05 * max(0.02, f[f"d_true_{j}"].abs().mean()) + 0.01, j


def test_field_test_2_turns_the_short_way():
    """150 deg -> -100 deg is a 110 deg turn through 180 deg, not 250 deg through 0."""
    f = simulate(SCENARIOS / "field-test-2.toml", "smc-dob", duration_s=399.0).frame
    seg = f[f["t"] > 200]
    assert np.degrees(np.abs(seg["psi"])).min() > 95.0
    assert abs(np.degrees(seg["psi"].iloc[-1]) + 100.0) < 3.0


def test_compiled_and_plain_step_agree():
    """The numba kernel and the same code run as plain Python (NUMBA_DISABLE_JIT=1)."""
    code = (
        "import json, sys; from auvlog.sim import simulate;"
        f"f = simulate(r'{EQ53}', 'smc-dob', duration_s=2.0, noise=True).frame;"
        "json.dump(f.to_numpy().tolist(), sys.stdout)"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    plain = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           check=True, cwd=REPO)
    compiled = simulate(EQ53, "smc-dob", duration_s=2.0, noise=True).frame.to_numpy()
    np.testing.assert_allclose(np.array(json.loads(plain.stdout)), compiled, rtol=1e-12, atol=1e-12)


def test_noise_is_seeded():
    a = simulate(EQ53, "smc", duration_s=5.0, noise=True, seed=7).frame
    b = simulate(EQ53, "smc", duration_s=5.0, noise=True, seed=7).frame
    c = simulate(EQ53, "smc", duration_s=5.0, noise=True, seed=8).frame
    assert a.equals(b)
    assert not a.equals(c)


def test_plant_vehicle_differs_from_the_controllers(vehicle):
    """A plant whose C_n is 10 % low: the ESC (nominal constants) spins the shaft to the
    nominal speed, so 0.9 of each command is delivered and the controller's integral asks
    for 1/0.9 of the drag."""
    plant = vehicle.with_values(thrusters={"C_n": tuple(0.9 * c for c in vehicle.thrusters.C_n)})
    sc = scenario_from_dict({"duration_s": 300.0, "setpoints": {"u_d": {"value": 0.8}},
                             "uncertainty": {"enabled": False}})
    f = simulate(sc, "smc", vehicle=vehicle, plant=plant).frame.iloc[-1]
    drag = 6.44 * 0.8**2
    assert f["u"] == pytest.approx(0.8, abs=1e-3)
    assert f["F_1"] + f["F_2"] == pytest.approx(drag, rel=1e-3)
    assert f["T_pd_1"] + f["T_pd_2"] == pytest.approx(drag / 0.9, rel=2e-3)


def test_loss_compensation_guard_prevents_runaway(vehicle):
    """On a vehicle whose K_1 is off, the gain observer reads the extra shaft torque as loss
    (by K_1 / K_2, about 4 N per 1 % of K_1 n^2); an estimate that grows with the command it
    corrects runs away unless the compensation is bounded (max_loss_fraction)."""
    import dataclasses

    from auvlog.sim.scenario import load_scenario
    from auvlog.synth import true_vehicle

    sc = dataclasses.replace(load_scenario(SCENARIOS / "field-test-1.toml"), saturation=False)
    plant = true_vehicle(vehicle)
    unguarded = dataclasses.replace(vehicle, observers=dataclasses.replace(
        vehicle.observers, gain=dataclasses.replace(vehicle.observers.gain, max_loss_fraction=1e9)))
    guarded = simulate(sc, "smc-dob", vehicle=vehicle, plant=plant, duration_s=450.0).frame
    runaway = simulate(sc, "smc-dob", vehicle=unguarded, plant=plant, duration_s=450.0).frame
    assert guarded["u"].abs().max() < 1.6
    assert not (runaway["u"].abs() < 2.0).all()  # beyond 2 m/s before the run stops


def test_a_run_that_loses_control_stops_and_says_when():
    """Table 2's l = 0.2 m pitches plain SMC past 80 deg in the first seconds: the compiled
    loop stops at the first tick beyond the bounds and the frame ends before it."""
    from auvlog.sim.closed_loop import BOUNDS

    run = simulate(SCENARIOS / "table2-stress.toml", "smc", duration_s=10.0)
    lost = run.metadata["lost_control_at_s"]
    assert lost is not None and 1.0 < lost < 5.0
    assert "theta" in run.metadata["lost_control"]
    f = run.frame
    assert f["t"].iloc[-1] == pytest.approx(lost - 0.01)
    assert np.isfinite(f.to_numpy()).all()
    assert (f["theta"].abs() <= BOUNDS["theta"]).all()
    assert f["theta"].abs().max() > np.radians(70.0)  # it was on its way out
    ok = simulate(EQ53, "smc", duration_s=10.0)
    assert ok.metadata["lost_control_at_s"] is None and len(ok.frame) == 1001


def test_initial_state_beyond_the_bounds_is_refused():
    from auvlog.errors import ScenarioError

    sc = scenario_from_dict({"duration_s": 1.0, "initial": {"theta": 1.5}})
    with pytest.raises(ScenarioError, match="initial"):
        simulate(sc, "smc")


def test_reverse_trim_thrust_balances_drag():
    """Backing at u = -0.8 m/s the drag X_uu u|u| = +4.12 N pushes forward; the thrusters
    balance it with F_1 + F_2 = -4.12 N (with X_uu u^2 they would have to pull forward)."""
    sc = scenario_from_dict({"duration_s": 200.0, "setpoints": {"u_d": {"value": -0.8}},
                             "uncertainty": {"enabled": False}})
    f = simulate(sc, "smc").frame.iloc[-1]
    assert f["u"] == pytest.approx(-0.8, abs=1e-3)
    assert f["F_1"] + f["F_2"] == pytest.approx(-6.44 * 0.8**2, rel=1e-3)
