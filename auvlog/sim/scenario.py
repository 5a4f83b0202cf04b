"""Scenario files (TOML): duration, rates, initial state, set-points, uncertainty, noise.

Set-points are constants (``value``), step sequences (``steps = [[t_s, value], ...]``) or
sines (``sine = {amplitude, omega_rad_s, phase_rad, offset}``), each with an optional
``unit`` (any pint unit, converted to SI here, once). See docs/scenarios.md.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auvlog.controllers.setpoints import SETPOINT_COLUMNS
from auvlog.errors import ScenarioError
from auvlog.io import read_toml
from auvlog.units import conversion
from auvlog.validate import Check
from auvlog.vehicle import REPO_ROOT

SETPOINTS = {"u_d": "m/s", "psi_d": "rad", "z_d": "m", "theta_d": "rad"}
INITIAL = ("u", "v", "w", "q", "r", "x", "y", "z", "theta", "psi")


@dataclass(frozen=True)
class Setpoint:
    """One set-point channel in SI: constant + steps + sine."""

    value: float = 0.0
    steps: tuple[tuple[float, float], ...] = ()
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value and first two time derivatives at times ``t`` (s)."""
        x = np.full_like(t, self.value)
        if self.steps:
            times = np.array([s[0] for s in self.steps])
            values = np.array([s[1] for s in self.steps])
            idx = np.searchsorted(times, t, side="right") - 1
            x = np.where(idx >= 0, values[np.clip(idx, 0, None)], self.value)
        arg = self.omega * t + self.phase
        x = x + self.amplitude * np.sin(arg)
        dx = self.amplitude * self.omega * np.cos(arg)
        ddx = -self.amplitude * self.omega**2 * np.sin(arg)
        return x, dx, ddx


@dataclass(frozen=True)
class Scenario:
    """A simulation scenario (SI)."""

    name: str
    duration_s: float
    dt_s: float = 0.01
    control_rate_hz: float = 100.0
    uncertainty: bool = True
    saturation: bool = False
    feedforward: bool = True
    gain_observer: str = "designed"
    td_innovation: str | None = None
    gamma_rad: tuple[float, ...] | None = None
    l_m: tuple[float, ...] | None = None
    initial: dict[str, float] = field(default_factory=dict)
    setpoints: dict[str, Setpoint] = field(default_factory=dict)
    noise_std: dict[str, float] = field(default_factory=dict)
    seed: int = 0
    vehicle: str | None = None
    description: str = ""
    source: str = ""

    def setpoint_table(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 11) rows in SETPOINT_COLUMNS order."""
        out = np.zeros((len(t), len(SETPOINT_COLUMNS)))
        cols = {"u_d": (0, 1, None), "psi_d": (2, 3, 4), "z_d": (5, 6, 7), "theta_d": (8, 9, 10)}
        for name, (i0, i1, i2) in cols.items():
            x, dx, ddx = self.setpoints.get(name, Setpoint()).evaluate(t)
            out[:, i0], out[:, i1] = x, dx
            if i2 is not None:
                out[:, i2] = ddx
        return out


MAX_TICKS = 1_000_000
"""Longest run in control ticks (about 0.8 GiB of arrays; 2.8 h at 100 Hz)."""
MAX_PLANT_STEPS = 200_000_000
"""Most plant RK4 steps in one run (a few minutes of computing)."""


def check_run_size(duration_s: float, dt_s: float, control_rate_hz: float,
                   path: str | Path | None, field: str = "duration_s") -> None:
    """Refuse, before anything is allocated, a run longer than :data:`MAX_TICKS` control
    ticks or :data:`MAX_PLANT_STEPS` plant steps."""
    ticks = duration_s * control_rate_hz
    steps = duration_s / dt_s
    if ticks > MAX_TICKS or steps > MAX_PLANT_STEPS:
        raise ScenarioError(
            f"{duration_s:g} s at dt_s = {dt_s:g} s and {control_rate_hz:g} Hz is {ticks:.3g} "
            f"control ticks and {steps:.3g} plant steps, more than a run may have "
            f"({MAX_TICKS:.0e} ticks, {MAX_PLANT_STEPS:.0e} steps): shorten it", path=path,
            field=field)


def _setpoint(name: str, t: Any, check: Check) -> Setpoint:
    where = f"setpoints.{name}"
    t = check.keys(t, ("value", "steps", "sine", "unit"), where)
    unit = check.string(t.get("unit", SETPOINTS[name]), f"{where}.unit", nonempty=True)
    scale, offset = conversion(unit, SETPOINTS[name], path=check.path, field=f"{where}.unit")

    def si(v: Any, w: str) -> float:
        return check.number(v, w) * scale + offset

    raw_steps = t.get("steps", [])
    if not isinstance(raw_steps, list):
        check.fail("expected a list of [time_s, value]", f"{where}.steps")
    steps = []
    for j, step in enumerate(raw_steps):
        w = f"{where}.steps[{j}]"
        if not isinstance(step, list) or len(step) != 2:
            check.fail("expected [time_s, value]", w)
        steps.append((check.number(step[0], w), si(step[1], w)))
    if any(b[0] <= a[0] for a, b in itertools.pairwise(steps)):
        check.fail("step times must increase", f"{where}.steps")
    sine = check.keys(t.get("sine", {}), ("amplitude", "omega_rad_s", "phase_rad"),
                      f"{where}.sine")
    return Setpoint(
        value=si(t.get("value", steps[0][1] if steps else 0.0), f"{where}.value"),
        steps=tuple(steps),
        amplitude=check.number(sine.get("amplitude", 0.0), f"{where}.sine.amplitude") * scale,
        omega=check.number(sine.get("omega_rad_s", 0.0), f"{where}.sine.omega_rad_s"),
        phase=check.number(sine.get("phase_rad", 0.0), f"{where}.sine.phase_rad"),
    )


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file."""
    data, _ = read_toml(path, ScenarioError)
    return scenario_from_dict(data, str(path))


_TOP = ("name", "description", "duration_s", "dt_s", "control_rate_hz", "saturation",
        "feedforward", "gain_observer", "td_innovation", "vehicle", "seed",
        "uncertainty", "initial", "setpoints", "noise")
VEHICLES_DIR = REPO_ROOT / "vehicles"


def _vehicle_path(value: Any, check: Check, path: str) -> str | None:
    """The scenario's ``vehicle``: a path relative to the scenario's folder that stays in
    that folder (or below it) or in the bundled vehicles/ folder."""
    if value is None:
        return None
    rel = check.string(value, "vehicle", nonempty=True)
    if Path(rel).is_absolute():
        check.fail(f"expected a path relative to the scenario's folder, got {rel!r}", "vehicle")
    base = Path(os.path.realpath(Path(path).parent))
    real = Path(os.path.realpath(base / rel))
    if not any(real.is_relative_to(root) for root in (base, VEHICLES_DIR.resolve())):
        check.fail(f"{rel!r} leaves the scenario's folder: a scenario's vehicle must be in "
                   "its folder (or below it) or in vehicles/; give others with --vehicle",
                   "vehicle")
    return rel


def scenario_from_dict(data: dict[str, Any], path: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario table."""
    check = Check(ScenarioError, path)
    data = check.keys(data, _TOP, None)
    if "duration_s" not in data:
        check.fail("missing key", "duration_s")
    duration = check.number(data["duration_s"], "duration_s", positive=True)
    dt = check.number(data.get("dt_s", 0.01), "dt_s", positive=True)
    rate = check.number(data.get("control_rate_hz", 100.0), "control_rate_hz", positive=True)
    sub = 1.0 / (rate * dt)
    if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
        check.fail(f"1/control_rate_hz must be a multiple of dt_s ({dt})", "control_rate_hz")
    check_run_size(duration, dt, rate, path)
    unc = check.keys(data.get("uncertainty", {}), ("enabled", "gamma_rad", "l_m"), "uncertainty")
    gamma = unc.get("gamma_rad")
    lm = unc.get("l_m")
    initial = check.keys(data.get("initial", {}), INITIAL, "initial")
    sps = check.keys(data.get("setpoints", {}), tuple(SETPOINTS), "setpoints")
    noise = check.keys(data.get("noise", {}), ("seed", "std"), "noise")
    std = check.keys(noise.get("std", {}), (*INITIAL, "n"), "noise.std")
    seed_field = "noise.seed" if "seed" in noise else "seed"
    seed = check.integer(noise.get("seed", data.get("seed", 0)), seed_field, lo=0,
                         hi=2**63 - 1)
    innov = data.get("td_innovation")
    return Scenario(
        name=check.string(data.get("name", Path(path).stem), "name"),
        description=check.string(data.get("description", ""), "description"),
        duration_s=duration,
        dt_s=dt,
        control_rate_hz=rate,
        uncertainty=check.boolean(unc.get("enabled", True), "uncertainty.enabled"),
        saturation=check.boolean(data.get("saturation", False), "saturation"),
        feedforward=check.boolean(data.get("feedforward", True), "feedforward"),
        gain_observer=check.string(data.get("gain_observer", "designed"), "gain_observer",
                                   choices=("designed", "paper")),
        td_innovation=None if innov is None else check.string(innov, "td_innovation",
                                                              choices=("rate", "angle")),
        gamma_rad=None if gamma is None else check.numbers(gamma, "uncertainty.gamma_rad", 8),
        l_m=None if lm is None else check.numbers(lm, "uncertainty.l_m", 12),
        initial={k: check.number(v, f"initial.{k}") for k, v in initial.items()},
        setpoints={k: _setpoint(k, v, check) for k, v in sps.items()},
        noise_std={k: check.number(v, f"noise.std.{k}", nonneg=True) for k, v in std.items()},
        seed=seed,
        vehicle=_vehicle_path(data.get("vehicle"), check, path),
        source=path,
    )
