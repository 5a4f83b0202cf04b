"""Scenario files (TOML): duration, rates, initial state, set-points, uncertainty, noise.

Set-points are constants (``value``), step sequences (``steps = [[t_s, value], ...]``) or
sines (``sine = {amplitude, omega_rad_s, phase_rad, offset}``), each with an optional
``unit`` (any pint unit, converted to SI here, once). See docs/scenarios.md.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auvlog.controllers.setpoints import SETPOINT_COLUMNS
from auvlog.errors import ScenarioError
from auvlog.io import read_toml
from auvlog.units import conversion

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


def _num(v: Any, where: str, path: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ScenarioError(f"expected a finite number, got {v!r}", path=path, field=where)
    if positive and v <= 0:
        raise ScenarioError(f"must be > 0, got {v!r}", path=path, field=where)
    return float(v)


def _setpoint(name: str, t: Any, path: str) -> Setpoint:
    where = f"setpoints.{name}"
    if not isinstance(t, dict):
        raise ScenarioError("expected a table", path=path, field=where)
    unknown = set(t) - {"value", "steps", "sine", "unit"}
    if unknown:
        raise ScenarioError(f"unknown key {sorted(unknown)[0]!r}", path=path, field=where)
    scale, offset = conversion(t.get("unit", SETPOINTS[name]), SETPOINTS[name], path=path,
                               field=f"{where}.unit")

    def si(v: Any, w: str) -> float:
        return _num(v, w, path) * scale + offset

    steps = []
    for j, step in enumerate(t.get("steps", [])):
        if not isinstance(step, list) or len(step) != 2:
            raise ScenarioError("expected [time_s, value]", path=path, field=f"{where}.steps[{j}]")
        steps.append((_num(step[0], f"{where}.steps[{j}]", path), si(step[1], f"{where}.steps[{j}]")))
    if any(b[0] <= a[0] for a, b in itertools.pairwise(steps)):
        raise ScenarioError("step times must increase", path=path, field=f"{where}.steps")
    sine = t.get("sine", {})
    if not isinstance(sine, dict):
        raise ScenarioError("expected a table", path=path, field=f"{where}.sine")
    return Setpoint(
        value=si(t.get("value", steps[0][1] if steps else 0.0), f"{where}.value"),
        steps=tuple(steps),
        amplitude=_num(sine.get("amplitude", 0.0), f"{where}.sine.amplitude", path) * scale,
        omega=_num(sine.get("omega_rad_s", 0.0), f"{where}.sine.omega_rad_s", path),
        phase=_num(sine.get("phase_rad", 0.0), f"{where}.sine.phase_rad", path),
    )


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file."""
    data, _ = read_toml(path, ScenarioError)
    return scenario_from_dict(data, str(path))


_TOP = {"name", "description", "duration_s", "dt_s", "control_rate_hz", "saturation",
        "feedforward", "gain_observer", "td_innovation", "vehicle", "seed",
        "uncertainty", "initial", "setpoints", "noise"}


def scenario_from_dict(data: dict[str, Any], path: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario table."""
    unknown = set(data) - _TOP
    if unknown:
        raise ScenarioError("unknown key (typo?)", path=path, field=sorted(unknown)[0])
    if "duration_s" not in data:
        raise ScenarioError("missing key", path=path, field="duration_s")
    dt = _num(data.get("dt_s", 0.01), "dt_s", path, positive=True)
    rate = _num(data.get("control_rate_hz", 100.0), "control_rate_hz", path, positive=True)
    sub = 1.0 / (rate * dt)
    if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
        raise ScenarioError(f"1/control_rate_hz must be a multiple of dt_s ({dt})", path=path,
                            field="control_rate_hz")
    unc = data.get("uncertainty", {})
    if not isinstance(unc, dict):
        raise ScenarioError("expected a table", path=path, field="uncertainty")
    gamma = unc.get("gamma_rad")
    lm = unc.get("l_m")
    if gamma is not None and (not isinstance(gamma, list) or len(gamma) != 8):
        raise ScenarioError("expected 8 angles (rad)", path=path, field="uncertainty.gamma_rad")
    if lm is not None and (not isinstance(lm, list) or len(lm) != 12):
        raise ScenarioError("expected 12 offsets (m)", path=path, field="uncertainty.l_m")
    initial = data.get("initial", {})
    for k in initial:
        if k not in INITIAL:
            raise ScenarioError(f"unknown state {k!r}, expected one of {INITIAL}", path=path,
                                field=f"initial.{k}")
    sps = data.get("setpoints", {})
    for k in sps:
        if k not in SETPOINTS:
            raise ScenarioError(f"unknown set-point, expected one of {tuple(SETPOINTS)}",
                                path=path, field=f"setpoints.{k}")
    noise = data.get("noise", {})
    std = noise.get("std", {}) if isinstance(noise, dict) else {}
    for k in std:
        if k not in (*INITIAL, "n"):
            raise ScenarioError("unknown measured channel", path=path, field=f"noise.std.{k}")
    gain_obs = data.get("gain_observer", "designed")
    if gain_obs not in ("designed", "paper"):
        raise ScenarioError("expected 'designed' or 'paper'", path=path, field="gain_observer")
    innov = data.get("td_innovation")
    if innov not in (None, "rate", "angle"):
        raise ScenarioError("expected 'rate' or 'angle'", path=path, field="td_innovation")
    for key in ("saturation", "feedforward"):
        if not isinstance(data.get(key, False), bool):
            raise ScenarioError("expected true or false", path=path, field=key)
    return Scenario(
        name=str(data.get("name", Path(path).stem)),
        description=str(data.get("description", "")),
        duration_s=_num(data["duration_s"], "duration_s", path, positive=True),
        dt_s=dt,
        control_rate_hz=rate,
        uncertainty=bool(unc.get("enabled", True)),
        saturation=data.get("saturation", False),
        feedforward=data.get("feedforward", True),
        gain_observer=gain_obs,
        td_innovation=innov,
        gamma_rad=None if gamma is None else tuple(_num(g, "uncertainty.gamma_rad", path) for g in gamma),
        l_m=None if lm is None else tuple(_num(g, "uncertainty.l_m", path) for g in lm),
        initial={k: _num(v, f"initial.{k}", path) for k, v in initial.items()},
        setpoints={k: _setpoint(k, v, path) for k, v in sps.items()},
        noise_std={k: _num(v, f"noise.std.{k}", path) for k, v in std.items()},
        seed=int(noise.get("seed", data.get("seed", 0))) if isinstance(noise, dict) else 0,
        vehicle=data.get("vehicle"),
        source=path,
    )
