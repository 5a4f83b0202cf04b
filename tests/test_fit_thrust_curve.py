"""Thrust-curve fit F = C_n n|n| (eq. 38): recovery, intervals, model choice, readers, CLI."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import needs, stderr_lines
from scipy import stats
from typer.testing import CliRunner

from auvlog.errors import FitError, LogFormatError, MappingError
from auvlog.fit import ThrustCurveFit, fit_thrust_curve, fits_to_json
from auvlog.fit.tank import load_mapping, load_t200, load_tank, speed_to_rev_s
from auvlog.fit.thrust_curve import wls_through_origin
from auvlog_cli.app import app

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
T200 = SHARED / "data" / "real" / "t200-bluerobotics-2019"
needs_t200 = needs(T200.is_dir(), f"shared T200 data at {T200}")

TRUE_C = {1: 0.80, 2: 0.87, 3: 0.95, 4: 1.02}  # N/(rev/s)^2


def bollard(
    seed: int,
    C_fwd: float = 0.87,
    C_rev: float | None = None,
    dead_zone: float = 0.0,
    *,
    thruster: int | str = 1,
    steps: int = 40,
    repeats: int = 3,
    n_max: float = 6.0,
    floor: float = 0.05,
    rel: float = 0.02,
) -> pd.DataFrame:
    """Synthetic bollard test: speed steps -n_max..n_max rev/s, thrust noise floor + rel |F|."""
    rng = np.random.default_rng(seed)
    C_rev = C_fwd if C_rev is None else C_rev
    levels = np.concatenate(
        [np.linspace(-n_max, -0.3, steps // 2), np.linspace(0.3, n_max, steps // 2)]
    )
    n = np.repeat(levels, repeats)
    a = np.maximum(np.abs(n) - dead_zone, 0.0)
    F_true = np.where(n > 0, C_fwd, C_rev) * np.sign(n) * a * a
    F = F_true + rng.normal(size=n.size) * (floor + rel * np.abs(F_true))
    return pd.DataFrame({"thruster": thruster, "n": n, "F": F})


# ----------------------------------------------------------------------------- numerics
def test_hand_computed_wls_with_given_sd():
    # w = 1/sd^2 = 100, 25, 100/9; u = n|n| = 1, 4, 9
    # C = sum(w u F)/sum(w u^2) = (110 + 390 + 920) / (100 + 400 + 900) = 1420/1400
    data = pd.DataFrame(
        {"thruster": 1, "n": [1.0, 2.0, 3.0], "F": [1.1, 3.9, 9.2], "F_sd": [0.1, 0.2, 0.3]}
    )
    fit = fit_thrust_curve(data, asymmetric=False, dead_zone=False)[1]
    assert fit.model == "symmetric"
    assert fit.C_n == pytest.approx(1420 / 1400, rel=1e-12)
    # interval by hand: s^2 = sum w r^2 / (N - 1), se^2 = s^2 / sum w u^2, t(0.975, 2)
    w = np.array([100.0, 25.0, 100 / 9])
    u = np.array([1.0, 4.0, 9.0])
    r = np.array([1.1, 3.9, 9.2]) - 1420 / 1400 * u
    se = math.sqrt(np.sum(w * r**2) / 2 / 1400)
    half = stats.t.ppf(0.975, 2) * se
    assert fit.C_n_ci95 == pytest.approx((1420 / 1400 - half, 1420 / 1400 + half), rel=1e-10)
    assert fit.residuals == pytest.approx(r)
    assert wls_through_origin(u, np.array([1.1, 3.9, 9.2]), w) == pytest.approx(1420 / 1400)


def test_hand_computed_ols_and_r2():
    # uniform weights: C = sum(u F)/sum(u^2) = (1.1 + 15.6 + 82.8) / 98
    data = pd.DataFrame({"thruster": 1, "n": [-1.0, 2.0, 3.0], "F": [-1.1, 3.9, 9.2]})
    fit = fit_thrust_curve(data, asymmetric=False, dead_zone=False, weighting="uniform")[1]
    C = (1.1 + 15.6 + 82.8) / 98
    assert fit.C_n == pytest.approx(C, rel=1e-12)
    F = np.array([-1.1, 3.9, 9.2])
    fitted = C * np.array([-1.0, 4.0, 9.0])
    assert fit.r2 == pytest.approx(1 - np.sum((F - fitted) ** 2) / np.sum((F - F.mean()) ** 2))


@pytest.mark.parametrize("seed", range(5))
def test_recovers_C_n_within_1_percent_per_thruster(seed):
    data = pd.concat([bollard(seed * 10 + i, C, thruster=i) for i, C in TRUE_C.items()])
    fits = fit_thrust_curve(data, asymmetric=False, dead_zone=False)
    assert set(fits) == set(TRUE_C)
    for i, C in TRUE_C.items():
        assert fits[i].C_n == pytest.approx(C, rel=0.01)
        assert fits[i].n_points == 120
        assert fits[i].r2 > 0.99


def test_ci95_coverage_over_50_seeds():
    inside = 0
    for seed in range(50):
        fit = fit_thrust_curve(bollard(seed), asymmetric=False, dead_zone=False)[1]
        lo, hi = fit.C_n_ci95
        inside += lo <= 0.87 <= hi
    # nominal 95 %: with 50 seeds, 42 or fewer has probability < 1 %
    assert inside >= 43, inside


def test_variance_weights_beat_ols_when_noise_grows_with_thrust():
    auto, ols = [], []
    for seed in range(40):
        d = bollard(seed, floor=0.01, rel=0.05)
        auto.append(fit_thrust_curve(d, asymmetric=False, dead_zone=False)[1].C_n)
        ols.append(
            fit_thrust_curve(d, asymmetric=False, dead_zone=False, weighting="uniform")[1].C_n
        )
    assert abs(np.mean(auto) / 0.87 - 1) < 0.005  # no bias from the weights
    assert np.std(auto) < 0.8 * np.std(ols)


def test_asymmetric_truth_is_preferred_and_reported_per_direction():
    preferred = 0
    for seed in range(30):
        fit = fit_thrust_curve(bollard(seed, 0.87, 0.70), dead_zone=False)[1]
        assert fit.model == "symmetric"  # the headline is eq. 38 unless --asymmetric
        preferred += fit.preferred == "asymmetric"
        assert fit.C_n_fwd == pytest.approx(0.87, rel=0.015)
        assert fit.C_n_rev == pytest.approx(0.70, rel=0.015)
        assert fit.C_n_fwd_ci95[0] < fit.C_n_fwd < fit.C_n_fwd_ci95[1]
        assert fit_thrust_curve(bollard(seed, 0.87, 0.70), asymmetric=True)[1].model == (
            "asymmetric")
    assert preferred == 30


@pytest.mark.parametrize("criterion", ["aicc", "bic"])
def test_symmetric_truth_is_preferred_symmetric_in_most_seeds(criterion):
    fits = [fit_thrust_curve(bollard(s), criterion=criterion)[1] for s in range(30)]
    assert all(f.model == "symmetric" for f in fits)
    prefs = [f.preferred for f in fits]
    assert prefs.count("symmetric") >= 21, prefs


def test_dead_zone_is_an_extra_model_never_the_headline():
    for seed in range(5):
        fit = fit_thrust_curve(bollard(seed, dead_zone=0.8), asymmetric=False)[1]
        assert fit.model == "symmetric" and fit.preferred == "symmetric+dead-zone"
        assert fit.dead_zone_model == "symmetric+dead-zone"
        assert fit.dead_zone == pytest.approx(0.8, abs=0.05)
        assert fit.dead_zone_ci95[0] < fit.dead_zone < fit.dead_zone_ci95[1]
        assert fit.dead_zone_C_n == pytest.approx(0.87, rel=0.02)
        # the headline is the eq. 38 coefficient, which bends below the (|n| - n0)^2 one
        assert fit.C_n == fit.C_n_eq38 < fit.dead_zone_C_n
        extra = fit.to_dict()["extra_model"]
        assert extra["name"] == "symmetric+dead-zone" and extra["dead_zone"] == fit.dead_zone


def test_forced_asymmetric_and_dict_schema():
    fit = fit_thrust_curve(bollard(0), asymmetric=True, dead_zone=False)[1]
    assert fit.model == "asymmetric"
    assert set(fit.to_dict()) == {"model", "C_n", "C_n_ci95", "r2", "C_n_fwd", "C_n_fwd_ci95",
                                  "C_n_rev", "C_n_rev_ci95"}
    one_way = bollard(0)
    sym = fit_thrust_curve(one_way[one_way.n > 0], dead_zone=False)[1]
    assert set(sym.to_dict()) == {"model", "C_n", "C_n_ci95", "r2"}
    out = json.loads(json.dumps(fits_to_json({1: fit})))
    assert list(out) == ["thrusters"] and list(out["thrusters"]) == ["1"]
    assert len(out["thrusters"]["1"]["C_n_ci95"]) == 2
    full = fit.to_dict(full=True)
    assert full["model"] == "asymmetric" and "C_n_fwd_ci95" in full and full["n_points"] == 120


def test_predict_matches_eq38():
    fit = fit_thrust_curve(bollard(1), asymmetric=False, dead_zone=False)[1]
    n = np.array([-3.0, 0.0, 2.0])
    assert fit.predict(n) == pytest.approx(fit.C_n * n * np.abs(n))
    assert isinstance(fit, ThrustCurveFit)


def test_excluded_and_non_finite_rows_are_counted():
    d = bollard(0)
    d["excluded"] = False
    d.loc[d.index[:5], "excluded"] = True
    d.loc[d.index[10], "F"] = np.nan
    fit = fit_thrust_curve(d, asymmetric=False, dead_zone=False)[1]
    assert fit.n_excluded == 6 and fit.n_points == 114


# ----------------------------------------------------------------------------- bad input
def test_single_speed_step_is_refused():
    d = pd.DataFrame({"thruster": 1, "n": [3.0] * 10, "F": np.linspace(7.5, 8.1, 10)})
    with pytest.raises(FitError, match=r"tank.csv: thruster 1: only 1 distinct shaft speed"):
        fit_thrust_curve(d, source="tank.csv")


def test_never_spinning_thruster_is_refused():
    d = pd.concat([bollard(0), pd.DataFrame({"thruster": 2, "n": [0.0] * 8, "F": 0.01})])
    with pytest.raises(FitError, match=r"thruster 2: never spins"):
        fit_thrust_curve(d)


def test_negative_C_n_is_refused():
    d = bollard(0)
    d["F"] = -d["F"]  # thrust sign reversed
    with pytest.raises(FitError, match=r"not positive \(non-physical\)"):
        fit_thrust_curve(d)


def test_thrust_that_is_only_noise_is_refused():
    rng = np.random.default_rng(0)
    d = pd.DataFrame({"thruster": 1, "n": np.linspace(-5, 5, 40), "F": rng.normal(0, 1, 40)})
    d = d[d.n != 0]
    with pytest.raises(FitError, match=r"thruster 1"):
        fit_thrust_curve(d, asymmetric=False, dead_zone=False)


def test_forced_asymmetric_needs_both_directions():
    d = bollard(0)
    d = d[d.n > 0]
    with pytest.raises(FitError, match=r"forward/reverse.*0 reverse"):
        fit_thrust_curve(d, asymmetric=True)
    assert fit_thrust_curve(d)[1].model == "symmetric"


def test_missing_column_is_a_mapping_error():
    with pytest.raises(MappingError, match=r"x.csv: F: missing column"):
        fit_thrust_curve(pd.DataFrame({"thruster": [1], "n": [1.0]}), source="x.csv")


# ----------------------------------------------------------------------------- readers
def _write_csv(path: Path, d: pd.DataFrame) -> Path:
    d.to_csv(path, index=False)
    return path


def test_units_through_pint(tmp_path):
    d = bollard(3)
    raw = pd.DataFrame(
        {"motor": d.thruster, "shaft_rpm": d.n * 60.0, "thrust_lbf": d.F / 4.4482216152605}
    )
    p = _write_csv(tmp_path / "tank.csv", raw)
    frame = load_tank(
        p, id_col="motor", rpm_col="shaft_rpm", thrust_col="thrust_lbf", thrust_unit="lbf"
    )
    assert frame["n"].to_numpy() == pytest.approx(d.n.to_numpy())
    assert frame["F"].to_numpy() == pytest.approx(d.F.to_numpy())
    a = fit_thrust_curve(frame, asymmetric=False, dead_zone=False)[1].C_n
    b = fit_thrust_curve(d, asymmetric=False, dead_zone=False)[1].C_n
    assert a == pytest.approx(b, rel=1e-9)


def test_speed_units():
    one = np.array([1.0])
    assert speed_to_rev_s(one * 60, "rpm") == pytest.approx(1.0)
    assert speed_to_rev_s(one, "rev/s") == pytest.approx(1.0)
    assert speed_to_rev_s(one, "Hz") == pytest.approx(1.0)  # a shaft frequency
    assert speed_to_rev_s(one * 2 * np.pi, "rad/s") == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"thrust_unit": "bogon"}, r"tank.csv: F: unknown unit 'bogon'"),
        ({"thrust_unit": "m"}, r"tank.csv: F: unit 'm' is \[length\]"),
        ({"speed_unit": "N"}, r"tank.csv: n: unit 'N'"),
        ({"rpm_col": "RPM"}, r"tank.csv: rpm_col='RPM': no such column"),
    ],
)
def test_bad_mapping_is_a_mapping_error(tmp_path, kwargs, pattern):
    p = _write_csv(tmp_path / "tank.csv", bollard(0))
    with pytest.raises(MappingError, match=pattern):
        load_tank(p, **kwargs)


def test_unreadable_files(tmp_path):
    with pytest.raises(LogFormatError, match="file not found"):
        load_tank(tmp_path / "nope.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("thruster,n,F\n1,2,abc\n1,3,4\n")
    with pytest.raises(LogFormatError, match=r"bad.csv: F: 1 non-numeric"):
        load_tank(bad)


def test_toml_mapping_with_direction_column(tmp_path):
    d = bollard(2)
    raw = pd.DataFrame(
        {
            "PWM": np.where(d.n > 0, 1600, 1400),
            "RPM": np.abs(d.n) * 60,
            "Force (kgf)": d.F / 9.80665,
        }
    )
    p = _write_csv(tmp_path / "t.csv", raw)
    m = tmp_path / "map.toml"
    m.write_text(
        'rpm_col = "RPM"\nthrust_col = "Force (kgf)"\nthrust_unit = "kgf"\n'
        'sign_col = "PWM"\nsign_neutral = 1500\nexclude_zeroed = true\n'
    )
    frame = load_tank(p, mapping=m)
    assert frame["n"].to_numpy() == pytest.approx(d.n.to_numpy())
    assert set(frame["thruster"]) == {"t"}  # no id column: the file stem
    m.write_text('rpm_col = "RPM"\nthrust_unti = "kgf"\n')
    with pytest.raises(MappingError, match=r"map.toml: thrust_unti: unknown key"):
        load_mapping(m)


def test_canonical_parquet_units_from_metadata(tmp_path):
    from auvlog.table import write_table

    d = bollard(4)
    frame = pd.DataFrame({"thruster": d.thruster, "n": d.n * 60, "F": d.F / 4.4482216152605})
    p = write_table(
        frame, tmp_path / "tank.parquet", units={"thruster": "", "n": "rpm", "F": "lbf"}
    )
    back = load_tank(p)
    assert back["F"].to_numpy() == pytest.approx(d.F.to_numpy())
    assert back["n"].to_numpy() == pytest.approx(d.n.to_numpy())


# ----------------------------------------------------------------------------- T200
@needs_t200
def test_t200_reader_follows_source_md():
    d = load_t200(T200 / "T200-Thrusters-16V.csv")
    assert len(d) == 201 and set(d.thruster) == {"16V"}
    assert int(d.excluded.sum()) == 15  # 201 rows, 186 non-zero (SOURCE.md)
    used = d[~d.excluded]
    assert np.all(np.sign(used.n) == np.sign(used.F))  # direction from PWM agrees with force
    assert used.F.max() == pytest.approx(51.4, abs=0.1)  # max forward thrust 51.4 N
    assert used.n.abs().max() * 60 == pytest.approx(3533, abs=1)


@needs_t200
def test_t200_matches_reference_least_squares():
    # SOURCE.md: vortex CSV, least squares through the origin: 16 V fwd 0.014662, rev 0.011688
    d = load_t200(T200 / "T200-Thrusters-16V.csv")
    fit = fit_thrust_curve(d, asymmetric=True, dead_zone=False, weighting="uniform")["16V"]
    assert fit.C_n_fwd == pytest.approx(0.014662, abs=1e-6)
    assert fit.C_n_rev == pytest.approx(0.011688, abs=1e-6)
    assert fit.r2_fwd == pytest.approx(0.99906, abs=1e-5)
    assert fit.r2_rev == pytest.approx(0.99811, abs=1e-5)


@needs_t200
def test_t200_every_voltage_within_2_percent_of_least_squares_per_direction():
    """The headline per direction (eq. 38, --asymmetric) against plain least squares
    through the origin on each direction's rows (the issue: the old AICc-chosen dead-zone
    model's coefficient was 7.7 % above it at 16 V)."""
    d = load_t200(T200)
    fits = fit_thrust_curve(d, asymmetric=True)
    assert list(fits) == ["10V", "12V", "16V", "18V", "20V"]
    assert [f.n_excluded for f in fits.values()] == [21, 19, 15, 15, 14]
    for v, f in fits.items():
        rows = d[(d.thruster == v) & ~d.excluded]
        for sgn, C in ((1, f.C_n_fwd), (-1, f.C_n_rev)):
            r = rows[np.sign(rows.n) == sgn]
            u = (r.n * r.n.abs()).to_numpy()
            ls = float(u @ r.F.to_numpy() / (u @ u))
            assert abs(C / ls - 1) < 0.02, (v, sgn)
        assert f.model == "asymmetric" and 0.75 < f.C_n_rev / f.C_n_fwd < 0.85
        assert f.preferred.startswith("asymmetric")
        assert f.r2 > 0.998
        sym = fit_thrust_curve(d[d.thruster == v])[v]
        assert sym.model == "symmetric" and sym.dead_zone_model  # extra model labelled


# ----------------------------------------------------------------------------- time series
def test_harness_tank_series_within_1_percent_of_the_bollard_constant():
    """Finite holds (5 s: the loss, tau 2-6 s, does not settle), the rig's PI speed loop,
    loss transients: the steady bollard constant (1 - lam0) C_n within 1 %."""
    from auvlog.harness import draw, tank_series

    unsettled = 0
    for seed in (11, 12):
        d = draw(seed)
        series = tank_series(d, hold_s=5.0).rename(columns={"thrust": "F"})
        fits = fit_thrust_curve(series.drop(columns=["V", "I"]))
        truth = d.truth_dict()["plant"]["bollard_C_n"]
        for k, f in fits.items():
            assert f.C_n == pytest.approx(truth[int(k) - 1], rel=0.01), (seed, k)
            assert f.n_holds == 22 and f.model == "symmetric"
            unsettled += f.n_unsettled or 0
    assert unsettled > 0


def test_harness_tank_series_intervals_are_not_too_narrow():
    """Fresh seeds (never tuned on), drawn holds: the 95 % intervals of the bollard constant
    contain the truth for >= 10 of 12 thrusters, and the errors in units of the interval's
    sd have an RMS below 1.4 (intervals that ignore the holds' shared beta and tau, or a
    loss fitted to the tachometer noise, gave 1.6-1.9 and 70 % coverage). The loss time
    constant's profile interval contains the plant's tau for >= 10 of 12 (the coarse grid's
    interval, cut inside by up to a 12 % step each side, missed 7 of 40 dev thrusters)."""
    from auvlog.fit.tank import steady_holds
    from auvlog.harness import Ranges, draw, tank_series

    z, tau_in = [], 0
    for seed in (8213, 8214, 8215):
        d = draw(seed, Ranges(log_rates_hz=(10.0,)))
        holds = steady_holds(tank_series(d).rename(columns={"thrust": "F"}))
        fits = fit_thrust_curve(holds)
        truth = d.truth_dict()["plant"]
        for k, f in fits.items():
            sd = (f.C_n_ci95[1] - f.C_n_ci95[0]) / (2 * 1.96)
            z.append((f.C_n - truth["bollard_C_n"][int(k) - 1]) / sd)
            _, _, lo, hi = holds.attrs["loss"][k]
            tau_in += lo <= truth["tau"][int(k) - 1] <= hi
    z = np.array(z)
    assert np.sum(np.abs(z) < 1.96) >= 10, z
    assert np.sqrt(np.mean(z**2)) < 1.4, z
    assert tau_in >= 10


def test_the_steps_between_holds_bound_tau():
    """The loss transient is fitted over every row, the steps between holds too: their
    first second, where the rig's speed loop settles, carries most of what the series knows
    about tau. On dev seeds 8806, 8807 (tau 2.0-5.2 s, lam0 0.016-0.034) every thruster's
    95 % interval is narrower than +-25 % and >= 7 of 8 contain the plant's tau (the holds
    alone gave +-83-192 % on the short-tau thrusters)."""
    from auvlog.fit.tank import steady_holds
    from auvlog.harness import Ranges, draw, tank_series

    inside, ratios = 0, []
    for seed in (8806, 8807):
        d = draw(seed, Ranges(log_rates_hz=(10.0,)))
        holds = steady_holds(tank_series(d).rename(columns={"thrust": "F"}))
        for k, (_, _, lo, hi) in holds.attrs["loss"].items():
            inside += lo <= d.plant.thrusters.tau[int(k) - 1] <= hi
            ratios.append(hi / lo)
    assert inside >= 7 and max(ratios) < 1.25 ** 2, ratios


def test_steady_holds_extrapolate_an_unsettled_transient():
    """4 s holds, the loss of eq. (39) at u = 0 with tau = 3 s and lam0 = 0.1 (integrated
    finely, logged at 10 Hz, from rest): each hold's steady thrust (1 - lam0) C_n n|n| is
    recovered within its F_sd, though no hold settles and each starts from the previous
    one's loss."""
    from auvlog.fit.tank import steady_holds

    rng = np.random.default_rng(4)
    C, lam0, tau, h = 0.9, 0.1, 3.0, 0.001
    levels = (0.0, 1.0, 2.0, 3.0, -1.5, -2.5)  # the rig starts at rest (settled)
    t_fine = np.arange(0.0, 4.0 * len(levels), h)
    n_fine = np.array(levels)[np.minimum((t_fine / 4.0).astype(int), len(levels) - 1)]
    x = C * n_fine * np.abs(n_fine)
    loss = np.empty_like(x)
    d = 0.0
    for k in range(x.size):  # tau dDelta/dt = lam0 C_n n|n| - Delta (exact per fine step)
        d = lam0 * x[k] + (d - lam0 * x[k]) * math.exp(-h / tau)
        loss[k] = d
    every = round(0.1 / h)
    t, n, F = t_fine[::every], n_fine[::every], (x - loss)[::every]
    F = F + rng.normal(0, 0.01, t.size)
    holds = steady_holds(pd.DataFrame({"thruster": 1, "t": t, "n": n, "F": F}))
    assert len(holds) == 5 and holds.attrs["holds"][1] == (5, 5)
    _, tau_hat, lo, hi = holds.attrs["loss"][1]
    assert lo <= tau <= hi and tau_hat == pytest.approx(tau, rel=0.05) and hi / lo < 1.3
    truth = (1 - lam0) * C * holds.n * holds.n.abs()
    sd = np.sqrt(holds.F_sd**2 + holds.F_sys_beta**2 + holds.F_sys_tau**2)
    assert np.all(np.abs(holds.F - truth) < 3 * sd)
    assert np.all(np.abs(holds.F - truth) < 0.01 * truth.abs() + 0.01)
    # the last samples' mean, the naive steady value, is biased by the transient
    naive = np.array([F[(t > 4.0 * j + 3.0) & (t < 4.0 * j + 3.95)].mean()
                      for j in range(1, len(levels))])
    assert float(np.abs(naive - truth).min()) > 5 * float(np.abs(holds.F - truth).max())


# ----------------------------------------------------------------------------- CLI
runner = CliRunner()


def _tank4(tmp_path: Path) -> Path:
    d = pd.concat([bollard(i, C, thruster=i) for i, C in TRUE_C.items()])
    raw = pd.DataFrame({"id": d.thruster, "rpm": d.n * 60, "thrust_kgf": d.F / 9.80665})
    return _write_csv(tmp_path / "tank4.csv", raw)


def test_cli_json_schema(tmp_path):
    p = _tank4(tmp_path)
    args = ["fit", "thrust-curve", str(p), "--thrust-col", "thrust_kgf", "--thrust-unit", "kgf"]
    res = runner.invoke(app, [*args, "--symmetric", "--no-dead-zone", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert list(out) == ["thrusters"] and list(out["thrusters"]) == ["1", "2", "3", "4"]
    for i, C in TRUE_C.items():
        entry = out["thrusters"][str(i)]
        assert {"model", "C_n", "C_n_ci95", "r2", "C_n_fwd", "C_n_fwd_ci95", "C_n_rev",
                "C_n_rev_ci95"} == set(entry)
        assert entry["model"] == "symmetric"
        assert entry["C_n"] == pytest.approx(C, rel=0.01)
    res = runner.invoke(app, [*args, "--asymmetric", "--json"])
    assert res.exit_code == 0, res.output
    entry = json.loads(res.stdout)["thrusters"]["1"]
    assert {"C_n_fwd", "C_n_rev"} <= set(entry)


def test_cli_writes_vehicle_and_plot(tmp_path):
    from auvlog.vehicle import load_vehicle

    p = _tank4(tmp_path)
    out, fig = tmp_path / "fitted.toml", tmp_path / "fit.png"
    res = runner.invoke(
        app,
        [
            "fit",
            "thrust-curve",
            str(p),
            "--id-col",
            "id",
            "--thrust-col",
            "thrust_kgf",
            "--thrust-unit",
            "kgf",
            "--write-vehicle",
            str(out),
            "--plot",
            str(fig),
        ],
    )
    assert res.exit_code == 0, res.output
    assert fig.stat().st_size > 1000
    v = load_vehicle(out)
    assert v.thrusters.C_n == pytest.approx(tuple(TRUE_C.values()), rel=0.01)
    prov = v.provenance["thrust_curve"]
    import hashlib

    assert prov["source_sha256"] == [hashlib.sha256(p.read_bytes()).hexdigest()]
    assert prov["auvlog_version"] and prov["date"]
    assert prov["thruster_3"]["C_n"] == pytest.approx(v.thrusters.C_n[2])


def test_cli_single_id_needs_all_thrusters(tmp_path):
    p = _write_csv(tmp_path / "motorA.csv", bollard(0, 0.9, thruster="A"))
    out = tmp_path / "v.toml"
    base = ["fit", "thrust-curve", str(p), "--write-vehicle", str(out)]
    res = runner.invoke(app, base)
    assert res.exit_code == 2
    assert "thruster id 'A' is not one of 1..4" in res.stderr and "--all-thrusters" in res.stderr
    assert not out.exists()
    res = runner.invoke(app, [*base, "--all-thrusters"])
    assert res.exit_code == 0, res.output
    with out.open("rb") as fh:
        C = tomllib.load(fh)["thrusters"]["C_n"]
    assert len(set(C)) == 1 and C[0] == pytest.approx(0.9, rel=0.01)


@pytest.mark.parametrize(
    ("frame", "extra", "pattern"),
    [
        (
            pd.DataFrame({"thruster": 1, "n": [5.0] * 6, "F": 20.0}),
            [],
            "thruster 1: only 1 distinct shaft speed",
        ),
        (pd.DataFrame({"thruster": 3, "n": [0.0] * 6, "F": 0.0}), [], "thruster 3: never spins"),
        (bollard(0).assign(F=lambda d: -d.F), [], "not positive"),
        (bollard(0).drop(columns="F"), [], "thrust_col: no thrust_col column found"),
        (bollard(0), ["--thrust-unit", "bogon"], "F: unknown unit 'bogon'"),
        (bollard(0), ["--speed-unit", "kg"], "n: unit 'kg'"),
    ],
)
def test_cli_bad_input_exits_2_without_output(tmp_path, frame, extra, pattern):
    p = _write_csv(tmp_path / "tank.csv", frame)
    out, fig = tmp_path / "v.toml", tmp_path / "f.png"
    res = runner.invoke(
        app,
        ["fit", "thrust-curve", str(p), *extra, "--write-vehicle", str(out), "--plot", str(fig)],
    )
    assert res.exit_code == 2, res.output
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"error: {p}: ")
    assert pattern in lines[0]
    assert "Traceback" not in res.output and res.stdout == ""
    assert not out.exists() and not fig.exists()
    assert list(tmp_path.iterdir()) == [p]


@needs_t200
def test_cli_t200_preset(tmp_path):
    res = runner.invoke(app, ["fit", "thrust-curve", str(T200), "--preset", "t200", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)["thrusters"]
    assert set(out) == {"10V", "12V", "16V", "18V", "20V"}
    assert all("C_n_fwd_ci95" in e and e["model"] == "symmetric" for e in out.values())
    assert all(e["extra_model"]["name"] == "symmetric+dead-zone" for e in out.values())
    assert "15 zeroed row(s)" in res.stderr


def test_plot_returns_figure():
    from matplotlib.figure import Figure

    from auvlog.report.thrust_curve_plot import plot_thrust_curve

    fits = fit_thrust_curve(pd.concat([bollard(0, thruster=1), bollard(1, 0.9, 0.7, thruster=2)]))
    fig = plot_thrust_curve(fits, title="t")
    assert isinstance(fig, Figure) and len(fig.axes) == 4


def test_no_settling_verdict_when_the_tank_does_not_bound_tau():
    """The bundled tank test's loss transients are too small to bound tau (its interval
    spans the whole grid): no hold is called unsettled against a tau that was not
    identified, in the fit and in the CLI's line."""
    fits = fit_thrust_curve(load_tank(REPO / "sample_logs" / "tank-test.csv"))
    assert all(f.n_holds > 0 and f.n_unsettled is None for f in fits.values())
    res = CliRunner().invoke(app, ["fit", "thrust-curve", str(REPO / "sample_logs" / "tank-test.csv")])
    assert res.exit_code == 0 and "settling unknown: tau not identified" in res.output


def test_a_spreadsheet_is_refused_with_what_to_do(tmp_path):
    book = tmp_path / "T200.xlsx"
    book.write_bytes(b"PK\x03\x04" + bytes(200))  # a zip container, as every .xlsx is
    res = CliRunner().invoke(app, ["fit", "thrust-curve", str(book)])
    assert res.exit_code == 2
    assert stderr_lines(res.output) == [f"error: {book}: a spreadsheet workbook is not read: export "
                                 "the sheet as CSV (or Parquet)"]
