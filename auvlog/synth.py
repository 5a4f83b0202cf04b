"""Make realistic sample logs with known truth from the simulator (``auvlog synth``).

A "true" vehicle whose thruster constants differ from the nominal AUV-R runs the paper's
field tests with measurement noise; the runs are decimated to the logger rate and written
as foreign logs (vehicle-logger CSV, multi-rate MCAP) with their mappings; a bollard test
per thruster is written as a tank CSV. The truth (constants, loss, disturbances) is
written beside them so estimators can be scored on data whose truth they were not given.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import brentq

from auvlog import __version__
from auvlog.io import atomic_write_text
from auvlog.model.params import pack
from auvlog.model.thruster import motor_current, motor_torque, motor_voltage, shaft_accel, thrust
from auvlog.sim import UNITS, simulate
from auvlog.synth_writers import write_multirate_mcap, write_tank_csv, write_vehicle_logger_csv
from auvlog.table import write_table
from auvlog.vehicle import REPO_ROOT, Vehicle, load_vehicle, write_vehicle

TRUTH_COLUMNS = ("t", *(f"{p}_{i}" for p in ("loss_true", "F") for i in range(1, 5)),
                 "d_true_1", "d_true_3", "d_true_4", "d_true_5")
"""Truth written beside each log (float32: the truth is for scoring, not for replaying)."""


def true_vehicle(nominal: Vehicle) -> Vehicle:
    """The sample logs' vehicle: thruster constants off the nominal, thruster by thruster."""
    t = nominal.thrusters
    return nominal.with_values(
        thrusters={
            "C_n": (0.91, 0.84, 0.89, 0.85),
            "K_1": tuple(k * f for k, f in zip(t.K_1, (1.10, 0.92, 1.05, 1.0), strict=True)),
            "K_2": tuple(k * f for k, f in zip(t.K_2, (1.3, 1.2, 1.0, 1.0), strict=True)),
            "tau": (4.6, 2.5, 3.3, 2.8),
        },
        loss_truth={"lam0": 0.03, "lam1": 0.15},
        provenance={"made_by": f"auvlog {__version__} synth", "note": "truth of sample_logs/"},
    )


def _decimate(frame: pd.DataFrame, rate_hz: float) -> pd.DataFrame:
    step = max(1, round(1.0 / (rate_hz * (frame["t"].iloc[1] - frame["t"].iloc[0]))))
    return frame.iloc[::step].reset_index(drop=True)


def bollard_sweep(vehicle: Vehicle, seed: int = 0, thrusts_N: np.ndarray | None = None) -> pd.DataFrame:
    """Steady bollard points per thruster: commanded thrust steps in both directions at u = 0.

    At rest the loss settles at lam0 C_n n|n| (truth model), so the delivered thrust is
    (1 - lam0) C_n n|n|. Noise: thrust 1 % + 0.02 N, speed 0.005 rev/s, V 0.05 V, I 0.01 A.
    One clock for the whole test (thrusters one after another, 60 s a step), as a rig logs it.
    """
    arrays = pack(vehicle)
    lam0 = vehicle.loss_truth.lam0
    if thrusts_N is None:
        thrusts_N = np.concatenate([np.linspace(-20, -0.5, 12), np.linspace(0.5, 25, 14)])
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(4):
        for k, T_pd in enumerate(thrusts_N):
            def balance(n, T_pd=T_pd, i=i):
                loss = lam0 * thrust(n, arrays.TH, i)
                return shaft_accel(motor_torque(T_pd, n, arrays.P, arrays.TH, i), n, loss, arrays.TH, i)

            n = brentq(balance, -30.0, 30.0)
            F = (1.0 - lam0) * thrust(n, arrays.TH, i)
            Q = motor_torque(T_pd, n, arrays.P, arrays.TH, i)
            for j in range(5):
                rows.append({
                    "t": 60.0 * (i * len(thrusts_N) + k) + 40.0 + 2.0 * j, "thruster": i + 1,
                    "n": n + rng.normal(0, 0.005),
                    "thrust": F + rng.normal(0, 0.01 * abs(F) + 0.02),
                    "V": motor_voltage(Q, n, arrays.TH, i) + rng.normal(0, 0.05),
                    "I": motor_current(Q, arrays.TH, i) + rng.normal(0, 0.01),
                })
    return pd.DataFrame(rows)


def make_sample_logs(out_dir: str | Path, *, seed: int = 2021, rate_hz: float = 10.0,
                     progress: Callable[[str], None] | None = None) -> list[Path]:
    """Write the sample logs and their truth into ``out_dir``; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _msg: None)
    nominal = load_vehicle()
    truth = true_vehicle(nominal)
    written = [write_vehicle(truth, out / "true-vehicle.toml")]
    runs = {
        "field-test-1": ("2021-06-14T09:30:00Z", "csv"),
        "field-test-2": ("2021-06-14T11:05:00Z", "mcap"),
    }
    summary: dict[str, dict] = {}
    for k, (name, (start, kind)) in enumerate(runs.items()):
        say(f"simulating {name}")
        run = simulate(REPO_ROOT / "scenarios" / f"{name}.toml", "smc-dob", vehicle=nominal,
                       plant=truth, noise=True, seed=seed + k)
        frame = _decimate(run.frame, rate_hz)
        if kind == "csv":
            written += write_vehicle_logger_csv(frame, out / f"{name}.csv", out / f"{name}.map.toml",
                                                start, seed=seed + k)
        else:
            written += write_multirate_mcap(_decimate(run.frame, 20.0), out / f"{name}.mcap", start,
                                            out / f"{name}.map.toml", seed=seed + k)
        cols = list(TRUTH_COLUMNS)
        truth_frame = frame[cols].astype("float32").assign(t=frame["t"])
        written.append(write_table(truth_frame, out / f"{name}.truth.parquet",
                                   units={c: UNITS[c] for c in cols},
                                   metadata={"simulation": run.metadata, "truth_of": f"{name}.{kind}"}))
        summary[name] = {"start_utc": start, "duration_s": run.metadata["duration_s"],
                         "controller": "smc-dob", "noise_seed": seed + k,
                         "mean_abs_loss_N": {str(i): float(frame[f"loss_true_{i}"].abs().mean())
                                             for i in range(1, 5)}}
    say("bollard test")
    written += write_tank_csv(bollard_sweep(truth, seed), out / "tank-test.csv", out / "tank-test.map.toml")
    t = truth.thrusters
    summary["constants"] = {
        "C_n": t.C_n, "K_1": t.K_1, "K_2": t.K_2, "tau": t.tau,
        "bollard_C_n": [c * (1 - truth.loss_truth.lam0) for c in t.C_n],
        "lam0": truth.loss_truth.lam0, "lam1": truth.loss_truth.lam1,
        "gamma_rad": truth.misalignment.gamma_rad, "l_m": truth.misalignment.l_m,
    }
    written.append(atomic_write_text(out / "truth.json", json.dumps(summary, indent=2) + "\n"))
    return written
