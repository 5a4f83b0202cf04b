"""Closed-loop simulation of the paper's controllers on the 5-DOF model.

``simulate`` returns a :class:`SimResult` whose ``frame`` has one row per control tick,
with canonical channel names (schema.py) plus truth and estimates; ``units`` gives every
column's unit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numba
import numpy as np
import pandas as pd

from auvlog import __version__
from auvlog.controllers import CONTROLLERS
from auvlog.controllers.smc import smc_gains
from auvlog.controllers.ssc import ssc_gains
from auvlog.errors import OptionError, ScenarioError
from auvlog.model.params import ModelArrays, pack
from auvlog.observers.gain import gain_gains
from auvlog.observers.td import td_gains, td_initial_state
from auvlog.schema import CHANNELS
from auvlog.sim.closed_loop import (
    COLUMNS,
    MEASURED,
    N_COLUMNS,
    N_STATE,
    bounds_violation,
    run_closed_loop,
    run_itae_batch,
)
from auvlog.sim.scenario import Scenario, check_run_size, load_scenario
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


def log_decimation(control_rate_hz: float, log_rate_hz: float | None) -> int:
    """Control ticks per logged row for a log at ``log_rate_hz`` (None: every tick)."""
    if log_rate_hz is None:
        return 1
    every = control_rate_hz / log_rate_hz if log_rate_hz > 0 else math.nan
    if not (every >= 1 and abs(every - round(every)) < 1e-9):
        raise ScenarioError(f"log rate must divide the control rate ({control_rate_hz:g} Hz), "
                            f"got {log_rate_hz:g} Hz", field="log_rate_hz")
    return round(every)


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


@dataclass(frozen=True)
class _Setup:
    """What one scenario, controller and nominal vehicle give every run of a study."""

    sc: Scenario
    veh: Vehicle
    controller: str
    uncertainty: bool
    feedforward: bool
    gain_set: str
    duration_s: float
    sub: int
    t: np.ndarray
    sp: np.ndarray
    s0: np.ndarray
    nominal: ModelArrays
    gains: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

    def plant_arrays(self, plant: Vehicle) -> ModelArrays:
        """The packed true vehicle: misalignment and loss truth on with ``uncertainty``."""
        return pack(plant_vehicle(plant, self.sc), misalignment=self.uncertainty,
                    loss=self.uncertainty)

    def noise_std(self, esc_speed_noise_std: float | None = None) -> np.ndarray:
        """(15,) noise standard deviations, as ``run_closed_loop`` reads them: the scenario's
        of the measured [u, v, w, q, r, x, y, z, theta, psi, n_1..n_4] (SI, n in rev/s), then
        the ESC's own speed sensor's (rev/s; 0 when it reads the logged speed)."""
        return np.array([self.sc.noise_std.get(c, 0.0) for c in MEASURED]
                        + [self.sc.noise_std.get("n", 0.0)] * 4 + [esc_speed_noise_std or 0.0])

    def normals(self, seed: int, esc: bool = False,
                out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The seeded standard normals of the measurement noise: (ticks, 14), then (ticks, 4)
        for the ESC's own speed sensor with ``esc`` ((0, 4) without), drawn in that order;
        the first written into ``out`` when given (a campaign reuses one buffer per chunk of
        draws)."""
        n_ticks = len(self.t)
        rng = np.random.default_rng(seed)
        z = rng.standard_normal(out=np.empty((n_ticks, 14)) if out is None else out)
        return z, rng.standard_normal((n_ticks, 4)) if esc else np.empty((0, 4))

    def metadata(self) -> dict[str, Any]:
        """The settings every run of this setup shares."""
        return {
            "scenario": self.sc.name,
            "scenario_file": self.sc.source,
            "controller": self.controller,
            "uncertainty": bool(self.uncertainty),
            "feedforward": bool(self.feedforward),
            "control_law": "set-point derivatives fed forward" if self.feedforward
            else "eq. (20) form",
            "gain_observer": self.gain_set,
            "td_innovation": self.sc.td_innovation or self.veh.observers.td.innovation,
            "saturation": self.sc.saturation,
            "duration_s": self.duration_s,
            "dt_s": self.sc.dt_s,
            "control_rate_hz": self.sc.control_rate_hz,
            "vehicle": self.veh.name,
            "vehicle_file": self.veh.source,
        }


def _setup(scenario: Scenario | str | Path, controller: str, vehicle: Vehicle | str | Path | None,
           uncertainty: bool | None, duration_s: float | None, feedforward: bool | None = None,
           gain_observer: str | None = None) -> _Setup:
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if controller not in CONTROLLERS:
        raise ScenarioError(f"unknown controller {controller!r}, expected one of "
                            f"{', '.join(CONTROLLERS)}", field="controller")
    veh = resolve_vehicle(sc, vehicle)
    dur = sc.duration_s if duration_s is None else Check(OptionError).number(
        duration_s, "duration_s", positive=True)
    check_run_size(dur, sc.dt_s, sc.control_rate_hz, sc.source)
    sub = round(1.0 / (sc.control_rate_hz * sc.dt_s))
    t = np.arange(round(dur / (sub * sc.dt_s)) + 1) * (sub * sc.dt_s)
    s0 = np.zeros(N_STATE)
    for j, name in enumerate(MEASURED):
        s0[j] = sc.initial.get(name, 0.0)
    violation = bounds_violation(s0)  # in Python: nothing to compile before the run
    if violation:
        raise ScenarioError(f"initial state outside the simulator's bounds: {violation}",
                            path=sc.source, field="initial")
    gain_set = gain_observer or sc.gain_observer
    return _Setup(
        sc=sc, veh=veh, controller=controller,
        uncertainty=sc.uncertainty if uncertainty is None else uncertainty,
        feedforward=sc.feedforward if feedforward is None else feedforward,
        gain_set=gain_set, duration_s=dur, sub=sub, t=t,
        sp=np.ascontiguousarray(sc.setpoint_table(t)), s0=s0,
        nominal=pack(veh, misalignment=False, loss=False),
        gains=(smc_gains(veh.control.smc), ssc_gains(veh.control.ssc),
               td_gains(veh.observers.td, sc.td_innovation),
               gain_gains(veh.observers.gain, gain_set)),
    )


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
    log_rate_hz: float | None = None,
) -> SimResult:
    """Run ``controller`` (smc, ssc, smc-dob) on ``scenario``.

    ``uncertainty`` (default: the scenario's) switches the plant's misalignment and thrust
    loss on; the controllers and observers always use the nominal model of ``vehicle``.
    ``plant`` (default: ``vehicle``) is the vehicle as it really is: its thruster constants,
    motor and loss truth drive the plant while the controller, the ESC's motor law and the
    observers keep ``vehicle``'s. ``noise`` adds the scenario's seeded measurement noise.
    ``esc_speed_noise_std`` [rev/s]: the ESC reads its own speed sensor with this noise,
    independent of the logged n (with ``noise``); None: the ESC reads the logged speed.
    ``log_rate_hz`` (default: the control rate) decimates the log: one row every
    control_rate / log_rate_hz ticks, which must be a whole number. Under smc and ssc the
    observers still run, unused by the controller, so that their logged estimates are
    what they would estimate on board. Returns the logged run; a run that loses control
    (plant state beyond ``closed_loop.BOUNDS``) stops there and says when in
    ``metadata["lost_control_at_s"]`` (None when control held).
    """
    st = _setup(scenario, controller, vehicle, uncertainty, duration_s, feedforward, gain_observer)
    sc, veh = st.sc, st.veh
    true_veh = veh if plant is None else (plant if isinstance(plant, Vehicle) else load_vehicle(plant))
    arrays = st.plant_arrays(true_veh)
    n_ticks = len(st.t)
    used_seed = sc.seed if seed is None else Check(OptionError).integer(seed, "seed", lo=0,
                                                                         hi=2**63 - 1)
    z, z_esc = (st.normals(used_seed, esc=esc_speed_noise_std is not None) if noise
                else (np.zeros((n_ticks, 14)), np.empty((0, 4))))
    log_every = log_decimation(sc.control_rate_hz, log_rate_hz)
    s = st.s0.copy()
    xo = td_initial_state(s[:10])
    xg = np.zeros(8)
    out = np.empty(((n_ticks - 1) // log_every + 1, N_COLUMNS))
    n_run = run_closed_loop(
        s, xo, xg, st.sp, z, z_esc, st.noise_std(esc_speed_noise_std),
        sc.dt_s, st.sub, CONTROLLERS[controller], st.feedforward, sc.saturation, arrays.P,
        arrays.TH, st.nominal.P, st.nominal.TH, arrays.HD, st.nominal.pinvH, *st.gains,
        veh.observers.gain.max_loss_fraction, H_MAX_OBSERVER, True, log_every, out, np.empty(0),
    )
    frame = pd.DataFrame(out[:(n_run - 1) // log_every + 1] if n_run else out[:0],
                         columns=list(COLUMNS), copy=False)
    lost = n_run < n_ticks
    meta = {
        **st.metadata(),
        "lost_control_at_s": float(st.t[n_run]) if lost else None,
        "lost_control": bounds_violation(s) if lost else None,
        "log_rate_hz": sc.control_rate_hz / log_every,
        "noise": bool(noise),
        "seed": used_seed,
        "plant_vehicle_file": true_veh.source,
        "esc_speed_sensor": "logged n" if esc_speed_noise_std is None or not noise
        else f"own, noise std {esc_speed_noise_std:g} rev/s",
        "auvlog_version": __version__,
    }
    return SimResult(frame=frame, metadata=meta)


@dataclass(frozen=True)
class ItaeBatch:
    """ITAE (eq. 54) of a batch of closed-loop runs, one row per plant.

    ``itae`` (n, 4): u [m/s s^2], psi, theta [rad s^2], z [m s^2], as
    :func:`auvlog.metrics.itae_table` of the run's frame; NaN rows where control was lost.
    ``lost_control_at_s`` (n,): when the plant state left ``closed_loop.BOUNDS`` (NaN where
    control held).
    """

    itae: np.ndarray
    lost_control_at_s: np.ndarray
    metadata: dict[str, Any]

    CHANNELS: ClassVar[tuple[str, ...]] = ("u", "psi", "theta", "z")


NOISE_CHUNK = 8
"""Draws whose noise is generated and run together when ``noise`` is on (memory bound)."""


def simulate_itae(
    scenario: Scenario | str | Path,
    controller: str,
    plants: Sequence[Vehicle],
    *,
    vehicle: Vehicle | str | Path | None = None,
    seeds: Sequence[int] | None = None,
    noise: bool = False,
    uncertainty: bool | None = None,
    duration_s: float | None = None,
) -> ItaeBatch:
    """ITAE of ``controller`` on ``scenario`` for each true vehicle in ``plants`` (Monte Carlo).

    Each draw is the run ``simulate(scenario, controller, vehicle=vehicle, plant=p,
    noise=noise, seed=seeds[i], uncertainty=uncertainty, duration_s=duration_s)`` would
    make, with eq. (54) accumulated in the compiled loop instead of a frame built: one
    compiled call runs all draws, in parallel over draws with numba's threads
    (``numba.set_num_threads``). ``seeds`` (default: the scenario's, for every draw) seed
    the measurement noise when ``noise`` is on. Under smc and ssc the observers, which the
    controller does not read, are not run.
    """
    st = _setup(scenario, controller, vehicle, uncertainty, duration_s)
    n = len(plants)
    if seeds is not None and len(seeds) != n:
        raise ScenarioError(f"{len(seeds)} seeds for {n} plants", field="seeds")
    used_seeds = [st.sc.seed] * n if seeds is None else [int(x) for x in seeds]
    packed = [st.plant_arrays(p) for p in plants]
    P_pl = np.array([a.P for a in packed]).reshape(n, *st.nominal.P.shape)
    TH_pl = np.array([a.TH for a in packed]).reshape(n, *st.nominal.TH.shape)
    HD_pl = np.array([a.HD for a in packed]).reshape(n, *st.nominal.H.shape)
    itae = np.full((n, 4), np.nan)
    ticks = np.zeros(n, dtype=np.int64)
    n_ticks = len(st.t)
    step = NOISE_CHUNK if noise else max(n, 1)
    buf = (np.empty((min(step, n), n_ticks, 14)) if noise  # one buffer for every chunk
           else np.zeros((1, n_ticks, 14)))
    for a in range(0, n, step):
        b = min(n, a + step)
        if noise:
            for d, x in enumerate(used_seeds[a:b]):
                st.normals(x, out=buf[d])
        nz = buf[:b - a] if noise else buf
        run_itae_batch(
            st.s0, td_initial_state(st.s0[:10]), st.sp, nz, st.noise_std(), st.sc.dt_s, st.sub,
            CONTROLLERS[controller], st.feedforward, st.sc.saturation, P_pl[a:b], TH_pl[a:b],
            HD_pl[a:b], st.nominal.P, st.nominal.TH,
            st.nominal.pinvH, *st.gains, st.veh.observers.gain.max_loss_fraction,
            H_MAX_OBSERVER, itae[a:b], ticks[a:b],
        )
    lost = ticks < n_ticks
    itae[lost] = np.nan
    lost_at = np.where(lost, st.t[np.minimum(ticks, n_ticks - 1)], np.nan)
    meta = {
        **st.metadata(),
        "draws": n,
        "noise": bool(noise),
        "seeds": used_seeds if noise else None,
        "plant_vehicle_files": [p.source for p in plants],
        "itae_units": {"u": "m/s*s^2", "psi": "rad*s^2", "theta": "rad*s^2", "z": "m*s^2"},
        "numba_threads": numba.get_num_threads(),
        "auvlog_version": __version__,
    }
    return ItaeBatch(itae=itae, lost_control_at_s=lost_at, metadata=meta)


def with_duration(scenario: Scenario, duration_s: float) -> Scenario:
    """A copy of ``scenario`` with another duration."""
    return dataclasses.replace(scenario, duration_s=duration_s)
