"""Misalignment (issue 10, item 4): bounded MAP with a physical prior, identifiability from
the information in the data, the ambiguity check, a fit statistic that a wrong loss cannot
push to 1, and the one code path of replay and report on an unseen vehicle."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from fit_draws import short_draw

from auvlog.errors import FitError
from auvlog.fit.misalignment import (
    L_USED,
    _map_fit,
    fit_geometry,
    misalignment_from_replay,
    thrust_columns,
)
from auvlog.model.allocation import misaligned_allocation_matrix
from auvlog.vehicle import Misalignment, load_vehicle

ROWS = (0, 2, 3, 4)


def _columns(vehicle, gamma_deg, l_m, k=(1.0, 1.0, 1.0, 1.0)):
    mis = Misalignment(gamma_rad=tuple(math.radians(g) for g in gamma_deg), l_m=tuple(l_m))
    return misaligned_allocation_matrix(vehicle.geometry, mis)[ROWS, :] * np.asarray(k)[None, :]


def test_thrust_columns_and_their_jacobian_against_eq7_and_differences():
    """The closed-form columns equal eq. (7)-(8) (``misaligned_allocation_matrix``) times k,
    and their Jacobian matches central differences at a misaligned, mis-scaled point."""
    v = load_vehicle()
    rng = np.random.default_rng(4)
    g = rng.uniform(-8.0, 8.0, 8)
    lm = np.zeros(12)
    lm[[i - 1 for i in L_USED]] = rng.uniform(-0.05, 0.05, 8)
    k = np.array([1.1, 0.9, 1.2, 0.8])
    p = np.concatenate([np.radians(g), lm[[i - 1 for i in L_USED]], k])
    G, J = thrust_columns(p, v.geometry)
    np.testing.assert_allclose(G, _columns(v, g, lm, k), rtol=0, atol=1e-15)
    h = 1e-6
    num = np.column_stack([(thrust_columns(p + h * e, v.geometry)[0]
                            - thrust_columns(p - h * e, v.geometry)[0]).ravel() / (2 * h)
                           for e in np.eye(20)])
    np.testing.assert_allclose(J, num, rtol=0, atol=1e-8)


def test_exact_columns_identify_what_eq8_separates_and_nothing_else():
    """With precise thrust columns (sd 1e-4) gamma_3..6 and l_1, l_4, l_7, l_10 follow
    from ratios within each column; gamma_1 and l_2 (and gamma_2/l_5, gamma_7/l_8,
    gamma_8/l_11) enter one entry together, k_i scales a column: not identifiable."""
    v = load_vehicle()
    g = [5.0, -3.0, 7.0, 4.0, 6.0, -5.0, 2.0, 8.0]
    lm = [0.03, -0.02, 0.0, 0.04, 0.01, 0.0, -0.03, 0.02, 0.0, 0.05, -0.01, 0.0]
    G = _columns(v, g, lm, k=(1.1, 0.9, 1.2, 0.8))
    geo = fit_geometry(G, np.eye(16) / 1e-4 ** 2, v)
    ident = dict(zip([f"gamma_{i}" for i in range(1, 9)], geo["identifiable_gamma"],
                     strict=True))
    assert [k for k, x in ident.items() if x] == ["gamma_3", "gamma_4", "gamma_5", "gamma_6"]
    for i in (3, 4, 5, 6):
        assert math.degrees(geo["gamma_rad"][i - 1]) == pytest.approx(g[i - 1], abs=0.05)
    assert [i for i in range(1, 13) if geo["identifiable_l"][i - 1]] == [1, 4, 7, 10]
    for i in (1, 4, 7, 10):
        assert geo["l_m"][i - 1] == pytest.approx(lm[i - 1], abs=0.002)
    assert np.all(geo["info_ratio_gamma"][[0, 1, 6, 7]] > 0.25)
    # the posterior never has zero variance and stays inside the physical box
    assert np.all(geo["gamma_std"] > 0) and np.all(np.abs(geo["gamma_rad"]) <= math.radians(10))
    assert np.all(np.abs(geo["l_m"][np.array(L_USED) - 1]) <= 0.1)


def test_no_information_identifies_nothing_and_keeps_the_prior_width():
    v = load_vehicle()
    G = _columns(v, [6.0] * 8, [0.02] * 12)
    geo = fit_geometry(G, np.zeros((16, 16)), v)
    assert not any(geo["identifiable_gamma"]) and not any(geo["identifiable_l"])
    box_sd = math.radians(10.0) / math.sqrt(3.0)
    assert geo["gamma_std"] == pytest.approx(np.full(8, box_sd), rel=0.01)


def test_a_sign_flip_that_reproduces_the_data_is_ambiguous():
    """Only the X and Z rows of the vertical thrusters' columns known: gamma_7 enters them
    through cos(gamma_7) alone, so +gamma_7 and -gamma_7 fit equally: never identifiable."""
    v = load_vehicle()
    G = _columns(v, [0.0, 0.0, 0.0, 0.0, 6.0, 6.0, 9.0, 9.0], [0.0] * 12)
    info = np.zeros((16, 16))
    for r, c in ((0, 2), (1, 2), (0, 3), (1, 3)):
        info[r * 4 + c, r * 4 + c] = 1e12
    geo = fit_geometry(G, info, v)
    assert not geo["identifiable_gamma"][6] and not geo["identifiable_gamma"][7]


def test_an_inconsistent_map_widens_the_intervals():
    v = load_vehicle()
    G = _columns(v, [6.0] * 8, [0.02] * 12)
    info = np.eye(16) / 1e-3 ** 2
    tight = fit_geometry(G, info, v)
    G_bad = G.copy()
    G_bad[2, 0] += 0.05  # no misalignment reproduces this pitch lever
    loose = fit_geometry(G_bad, info, v)
    assert loose["chi2"] > 16 and any("not reproduced" in n for n in loose["notes"])
    assert loose["gamma_std"][2] > 2 * tight["gamma_std"][2]


def _old_r2(T_app, T_reg):
    """The previous statistic: d + T_cmd - T_reg (= T_app - T_reg) regressed on T_reg."""
    y = T_app - T_reg
    res = y - T_reg @ np.linalg.lstsq(T_reg, y, rcond=None)[0]
    return 1 - np.sum(res ** 2, axis=0) / np.sum((y - y.mean(axis=0)) ** 2, axis=0)


def test_the_disturbance_r2_is_not_rewarded_by_a_wrong_loss():
    """A loss estimate 20 % off makes the old statistic's target -0.2 T_reg: its R^2 goes
    towards 1. The disturbance R^2 is the same with the right and the wrong loss (the map absorbs
    a pure scale, k_i in the geometry fit), and drops when the error varies in time."""
    rng = np.random.default_rng(0)
    N = 2000
    T_true = np.column_stack([5 + rng.normal(size=N), rng.normal(size=(N, 3))])
    M = np.eye(4) + 0.02 * rng.normal(size=(4, 4))
    T_app = T_true @ M.T + 0.05 * rng.normal(size=(N, 4))  # observer noise on d
    Tc = T_true + 0.3 * rng.normal(size=(N, 4))             # the controller's command
    right = _map_fit(T_app, T_true, Tc, False)[4]
    wrong = _map_fit(T_app, 1.2 * T_true, Tc, False)[4]
    assert np.allclose(right, wrong, atol=1e-6)
    old_wrong, old_right = _old_r2(T_app, 1.2 * T_true), _old_r2(T_app, T_true)
    assert np.all(old_wrong > 0.9) and np.all(old_right < 0.6)  # the wrong loss "fits better"
    slow = 1.0 + 0.2 * np.sin(np.linspace(0, 20, N))[:, None]
    drift = _map_fit(T_app, slow * T_true, Tc, False)[4]
    assert max(drift) < max(right) - 0.05 and max(right) < 1.0


@pytest.fixture(scope="module")
def motion_fit():
    log, _ = short_draw()
    return log, misalignment_from_replay(log.frame, None, log.draw.known)


def test_unseen_vehicle_no_false_identifiable(motion_fit):
    log, fit = motion_fit
    truth = log.draw.plant.misalignment
    assert fit.regressor == "motion" and fit.any_identifiable
    z_g = np.abs(fit.gamma_rad - np.asarray(truth.gamma_rad)) / fit.gamma_std
    assert all(z < 3 for z, ok in zip(z_g, fit.identifiable_gamma, strict=True) if ok)
    z_l = np.abs(fit.l_m - np.asarray(truth.l_m)) / fit.l_std
    assert all(z < 3 for z, ok in zip(z_l, fit.identifiable_l, strict=True) if ok)
    # what is written is only what is identified
    v = fit.supported_vehicle(log.draw.known, source="test")
    for i in range(8):
        expect = fit.gamma_rad[i] if fit.identifiable_gamma[i] else (
            log.draw.known.misalignment.gamma_rad[i])
        assert v.misalignment.gamma_rad[i] == pytest.approx(expect)


def test_nothing_identifiable_is_not_written(motion_fit):
    log, fit = motion_fit
    import dataclasses

    none = dataclasses.replace(fit, identifiable_gamma=[False] * 8, identifiable_l=[False] * 12)
    with pytest.raises(FitError, match="nothing to write"):
        none.supported_vehicle(log.draw.known)


def test_without_shaft_speeds_it_falls_back_to_the_commanded_map():
    from auvlog.errors import MissingChannelError

    log = pd.DataFrame({"t": np.arange(10.0), "X": 1.0, "Z": 0.0, "M": 0.0, "N": 0.0})
    with pytest.raises(MissingChannelError, match="n_1"):
        misalignment_from_replay(log, None, load_vehicle())
