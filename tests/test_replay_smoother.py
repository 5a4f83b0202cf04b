"""The offline loss smoother (auvlog/observers/smoother/, docs/replay.md section 2).

Simulator logs with seeds not used while developing (development: harness seeds 0-15 at
200 s and simulator seeds 1, 4101-4303); every accuracy bound is checked against the zero
estimate and the truth's own size, and every band against the truth (coverage), so that a
smoother which estimates nothing, or says "trusted" about a wrong number, fails.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from auvlog.harness import Ranges, draw, run_draw
from auvlog.observers.inputs import LogSource, check_inputs, loss_truth
from auvlog.observers.smoother import (
    NX,
    SmootherNoise,
    SmootherPrior,
    _forward,
    _make_grid,
    _Model,
    allocation_prior,
    noise_floor,
    rts_backward,
    smooth,
)
from auvlog.observers.smoother.noise import EDGE_STEPS
from auvlog.replay import replay
from auvlog.sim import simulate
from auvlog.vehicle import load_vehicle

T4 = (1, 2, 3, 4)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="module")
def ft(vehicle):
    """Fresh noisy runs of both field tests (200 s), the gain observers and the smoother."""
    out = {}
    for sc, seed in (("field-test-1", 5103), ("field-test-2", 5207)):
        log = simulate(f"scenarios/{sc}.toml", duration_s=200.0, noise=True, seed=seed).frame
        out[sc] = (log, replay(log, vehicle, only="gain", smoother=True))
    return out


def _scores(log: pd.DataFrame, sm, vehicle, skip_s: float = 10.0) -> list[dict[str, float]]:
    """Per thruster: RMSE, truth rms, 2-sigma coverage, verdict (rows after ``skip_s``)."""
    t = log["t"].to_numpy(dtype=float)
    ok = t > t[0] + skip_s
    out = []
    for i in T4:
        truth, _ = loss_truth(log, vehicle, i)
        est = sm.frame[f"loss_smooth_{i}"].to_numpy()
        std = sm.frame[f"loss_smooth_std_{i}"].to_numpy()
        m = ok & np.isfinite(truth)
        e = est[m] - truth[m]
        out.append({"rmse": float(np.sqrt(np.mean(e**2))),
                    "rms": float(np.sqrt(np.mean(truth[m] ** 2))),
                    "cover": float(np.mean(np.abs(e) <= 2.0 * std[m])),
                    "n": int(m.sum()), "trusted": sm.observability.trusted[i - 1]})
    return out


NEGLIGIBLE_N = 0.02
"""Losses whose rms is below this (N) are left out of the pooled coverage: an estimate of
0.013 N against a 0.014 N error is right for any purpose, whatever its band says."""


def _honest(scores: list[dict[str, float]]) -> None:
    """No thruster trusted with an error above the truth's size; trusted bands cover >= 80 %;
    all bands together cover >= 80 % of the rows (losses above NEGLIGIBLE_N)."""
    for i, s in enumerate(scores, 1):
        if s["trusted"]:
            assert s["rmse"] <= s["rms"], (i, s)
            assert s["cover"] >= 0.8, (i, s)
    real = [s for s in scores if s["rms"] >= NEGLIGIBLE_N]
    pooled = sum(s["cover"] * s["n"] for s in real) / max(1, sum(s["n"] for s in real))
    assert pooled >= 0.8, scores


# ----------------------------------------------------------------------------- accuracy
def test_smoother_beats_the_gain_observer_and_no_loss(ft, vehicle):
    """On the file's own vehicle (the deficit then is the loss): every thruster at most 0.5 x
    the designed gain observer's RMSE; at 1 m/s (field test 1, losses 0.1-0.8 N) the large
    main loss is trusted and at most 0.5 x its rms (a zero estimate scores 1.0); nothing is
    trusted that is wrong by more than its size, and the bands cover the truth. Measured at
    writing: smoother 0.02-0.1 N, gain observer ~0.4 N."""
    for sc, (log, res) in ft.items():
        sc_ = _scores(log, res.smoother, vehicle)
        for i in T4:
            assert res.rmse[f"loss_smooth_{i}"] <= 0.5 * res.rmse[f"loss_hat_{i}"], (sc, i)
        _honest(sc_)
    log1, res1 = ft["field-test-1"]
    s1 = _scores(log1, res1.smoother, vehicle)[0]
    assert s1["trusted"] and s1["rmse"] <= 0.5 * s1["rms"], s1


def test_smoother_tracks_a_torque_limited_spin_up(vehicle):
    """An ESC torque limit (8 N m) binds at spin-up and at the dive (a dive start asks ~28 N m
    at n = 0). The saturated law (zero slope while clipped) keeps the modelled shaft on the
    measured one and the loss at its size: no kN (before: the clipped law at n = 0 held the
    shaft at half the measured speed). Also with the limit left out of the file, the torque
    bias and the likelihood's torque noise keep it bounded."""
    v8 = vehicle.with_values(thrusters={"torque_limit_Nm": (8.0,) * 4})
    log = simulate("scenarios/field-test-1.toml", duration_s=90.0, noise=True, seed=5311,
                   vehicle=v8).frame
    q = log[[f"Q_m_{i}" for i in T4]].abs().to_numpy()
    assert (q >= 7.999).sum() > 20  # the limit binds
    for veh in (v8, vehicle):
        sm = smooth(log, veh)
        for i in T4:
            dn = sm.frame[f"n_smooth_{i}"].to_numpy() - log[f"n_{i}"].to_numpy()
            assert np.sqrt(np.mean(dn**2)) < 3 * 0.02  # rpm noise 0.02 rev/s
            assert np.max(np.abs(sm.frame[f"loss_smooth_{i}"])) < 3.0
        _honest(_scores(log, sm, veh))


def test_misaligned_plant(vehicle):
    """The plant's misalignment differs from the file's by 3 deg and 3 cm on every angle and
    offset; the smoother estimates the allocation error it can see and carries the rest in
    its bands (the move against the file's allocation is part of the band)."""
    rng = np.random.default_rng(5)
    mis = vehicle.misalignment
    plant = vehicle.with_values(misalignment={
        "gamma_rad": tuple(g + math.radians(3.0) * s for g, s in
                           zip(mis.gamma_rad, rng.choice([-1, 1], 8), strict=True)),
        "l_m": tuple(v + 0.03 * s for v, s in zip(mis.l_m, rng.choice([-1, 1], 12),
                                                    strict=True))})
    log = simulate("scenarios/field-test-1.toml", duration_s=150.0, noise=True, seed=5421,
                   plant=plant).frame
    sm = smooth(log, vehicle)
    sc = _scores(log, sm, vehicle)
    _honest(sc)
    assert all(s["rmse"] < s["rms"] + 0.3 for s in sc), sc  # bounded, no drift to newtons


def test_mains_heave_pitch_leak_is_estimated(vehicle, monkeypatch):
    """The mains tilted 3 deg up and down off the file's (gamma_3, gamma_4 of eq. 7): their
    near-constant thrust at 1 m/s puts a heave force and a pitch moment on the vehicle that
    the file does not have. The mains' columns of the heave and pitch rows of dH come out
    near the plant's, and the verticals' errors are below those with the whole rows held
    (the model before, where their loss took the offset)."""
    from auvlog.model.allocation import misaligned_allocation_matrix
    from auvlog.observers.smoother import pipeline

    mis = vehicle.misalignment
    g = list(mis.gamma_rad)
    g[2] += math.radians(3.0)
    g[3] -= math.radians(3.0)
    plant = vehicle.with_values(misalignment={"gamma_rad": tuple(g)})
    log = simulate("scenarios/field-test-1.toml", duration_s=150.0, noise=True, seed=5433,
                   plant=plant).frame
    sm = smooth(log, vehicle)
    dH = (misaligned_allocation_matrix(plant.geometry, plant.misalignment)
          - misaligned_allocation_matrix(vehicle.geometry, mis))
    for name, (row, col) in {"dH_Z1": (2, 0), "dH_Z2": (2, 1), "dH_M1": (3, 0),
                             "dH_M2": (3, 1)}.items():
        est, sd = sm.parameters[name]
        assert abs(est - dH[row, col]) <= max(3 * sd, 0.2 * abs(dH[row, col])), (name, est,
                                                                                 dH[row, col])
    sc = _scores(log, sm, vehicle)
    _honest(sc)
    main = pipeline._main
    monkeypatch.setattr(pipeline, "_main", lambda md, held=None: main(md, list(range(4, 12))))
    sc_held = _scores(log, smooth(log, vehicle), vehicle)
    for i in (2, 3):
        assert sc[i]["rmse"] < sc_held[i]["rmse"], (i, sc[i], sc_held[i])


@pytest.mark.parametrize("seed", [3001, 3002])
def test_harness_draws(tmp_path, seed):
    """Fresh harness draws (vehicle constants +-30 %, misalignment, ESC torque limit, 5-20 Hz
    CSV/MCAP logger), 200 s: the loss estimand is the deficit against the file's C_n, scored
    against C_n n_true|n_true| - F_i. The smoother beats the gain observer by 2x everywhere
    and is honest about what it cannot identify."""
    log = run_draw(draw(seed, Ranges(duration_s=200.0)), tmp_path)
    frame = log.frame.copy()
    t = frame["t"].to_numpy(dtype=float)
    for c in ("loss_true", "F", "n_true"):
        for i in T4:
            frame[f"{c}_{i}"] = log.truth_at(t, f"{c}_{i}")
    res = replay(frame, log.draw.known, only="gain", smoother=True)
    assert res.settings["loss_truth"].startswith("deficit")
    for i in T4:
        assert res.rmse[f"loss_smooth_{i}"] <= 0.5 * res.rmse[f"loss_hat_{i}"], i
    _honest(_scores(frame, res.smoother, log.draw.known))


# ----------------------------------------------------------------------------- verdict
def test_shaft_alone_cannot_see_the_loss(ft, vehicle):
    """From n_i alone (K_2 = 0.0073 N m/N, against the torque bias the shaft model needs)
    the loss posterior stays at the prior and nothing is trusted; the vehicle channel
    narrows it."""
    log, _ = ft["field-test-1"]
    short = log[log["t"] < 100.0]
    shaft = smooth(short, vehicle, use=("n_1", "n_2", "n_3", "n_4"))
    both = smooth(short, vehicle)
    assert not any(shaft.observability.trusted)
    assert any("barely narrow the prior" in w for w in shaft.warnings)
    for i in range(4):
        assert (shaft.observability.posterior_std_N[i]
                > 1.5 * both.observability.posterior_std_N[i]), i


def test_prior_conflict_is_untrusted(vehicle):
    """Main 1 is 25 % weaker than the file (a deficit of ~3 N): with the default 0.2 prior of
    c_i it is resolved, trusted, and within half the deficit's rms; under a 0.02 prior the
    data pull c_1 many prior std from the file, a prior-data conflict: the second pass
    (instantaneous reading, own-axis entries held) keeps c_1's prior, so the conflict
    stays, and both mains (which share the channels that split their thrust) are not
    identified and report the prior, 0, with a band that covers the deficit."""
    cn = list(vehicle.thrusters.C_n)
    cn[0] *= 0.75
    log = simulate("scenarios/field-test-1.toml", duration_s=90.0, noise=True, seed=5601,
                   plant=vehicle.with_values(thrusters={"C_n": tuple(cn)})).frame
    ok = (log["t"] > 10.0).to_numpy()
    n1 = log["n_1"].to_numpy()
    deficit = (vehicle.thrusters.C_n[0] * n1 * np.abs(n1) - log["F_1"].to_numpy())[ok]
    sm = smooth(log, vehicle)
    assert sm.observability.trusted[0] and not sm.settings["second_pass"]
    err = sm.frame["loss_smooth_1"].to_numpy()[ok] - deficit
    assert np.sqrt(np.mean(err**2)) <= 0.5 * np.sqrt(np.mean(deficit**2))
    sm = smooth(log, vehicle, prior=SmootherPrior(thrust_scale=0.02))
    o = sm.observability
    assert "mains" in sm.settings["second_pass"]["groups"]
    assert not o.trusted[0] and not o.trusted[1] and o.reports_prior[0] and o.reports_prior[1]
    assert all(any("c_1 lies" in r for r in o.reasons[i]) for i in (0, 1))
    assert (sm.frame["loss_smooth_1"] == 0.0).all()
    # its band covers the deficit C_n,file n|n| - F_1 (F_smooth_1 is C_n,file n|n| here)
    deficit = (sm.frame["F_smooth_1"] - log["F_1"]).to_numpy()[ok]
    assert np.mean(np.abs(deficit) <= 2.0 * sm.frame["loss_smooth_std_1"].to_numpy()[ok]) >= 0.8


def test_grid_edge_is_extended(ft, vehicle):
    """An optimum on a grid's top extends the grid (at its last ratio, up to EDGE_STEPS
    values): a loss-noise grid that stops at 1e-6 N^2/s finds field test 1's 1e-2 and
    1e-4 N^2/s inside, no edge; one of ratio 2 from 1e-8 still ends on its edge."""
    log, _ = ft["field-test-1"]
    short = log[log["t"] < 100.0]
    sm = smooth(short, vehicle, q_loss_grid=(1e-8, 1e-6), scale_grid=None)
    ll = sm.log_likelihood["q_loss_mains"]
    assert len(ll) == 2 + EDGE_STEPS and max(ll, key=ll.get) == pytest.approx(1e-2)
    assert not any(sm.observability.ml_edge)
    assert all(1e-6 < q < 1.0 for q in sm.noise.q_loss)
    sm = smooth(short, vehicle, q_loss_grid=(1e-8, 2e-8), scale_grid=None)
    assert max(sm.log_likelihood["q_loss_mains"]) == pytest.approx(2e-8 * 2**EDGE_STEPS)
    assert all(sm.observability.ml_edge)


def test_grid_edge_is_untrusted_and_widened(ft, vehicle):
    """A likelihood optimum on the top edge of its grid extended (here a loss-noise grid of
    ratio 2 from 1e-8 N^2/s) means the noise model does not fit: untrusted, band x 2."""
    log, _ = ft["field-test-1"]
    short = log[log["t"] < 100.0]
    sm = smooth(short, vehicle, q_loss_grid=(1e-8, 2e-8), scale_grid=None)
    o = sm.observability
    assert all(o.ml_edge) and not any(o.trusted)
    assert all(f >= 2.0 for f in o.band_inflation)
    assert all(any("edge" in r for r in rs) for rs in o.reasons)
    # the prior is reported only where the data do not resolve the estimate from zero;
    # elsewhere the data's estimate, with a band that covers it and zero
    for i in T4:
        est = sm.frame[f"loss_smooth_{i}"].to_numpy()
        unresolved = any("not resolved" in r for r in o.reasons[i - 1])
        assert o.reports_prior[i - 1] == unresolved
        assert (est == 0.0).all() == unresolved
        assert (sm.frame[f"loss_smooth_std_{i}"].to_numpy() >= np.abs(est)).all()
    assert not all(o.reports_prior)


def test_replay_warning_agrees_with_the_verdict(ft, vehicle):
    """On a 10 Hz log the gain observer is no estimate; the warning names exactly the
    thrusters the smoother trusts, those reporting the data's estimate untrusted and those
    reporting the prior, and never says to trust an untrusted one."""
    log, _ = ft["field-test-1"]
    slow = log.iloc[::10].reset_index(drop=True)
    res = replay(slow, vehicle, only="gain", smoother=True)
    w = next(x for x in res.warnings if x.startswith("gain observers on a"))
    o = res.smoother.observability
    said = {}
    for part in w.split("; "):
        for words in ("is trusted", "not trusted", "not identified"):
            if f"{words} for thruster(s) " in part:
                said[words] = part.split("thruster(s) ")[1].split(" (")[0]
    data = [not a and not b for a, b in zip(o.trusted, o.reports_prior, strict=True)]
    for words, sel in (("is trusted", o.trusted), ("not trusted", data),
                       ("not identified", o.reports_prior)):
        names = ", ".join(str(i) for i, x in zip(T4, sel, strict=True) if x)
        assert said.get(words, "") == names, (words, w)
    assert "trust the smoother" not in w
    no_sm = replay(slow, vehicle, only="gain")
    assert any("run the smoother" in x for x in no_sm.warnings)


# ----------------------------------------------------------------------------- inputs
@pytest.fixture(scope="module")
def short_log():
    return simulate("scenarios/field-test-1.toml", duration_s=60.0, noise=True,
                    seed=5501).frame


@pytest.mark.parametrize(("channel", "spoil", "words"), [
    ("n_2", lambda x: 0.0 * x, "while thrust is commanded"),
    ("n_4", lambda x: -x, "against T_pd"),
    ("n_1", lambda x: 60.0 * x, "rpm read as rev/s"),
    ("V_3", lambda x: 0.0 * x, "V while thrust is commanded"),
])
def test_channels_that_cannot_be_right(short_log, vehicle, channel, spoil, words):
    """A stuck, reversed or mis-scaled rpm channel, a dead voltage: reported with the channel
    and the thruster, the thruster untrusted: its estimate the prior's (no deficit, F_smooth
    the file's C_n n|n|) with a band at least the prior's 0.2 x the thrust."""
    assert check_inputs(short_log, vehicle) == []
    bad = short_log.assign(**{channel: spoil(short_log[channel])})
    issues = check_inputs(bad, vehicle)
    i = int(channel[-1])
    assert [(x.channel, x.thrusters) for x in issues] == [(channel, (i,))], issues
    assert words in issues[0].message
    res = replay(bad, vehicle, only="gain", smoother=True)
    assert any(w.startswith(f"input {channel} cannot be right") for w in res.warnings)
    assert res.input_issues == issues
    sm = res.smoother
    assert not sm.observability.trusted[i - 1]
    est = sm.frame[f"loss_smooth_{i}"].to_numpy()
    std = sm.frame[f"loss_smooth_std_{i}"].to_numpy()
    assert np.all(est == 0.0)
    assert np.all(std >= 0.2 * np.abs(sm.frame[f"F_smooth_{i}"].to_numpy()) - 1e-12)
    assert np.all(std > 0.0)


# ----------------------------------------------------------------------------- equations
def test_compiled_rts_matches_filterpy(short_log, vehicle):
    """The compiled backward pass equals filterpy's KalmanFilter.rts_smoother on the same
    filtered (x, P), transitions and process noise (an independent implementation)."""
    from filterpy.kalman import KalmanFilter

    from auvlog.model.params import pack
    from auvlog.observers.smoother import _esc_inputs

    log = short_log[short_log["t"] < 20.0]
    arrays = pack(vehicle)
    _, KS, LIM, _, _ = _esc_inputs(log, vehicle, "continuous", "auto")
    used = [True] * 8
    grid = _make_grid(LogSource(log), lambda p: _esc_inputs(p, vehicle, "continuous", "auto")[0],
                      0.1, 1.0, used, np.full(8, 1e-10))
    prior = SmootherPrior()
    md = _Model(arrays.P, arrays.TH, arrays.HD, KS, LIM, allocation_prior(vehicle, prior),
                prior, False, 0.1, 4)
    Xf, Xp, Pf, Phis, _, _, Qd, act, nd = _forward(grid, slice(0, grid.t.size),
                                                   SmootherNoise(), md, True)
    m, na = Xf.shape[0], act.size
    assert 20 < na < NX  # held and unused states are left out of the covariance
    Xs, Vs, keep = np.empty_like(Xf), np.empty_like(Xf), np.ones(m, dtype=np.bool_)
    Pk = np.zeros((m, 4, 5, 5))
    rts_backward(Xf, Xp, Pf.copy(), Phis, Qd, act, nd, Xs, Vs, Pk, keep)
    # filterpy on the active states plus a constant 1 that carries the EKF's affine part
    F = np.tile(np.eye(na + 1), (m, 1, 1))
    F[:, :nd, :na] = Phis
    for j in range(1, m):
        F[j, :na, na] = Xp[j, act] - F[j, :na, :na] @ Xf[j - 1, act]
    Qs = np.zeros((m, na + 1, na + 1))
    Qs[:, np.arange(na + 1), np.arange(na + 1)] = np.r_[Qd, 1.0]
    xa = np.c_[Xf[:, act], np.ones(m)]
    Pa = np.zeros((m, na + 1, na + 1))
    Pa[:, :na, :na] = Pf
    xs, Ps, _, _ = KalmanFilter(dim_x=na + 1, dim_z=8).rts_smoother(xa, Pa, F, Qs)
    np.testing.assert_allclose(Xs[:, act], xs[:, :na], rtol=1e-5, atol=1e-6)  # 1e-9 jitter
    np.testing.assert_allclose(Vs[:, act], np.diagonal(Ps, axis1=1, axis2=2)[:, :na],
                               rtol=1e-5, atol=1e-10)


def test_esc_constants_drive_the_motor_law(short_log, vehicle):
    """``[esc]`` holds what the ESC runs: the smoother's torque input follows it, not the
    plant constants of ``[thrusters]`` (A = K_1e n_r|n_r| + 2 pi K_ne n_r + k_speed n_r,
    n_r = sgn(T) sqrt(|T| / C_ne)); without ``[esc]`` both are the same."""
    import dataclasses

    from auvlog.observers.smoother import _esc_inputs
    from auvlog.vehicle import Esc

    esc = Esc(C_n=(1.0,) * 4, K_1=(0.04,) * 4, K_n=(0.1,) * 4)
    v2 = dataclasses.replace(vehicle, esc=esc)
    A1, *_ = _esc_inputs(short_log, vehicle, "continuous", "auto")
    A2, KS, *_ = _esc_inputs(short_log, v2, "continuous", "auto")
    T = short_log["T_pd_1"].to_numpy()
    n_r = np.sign(T) * np.sqrt(np.abs(T) / 1.0)
    np.testing.assert_allclose(A2[:, 0], 0.04 * n_r * np.abs(n_r) + 2 * np.pi * 0.1 * n_r
                               + KS[0] * n_r)
    assert not np.allclose(A1[:, 0], A2[:, 0])


def test_noise_from_data(ft):
    """Measurement variances come from the data, on the smoother's 0.1 s grid (10 rows of
    the 100 Hz log per bin): for u the grid estimate recovers sigma^2 / 10 (scenario
    std 0.01 m/s); the raw shaft channel's floor is its 0.02 rev/s."""
    log, res = ft["field-test-1"]
    r = res.smoother.noise.r
    assert np.sqrt(r[0] * 10) == pytest.approx(0.01, rel=0.15)
    assert np.sqrt(noise_floor(log["n_1"].to_numpy())) == pytest.approx(0.02, rel=0.15)
    # q_Delta per thruster: its own maximum when that beats the group's by MEMBER_EVIDENCE
    from auvlog.observers.smoother.noise import MEMBER_EVIDENCE

    ll = res.smoother.log_likelihood
    for i, group in enumerate(("mains", "mains", "verticals", "verticals")):
        grp = max(ll[f"q_loss_{group}"], key=ll[f"q_loss_{group}"].get)
        own = ll[f"q_loss_{i + 1}"]
        best = max(own, key=own.get)
        assert res.smoother.noise.q_loss[i] == (best if own[best] - own[grp] >= MEMBER_EVIDENCE
                                                else grp), i


def test_gaps_and_windows(ft, vehicle):
    log, _ = ft["field-test-2"]
    t = log["t"].to_numpy()
    cut = log[(t < 80.0) | (t > 90.0)].reset_index(drop=True)
    sm = smooth(cut, vehicle, window_s=40.0, overlap_s=10.0)
    assert sm.settings["windows"] > 3
    x = sm.frame["loss_smooth_1"].to_numpy()
    assert np.all(np.isfinite(x))
    _honest(_scores(cut, sm, vehicle))


def test_esc_section_loads_defaults_and_round_trips(tmp_path, vehicle):
    """``[esc]``: optional, each key defaulting to ``[thrusters]``; unknown keys and bad
    values are one-line errors naming the key; written and read back unchanged."""
    import tomllib

    from auvlog.errors import VehicleFileError
    from auvlog.vehicle import vehicle_from_dict, vehicle_to_toml, write_vehicle

    assert vehicle.esc is None and vehicle.esc_constants().C_n == vehicle.thrusters.C_n
    data = tomllib.loads(vehicle_to_toml(vehicle))
    data["esc"] = {"K_1": [0.02, 0.02, 0.02, 0.02]}
    v2 = vehicle_from_dict(data, "v.toml")
    assert v2.esc.K_1 == (0.02,) * 4 and v2.esc.C_n == vehicle.thrusters.C_n
    assert v2.esc_vehicle().thrusters.K_1 == (0.02,) * 4
    assert load_vehicle(write_vehicle(v2, tmp_path / "v.toml")).esc == v2.esc
    for bad, field in (({"K_2": [1, 1, 1, 1]}, "esc.K_2"), ({"C_n": [1, 0, 1, 1]}, "esc.C_n[1]"),
                       ({"K_n": [1, 1]}, "esc.K_n")):
        with pytest.raises(VehicleFileError, match=field.replace("[", r"\[")) as err:
            vehicle_from_dict({**data, "esc": bad}, "v.toml")
        assert "\n" not in str(err.value) and "v.toml" in str(err.value)


def test_held_allocation_entries_band(vehicle):
    """The thrusts' error from entries of dH held at the file's values (the heave and pitch
    rows, and the mains' own axis X1, X2, as on a second pass) matches Monte Carlo:
    misalignments drawn from the prior, each group's thrusts solved from the true wrench of
    its two channels (mains X, N; verticals Z, M) with the held entries at the file's."""
    from auvlog.model.allocation import misaligned_allocation_matrix
    from auvlog.model.params import pack
    from auvlog.observers.smoother.pipeline import _held_std
    from auvlog.vehicle import Misalignment

    prior = SmootherPrior()
    H0 = pack(vehicle).HD
    held = np.zeros(16, dtype=bool)
    held[[0, 1, *range(4, 12)]] = True
    F = np.array([[12.0, 9.0, -6.0, 4.0], [3.0, 3.0, 8.0, -10.0]])
    rng = np.random.default_rng(7)
    mis = vehicle.misalignment
    err = []
    for _ in range(3000):
        H = misaligned_allocation_matrix(vehicle.geometry, Misalignment(
            tuple(np.add(mis.gamma_rad, rng.normal(0, prior.gamma_rad, 8))),
            tuple(np.add(mis.l_m, rng.normal(0, prior.l_m, 12)))))
        He = H[[0, 2, 3, 4]].copy()  # rows X, Z, M, N as the smoother indexes dH
        He.reshape(-1)[held] = H0[[0, 2, 3, 4]].reshape(-1)[held]
        e = np.empty_like(F)
        for rows, cols, other in (([0, 3], [0, 1], [2, 3]), ([1, 2], [2, 3], [0, 1])):
            W = F @ H[[0, 2, 3, 4]][rows].T
            rhs = (W - F[:, other] @ He[rows][:, other].T).T
            e[:, cols] = np.linalg.solve(He[rows][:, cols], rhs).T - F[:, cols]
        err.append(e)
    sd, mc = _held_std(F, H0, allocation_prior(vehicle, prior), held), np.std(err, axis=0)
    np.testing.assert_allclose(sd[:, 2:], mc[:, 2:], rtol=0.1)
    # the mains' own-axis entries move by 1 - cos(gamma), half second order: the linear
    # prior (allocation_prior) holds 85 % of their spread
    np.testing.assert_allclose(sd[:, :2], mc[:, :2], rtol=0.2)


def test_prior_std_is_the_dual_readings_prior(vehicle):
    """The verdict's prior std of D = c g + k l + Delta is that of c, k and Delta drawn from
    their priors (c, k independent, Delta at the stationary spread of eq. 39)."""
    from auvlog.model.params import TAU, pack
    from auvlog.observers.smoother.verdict import prior_std

    TH = pack(vehicle).TH
    prior, noise = SmootherPrior(), SmootherNoise(q_loss=(0.01, 0.02, 0.1, 0.001))
    g, lag = np.array([[10.0, -5.0, 2.0, 0.0]]), np.array([[6.0, -8.0, 2.0, 3.0]])
    rng = np.random.default_rng(3)
    n = 200_000
    c = rng.normal(0, prior.thrust_scale, (n, 4))
    k = rng.normal(0, prior.lag_scale, (n, 4))
    dl = rng.normal(0, 1, (n, 4)) * np.sqrt(np.asarray(noise.q_loss) * TH[TAU] / 2.0)
    np.testing.assert_allclose(prior_std(g, lag, prior, noise, TH)[0],
                               np.std(c * g + k * lag + dl, axis=0), rtol=0.01)
