"""A plausibility gate for fitted vehicle values before they drive a simulation.

A fit from a short or poorly exciting log can return values that are identifiable by its
own standard errors and still physically absurd (a thruster mounted 85 deg off its axis).
:func:`gate_fitted` compares a fitted vehicle with the vehicle file it came from and puts
the file's value back wherever a fitted value is not finite or outside:

* misalignment (eqs. 7-8): |gamma_i| <= 10 deg (:data:`MAX_GAMMA_RAD`), |l_i| <= 0.1 m
  (:data:`MAX_L_M`, about half the main thrusters' 0.187 m yaw lever);
* thruster and motor constants (eqs. 38-41, DC motor): > 0 and within a factor 3
  (:data:`MAX_FACTOR`) of the vehicle file's value (>= 0 if the file's value is 0).

Only values that differ from the vehicle file are judged: the file is the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from auvlog.vehicle import Vehicle

MAX_GAMMA_RAD = math.radians(10.0)
"""Largest plausible mounting angle |gamma_i| (rad)."""
MAX_L_M = 0.1
"""Largest plausible lever deviation |l_i| (m)."""
MAX_FACTOR = 3.0
"""A fitted constant more than this factor from the vehicle file's is refused."""
GATED = {
    "thrusters": ("C_n", "K_1", "K_2", "J_m", "K_n", "tau"),
    "motor": ("R_a_ohm", "K_e_Vs_rad"),
}
"""Per-thruster constants (vehicle file section -> keys) that a fit may change."""
_LABEL = {"gamma_rad": "γ_{i}", "l_m": "l_{i}"}


@dataclass(frozen=True)
class Refusal:
    """One fitted value refused: vehicle-file ``key`` (0-based index), a short ``label``
    (1-based, e.g. 'γ_7', 'C_n thruster 2'), the refused and the used value (SI), why."""

    key: str
    label: str
    value: float
    used: float
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "label": self.label, "value": self.value, "used": self.used,
                "reason": self.reason}


@dataclass(frozen=True)
class GateResult:
    """The vehicle to simulate (refused values replaced by the file's) and the refusals."""

    vehicle: Vehicle
    refused: tuple[Refusal, ...]


def _misalignment_reason(name: str, x: float) -> str:
    if not math.isfinite(x):
        return "not finite"
    if name == "gamma_rad" and abs(x) > MAX_GAMMA_RAD:
        return f"|γ| = {math.degrees(abs(x)):.1f} deg > {math.degrees(MAX_GAMMA_RAD):.0f} deg"
    if name == "l_m" and abs(x) > MAX_L_M:
        return f"|l| = {abs(x):.3g} m > {MAX_L_M:g} m"
    return ""


def _constant_reason(x: float, ref: float) -> str:
    if not math.isfinite(x):
        return "not finite"
    if ref == 0.0:
        return "negative (the vehicle file has 0)" if x < 0 else ""
    if x <= 0:
        return f"{x:.4g} is not > 0"
    ratio = x / ref
    if not 1.0 / MAX_FACTOR <= ratio <= MAX_FACTOR:
        return f"{ratio:.3g} x the vehicle file's {ref:.4g} (outside 1/{MAX_FACTOR:g}..{MAX_FACTOR:g})"
    return ""


def gate_fitted(fitted: Vehicle, reference: Vehicle) -> GateResult:
    """``fitted`` with every implausible fitted value replaced by ``reference``'s (see the
    module docstring for the limits), and the list of what was refused and why."""
    refused: list[Refusal] = []
    changes: dict[str, dict[str, tuple[float, ...]]] = {}
    for name in ("gamma_rad", "l_m"):
        vals = list(getattr(fitted.misalignment, name))
        ref = getattr(reference.misalignment, name)
        for i, (x, r) in enumerate(zip(vals, ref, strict=True)):
            why = _misalignment_reason(name, x) if x != r else ""
            if why:
                refused.append(Refusal(f"misalignment.{name}[{i}]",
                                       _LABEL[name].format(i=i + 1), x, r, why))
                vals[i] = r
        changes.setdefault("misalignment", {})[name] = tuple(vals)
    for section, keys in GATED.items():
        for key in keys:
            vals = list(getattr(getattr(fitted, section), key))
            ref = getattr(getattr(reference, section), key)
            for i, (x, r) in enumerate(zip(vals, ref, strict=True)):
                why = _constant_reason(x, r) if x != r else ""
                if why:
                    refused.append(Refusal(f"{section}.{key}[{i}]", f"{key} thruster {i + 1}",
                                           x, r, why))
                    vals[i] = r
            changes.setdefault(section, {})[key] = tuple(vals)
    if not refused:
        return GateResult(fitted, ())
    return GateResult(fitted.with_values(**changes), tuple(refused))
