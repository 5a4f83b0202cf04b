"""Closed-loop simulation of the paper's controllers on the 5-DOF model.

``simulate`` returns a :class:`SimResult` whose ``frame`` has one row per control tick,
with canonical channel names (schema.py) plus truth and estimates; ``units`` gives every
column's unit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from auvlog import __version__
from auvlog.closed_loop import (
    COLUMNS,
    MEASURED,
    N_COLUMNS,
    N_STATE,
    bounds_violation,
    out_of_bounds,
    run_closed_loop,
)
from auvlog.controllers import CONTROLLERS
from auvlog.controllers.smc import smc_gains
from auvlog.controllers.ssc import ssc_gains
from auvlog.errors import OptionError, ScenarioError
from auvlog.model.params import pack
from auvlog.observers.gain import gain_gains
from auvlog.observers.td import td_gains, td_initial_state
from auvlog.scenario import Scenario, check_run_size, load_scenario
from auvlog.schema import CHANNELS
from auvlog.table import write_table
from auvlog.validate import Check
from auvlog.vehicle import Vehicle, load_vehicle

H_MAX_OBSERVER = 0.01
"""Longest observer RK4 sub-step (s); the observers' fastest pole is near -20 1/s."""

_EXTRA_UNITS = {
    **{f"Q_m_{i}": "N*m" for i in range(1, 5)},
    **{f"{p}_{i}": "N" for p in ("F", "loss_true", "loss_hat") for i in range(1, 5)},
    **{f"n_hat_{i}": "rev/s" for i in range(1, 5)},
    "X_act": "N", "Y_act": "N", "Z_act": "N", "M_act": "N*m", "N_act": "N*m",
    "d_true_1": "N", "d_true_3": "N", "d_true_4": "N*m", "d_true_5": "N*m",
    "d_hat_1": "N", "d_hat_3": "N", "d_hat_4": "N*m", "d_hat_5": "N*m",
}
UNITS = {c: CHANNELS[c].unit if c in CHANNELS else _EXTRA_UNITS[c] for c in COLUMNS}


@dataclass(frozen=True)
class SimResult:
    """A simulated run: time series (SI), units and the settings that made it."""

    frame: pd.DataFrame
    metadata: dict[str, Any]

    @property
    def units(self) -> dict[str, str]:
        return {c: UNITS[c] for c in self.frame.columns}

    def to_frame(self) -> pd.DataFrame:
        return self.frame

    def write(self, path: str | Path) -> Path:
        """Write the run to Parquet (atomic), units and settings in the metadata."""
        return write_table(self.frame, path, units=self.units, metadata={"simulation": self.metadata})


def plant_vehicle(vehicle: Vehicle, scenario: Scenario) -> Vehicle:
    """The vehicle the plant simulates: the scenario may override the misalignment."""
    changes = {}
    if scenario.gamma_rad is not None:
        changes["gamma_rad"] = scenario.gamma_rad
    if scenario.l_m is not None:
        changes["l_m"] = scenario.l_m
    return vehicle.with_values(misalignment=changes) if changes else vehicle


def resolve_vehicle(scenario: Scenario, vehicle: Vehicle | str | Path | None) -> Vehicle:
    """Vehicle given, else the scenario's (relative to its file), else the bundled AUV-R."""
    if isinstance(vehicle, Vehicle):
        return vehicle
    if vehicle is None and scenario.vehicle:
        vehicle = Path(scenario.source).parent / scenario.vehicle
    return load_vehicle(vehicle)


def simulate(
    scenario: Scenario | str | Path,
    controller: str = "smc-dob",
    *,
    vehicle: Vehicle | str | Path | None = None,
    uncertainty: bool | None = None,
    duration_s: float | None = None,
    noise: bool = False,
    seed: int | None = None,
    feedforward: bool | None = None,
    gain_observer: str | None = None,
    plant: Vehicle | str | Path | None = None,
    esc_speed_noise_std: float | None = None,
) -> SimResult:
    """Run ``controller`` (smc, ssc, smc-dob) on ``scenario``.

    ``uncertainty`` (default: the scenario's) switches the plant's misalignment and thrust
    loss on; the controllers and observers always use the nominal model of ``vehicle``.
    ``plant`` (default: ``vehicle``) is the vehicle as it really is: its thruster constants,
    motor and loss truth drive the plant while the controller, the ESC's motor law and the
    observers keep ``vehicle``'s. ``noise`` adds the scenario's seeded measurement noise.
    ``esc_speed_noise_std`` [rev/s]: the ESC reads its own speed sensor with this noise,
    independent of the logged n (with ``noise``); None: the ESC reads the logged speed.
    Returns the logged run (one row per control tick).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if controller not in CONTROLLERS:
        raise ScenarioError(f"unknown controller {controller!r}, expected one of "
                            f"{', '.join(CONTROLLERS)}", field="controller")
    veh = resolve_vehicle(sc, vehicle)
    unc = sc.uncertainty if uncertainty is None else uncertainty
    ff = sc.feedforward if feedforward is None else feedforward
    opts = Check(OptionError)
    dur = sc.duration_s if duration_s is None else opts.number(duration_s, "duration_s",
                                                                positive=True)
    check_run_size(dur, sc.dt_s, sc.control_rate_hz, sc.source)
    used_seed = sc.seed if seed is None else opts.integer(seed, "seed", lo=0, hi=2**63 - 1)
    true_veh = veh if plant is None else (plant if isinstance(plant, Vehicle) else load_vehicle(plant))
    arrays = pack(plant_vehicle(true_veh, sc), misalignment=unc, loss=unc)
    nominal = pack(veh, misalignment=False, loss=False)
    sub = round(1.0 / (sc.control_rate_hz * sc.dt_s))
    dtc = sub * sc.dt_s
    n_ticks = round(dur / dtc) + 1
    t = np.arange(n_ticks) * dtc
    sp = np.ascontiguousarray(sc.setpoint_table(t))

    s = np.zeros(N_STATE)
    for j, name in enumerate(MEASURED):
        s[j] = sc.initial.get(name, 0.0)
    noise_arr = np.zeros((n_ticks, 18))
    if noise:
        rng = np.random.default_rng(used_seed)
        std = np.array([sc.noise_std.get(c, 0.0) for c in MEASURED] + [sc.noise_std.get("n", 0.0)] * 4)
        noise_arr[:, :14] = rng.standard_normal((n_ticks, 14)) * std
        if esc_speed_noise_std is not None:
            noise_arr[:, 14:] = rng.standard_normal((n_ticks, 4)) * esc_speed_noise_std
    if not noise or esc_speed_noise_std is None:
        noise_arr[:, 14:] = noise_arr[:, 10:14]
    if out_of_bounds(s):
        raise ScenarioError(f"initial state outside the simulator's bounds: {bounds_violation(s)}",
                            path=sc.source, field="initial")
    xo = td_initial_state(s[:10])
    xg = np.zeros(8)
    out = np.empty((n_ticks, N_COLUMNS))
    gain_set = gain_observer or sc.gain_observer
    n_run = run_closed_loop(
        s, xo, xg, sp, noise_arr, sc.dt_s, sub, CONTROLLERS[controller], ff, sc.saturation,
        arrays.P, arrays.TH, nominal.P, nominal.TH, arrays.HD, nominal.pinvH,
        smc_gains(veh.control.smc), ssc_gains(veh.control.ssc),
        td_gains(veh.observers.td, sc.td_innovation), gain_gains(veh.observers.gain, gain_set),
        veh.observers.gain.max_loss_fraction, H_MAX_OBSERVER, out,
    )
    frame = pd.DataFrame(out[:n_run], columns=list(COLUMNS))
    lost = n_run < n_ticks
    meta = {
        "scenario": sc.name,
        "scenario_file": sc.source,
        "controller": controller,
        "uncertainty": bool(unc),
        "feedforward": bool(ff),
        "control_law": "set-point derivatives fed forward" if ff else "eq. (20) form",
        "gain_observer": gain_set,
        "td_innovation": sc.td_innovation or veh.observers.td.innovation,
        "saturation": sc.saturation,
        "duration_s": dur,
        "lost_control_at_s": float(t[n_run]) if lost else None,
        "lost_control": bounds_violation(s) if lost else None,
        "dt_s": sc.dt_s,
        "control_rate_hz": sc.control_rate_hz,
        "noise": bool(noise),
        "seed": used_seed,
        "vehicle": veh.name,
        "vehicle_file": veh.source,
        "plant_vehicle_file": true_veh.source,
        "esc_speed_sensor": "logged n" if esc_speed_noise_std is None or not noise
        else f"own, noise std {esc_speed_noise_std:g} rev/s",
        "auvlog_version": __version__,
    }
    return SimResult(frame=frame, metadata=meta)


def with_duration(scenario: Scenario, duration_s: float) -> Scenario:
    """A copy of ``scenario`` with another duration."""
    return dataclasses.replace(scenario, duration_s=duration_s)
