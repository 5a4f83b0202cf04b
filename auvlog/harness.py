"""Robustness harness: fresh draws of vehicles, ESCs, loggers and missions.

Estimators developed against one generator learn that generator. A *draw* here is a
vehicle whose thruster constants, loss, misalignment and motor map differ from the
nominal file by more than any one vehicle would, an ESC that runs the nominal constants
with a torque limit and a thrust limit and reads its own speed sensor, a logger at 5-20 Hz
of the 100 Hz loop that drops single messages and stamps them with jitter, with or
without current (and voltage) channels, written as CSV or MCAP, and a mission at 1 m/s or
0.5 m/s with heading steps and dives. The ranges are :class:`Ranges` (docs/harness.md).

The estimators are handed :attr:`Draw.known` (the nominal vehicle file with the ESC
settings a team knows), never :attr:`Draw.plant`. :func:`run_draw` simulates the mission,
writes the log as the draw's logger would and ingests it, so an estimator sees exactly
what a user would; the truth comes back beside it on the same clock.

>>> d = draw(1000)                                              # doctest: +SKIP
>>> log = run_draw(d, "work/draw-1000")                         # doctest: +SKIP
>>> log.frame, log.truth, d.known                               # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numba import njit

from auvlog import __version__
from auvlog.ingest import ingest
from auvlog.io import atomic_write_text
from auvlog.model.params import TORQUE_LIMIT, pack
from auvlog.model.thruster import (
    loss_truth_rate,
    motor_current,
    motor_torque,
    motor_voltage,
    shaft_accel,
    speed_reference,
    thrust,
)
from auvlog.sim import UNITS, simulate
from auvlog.sim.scenario import Scenario, scenario_from_dict
from auvlog.synth_writers import write_multirate_mcap, write_tank_csv, write_vehicle_logger_csv
from auvlog.table import write_table
from auvlog.utc import parse_utc
from auvlog.vehicle import Vehicle, load_vehicle, write_vehicle

TRUTH_COLUMNS = (
    *(f"{p}_{i}" for p in ("loss_true", "F") for i in range(1, 5)),
    *(f"n_true_{i}" for i in range(1, 5)),
    "d_true_1", "d_true_3", "d_true_4", "d_true_5",
)
"""Truth per logged instant: loss Delta_i (N), delivered thrust F_i (N), shaft speed (rev/s),
disturbance of eqs. (29)-(32) in X, Z, M, N (N, N m)."""

LOG_RATES_HZ = (5.0, 8.0, 10.0, 12.5, 20.0)
"""Logger rates drawn from: periods that are whole ticks of the 100 Hz loop."""

_START_UTC = "2026-06-01T08:00:00Z"
LOST_PITCH_RAD = math.radians(60.0)
"""A mission whose pitch exceeds this (or whose state is non-finite) lost control."""
MAX_ATTEMPTS = 25


@dataclass(frozen=True)
class Ranges:
    """Ranges of a draw, uniform unless stated. Fractions are relative to the nominal file.

    Thrusters (each of 1..4 drawn independently): ``C_n``, ``K_1``, ``K_2`` +- 30 %,
    ``K_n``, ``J_m`` +- 5 %, ``tau_s`` in [2, 6] s; loss truth ``lam0`` in [0, 0.05],
    ``lam1`` in [0.05, 0.2] s/m; misalignment: each of the eight gamma the file's value
    +- 4 deg and each of the twelve l the file's +- 5 cm; motor map ``R_a``, ``K_e`` +- 25 %.
    ESC (known to the team, written in the vehicle file handed to the estimators): torque
    limit in [7, 10] N m (it binds at spin-up, where a dive asks ~28 N m, and at set-point
    steps; below ~7 N m the AUV-R cannot hold 1 m/s with the paper's controllers, as its
    shaft damping 2 pi K_n n alone takes 0.73 N m per rev/s), thrust limit in [20, 30] N,
    speed-sensor noise in [0.005, 0.03] rev/s, independent of the logged rpm.
    Logger: rate one of :data:`LOG_RATES_HZ` (``log_rates_hz`` overrides), logged rpm noise in
    [0.01, 0.05] rev/s, navigation noise x [0.5, 2] of the field tests', single-message drop
    probability in [0, 2 %], stamp jitter up to [0, 5] ms, current logged with probability
    0.5, voltage with 0.8, CSV or MCAP with probability 0.5 each. Mission: ``duration_s``,
    1 m/s or 0.5 m/s, 2-3 heading steps of 30-150 deg, a dive to 1.5-3 m and one depth step.

    A draw whose mission the controller cannot fly (:data:`LOST_PITCH_RAD` or a non-finite
    state) is redrawn by :func:`run_draw` (``Draw.attempt`` counts): no team brings such a
    log home. At 1 m/s that rejects most draws whose front vertical thruster is much weaker
    than the back one, so the accepted draws are milder there than the ranges.
    """

    C_n: float = 0.30
    K_1: float = 0.30
    K_2: float = 0.30
    K_n: float = 0.05
    J_m: float = 0.05
    tau_s: tuple[float, float] = (2.0, 6.0)
    lam0: tuple[float, float] = (0.0, 0.05)
    lam1: tuple[float, float] = (0.05, 0.2)
    gamma_deg: float = 4.0
    l_m: float = 0.05
    R_a: float = 0.25
    K_e: float = 0.25
    torque_limit_Nm: tuple[float, float] = (7.0, 10.0)
    max_thrust_N: tuple[float, float] = (20.0, 30.0)
    esc_speed_noise: tuple[float, float] = (0.005, 0.03)
    rpm_noise: tuple[float, float] = (0.01, 0.05)
    nav_noise_scale: tuple[float, float] = (0.5, 2.0)
    drop_prob: tuple[float, float] = (0.0, 0.02)
    jitter_s: tuple[float, float] = (0.0, 0.005)
    p_current: float = 0.5
    p_voltage: float = 0.8
    p_csv: float = 0.5
    log_rates_hz: tuple[float, ...] = LOG_RATES_HZ
    speeds_m_s: tuple[float, ...] = (1.0, 0.5)
    duration_s: float = 600.0


@dataclass(frozen=True)
class Logger:
    """How a draw's log is written: rate, channels, defects, format."""

    rate_hz: float
    format: str  # "csv" or "mcap"
    current: bool
    voltage: bool
    drop_prob: float
    jitter_s: float
    rpm_noise: float


@dataclass(frozen=True)
class Draw:
    """One draw: the vehicle as it is, the vehicle file the team has, the mission and logger."""

    seed: int
    plant: Vehicle
    known: Vehicle
    mission: Scenario
    logger: Logger
    esc_speed_noise: float
    ranges: Ranges = field(default_factory=Ranges)
    attempt: int = 0
    variant: int = 0

    def truth_dict(self) -> dict[str, Any]:
        """The draw's truth and settings, JSON-ready (for ``draw.json``)."""
        t, m, mo = self.plant.thrusters, self.plant.misalignment, self.plant.motor
        k = self.known.thrusters
        return {
            "seed": self.seed,
            "attempt": self.attempt,
            "mission_variant": self.variant,
            "auvlog_version": __version__,
            "plant": {"C_n": t.C_n, "K_1": t.K_1, "K_2": t.K_2, "K_n": t.K_n, "J_m": t.J_m,
                      "tau": t.tau, "bollard_C_n": [c * (1 - self.plant.loss_truth.lam0)
                                                    for c in t.C_n],
                      "lam0": self.plant.loss_truth.lam0, "lam1": self.plant.loss_truth.lam1,
                      "gamma_rad": m.gamma_rad, "l_m": m.l_m, "R_a_ohm": mo.R_a_ohm,
                      "K_e_Vs_rad": mo.K_e_Vs_rad},
            "esc": {"torque_limit_Nm": k.torque_limit_Nm, "max_thrust_N": k.max_thrust_N,
                    "speed_noise_rev_s": self.esc_speed_noise, "constants": "nominal file"},
            "logger": asdict(self.logger),
            "mission": {"name": self.mission.name, "duration_s": self.mission.duration_s,
                        "description": self.mission.description},
            "ranges": asdict(self.ranges),
        }


def _scale(rng: np.random.Generator, values: tuple[float, ...], frac: float) -> tuple[float, ...]:
    return tuple(float(v * (1.0 + rng.uniform(-frac, frac))) for v in values)


def _mission(rng: np.random.Generator, ranges: Ranges, seed: int, nav_scale: float,
             rpm_noise: float) -> Scenario:
    dur = ranges.duration_s
    speed = float(rng.choice(ranges.speeds_m_s))
    psi0 = float(rng.uniform(-180.0, 180.0))
    n_steps = int(rng.integers(2, 4))
    headings = [psi0]
    for _ in range(n_steps):
        turn = rng.uniform(30.0, 150.0) * rng.choice([-1.0, 1.0])
        headings.append(float((headings[-1] + turn + 180.0) % 360.0 - 180.0))
    times = np.linspace(0.0, dur, n_steps + 2)[:-1]
    z0 = float(rng.uniform(1.5, 3.0))
    z1 = float(np.clip(z0 + rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 2.0), 1.0, 5.0))
    t_dive = float(rng.uniform(0.3, 0.7) * dur)
    base = {"u": 0.01, "w": 0.005, "q": 0.002, "r": 0.002, "z": 0.02, "theta": 0.002,
            "psi": 0.003}
    std = {k: v * nav_scale for k, v in base.items()}
    std["n"] = rpm_noise
    data = {
        "name": f"draw-{seed}",
        "description": (f"harness draw {seed}: u_d = {speed:g} m/s, psi_d = "
                        + " -> ".join(f"{h:.0f}" for h in headings)
                        + f" deg, z_d = {z0:.2f} -> {z1:.2f} m at {t_dive:.0f} s"),
        "duration_s": dur,
        "saturation": True,
        "uncertainty": {"enabled": True},
        "initial": {"psi": math.radians(psi0)},
        "setpoints": {
            "u_d": {"value": speed},
            "psi_d": {"unit": "deg", "steps": [[float(t), h] for t, h in
                                               zip(times, headings, strict=True)]},
            "z_d": {"steps": [[0.0, z0], [t_dive, z1]]},
            "theta_d": {"value": 0.0},
        },
        "noise": {"seed": seed, "std": std},
    }
    return scenario_from_dict(data, f"<harness draw {seed}>")


def draw(seed: int, ranges: Ranges | None = None, nominal: Vehicle | None = None,
         attempt: int = 0) -> Draw:
    """Draw a vehicle, ESC, logger and mission from ``ranges`` (seeded, reproducible);
    ``attempt`` > 0 gives the redraws :func:`run_draw` makes when a mission is lost."""
    ranges = ranges or Ranges()
    nominal = nominal or load_vehicle()
    rng = np.random.default_rng([seed, attempt, 20261217])
    t = nominal.thrusters
    lo, hi = ranges.tau_s
    mis = nominal.misalignment
    plant = nominal.with_values(
        thrusters={
            "C_n": _scale(rng, t.C_n, ranges.C_n),
            "K_1": _scale(rng, t.K_1, ranges.K_1),
            "K_2": _scale(rng, t.K_2, ranges.K_2),
            "K_n": _scale(rng, t.K_n, ranges.K_n),
            "J_m": _scale(rng, t.J_m, ranges.J_m),
            "tau": tuple(float(x) for x in rng.uniform(lo, hi, 4)),
        },
        loss_truth={"lam0": float(rng.uniform(*ranges.lam0)),
                    "lam1": float(rng.uniform(*ranges.lam1))},
        misalignment={
            "gamma_rad": tuple(float(g + math.radians(rng.uniform(-ranges.gamma_deg,
                                                                   ranges.gamma_deg)))
                               for g in mis.gamma_rad),
            "l_m": tuple(float(v + rng.uniform(-ranges.l_m, ranges.l_m)) for v in mis.l_m),
        },
        motor={"R_a_ohm": _scale(rng, nominal.motor.R_a_ohm, ranges.R_a),
               "K_e_Vs_rad": _scale(rng, nominal.motor.K_e_Vs_rad, ranges.K_e)},
        provenance={"made_by": f"auvlog {__version__} harness", "note": f"truth of draw {seed}"},
    )
    esc = {"torque_limit_Nm": (float(rng.uniform(*ranges.torque_limit_Nm)),) * 4,
           "max_thrust_N": (float(rng.uniform(*ranges.max_thrust_N)),) * 4}
    plant = dataclasses.replace(plant.with_values(thrusters=esc),
                                name=f"{nominal.name} (harness draw {seed})")
    known = nominal.with_values(thrusters=esc, provenance={
        "made_by": f"auvlog {__version__} harness",
        "note": f"nominal file with the ESC settings of draw {seed} (what a team knows)"})
    esc_noise = float(rng.uniform(*ranges.esc_speed_noise))
    logger = Logger(
        rate_hz=float(rng.choice(ranges.log_rates_hz)),
        format="csv" if rng.random() < ranges.p_csv else "mcap",
        current=bool(rng.random() < ranges.p_current),
        voltage=bool(rng.random() < ranges.p_voltage),
        drop_prob=float(rng.uniform(*ranges.drop_prob)),
        jitter_s=float(rng.uniform(*ranges.jitter_s)),
        rpm_noise=float(rng.uniform(*ranges.rpm_noise)),
    )
    mission = _mission(rng, ranges, seed, float(rng.uniform(*ranges.nav_noise_scale)),
                       logger.rpm_noise)
    return Draw(seed=seed, plant=plant, known=known, mission=mission, logger=logger,
                esc_speed_noise=esc_noise, ranges=ranges, attempt=attempt)


def another_mission(d: Draw, variant: int = 1) -> Draw:
    """The same vehicle, ESC and logger on another mission (e.g. a validation log)."""
    rng = np.random.default_rng([d.seed, d.attempt, variant, 20261218])
    scale = float(rng.uniform(*d.ranges.nav_noise_scale))
    mission = _mission(rng, d.ranges, d.seed, scale, d.logger.rpm_noise)
    mission = dataclasses.replace(mission, name=f"{mission.name}-{variant}",
                                  seed=mission.seed + 7919 * variant)
    return dataclasses.replace(d, mission=mission, variant=variant)


@dataclass
class DrawLog:
    """A draw's ingested log, its truth on the same clock (``t`` in s) and the files."""

    draw: Draw
    frame: pd.DataFrame
    truth: pd.DataFrame
    files: dict[str, Path]
    quality: dict[str, Any]

    def truth_at(self, t: np.ndarray, column: str) -> np.ndarray:
        """Truth ``column`` linearly interpolated at times ``t`` (s); NaN outside the run."""
        tt = self.truth["t"].to_numpy(dtype=float)
        return np.interp(t, tt, self.truth[column].to_numpy(dtype=float), left=np.nan,
                         right=np.nan)


def _log_frame(run: pd.DataFrame, logger: Logger) -> pd.DataFrame:
    """Sample the 100 Hz run at the logger rate (point samples)."""
    dt = float(run["t"].iloc[1] - run["t"].iloc[0])
    step = max(1, round(1.0 / (logger.rate_hz * dt)))
    return run.iloc[::step].reset_index(drop=True)


def _without_absent_channels(run: pd.DataFrame, logger: Logger) -> pd.DataFrame:
    absent = [c for c in run.columns if (c.startswith("I_") and not logger.current)
              or (c.startswith("V_") and not logger.voltage)]
    return run.drop(columns=absent)


def _write_log(d: Draw, run: pd.DataFrame, out: Path) -> tuple[Path, Path]:
    """Write the log as the draw's logger would: CSV (one row per sample, single rows
    dropped, jittered stamps, plus the CSV writer's gap, duplicates and empty cells) or a
    multi-rate MCAP (navigation at the logger rate, twice it at <= 10 Hz; thruster and
    wrench topics at the logger rate; single messages dropped; jitter)."""
    lg = d.logger
    run = _without_absent_channels(run, lg)
    name = d.mission.name
    if lg.format == "mcap":
        nav = 2.0 * lg.rate_hz if lg.rate_hz <= 10.0 else lg.rate_hz
        rates = {"/nav/state": nav, **{topic: lg.rate_hz for topic in (
            "/thrusters/rpm", "/thrusters/cmd", "/thrusters/power", "/control/wrench")}}
        return write_multirate_mcap(run, out / f"{name}.mcap", _START_UTC, out / f"{name}.map.toml",
                                    seed=d.seed, rates_hz=rates, jitter_s=lg.jitter_s,
                                    drop_prob=lg.drop_prob)
    rng = np.random.default_rng([d.seed, 7])
    frame = _log_frame(run, lg)
    keep = rng.random(len(frame)) >= lg.drop_prob
    keep[0] = True
    frame = frame[keep].reset_index(drop=True)
    jitter = rng.uniform(0.0, lg.jitter_s, len(frame))
    jitter[0] = 0.0
    frame = frame.assign(t=frame["t"] + jitter)
    return write_vehicle_logger_csv(frame, out / f"{name}.csv", out / f"{name}.map.toml",
                                    _START_UTC, seed=d.seed)


def _truth_frame(run: pd.DataFrame, plant: Vehicle, rate_hz: float = 20.0) -> pd.DataFrame:
    """Truth at ``rate_hz`` on the mission clock; n_true from the delivered thrust (38)."""
    dt = float(run["t"].iloc[1] - run["t"].iloc[0])
    sub = run.iloc[::max(1, round(1.0 / (rate_hz * dt)))]
    cols: dict[str, np.ndarray] = {"t": sub["t"].to_numpy(dtype=float)}
    for c in TRUTH_COLUMNS:
        if c in sub.columns:
            cols[c] = sub[c].to_numpy(dtype=float)
    for i in range(1, 5):
        gross = cols[f"F_{i}"] + cols[f"loss_true_{i}"]
        cols[f"n_true_{i}"] = np.sign(gross) * np.sqrt(np.abs(gross) / plant.thrusters.C_n[i - 1])
    return pd.DataFrame(cols)


def _lost_control(run: pd.DataFrame, meta: dict[str, Any]) -> bool:
    nav = run[["u", "w", "q", "r", "theta"]].to_numpy(dtype=float)
    return bool(meta.get("lost_control_at_s") is not None or not np.isfinite(nav).all()
                or np.abs(run["theta"]).max() > LOST_PITCH_RAD)


def fly(d: Draw) -> tuple[Draw, pd.DataFrame, dict[str, Any]]:
    """Simulate the draw's mission (smc-dob on the known vehicle, the plant as drawn, the ESC
    on its own speed sensor); a lost mission is redrawn up to :data:`MAX_ATTEMPTS` times:
    the whole draw (``attempt`` + 1), or for :func:`another_mission` only the mission
    (``variant`` + 1, same vehicle). Returns the draw flown, its 100 Hz run and settings."""
    first = d
    for k in range(MAX_ATTEMPTS):
        if k and first.variant:
            d = another_mission(first, first.variant + k)
        elif k:
            d = draw(first.seed, first.ranges, attempt=first.attempt + k)
        run = simulate(d.mission, "smc-dob", vehicle=d.known, plant=d.plant, noise=True,
                       seed=d.seed, esc_speed_noise_std=d.esc_speed_noise)
        if not _lost_control(run.frame, run.metadata):
            return d, run.frame, run.metadata
    raise RuntimeError(f"harness: no flyable draw for seed {d.seed} in {MAX_ATTEMPTS} attempts")


def run_draw(d: Draw, out_dir: str | Path, *, tank: bool = False) -> DrawLog:
    """Fly the draw (:func:`fly`), write its log, mapping, truth, both vehicle files and
    ``draw.json`` into ``out_dir``, ingest the log with the known vehicle and return it with
    the truth on the log's clock.

    ``tank`` also writes a tank (bollard) series of the plant's thrusters (:func:`tank_series`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d, run, sim_meta = fly(d)
    log_path, map_path = _write_log(d, run, out)
    files = {"log": log_path, "mapping": map_path,
             "vehicle": write_vehicle(d.known, out / "vehicle.toml"),
             "true_vehicle": write_vehicle(d.plant, out / "true-vehicle.toml")}
    truth = _truth_frame(run, d.plant)
    result = ingest(log_path, mapping=map_path, vehicle=d.known)
    if result.start_time_utc is not None:  # the first stamp may carry jitter
        offset = (result.start_time_utc.timestamp() * 1e9 - parse_utc(_START_UTC)) / 1e9
        truth = truth.assign(t=truth["t"] - offset)
    files["truth"] = write_table(truth, out / "truth.parquet",
                                 units={"t": "s", **{c: UNITS.get(c, "rev/s") for c in truth
                                                     if c != "t"}},
                                 metadata={"truth_of": log_path.name, "seed": d.seed})
    if tank:
        files["tank"], files["tank_mapping"] = write_tank_csv(
            tank_series(d), out / "tank-test.csv", out / "tank-test.map.toml")
    summary = {**d.truth_dict(), "simulation": sim_meta,
               "files": {k: v.name for k, v in files.items()}}
    files["draw"] = atomic_write_text(out / "draw.json", json.dumps(summary, indent=2) + "\n")
    return DrawLog(draw=d, frame=result.frame, truth=truth, files=files,
                   quality=result.quality.to_dict())


# ----------------------------------------------------------------------------- tank test
TANK_INTEGRAL_GAIN = 20.0
"""N m/(rev/s)/s: the tank rig's speed loop adds this integral action to the motor law."""


@njit(cache=True)
def _tank_kernel(levels, hold_steps, dt, P, TH_esc, P_plant, TH_plant, i, n_noise, out):
    """Bollard series of thruster ``i``: thrust commands ``levels`` (N), each held
    ``hold_steps`` steps of ``dt`` (s). The ESC (the file's constants and torque limit) runs
    the motor law plus integral action on its measured speed (``n_noise``, rev/s); the plant
    is the shaft (41) with the loss truth at u = 0, so the delivered thrust settles at
    (1 - lam0) C_n n|n| with time constant tau. ``out`` rows: true n, delivered F, Q_m."""
    n = 0.0
    loss = 0.0
    integ = 0.0
    k = 0
    lim = TH_esc[TORQUE_LIMIT, i]
    for j in range(levels.size):
        T = levels[j]
        n_r = speed_reference(T, TH_esc, i)
        for _ in range(hold_steps):
            n_m = n + n_noise[k]
            Q = motor_torque(T, n_m, P, TH_esc, i) + integ
            if lim > 0.0 and abs(Q) > lim:
                Q = math.copysign(lim, Q)  # clipped: hold the integrator (anti-windup)
            else:
                integ += TANK_INTEGRAL_GAIN * (n_r - n_m) * dt
            out[k, 0] = n
            out[k, 1] = thrust(n, TH_plant, i) - loss
            out[k, 2] = Q
            # explicit midpoint; dt is ~1/100 of the shaft's time constant
            nm = n + 0.5 * dt * shaft_accel(Q, n, loss, TH_plant, i)
            lm = loss + 0.5 * dt * loss_truth_rate(loss, n, 0.0, P_plant, TH_plant, i)
            n += dt * shaft_accel(Q, nm, lm, TH_plant, i)
            loss += dt * loss_truth_rate(lm, nm, 0.0, P_plant, TH_plant, i)
            k += 1


def tank_series(d: Draw, *, hold_s: float | None = None, rate_hz: float = 10.0,
                thrusts_N: np.ndarray | None = None) -> pd.DataFrame:
    """A tank (bollard) test of the draw's plant as a time series, like a rig logs it.

    Per thruster a staircase of commanded thrusts (forward, then reverse, back to zero
    between directions), each held ``hold_s`` (default drawn in [5, 15] s: the loss, with
    tau of 2-6 s, need not settle), logged at ``rate_hz`` with load-cell noise 1 % + 0.02 N,
    tachometer 0.005 rev/s, V 0.05 V, I 0.01 A. The steady bollard constant is
    (1 - lam0) C_n (in :meth:`Draw.truth_dict`). Columns: t (s), thruster, n (rev/s),
    thrust (N), V (V), I (A).
    """
    rng = np.random.default_rng([d.seed, 11])
    hold = float(rng.uniform(5.0, 15.0)) if hold_s is None else float(hold_s)
    if thrusts_N is None:
        top = 0.9 * d.known.thrusters.max_thrust_N[0]
        thrusts_N = np.concatenate([np.linspace(0.5, top, 12), [0.0],
                                    -np.linspace(0.5, 0.8 * top, 10), [0.0]])
    esc = pack(d.known, misalignment=False, loss=False)
    plant = pack(d.plant, misalignment=False, loss=True)
    dt = 0.005
    hold_steps = round(hold / dt)
    every = round(1.0 / (rate_hz * dt))
    levels = np.asarray(thrusts_N, dtype=float)
    n_steps = levels.size * hold_steps
    rows = []
    t0 = 0.0
    for i in range(4):
        out = np.empty((n_steps, 3))
        _tank_kernel(levels, hold_steps, dt, esc.P, esc.TH, plant.P, plant.TH, i,
                     rng.normal(0.0, 0.005, n_steps), out)
        s = out[::every]
        m = len(s)
        F = s[:, 1]
        rows.append(pd.DataFrame({
            "t": t0 + np.arange(m) * every * dt,
            "thruster": i + 1,
            "n": s[:, 0] + rng.normal(0.0, 0.005, m),
            "thrust": F + rng.normal(0.0, 1.0, m) * (0.01 * np.abs(F) + 0.02),
            "V": motor_voltage(s[:, 2], s[:, 0], plant.TH, i) + rng.normal(0.0, 0.05, m),
            "I": motor_current(s[:, 2], plant.TH, i) + rng.normal(0.0, 0.01, m),
        }))
        t0 += n_steps * dt + 30.0
    return pd.concat(rows, ignore_index=True)
