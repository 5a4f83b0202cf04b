"""The paper's comparison (Tables 3-6): ITAE of each controller on one scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from auvlog.errors import ScenarioError
from auvlog.metrics import itae_table
from auvlog.sim.runner import resolve_vehicle, simulate
from auvlog.sim.scenario import Scenario, load_scenario
from auvlog.vehicle import Vehicle

RUNS = {
    "smc_nominal": ("smc", False),
    "smc": ("smc", True),
    "ssc": ("ssc", True),
    "smc_dob": ("smc-dob", True),
}
"""Run name -> (controller, uncertainty): SMC without uncertainty, then all three with it."""

GAIN_SETS = ("designed", "paper")
"""Gain-observer gains (eq. 43): the designed set or Table 2's (docs/model.md)."""


def compare(
    scenario: Scenario | str | Path,
    *,
    vehicle: Vehicle | str | Path | None = None,
    duration_s: float | None = None,
    degrees: bool = False,
    noise: bool = False,
    gain_set: str | None = None,
) -> dict[str, Any]:
    """ITAE (eq. 54) of u, psi, theta, z for every run in :data:`RUNS`.

    ``gain_set`` ("designed" or "paper", default: the scenario's) chooses the gain
    observer's gains. Returns ``{"scenario", "duration_s", "units": "si"|"deg",
    "control_law", "gain_set", "saturation", "itae": {run: {"u", "psi", "theta", "z"} | None},
    "lost_control_at_s": {run: float | None}, "lost_control": {run: str | None}}``. A run
    that lost control (``simulate``'s bounds) has no ITAE (None) but the time (s) and the
    reason. Units: u in m/s s^2, z in m s^2, angles rad s^2 (deg s^2).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if gain_set is not None and gain_set not in GAIN_SETS:
        raise ScenarioError(f"unknown gain set {gain_set!r}, expected one of "
                            f"{', '.join(GAIN_SETS)}", field="gain_set")
    veh = resolve_vehicle(sc, vehicle)
    table: dict[str, dict[str, float] | None] = {}
    lost_at: dict[str, float | None] = {}
    lost_why: dict[str, str | None] = {}
    meta: dict[str, Any] = {}
    for name, (controller, unc) in RUNS.items():
        run = simulate(sc, controller, vehicle=veh, uncertainty=unc, duration_s=duration_s,
                       noise=noise, gain_observer=gain_set)
        meta = run.metadata
        lost_at[name] = meta["lost_control_at_s"]
        lost_why[name] = meta["lost_control"]
        table[name] = None if lost_at[name] is not None else itae_table(run.frame,
                                                                       degrees=degrees)
    return {
        "scenario": sc.name,
        "duration_s": meta["duration_s"],
        "units": "deg" if degrees else "si",
        "control_law": meta["control_law"],
        "gain_set": meta["gain_observer"],
        "saturation": meta["saturation"],
        "itae": table,
        "lost_control_at_s": lost_at,
        "lost_control": lost_why,
    }
